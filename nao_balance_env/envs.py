"""Gymnasium environments: the task layer (observation, reward, termination) on a backend.

``NaoBalanceLIPM-v0`` (:class:`NaoBalanceLIPMEnv`) is the thesis's point-mass robot
(:class:`~nao_balance_env.backends.lipm.LipmBatch` with a batch of one). Physics lives in the
backend; this module turns its step into ``(obs, reward, terminated, truncated, info)``:

* termination: the ZMP leaves the support polygon (the thesis's fall criterion; by default the ZMP
  the control produces, before injected state errors, see ``zmp_check``);
* truncation: only by the ``TimeLimit`` wrapper that ``gym.make`` adds (``max_episode_steps``);
* reward: the sum of the terms in ``info["reward_terms"]`` — ``alive`` (1 per cycle survived),
  ``zmp_margin`` (``w * clip(margin / smallest polygon half-size, -1, 1)``), ``effort``
  (``-w * |u|^2``, u in m/s), ``step_change`` (``-w * |landing - nominal| / step_limit_sagittal``)
  and ``timing_change`` (``-w * |planned step duration - nominal| / nominal``), weights in
  :data:`DEFAULT_REWARD_WEIGHTS`.

Episodes: ``reset(options={"episode": spec})`` replays an :class:`EpisodeSpec` (or its dict /
JSON form); otherwise the env draws one from ``self.np_random`` with its ``disturbance``
sampler (:func:`sample_episode`), so ``reset(seed=s)`` fixes the whole episode.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import numpy as np

from .backends.lipm import LipmBatch
from .config import BalanceConfig
from .episodes import EpisodeFormatError, EpisodeSpec, GaussianStateErrors, ModelVariation, Push
from .gait_state import validate_actions
from .layout import ACTION_NAMES

__all__ = ["BalanceEnv", "NaoBalanceLIPMEnv", "sample_episode", "DISTURBANCES", "DEFAULT_REWARD_WEIGHTS", "as_episode", "action_bounds"]

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "alive": 1.0,
    "zmp_margin": 0.5,
    "effort": 1e-3,
    "step_change": 0.1,
    "timing_change": 0.1,
}
"""Weights of the reward terms (see module docstring)."""

DISTURBANCES = ("none", "random-push", "gaussian")
"""Names of the built-in episode samplers."""


def sample_episode(kind: str, rng: np.random.Generator, config: BalanceConfig, **params) -> EpisodeSpec:
    """Draw an :class:`EpisodeSpec` with the sampler ``kind`` from ``rng``.

    * ``"none"`` — undisturbed.
    * ``"random-push"`` — one push of ``push_duration`` s (default 0.1) starting uniformly in
      ``push_start`` s (default (1.0, 3.0)), horizontal direction uniform on the circle, force
      magnitude uniform in ``push_force`` N (default (0, 30)).
    * ``"gaussian"`` — Gaussian CoM-position and ZMP errors of ``sigma`` m (default 0.003) at every
      cycle of a ``window`` s (default 1.5) starting at ``start`` s (default 2.36), with a drawn seed.

    ``model=True`` (or a dict of ranges) adds a :class:`ModelVariation` drawn by
    :func:`sample_model_variation` (multibody backends only).
    """
    spec = _sample_disturbance(kind, rng, config, **{k: v for k, v in params.items() if k != "model"})
    if params.get("model"):
        spec = replace(spec, model=sample_model_variation(rng, params["model"]))
    return spec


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


def _sample_disturbance(kind: str, rng: np.random.Generator, config: BalanceConfig, **params) -> EpisodeSpec:
    if kind == "none":
        return EpisodeSpec()
    if kind == "random-push":
        lo, hi = params.get("push_start", (1.0, 3.0))
        f_lo, f_hi = params.get("push_force", (0.0, 30.0))
        duration = float(params.get("push_duration", 0.1))
        start = float(rng.uniform(lo, hi))
        angle = float(rng.uniform(-math.pi, math.pi))
        magnitude = float(rng.uniform(f_lo, f_hi))
        force = (magnitude * math.cos(angle), magnitude * math.sin(angle))
        return EpisodeSpec(pushes=(Push(start=start, duration=duration, force=force),), label="random-push")
    if kind == "gaussian":
        sigma = float(params.get("sigma", 0.003))
        start = int(round(float(params.get("start", 2.36)) / config.dt))
        window = int(round(float(params.get("window", 1.5)) / config.dt))
        seed = int(rng.integers(0, 2**31 - 1))
        g = GaussianStateErrors(start, window, sigma_com=sigma, sigma_zmp=sigma, seed=seed)
        return EpisodeSpec(gaussian_errors=(g,), label=f"gaussian-{sigma}")
    raise ValueError(f"unknown disturbance sampler {kind!r}; known: {list(DISTURBANCES)}")


def action_bounds(config: BalanceConfig) -> tuple[np.ndarray, np.ndarray]:
    """Static bounds ``(low, high)`` (float32) of the action space shared by every backend.

    ZMP rates within ``+-zmp_rate_limit`` (m/s), landings within the widest step limits (m),
    remaining step time in ``[dt, step_duration_max]`` (s); the side-dependent limits (no
    crossing) are enforced by clipping in the backend.
    """
    c = config
    lat = c.foot_separation + c.step_limit_lateral
    low = np.array([-c.zmp_rate_limit, -c.zmp_rate_limit, -c.step_limit_sagittal, -lat, c.dt], np.float32)
    high = np.array([c.zmp_rate_limit, c.zmp_rate_limit, c.step_limit_sagittal, lat, c.step_duration_max], np.float32)
    return low, high


def as_episode(value) -> EpisodeSpec:
    """An :class:`EpisodeSpec` from a spec, its dict or its JSON text."""
    if isinstance(value, EpisodeSpec):
        return value
    if isinstance(value, dict):
        return EpisodeSpec.from_dict(value)
    if isinstance(value, str):
        return EpisodeSpec.from_json(value)
    raise EpisodeFormatError(f"options['episode'] must be an EpisodeSpec, dict or JSON string, got {value!r}")


def _make_config(config: BalanceConfig | None, overrides: dict[str, Any]) -> BalanceConfig:
    known = {f.name for f in fields(BalanceConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TypeError(f"unknown keyword argument(s) {unknown}; BalanceConfig fields are {sorted(known)}")
    if config is None:
        return BalanceConfig(**overrides)
    if not isinstance(config, BalanceConfig):
        raise TypeError(f"config must be a BalanceConfig, got {type(config).__name__}")
    if overrides:
        d = config.to_dict()
        d.update(overrides)
        return BalanceConfig(**d)
    return config


class BalanceEnv(gym.Env):
    """Task layer shared by both backends (subclassed by the concrete envs).

    Holds the validated :class:`BalanceConfig`, the spaces (:mod:`nao_balance_env.layout`),
    the episode sampler, the reward terms and the ``reset``/``step`` input checks; a subclass
    supplies the physics through :meth:`_reset_backend` and :meth:`_step_backend`.
    """

    metadata = {"render_modes": [], "render_fps": 100}
    env_id = "NaoBalance"

    def _setup(self, config, config_overrides, disturbance, disturbance_params, reward_weights, default_config=None):
        if default_config and config is None:
            config_overrides = {**default_config, **config_overrides}
        self.config = _make_config(config, config_overrides)
        if disturbance not in DISTURBANCES:
            raise ValueError(f"unknown disturbance sampler {disturbance!r}; known: {list(DISTURBANCES)}")
        self.disturbance = disturbance
        self.disturbance_params = dict(disturbance_params or {})
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        for key, value in (reward_weights or {}).items():
            if key not in weights:
                raise ValueError(f"unknown reward term {key!r}; known: {sorted(weights)}")
            if not math.isfinite(float(value)):
                raise ValueError(f"reward weight {key!r} must be finite, got {value!r}")
            weights[key] = float(value)
        self.reward_weights = weights
        self.action_names = ACTION_NAMES
        c = self.config
        low, high = action_bounds(c)
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)
        self._half = min(c.polygon_x[1] - c.polygon_x[0], c.polygon_y[1] - c.polygon_y[0]) / 2.0
        self.episode: EpisodeSpec | None = None

    def _spec_for_reset(self, options) -> EpisodeSpec:
        options = dict(options or {})
        unknown = sorted(set(options) - {"episode"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: ['episode']")
        if "episode" in options:
            return as_episode(options["episode"])
        return sample_episode(self.disturbance, self.np_random, self.config, **self.disturbance_params)

    def _check_action(self, action) -> np.ndarray:
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float)
        if a.shape != (len(ACTION_NAMES),):
            raise ValueError(f"action must have shape ({len(ACTION_NAMES)},) {ACTION_NAMES}, got {a.shape}")
        return validate_actions(a[None, :], 1)

    def _applied_info(self, u, landing, remaining_cycles, clipped) -> dict:
        """``info`` entries of the action as applied (episode 0 of the backend's arrays): ZMP rate
        (m/s), landing (m), remaining time (s) and which of the three were clipped."""
        return {
            "zmp_rate_applied": u[0].copy(),
            "landing_applied": landing[0].copy(),
            "step_remaining_applied": float(remaining_cycles[0] * self.config.dt),
            "action_clipped": {key: bool(flag[0]) for key, flag in zip(("zmp_rate", "landing", "step_remaining"),
                                                                         clipped, strict=True)},  # fmt: skip
        }

    def _reward(self, terminated: bool, margin: float, u, landing, nominal, planned_duration: float):
        """Reward and its terms (see module docstring)."""
        c = self.config
        w = self.reward_weights
        ux, uy = float(u[0]), float(u[1])
        dm = math.hypot(float(landing[0]) - float(nominal[0]), float(landing[1]) - float(nominal[1]))
        terms = {
            "alive": 0.0 if terminated else w["alive"],
            "zmp_margin": w["zmp_margin"] * min(max(margin / self._half, -1.0), 1.0),
            "effort": -w["effort"] * (ux * ux + uy * uy),
            "step_change": -w["step_change"] * dm / c.step_limit_sagittal,
            "timing_change": -w["timing_change"] * abs(planned_duration - c.step_duration) / c.step_duration,
        }
        return float(sum(terms.values())), terms

    def episode_json(self) -> str:
        """JSON of the current episode's spec."""
        if self.episode is None:
            raise RuntimeError("no episode yet: call reset()")
        return json.dumps(self.episode.to_dict())


class NaoBalanceLIPMEnv(BalanceEnv):
    """The thesis's point-mass walking robot (Sec. 5.1) at 10 ms per step.

    Args:
        config: a :class:`BalanceConfig` (default: the thesis's robot); any of its fields may
            also be given directly as keyword arguments, e.g. ``step_limit_sagittal=0.09``.
        disturbance: episode sampler used when ``reset`` gets no explicit episode
            (:data:`DISTURBANCES`); ``disturbance_params`` are passed to :func:`sample_episode`.
        reward_weights: overrides of :data:`DEFAULT_REWARD_WEIGHTS`.
        render_mode: not supported by this backend (``None`` only).
        zmp_check: which ZMP the fall criterion judges, ``"controlled"`` (the ZMP the control
            produces, before injected state errors; default) or ``"disturbed"`` (after them);
            see :mod:`nao_balance_env.backends.lipm`.
    """

    def __init__(
        self,
        config: BalanceConfig | None = None,
        disturbance: str = "none",
        disturbance_params: dict | None = None,
        reward_weights: dict[str, float] | None = None,
        render_mode: str | None = None,
        zmp_check: str = "controlled",
        **config_overrides,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported by NaoBalanceLIPM-v0 (use None)")
        self._setup(config, config_overrides, disturbance, disturbance_params, reward_weights)
        self.render_mode = None
        self.backend = LipmBatch(self.config, zmp_check=zmp_check)
        self.obs_names = self.backend.obs_names
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(self.obs_names),), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: ``options["episode"]`` if given, else one drawn from ``np_random``."""
        super().reset(seed=seed)
        spec = self._spec_for_reset(options)
        self.episode = spec
        self.backend.reset([spec])
        return self.backend.observe()[0], {"episode": spec, "time": 0.0}

    def step(self, action):
        """Apply one action ``(zmp_rate_x, zmp_rate_y, landing_x, landing_y, step_remaining)``."""
        a = self._check_action(action)
        elapsed = int(self.backend.elapsed[0])
        nominal = self.backend.nominal_landing()[0]
        res = self.backend.step(a)
        c = self.config
        terminated = not bool(res.inside[0])
        planned = (elapsed + int(res.remaining_cycles[0])) * c.dt
        reward, terms = self._reward(terminated, float(res.margin[0]), res.u[0], res.landing[0], nominal, planned)
        obs = self.backend.observe()[0]
        info = {
            "time": self.backend.time,
            "zmp": res.zmp[0].copy(),
            "zmp_margin": float(res.margin[0]),
            "reward_terms": terms,
            **self._applied_info(res.u, res.landing, res.remaining_cycles,
                                 (res.u_clipped, res.landing_clipped, res.remaining_clipped)),  # fmt: skip
            "touchdown": bool(res.touchdown[0]),
            "push_force": res.push_force[0].copy(),
            "state_error": res.state_error[0].copy(),
            "fall_reason": "zmp_outside_support_polygon" if terminated else None,
        }
        return obs, reward, terminated, False, info
