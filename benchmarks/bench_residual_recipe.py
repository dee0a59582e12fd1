"""What made the residual work: the recipe's levers one at a time (not a test).

Trains a residual on ``thesis`` on the point mass (training seed 0) under four recipes that add
levers in turn (the last adds three), and an end-to-end policy, and evaluates each on the held-out ``push-random`` and
``push-random-mid`` suites (seed 10^6, 1 000 episodes) against ``thesis`` (exact McNemar):

1. ``previous``: the previous release's recipe (residual scale (0.2, 0.2, 0.02, 0.02, 0.05), 0-30 N
   training pushes, the env's reward weights, exploration ``log_std_init = -1``) on today's
   native vector env and PPO settings (64 envs, ``n_steps=128, batch_size=2048, n_epochs=5``), 1.5 M steps;
2. ``previous-6M``: the same, 6 M steps;
3. ``mid-pushes``: training pushes of 10-25 N only, where the planners differ;
4. ``default``: plus the package's residual scale (0.3, 0.3, 0.04, 0.04, 0.08), no reward for
   keeping the nominal landing and timing, ``log_std_init = -1.5``: the defaults of ``train``;
5. ``end-to-end-narrow``: the default recipe with no planner under it (the ``end_to_end`` base)
   and an output range of +-1 m/s of ZMP rate instead of the action space's +-30 m/s (the
   landing and timing ranges whole), to see whether an end-to-end policy fails only by its range.

The final model of each run is evaluated (no validation selection), two trainings at a time.

Run: ``PYTHONPATH=. python3 benchmarks/bench_residual_recipe.py --json FILE`` (about 15 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from bench_residual import write_report  # the script's folder is on sys.path

from nao_balance_env.disturbances.suites import make_suite
from nao_balance_env.harness.evaluation import evaluate
from nao_balance_env.harness.outputs import check_target, default_target
from nao_balance_env.harness.stats import mcnemar_exact
from nao_balance_env.rl import heldout_seed

PREVIOUS = {
    "scale": (0.2, 0.2, 0.02, 0.02, 0.05),
    "training_push": {"push_start": (0.3, 0.8), "push_force": (0.0, 30.0), "push_duration": 0.1},
    "reward_weights": {"step_change": 0.1, "timing_change": 0.1},  # the env's defaults
    "algo_kwargs": {"policy_kwargs": {"log_std_init": -1.0}},
}
MID = {**PREVIOUS, "training_push": {"push_start": (0.3, 0.8), "push_force": (10.0, 25.0), "push_duration": 0.1}}
RECIPES = {
    "previous": (1_500_000, PREVIOUS),
    "previous-6M": (6_000_000, PREVIOUS),
    "mid-pushes": (6_000_000, MID),
    "default": (6_000_000, {}),
    "end-to-end-narrow": (6_000_000, {"scale": (1.0, 1.0, 0.09, 0.06, 0.245)}),
}


def _train(job: tuple) -> dict:
    from nao_balance_env.rl import train

    name, out, timesteps, kwargs, overwrite = job
    base = "end_to_end" if name.startswith("end-to-end") else "thesis"
    meta = train(base, out, timesteps=timesteps, validate_every=0, overwrite=overwrite, **kwargs)
    return {"recipe": name, "out": out, "steps": meta["steps"], "wall_s": round(meta["wall_s"], 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", help="write the report to this JSON file")
    p.add_argument("--out", default=None, help="run directories (default results/bench_residual_recipe[-N])")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args()
    out = (
        default_target("results/bench_residual_recipe") if args.out is None else check_target(args.out, args.overwrite)
    )
    jobs = [(name, str(out / name), steps, kwargs, args.overwrite) for name, (steps, kwargs) in RECIPES.items()]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(_train, jobs))
    report: dict = {"runs": runs}
    for suite_name in ("push-random", "push-random-mid"):
        suite = make_suite(suite_name, seed=heldout_seed(0), episodes=1000)
        names = ["thesis", *(f"residual:{r['out']}" for r in runs)]
        res = evaluate(names, suite, workers=2, reference="thesis")
        ok = {n: np.asarray(res[n]["episodes"]["success"], dtype=bool) for n in names}
        rows = {"thesis": int(ok["thesis"].sum())}
        for r in runs:
            mine = ok[f"residual:{r['out']}"]
            rows[r["recipe"]] = {"success": int(mine.sum()), "vs_thesis": mcnemar_exact(mine, ok["thesis"])}
        report[suite_name] = rows
        print(json.dumps({suite_name: rows}, indent=1), flush=True)
    report["total_wall_s"] = round(time.perf_counter() - t0, 1)
    write_report(report, out / "report.json", args.json)


if __name__ == "__main__":
    main()
