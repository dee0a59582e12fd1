"""A residual on ``thesis`` on the PyBullet Nao, trained for a wall-clock budget (not a test).

Trains with :func:`nao_balance_env.rl.train` (``backend="bullet"``: two ``SubprocVecEnv``
workers, training pushes of 2.5-4.5 N s at 1.5-2.0 s, :data:`~nao_balance_env.rl.training.BULLET_TRAIN_PUSH`)
until ``--minutes`` have passed, then evaluates the final model, its base and ``nominal`` on the
fixed ``push-frontier-grid`` suite (96 episodes: 8 directions x 4 gait phases x 3.0 / 3.5 /
4.0 N s, where the planners' survivable impulses lie; none of them is a training episode) and
reports successes and the exact McNemar p against the base.

Run: ``PYTHONPATH=. python3 benchmarks/bench_residual_bullet.py --minutes 40 --json FILE``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from bench_residual import write_report  # the script's folder is on sys.path
from stable_baselines3.common.callbacks import BaseCallback

from nao_balance_env.disturbances.suites import make_suite
from nao_balance_env.harness.evaluation import evaluate
from nao_balance_env.harness.outputs import check_target, default_target
from nao_balance_env.harness.stats import mcnemar_exact
from nao_balance_env.rl import train


class StopAfter(BaseCallback):
    """Ends training once ``seconds`` of wall time have passed."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self.deadline = time.monotonic() + seconds

    def _on_step(self) -> bool:
        return time.monotonic() < self.deadline


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=40.0, help="training wall-clock budget")
    p.add_argument("--base", default="thesis")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run directory (default results/bench_residual_bullet[-N])")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", help="write the report to this JSON file")
    args = p.parse_args()
    out = (
        default_target("results/bench_residual_bullet") if args.out is None else check_target(args.out, args.overwrite)
    )
    meta = train(
        args.base, out, backend="bullet", timesteps=10**9, seed=args.seed, callback=StopAfter(60 * args.minutes)
    )
    print(f"trained {meta['steps']} steps in {meta['wall_s']:.0f} s ({meta['steps_per_s']:.0f} steps/s)", flush=True)
    report: dict = {"training_steps": meta["steps"], "training_wall_s": round(meta["wall_s"], 1), "base": args.base}
    residual = f"residual:{out}"
    for name in ("push-frontier-grid",):
        suite = make_suite(name)
        res = evaluate([args.base, residual, "nominal"], suite, backend="bullet", workers=2, reference=args.base)
        ok = {n: np.asarray(res[n]["episodes"]["success"], dtype=bool) for n in res}
        report[name] = {
            "episodes": len(suite.specs),
            "success": {n: int(v.sum()) for n, v in ok.items()},
            "mcnemar": mcnemar_exact(ok[residual], ok[args.base]),
        }
        print(json.dumps({name: report[name]}, indent=1), flush=True)
    write_report(report, Path(out) / "report.json", args.json)


if __name__ == "__main__":
    main()
