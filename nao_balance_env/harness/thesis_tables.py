"""The thesis's published Chapter 5 numbers, the distance of a reproduction to them, and the
side-by-side report ``comparison.md``.

The published tables (``data/thesis_tables.json``: Tables 5.1-5.3, Fig. 5.6's numbers and the
Sec. 4.4 claims, transcribed) serve two purposes only: the side-by-side report and the distance
that the documented sensitivity search (:mod:`nao_balance_env.harness.sensitivity`) minimises
over every combination of readings. No parameter is fitted to them otherwise.

Distance of one planner ``p`` (dimensionless, 0 = every published number met)::

    d_p = mean over the 5 sigmas of |k / N - k* / 1000|                       (Table 5.3 rates)
        + mean over Tables 5.1, 5.2 x (duration / 250 ms, sagittal / 30 mm, lateral / 30 mm)
          of min(1, |reproduced - published| / scale)                      (1 if no touchdown)
        + mean over Tables 5.1, 5.2 of [ZMP inside != published inside]

and the distance of a combination is the sum over the thesis's three planners.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources

__all__ = ["published", "planner_distance", "distance", "comparison_markdown", "PUBLISHED_PLANNERS", "SCALES"]

PUBLISHED_PLANNERS = ("thesis", "nishiwaki_kagami", "urata")
"""The planners of the thesis's tables, in their order."""
SCALES = {"step_duration_ms": 250.0, "step_size_sagittal_mm": 30.0, "step_size_lateral_mm": 30.0}
"""Normalising scale of each Table 5.1 / 5.2 quantity in the distance (ms, mm): the nominal step."""
_NAMES = {"thesis": "thesis", "nishiwaki_kagami": "Nishiwaki-Kagami", "urata": "Urata et al."}


@cache
def published() -> dict:
    """The published tables (a dict read from the package's ``data/thesis_tables.json``)."""
    return json.loads(resources.files("nao_balance_env.harness").joinpath("data/thesis_tables.json").read_text())


def published_inside(table: str, name: str) -> bool:
    """Whether the thesis reports the ZMP inside for ``name`` in table ``"5_1"`` or ``"5_2"``."""
    pub = published()
    if table == "5_1":
        return bool(pub["table_5_1"]["all_keep_zmp_inside"])
    return bool(pub["table_5_2"]["zmp_inside"][name])


def planner_distance(name: str, rows: dict, counts: dict, episodes: int) -> dict:
    """Distance parts of planner ``name`` (module docstring).

    Args:
        rows: ``{"5_1": row, "5_2": row}``, rows as :func:`~nao_balance_env.harness.reproduce.step_row`.
        counts: successes per sigma in mm (1 .. 5; the distance averages over those given).
        episodes: episodes per sigma behind ``counts``.
    Returns:
        ``{"table_5_3": ..., "tables_5_1_5_2": ..., "inside": ..., "total": ...}``.
    """
    pub = published()
    published_counts = pub["table_5_3"]["successes_of_1000"]
    # the sigmas run (all five in a reproduction of the thesis; fewer in a partial one)
    rates = [
        abs(k / episodes - published_counts[str(s)][name] / 1000.0)
        for s, k in counts.items()
        if str(s) in published_counts
    ]
    parts, inside = [], []
    for table in ("5_1", "5_2"):
        row, ref = rows[table], pub[f"table_{table}"][name]
        for key, scale in SCALES.items():
            value = row.get(key, float("nan"))
            parts.append(1.0 if not math.isfinite(value) else min(1.0, abs(value - ref[key]) / scale))
        inside.append(float(bool(row["zmp_stayed_inside"]) != published_inside(table, name)))
    d = {"table_5_3": sum(rates) / len(rates) if rates else float("nan"), "tables_5_1_5_2": sum(parts) / len(parts)}
    d["inside"] = sum(inside) / len(inside)
    d["total"] = d["table_5_3"] + d["tables_5_1_5_2"] + d["inside"]
    return d


def distance(tables: dict, episodes: int, planners=PUBLISHED_PLANNERS) -> dict:
    """Per planner :func:`planner_distance` of reproduced ``tables`` (``"5_1"``, ``"5_2"``: lists of
    rows; ``"5_3"``: rows with ``sigma_mm`` and one count per planner), and their sum (``"total"``)."""
    out = {}
    for name in planners:
        rows = {t: next(r for r in tables[t] if r["controller"] == name) for t in ("5_1", "5_2")}
        counts = {int(round(r["sigma_mm"])): r[name] for r in tables["5_3"]}
        out[name] = planner_distance(name, rows, counts, episodes)
    out["total"] = sum(out[n]["total"] for n in planners)
    return out


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "inside" if v else "out"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:g}"
    return str(v)


def _deterministic_section(lines: list, tables: dict, table: str) -> None:
    pub = published()[f"table_{table}"]
    title = "Table 5.1 (single-cycle)" if table == "5_1" else "Table 5.2 (multiple-cycle)"
    lines += [f"### {title}", "", "| column | quantity | published | reproduced |", "|---|---|---:|---:|"]
    for row in tables[table]:
        name = row["controller"]
        if name not in pub:  # a planner the thesis does not have (e.g. thesis_constrained)
            continue
        ref = pub[name]
        for key in ("support_foot", *SCALES):
            lines.append(f"| {name} | {key} | {_fmt(ref[key])} | {_fmt(row[key])} |")
        if name != "without_disturbance":
            lines.append(
                f"| {name} | zmp | {_fmt(published_inside(table, name))} | {_fmt(bool(row['zmp_stayed_inside']))} |"
            )
            if not row["zmp_stayed_inside"]:
                lines.append(f"| {name} | fall_time_ms | - | {_fmt(row['fall_time_ms'])} |")
    lines.append("")


def comparison_markdown(tables: dict, readings, episodes: int, title: str) -> tuple[str, dict]:
    """``comparison.md`` of a reproduction (every published cell beside the reproduced one) and
    its :func:`distance`.

    Args:
        tables: what :func:`~nao_balance_env.harness.reproduce.reproduce_thesis` computed
            (``"5_1"``, ``"5_2"``, ``"5_3"``, optionally ``"sec_4_4"`` and ``"fig_5_6"``).
        readings: the :class:`~nao_balance_env.harness.readings.Readings` of the run.
        episodes: episodes per sigma.
        title: what the run was (a profile name or the changed readings).
    """
    pub = published()
    dist = distance(tables, episodes)
    lines = [
        f"## Published vs reproduced: {title}",
        "",
        "Readings: " + ", ".join(f"`{k}={v}`" for k, v in readings.as_dict().items()),
        "",
    ]
    _deterministic_section(lines, tables, "5_1")
    _deterministic_section(lines, tables, "5_2")
    if "fig_5_6" in tables:
        fig = tables["fig_5_6"]
        lines += [
            "### Fig. 5.6 (Nishiwaki-Kagami at 2400 ms, multiple-cycle)",
            "",
            "| quantity | published | reproduced |",
            "|---|---:|---:|",
            f"| analytic sagittal step (mm) | 90.1476 | {fig['analytic_step_mm']:g} |",
            f"| step kept (mm) | 90 | {fig['step_kept_mm']:g} |",
            f"| generated sagittal ZMP (mm, support frame) | 51.3778 | {fig['generated_zmp_mm']:g} |",
            "",
        ]
    scale = 1000.0 / episodes
    lines += [
        f"### Table 5.3 (successes; reproduced with {episodes} episodes per sigma"
        + (", scaled to 1000)" if episodes != 1000 else ")"),
        "",
        "| sigma (mm) | " + " | ".join(f"{_NAMES[n]} published | reproduced" for n in PUBLISHED_PLANNERS) + " |",
        "|---:|" + "---:|---:|" * len(PUBLISHED_PLANNERS),
    ]
    for row in tables["5_3"]:
        s = str(int(round(row["sigma_mm"])))
        cells = [f"{pub['table_5_3']['successes_of_1000'][s][n]} | {row[n] * scale:g}" for n in PUBLISHED_PLANNERS]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines.append("")
    if "sec_4_4" in tables:
        claims = {("sagittal", "thesis"): True, ("sagittal", "nishiwaki_kagami"): False}
        claims.update({("lateral", "thesis"): True, ("lateral", "urata"): False})
        lines += ["### Sec. 4.4 (at 1x)", "", "| case | planner | published | reproduced |", "|---|---|---|---|"]
        for r in tables["sec_4_4"]:
            claim = claims.get((r["case"], r["controller"]))
            lines.append(
                f"| {r['case']} | {r['controller']} | {'-' if claim is None else _fmt(claim)} | "
                f"{_fmt(bool(r['zmp_stayed_inside']))} |"
            )
        lines.append("")
    lines += ["### Distance to the published tables", "", "| planner | Table 5.3 | Tables 5.1/5.2 | inside | total |"]
    lines.append("|---|---:|---:|---:|---:|")
    for n in PUBLISHED_PLANNERS:
        d = dist[n]
        lines.append(
            f"| {n} | {d['table_5_3']:.4f} | {d['tables_5_1_5_2']:.4f} | {d['inside']:.4f} | {d['total']:.4f} |"
        )
    lines += [f"| sum | | | | {dist['total']:.4f} |", ""]
    return "\n".join(lines), dist
