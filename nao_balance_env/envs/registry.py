"""The one table of environment ids and backend names that the CLI, harness and RL code read.

``BACKENDS`` maps a backend name (``--backend`` on the command line) to its Gymnasium id;
:func:`register` adds both ids to Gymnasium's registry (idempotent; the package's
``__init__`` calls it).
"""

from __future__ import annotations

import gymnasium as gym

__all__ = [
    "LIPM_ENV_ID",
    "BULLET_ENV_ID",
    "ENV_IDS",
    "BACKENDS",
    "ENTRY_POINTS",
    "VECTOR_ENTRY_POINTS",
    "env_id",
    "register",
]

LIPM_ENV_ID = "NaoBalanceLIPM-v0"
"""Gymnasium id of the thesis's point-mass robot."""
BULLET_ENV_ID = "NaoBalance-v0"
"""Gymnasium id of the PyBullet multibody Nao."""

ENV_IDS: dict[str, str] = {"lipm": LIPM_ENV_ID, "bullet": BULLET_ENV_ID}
"""Backend name -> Gymnasium id."""
BACKENDS: tuple[str, ...] = tuple(ENV_IDS)
"""Backend names, in the order the CLI lists them."""

ENTRY_POINTS: dict[str, str] = {
    LIPM_ENV_ID: "nao_balance_env.envs.lipm_env:NaoBalanceLIPMEnv",
    BULLET_ENV_ID: "nao_balance_env.envs.bullet_env:NaoBalanceEnv",
}
"""Gymnasium id -> ``module:Class`` of the env."""

VECTOR_ENTRY_POINTS: dict[str, str] = {
    LIPM_ENV_ID: "nao_balance_env.envs.lipm_vector_env:NaoBalanceLIPMVectorEnv",
}
"""Gymnasium id -> ``module:Class`` of its native vector env (``gym.make_vec(...,
vectorization_mode="vector_entry_point")``); ids not listed vectorise with Gymnasium's own."""

MAX_EPISODE_STEPS = 1000
"""Default ``TimeLimit`` of both ids (10 s at 10 ms per step)."""


def env_id(backend: str) -> str:
    """The Gymnasium id of ``backend`` (``"lipm"`` or ``"bullet"``); clear error otherwise."""
    try:
        return ENV_IDS[backend]
    except KeyError:
        raise ValueError(f"unknown backend {backend!r}; known: {list(BACKENDS)}") from None


def register() -> None:
    """Register every id of :data:`ENTRY_POINTS` with Gymnasium (once)."""
    for gym_id, entry_point in ENTRY_POINTS.items():
        if gym_id not in gym.registry:
            gym.register(
                id=gym_id,
                entry_point=entry_point,
                vector_entry_point=VECTOR_ENTRY_POINTS.get(gym_id),
                max_episode_steps=MAX_EPISODE_STEPS,
            )
