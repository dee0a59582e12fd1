"""Evaluation harness (point-mass backend): every controller on the same episode specs.

:func:`evaluate` runs each named controller on a suite with the batched backend and returns a
per-controller summary (success count, rate, Wilson 95% interval, mean energy, adjustments) and
the per-episode records; :func:`write_outputs` writes them as CSV / JSON / Markdown and a PNG of
success against push impulse.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

import controllers as ctl

from .config import BalanceConfig
from .rollout import run_batch
from .stats import wilson_interval
from .suites import Suite

__all__ = ["evaluate", "write_outputs", "markdown_table"]


def evaluate(names, suite: Suite, config: BalanceConfig | None = None) -> dict:
    """Run controllers ``names`` (as in :func:`controllers.make`) on every episode of ``suite``."""
    config = config or BalanceConfig()
    results = {}
    for name in names:
        controller = ctl.make(name, config)
        res = run_batch(controller, config, suite.specs, suite.n_cycles)
        k = int(res.success.sum())
        n = len(suite)
        lo, hi = wilson_interval(k, n)
        results[name] = {
            "summary": {
                "episodes": n,
                "successes": k,
                "success_rate": k / n,
                "ci95": [lo, hi],
                "mean_energy": float(np.mean(res.energy)),
                "mean_landing_adjustments": float(np.mean(res.landing_adjustments)),
                "mean_duration_adjustments": float(np.mean(res.duration_adjustments)),
            },
            "episodes": res,
        }
    return results


def markdown_table(results: dict, title: str = "") -> str:
    """Markdown table of the summaries."""
    lines = [f"### {title}", ""] if title else []
    lines += [
        "| controller | successes | episodes | success rate | 95% CI (Wilson) | mean sum u^2 ((m/s)^2) |",
        "|---|---:|---:|---:|---|---:|",
    ]
    for name, r in results.items():
        s = r["summary"]
        lines.append(
            f"| {name} | {s['successes']} | {s['episodes']} | {s['success_rate']:.3f} | "
            f"[{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}] | {s['mean_energy']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def write_outputs(results: dict, suite: Suite, out: Path) -> dict:
    """Write ``episodes.csv``, ``summary.json``, ``summary.md`` and ``success_vs_impulse.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    impulses = np.array([sum(np.hypot(*p.impulse) for p in s.pushes) for s in suite.specs])
    with open(out / "episodes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "episode", "label", "impulse_Ns", "success", "fall_time_s", "worst_margin_m",
                    "energy_m2_s2", "landing_adjustments", "duration_adjustments"])  # fmt: skip
        for name, r in results.items():
            e = r["episodes"]
            for i, spec in enumerate(suite.specs):
                w.writerow([name, i, spec.label, f"{impulses[i]:.6g}", int(e.success[i]), f"{e.fall_time[i]:.6g}",
                            f"{e.worst_margin[i]:.6g}", f"{e.energy[i]:.6g}", int(e.landing_adjustments[i]),
                            int(e.duration_adjustments[i])])  # fmt: skip
    summary = {name: r["summary"] for name, r in results.items()}
    meta = {"suite": suite.name, "version": suite.version, "seed": suite.seed, "backend": "lipm"}
    (out / "summary.json").write_text(json.dumps({"suite": meta, "controllers": summary}, indent=2))
    (out / "summary.md").write_text(markdown_table(results, f"{suite.name} v{suite.version}, seed {suite.seed}"))
    if impulses.max() > 0:
        _plot_success(results, impulses, out / "success_vs_impulse.png", suite.name)
    return summary


def _plot_success(results: dict, impulses: np.ndarray, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.linspace(0.0, impulses.max() * 1.0001, 9)
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, r in results.items():
        ok = r["episodes"].success
        rate = [ok[(impulses >= a) & (impulses < b)].mean() if np.any((impulses >= a) & (impulses < b)) else np.nan
                for a, b in zip(edges[:-1], edges[1:], strict=False)]  # fmt: skip
        ax.plot(centres, rate, marker="o", label=name)
    ax.set_xlabel("push impulse (N s)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
