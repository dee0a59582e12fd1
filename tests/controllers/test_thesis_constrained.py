"""thesis_constrained: exact constrained optimum vs a generic QP solver, vs thesis, batching, errors."""

import numpy as np
import pytest
import scipy.optimize

import controllers
import nao_balance_env  # noqa: F401
from controllers.base import Situation
from controllers.thesis_constrained import ThesisConstrainedController
from nao_balance_env import BalanceConfig
from nao_balance_env.core.gait import future_reference
from nao_balance_env.core.lipm import nondivergent_residual

CFG = BalanceConfig()


def _situation(rng, n, spread=1.0):
    """Random decoded observations with the thesis's polygon and step limits (left support);
    ``spread`` scales the state errors (large: many constraints active)."""
    x = np.stack(
        [
            rng.normal(0, 0.01 * spread, (n, 2)),
            rng.normal(0, 0.1 * spread, (n, 2)),
            rng.uniform(-0.02, 0.02, (n, 2)),
        ],
        -1,
    )
    return Situation(
        x=x,
        p_ref=rng.uniform([-0.045, -0.027], [0.045, 0.027], (n, 2)),
        side=np.ones(n, int),
        elapsed=np.zeros(n, int),
        remaining=rng.integers(1, 50, n),
        landing=np.zeros((n, 2)),
        landing_nominal=rng.uniform([0.0, -0.04], [0.05, -0.01], (n, 2)),
        offsets=rng.normal(0.0, 0.02, (n, 2, CFG.n_following)),
        landing_lo=np.tile([-0.09, -0.06], (n, 1)),
        landing_hi=np.tile([0.09, 0.0], (n, 1)),
        remaining_lo=np.ones(n, int),
        remaining_hi=np.full(n, 50),
        polygon_lo=np.tile([-0.05, -0.03], (n, 1)),
        polygon_hi=np.tile([0.05, 0.03], (n, 1)),
        step_cycles=np.full(n, 25),
    )


def _affine(ctl, sit, e, plane, s):
    """(3.14) on the explicit future reference as ``a . u' + b m' + c0`` (one batched call)."""
    n = ctl.gains.n_preview
    basis = np.zeros((s + 2, n))
    basis[np.arange(s), np.arange(s)] = 1.0
    landing = np.zeros(s + 2)
    landing[s + 1] = 1.0
    ref = future_reference(
        np.full(s + 2, sit.p_ref[e, plane]),
        basis,
        np.full(s + 2, s),
        landing,
        np.broadcast_to(sit.offsets[e, plane], (s + 2, CFG.n_following)),
        CFG.step_cycles,
        n,
        CFG.dt,
    )
    res = nondivergent_residual(ctl.gains, np.broadcast_to(sit.x[e, plane], (s + 2, 3)), ref)
    c0 = res[s]
    return res[:s] - c0, res[s + 1] - c0, c0


def _generic(ctl, sit, e, plane, s):
    """The full QP in the path variables ``v = [p_1 .. p_s, m']`` (every sample in the shrunk
    polygon, the landing in its limits, (3.14)): SLSQP, then an exact primal active-set
    refinement from SLSQP's active set (EQP solves, adding the most violated bound or releasing
    the most negative multiplier until the KKT conditions hold to 1e-13)."""
    alpha, beta, dt = ctl.alpha, ctl.beta, CFG.dt
    a, b, c0 = _affine(ctl, sit, e, plane, s)
    p0, m_nom = sit.p_ref[e, plane], sit.landing_nominal[e, plane]
    diff = np.c_[(np.eye(s) - np.eye(s, k=-1)) / dt, np.zeros(s)]  # u' = diff v - start
    start = np.zeros(s)
    start[0] = p0 / dt
    a_eq = a @ diff
    a_eq[s] += b
    b_eq = a @ start - c0
    hess = 2 * alpha * diff.T @ diff
    hess[s, s] += 2 * beta
    grad0 = -2 * alpha * diff.T @ start
    grad0[s] -= 2 * beta * m_nom
    lo = np.r_[np.full(s, sit.polygon_lo[e, plane] + ctl.margin), sit.landing_lo[e, plane]]
    hi = np.r_[np.full(s, sit.polygon_hi[e, plane] - ctl.margin), sit.landing_hi[e, plane]]
    scale = 1.0 / np.abs(hess).max()
    res = scipy.optimize.minimize(
        lambda v: scale * (0.5 * v @ hess @ v + grad0 @ v),
        np.clip(np.r_[np.full(s, p0), m_nom], lo, hi),
        jac=lambda v: scale * (hess @ v + grad0),
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "eq", "fun": lambda v: a_eq @ v - b_eq, "jac": lambda v: a_eq[None]}],
        options={"ftol": 1e-10, "maxiter": 30},
    )
    v = res.x
    fixed = np.where(v > hi - 1e-9, hi, np.where(v < lo + 1e-9, lo, np.nan))
    for _ in range(4 * s + 20):
        held = ~np.isnan(fixed)
        free = ~held
        nf = int(free.sum())
        kkt = np.block([[hess[np.ix_(free, free)], a_eq[free][:, None]], [a_eq[free][None], np.zeros((1, 1))]])
        rhs = np.r_[-(grad0[free] + hess[np.ix_(free, held)] @ fixed[held]), b_eq - a_eq[held] @ fixed[held]]
        sol = np.linalg.solve(kkt, rhs)
        v = fixed.copy()
        v[free] = sol[:nf]
        excess = np.where(free, np.maximum(v - hi, lo - v), 0.0)
        g = hess @ v + grad0 + sol[nf] * a_eq
        mult = np.where(held & (fixed == hi), -g, np.where(held, g, np.inf))
        if excess.max() > 1e-13:
            j = excess.argmax()
            fixed[j] = hi[j] if v[j] > hi[j] else lo[j]
        elif mult.min() < -1e-12:
            fixed[mult.argmin()] = np.nan
        else:
            break
    else:  # pragma: no cover - the refinement is finite for a strictly convex QP
        raise RuntimeError("active-set refinement did not converge")
    u = diff @ v - start
    return u, v[s], alpha * u @ u + beta * (v[s] - m_nom) ** 2


def _rates(ctl, sol, e, plane, c):
    """Explicit ``u'`` of the planner's solution for grid candidate ``c``."""
    s = c + 1
    a = CFG.dt * (ctl.sums.P[s] - ctl.sums.P[np.arange(s)])
    i = sol["plateau"][e, plane, c]
    return np.where(np.arange(s) < i, sol["x"][e, plane, c] * a + sol["y"][e, plane, c], 0.0)


@pytest.mark.slow
@pytest.mark.parametrize(("margin", "count"), [(0.0, 1000), (0.004, 200)])
def test_equals_generic_qp_solver(margin, count):
    """``count`` random feasible (env, plane, duration) instances, a quarter of them with an
    active constraint: cost, rates and landing equal the generic solver's to 1e-8."""
    rng = np.random.default_rng(7 if margin else 3)
    ctl = ThesisConstrainedController(CFG, margin=margin)
    sit = _situation(rng, 3 * count, spread=1.5)
    sol = ctl.plan(sit)
    kinds = {0: 0, 1: 0, 2: 0}
    checked = 0
    for e in range(sit.x.shape[0]):
        plane, c = int(rng.integers(0, 2)), int(rng.integers(0, ctl._grid.size))
        kind = int(sol["kind"][e, plane, c])
        if kind == 3:
            continue
        kinds[kind] += 1
        u, m, cost = _generic(ctl, sit, e, plane, c + 1)
        assert sol["cost"][e, plane, c] == pytest.approx(cost, abs=1e-8)
        np.testing.assert_allclose(_rates(ctl, sol, e, plane, c), u, rtol=0, atol=1e-8)
        assert sol["landing"][e, plane, c] == pytest.approx(m, abs=1e-8)
        checked += 1
        if checked == count:
            break
    assert checked == count
    assert kinds[1] >= count // 200 and kinds[2] >= count // 10, kinds


def test_last_sample_alone_does_not_suffice():
    """(4.23) fails for the constrained optimum: constraining only the last current-step sample
    lets the reference overshoot the bound in mid-step (the docstring's example)."""
    ctl = ThesisConstrainedController(CFG)
    s, dt = 25, CFG.dt
    a = dt * (ctl.sums.P[s] - ctl.sums.P[np.arange(s)])
    b = ctl.sums.P[ctl.sums.n] - ctl.sums.P[s]
    p0, hi, c_bar = 0.029, 0.03, 0.005
    # only the last sample constrained: u' = x a + y, (3.14) and dt sum u' = hi - p0, m' free
    res = scipy.optimize.minimize(
        lambda v: v[:s] @ v[:s] + 1000.0 * v[s] ** 2,
        np.zeros(s + 1),
        method="SLSQP",
        constraints=[
            {"type": "eq", "fun": lambda v: a @ v[:s] + b * v[s] + c_bar},
            {"type": "ineq", "fun": lambda v: hi - p0 - dt * v[:s].sum()},
        ],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    path = p0 + dt * np.cumsum(res.x[:s])
    assert path[-1] == pytest.approx(hi, abs=1e-9)
    assert path.max() > hi + 0.002  # overshoots by more than 2 mm
    assert res.x[0] > 0 > res.x[s - 1]  # the rates change sign


@pytest.mark.parametrize(("zmp_command", "command"), [("reference", "reference"), ("preview", "preview")])
def test_equals_thesis_when_no_constraint_is_active(zmp_command, command):
    """Where no candidate's closed-form optimum breaks a constraint, the action is thesis's
    (with the same command) bit for bit."""
    rng = np.random.default_rng(11)
    sit = _situation(rng, 400, spread=0.05)
    sit.p_ref[:] = 0.0
    sit.landing_lo[:] = -1.0
    sit.landing_hi[:] = 1.0
    mine = ThesisConstrainedController(CFG, zmp_command=zmp_command)
    theirs = controllers.ThesisController(CFG, command=command)
    sol = mine.plan(sit)
    quiet = (sol["kind"] == 0).all(axis=(1, 2))
    assert quiet.sum() > 300
    a, b = mine.act(sit), theirs.act(sit)
    np.testing.assert_array_equal(a[quiet], b[quiet])
    loud = _situation(rng, 200, spread=1.5)  # many active constraints: the two differ
    assert not np.array_equal(mine.act(loud), theirs.act(loud))


def _observations(n_envs, cycles=60, sigma=0.004, driver=None):
    from nao_balance_env import EpisodeSpec, GaussianStateErrors
    from nao_balance_env.backends.lipm import LipmBatch

    sim = LipmBatch(CFG)
    specs = [
        EpisodeSpec(gaussian_errors=(GaussianStateErrors(0, 400, sigma, 0.0, sigma, seed=i),)) for i in range(n_envs)
    ]
    sim.reset(specs)
    ctl = driver or controllers.make("thesis", CFG)
    for _ in range(cycles):
        sim.step(ctl.predict(sim.observe())[0])
    return sim.observe()


def test_batch_equals_single_runs():
    obs = _observations(64)
    ctl = controllers.make("thesis_constrained", CFG, margin=0.002, duration_weight=10.0)
    batch, _ = ctl.predict(obs)
    assert (ctl.last_info["kind"] >= 2).any()  # plateaus among them
    for i in range(obs.shape[0]):
        np.testing.assert_array_equal(ctl.predict(obs[i])[0], batch[i])


def test_infeasible_falls_back_to_least_violation():
    """No feasible candidate: the least-violating one, its landing on the drive-side limit and
    its reference on the polygon bound (the extreme plan)."""
    rng = np.random.default_rng(2)
    sit = _situation(rng, 50, spread=0.0)
    sit.x[:, 1, 1] = 1.0  # 1 m/s lateral CoM velocity to the left: no plan can absorb it
    ctl = ThesisConstrainedController(CFG)
    act = ctl.act(sit)
    info = ctl.last_info
    assert not info["feasible"].any()
    assert (info["violation"] > 0).all()
    np.testing.assert_array_equal(act[:, 3], sit.landing_hi[:, 1])  # lateral landing on the no-crossing bound
    sol = ctl.plan(sit)
    total = np.where((ctl._grid >= 1) & (ctl._grid <= 50), sol["violation"].sum(axis=1), np.inf)
    np.testing.assert_array_equal(info["remaining_cycles"], ctl._grid[total.argmin(axis=1)])


def test_duration_weight_keeps_the_planned_duration():
    obs = _observations(32)
    free = controllers.make("thesis_constrained", CFG)
    held = controllers.make("thesis_constrained", CFG, duration_weight=1e6)
    free.predict(obs)
    held.predict(obs)
    planned = np.rint(obs[:, free.index.step_remaining] / CFG.dt)
    feasible = held.last_info["feasible"]
    assert (free.last_info["remaining_cycles"] != planned).any()
    # a huge weight keeps every feasible env on the planned duration when that one is feasible
    changed = held.last_info["remaining_cycles"] != planned
    assert changed[feasible].sum() < (free.last_info["remaining_cycles"] != planned)[feasible].sum()


@pytest.mark.parametrize(
    "params",
    [{"alpha": 0.0}, {"alpha": -1.0}, {"beta": -1.0}, {"margin": float("nan")}, {"margin": -0.001}, {"margin": 0.03}]
    + [{"duration_weight": -1.0}, {"beta": float("inf")}],
)
def test_bad_parameters(params):
    with pytest.raises(ValueError):
        ThesisConstrainedController(CFG, **params)


def test_evaluate_policy_on_lipm_env():
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gym.make("NaoBalanceLIPM-v0")
    ctl = controllers.make("thesis_constrained", env)
    mean, _ = evaluate_policy(ctl, env, n_eval_episodes=2)
    assert np.isfinite(mean)


@pytest.mark.parametrize(("spread", "duration_weight"), [(0.3, 0.0), (1.5, 0.0), (1.5, 50.0), (4.0, 0.0)])
def test_act_equals_the_argmin_over_every_candidate(spread, duration_weight):
    """``act`` solves the plateau only where it can matter; its choice and its action equal
    those from :meth:`plan`'s every candidate (feasible, infeasible and mixed batches)."""
    rng = np.random.default_rng(int(spread * 10 + duration_weight))
    sit = _situation(rng, 400, spread=spread)
    sit.remaining_lo[:] = rng.integers(1, 20, 400)
    sit.remaining_hi[:] = sit.remaining_lo + rng.integers(0, 30, 400)
    ctl = ThesisConstrainedController(CFG, duration_weight=duration_weight)
    action = ctl.act(sit)
    info = ctl.last_info
    sol = ctl.plan(sit)
    allowed = (ctl._grid >= sit.remaining_lo[:, None]) & (ctl._grid <= sit.remaining_hi[:, None])
    total = sol["cost"].sum(axis=1)
    if duration_weight:
        change = (ctl._grid - sit.remaining[:, None]) * CFG.dt
        total = total + duration_weight * change * change  # act's association, for exact costs
    ok = sol["feasible"].all(axis=1) & allowed
    best = np.where(
        ok.any(axis=1),
        np.where(ok, total, np.inf).argmin(axis=1),
        np.where(allowed, sol["violation"].sum(axis=1), np.inf).argmin(axis=1),
    )
    rows = np.arange(400)
    np.testing.assert_array_equal(info["remaining_cycles"], ctl._grid[best])
    np.testing.assert_array_equal(info["feasible"], ok.any(axis=1))
    np.testing.assert_array_equal(info["kind"], sol["kind"][rows, :, best])
    np.testing.assert_array_equal(action[:, 2:4], sol["landing"][rows, :, best])
    pick = {key: sol[key][rows, :, best] for key in ("kind", "x", "y")}
    start = ctl._start_inside(sit)  # the plan's start: p_ref(k) in the shrunk polygon
    np.testing.assert_array_equal(action[:, 0:2], ctl._to_reference(start, pick, ctl._grid[best]))
    np.testing.assert_array_equal(info["cost"], total[rows, best])
    assert 0 < ok.any(axis=1).sum() < 400 or spread < 1.0  # mixed batches where it matters


def test_plateau_starts_with_the_drive_sign_form_a_prefix():
    """The bisection's premise: the ``i*`` whose last rate has the drive's sign are ``1 .. i_max``."""
    rng = np.random.default_rng(5)
    ctl = ThesisConstrainedController(CFG, margin=0.003)
    sit = _situation(rng, 300, spread=2.0)
    sit = ctl._start_inside(sit)
    base = ctl._costs(sit)
    t = np.flatnonzero(~base["feasible"])
    data = ctl._triples(base, t)
    s = data["s"]
    checked = 0
    for i in range(1, ctl._smax + 1):
        ok = ctl._last_ok(np.minimum(np.full_like(s, i), s), s, data)
        if i == 1:
            previous = ok
            continue
        valid = i <= s
        assert not np.any(ok & ~previous & valid), f"a gap before i* = {i}"
        previous = np.where(valid, ok, previous)
        checked += int(valid.sum())
    assert t.size > 1000 and checked > 10000


def test_reference_command_puts_the_next_zmp_inside_the_shrunk_polygon():
    """With ``zmp_command="reference"`` the ZMP the control produces is the plan's next
    reference: inside the polygon shrunk by the margin wherever a candidate is feasible."""
    margin = 0.004
    ctl = ThesisConstrainedController(CFG, margin=margin)
    obs = _observations(200, cycles=40, sigma=0.003, driver=ctl)  # p_ref(k) in the shrunk polygon
    sit = ctl.decode(obs.astype(np.float64))
    action = ctl.act(sit)
    p_next = sit.x[:, :, 2] + CFG.dt * action[:, 0:2]
    feasible = ctl.last_info["feasible"]
    inside = (p_next >= sit.polygon_lo + margin - 1e-12) & (p_next <= sit.polygon_hi - margin + 1e-12)
    assert feasible.sum() > 150
    assert inside[feasible].all()
    preview = ThesisConstrainedController(CFG, margin=margin, zmp_command="preview").act(sit)
    p_prev = sit.x[:, :, 2] + CFG.dt * preview[:, 0:2]
    assert not ((p_prev >= sit.polygon_lo + margin) & (p_prev <= sit.polygon_hi - margin)).all()


def test_bad_zmp_command():
    with pytest.raises(ValueError, match="zmp_command must be one of"):
        ThesisConstrainedController(CFG, zmp_command="direct")


def test_a_reference_just_outside_the_shrunk_polygon_is_planned_from_its_bound():
    """A reference the last plan put on the bound comes back through the float32 observation
    up to ~1e-9 m outside it; planned from there the plateau would find no start and the planner
    would take the extreme plan (a step at once in the closed-loop case that showed it)."""
    rng = np.random.default_rng(13)
    ctl = ThesisConstrainedController(CFG, margin=0.01)
    sit = _situation(rng, 300, spread=1.0)
    sit.p_ref[:, 1] = sit.polygon_lo[:, 1] + 0.01  # on the lateral bound B
    on = ctl.act(sit)
    info_on = ctl.last_info
    sit.p_ref[:, 1] -= 1e-9  # 1 nm outside
    off = ctl.act(sit)
    np.testing.assert_array_equal(ctl.last_info["feasible"], info_on["feasible"])
    np.testing.assert_array_equal(ctl.last_info["remaining_cycles"], info_on["remaining_cycles"])
    np.testing.assert_allclose(off, on, rtol=0, atol=1e-6)
    assert info_on["feasible"].sum() > 100 and (info_on["kind"][:, 1] == 2).sum() > 10


@pytest.mark.parametrize("name", ["thesis_constrained", "thesis", "dcm_step_timing"])
def test_reversed_remaining_bounds_name_the_env(name):
    sit = _situation(np.random.default_rng(0), 5)
    sit.remaining_lo[3], sit.remaining_hi[3] = 20, 10
    with pytest.raises(ValueError, match="remaining_lo = 20 exceeds remaining_hi = 10 cycles in env 3"):
        controllers.make(name, CFG).act(sit)
