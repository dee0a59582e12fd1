"""Episode samplers: draw an :class:`EpisodeSpec` from a generator at ``reset(seed=...)``.

Everything random in an episode is drawn here, before any action is taken, so the same seed
gives the same disturbance whatever the controller does. Each sampler is one function registered
with :func:`register_sampler`; users can register their own the same way.

Built-in samplers, in registration order (:data:`DISTURBANCES`):

* ``"none"`` — undisturbed.
* ``"random-push"`` — one push of ``push_duration`` s (default 0.1) starting uniformly in
  ``push_start`` s (default (1.0, 3.0)), horizontal direction uniform on the circle, force
  magnitude uniform in ``push_force`` N (default (0, 30)).
* ``"gaussian"`` — Gaussian CoM-position and ZMP errors of ``sigma`` m (default 0.003) at every
  cycle of a ``window`` s (default 1.5) starting at ``start`` s (default 2.36), with a drawn seed.

Every sampler also accepts ``model``: ``True`` (or a dict of ranges) adds a :class:`ModelVariation`
drawn by :func:`sample_model_variation` after the disturbance (multibody backends only).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from nao_balance_env.core.config import BalanceConfig
from nao_balance_env.core.episodes import EpisodeSpec, GaussianStateErrors, ModelVariation, Push
from nao_balance_env.disturbances.registry import MODEL_KEY, SAMPLER_REGISTRY, register_sampler

__all__ = [
    "DISTURBANCES",
    "MODEL_RANGES",
    "episode_sampler",
    "register_sampler",
    "sample_episode",
    "sample_model_variation",
]

DISTURBANCES = SAMPLER_REGISTRY.names
"""Registered sampler names, in registration order (a live, read-only sequence)."""


def sample_episode(kind: str, rng: np.random.Generator, config: BalanceConfig, **params) -> EpisodeSpec:
    """Draw an :class:`EpisodeSpec` with the sampler ``kind`` (see module docstring) from ``rng``.

    ``params`` are the sampler's keyword parameters, plus ``model``: ``True`` (or a dict of ranges)
    adds a :class:`ModelVariation` drawn by :func:`sample_model_variation` after the disturbance.

    Raises:
        ValueError: unknown sampler (the message lists the known ones) or unknown parameter (the
            message lists the accepted ones); raised before anything is drawn.
    """
    return episode_sampler(kind, config, **params)(rng)


def episode_sampler(kind: str, config: BalanceConfig, **params) -> Callable[[np.random.Generator], EpisodeSpec]:
    """``draw(rng)``: :func:`sample_episode` with its arguments checked once (a vector env draws
    thousands of episodes a second with it). Raises as :func:`sample_episode`."""
    entry = SAMPLER_REGISTRY.get(kind)
    entry.check(params)
    params = dict(params)
    model = params.pop(MODEL_KEY, None)
    draw = entry.draw

    def sample(rng: np.random.Generator) -> EpisodeSpec:
        spec = draw(rng, config, **params)
        if model:
            spec = replace(spec, model=sample_model_variation(rng, model))
        return spec

    return sample


MODEL_RANGES = {
    "link_mass_scale": (0.9, 1.1),
    "torso_mass_scale": (0.9, 1.1),
    "ground_friction": (0.6, 1.0),
    "effort_scale": (0.8, 1.0),
    "com_noise": (0.0, 0.002),
    "com_vel_noise": (0.0, 0.01),
    "zmp_noise": (0.0, 0.005),
}
"""Default uniform ranges of :func:`sample_model_variation` (scales; friction; m, m/s, m)."""


def sample_model_variation(rng: np.random.Generator, ranges=True) -> ModelVariation:
    """A :class:`ModelVariation` drawn uniformly from ``ranges`` (``True``: :data:`MODEL_RANGES`)."""
    r = dict(MODEL_RANGES)
    if isinstance(ranges, dict):
        unknown = sorted(set(ranges) - set(r))
        if unknown:
            raise ValueError(f"unknown model-variation range(s) {unknown}; known: {sorted(r)}")
        r.update(ranges)
    values = {k: float(rng.uniform(*r[k])) for k in MODEL_RANGES}
    return ModelVariation(**values, noise_seed=int(rng.integers(0, 2**31 - 1)))


_UNDISTURBED = EpisodeSpec()


@register_sampler("none")
def _none(rng: np.random.Generator, config: BalanceConfig) -> EpisodeSpec:
    """No disturbance; draws nothing (one shared spec: specs are immutable)."""
    return _UNDISTURBED


@register_sampler("random-push")
def _random_push(
    rng: np.random.Generator,
    config: BalanceConfig,
    push_start=(1.0, 3.0),
    push_force=(0.0, 30.0),
    push_duration=0.1,
) -> EpisodeSpec:
    """One push: draws its start (s), direction (rad), then magnitude (N)."""
    lo, hi = push_start
    f_lo, f_hi = push_force
    duration = float(push_duration)
    start = float(rng.uniform(lo, hi))
    angle = float(rng.uniform(-math.pi, math.pi))
    magnitude = float(rng.uniform(f_lo, f_hi))
    force = (magnitude * math.cos(angle), magnitude * math.sin(angle))
    return EpisodeSpec(pushes=(Push(start=start, duration=duration, force=force),), label="random-push")


@register_sampler("gaussian")
def _gaussian(rng: np.random.Generator, config: BalanceConfig, sigma=0.003, start=2.36, window=1.5) -> EpisodeSpec:
    """Gaussian state errors of ``sigma`` m over ``window`` s from ``start`` s; draws their seed."""
    sigma = float(sigma)
    first = int(round(float(start) / config.dt))
    n_cycles = int(round(float(window) / config.dt))
    seed = int(rng.integers(0, 2**31 - 1))
    g = GaussianStateErrors(first, n_cycles, sigma_com=sigma, sigma_zmp=sigma, seed=seed)
    return EpisodeSpec(gaussian_errors=(g,), label=f"gaussian-{sigma}")
