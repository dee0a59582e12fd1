"""Residual-policy wrapper: an RL action added to a base controller's action.

:class:`ResidualWrapper` turns any nao-balance env into one whose action is a normalised
residual ``r`` in ``Box(-1, 1, (5,))``; the env receives
``clip(base(obs) + scale * r, action_space.low, action_space.high)`` where ``base`` is a
controller (``controllers.make`` name or instance) and ``scale`` a per-entry physical scale
(:data:`DEFAULT_RESIDUAL_SCALE`: 0.3 m/s of ZMP rate, 40 mm of landing, 80 ms of remaining step
time). The observation is optionally augmented with the base action (physical units). The same
two functions, :func:`compose_action` and :func:`augment_observation`, serve training (this
wrapper) and deployment (:class:`nao_balance_env.rl.controller.ResidualController`), so a trained
residual acts exactly as it was trained.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from nao_balance_env.rl.end_to_end import make_base

__all__ = [
    "ResidualWrapper",
    "DEFAULT_RESIDUAL_SCALE",
    "augment_observation",
    "check_residual_settings",
    "compose_action",
]

DEFAULT_RESIDUAL_SCALE = (0.3, 0.3, 0.04, 0.04, 0.08)
"""Physical size of a unit residual: (m/s, m/s, m, m, s). Large enough for a recovery step
(0.04 m is close to half the sagittal step limit of 0.09 m); the previous (0.2, 0.2, 0.02, 0.02,
0.05) trained residuals no better than their base (``benchmarks/README.md``, residual recipe)."""


def compose_action(base_action, residual, scale, low, high) -> np.ndarray:
    """``clip(base + scale * clip(residual, -1, 1), low, high)`` as float32, batched or not."""
    r = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    a = np.asarray(base_action, dtype=np.float64) + np.asarray(scale) * r
    return np.clip(a, low, high).astype(np.float32)


def augment_observation(obs, base_action, include_base_action: bool) -> np.ndarray:
    """The residual policy's input: the env observation, then (optionally) the base action."""
    obs = np.asarray(obs, dtype=np.float32)
    if not include_base_action:
        return obs
    return np.concatenate([obs, np.asarray(base_action, dtype=np.float32)], axis=-1)


def check_residual_settings(scale, residual_penalty) -> tuple[np.ndarray, float]:
    """``(scale, residual_penalty)`` checked: 5 finite non-negative scales, a finite penalty >= 0."""
    scale = np.asarray(scale, dtype=np.float64)
    if scale.shape != (5,) or not np.all(np.isfinite(scale)) or np.any(scale < 0):
        raise ValueError(f"scale must be 5 finite non-negative numbers, got {scale!r}")
    if not (np.isfinite(residual_penalty) and residual_penalty >= 0):
        raise ValueError(f"residual_penalty must be finite and >= 0, got {residual_penalty!r}")
    return scale, float(residual_penalty)


class ResidualWrapper(gym.Wrapper):
    """Action = normalised residual on top of a base controller (see module docstring).

    Args:
        env: a nao-balance env (or a wrapper of one).
        base: controller name (``controllers.make``) or a controller instance.
        scale: physical size of a unit residual per action entry (5 numbers).
        include_base_action: append the base action to the observation.
        residual_penalty: reward term ``-residual_penalty * |r|^2`` (``info["reward_terms"]
            ["residual"]``), which keeps the policy on its base unless a deviation pays.
    """

    def __init__(
        self,
        env: gym.Env,
        base="thesis",
        scale=DEFAULT_RESIDUAL_SCALE,
        include_base_action: bool = True,
        residual_penalty: float = 0.0,
    ):
        super().__init__(env)
        self.base = make_base(base, env) if isinstance(base, str) else base
        self.base_name = base if isinstance(base, str) else getattr(base, "name", type(base).__name__)
        self.scale, self.residual_penalty = check_residual_settings(scale, residual_penalty)
        self.include_base_action = bool(include_base_action)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
        dim = env.observation_space.shape[0] + (5 if include_base_action else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self._obs = None
        self._base_action = None

    def _augment(self, obs):
        self._obs = obs
        self._base_action, _ = self.base.predict(obs)
        return augment_observation(obs, self._base_action, self.include_base_action)

    def reset(self, **kwargs):
        """Reset the env and the base controller's memory."""
        obs, info = self.env.reset(**kwargs)
        self.base.reset_envs(np.ones(1, bool))
        return self._augment(obs), info

    def step(self, residual):
        """Apply ``base + scale * residual`` (clipped); ``info`` gets both parts."""
        r = np.asarray(residual, dtype=np.float64)
        if r.shape != (5,):
            raise ValueError(f"residual action must have shape (5,), got {r.shape}")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"residual action must be finite, got {r!r}")
        space = self.env.action_space
        action = compose_action(self._base_action, r, self.scale, space.low, space.high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        if self.residual_penalty:
            term = -self.residual_penalty * float(np.sum(np.clip(r, -1.0, 1.0) ** 2))
            info["reward_terms"] = {**info.get("reward_terms", {}), "residual": term}
            reward = float(reward) + term
        info["base_action"] = np.asarray(self._base_action, dtype=np.float32)
        info["residual_action"] = r.astype(np.float32)
        return self._augment(obs), reward, terminated, truncated, info
