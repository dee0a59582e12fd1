"""The ``nao-balance`` command line.

``nao-balance reproduce-thesis --out DIR`` — the thesis's Sec. 5.1 tables and figures
(:mod:`nao_balance_env.reproduce`).

``nao-balance evaluate`` — run controllers on a suite and write ``episodes.csv``,
``summary.json``, ``summary.md`` and a PNG; with no arguments: the four controllers on 100
episodes of ``push-random`` on the point-mass backend, into ``results/evaluate``.
"""

from __future__ import annotations

import argparse
import sys
import time

import controllers

from .suites import SUITES, make_suite

__all__ = ["main"]

BACKENDS = ("lipm", "bullet")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nao-balance", description="Nao balance environments and planners.")
    sub = p.add_subparsers(dest="command")
    ev = sub.add_parser("evaluate", help="evaluate controllers on an episode suite")
    ev.add_argument("--backend", default="lipm", help=f"one of {list(BACKENDS)} (default lipm)")
    ev.add_argument("--suite", default="push-random", help=f"one of {list(SUITES)} (default push-random)")
    ev.add_argument("--episodes", type=int, default=100, help="episodes in the suite (default 100)")
    ev.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    ev.add_argument("--controllers", default="thesis,nishiwaki_kagami,urata,nominal",
                    help="comma-separated controller names")  # fmt: skip
    ev.add_argument("--sigma", type=float, default=None, help="sigma (m) for thesis-random")
    ev.add_argument("--out", default="results/evaluate", help="output directory")
    rt = sub.add_parser("reproduce-thesis", help="reproduce the thesis's Sec. 5.1 tables and figures")
    rt.add_argument("--out", default="results/thesis", help="output directory (default results/thesis)")
    rt.add_argument("--episodes", type=int, default=1000, help="episodes per sigma (default 1000)")
    rt.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    rt.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    rt.add_argument("--beta-sweep", default="", help="comma-separated beta values (1/m^2) to sweep at sigma 3 mm")
    rt.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def _fail(message: str) -> int:
    print(f"nao-balance: error: {message}", file=sys.stderr)
    return 2


def _evaluate(args) -> int:
    from .evaluation import evaluate, markdown_table, write_outputs

    if args.backend not in BACKENDS:
        return _fail(f"unknown backend {args.backend!r}; known backends: {list(BACKENDS)}")
    if args.backend == "bullet":
        return _fail("backend 'bullet' (NaoBalance-v0) is not available yet in this version; use --backend lipm")
    if args.suite not in SUITES:
        return _fail(f"unknown suite {args.suite!r}; known suites: {list(SUITES)}")
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    for n in names:
        if n not in controllers.CONTROLLERS:
            return _fail(f"unknown controller {n!r}; known controllers: {sorted(controllers.CONTROLLERS)}")
    if args.episodes < 1:
        return _fail(f"--episodes must be >= 1, got {args.episodes}")
    params = {"sigma": args.sigma} if args.sigma is not None else {}
    try:
        suite = make_suite(args.suite, seed=args.seed, episodes=args.episodes, **params)
    except ValueError as exc:
        return _fail(str(exc))
    t0 = time.perf_counter()
    results = evaluate(names, suite)
    write_outputs(results, suite, args.out)
    print(markdown_table(results, f"{suite.name} v{suite.version} (seed {suite.seed}), backend {args.backend}"))
    print(f"wrote {args.out}/summary.md, summary.json, episodes.csv and plots in {time.perf_counter() - t0:.1f} s")
    return 0


def _reproduce(args) -> int:
    from .reproduce import reproduce_thesis

    if args.episodes < 1:
        return _fail(f"--episodes must be >= 1, got {args.episodes}")
    if args.workers < 1:
        return _fail(f"--workers must be >= 1, got {args.workers}")
    try:
        sweep = [float(v) for v in args.beta_sweep.split(",") if v.strip()]
    except ValueError:
        return _fail(f"--beta-sweep must be comma-separated numbers, got {args.beta_sweep!r}")
    if any(not (b >= 0) for b in sweep):
        return _fail(f"--beta-sweep values must be >= 0, got {sweep}")
    tables = reproduce_thesis(args.out, episodes=args.episodes, seed=args.seed, workers=args.workers,
                              beta_sweep=sweep, progress=not args.no_progress)  # fmt: skip
    for name in ("table_5_1", "table_5_2", "table_5_3", "beta_sweep"):
        path = f"{args.out}/{name}.md"
        try:
            with open(path) as fh:
                print(fh.read())
        except FileNotFoundError:
            pass
    print(f"wrote tables, figures and manifest.json to {args.out} in {tables['seconds']:.1f} s")
    return 0


def main(argv=None) -> int:
    """Entry point of the ``nao-balance`` console script."""
    args = _parser().parse_args(argv)
    if args.command in (None, "evaluate"):
        if args.command is None:
            args = _parser().parse_args(["evaluate"])
        return _evaluate(args)
    if args.command == "reproduce-thesis":
        return _reproduce(args)
    return _fail(f"unknown command {args.command!r}")  # pragma: no cover - argparse rejects first


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
