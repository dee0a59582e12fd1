"""The base of an end-to-end policy: the middle of the action space, whatever the state.

A residual ``r`` in ``[-1, 1]^5`` on :class:`MidpointBase`, scaled by the half-widths of the action
space (:func:`end_to_end_scale`), spans the whole action space: an end-to-end policy with no
planner under it, the baseline that shows what the residual structure is worth. Train one with
``train(END_TO_END, out, scale=end_to_end_scale(config), include_base_action=False)``. On its
own the base holds the ZMP still (zero rate) and steps in place; it falls within a second, so it
is not one of the registered balance controllers.
"""

from __future__ import annotations

import numpy as np

import controllers
from controllers.base import Controller, Situation
from nao_balance_env.core.config import BalanceConfig
from nao_balance_env.core.layout import action_bounds

__all__ = ["END_TO_END", "MidpointBase", "end_to_end_scale", "make_base"]

END_TO_END = "end_to_end"
"""Base name of an end-to-end policy (``train(END_TO_END, ...)``)."""


class MidpointBase(Controller):
    """Zero ZMP rate, zero landing, the mid remaining time: the middle of the action space."""

    name = END_TO_END

    def act(self, sit: Situation) -> np.ndarray:
        """The action space's midpoint for every episode."""
        low, high = action_bounds(self.config)
        return np.tile((low.astype(np.float64) + high.astype(np.float64)) / 2.0, (sit.x.shape[0], 1))


def end_to_end_scale(config: BalanceConfig) -> tuple[float, ...]:
    """Half-widths of the action space (m/s, m/s, m, m, s): the residual scale of an end-to-end policy."""
    low, high = action_bounds(config)
    return tuple(float(v) for v in (high.astype(np.float64) - low.astype(np.float64)) / 2.0)


def is_base(name) -> bool:
    """``name`` is a base a residual can be trained on: a registered controller or :data:`END_TO_END`."""
    return name == END_TO_END or name in controllers.CONTROLLERS


def make_base(name: str, env, obs_names=None) -> Controller:
    """The base controller ``name`` for ``env`` (an env, VecEnv or config); with ``obs_names``,
    built from a config and those observation names."""
    if name == END_TO_END:
        return MidpointBase.from_env(env) if obs_names is None else MidpointBase(env, obs_names)
    if obs_names is None:
        return controllers.make(name, env)
    return controllers.CONTROLLERS[name](env, obs_names)
