"""Does the residual beat its planner? Residual RL on the point mass, held-out episodes (not a test).

For each base (``thesis``, ``nominal``) and each training seed, trains a residual with the
package's default recipe (:func:`nao_balance_env.rl.train`, ``backend="lipm"``: the native
vector env, 10-25 N training pushes, residual scale (0.3, 0.3, 0.04, 0.04, 0.08)), and an
end-to-end PPO policy with the same budget (:mod:`nao_balance_env.rl.end_to_end`: the middle
of the action space as the base, the residual scaled by its half-widths: no planner under it). Two trainings run at a time (one per core).

Each trained policy's validation-best model (``RUN/best``, chosen on validation seeds 3*10^6 + s,
disjoint from the test seeds) is evaluated by :func:`nao_balance_env.harness.evaluation.evaluate`
on two held-out suites, seed 10^6 (every training seed is below 10^6):

* ``push-random``, 1 000 episodes (the suite of the issue's yardstick: thesis 574, NK 539,
  Urata 525, nominal 313, the best of the four per episode 639);
* ``push-random-mid``, 1 000 episodes of 10-25 N pushes, where the planners differ.

Reported per suite: each planner's successes, the oracle (an episode counts if any of the four
planners survives it), each residual's successes, its exact McNemar p against its base and
against the oracle, and over seeds the gain in percentage points: mean, IQM and a 95 % bootstrap
interval of the mean (10 000 resamples of the seeds).

Run: ``PYTHONPATH=. python3 benchmarks/bench_residual.py --json FILE`` (about 32 minutes on 2
cores with the defaults; ``--seeds 1 --e2e-seeds 0`` for one residual in about 5). The run
directories go to ``--out`` (default ``results/bench_residual``, then ``-2``, ...; never replaced).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from nao_balance_env.disturbances.suites import make_suite
from nao_balance_env.harness.evaluation import evaluate
from nao_balance_env.harness.outputs import check_target, default_target
from nao_balance_env.harness.stats import mcnemar_exact
from nao_balance_env.rl import heldout_seed
from nao_balance_env.rl.end_to_end import END_TO_END

PLANNERS = ("thesis", "nishiwaki_kagami", "urata", "nominal")
SUITES = ("push-random", "push-random-mid")


def _train(job: dict) -> dict:
    from nao_balance_env.rl import train

    # the end-to-end base gets the whole action space as its scale and no base action (train's defaults)
    out = train(job["base"], job["out"], seed=job["seed"], timesteps=job["timesteps"], overwrite=job["overwrite"])
    return {**job, "wall_s": out["wall_s"], "steps": out["steps"], "steps_per_s": out["steps_per_s"]}


def gain_stats(gains: list[float], seed: int = 0) -> dict:
    """Mean, IQM and 95 % bootstrap interval of the mean of per-seed gains (percentage points)."""
    g = np.asarray(gains, dtype=float)
    if g.size == 0:
        return {}
    rng = np.random.default_rng(seed)
    means = rng.choice(g, size=(10_000, g.size), replace=True).mean(axis=1)
    s = np.sort(g)
    cut = int(np.floor(0.25 * s.size))
    iqm = float(s[cut : s.size - cut].mean()) if s.size - 2 * cut > 0 else float(s.mean())
    return {
        "mean": float(g.mean()),
        "iqm": iqm,
        "ci95": [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))],
    }


def plot_curves(runs: list[dict], path: Path) -> None:
    """Every run's validation success vs environment steps in one figure, the bases as lines."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    colours = {}
    for run in runs:
        rows = list(csv.DictReader((Path(run["out"]) / "validation.csv").open()))
        colour = colours.setdefault(run["base"], f"C{len(colours)}")
        steps = [int(r["timesteps"]) for r in rows]
        label = run["base"] if run["seed"] == 0 else None
        ax.plot(steps, [100 * float(r["success_rate"]) for r in rows], color=colour, alpha=0.7, label=label)
        if run["base"] != END_TO_END and run["seed"] == 0:
            ax.axhline(100 * float(rows[0]["base_success_rate"]), color=colour, linestyle="--", linewidth=1)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("validation success (%)")
    ax.set_title("residuals (solid, one line per seed) and their bases alone (dashed)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate_runs(trained: list[dict], bases: list[str], episodes: int) -> dict:
    """Evaluate every trained run's best model and the planners on the held-out suites."""
    report: dict = {
        "timesteps": trained[0]["steps"],
        "wall_s": [round(t["wall_s"], 1) for t in trained],
        "runs": trained,
    }
    for suite_name in SUITES:
        suite = make_suite(suite_name, seed=heldout_seed(0), episodes=episodes)
        names = [*PLANNERS, *(f"residual:{Path(t['out']) / 'best'}" for t in trained)]
        res = evaluate(names, suite, workers=2, reference="thesis")
        ok = {n: np.asarray(res[n]["episodes"]["success"], dtype=bool) for n in names}
        oracle = np.any([ok[n] for n in PLANNERS], axis=0)
        block: dict = {"planners": {n: int(ok[n].sum()) for n in PLANNERS}, "oracle": int(oracle.sum())}
        for base in [*bases, END_TO_END]:
            runs = [t for t in trained if t["base"] == base]
            if not runs:
                continue
            rows = []
            for t in runs:
                mine = ok[f"residual:{Path(t['out']) / 'best'}"]
                row = {"seed": t["seed"], "success": int(mine.sum()), "vs_oracle": mcnemar_exact(mine, oracle)}
                if base != END_TO_END:
                    row["vs_base"] = mcnemar_exact(mine, ok[base])
                    row["gain_pp"] = 100.0 * (mine.mean() - ok[base].mean())
                rows.append(row)
            key = "end_to_end" if base == END_TO_END else f"residual_on_{base}"
            block[key] = {"seeds": rows}
            if base != END_TO_END:
                block[key]["gain"] = gain_stats([r["gain_pp"] for r in rows])
        report[suite_name] = block
        print(json.dumps({suite_name: block}, indent=1), flush=True)
    main_block = report["push-random"]
    if "residual_on_thesis" in main_block:
        first = main_block["residual_on_thesis"]["seeds"][0]
        report.update(
            base_success=main_block["planners"]["thesis"],
            residual_success=first["success"],
            mcnemar_p=first["vs_base"]["p_value"],
            gain_seeds=[r["gain_pp"] for r in main_block["residual_on_thesis"]["seeds"]],
        )
    if "end_to_end" in main_block:
        report["end_to_end_success"] = [r["success"] for r in main_block["end_to_end"]["seeds"]]
    return report


def write_report(report: dict, path: Path, json_path=None) -> None:
    """Write ``report`` to ``path`` (and to ``json_path`` if given) and print it."""
    text = json.dumps(report, indent=2)
    Path(path).write_text(text)
    if json_path:
        Path(json_path).write_text(text)
    print(text)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", help="write the report to this JSON file")
    p.add_argument("--bases", default="thesis,nominal", help="comma-separated base planners")
    p.add_argument("--seeds", type=int, default=5, help="training seeds per base")
    p.add_argument("--e2e-seeds", type=int, default=1, help="training seeds of the end-to-end policy")
    p.add_argument("--timesteps", type=int, default=None, help="steps per run (default: the package's)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes of each held-out suite")
    p.add_argument("--workers", type=int, default=2, help="trainings at a time")
    p.add_argument("--out", default=None, help="run directories (default results/bench_residual[-N])")
    p.add_argument("--overwrite", action="store_true", help="use an occupied --out")
    p.add_argument(
        "--evaluate-only",
        metavar="DIR",
        help="evaluate the runs of an earlier report (DIR/report.json) again, without training; "
        "writes DIR/report-evaluated.json (then -2, ...)",
    )
    args = p.parse_args()
    bases = [b for b in args.bases.split(",") if b]
    if args.json:
        check_target(args.json, args.overwrite, "--overwrite")  # before any work: never replaced silently
    if args.evaluate_only:
        earlier = Path(args.evaluate_only)
        report = json.loads((earlier / "report.json").read_text())
        bases = sorted({r["base"] for r in report["runs"]} - {END_TO_END})  # the report's own
        report.update(evaluate_runs(report["runs"], bases, args.episodes))
        write_report(report, default_target(earlier / "report-evaluated.json"), args.json)
        return
    out = default_target("results/bench_residual") if args.out is None else check_target(args.out, args.overwrite)
    jobs = [
        {
            "base": b,
            "seed": s,
            "out": str(out / f"{b}-seed{s}"),
            "timesteps": args.timesteps,
            "overwrite": args.overwrite,
        }
        for b in bases
        for s in range(args.seeds)
    ]
    jobs += [
        {
            "base": END_TO_END,
            "seed": s,
            "out": str(out / f"end_to_end-seed{s}"),
            "timesteps": args.timesteps,
            "overwrite": args.overwrite,
        }
        for s in range(args.e2e_seeds)
    ]
    t0 = time.perf_counter()
    print(f"training {len(jobs)} policies, {args.workers} at a time, into {out}", flush=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        trained = []
        for done in pool.map(_train, jobs):
            trained.append(done)
            print(
                f"  trained {done['base']} seed {done['seed']}: {done['steps']} steps in {done['wall_s']:.0f} s",
                flush=True,
            )
    # the runs are recorded before the long evaluation, so that --evaluate-only can redo it
    (out / "report.json").write_text(json.dumps({"runs": trained, "status": "trained"}, indent=2))
    plot_curves(trained, out / "learning_curves.png")
    report = evaluate_runs(trained, bases, args.episodes)
    report["total_wall_s"] = round(time.perf_counter() - t0, 1)
    write_report(report, out / "report.json", args.json)


if __name__ == "__main__":
    main()
