"""PyBullet Nao H25 with a ZMP preview-control walking engine and sensing.

:class:`NaoBulletBackend` owns one PyBullet ``DIRECT`` client (several can live in one
process; every call passes its ``physicsClientId``). One :meth:`~NaoBulletBackend.step` is one
10 ms control cycle driven by the env action of ``DESIGN.md`` §5::

    action = [u_x, u_y, landing_x, landing_y, remaining_time]

``u`` is the ZMP rate per plane (m/s), ``landing`` the swing foot's touchdown position relative
to the support foot (m, x forward, y left; feet are parallel, yaw 0), ``remaining_time`` the
time left in the current step (s) counted from the start of this cycle. A value of at most
1.5 cycles means the swing foot lands at the end of this cycle; support switches instantly
(no double support, as in the thesis).

Per cycle the engine

1. forms the estimated LIPM state ``x_hat = x_d + L (x_meas - x_d)`` per plane (``L`` is
   :attr:`BulletConfig.state_feedback`, default 0.1 on CoM and CoM velocity, 0 on the CoP;
   measured CoM, CoM velocity and CoP), so pushes reach the planner's observation,
2. advances the desired state ``x_d(k+1) = A x_hat(k) + B u`` (exact LIPM discretisation of
   :mod:`nao_balance_env.lipm`),
3. re-plans the swing foot (:class:`~.swing.SwingTrajectory`) to the landing point,
4. finds the torso position whose full-body CoM (FK of the model, legs from IK) equals the
   desired CoM at the constant height ``com_height`` (fixed-point iteration warm-started
   from the previous cycle), torso upright, feet flat,
5. solves the analytic leg IK, limits the joint speed to the Nao's velocity limits, and
6. runs ``substeps`` physics steps with position-controlled joints (effort limits as maximum
   motor forces) along a cubic Hermite path of the joint targets over the cycle (each substep's
   servo gets the path's position at the substep start and its mean velocity over the
   substep), then senses.

Physics: Bullet's multibody with the MLCP (Dantzig) constraint solver at 3.33 ms, see
:class:`BulletConfig` for the measurements behind these defaults. The ground is a static box
(:data:`GROUND_HALF_EXTENT`); by default every robot link keeps its collision shape (the balls
of :mod:`nao_balance_env.bullet_env` hit the body; ``body_collision=False``: feet only),
self-collision is off.

Frames: "world" is PyBullet's; the ground is ``z = 0``. Quantities named ``*_support`` are in
the support-foot frame (origin at the support foot centre, axes parallel to world).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from ...lipm import preview_gains
from .kinematics import FOOT_OFFSET, Kinematics
from .model import (
    HELD_UPPER_BODY_ANGLES,
    LEG_JOINTS,
    RIGID_UPPER_SOLES_URDF_PATH,
    RIGID_UPPER_URDF_PATH,
    URDF_PATH,
    load_model,
)
from .swing import SwingTrajectory

__all__ = ["LEFT", "RIGHT", "BulletConfig", "NaoBulletBackend"]

LEFT = 1
"""Support-side code of the left foot (same as :mod:`nao_balance_env.config`)."""
RIGHT = -1
"""Support-side code of the right foot."""

_SIDE_NAME = {LEFT: "left", RIGHT: "right"}

GROUND_HALF_EXTENT = 50.0
"""Half side length (m) of the square ground box (top face z = 0, centred on the origin)."""

_SOLVER_TYPES = {"dantzig": p.CONSTRAINT_SOLVER_LCP_DANTZIG, "pgs": p.CONSTRAINT_SOLVER_LCP_SI}


@contextmanager
def _quiet_c_stdout(active: bool = True):
    """Silence C-level writes to file descriptor 1 (PyBullet's printf of a solver switch)."""
    if not active:
        yield
        return
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no usable fd 1: nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        try:
            ctypes.CDLL(None).fflush(None)  # the C stdio buffer goes to /dev/null, not later to fd 1
        except (OSError, AttributeError, TypeError):
            pass
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _quintic(x0: float, v0: float, a0: float, xf: float, t_final: float, t: float, den: tuple, tp: tuple):
    """Scalar :func:`~.swing.quintic_step` (same formulas and operation order, Python floats).

    ``den = (2 T^3, 2 T^4, 2 T^5)`` for ``T = t_final`` and ``tp = (t^3, t^4, t^5)`` are passed
    in, computed once for the axes that share them.
    """
    if t >= t_final - 1e-12:
        return xf, 0.0, 0.0
    T = t_final
    h = xf - x0
    c3 = (20 * h - 12 * v0 * T - 3 * a0 * T * T) / den[0]
    c4 = (-30 * h + 16 * v0 * T + 3 * a0 * T * T) / den[1]
    c5 = (12 * h - 6 * v0 * T - a0 * T * T) / den[2]
    t3, t4, t5 = tp
    x = x0 + v0 * t + 0.5 * a0 * t * t + c3 * t3 + c4 * t4 + c5 * t5
    v = v0 + a0 * t + 3 * c3 * t * t + 4 * c4 * t3 + 5 * c5 * t4
    a = a0 + 6 * c3 * t + 12 * c4 * t * t + 20 * c5 * t3
    return x, v, a


class _ScalarSwing(SwingTrajectory):
    """:class:`~.swing.SwingTrajectory` with :meth:`advance` in scalar math (the engine's hot path).

    Same trajectory (formulas and operation order of ``swing.py``); about 10x cheaper than the
    numpy version on 2- and 1-element arrays (100 us -> ~10 us per cycle, measured). The state
    is kept as float tuples; :attr:`vel` and :attr:`acc` are arrays built on access.
    """

    def __init__(self, start, swing_height: float):
        self._tp = (None, ())
        super().__init__(start, swing_height)
        self._p = tuple(self.pos.tolist())

    @property
    def vel(self) -> np.ndarray:
        return np.array(self._v)

    @vel.setter
    def vel(self, value) -> None:
        self._v = tuple(np.asarray(value, dtype=float).tolist())

    @property
    def acc(self) -> np.ndarray:
        return np.array(self._a)

    @acc.setter
    def acc(self, value) -> None:
        self._a = tuple(np.asarray(value, dtype=float).tolist())

    def advance(self, target_xy, remaining: float, dt: float) -> np.ndarray:
        remaining = max(float(remaining), dt)
        if self._tp[0] != dt:
            self._tp = (dt, (dt**3, dt**4, dt**5))
        tp = self._tp[1]
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = self._p, self._v, self._a
        tx, ty = float(target_xy[0]), float(target_xy[1])
        den = (2 * remaining**3, 2 * remaining**4, 2 * remaining**5)
        x, vx, ax = _quintic(px, vx, ax, tx, remaining, dt, den, tp)
        y, vy, ay = _quintic(py, vy, ay, ty, remaining, dt, den, tp)
        t_apex = 0.5 * (self.elapsed + remaining) - self.elapsed
        if not self._descending and t_apex > 0.5 * dt:
            den = (2 * t_apex**3, 2 * t_apex**4, 2 * t_apex**5)
            z, vz, az = _quintic(pz, vz, az, self.ground_z + self.swing_height, t_apex, dt, den, tp)
            if t_apex <= 1.5 * dt:
                self._descending = True
        else:
            self._descending = True
            z, vz, az = _quintic(pz, vz, az, self.ground_z, remaining, dt, den, tp)
        self._p, self._v, self._a = (x, y, z), (vx, vy, vz), (ax, ay, az)
        self.pos = np.array(self._p)
        self.elapsed += dt
        return self.pos


@dataclass(frozen=True)
class BulletConfig:
    """Static configuration of the PyBullet Nao and its walking engine (SI units).

    Attributes:
        dt: control cycle (s).
        substeps: physics steps per control cycle (physics step ``dt / substeps``). Default 3
            (3.33 ms), with ``solver="dantzig"`` and the merged rigid upper body
            (:data:`~.model.RIGID_UPPER_URDF_PATH`). Measured on the 2-core VM (timings vary by
            +-30 % from run to run), nominal 30 mm/step walk: ``stepSimulation`` 0.26-0.47 ms
            per cycle; :meth:`NaoBulletBackend.step` costs 1.36-1.43x that (0.1-0.17 ms of
            Python and other PyBullet calls per cycle), the engine with the nominal plan
            0.38-0.59 ms per cycle in a lean loop (17-26x real time per core; was 8 PGS
            substeps: 2.3 ms raw, 3.1 ms, 3.2x). 60 s walks: ZMP (CoP)
            - reference RMS x/y forward 14.4/16.6 mm, in place 3.3/16.5 mm (was 15.9/20.1 and
            8.3/28.1), CoM RMS 0.30/0.33 and 0.10/0.34 mm (was 0.47/0.49, 0.24/0.63), sole tilt
            0.03 deg (was 0.14), slide 0.02 mm/step (was 0.03-0.12); fall / no fall after 16
            torso pushes as with the 1 kHz references (10 substeps, Dantzig and the former PGS x
            50). 2 substeps (5 ms) walk as well (ZMP RMS 11.4/18.8, 3.5/18.8 mm) but fail the
            env's physics checks (the ball pendulum loses > 1 % energy, the free-floating
            momentum test gets a 0.017 N s spurious z impulse); 4 substeps give ZMP x 20.8 mm
            forward. The former limit of 1.25 ms belonged to the PGS solver: with 30 iterations
            it does not converge on this chain (joint errors of 5-20 mrad at 2.5-5 ms, the
            swing foot sags and strikes one cycle early), so its quality fell with every longer
            step; with the exact solver the step is limited by integration accuracy instead.
        solver_iterations: PyBullet constraint-solver iterations per physics step (used by
            ``solver="pgs"``, and by the Dantzig solver only as its fallback).
        solver: ``"dantzig"`` (default): Bullet's MLCP solver with the Dantzig pivoting method,
            an exact solution of each step's constraint problem (joint servos, contacts,
            limits), deterministic; ~0.14 ms per 3.33 ms step here (with the former 24-link
            model 0.2 ms, vs 0.27 ms for 30 PGS iterations). ``"pgs"``: Bullet's iterative
            sequential-impulse solver (PyBullet's default; the former engine default), whose
            residual compliance
            depends on iterations and step: a 0.8 N s torso push moved the body about twice as
            far with 8 x 30 PGS as with the exact solution (whose response does not change
            from 1 ms to 3.33 ms steps). Joint servos with the exact solver hold their
            velocity targets up to the effort limits (no solver compliance).
        global_cfm: PyBullet ``globalCFM``, constraint-force mixing added to every constraint
            row (regularises the MLCP; default 1e-5, the middle of the good range). Scanned at
            3.33 ms (10 s walks): 1e-6 to 1e-4 walk alike (ZMP RMS within 1.5 mm, CoM RMS
            0.30-0.39 mm); with 0 the Dantzig solve keeps failing and Bullet falls back to PGS
            (ZMP RMS 24/33 mm forward); 1e-3 softens servos and contacts (CoM RMS 0.9 mm).
        com_height: constant CoM height above the ground (m), the LIPM ``z_h``.
        gravity: gravitational acceleration (m/s^2).
        swing_height: apex of the swing sole above the ground (m).
        landing_lead: cycles before the end of the step at which the swing sole reaches the
            ground (0: at the end of the touchdown cycle). By the shared timing convention
            (:mod:`nao_balance_env.backends.lipm`) the ZMP of the touchdown sample is still on
            the old foot and the preview law moves it to the new foot during the first cycle
            of the new step, so the new foot need only be down at the end of the touchdown
            cycle; landing earlier lets the (slightly sagging) swing foot strike the ground one
            cycle before the switch, which costs more CoP error than it saves (measured).
        lift_delay: cycles at the start of a step during which the new swing foot (the old
            support foot) is held on the ground while the ZMP moves across (0: it lifts at
            once, following its minimum-jerk profile, which barely leaves the ground in the
            first cycle; 1 measured worse: the held foot keeps load one cycle longer).
        state_feedback: observer gains ``L = (L_c, L_v, L_p)`` per state component: the
            estimate is ``x_hat = x_pred + L (y - x_pred)`` with the prediction ``x_pred =
            A x_hat + B u`` (the desired state) and the measurement ``y`` = measured CoM, CoM
            velocity and CoP (0: prediction only, pushes are invisible to a planner; 1:
            measured only). Default ``(0.1, 0.1, 0)``: a modest steady-state (Luenberger /
            Kalman-style) gain on the CoM and its velocity. It makes a push visible to the
            planner within a few cycles and lets the preview law act on the real CoM, which
            also removes most of the mid-step multibody CoP pattern; gains of 0.3 and more
            make the closed loop through the joint servos oscillate and the robot fall.
            The CoP is not fed back by default: it differs from the LIPM ZMP by the multibody
            terms and the contact transients at the support switch (tens of mm).
        com_iterations: full-body CoM correction iterations per cycle (warm-started).
        dynamics_filter: EXPERIMENTAL, off by default. If True, correct the commanded CoM so
            that the ZMP of the commanded multibody motion (not only of the LIPM) follows the
            desired ZMP (Kajita et al. 2003 "dynamics filter", causal form: see
            :meth:`NaoBulletBackend._dynamics_correction`). It cancels the model error mid-step,
            but the offset kinks at support switches (amplified by ``z/(g dt^2)`` ~ 260) and the
            measured CoP gets worse there; forward walking fell after 5 s in a 60 s test.
        dynamics_filter_height: pendulum height (m) used to turn the predicted multibody-ZMP
            error into a CoM correction (the correction moves mostly the torso, whose CoM is
            higher than the whole-body CoM).
        dynamics_filter_horizon: cycles of past and of predicted future error weighed by the
            correction kernel.
        joint_time_constant: time constant (s) of the joint position servo; PyBullet's
            ``positionGain`` is ``physics_dt / joint_time_constant`` so the servo does not
            change with ``substeps``.
        velocity_gain: PyBullet ``velocityGain`` (weight of the target-velocity feedforward).
        rigid_upper_body: if True, head and arms are fixed joints at the held angles
            (:data:`~.model.RIGID_UPPER_URDF_PATH`, faster); else all 24 joints are motors.
        body_collision: if True (default), every link has its collision shape (balls of the
            env's ball-hit disturbances hit the body); False loads
            :data:`~.model.RIGID_UPPER_SOLES_URDF_PATH` (rigid upper body only), where only
            the feet collide: the same walk (identical 10 s figures) with ~13 % cheaper
            physics (0.36 instead of 0.41 ms per cycle, measured), but nothing can hit the body
            and a fallen robot sinks through the ground (the fall is detected before, from the
            torso height and tilt). Self-collision is off in both cases.
        effort_scale: multiplies the Nao's joint effort limits (1: the data's values).
        ground_friction: lateral friction of the ground (the sole's is in the URDF).
        contact_stiffness, contact_damping: sole contact stiffness (N/m) and damping (N s/m)
            per contact point, modelling the rubber sole; 0 keeps Bullet's rigid contact.
            Only effective with ``solver="pgs"``: the Dantzig (MLCP) solver ignores them
            (identical walks measured for 5e3/50 to 2e5/1000).
        com_noise, com_vel_noise, zmp_noise: standard deviations of the Gaussian sensor noise
            added to the measured CoM (m), CoM velocity (m/s) and ZMP (m) when a generator is
            given to :meth:`NaoBulletBackend.reset`.
        sensor_delay: delay of the measurements in control cycles (0: none).
        fall_height: a torso frame below this height (m) counts as a fall.
        fall_tilt: a torso tilt above this angle from vertical (rad) counts as a fall.
    """

    dt: float = 0.01
    substeps: int = 3
    solver_iterations: int = 30
    solver: str = "dantzig"
    global_cfm: float = 1e-5
    com_height: float = 0.255
    gravity: float = 9.81
    swing_height: float = 0.015
    landing_lead: int = 0
    lift_delay: int = 0
    state_feedback: tuple = (0.1, 0.1, 0.0)
    com_iterations: int = 1
    dynamics_filter: bool = False
    dynamics_filter_height: float = 0.255
    dynamics_filter_horizon: int = 50
    joint_time_constant: float = 0.02
    velocity_gain: float = 1.0
    rigid_upper_body: bool = True
    body_collision: bool = True
    effort_scale: float = 1.0
    ground_friction: float = 1.0
    contact_stiffness: float = 0.0
    contact_damping: float = 0.0
    com_noise: float = 0.0
    com_vel_noise: float = 0.0
    zmp_noise: float = 0.0
    sensor_delay: int = 0
    fall_height: float = 0.2
    fall_tilt: float = 0.6

    def __post_init__(self):
        for name in ("dt", "com_height", "gravity", "fall_height", "fall_tilt", "joint_time_constant",
                     "dynamics_filter_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"BulletConfig.{name} must be a finite positive number, got {v!r}")
        for name in ("substeps", "solver_iterations", "com_iterations", "dynamics_filter_horizon"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"BulletConfig.{name} must be an integer >= 1, got {v!r}")
        for name in ("landing_lead", "lift_delay"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"BulletConfig.{name} must be an integer >= 0, got {v!r}")
        if int(self.sensor_delay) != self.sensor_delay or self.sensor_delay < 0:
            raise ValueError(f"BulletConfig.sensor_delay must be an integer >= 0, got {self.sensor_delay!r}")
        if not self.body_collision and not self.rigid_upper_body:
            raise ValueError("BulletConfig.body_collision=False needs rigid_upper_body=True (foot-only URDF)")
        if self.solver not in _SOLVER_TYPES:
            raise ValueError(f"BulletConfig.solver must be one of {sorted(_SOLVER_TYPES)}, got {self.solver!r}")
        if not (isinstance(self.global_cfm, (int, float)) and math.isfinite(self.global_cfm) and self.global_cfm >= 0):
            raise ValueError(f"BulletConfig.global_cfm must be a finite number >= 0, got {self.global_cfm!r}")
        if len(self.state_feedback) != 3 or not all(0.0 <= float(v) <= 1.0 for v in self.state_feedback):
            raise ValueError(f"BulletConfig.state_feedback must be three gains in [0, 1], got {self.state_feedback!r}")
        for name in ("contact_stiffness", "contact_damping", "effort_scale", "swing_height", "com_noise", "com_vel_noise", "zmp_noise", "ground_friction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"BulletConfig.{name} must be a finite number >= 0, got {v!r}")

    @property
    def physics_dt(self) -> float:
        """Physics time step (s)."""
        return self.dt / self.substeps

    @property
    def position_gain(self) -> float:
        """PyBullet ``positionGain`` of the joint motors (dimensionless, per physics step)."""
        return min(1.0, self.physics_dt / self.joint_time_constant)


@dataclass(slots=True)
class _Measurement:
    com: np.ndarray
    com_vel: np.ndarray
    zmp: np.ndarray | None
    contact: dict = field(default_factory=dict)
    planar: tuple = ()  # (com x, y, com_vel x, y, zmp x, y) as floats for the estimator; zmp None in the air

    def __post_init__(self):
        if not self.planar:
            z = (None, None) if self.zmp is None else tuple(self.zmp.tolist())
            self.planar = (*self.com[:2].tolist(), *self.com_vel[:2].tolist(), *z)


class NaoBulletBackend:
    """A simulated Nao H25 in PyBullet walking on ZMP preview control.

    Args:
        config: :class:`BulletConfig` (default values if omitted).
        gui: connect a PyBullet ``GUI`` client (a window; one per process, needs a display)
            instead of ``DIRECT``; the physics is the same.

    Named quantities (world frame unless stated): :attr:`com`, :attr:`com_vel`, :attr:`zmp`,
    :attr:`support_side`, :attr:`support_foot_position`, :attr:`foot_poses`,
    :attr:`lipm_state` (estimate, per plane), :attr:`desired_state`, :attr:`torso_pose`,
    :attr:`fallen`, :attr:`time`.
    """

    def __init__(self, config: BulletConfig | None = None, gui: bool = False):
        self.config = config or BulletConfig()
        self.gui = bool(gui)
        self.kin = Kinematics(upper_body_angles=HELD_UPPER_BODY_ANGLES)
        self.gains = preview_gains(dt=self.config.dt, com_height=self.config.com_height, gravity=self.config.gravity)
        self._A = np.asarray(self.gains.A)
        self._B = np.asarray(self.gains.B)
        self._A_rows = tuple(tuple(float(v) for v in row) for row in self._A)
        self._B_vec = tuple(float(v) for v in self._B)
        self._dyn_kernel = self._make_dyn_kernel()
        try:
            self.client = p.connect(p.GUI if self.gui else p.DIRECT)
        except p.error as exc:  # e.g. a second GUI in one process
            raise RuntimeError(f"could not connect a PyBullet {'GUI' if self.gui else 'DIRECT'} client: {exc}") from exc
        if self.client < 0:
            raise RuntimeError(
                "could not connect a PyBullet " + ("GUI client (only one GUI per process)" if self.gui else "DIRECT client")
            )
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=self.client)
        self.robot = -1
        self.ground = -1
        self._rng = None
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self.client is not None and self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass
        self.client = -1

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def _build_world(self) -> None:
        cid = self.client
        cfg = self.config
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -cfg.gravity, physicsClientId=cid)
        solver = _SOLVER_TYPES[cfg.solver]
        with _quiet_c_stdout(solver != p.CONSTRAINT_SOLVER_LCP_SI):  # PyBullet printf()s the switch
            p.setPhysicsEngineParameter(
                fixedTimeStep=cfg.physics_dt,
                numSolverIterations=cfg.solver_iterations,
                numSubSteps=0,
                deterministicOverlappingPairs=1,
                constraintSolverType=solver,
                globalCFM=cfg.global_cfm,
                physicsClientId=cid,
            )
        # ground: a static box whose top face is z = 0 (box-box contact; its bounding box does
        # not overlap the upper links, unlike an infinite plane's)
        he = GROUND_HALF_EXTENT
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[he, he, 0.5], physicsClientId=cid)
        self.ground = p.createMultiBody(0, box, basePosition=[0, 0, -0.5], physicsClientId=cid)
        p.changeDynamics(self.ground, -1, lateralFriction=cfg.ground_friction, physicsClientId=cid)
        if cfg.rigid_upper_body:
            path = RIGID_UPPER_URDF_PATH if cfg.body_collision else RIGID_UPPER_SOLES_URDF_PATH
        else:
            path = URDF_PATH
        self.robot = p.loadURDF(
            str(path), [0, 0, 0.5], flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
        )
        rid = self.robot
        n = p.getNumJoints(rid, physicsClientId=cid)
        self._n_links = n
        self._joint_index = {}
        self._link_index = {}
        for i in range(n):
            info = p.getJointInfo(rid, i, physicsClientId=cid)
            self._joint_index[info[1].decode()] = i
            self._link_index[info[12].decode()] = i
        self._leg_idx = {s: [self._joint_index[nm] for nm in LEG_JOINTS[s]] for s in ("left", "right")}
        self._leg_all = self._leg_idx["left"] + self._leg_idx["right"]
        self._foot_link = {LEFT: self._link_index["l_ankle"], RIGHT: self._link_index["r_ankle"]}
        model = load_model()
        self._effort = cfg.effort_scale * np.array(
            [model.joint(nm).effort for nm in LEG_JOINTS["left"] + LEG_JOINTS["right"]]
        )
        self._vmax = np.array([model.joint(nm).velocity for nm in LEG_JOINTS["left"] + LEG_JOINTS["right"]])
        self._lower = np.concatenate([self.kin.legs["left"].lower, self.kin.legs["right"].lower])
        self._upper = np.concatenate([self.kin.legs["left"].upper, self.kin.legs["right"].upper])
        masses = [p.getDynamicsInfo(rid, -1, physicsClientId=cid)[0]]
        for i in range(n):
            masses.append(p.getDynamicsInfo(rid, i, physicsClientId=cid)[0])
            p.changeDynamics(rid, i, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
        p.changeDynamics(rid, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
        # PyBullet's maxJointVelocity is one value per multibody (btMultiBody::
        # setMaxCoordinateVelocity), whichever link it is set on: use the fastest joint's limit
        # as a safety clamp; the per-joint velocity limits are applied to the commands.
        vmax_all = max(
            float(p.getJointInfo(rid, i, physicsClientId=cid)[11]) for i in range(n)
            if p.getJointInfo(rid, i, physicsClientId=cid)[2] == p.JOINT_REVOLUTE
        )
        p.changeDynamics(rid, -1, maxJointVelocity=vmax_all, physicsClientId=cid)
        if cfg.contact_stiffness > 0:
            for li in self._foot_link.values():
                p.changeDynamics(
                    rid, li, contactStiffness=cfg.contact_stiffness, contactDamping=cfg.contact_damping,
                    physicsClientId=cid,
                )
        n_leg = len(self._leg_all)
        self._forces = self._effort.tolist()
        self._kp = [cfg.position_gain] * n_leg
        self._kd = [cfg.velocity_gain] * n_leg
        self._vmax_dt = self._vmax * cfg.dt
        # cubic Hermite over the cycle, sampled at the substep starts t_i = i / substeps: the
        # servo of substep i gets the target position at its start and the mean target velocity
        # over it ((P_{i+1} - P_i) / h), so a servo that tracks exactly stays on the path (a
        # target at the substep's end would make it lead by one physics step)
        ns, dt = cfg.substeps, cfg.dt
        t = np.arange(ns + 1) / ns
        hb = np.stack([2 * t**3 - 3 * t**2 + 1, (t**3 - 2 * t**2 + t) * dt, -2 * t**3 + 3 * t**2, (t**3 - t**2) * dt],
                      axis=1)  # fmt: skip
        basis = np.vstack([hb[:-1], (hb[1:] - hb[:-1]) / cfg.physics_dt])  # (2 ns, 4) on (q0, v0, q1, v1)
        # the end velocity v1 = (1.5 q1 - 2 q0 + 0.5 q_prev) / dt (second-order backward
        # difference; targets are C1 across cycles) folded in: rows on (q0, v0, q1, q_prev), the
        # last row gives v1 itself
        v1_row = np.array([-2.0 / dt, 0.0, 1.5 / dt, 0.5 / dt])
        w = np.zeros((4, 4))
        w[0, 0] = w[1, 1] = w[2, 2] = 1.0
        w[3] = v1_row
        self._hermite_basis = np.vstack([basis @ w, v1_row])  # (2 ns + 1, 4)
        self._masses = np.array(masses)
        self._mass = float(self._masses.sum())
        dyn = p.getDynamicsInfo(rid, -1, physicsClientId=cid)
        self._base_local_inv = p.invertTransform(dyn[3], dyn[4])
        self._base_local = (dyn[3], dyn[4])
        # links welded to the torso (fixed joints up to the base) move with the base frame: their
        # mass moment is one constant vector in the base (inertial) frame; only the others are read
        parent_rigid = {-1: True}
        rigid = []
        for i in range(n):
            info = p.getJointInfo(rid, i, physicsClientId=cid)
            parent_rigid[i] = info[2] == p.JOINT_FIXED and parent_rigid[info[16]]
            if parent_rigid[i]:
                rigid.append(i)
        self._moving_links = [i for i in range(n) if not parent_rigid[i]]
        self._moving_masses = [float(masses[i + 1]) for i in self._moving_links]
        bpos, born = p.getBasePositionAndOrientation(rid, physicsClientId=cid)
        rb = np.array(p.getMatrixFromQuaternion(born)).reshape(3, 3)
        moment = np.zeros(3)
        for i in rigid:
            pos_i = np.array(p.getLinkState(rid, i, computeForwardKinematics=1, physicsClientId=cid)[0])
            moment += masses[i + 1] * (rb.T @ (pos_i - np.array(bpos)))
        self._rigid_mass = float(masses[0] + sum(masses[i + 1] for i in rigid))
        self._rigid_moment = tuple(float(v) for v in moment)  # kg m about the base CoM, base frame
        self._foot_slot = {side: self._moving_links.index(li) for side, li in self._foot_link.items()}
        self._foot_offset = tuple(float(v) for v in FOOT_OFFSET)
        self._upper_motors = [
            (self._joint_index[nm], ang, model.joint(nm).effort)
            for nm, ang in HELD_UPPER_BODY_ANGLES.items()
            if nm in self._joint_index  # (merged away in the rigid-upper-body URDFs)
            and p.getJointInfo(rid, self._joint_index[nm], physicsClientId=cid)[2] == p.JOINT_REVOLUTE
        ]

    def reset(
        self,
        support_side: int = RIGHT,
        lipm_state=None,
        support_foot=(0.0, -0.05),
        swing_foot=None,
        rng: np.random.Generator | None = None,
    ) -> None:
        """Full reset (``resetSimulation`` and reload: bit-identical replays).

        Args:
            support_side: :data:`LEFT` or :data:`RIGHT`, support foot of the first step.
            lipm_state: (2, 3) initial ``[c, c_dot, p]`` per plane (x, y) in world (m, m/s, m);
                default: at rest with CoM and ZMP midway between the feet.
            support_foot: (x, y) world position of the support foot centre (m).
            swing_foot: (x, y) of the other foot (default: 0.10 m beside the support foot).
            rng: numpy Generator for the sensor noise (None: noise-free).
        """
        if support_side not in (LEFT, RIGHT):
            raise ValueError(f"support_side must be LEFT (1) or RIGHT (-1), got {support_side!r}")
        cfg = self.config
        self._build_world()
        self._rng = rng
        sup = np.array([float(support_foot[0]), float(support_foot[1]), 0.0])
        if swing_foot is None:
            sw = sup + np.array([0.0, 0.10 if support_side == RIGHT else -0.10, 0.0])
        else:
            sw = np.array([float(swing_foot[0]), float(swing_foot[1]), 0.0])
        if lipm_state is None:
            mid = 0.5 * (sup[:2] + sw[:2])
            lipm_state = np.array([[mid[0], 0.0, mid[0]], [mid[1], 0.0, mid[1]]])
        x = np.array(lipm_state, dtype=float)
        if x.shape != (2, 3) or not np.all(np.isfinite(x)):
            raise ValueError(f"lipm_state must be a finite (2, 3) array, got {np.shape(lipm_state)}")
        self.support_side = support_side
        self._support_pos = sup
        self._feet_world = {support_side: sup.copy(), -support_side: sw.copy()}
        self._swing = _ScalarSwing(sw, cfg.swing_height)
        # LIPM states as ((c, c_dot, p) x, (c, c_dot, p) y) float tuples (scalar math in step())
        self._x_des = tuple(map(tuple, x.tolist()))
        self._x_hat = self._x_des
        self.time = 0.0
        self.step_index = 0
        self.cycle = 0
        self.ik_clipped = 0
        self.fallen = False
        self._delay = deque(maxlen=cfg.sensor_delay + 1)
        self._push = None
        # posture: torso position from the CoM, then joint angles and velocities
        com = np.array([x[0, 0], x[1, 0], cfg.com_height])
        self._com_offset = tuple(self.kin.com_from_legs(np.zeros(6), np.zeros(6)))
        torso, q = self._solve_posture(com, self._feet_world, iterations=8)
        vel = np.array([x[0, 1], x[1, 1], 0.0])
        eps = 1e-4
        torso2, q2 = self._solve_posture(com + vel * eps, self._feet_world, iterations=8)
        qd = (q2 - q) / eps
        cid, rid = self.client, self.robot
        self._set_torso(torso, vel)
        for j, (qi, qdi) in zip(self._leg_all, zip(q, qd, strict=True), strict=True):
            p.resetJointState(rid, j, float(qi), float(qdi), physicsClientId=cid)
        for j, ang, eff in self._upper_motors:
            p.resetJointState(rid, j, float(ang), 0.0, physicsClientId=cid)
            p.setJointMotorControl2(
                rid, j, p.POSITION_CONTROL, targetPosition=float(ang), force=float(eff),
                positionGain=cfg.position_gain, velocityGain=cfg.velocity_gain, physicsClientId=cid,
            )
        self._q_cmd = q.copy()
        self._q_prev = q - qd * cfg.dt
        self._qd_cmd = qd.copy()
        self._command(q, qd)
        self._torso_cmd = torso
        pts = self._world_points(torso, q)
        self._dyn_pts = [pts, pts]  # commanded mass points at the previous and current time
        self._dc = [np.zeros(2), np.zeros(2)]  # CoM correction at the previous and current time
        self._dyn_past = deque([np.zeros(2)] * cfg.dynamics_filter_horizon, maxlen=cfg.dynamics_filter_horizon)
        self._dyn_step = []  # side-normalised error per phase of the current step
        self._dyn_last = []  # ... of the last completed step (the prediction of the next ones)
        self._phase = 0
        self._dyn_warm = 1
        self._com_offset_unc = self._com_offset
        self._measure()
        self._x_hat = self._estimate()

    # ------------------------------------------------------------------ kinematics
    def _set_torso(self, torso_pos, lin_vel) -> None:
        pos, orn = p.multiplyTransforms(list(torso_pos), [0, 0, 0, 1], *self._base_local, physicsClientId=self.client)
        p.resetBasePositionAndOrientation(self.robot, pos, orn, physicsClientId=self.client)
        p.resetBaseVelocity(self.robot, list(lin_vel), [0, 0, 0], physicsClientId=self.client)

    def _solve_posture(self, com, feet, iterations: int):
        """Torso position (world) and leg angles (12,) whose full-body CoM is ``com``.

        Feet flat and torso upright, so the flat-foot IK applies (HipYawPitch = 0 on both legs).
        Fixed-point iteration on the torso position, warm-started with the previous cycle's
        CoM offset in the torso frame.
        """
        kin = self.kin
        # Kinematics.leg_ik_flat / com_from_legs_flat on their precomputed leg constants
        ik, moment = kin._leg_ik_flat, kin._leg_moment_flat
        kl, kr = kin._flat["left"], kin._flat["right"]
        ux, uy, uz = kin._upper_moment
        inv = 1.0 / kin.total_mass
        lx, ly, lz = np.asarray(feet[LEFT], dtype=float).tolist()
        rx, ry, rz = np.asarray(feet[RIGHT], dtype=float).tolist()
        cx, cy, cz = float(com[0]), float(com[1]), float(com[2])
        ox, oy, oz = self._com_offset
        for _ in range(iterations):
            tx, ty, tz = cx - ox, cy - oy, cz - oz
            ql = ik(kl, lx - tx, ly - ty, lz - tz)
            qr = ik(kr, rx - tx, ry - ty, rz - tz)
            mx, my, mz = moment(kr, qr, *moment(kl, ql, ux, uy, uz))
            ox, oy, oz = mx * inv, my * inv, mz * inv
        self._com_offset = (ox, oy, oz)
        # the legs are solved for the torso before the last offset update; the residual CoM
        # error is the change of the offset in the last iteration (sub-mm, carried to the next cycle)
        return np.array([tx, ty, tz]), np.array(ql + qr)

    def _hermite(self, q0, v0, q1, q_prev):
        """Cubic Hermite over one cycle from ``(q0, v0)`` to ``(q1, v1)``.

        ``v1`` is the second-order backward difference of ``q_prev, q0, q1``. Returns the joint
        targets and velocities per substep (lists; substep ``i`` gets the path's position at its
        start and its mean velocity over it) and ``v1`` (array).
        """
        ns = self.config.substeps
        out = self._hermite_basis @ np.array((q0, v0, q1, q_prev))
        lists = out[: 2 * ns].tolist()
        return lists[:ns], lists[ns:], out[2 * ns]

    def _command(self, q_target, qd_target) -> None:
        cfg = self.config
        n = len(self._leg_all)
        p.setJointMotorControlArray(
            self.robot,
            self._leg_all,
            p.POSITION_CONTROL,
            targetPositions=[float(v) for v in q_target],
            targetVelocities=[float(v) for v in qd_target],
            forces=self._effort.tolist(),
            positionGains=[cfg.position_gain] * n,
            velocityGains=[cfg.velocity_gain] * n,
            physicsClientId=self.client,
        )

    # ------------------------------------------------------------------ control cycle
    def step(self, action) -> None:
        """Run one control cycle with ``action = [u_x, u_y, landing_x, landing_y, remaining]``.

        Units: m/s, m/s, m, m, s. Raises ValueError on a malformed or non-finite action.
        """
        if type(action) is np.ndarray and action.dtype == np.float64 and action.ndim == 1:
            al = action.tolist()  # the common case, without a conversion
        else:
            al = np.asarray(action, dtype=float).reshape(-1).tolist()
        if len(al) != 5 or not all(map(math.isfinite, al)):
            raise ValueError(
                "action must be 5 finite numbers [u_x (m/s), u_y (m/s), landing_x (m), "
                f"landing_y (m), remaining_time (s)], got {action!r}"
            )
        cfg = self.config
        dt = cfg.dt
        remaining = max(al[4], dt)
        n_rem = max(1, int(round(remaining / dt)))
        touchdown = n_rem == 1
        # 1-2: estimate and desired LIPM state
        p_des_now = np.array((self._x_des[0][2], self._x_des[1][2])) if cfg.dynamics_filter else None
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._A_rows
        bb0, bb1, bb2 = self._B_vec
        (xc, xv, xp), (yc, yv, yp) = self._x_hat
        ux, uy = al[0], al[1]
        dcx, dcy = a0 * xc + a1 * xv + a2 * xp + bb0 * ux, a0 * yc + a1 * yv + a2 * yp + bb0 * uy
        self._x_des = (
            (dcx, b0 * xc + b1 * xv + b2 * xp + bb1 * ux, c0 * xc + c1 * xv + c2 * xp + bb2 * ux),
            (dcy, b0 * yc + b1 * yv + b2 * yp + bb1 * uy, c0 * yc + c1 * yv + c2 * yp + bb2 * uy),
        )  # x_hat A^T + u B per plane, in scalar math
        # 3: swing foot
        sup = self._support_pos
        target = (float(sup[0]) + al[2], float(sup[1]) + al[3])
        n_fly = n_rem - cfg.landing_lead
        if self._phase < cfg.lift_delay and n_fly >= 2:
            swing_pos = self._swing.pos  # load-transfer cycle: the old support foot stays down
        else:
            swing_pos = self._swing.advance(target, max(n_fly, 1) * dt, dt)
        feet = {self.support_side: sup, -self.support_side: swing_pos}
        # 4-5: posture
        if cfg.dynamics_filter:
            dc_next = self._dynamics_correction(n_rem)
            com = np.array([dcx + dc_next[0], dcy + dc_next[1], cfg.com_height])
        else:
            com = (dcx, dcy, cfg.com_height)
        torso, q = self._solve_posture(com, feet, cfg.com_iterations)
        qc = self._q_cmd
        q = np.minimum(np.maximum(q, qc - self._vmax_dt), qc + self._vmax_dt)
        hyp = 0.5 * (q[0] + q[6])  # one motor on the real robot
        q[0] = q[6] = hyp
        # 6: physics with targets interpolated over the substeps
        q0 = self._q_cmd
        qs, vs, v1 = self._hermite(q0, self._qd_cmd, q, self._q_prev)
        cid, rid, idx = self.client, self.robot, self._leg_all
        ctrl, forces, kp, kd = p.POSITION_CONTROL, self._forces, self._kp, self._kd
        for qt, vt in zip(qs, vs, strict=True):
            if self._push is not None:
                self._apply_push()
            p.setJointMotorControlArray(
                rid, idx, ctrl, targetPositions=qt, targetVelocities=vt, forces=forces,
                positionGains=kp, velocityGains=kd, physicsClientId=cid,
            )
            p.stepSimulation(physicsClientId=cid)
        self._q_prev = q0
        self._qd_cmd = v1
        self._q_cmd = q
        self._torso_cmd = torso
        if cfg.dynamics_filter:
            self._record_dynamics_error(com - np.array([dc_next[0], dc_next[1], 0.0]), feet, p_des_now)
            self._dc = [self._dc[1], dc_next]
        self._phase += 1
        self.time += dt
        self.cycle += 1
        self._feet_world[-self.support_side] = swing_pos
        self._measure()
        if touchdown:
            self._switch_support()
        self._x_hat = self._estimate()

    # ------------------------------------------------------------------ dynamics filter
    def _make_dyn_kernel(self) -> np.ndarray:
        """Weights ``w[n]``, ``n = -N..N``, of the bounded solution of the discrete LIPM.

        ``d(k) - (d(k+1) - 2 d(k) + d(k-1)) / (w0^2 dt^2) = -e(k)`` has the solution
        ``d(k) = -sum_n K r^|n| e(k+n)`` with ``r`` the stable root; truncated to ``|n| <= N``
        and normalised so a constant error gives ``d = -e``.
        """
        cfg = self.config
        a = cfg.dynamics_filter_height / (cfg.gravity * cfg.dt**2)
        r = ((1 + 2 * a) - math.sqrt((1 + 2 * a) ** 2 - 4 * a * a)) / (2 * a)
        n = np.arange(-cfg.dynamics_filter_horizon, cfg.dynamics_filter_horizon + 1)
        w = r ** np.abs(n)
        return w / w.sum()

    def _world_points(self, torso, q) -> np.ndarray:
        """(13, 4) commanded mass points ``[m, x, y, z]`` in world (torso upright at ``torso``)."""
        pts = np.array(self.kin.link_points_flat(q[:6], q[6:]))
        pts[:, 1:] += torso
        return pts

    def _dynamics_correction(self, n_rem: int) -> np.ndarray:
        """CoM offset (2,) for the end of this cycle that cancels the multibody-ZMP error.

        The error ``e`` (multibody ZMP of the commanded motion minus the desired LIPM ZMP,
        without the correction's own effect) is known up to the previous time; the rest of
        the kernel window is predicted from the last completed step's error pattern (same
        phase; lateral part mirrored with the support side), assuming steps repeat. The
        offset is the kernel-weighted error with opposite sign (:meth:`_make_dyn_kernel`).
        """
        nh = self.config.dynamics_filter_horizon
        w = self._dyn_kernel
        # window times k+1-N .. k+1+N; known: up to k-1 (the last N-1 entries of the past)
        past = np.array(self._dyn_past)  # e(k-N) .. e(k-1)
        acc = w[: nh - 1] @ past[1:]
        last = self._dyn_last
        if last:
            side = self.support_side
            pred = np.zeros((nh + 2, 2))  # e(k) .. e(k+1+N)
            j, n_cur, n_last = self._phase, self._phase + n_rem, len(last)
            for i in range(nh + 2):
                ph, sgn = j + i, side
                if ph >= n_cur:
                    ph -= n_cur
                    sgn = -side
                    while ph >= n_last:
                        ph -= n_last
                        sgn = -sgn
                if ph < n_last:
                    e = last[ph]
                    pred[i, 0] = e[0]
                    pred[i, 1] = sgn * e[1]
            acc = acc + w[nh - 1:] @ pred
        return -acc

    def _record_dynamics_error(self, com, feet, p_des_now) -> None:
        """Multibody-ZMP error at the start of this cycle (time k) of the *uncorrected* motion.

        The uncorrected motion (full-body CoM at the desired LIPM CoM ``com``; its own
        warm-started posture iteration) does not depend on the correction, so the filter is
        a pure feedforward (no loop through the error). Centred second differences of the
        mass points at times k-1, k, k+1; the rotational inertia of the links is neglected.
        """
        cfg = self.config
        kin = self.kin
        lf, rf = feet[LEFT], feet[RIGHT]
        ox, oy, oz = self._com_offset_unc
        tx, ty, tz = float(com[0]) - ox, float(com[1]) - oy, float(com[2]) - oz
        ql = kin.leg_ik_flat("left", (lf[0] - tx, lf[1] - ty, lf[2] - tz))
        qr = kin.leg_ik_flat("right", (rf[0] - tx, rf[1] - ty, rf[2] - tz))
        self._com_offset_unc = kin.com_from_legs_flat(ql, qr)
        pts = np.array(kin.link_points_flat(ql, qr))
        pts[:, 1] += tx
        pts[:, 2] += ty
        pts[:, 3] += tz
        p0, p1 = self._dyn_pts
        m = p1[:, 0]
        acc = (pts[:, 1:] - 2.0 * p1[:, 1:] + p0[:, 1:]) / cfg.dt**2
        fz = m * (acc[:, 2] + cfg.gravity)
        den = fz.sum()
        zx = (fz @ p1[:, 1] - (m * acc[:, 0]) @ p1[:, 3]) / den
        zy = (fz @ p1[:, 2] - (m * acc[:, 1]) @ p1[:, 3]) / den
        self._dyn_pts = [p1, pts]
        if self._dyn_warm:
            # no motion history before the reset, or the difference spans a support switch
            # (the support foot's reference jumps to the measured landing): hold the last value
            self._dyn_warm -= 1
            e = self._dyn_past[-1].copy()
        else:
            e = np.array([zx, zy]) - p_des_now
        self._dyn_past.append(e)
        self._dyn_step.append((float(e[0]), float(self.support_side * e[1])))

    @property
    def dynamics_offset(self) -> np.ndarray:
        """CoM offset (2,) the dynamics filter added to the desired CoM in the last cycle (m)."""
        return self._dc[1].copy()

    def push(self, force, duration: float, height: float = 0.0) -> None:
        """Push the torso with a world-frame ``force`` (3,) N for ``duration`` s.

        The force acts at the torso's CoM raised by ``height`` m (world z) and is re-applied at
        every physics substep (as PyBullet clears external forces after each step); it starts
        with the next control cycle. A new push replaces an active one.
        """
        f = np.asarray(force, dtype=float).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be 3 finite numbers (N), got {force!r}")
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        n = max(1, int(round(duration / self.config.physics_dt)))
        self._push = [f.tolist(), float(height), n]

    def _apply_push(self) -> None:
        force, height, left = self._push
        pos, _ = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        p.applyExternalForce(
            self.robot, -1, force, [pos[0], pos[1], pos[2] + height], p.WORLD_FRAME, physicsClientId=self.client
        )
        self._push[2] = left - 1
        if left <= 1:
            self._push = None

    def _switch_support(self) -> None:
        new = -self.support_side
        landed = self.foot_poses[new][1].copy()
        landed[2] = 0.0
        old_pos = self._support_pos.copy()
        self.support_side = new
        self._support_pos = landed
        self._feet_world[new] = landed
        self._feet_world[-new] = old_pos
        self._swing = _ScalarSwing(old_pos, self.config.swing_height)
        self.step_index += 1
        self._dyn_last = self._dyn_step
        self._dyn_step = []
        self._phase = 0
        self._dyn_warm = 2

    # ------------------------------------------------------------------ sensing
    def _measure(self) -> None:
        cid, rid = self.client, self.robot
        # computeForwardKinematics=1: link states of the current joint state (the cached ones are
        # those of the start of the last physics step, one substep older than the base state)
        states = p.getLinkStates(
            rid, self._moving_links, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=cid
        )
        bpos, born = p.getBasePositionAndOrientation(rid, physicsClientId=cid)
        bvel, bang = p.getBaseVelocity(rid, physicsClientId=cid)
        # CoM and its velocity: the welded part (base and fixed links) from the base state
        r = p.getMatrixFromQuaternion(born)
        ux, uy, uz = self._rigid_moment
        ox = r[0] * ux + r[1] * uy + r[2] * uz
        oy = r[3] * ux + r[4] * uy + r[5] * uz
        oz = r[6] * ux + r[7] * uy + r[8] * uz
        mr = self._rigid_mass
        wx, wy, wz = bang
        sx, sy, sz = mr * bpos[0] + ox, mr * bpos[1] + oy, mr * bpos[2] + oz
        vx = mr * bvel[0] + wy * oz - wz * oy
        vy = mr * bvel[1] + wz * ox - wx * oz
        vz = mr * bvel[2] + wx * oy - wy * ox
        # link state: (CoM position, ..., CoM linear velocity, angular velocity)
        for m, ((cx, cy, cz), _, _, _, _, _, (dx, dy, dz), _) in zip(self._moving_masses, states, strict=True):
            sx += m * cx
            sy += m * cy
            sz += m * cz
            vx += m * dx
            vy += m * dy
            vz += m * dz
        inv = 1.0 / self._mass
        sx, sy, vx, vy = sx * inv, sy * inv, vx * inv, vy * inv
        com = np.array((sx, sy, sz * inv))
        com_vel = np.array((vx, vy, vz * inv))
        tpos, torn = p.multiplyTransforms(bpos, born, *self._base_local_inv, physicsClientId=cid)
        # torso and foot poses as arrays only when asked for (torso_pose, foot_poses)
        self._torso_raw = (tpos, torn)
        self._torso = None
        self._link_states = states
        self._foot_poses = None
        contacts = p.getContactPoints(rid, self.ground, physicsClientId=cid)
        fsum = mx = my = 0.0
        f_left = f_right = other = 0.0
        lf, rf_link = self._foot_link[LEFT], self._foot_link[RIGHT]
        for c in contacts:
            f = c[9]
            li = c[3]
            if li == lf:
                f_left += f
            elif li == rf_link:
                f_right += f
            else:
                other += f
                continue
            fsum += f
            pa = c[6]
            mx += f * pa[0]
            my += f * pa[1]
        if fsum > 1e-6:
            mx, my = mx / fsum, my / fsum
            zmp = np.array((mx, my))
        else:
            mx = my = zmp = None
        self._true = _Measurement(com, com_vel, zmp, {LEFT: f_left, RIGHT: f_right, "other": other},
                                  (sx, sy, vx, vy, mx, my))
        meas = self._true
        rng = self._rng
        cfg = self.config
        if rng is not None and (cfg.com_noise or cfg.com_vel_noise or cfg.zmp_noise):
            meas = _Measurement(
                com=com + rng.normal(0.0, cfg.com_noise, 3) if cfg.com_noise else com,
                com_vel=com_vel + rng.normal(0.0, cfg.com_vel_noise, 3) if cfg.com_vel_noise else com_vel,
                zmp=(zmp + rng.normal(0.0, cfg.zmp_noise, 2)) if (zmp is not None and cfg.zmp_noise) else zmp,
                contact=meas.contact,
            )
        self._delay.append(meas)
        self._meas = self._delay[0]
        qx, qy = torn[0], torn[1]
        tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))  # torso z axis vs vertical
        self.torso_tilt = tilt
        if tpos[2] < cfg.fall_height or tilt > cfg.fall_tilt:
            self.fallen = True

    def _estimate(self) -> tuple:
        """Estimated LIPM state ``((c, c_dot, p) x, (c, c_dot, p) y)`` (floats) from the prediction and sensing."""
        lc, lv, lp = self.config.state_feedback
        m = self._meas
        if self.config.dynamics_filter:
            xd = np.array(self._x_des)
            x = xd.copy()
            # the engine's own dynamics-filter offset is not a LIPM state error
            dc = self._dc[1]
            x[:, 0] += lc * (m.com[:2] - dc - xd[:, 0])
            x[:, 1] += lv * (m.com_vel[:2] - (dc - self._dc[0]) / self.config.dt - xd[:, 1])
            if m.zmp is not None:
                x[:, 2] += lp * (m.zmp - xd[:, 2])
            return tuple(map(tuple, x.tolist()))
        (cx, vx, px), (cy, vy, py) = self._x_des
        mcx, mcy, mvx, mvy, mpx, mpy = m.planar
        if mpx is not None:
            px, py = px + lp * (mpx - px), py + lp * (mpy - py)
        return ((cx + lc * (mcx - cx), vx + lv * (mvx - vx), px),
                (cy + lc * (mcy - cy), vy + lv * (mvy - vy), py))  # fmt: skip

    # ------------------------------------------------------------------ named quantities
    @property
    def com(self) -> np.ndarray:
        """Measured full-body CoM (3,) in world (m), with noise/delay if configured."""
        return self._meas.com

    @property
    def com_vel(self) -> np.ndarray:
        """Measured full-body CoM velocity (3,) in world (m/s), with noise/delay if configured."""
        return self._meas.com_vel

    @property
    def zmp(self) -> np.ndarray | None:
        """Measured ZMP (2,): centre of pressure of the foot contact forces (m); None in the air."""
        return self._meas.zmp

    @property
    def true_com(self) -> np.ndarray:
        """Noise- and delay-free CoM (3,) in world (m)."""
        return self._true.com

    @property
    def true_com_vel(self) -> np.ndarray:
        """Noise- and delay-free CoM velocity (3,) in world (m/s)."""
        return self._true.com_vel

    @property
    def true_zmp(self) -> np.ndarray | None:
        """Noise- and delay-free centre of pressure (2,) in world (m)."""
        return self._true.zmp

    @property
    def contact_forces(self) -> dict:
        """Normal contact force (N) on the ground per foot (:data:`LEFT`, :data:`RIGHT`) and ``"other"`` links."""
        return dict(self._true.contact)

    @property
    def support_name(self) -> str:
        """``"left"`` or ``"right"``."""
        return _SIDE_NAME[self.support_side]

    @property
    def support_foot_position(self) -> np.ndarray:
        """World position (3,) of the support foot centre as held by the engine (m)."""
        return self._support_pos.copy()

    @property
    def foot_poses(self) -> dict:
        """Measured foot-centre poses ``{LEFT: (R, p), RIGHT: (R, p)}`` in world (m)."""
        if self._foot_poses is None:
            feet = {}
            fx, fy, fz = self._foot_offset
            for side, slot in self._foot_slot.items():
                (px, py, pz), (x, y, z, w) = self._link_states[slot][4:6]
                r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)
                r10, r11, r12 = 2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)
                r20, r21, r22 = 2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)
                feet[side] = (
                    np.array(((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))),
                    np.array((px + r00 * fx + r01 * fy + r02 * fz, py + r10 * fx + r11 * fy + r12 * fz,
                              pz + r20 * fx + r21 * fy + r22 * fz)),
                )  # fmt: skip
            self._foot_poses = feet
        return self._foot_poses

    @property
    def torso_pose(self) -> tuple:
        """Measured torso frame ``(position (3,) m, quaternion xyzw)`` in world."""
        if self._torso is None:
            self._torso = (np.array(self._torso_raw[0]), np.array(self._torso_raw[1]))
        return self._torso

    @property
    def lipm_state(self) -> np.ndarray:
        """Estimated LIPM state (2, 3) ``[c, c_dot, p]`` per plane (x, y) in world."""
        return np.array(self._x_hat)

    @property
    def lipm_state_support(self) -> np.ndarray:
        """Estimated LIPM state (2, 3) in the support-foot frame."""
        (cx, vx, px), (cy, vy, py) = self._x_hat
        sx, sy = self._support_pos[:2].tolist()
        return np.array(((cx - sx, vx, px - sx), (cy - sy, vy, py - sy)))

    @property
    def desired_state(self) -> np.ndarray:
        """Desired LIPM state (2, 3) commanded in the last cycle, world."""
        return np.array(self._x_des)

    @property
    def commanded_swing_position(self) -> np.ndarray:
        """Commanded swing-foot centre (3,) in world (m)."""
        return self._swing.pos.copy()

    @property
    def joint_targets(self) -> np.ndarray:
        """Last commanded leg joint angles (12,), left then right, hip to ankle (rad)."""
        return self._q_cmd.copy()

    def leg_joint_angles(self) -> np.ndarray:
        """Measured leg joint angles (12,), left then right (rad)."""
        st = p.getJointStates(self.robot, self._leg_all, physicsClientId=self.client)
        return np.array([s[0] for s in st])
