"""A trained SB3 policy's deterministic action in float64 numpy, the same for any batch size.

Torch (like any BLAS) sums a matrix product in an order that depends on the batch size, so
``model.predict`` on one observation and on a batch of a thousand differ in the last bits
(measured: up to 1.4e-9 on a residual's output), and two evaluations of the same episodes, one
single env and one vector env, would drift apart. :class:`NumpyActor` computes the policy's
mean action with every dot product accumulated in one fixed order (input index ascending), so
each row's result depends on that row alone. It reads the weights of PPO's
``mlp_extractor.policy_net`` + ``action_net`` (the Gaussian's mean) or SAC's ``latent_pi`` + ``mu``
(then ``tanh``), with ``Tanh`` or ``ReLU`` activations, and clips to the action space as
``predict`` does. It agrees with ``model.predict(..., deterministic=True)`` to float32 rounding.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NumpyActor"]


class NumpyActor:
    """Deterministic action of a trained PPO or SAC ``MlpPolicy`` (see module docstring).

    Args:
        model: the loaded SB3 model.
    """

    def __init__(self, model) -> None:
        import torch.nn as nn

        policy = model.policy
        if hasattr(policy, "action_net"):  # PPO / A2C: Gaussian mean
            layers = [*policy.mlp_extractor.policy_net, policy.action_net]
            self.squash = False
        elif hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC: tanh of the mean
            layers = [*policy.actor.latent_pi, policy.actor.mu]
            self.squash = True
        else:
            raise TypeError(f"NumpyActor reads PPO or SAC MlpPolicy models, got {type(policy).__name__}")
        self.layers: list = []
        for layer in layers:
            if isinstance(layer, nn.Linear):
                weight = layer.weight.detach().cpu().numpy().astype(np.float64)
                self.layers.append(
                    ("linear", np.ascontiguousarray(weight.T), layer.bias.detach().cpu().numpy().astype(np.float64))
                )
            elif isinstance(layer, nn.Tanh):
                self.layers.append(("tanh", None, None))
            elif isinstance(layer, nn.ReLU):
                self.layers.append(("relu", None, None))
            else:
                raise TypeError(f"NumpyActor supports Linear, Tanh and ReLU layers, got {type(layer).__name__}")
        space = model.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)

    def __call__(self, obs) -> np.ndarray:
        """Actions ``(n, action_dim)`` float32 for normalised observations ``(n, obs_dim)``."""
        h = np.asarray(obs, dtype=np.float64)
        for kind, weight_t, bias in self.layers:
            if kind == "linear":
                h = _linear(h, weight_t, bias)
            elif kind == "tanh":
                h = np.tanh(h)
            else:
                h = np.maximum(h, 0.0)
        if self.squash:
            h = np.tanh(h)
        return np.clip(h, self.low, self.high).astype(np.float32)


def _linear(h: np.ndarray, weight_t: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """``h @ weight_t + bias``, summed over the input index in ascending order for every row."""
    acc = h[:, 0:1] * weight_t[0]
    for k in range(1, weight_t.shape[0]):
        acc += h[:, k : k + 1] * weight_t[k]
    return acc + bias
