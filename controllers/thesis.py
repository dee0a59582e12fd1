"""The thesis's simultaneous multi-strategy optimiser (Wang 2015, Sec. 4.3).

Every cycle, for every candidate remaining duration ``s'_c`` of the current step (all whole
cycles the step-duration limits allow, shorter and longer than planned), and for each plane:

* the future reference (4.3): ``p_ref(k) + dt sum u'`` inside the current step, then one
  constant ZMP per following footstep at ``m'_c`` plus the cumulative nominal offsets;
* the non-divergent condition (3.14) on it is one linear equality (4.15),
  ``sum_j a_j u'_j + b m'_c + c_bar = 0`` with ``a_j = dt G_sum(j+1, s'_c)``,
  ``b = G_sum(s'_c+1, N_L)`` and ``c_bar`` the state / fixed-reference part (4.16, corrected:
  cumulative following offsets instead of ``(n-1) m``);
* the energy (4.11) ``J2 = alpha sum_{j<s'_c} u'_j^2 + beta (m'_c - m_nom)^2`` is minimised
  under it in closed form (Lagrange, corrected (4.17)-(4.21); ``DESIGN.md`` §3). With
  ``r = b m_nom + c_bar`` and ``D = beta |a|^2 + alpha b^2``::

      u'_j = -beta r a_j / D,   m'_c = m_nom - alpha r b / D,   J2 = alpha beta r^2 / D

  (equivalently ``lambda = r / (|a|^2/2alpha + b^2/2beta)``); ``beta -> 0`` gives the
  step-position-only solution ``m'_c = -c_bar / b``, ``beta -> inf`` keeps ``m'_c = m_nom``.

The duration is one number for both planes: the cost of a candidate is ``J2_x + J2_y`` plus a
large penalty (:attr:`ThesisController.penalty`) for each violated constraint class — the last
current-step reference ZMP (4.23) outside the support polygon in either plane (since every
``u'_j`` of a plane has one sign, (4.22) reduces to that point), or a landing outside the step
limits / the no-crossing bound in either plane. The least-cost candidate wins even when every
candidate is penalised (Sec. 4.3); its landing is then clipped to the limits before the preview
law (3.8) turns the modified reference into the applied ``u(k)``. All candidates of all envs are
evaluated at once with prefix sums (:class:`~nao_balance_env.planning.ReferenceSums`).

Choices where the thesis is silent: ``m_nom`` is the step's *nominal* landing (not the last
modified one); the current-step reference starts at the env's ``zmp_ref`` (the ZMP the last
action commanded); the candidate range is the env's allowed remaining time
(``step_duration_min .. step_duration_max``); ties go to the shortest candidate.

Weights and units: ``alpha`` in s^2/m^2 (per (m/s)^2 of ZMP rate, summed per cycle) and
``beta`` in 1/m^2. The thesis's Chapter 5 values ``alpha = 1, beta = 0.001`` are in mm/ms units
(``u`` in mm/ms equals ``u`` in m/s, ``(dm)^2`` in mm^2 is 1e6 x m^2), i.e. ``alpha = 1``,
``beta = 1000`` here, the defaults.
"""

from __future__ import annotations

import numpy as np

from nao_balance_env.lipm import dot3

from .base import Controller, Situation

__all__ = ["ThesisController", "THESIS_ALPHA", "THESIS_BETA"]

THESIS_ALPHA = 1.0
"""Thesis Ch. 5 ``alpha`` in SI units (s^2/m^2); 1 in mm/ms units."""
THESIS_BETA = 1000.0
"""Thesis Ch. 5 ``beta`` in SI units (1/m^2); 0.001 in mm units."""

_TOL = 1e-12  # m: landing-limit tolerance for float32 observations


class ThesisController(Controller):
    """Simultaneous optimisation of ZMP rate, step duration and step position (Sec. 4.3).

    Args:
        config, obs_names: see :class:`~controllers.base.Controller`.
        alpha: weight of the ZMP rates (s^2/m^2), >= 0.
        beta: weight of the landing change (1/m^2), >= 0; ``alpha + beta > 0``.
        penalty: cost added per violated constraint class (dimensionless, like ``J2``).
        landing_limits: ``"penalty"`` (default, as ``DESIGN.md`` §3 asks: a candidate whose
            landing breaks a step limit is penalised, and the chosen landing is clipped) or
            ``"clamp"`` (the exact box-constrained minimiser: the landing on the bound and ``u'``
            absorbing the rest of the residual; then only the polygon is penalised).
    """

    name = "thesis"

    def __init__(self, config, obs_names=None, alpha: float = THESIS_ALPHA, beta: float = THESIS_BETA,
                 penalty: float = 1e6, landing_limits: str = "penalty") -> None:  # fmt: skip
        super().__init__(config, obs_names)
        if landing_limits not in ("penalty", "clamp"):
            raise ValueError(f"landing_limits must be 'penalty' or 'clamp', got {landing_limits!r}")
        self.landing_limits = landing_limits
        for label, value in (("alpha", alpha), ("beta", beta), ("penalty", penalty)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
        if alpha == 0 and beta == 0:
            raise ValueError("alpha and beta cannot both be 0")
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.penalty = float(penalty)
        self._offsets_k = np.arange(config.step_cycles_max)
        self._poly_mid = np.array([sum(config.polygon_x), sum(config.polygon_y)]) / 2.0
        self._poly_half = np.array([config.polygon_x[1] - config.polygon_x[0], config.polygon_y[1] - config.polygon_y[0]]) / 2.0
        # per-candidate tables, row s: [kappa/r, (m_nom - m')/r, J2/r^2, (p_ref - last)/r,
        # 1/|a|^2, dt sum_j a_j, P[s], P[N] - P[s], tail_1(s) .. tail_nf(s)]; with r the residual of the
        # nominal plan, D = beta |a|^2 + alpha b^2: kappa = beta r / D, m' = m_nom - alpha b r / D,
        # J2 = alpha beta r^2 / D, last = p_ref - kappa dt sum_j a_j
        rs = self.sums
        s_all = np.arange(rs.n + 1)
        s_all[0] = 1  # row 0 is never a candidate
        b = rs.P[rs.n] - rs.P[s_all]
        den = self.beta * rs.h_p(s_all) + self.alpha * b**2
        tails = rs.tail_table(rs.P, config.n_following)
        a2 = rs.h_p(s_all)
        self._tables = np.column_stack(
            [self.beta / den, self.alpha * b / den, self.alpha * self.beta / den,
             self.beta * rs.sum_a(s_all) / den, 1.0 / a2, rs.sum_a(s_all), rs.P[s_all], b, tails]
        )  # fmt: skip
        self._n_fixed = 6  # the columns from here on multiply [p_ref, m_nom, offsets]
        self._tables.setflags(write=False)

    def solve(self, sit: Situation, candidates: np.ndarray):
        """Closed-form optimum per plane for candidate durations ``(n, K)``.

        Returns a dict of ``(n, K, 2)`` arrays ``kappa`` (rate-profile scale, see
        :mod:`nao_balance_env.planning`), ``landing`` (m), ``J2``, ``last_zmp`` (m) and ``r``
        (the non-divergent residual of the nominal-landing, constant-ZMP plan, m).
        """
        tab = self._tables[candidates]  # (n, K, 6 + n_following)
        # r = C(A - B G_x) x + p_ref P[s] + m_nom (P[N] - P[s]) + sum_n F_n tail_n(s)
        coef = np.concatenate(
            [sit.p_ref[:, None, :], sit.landing_nominal[:, None, :], np.swapaxes(sit.offsets, 1, 2)], axis=1
        )  # (n, 2 + n_following, 2)
        k = self._n_fixed
        # stacked matmul: one (K, 2 + n_f) @ (2 + n_f, 2) product per env, the same whatever the
        # batch size (unlike a 2-D ``x @ v``, which BLAS blocks by the number of rows)
        r = dot3(sit.x, self.gains.closed_loop_row)[:, None, :] + np.matmul(tab[..., k:], coef)
        m_nom = sit.landing_nominal[:, None, :]
        kappa = r * tab[..., 0:1]
        landing = m_nom - r * tab[..., 1:2]
        j2 = r * r * tab[..., 2:3]
        free = landing
        if self.landing_limits == "clamp":
            # J2 is convex in m'_c: where the free optimum breaks a bound, the bounded optimum has
            # m'_c on that bound and u' alone absorbs the rest of the non-divergent residual
            landing = np.clip(free, sit.landing_lo[:, None, :], sit.landing_hi[:, None, :])
            at = landing != free
            if at.any():
                r_fix = r + tab[..., 7:8] * (landing - m_nom)  # b m' + c_bar
                kappa = np.where(at, r_fix * tab[..., 4:5], kappa)
                j2 = np.where(at, self.alpha * r_fix * r_fix * tab[..., 4:5] + self.beta * (landing - m_nom) ** 2, j2)
        last = sit.p_ref[:, None, :] - kappa * tab[..., 5:6]
        return {"kappa": kappa, "landing": landing, "landing_free": free, "J2": j2, "last_zmp": last, "r": r}

    @property
    def last_info(self) -> dict:
        """Diagnostics of the last decision, per env: chosen remaining cycles, landing (clipped
        and unclipped), ``kappa``, ``J2``, which constraint classes the choice violates,
        ``n_feasible`` candidates, the duration ``J2`` alone would pick and whether the polygon
        or a step limit excluded it (the active constraint), the last current-step ZMP (m)."""
        if self._decision is None:
            return {}
        rows, best, cand, valid, energy, zmp_bad, land_bad, sol, s_best, kappa, landing, free = self._decision
        free_best = np.argmin(np.where(valid, energy, np.inf), axis=1)
        return {
            "remaining_cycles": s_best,
            "landing": landing,
            "landing_unclipped": free,
            "kappa": kappa,
            "J2": energy[rows, best],
            "zmp_violation": zmp_bad[rows, best],
            "landing_violation": land_bad[rows, best],
            "n_feasible": np.sum(valid & ~zmp_bad & ~land_bad, axis=1),
            "unconstrained_remaining_cycles": cand[rows, free_best],
            "excluded_by_polygon": zmp_bad[rows, free_best] & (free_best != best),
            "excluded_by_step_limit": land_bad[rows, free_best] & (free_best != best),
            "last_zmp": sol["last_zmp"][rows, best],
        }

    @last_info.setter
    def last_info(self, value) -> None:  # the base class initialises it
        self._decision = None

    def act(self, sit: Situation) -> np.ndarray:
        """One decision per env: evaluate all candidates, pick the least penalised ``J2``."""
        n = sit.x.shape[0]
        cand = sit.remaining_lo[:, None] + self._offsets_k
        valid = cand <= sit.remaining_hi[:, None]
        np.minimum(cand, sit.remaining_hi[:, None], out=cand)
        sol = self.solve(sit, cand)
        # the polygon is static configuration: (4.23) checked against its centre and half-size
        zmp_bad = (np.abs(sol["last_zmp"] - self._poly_mid) > self._poly_half).any(axis=-1)
        land = sol["landing"]
        land_bad = ((land < sit.landing_lo[:, None, :] - _TOL) | (land > sit.landing_hi[:, None, :] + _TOL)).any(axis=-1)
        energy = sol["J2"].sum(axis=-1)
        cost = np.where(valid, energy + self.penalty * (zmp_bad.astype(float) + land_bad), np.inf)
        best = np.argmin(cost, axis=1)
        rows = np.arange(n)
        s_best = cand[rows, best]
        kappa = sol["kappa"][rows, best]
        free_landing = land[rows, best]
        landing = np.clip(free_landing, sit.landing_lo, sit.landing_hi)
        u = self.law(sit, sit.p_ref, kappa, s_best, landing)
        self._decision = (rows, best, cand, valid, energy, zmp_bad, land_bad, sol, s_best, kappa, landing, free_landing)
        return self.assemble(u, landing, s_best)
