"""``thesis_constrained``: decision speed next to ``thesis``, and the documented search of its
polygon margin and command (a benchmark, not a test).

Speed (default): the same observations as ``benchmarks/bench_lipm.py`` (1000 envs, 2 mm Gaussian
CoM / ZMP errors, 37 cycles in) and, since the constrained solver's work grows with the number
of active constraints, the same at 4 mm. Each figure is the median of ``--runs`` repetitions (the
machine is shared). Prints microseconds per decision for one env, decisions per second for a
batch of 1000, and the fraction of (env, plane, candidate) optima with the polygon active.

Search (``--search``): Table 5.3's protocol (``thesis-random``, 5 sigmas) under both fall checks
and both disturbance timelines, on the *search seed* (``--seed``, default 1; the reproduction
and the tests use seed 0), for every ``margin`` of ``--margins`` and both ``zmp_command`` values,
next to ``nishiwaki_kagami`` and ``urata`` on the same episodes. Every combination is printed
and written to ``--json``. The rule that picked the default
(:data:`controllers.thesis_constrained.DEFAULT_MARGIN`): among the combinations at least as
good as the better baseline in every (protocol, sigma) cell, the most successes summed over the
20 cells (ties: the smaller margin). The published tables take no part in it. Run:

    python3 benchmarks/bench_thesis_constrained.py [--runs 5]
    python3 benchmarks/bench_thesis_constrained.py --search --json FILE [--episodes 500]
    python3 benchmarks/bench_thesis_constrained.py --compare --json FILE [--episodes 1000]

``--compare`` runs every planner of :data:`COMPARED` with its defaults on the four protocols
(seed 0, 1000 episodes per sigma, as Table 5.3).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
from bench_lipm import disturbed_observations  # the script's folder is on sys.path
from tqdm import tqdm

import controllers
from controllers.thesis_constrained import ZMP_COMMANDS
from nao_balance_env import BalanceConfig
from nao_balance_env.disturbances.suites import THESIS_SIGMAS, make_suite
from nao_balance_env.harness.outputs import check_target
from nao_balance_env.harness.parallel import map_tasks
from nao_balance_env.harness.rollout import run_batch

PROTOCOLS = [(check, remaining) for remaining in (14, 21) for check in ("controlled", "disturbed")]
"""(fall check, cycles left at the disturbance): the four protocol readings of the search."""


def observations(n_envs: int, sigma: float) -> np.ndarray:
    """Mid-step observations of ``n_envs`` disturbed episodes (driven by ``thesis_constrained``)."""
    return disturbed_observations("thesis_constrained", n_envs, sigma)[1]


def seconds_per_call(ctl, obs: np.ndarray, repeats: int) -> float:
    """Mean seconds of one ``predict`` on ``obs``."""
    ctl.predict(obs)
    t0 = time.perf_counter()
    for _ in range(repeats):
        ctl.predict(obs)
    return (time.perf_counter() - t0) / repeats


def speed(runs: int) -> None:
    """Print the decision speed of ``thesis_constrained`` and ``thesis``."""
    cfg = BalanceConfig()
    for sigma in (0.002, 0.004):
        obs = observations(1000, sigma)
        ctl = controllers.make("thesis_constrained", cfg)
        plateau = float((ctl.plan(ctl.decode(obs.astype(np.float64)))["kind"] >= 2).mean())
        print(f"sigma {sigma * 1e3:.0f} mm: {plateau:.1%} of the per-plane optima have the polygon active")
        for name in ("thesis_constrained", "thesis"):
            c = controllers.make(name, cfg)
            one = [np.median([seconds_per_call(c, obs[i : i + 1], 200) for i in range(0, 50, 5)]) for _ in range(runs)]
            batch = [seconds_per_call(c, obs, 5) for _ in range(runs)]
            print(
                f"  {name:>18}: one env {np.median(one) * 1e6:7.1f} us/decision (median over 10 envs, "
                f"{runs} runs); batch of 1000: {1000 / np.median(batch):>10,.0f} decisions/s"
            )


def successes(task) -> list[int]:
    """Worker: ``(name, params, check, remaining, episodes, seed)`` -> successes per Table 5.3 sigma."""
    name, params, check, remaining, episodes, seed = task
    cfg = BalanceConfig()
    out = []
    for sigma in THESIS_SIGMAS:
        suite = make_suite(
            "thesis-random",
            seed=seed,
            episodes=episodes,
            sigma=sigma,
            remaining_at_disturbance=remaining,
            zmp_check=check,
        )
        res = run_batch(controllers.make(name, cfg, **params), cfg, suite.specs, suite.n_cycles, zmp_check=check)
        out.append(int(res.success.sum()))
    return out


PROTOCOL_KEYS = [f"{check}/{rem}" for check, rem in PROTOCOLS]
"""The protocols' names in the reports."""


def run_protocols(combos: list, episodes: int, seed: int, workers: int, desc: str) -> tuple[list, dict]:
    """Successes of every ``(name, params)`` of ``combos`` on every protocol (a progress bar per
    run), one list of 5 counts per protocol, in ``combos``' order; and the better of
    Nishiwaki-Kagami and Urata per protocol (both must be among ``combos`` with ``{}``)."""
    tasks = [(name, params, check, rem, episodes, seed) for name, params in combos for check, rem in PROTOCOLS]
    with tqdm(total=len(tasks), desc=desc, unit="run") as bar:
        counts = iter(map_tasks(successes, tasks, workers=workers, bar=bar))
    cells = [{k: next(counts) for k in PROTOCOL_KEYS} for _ in combos]
    base = {name: c for (name, params), c in zip(combos, cells, strict=True) if not params}
    better = {k: np.maximum(base["nishiwaki_kagami"][k], base["urata"][k]).tolist() for k in PROTOCOL_KEYS}
    return cells, better


def beats(cells: dict, better: dict) -> bool:
    """At least as many successes as the better baseline in every (protocol, sigma) cell."""
    return all(np.all(np.asarray(cells[k]) >= better[k]) for k in PROTOCOL_KEYS)


def search(margins: list[float], episodes: int, seed: int, workers: int) -> dict:
    """Every (margin, command) on every protocol next to the two baselines; the rule's winner."""
    combos = [("nishiwaki_kagami", {}), ("urata", {})] + [
        ("thesis_constrained", {"margin": m, "zmp_command": c}) for c, m in itertools.product(ZMP_COMMANDS, margins)
    ]
    t0 = time.perf_counter()
    cells, better = run_protocols(combos, episodes, seed, workers, "search")
    rows = [
        {**params, "counts": c, "total": int(sum(sum(c[k]) for k in PROTOCOL_KEYS)), "beats_both": beats(c, better)}
        for (_, params), c in zip(combos[2:], cells[2:], strict=True)
    ]
    ok = [r for r in rows if r["beats_both"]]
    winner = max(ok, key=lambda r: (r["total"], -r["margin"])) if ok else None
    return {
        "seed": seed,
        "episodes_per_sigma": episodes,
        "sigmas_m": list(THESIS_SIGMAS),
        "protocols": PROTOCOL_KEYS,
        "baselines": {"nishiwaki_kagami": cells[0], "urata": cells[1]},
        "better_baseline": better,
        "combinations": rows,
        "rule": "among combinations >= the better baseline in every (protocol, sigma) cell, the most successes "
        "summed over the cells; ties: the smaller margin",
        "winner": None if winner is None else {"margin": winner["margin"], "zmp_command": winner["zmp_command"]},
        "wall_s": round(time.perf_counter() - t0, 1),
    }


COMPARED = ("thesis_constrained", "thesis", "nishiwaki_kagami", "urata", "dcm_step_timing", "nominal")
"""The planners of ``--compare`` (each with its defaults)."""


def compare(episodes: int, seed: int, workers: int) -> dict:
    """Every planner of :data:`COMPARED` with its defaults on every protocol (Table 5.3's sigmas)."""
    t0 = time.perf_counter()
    cells, better = run_protocols([(name, {}) for name in COMPARED], episodes, seed, workers, "compare")
    table = dict(zip(COMPARED, cells, strict=True))
    ours = table["thesis_constrained"]
    return {
        "seed": seed,
        "episodes_per_sigma": episodes,
        "sigmas_m": list(THESIS_SIGMAS),
        "protocols": PROTOCOL_KEYS,
        "successes": table,
        "better_baseline": better,
        "thesis_constrained_beats_both": {k: bool(np.all(np.asarray(ours[k]) >= better[k])) for k in PROTOCOL_KEYS},
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def print_compare(report: dict) -> None:
    """The comparison as one table per protocol."""
    print(f"seed {report['seed']}, {report['episodes_per_sigma']} episodes per sigma (1..5 mm)")
    for k in report["protocols"]:
        print(
            f"{k}: thesis_constrained >= better of NK / Urata at every sigma: {report['thesis_constrained_beats_both'][k]}"
        )
        for name, cells in report["successes"].items():
            print(f"  {name:>20} " + " ".join(f"{v:5d}" for v in cells[k]))
    print(f"{report['wall_s']} s")


def print_search(report: dict) -> None:
    """The search as a table: successes per protocol and sigma, the better baseline first."""
    keys = report["protocols"]
    print(f"seed {report['seed']}, {report['episodes_per_sigma']} episodes per sigma; cells: sigma 1..5 mm")
    print(f"{'':>24} " + " | ".join(f"{k:^26}" for k in keys) + " | total")
    print(
        f"{'better of NK / Urata':>24} "
        + " | ".join(f"{' '.join(f'{v:4d}' for v in report['better_baseline'][k]):^26}" for k in keys)
    )
    for r in report["combinations"]:
        label = f"{r['zmp_command']:>9} {r['margin'] * 1e3:4.1f} mm"
        cells = " | ".join(f"{' '.join(f'{v:4d}' for v in r['counts'][k]):^26}" for k in keys)
        print(f"{label:>24} {cells} | {r['total']:5d}{'  beats both' if r['beats_both'] else ''}")
    print(f"winner ({report['rule']}): {report['winner']}; {report['wall_s']} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="speed: repetitions; the median is printed")
    parser.add_argument("--search", action="store_true", help="run the margin / command search instead")
    parser.add_argument(
        "--compare", action="store_true", help="every planner with its defaults on the four protocols instead"
    )
    parser.add_argument("--margins", default="0,1,2,3,4,5,6,8,10,12,15", help="search: margins (mm), comma-separated")
    parser.add_argument(
        "--episodes", type=int, default=None, help="episodes per sigma and protocol (search: 500, compare: 1000)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="suite seed (search: 1, not the reproduction's; compare: 0, the reproduction's)",
    )
    parser.add_argument("--workers", type=int, default=2, help="search / compare: worker processes")
    parser.add_argument("--json", help="search / compare: write the report here")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --json")
    args = parser.parse_args()
    if not (args.search or args.compare):
        if args.json or args.episodes or args.seed is not None:
            parser.error("--json, --episodes and --seed belong to --search or --compare")
        speed(args.runs)
        return
    if args.search and args.compare:
        parser.error("--search and --compare are separate runs: give one")
    if args.json:
        check_target(args.json, args.overwrite, "--overwrite")  # before any work: never replaced silently
    try:
        margins = [float(v) * 1e-3 for v in args.margins.split(",") if v.strip()]
    except ValueError:
        parser.error(f"--margins must be comma-separated numbers of mm, got {args.margins!r}")
    episodes = args.episodes or (500 if args.search else 1000)
    seed = (1 if args.search else 0) if args.seed is None else args.seed
    for label, value in (("--episodes", episodes), ("--workers", args.workers)):
        if value < 1:
            parser.error(f"{label} must be >= 1, got {value}")
    if args.search:
        report = search(margins, episodes, seed, args.workers)
        print_search(report)
    else:
        report = compare(episodes, seed, args.workers)
        print_compare(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
