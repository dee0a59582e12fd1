"""PyBullet Nao H25 with a ZMP preview-control walking engine and sensing.

:class:`WalkingEngine` drives one :class:`~.world.BulletWorld` (a PyBullet client; several can
live in one process). One :meth:`~WalkingEngine.step` is one control cycle (``dt`` of the
:class:`~nao_balance_env.core.config.BalanceConfig`, 10 ms by default) driven by the env
action::

    action = [u_x, u_y, landing_x, landing_y, remaining_time]

``u`` is the ZMP rate per plane (m/s), ``landing`` the swing foot's touchdown position relative
to the support foot (m, x forward, y left; feet are parallel, yaw 0), ``remaining_time`` the
time left in the current step (s) counted from the start of this cycle. A value of at most
1.5 cycles means the swing foot lands at the end of this cycle; support switches instantly
(no double support, as in the thesis).

Per cycle the engine runs these stages (:mod:`.walking`):

1. LIPM prediction (:class:`~.walking.com_command.LipmPrediction`): the desired state
   ``x_d(k+1) = A x_cmd(k) + B u`` from the command's state ``x_cmd`` (the estimate ``x_hat``
   unless stated in 7; exact LIPM discretisation of :mod:`nao_balance_env.core.
   lipm`). In the first cycle after a support switch (the "transfer cycle") the ZMP is instead
   held at its end value ``p + u dt`` for the whole cycle (``transfer_zmp="hold"``): with no
   double support the centre of pressure cannot sweep the gap between the feet, it jumps to the
   new foot.
2. Swing foot (:class:`~.walking.swing.ScalarSwing`): re-planned to the landing point, sampled
   at the physics substep ends.
3. Support foot (:class:`~.walking.support.SupportFoot`): after a touchdown the IK moves the new
   support foot from where it was commanded to land to where it landed over
   ``support_blend_cycles``.
4. Commanded CoM at every substep end (:class:`~.walking.com_command.CommandedCom`): the LIPM
   solution from ``x_cmd`` (the one that ends at ``x_d(k+1)``) plus a critically damped
   blend from where the command was to ``x_cmd`` (``command_blend_rate``), plus the swing
   compensation (:class:`~.walking.swing_compensation.SwingCompensation`: the multibody ZMP
   error of the swinging leg, cancelled by moving the CoM with the high-passed foot motion).
5. Posture (:class:`~.walking.posture.PostureSolver`): the torso position whose full-body CoM
   (FK of the model, legs from IK) equals that CoM at the constant height ``com_height``
   (fixed-point iteration warm-started from the previous cycle at the cycle's end, the CoM
   offset interpolated within the cycle), torso upright, feet flat; the analytic leg IK, and
   the Nao's joint velocity limits (:class:`~.walking.posture.JointSpeedLimit`).
6. Physics (:meth:`~.world.BulletWorld.run_substeps`): ``substeps`` steps with
   position-controlled joints (effort limits as maximum motor forces); substep ``i``'s servo
   gets the joint angles of the start of the substep and the mean velocity to its end.
7. Sensing and estimate (:mod:`.walking.sensing`, :func:`~.walking.estimator.
   estimate_lipm_state`): measured CoM, CoM velocity and CoP (optional noise and delay), then
   ``x_hat = x_d + L (x_meas - x_d)`` per plane (``L`` = :attr:`BulletConfig.state_feedback`;
   the engine's own swing compensation subtracted from the measurement first), so pushes reach
   the planner's observation and ``x_cmd = x_hat``. Or, by :attr:`BulletConfig.estimator`, the
   CoM and velocity of the steady-state Kalman filter of :mod:`.walking.observer` (or the true
   ones) with the commanded ZMP, and the stabiliser: the command keeps its own state, corrected
   towards that estimate by :attr:`BulletConfig.command_feedback` per cycle. A touchdown
   switches the support.

Physics: Bullet's multibody with the MLCP (Dantzig) constraint solver at 3.33 ms. The ground is
a static box (:data:`~.world.GROUND_HALF_EXTENT`); by default every robot link keeps its
collision shape (``body_collision=False``: feet only), self-collision is off.

Frames: "world" is PyBullet's; the ground is ``z = 0``. Quantities named ``*_support`` are in
the support-foot frame (origin at the support foot centre, axes parallel to world).
"""

from __future__ import annotations

import copy
import math
import numbers
from dataclasses import dataclass

import numpy as np

from nao_balance_env.backends.bullet.kinematics import FOOT_OFFSET, Kinematics
from nao_balance_env.backends.bullet.model import HELD_UPPER_BODY_ANGLES
from nao_balance_env.backends.bullet.walking.com_command import CommandedCom, LipmPrediction
from nao_balance_env.backends.bullet.walking.estimator import estimate_lipm_state
from nao_balance_env.backends.bullet.walking.observer import LipmObserver, ObserverNoise
from nao_balance_env.backends.bullet.walking.posture import JointSpeedLimit, PostureSolver, feet_by_side
from nao_balance_env.backends.bullet.walking.sensing import Measurement, Sensors, foot_pose, torso_tilt
from nao_balance_env.backends.bullet.walking.support import SupportFoot
from nao_balance_env.backends.bullet.walking.swing import ScalarSwing
from nao_balance_env.backends.bullet.walking.swing_compensation import SwingCompensation
from nao_balance_env.backends.bullet.world import SOLVER_TYPES, BulletWorld
from nao_balance_env.core.config import LEFT, RIGHT, BalanceConfig, side_name
from nao_balance_env.core.lipm import discretise

__all__ = ["ESTIMATORS", "LEFT", "RIGHT", "BulletConfig", "WalkingEngine"]

ESTIMATORS = ("observer", "blend", "ground_truth")
"""Values of :attr:`BulletConfig.estimator`."""


@dataclass(frozen=True)
class EngineSnapshot:
    """A saved walk (:meth:`WalkingEngine.snapshot`): PyBullet state id, stage copies, cycle."""

    state_id: int
    stages: dict
    cycle: int


@dataclass(frozen=True)
class BulletConfig:
    """Static configuration of the PyBullet Nao and its walking engine (SI units).

    The control cycle ``dt``, the CoM height and gravity are the engine's
    :class:`~nao_balance_env.core.config.BalanceConfig`'s. Measurements behind the defaults:
    ``benchmarks/README.md``.

    Attributes:
        substeps: physics steps per control cycle (physics step ``dt / substeps``; default 3,
            3.33 ms). The joints are commanded at every substep along the commanded CoM and
            swing foot (IK at each substep end).
        solver_iterations: PyBullet constraint-solver iterations per physics step (used by
            ``solver="pgs"``, and by the Dantzig solver only as its fallback); default 30.
        solver: ``"dantzig"`` (default): Bullet's MLCP solver with the Dantzig pivoting method,
            an exact, deterministic solution of each step's constraint problem (joint servos,
            contacts, limits; servos hold their velocity targets up to the effort limits).
            ``"pgs"``: Bullet's iterative sequential-impulse solver (PyBullet's default), whose
            residual compliance depends on iterations and step.
        global_cfm: PyBullet ``globalCFM``, constraint-force mixing added to every constraint
            row (regularises the MLCP); default 1e-5.
        swing_height: apex of the swing sole above the ground (m); default 0.015.
        landing_lead: cycles before the end of the step at which the swing sole reaches the
            ground (0, the default: at the end of the touchdown cycle). By the shared timing
            convention (:mod:`nao_balance_env.backends.lipm`) the ZMP of the touchdown sample is
            still on the old foot and is on the new foot in the first cycle of the new step.
        lift_delay: cycles at the start of a step during which the new swing foot (the old
            support foot) is held on the ground (0, the default: it lifts at once, following its
            minimum-jerk profile; with ``transfer_zmp="hold"`` the load moves to the new foot at
            once).
        state_feedback: observer gains ``L = (L_c, L_v, L_p)`` per state component, each in
            [0, 1]: the estimate is ``x_hat = x_pred + L (y - x_pred)`` with the prediction
            ``x_pred = A x_hat + B u`` (the desired state) and the measurement ``y`` = measured
            CoM, CoM velocity and CoP (0: prediction only, pushes are invisible to a planner;
            1: measured only). Default ``(0.1, 0.1, 0)``.
        com_iterations: full-body CoM correction iterations per cycle (warm-started); default 3.
            With 1 the full-body CoM lags the commanded one by about 6 ms (a lateral velocity
            deficit of ~10 mm/s at every touchdown), which planners that see the measured state
            answer with irregular step timing (``benchmarks/README.md``, Estimators).
        transfer_zmp: ``"hold"`` (default): in the first cycle after a support switch the LIPM
            ZMP is held at the new value ``p + u dt`` for the whole cycle (the desired state
            and the commanded CoM follow that solution); ``"ramp"``: the ZMP-rate ramp of the
            thesis's model as in every other cycle.
        command_blend_rate: natural frequency (rad/s) of the critically damped blend that
            moves the commanded CoM from its previous value to the new estimate (the estimate
            jumps by ``L`` times the measurement residual every cycle; commanding the jump at
            once would put an acceleration spike of ~ jump / dt^2 into every cycle); default 20.
        swing_compensation: gain ``beta`` (dimensionless, default 0.1; 0 disables it) of the
            swing compensation ``d = beta HP(u)`` added to the commanded CoM per plane (see
            :mod:`.walking.swing_compensation`): ``HP`` a second-order high-pass, ``u`` the sum
            of the commanded foot positions minus twice the commanded LIPM CoM in the sagittal
            plane. The swinging leg's horizontal acceleration ``a`` moves the multibody ZMP by
            about ``kappa a``; the CoM acceleration that cancels it is ``beta a`` with
            ``beta = kappa g / z``.
        swing_compensation_cutoff: cutoff (rad/s) of the swing compensation's high-pass;
            default 2.
        support_blend_cycles: after a support switch the IK moves the new support foot from
            where it was commanded to land to where it was measured to land over this many
            cycles (smoothstep), so a landing error does not jump the joint targets; default 10.
        joint_time_constant: time constant (s) of the joint position servo; PyBullet's
            ``positionGain`` is ``physics_dt / joint_time_constant`` so the servo does not
            change with ``substeps``; default 0.02.
        velocity_gain: PyBullet ``velocityGain`` (weight of the target-velocity feedforward);
            default 1.
        rigid_upper_body: if True (default), head and arms are fixed joints at the held angles
            (:data:`~.model.RIGID_UPPER_URDF_PATH`, faster); else all 24 joints are motors.
        body_collision: if True (default), every link has its collision shape (balls of the
            env's ball-hit disturbances hit the body); False loads
            :data:`~.model.RIGID_UPPER_SOLES_URDF_PATH` (rigid upper body only), where only the
            feet collide: nothing can hit the body and a fallen robot sinks through the ground
            (the fall is detected before, from the torso height and tilt). Self-collision is
            off in both cases.
        effort_scale: multiplies the Nao's joint effort limits (1, the default: the data's).
        ground_friction: lateral friction of the ground (the sole's is in the URDF); default 1.
        contact_stiffness, contact_damping: sole contact stiffness (N/m) and damping (N s/m)
            per contact point, modelling the rubber sole; 0 (default) keeps Bullet's rigid
            contact. Only effective with ``solver="pgs"`` (the Dantzig solver ignores them).
        com_noise, com_vel_noise, zmp_noise: standard deviations of the Gaussian sensor noise
            added to the measured CoM (m), CoM velocity (m/s) and ZMP (m) when a generator is
            given to :meth:`WalkingEngine.reset`; default 0.
        sensor_delay: delay of the measurements in control cycles (0, the default: none).
        fall_height: a torso frame below this height (m) counts as a fall; default 0.2.
        fall_tilt: a torso tilt above this angle from vertical (rad) counts as a fall;
            default 0.6.
        estimator: the LIPM state the planners see (``docs/design.md`` 5.8): ``"blend"`` (default:
            :attr:`state_feedback`; the commanded CoM starts from the same state), ``"observer"``
            (the CoM and velocity of the steady-state Kalman filter of :mod:`.walking.observer`),
            ``"ground_truth"`` (the simulator's CoM and velocity; for ablations). With the last
            two the ZMP seen is the commanded one and the commanded CoM follows its own LIPM state
            (:attr:`command_feedback`).
        observer_com_std, observer_com_vel_std, observer_zmp_std: model-error floors (m, m/s,
            m) of the observer's measurement noise; the configured sensor noise adds to them in
            quadrature. Defaults 1 mm, 10 mm/s, 10 mm.
        observer_accel_std: white CoM acceleration of the observer's model (m/s^2); default 0.5.
        observer_force_rate_std: random-walk step per cycle of the external acceleration the
            observer estimates (m/s^2); default 0.3 (with ``observer_accel_std`` and
            :attr:`command_feedback` from the search of ``benchmarks/bench_stabiliser.py``).
        observer_zmp_rate_std: ZMP-rate error of the observer's model (m/s); default 0.05.
        stabiliser_yield: part ``g`` in [0, 1] of the observed external acceleration added to
            the commanded CoM (``"observer"`` only; default 0: the joints resist a push).
        command_feedback: ``"observer"`` and ``"ground_truth"``: the part ``s`` in [0, 1] of the
            estimated CoM and velocity error the commanded CoM takes each cycle. The command is its own LIPM state,
            advanced by the planner's ZMP rate, ``x_cmd = x_des + s (x_obs - x_des)`` per plane
            (1: the command restarts from the estimate every cycle, which makes planners that
            answer the walk's own velocity ripple fall unpushed); the planners see the observed
            CoM and velocity with the commanded ZMP. Default 0.1 (``benchmarks/bench_stabiliser.py``;
            ``benchmarks/README.md``, Estimators).
    """

    substeps: int = 3
    solver_iterations: int = 30
    solver: str = "dantzig"
    global_cfm: float = 1e-5
    swing_height: float = 0.015
    landing_lead: int = 0
    lift_delay: int = 0
    state_feedback: tuple = (0.1, 0.1, 0.0)
    com_iterations: int = 3
    transfer_zmp: str = "hold"
    command_blend_rate: float = 20.0
    swing_compensation: float = 0.1
    swing_compensation_cutoff: float = 2.0
    support_blend_cycles: int = 10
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
    estimator: str = "blend"
    observer_com_std: float = 0.001
    observer_com_vel_std: float = 0.01
    observer_zmp_std: float = 0.01
    observer_accel_std: float = 0.5
    observer_force_rate_std: float = 0.3
    observer_zmp_rate_std: float = 0.05
    stabiliser_yield: float = 0.0
    command_feedback: float = 0.1

    def __post_init__(self):
        self._check_numbers()
        if not self.body_collision and not self.rigid_upper_body:
            raise ValueError("BulletConfig.body_collision=False needs rigid_upper_body=True (foot-only URDF)")
        if self.transfer_zmp not in ("hold", "ramp"):
            raise ValueError(f"BulletConfig.transfer_zmp must be 'hold' or 'ramp', got {self.transfer_zmp!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"BulletConfig.estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.solver not in SOLVER_TYPES:
            raise ValueError(f"BulletConfig.solver must be one of {sorted(SOLVER_TYPES)}, got {self.solver!r}")
        for name in ("stabiliser_yield", "command_feedback"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and 0.0 <= value <= 1.0):  # also False for NaN
                raise ValueError(f"BulletConfig.{name} must be in [0, 1], got {value!r}")
        if len(self.state_feedback) != 3 or not all(0.0 <= float(v) <= 1.0 for v in self.state_feedback):
            raise ValueError(f"BulletConfig.state_feedback must be three gains in [0, 1], got {self.state_feedback!r}")

    def _check_numbers(self) -> None:
        """Positive, non-negative and integer fields."""
        for name in (
            "fall_height",
            "fall_tilt",
            "joint_time_constant",
            "command_blend_rate",
            "swing_compensation_cutoff",
            "observer_com_std",
            "observer_com_vel_std",
            "observer_zmp_std",
            "observer_accel_std",
            "observer_force_rate_std",
            "observer_zmp_rate_std",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"BulletConfig.{name} must be a finite positive number, got {v!r}")
        for name, least in (
            ("substeps", 1),
            ("solver_iterations", 1),
            ("com_iterations", 1),
            ("support_blend_cycles", 1),
            ("landing_lead", 0),
            ("lift_delay", 0),
            ("sensor_delay", 0),
        ):
            v = getattr(self, name)
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
            if not (ok and int(v) == v and v >= least):  # numpy integers and 3.0 pass, True does not
                raise ValueError(f"BulletConfig.{name} must be an integer >= {least}, got {v!r}")
            object.__setattr__(self, name, int(v))  # 3.0 from JSON or a CLI counts as 3
        for name in (
            "global_cfm",
            "contact_stiffness",
            "contact_damping",
            "effort_scale",
            "swing_height",
            "com_noise",
            "com_vel_noise",
            "zmp_noise",
            "ground_friction",
            "swing_compensation",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"BulletConfig.{name} must be a finite number >= 0, got {v!r}")


def _action_values(action) -> list:
    """The action as 5 Python floats (ValueError if malformed or not finite)."""
    if type(action) is np.ndarray and action.dtype == np.float64 and action.ndim == 1:
        al = action.tolist()  # the common case, without a conversion
    else:
        al = np.asarray(action, dtype=float).reshape(-1).tolist()
    if len(al) != 5 or not all(map(math.isfinite, al)):
        raise ValueError(
            "action must be 5 finite numbers [u_x (m/s), u_y (m/s), landing_x (m), "
            f"landing_y (m), remaining_time (s)], got {action!r}"
        )
    return al


def _initial_state(support_side: int, lipm_state, support_foot, swing_foot) -> tuple:
    """Checked ``(support foot (3,), swing foot (3,), LIPM state (2, 3))`` arrays of :meth:`WalkingEngine.reset`."""
    if support_side not in (LEFT, RIGHT):
        raise ValueError(f"support_side must be LEFT (1) or RIGHT (-1), got {support_side!r}")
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
    return sup, sw, x


class WalkingEngine:
    """A simulated Nao H25 in PyBullet walking on ZMP preview control.

    Args:
        config: :class:`BulletConfig` (default values if omitted). May be replaced between
            episodes (``engine.config = ...`` before :meth:`reset`); the substep tables follow
            it at the next reset.
        balance: the :class:`~nao_balance_env.core.config.BalanceConfig` whose ``dt`` (s),
            ``com_height`` (m) and ``gravity`` (m/s^2) the engine uses (default
            ``BalanceConfig(lateral_convention="physical")``: 0.01 s, 0.255 m, 9.81 m/s^2).
        gui: connect a PyBullet ``GUI`` client (a window; one per process, needs a display)
            instead of ``DIRECT``; the physics is the same.

    Named quantities (world frame unless stated): :attr:`com`, :attr:`com_vel`, :attr:`zmp`,
    :attr:`support_side`, :attr:`support_foot_position`, :attr:`foot_poses`,
    :attr:`lipm_state` (estimate, per plane), :attr:`desired_state`, :attr:`swing_compensation`,
    :attr:`torso_pose`, :attr:`fallen`, :attr:`time`.
    """

    def __init__(self, config: BulletConfig | None = None, balance: BalanceConfig | None = None, gui: bool = False):
        self.config = config or BulletConfig()
        self.balance = balance if balance is not None else BalanceConfig(lateral_convention="physical")
        self.gui = bool(gui)
        self.kin = Kinematics(upper_body_angles=HELD_UPPER_BODY_ANGLES)
        b = self.balance
        a_matrix, b_vector, b_accel = discretise(b.dt, b.com_height, b.gravity)
        self._lipm = LipmPrediction(a_matrix, b_vector, b_accel)
        self._foot_offset = tuple(float(v) for v in FOOT_OFFSET)
        self._tables_for = None
        self._make_stages()
        self.world = BulletWorld(self.gui)
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    @property
    def client(self) -> int:
        """PyBullet client id (-1 once closed)."""
        return self.world.client

    @property
    def robot(self) -> int:
        """PyBullet body id of the robot."""
        return self.world.robot

    @property
    def ground(self) -> int:
        """PyBullet body id of the ground box."""
        return self.world.ground

    @property
    def physics_dt(self) -> float:
        """Physics time step (s): ``balance.dt / config.substeps``."""
        return self.balance.dt / self.config.substeps

    @property
    def position_gain(self) -> float:
        """PyBullet ``positionGain`` of the joint motors (dimensionless, per physics step)."""
        return min(1.0, self.physics_dt / self.config.joint_time_constant)

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        self.world.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def _make_stages(self) -> None:
        """The stages' per-substep tables, (re)built when a config field they depend on changes."""
        cfg, b = self.config, self.balance
        key = (cfg.substeps, cfg.command_blend_rate, cfg.swing_compensation_cutoff)
        if key == self._tables_for:
            return
        ns, dt = cfg.substeps, b.dt
        h = self.physics_dt
        self._com_command = CommandedCom(dt, ns, b.com_height, b.gravity, cfg.command_blend_rate)
        self._compensation = SwingCompensation(cfg.swing_compensation_cutoff, h)
        self._posture = PostureSolver(self.kin, dt, ns)
        self._sub_times = tuple(i * h for i in range(1, ns))
        self._tables_for = key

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
        sup, sw, x = _initial_state(support_side, lipm_state, support_foot, swing_foot)
        cfg = self.config
        self._make_stages()
        self.world.build(cfg, self.balance.gravity, self.physics_dt, self.position_gain)
        self._joint_limit = JointSpeedLimit(self.world.leg_velocity_limits, self.physics_dt)
        self._sensors = Sensors(cfg.com_noise, cfg.com_vel_noise, cfg.zmp_noise, cfg.sensor_delay, rng)
        self._observer = self._make_observer() if cfg.estimator == "observer" else None
        self._support = SupportFoot(support_side, sup, sw)
        self._swing = ScalarSwing(sw, cfg.swing_height)
        # LIPM states as ((c, c_dot, p) x, (c, c_dot, p) y) float tuples (scalar math in step())
        self._x_des = tuple(map(tuple, x.tolist()))
        self._x_hat = self._x_des
        self._x_cmd = self._x_des  # the commanded CoM's LIPM state (the estimate with "blend")
        self._x_prior = self._x_des  # "observer": the filter's prediction of this cycle
        self._x_obs = self._x_des  # "observer": the filter's (c, c_dot, p) estimate
        self.time = 0.0
        self.step_index = 0
        self.cycle = 0
        self.fallen = False
        self._transfer = False
        self._place_robot(x)
        self._com_command.reset(x)
        self._compensation.reset(sup[0] + sw[0], sup[1] + sw[1], x[0, 0], cfg.swing_compensation_cutoff)
        self._measure()
        self._x_hat, self._x_cmd = self._estimate()

    def _place_robot(self, x: np.ndarray) -> None:
        """Torso and legs at the posture of the LIPM state ``x`` (CoM at rest height, its velocity
        from a finite difference of the posture), servos holding it."""
        posture = self._posture
        com = np.array([x[0, 0], x[1, 0], self.balance.com_height])
        posture.com_offset = tuple(self.kin.com_from_legs(np.zeros(6), np.zeros(6)))
        held = self._support.held
        left, right = (tuple(float(v) for v in held[side]) for side in (LEFT, RIGHT))
        torso, q = posture.solve(tuple(com.tolist()), left, right, iterations=8)
        torso, q = np.array(torso), np.array(q)
        vel = np.array([x[0, 1], x[1, 1], 0.0])
        eps = 1e-4
        q2 = np.array(posture.solve(tuple((com + vel * eps).tolist()), left, right, iterations=8)[1])
        qd = (q2 - q) / eps
        self.world.reset_base(torso, vel)
        self.world.reset_joints(q, qd, self.position_gain, self.config.velocity_gain)
        self._q_cmd = tuple(q.tolist())
        self._torso_cmd = tuple(torso.tolist())
        self.world.command_legs(q, qd)
        posture.start_history(tuple(float(v) for v in com - torso))

    # ------------------------------------------------------------------ control cycle
    def step(self, action) -> None:
        """Run one control cycle with ``action = [u_x, u_y, landing_x, landing_y, remaining]``.

        Units: m/s, m/s, m, m, s. Raises ValueError on a malformed or non-finite action.
        """
        al = _action_values(action)
        dt = self.balance.dt
        n_rem = max(1, int(round(max(al[4], dt) / dt)))  # cycles left in this step, this one included
        desired, start, u = self._lipm.advance(self._x_cmd, al[0], al[1], self._transfer, dt)
        if self._observer is not None:
            self._x_prior = self._lipm.advance(self._x_obs, al[0], al[1], self._transfer, dt)[0]
        accel = self._yielded_accel()
        if accel is not None:
            desired = self._lipm.with_accel(desired, *accel)
        self._transfer = False
        self._x_des = desired
        swing = self._swing_targets(al[2], al[3], n_rem)
        support = self._support.targets(self.config.substeps, self.config.support_blend_cycles, dt)
        com_x, com_y = self._commanded_com(start, u, desired, swing, support, accel)
        path = self._joint_path(com_x, com_y, swing, support[0])
        velocities = self._joint_limit.apply(path)
        substeps = self.config.substeps
        self.world.run_substeps(path[:-1], velocities, self.cycle * substeps, dt / substeps)
        self._end_cycle(path[-1], swing[0], touchdown=n_rem == 1)

    def _swing_targets(self, landing_x: float, landing_y: float, n_rem: int) -> tuple:
        """Swing foot ``(end position, positions at the intermediate substep ends, end velocity)`` (m, m/s).

        The landing is relative to the support foot's anchor; the foot is held on the ground
        during the first ``lift_delay`` cycles of a step (unless it must land soon).
        """
        cfg, dt = self.config, self.balance.dt
        anchor = self._support.position
        target = (float(anchor[0]) + landing_x, float(anchor[1]) + landing_y)
        n_fly = n_rem - cfg.landing_lead
        swing = self._swing
        if self._support.phase < cfg.lift_delay and n_fly >= 2:
            held = swing.point  # load-transfer cycle: the old support foot stays down
            return held, [held] * (cfg.substeps - 1), (0.0, 0.0)
        swing.advance(target, max(n_fly, 1) * dt, dt, self._sub_times)
        return swing.point, swing.sub_points, swing.point_vel

    def _yielded_accel(self) -> tuple | None:
        """The stabiliser's part of the observed external acceleration ``(a_x, a_y)`` (m/s^2), None if it yields none."""
        g = self.config.stabiliser_yield
        if self._observer is None or not g:
            return None
        fx, fy = self._observer.accel
        return g * fx, g * fy

    def _commanded_com(self, start: tuple, u: tuple, desired: tuple, swing: tuple, support: tuple, accel) -> tuple:
        """Commanded CoM ``(x list, y list)`` (m) at the substep ends, swing compensation included."""
        com_x, com_y, vel_x, vel_y = self._com_command.substep_ends(start, u, desired, accel)
        beta = self.config.swing_compensation
        if beta:
            swing_end, swing_sub, swing_vel = swing
            sups, sup_vel = support
            feet_vel = (swing_vel[0] + sup_vel[0], swing_vel[1] + sup_vel[1])
            self._compensation.apply(beta, com_x, com_y, (vel_x, vel_y), sups, [*swing_sub, swing_end], feet_vel)
        return com_x, com_y

    def _joint_path(self, com_x: list, com_y: list, swing: tuple, sups: list) -> list:
        """Leg angles at the start and every substep end of the cycle (posture at the cycle's end)."""
        swing_end, swing_sub, _ = swing
        zc = self.balance.com_height
        swing_side = -self._support.side
        left, right = feet_by_side(swing_side, swing_end, sups[-1])
        com = (com_x[-1], com_y[-1], zc)
        posture = self._posture
        torso, q = posture.solve(com, left, right, self.config.com_iterations)
        self._torso_cmd = torso
        offsets = posture.advance_history(com, torso)
        return posture.substep_path(self._q_cmd, q, com_x, com_y, zc, swing_sub, sups, swing_side, offsets)

    def _end_cycle(self, q_end: tuple, swing_end: tuple, touchdown: bool) -> None:
        """Bookkeeping after the physics, sensing, the support switch at a touchdown, the estimate."""
        self._q_cmd = tuple(q_end)
        self._support.phase += 1
        self.time += self.balance.dt
        self.cycle += 1
        self._support.held[-self._support.side] = swing_end
        self._measure()
        if touchdown:
            self._switch_support()
        self._x_hat, self._x_cmd = self._estimate()

    def push(self, force, duration: float, height: float = 0.0, start: float | None = None) -> None:
        """Push the torso with a world-frame ``force`` (3,) N for ``duration`` s from ``start`` s
        (default: the start of the next control cycle).

        The force acts at the torso's CoM raised by ``height`` m (world z) and is re-applied at
        every physics substep, scaled by the substep's overlap with the push, so that it delivers
        exactly ``force * duration``; pushes add where they overlap.
        """
        f = np.asarray(force, dtype=float).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be 3 finite numbers (N), got {force!r}")
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        start = self.cycle * self.balance.dt if start is None else float(start)
        self.world.schedule_push(start, float(duration), f.tolist(), float(height), relative=True)

    def schedule_push(self, start: float, duration: float, force, height: float) -> None:
        """Push the torso with ``force`` (3,) N over ``[start, start + duration)`` s of episode
        time, at ``height`` m above the ground (pushes add where they overlap)."""
        self.world.schedule_push(float(start), float(duration), [float(v) for v in force], float(height))

    # ------------------------------------------------------------------ snapshots
    _SHARED = ("world", "kin", "balance", "config", "gui")
    """Attributes a snapshot shares instead of copying (the world, immutable model and configs)."""

    def snapshot(self) -> EngineSnapshot:
        """The exact state of the walk now: PyBullet's state and a copy of every walking stage.

        :meth:`restore` returns to it (any number of times); a restored walk continues bit for
        bit as the original did from here. Free it with :meth:`release`.
        """
        own = {k: v for k, v in self.__dict__.items() if k not in self._SHARED}
        return EngineSnapshot(self.world.save_state(), copy.deepcopy(own), self.cycle)

    def restore(self, snap: EngineSnapshot, pushes=None) -> None:
        """Return to ``snap``; ``pushes`` (:class:`~.world.ScheduledPush`, default none) are the
        pushes to apply from then on."""
        self.world.restore_state(snap.state_id, pushes or ())  # first: it fails for a freed state
        self.__dict__.update(copy.deepcopy(snap.stages))

    def release(self, snap: EngineSnapshot) -> None:
        """Free the PyBullet memory of ``snap``."""
        self.world.remove_state(snap.state_id)

    @property
    def push_impulse(self) -> np.ndarray:
        """(3,) impulse (N s) the pushes delivered during the last control cycle."""
        return np.array(self.world.push_impulse)

    def _switch_support(self) -> None:
        """Touchdown: the swing foot becomes the support foot (at its measured landing point).

        The old support foot starts its swing from where the IK last held it; the IK moves the
        new support foot from where the last joint targets put it (the commanded landing point,
        unless a joint speed limit cut the motion short) to the measured landing point over
        ``support_blend_cycles``; the next cycle is a transfer cycle (``transfer_zmp``).
        """
        new = -self._support.side
        landed = self.foot_poses[new][1].copy()
        landed[2] = 0.0
        q = self._q_cmd[:6] if new == LEFT else self._q_cmd[6:]
        landed_cmd = np.asarray(self._torso_cmd) + self.kin.leg_fk(side_name(new), np.array(q))[1]
        old = self._support.switch(landed, landed_cmd)
        self._swing = ScalarSwing(old, self.config.swing_height)
        self._transfer = self.config.transfer_zmp == "hold"
        self.step_index += 1

    # ------------------------------------------------------------------ sensing
    def _measure(self) -> None:
        """Read the world: true and sensed measurements, torso pose, link states, fall detection."""
        com, com_vel, (tpos, torn), states = self.world.sense_body()
        f_left, f_right, other, cop = self.world.foot_contacts()
        # torso and foot poses as arrays only when asked for (torso_pose, foot_poses)
        self._torso_raw = (tpos, torn)
        self._torso = None
        self._link_states = states
        self._foot_poses = None
        zmp = None if cop is None else np.array(cop)
        cop_x, cop_y = (None, None) if cop is None else cop
        self._true = Measurement(
            np.array(com),
            np.array(com_vel),
            zmp,
            {LEFT: f_left, RIGHT: f_right, "other": other},
            (com[0], com[1], com_vel[0], com_vel[1], cop_x, cop_y),
            self._compensation.offset,
        )
        self._meas = self._sensors.observe(self._true)
        self.torso_tilt = torso_tilt(torn)
        cfg = self.config
        if tpos[2] < cfg.fall_height or self.torso_tilt > cfg.fall_tilt:
            self.fallen = True

    def _make_observer(self) -> LipmObserver:
        """The Kalman filter of :attr:`BulletConfig.estimator` ``"observer"``: the model-error floors
        and the configured sensor noise add in the measurement covariances."""
        cfg, b = self.config, self.balance
        noise = ObserverNoise(
            com_std=math.hypot(cfg.observer_com_std, cfg.com_noise),
            com_vel_std=math.hypot(cfg.observer_com_vel_std, cfg.com_vel_noise),
            zmp_std=math.hypot(cfg.observer_zmp_std, cfg.zmp_noise),
            accel_std=cfg.observer_accel_std,
            force_rate_std=cfg.observer_force_rate_std,
            zmp_rate_std=cfg.observer_zmp_rate_std,
        )
        return LipmObserver(*discretise(b.dt, b.com_height, b.gravity), noise, cfg.sensor_delay)

    def _estimate(self) -> tuple:
        """``(observation, command start)``: the LIPM states ``((c, c_dot, p) x, (c, c_dot, p) y)``
        the planners see and the commanded CoM starts from in the next cycle."""
        estimator = self.config.estimator
        if estimator == "blend":
            m = self._meas
            x = estimate_lipm_state(self._x_des, m.planar, m.compensation, self.config.state_feedback)
            return x, x
        if estimator == "observer":
            m = self._meas
            self._x_obs = self._observer.update(self._x_prior, m.planar, m.compensation)
            (ocx, ovx, _), (ocy, ovy, _) = self._x_obs
        else:  # ground truth: the simulator's CoM and velocity, the swing compensation taken out
            t = self._true
            (ocx, ovx, _), (ocy, ovy, _) = estimate_lipm_state(self._x_des, t.planar, t.compensation, (1.0, 1.0, 0.0))
        s = self.config.command_feedback
        (dcx, dvx, dpx), (dcy, dvy, dpy) = self._x_des
        command = (
            (dcx + s * (ocx - dcx), dvx + s * (ovx - dvx), dpx),
            (dcy + s * (ocy - dcy), dvy + s * (ovy - dvy), dpy),
        )
        return ((ocx, ovx, dpx), (ocy, ovy, dpy)), command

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
    def support_side(self) -> int:
        """Support side, :data:`LEFT` or :data:`RIGHT`."""
        return self._support.side

    @property
    def support_name(self) -> str:
        """``"left"`` or ``"right"``."""
        return side_name(self._support.side)

    @property
    def support_foot_position(self) -> np.ndarray:
        """World position (3,) of the support foot centre as held by the engine (m)."""
        return self._support.position.copy()

    @property
    def foot_poses(self) -> dict:
        """Measured foot-centre poses ``{LEFT: (R, p), RIGHT: (R, p)}`` in world (m)."""
        if self._foot_poses is None:
            states, offset = self._link_states, self._foot_offset
            self._foot_poses = {
                side: foot_pose(*states[slot][4:6], offset) for side, slot in self.world.foot_slots.items()
            }
        return self._foot_poses

    @property
    def torso_pose(self) -> tuple:
        """Measured torso frame ``(position (3,) m, quaternion xyzw)`` in world."""
        if self._torso is None:
            self._torso = (np.array(self._torso_raw[0]), np.array(self._torso_raw[1]))
        return self._torso

    @property
    def lipm_state(self) -> np.ndarray:
        """LIPM state (2, 3) ``[c, c_dot, p]`` per plane (x, y) in world that the planners see:
        the estimate; with ``"observer"`` and ``"ground_truth"`` the estimated CoM and velocity
        with the commanded ZMP (:attr:`desired_state`'s ``p``, not the filter's)."""
        return np.array(self._x_hat)

    @property
    def lipm_state_support(self) -> np.ndarray:
        """Estimated LIPM state (2, 3) in the support-foot frame."""
        (cx, vx, px), (cy, vy, py) = self._x_hat
        sx, sy = self._support.position[:2].tolist()
        return np.array(((cx - sx, vx, px - sx), (cy - sy, vy, py - sy)))

    @property
    def swing_compensation(self) -> tuple:
        """Swing compensation ``(d_x, d_y, d_dot_x, d_dot_y)`` in the commanded CoM now (m, m/s).

        See :attr:`BulletConfig.swing_compensation`; the commanded CoM is the desired LIPM CoM
        (:attr:`desired_state`) plus the command blend plus this offset.
        """
        return self._compensation.offset

    @property
    def commanded_state(self) -> np.ndarray:
        """LIPM state (2, 3) ``[c, c_dot, p]`` per plane (x, y), world, that the commanded CoM starts
        from in the next cycle: :attr:`lipm_state` with ``"blend"``, else the command's own state
        (:attr:`BulletConfig.command_feedback`)."""
        return np.array(self._x_cmd)

    @property
    def desired_state(self) -> np.ndarray:
        """Desired LIPM state (2, 3) commanded in the last cycle, world."""
        return np.array(self._x_des)

    @property
    def joint_targets(self) -> np.ndarray:
        """Last commanded leg joint angles (12,), left then right, hip to ankle (rad)."""
        return np.array(self._q_cmd)

    def leg_joint_angles(self) -> np.ndarray:
        """Measured leg joint angles (12,), left then right (rad)."""
        return self.world.leg_joint_angles()
