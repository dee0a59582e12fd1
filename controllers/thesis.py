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
    """

    name = "thesis"

    def __init__(self, config, obs_names=None, alpha: float = THESIS_ALPHA, beta: float = THESIS_BETA,
                 penalty: float = 1e6) -> None:  # fmt: skip
        super().__init__(config, obs_names)
        for label, value in (("alpha", alpha), ("beta", beta), ("penalty", penalty)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
        if alpha == 0 and beta == 0:
            raise ValueError("alpha and beta cannot both be 0")
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.penalty = float(penalty)
        n_cand = config.step_cycles_max
        self._offsets_k = np.arange(n_cand)
        rs = self.sums
        s_all = np.arange(rs.n + 1)
        s_all[0] = 1
        self._h_p = rs.h_p(s_all)
        self._sum_a = rs.sum_a(s_all)

    def solve(self, sit: Situation, candidates: np.ndarray):
        """Closed-form optimum per plane for candidate durations ``(n, K)``.

        Returns a dict of ``(n, K, 2)`` arrays ``kappa`` (rate-profile scale, see
        :mod:`nao_balance_env.planning`), ``landing`` (m), ``J2``, ``last_zmp`` (m) and the
        ``(n, K)`` arrays ``a_norm2`` and ``b``.
        """
        rs = self.sums
        s = candidates
        ps = rs.P[s]
        b = rs.P[rs.n] - ps  # (n, K)
        a2 = self._h_p[s]
        s3 = s[..., None]
        base = (sit.x @ self.gains.closed_loop_row)[:, None, :]  # (n, 1, 2)
        cbar = base + sit.p_ref[:, None, :] * ps[..., None] + rs.following(rs.P, s3, sit.offsets[:, None, :, :])
        m_nom = sit.landing_nominal[:, None, :]
        r = b[..., None] * m_nom + cbar
        den = self.beta * a2[..., None] + self.alpha * b[..., None] ** 2
        kappa = self.beta * r / den
        landing = m_nom - self.alpha * r * b[..., None] / den
        j2 = self.alpha * self.beta * r * r / den
        last = sit.p_ref[:, None, :] - kappa * self._sum_a[s][..., None]
        return {
            "kappa": kappa,
            "landing": landing,
            "J2": j2,
            "last_zmp": last,
            "a_norm2": a2,
            "b": b,
        }

    def act(self, sit: Situation) -> np.ndarray:
        """One decision per env: evaluate all candidates, pick the least penalised ``J2``."""
        n = sit.x.shape[0]
        cand = sit.remaining_lo[:, None] + self._offsets_k[None, :]
        valid = cand <= sit.remaining_hi[:, None]
        cand = np.minimum(cand, sit.remaining_hi[:, None])
        sol = self.solve(sit, cand)
        lo = sit.polygon_lo[:, None, :]
        hi = sit.polygon_hi[:, None, :]
        zmp_bad = np.any((sol["last_zmp"] < lo) | (sol["last_zmp"] > hi), axis=-1)
        land = sol["landing"]
        llo = sit.landing_lo[:, None, :]
        lhi = sit.landing_hi[:, None, :]
        land_bad = np.any((land < llo - _TOL) | (land > lhi + _TOL), axis=-1)
        energy = sol["J2"].sum(axis=-1)
        cost = energy + self.penalty * (zmp_bad.astype(float) + land_bad.astype(float))
        cost = np.where(valid, cost, np.inf)
        best = np.argmin(cost, axis=1)
        rows = np.arange(n)
        s_best = cand[rows, best]
        kappa = sol["kappa"][rows, best]
        landing = np.clip(land[rows, best], sit.landing_lo, sit.landing_hi)
        u = self.law(sit, sit.p_ref, kappa, s_best, landing)
        free_best = np.argmin(np.where(valid, energy, np.inf), axis=1)
        self.last_info = {
            "remaining_cycles": s_best,
            "landing": landing,
            "landing_unclipped": land[rows, best],
            "kappa": kappa,
            "J2": energy[rows, best],
            "zmp_violation": zmp_bad[rows, best],
            "landing_violation": land_bad[rows, best],
            "n_feasible": np.sum(valid & ~zmp_bad & ~land_bad, axis=1),
            # the duration J2 alone would pick, and what excluded it when it differs
            "unconstrained_remaining_cycles": cand[rows, free_best],
            "excluded_by_polygon": zmp_bad[rows, free_best] & (free_best != best),
            "excluded_by_step_limit": land_bad[rows, free_best] & (free_best != best),
            "last_zmp": sol["last_zmp"][rows, best],
        }
        return self.assemble(u, landing, s_best)
