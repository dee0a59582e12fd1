"""The reward of both envs: a sum of named terms, each returned in ``info["reward_terms"]``.

* ``alive`` — ``w`` per cycle survived (0 on the cycle that ends the episode);
* ``zmp_margin`` — ``w * clip(margin / smallest polygon half-size, -1, 1)``, the margin of the
  judged ZMP to the planners' polygon (``config.polygon_x/y`` around the support foot) on every
  backend (a margin that is not defined, no foot on the ground, counts as 0);
* ``effort`` — ``-w * |u|^2`` (u the applied ZMP rate, m/s);
* ``step_change`` — ``-w * |landing - nominal| / step_limit_sagittal``;
* ``timing_change`` — ``-w * |planned step duration - nominal| / nominal``.
"""

from __future__ import annotations

import math

import numpy as np

from nao_balance_env.backends.base import BackendStep
from nao_balance_env.core.config import BalanceConfig

__all__ = ["DEFAULT_REWARD_WEIGHTS", "reward_weights", "reward_terms", "batch_reward_terms"]

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "alive": 1.0,
    "zmp_margin": 0.5,
    "effort": 1e-3,
    "step_change": 0.1,
    "timing_change": 0.1,
}
"""Weights of the reward terms (see module docstring)."""


def reward_weights(overrides: dict[str, float] | None) -> dict[str, float]:
    """:data:`DEFAULT_REWARD_WEIGHTS` with ``overrides``; unknown or non-finite weights are refused."""
    weights = dict(DEFAULT_REWARD_WEIGHTS)
    for key, value in (overrides or {}).items():
        if key not in weights:
            raise ValueError(f"unknown reward term {key!r}; known: {sorted(weights)}")
        if not math.isfinite(float(value)):
            raise ValueError(f"reward weight {key!r} must be finite, got {value!r}")
        weights[key] = float(value)
    return weights


def reward_terms(weights: dict[str, float], config: BalanceConfig, step: BackendStep) -> tuple[float, dict]:
    """The reward of one cycle and its terms (their sum is the reward)."""
    reward, terms = batch_reward_terms(
        weights,
        config,
        u=np.asarray(step.u, dtype=float)[None, :],
        landing=np.asarray(step.landing, dtype=float)[None, :],
        nominal=np.asarray(step.nominal_landing, dtype=float)[None, :],
        planned_duration=np.array([step.planned_duration], dtype=float),
        margin=np.array([step.model_margin], dtype=float),
        terminated=np.array([step.terminated]),
    )
    return float(reward[0]), {name: float(v[0]) for name, v in terms.items()}


def batch_reward_terms(
    weights: dict[str, float],
    config: BalanceConfig,
    u: np.ndarray,
    landing: np.ndarray,
    nominal: np.ndarray,
    planned_duration: np.ndarray,
    margin: np.ndarray,
    terminated: np.ndarray,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The rewards ``(n,)`` of one cycle of ``n`` episodes and their terms (arrays; their sum is
    the reward). The single env calls this with ``n = 1``, so both give the same floats.

    Args:
        u: (n, 2) applied ZMP rate (m/s).
        landing, nominal: (n, 2) planned and nominal landing (m, support frame).
        planned_duration: (n,) planned duration of the current step (s).
        margin: (n,) margin of the judged ZMP to the planners' polygon (m; NaN: not defined).
        terminated: (n,) the cycle ended the episode.
    """
    c = config
    w = weights
    half = min(c.polygon_x[1] - c.polygon_x[0], c.polygon_y[1] - c.polygon_y[0]) / 2.0
    margin = np.where(np.isnan(margin), 0.0, margin)
    dm = np.hypot(landing[:, 0] - nominal[:, 0], landing[:, 1] - nominal[:, 1])
    terms = {
        "alive": np.where(terminated, 0.0, w["alive"]),
        "zmp_margin": w["zmp_margin"] * np.clip(margin / half, -1.0, 1.0),
        "effort": -w["effort"] * (u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]),
        "step_change": -w["step_change"] * dm / c.step_limit_sagittal,
        "timing_change": -w["timing_change"] * np.abs(planned_duration - c.step_duration) / c.step_duration,
    }
    total = terms["alive"] + terms["zmp_margin"] + terms["effort"] + terms["step_change"] + terms["timing_change"]
    return total, terms
