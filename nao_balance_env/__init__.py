"""nao-balance: Gymnasium environments of a walking, pushed Nao and the future-ZMP planners.

Importing the package registers ``NaoBalanceLIPM-v0`` (the thesis's point-mass robot) and
``NaoBalance-v0`` (the PyBullet multibody Nao).
"""

from __future__ import annotations

import gymnasium as gym

from .config import LEFT, RIGHT, BalanceConfig
from .episodes import BallHit, EpisodeFormatError, EpisodeSpec, GaussianStateErrors, ModelVariation, Push, StateError

__all__ = [
    "BalanceConfig",
    "EpisodeSpec",
    "EpisodeFormatError",
    "StateError",
    "GaussianStateErrors",
    "Push",
    "BallHit",
    "ModelVariation",
    "LEFT",
    "RIGHT",
    "LIPM_ENV_ID",
    "BULLET_ENV_ID",
    "__version__",
]

__version__ = "0.1.0"

LIPM_ENV_ID = "NaoBalanceLIPM-v0"
"""Gymnasium id of the point-mass env."""
BULLET_ENV_ID = "NaoBalance-v0"
"""Gymnasium id of the PyBullet multibody Nao env."""

if LIPM_ENV_ID not in gym.registry:
    gym.register(id=LIPM_ENV_ID, entry_point="nao_balance_env.envs:NaoBalanceLIPMEnv", max_episode_steps=1000)
if BULLET_ENV_ID not in gym.registry:
    gym.register(id=BULLET_ENV_ID, entry_point="nao_balance_env.bullet_env:NaoBalanceEnv", max_episode_steps=1000)
