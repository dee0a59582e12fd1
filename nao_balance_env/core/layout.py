"""Observation and action layouts shared by every backend (``docs/design.md`` §4.3).

All entries are float32 in physical units, positions in the support-foot frame (origin at the
support foot's centre, x forward, y left, m). The layout depends on the configuration only
through the number of listed following steps (:attr:`BalanceConfig.n_following`).

Observation entries:

=========================== ==========================================================
``com_x, com_y``            CoM position (m)
``com_vel_x, com_vel_y``    CoM velocity (m/s)
``zmp_x, zmp_y``            ZMP (m); with the state above, the LIPM state per plane
``zmp_ref_x, zmp_ref_y``    reference ZMP ``p_ref(k)`` of this cycle (m): the ZMP the last
                            action commanded (``p(k-1) + dt u(k-1)``, i.e. before any ZMP
                            error injected at this cycle); the support-foot centre at a step
                            start
``support_side``            +1 left foot supports, -1 right foot
``step_elapsed``            time since the current step began (s)
``step_remaining``          planned remaining time of the current step (s)
``landing_x, landing_y``    planned landing of the swing foot (m)
``landing_nominal_x/_y``    nominal landing of the current step (m)
``step_duration_nominal``   duration of the following steps (s)
``following_<j>_x/_y``      nominal offset of the j-th following step relative to the
                            foot before it (m), j = 1..n_following
``landing_min_x .. max_y``  current step limits on the landing (m)
``step_remaining_min/max``  allowed remaining time of the current step (s)
``polygon_min_x .. max_y``  support polygon bounds (m)
=========================== ==========================================================

Action entries: ``zmp_rate_x, zmp_rate_y`` (m/s, the ZMP rate ``u`` applied this cycle, i.e.
the output of the preview law), ``landing_x, landing_y`` (m), ``step_remaining`` (s, rounded
to whole cycles by the env).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ACTION_NAMES", "action_bounds", "observation_names", "ObsIndex"]

ACTION_NAMES: tuple[str, ...] = ("zmp_rate_x", "zmp_rate_y", "landing_x", "landing_y", "step_remaining")
"""Names of the action entries, in order."""


STATE_NAMES: tuple[str, ...] = (
    "com_x",
    "com_y",
    "com_vel_x",
    "com_vel_y",
    "zmp_x",
    "zmp_y",
    "zmp_ref_x",
    "zmp_ref_y",
)
"""The first observation entries: the LIPM state [c, c_dot, p] and p_ref, (x, y) each."""


def observation_names(n_following: int) -> tuple[str, ...]:
    """Names of the common observation entries, in order (:data:`STATE_NAMES` first)."""
    names = [
        *STATE_NAMES,
        "support_side",
        "step_elapsed",
        "step_remaining",
        "landing_x",
        "landing_y",
        "landing_nominal_x",
        "landing_nominal_y",
        "step_duration_nominal",
    ]
    for j in range(1, n_following + 1):
        names += [f"following_{j}_x", f"following_{j}_y"]
    names += [
        "landing_min_x",
        "landing_max_x",
        "landing_min_y",
        "landing_max_y",
        "step_remaining_min",
        "step_remaining_max",
        "polygon_min_x",
        "polygon_max_x",
        "polygon_min_y",
        "polygon_max_y",
    ]
    return tuple(names)


class ObsIndex:
    """Column indices of named observation groups, for slicing batches ``(n, obs_dim)``.

    Each attribute is an index array with one entry per plane (x, y) where that applies.
    """

    def __init__(self, names) -> None:
        names = list(names)
        pos = {n: i for i, n in enumerate(names)}
        self.names = tuple(names)
        self.dim = len(names)

        def pair(prefix: str) -> np.ndarray:
            return np.array([pos[prefix + "_x"], pos[prefix + "_y"]])

        self.com = pair("com")
        self.com_vel = pair("com_vel")
        self.zmp = pair("zmp")
        self.zmp_ref = pair("zmp_ref")
        self.support_side = pos["support_side"]
        self.step_elapsed = pos["step_elapsed"]
        self.step_remaining = pos["step_remaining"]
        self.landing = pair("landing")
        self.landing_nominal = pair("landing_nominal")
        self.step_duration_nominal = pos["step_duration_nominal"]
        n_following = sum(1 for n in names if n.startswith("following_") and n.endswith("_x"))
        self.n_following = n_following
        # (2, n_following): row per plane
        self.following = np.array([[pos[f"following_{j}_{a}"] for j in range(1, n_following + 1)] for a in ("x", "y")])
        self.landing_min = np.array([pos["landing_min_x"], pos["landing_min_y"]])
        self.landing_max = np.array([pos["landing_max_x"], pos["landing_max_y"]])
        self.step_remaining_min = pos["step_remaining_min"]
        self.step_remaining_max = pos["step_remaining_max"]
        self.polygon_min = np.array([pos["polygon_min_x"], pos["polygon_min_y"]])
        self.polygon_max = np.array([pos["polygon_max_x"], pos["polygon_max_y"]])


def action_bounds(config) -> tuple[np.ndarray, np.ndarray]:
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
