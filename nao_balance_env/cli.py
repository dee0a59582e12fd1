"""The ``nao-balance`` command line.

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


def main(argv=None) -> int:
    """Entry point of the ``nao-balance`` console script."""
    args = _parser().parse_args(argv)
    if args.command in (None, "evaluate"):
        if args.command is None:
            args = _parser().parse_args(["evaluate"])
        return _evaluate(args)
    return _fail(f"unknown command {args.command!r}")  # pragma: no cover - argparse rejects first


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
