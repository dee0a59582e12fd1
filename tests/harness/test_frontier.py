"""The push-recovery frontier: bisection, phases, argument checks, trials = fresh episodes, outputs."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from nao_balance_env.harness import frontier as fr
from nao_balance_env.harness import frontier_report as rep
from nao_balance_env.harness.cli import main as cli_main
from nao_balance_env.harness.outputs import OutputExistsError


# ------------------------------------------------------------------------------ bisection and phases
@pytest.mark.parametrize("true_threshold", [0.0, 0.01, 2.37, 2.4, 5.999, 7.95])
def test_bisection_finds_the_threshold_of_a_monotone_survival_function(true_threshold):
    calls = []

    def survives(impulse):
        calls.append(impulse)
        return impulse <= true_threshold + 1e-12

    threshold, first_fall, trials = fr.bisect_threshold(survives, 8.0, 0.05)
    expected = math.floor(true_threshold / 0.05 + 1e-9) * 0.05
    assert threshold == pytest.approx(expected, abs=1e-12)
    assert first_fall == pytest.approx(expected + 0.05, abs=1e-12)
    assert trials == len(calls) <= 9  # max first, then ceil(log2(160)) halvings at most


def test_bisection_reports_a_survivor_of_the_maximum_as_saturated():
    threshold, first_fall, trials = fr.bisect_threshold(lambda j: True, 8.0, 0.05)
    assert (threshold, first_fall, trials) == (8.0, None, 1)


def test_phase_counts_and_names():
    four = fr.parse_phases(4)
    assert [p.name for p in four] == ["R-early", "R-late", "L-early", "L-late"]
    assert [(p.side, p.fraction) for p in four] == [(-1, 0.25), (-1, 0.75), (1, 0.25), (1, 0.75)]
    assert [p.name for p in fr.parse_phases("2")] == ["R-mid", "L-mid"]
    assert [p.name for p in fr.parse_phases(6)][:3] == ["R-17", "R-mid", "R-83"]
    named = fr.parse_phases("L-late, R-10")
    assert [(p.name, p.side, p.fraction) for p in named] == [("L-late", 1, 0.75), ("R-10", -1, 0.10)]
    for bad in ("L-early,X-late", "R-early,R-soon", 3, 0, "R-early,R-early"):
        with pytest.raises(fr.FrontierError):
            fr.parse_phases(bad)


# ------------------------------------------------------------------------------ argument checks
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"directions": 0}, "directions must be an integer >= 1"),
        ({"phases": "R-early,L-sideways"}, "unknown gait phase 'L-sideways'"),
        ({"max_impulse": -2.0}, "impulse bounds reversed"),
        ({"max_impulse": 0.05}, "impulse bounds reversed"),
        ({"max_impulse": 3.33}, "multiple of the resolution"),
        ({"controllers": "thesis,bogus"}, "unknown controller 'bogus'"),
        ({"backend": "mujoco"}, "unknown backend 'mujoco'"),
        ({"variations": 2}, "need the multibody backend"),
        ({"push_duration": 0.0}, "push_duration must be positive"),
        ({"executor": "dask"}, "unknown executor 'dask'"),
        ({"workers": 0}, "workers must be an integer >= 1"),
        ({"max_impulse": float("inf")}, "max_impulse must be finite"),
        ({"push_height": "torso2"}, "push_height must be 'com', 'torso'"),
        ({"reference_time": "x"}, "reference_time must be a number"),
        ({"reference_time": 1e9}, "reference_time must be in"),
        ({"seed": -1}, "seed must be an integer >= 0"),
    ],
)
def test_bad_arguments_fail_clearly_before_any_work(monkeypatch, kwargs, message):
    def no_work(task):
        raise AssertionError("a task ran although the arguments are bad")

    monkeypatch.setattr(fr, "run_cell", no_work)
    args = {"backend": "lipm", "controllers": "thesis", "directions": 2, "phases": 2, **kwargs}
    with pytest.raises(ValueError, match=message):
        fr.frontier(**args)


def test_ray_missing_names_the_install_command(monkeypatch):
    import importlib.util

    from nao_balance_env.harness import executors

    real = importlib.util.find_spec
    monkeypatch.setattr(executors.importlib.util, "find_spec", lambda n, *a: None if n == "ray" else real(n, *a))
    monkeypatch.setattr(fr, "run_cell", lambda task: pytest.fail("work started"))
    with pytest.raises(ImportError, match=r'pip install "nao-balance\[ray\]"'):
        fr.frontier("lipm", "thesis", directions=1, phases=2, executor="ray")


def _frontier(argv) -> int:
    """Exit status of ``nao-balance frontier ARGV`` (argparse's own refusals exit 2)."""
    try:
        return cli_main(["frontier", *argv])
    except SystemExit as exc:
        return exc.code


def test_cli_refuses_bad_arguments_and_a_non_empty_out_before_any_work(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(fr, "frontier", lambda *a, **k: pytest.fail("work started"))
    (tmp_path / "old.txt").write_text("x")
    cases = [
        (["--out", str(tmp_path)], "non-empty directory"),
        (["--out", str(tmp_path / "new"), "--directions", "0"], "directions"),
        (["--out", str(tmp_path / "new"), "--phases", "R-early,Q-late"], "unknown gait phase"),
        (["--out", str(tmp_path / "new"), "--max-impulse", "-1"], "impulse bounds reversed"),
        (["--out", str(tmp_path / "new"), "--executor", "spark"], "invalid choice: 'spark'"),
        (["--out", str(tmp_path / "new"), "--backend", "lipm", "--model-gap"], "--model-gap"),
        (["--out", str(tmp_path / "new"), "--reference", "urata", "--controllers", "thesis"], "--reference"),
        (["--out", str(tmp_path / "new"), "--backend", "lipm", "--estimator", "observer"], "--estimator 'observer'"),
        (["--out", str(tmp_path / "new"), "--estimator", "kalman"], "invalid choice: 'kalman'"),
    ]
    for argv, message in cases:
        assert _frontier(argv) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_cli_estimator_choices_are_the_engines():
    from nao_balance_env.backends.bullet.engine import ESTIMATORS
    from nao_balance_env.harness.frontier_cli import ESTIMATOR_CHOICES

    assert ESTIMATOR_CHOICES == ESTIMATORS


def test_cli_estimator_reaches_the_env(monkeypatch, tmp_path):
    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs)
        raise RuntimeError("stop here")

    monkeypatch.setattr(fr, "frontier", fake)
    with pytest.raises(RuntimeError, match="stop here"):
        _frontier(["--out", str(tmp_path / "new"), "--estimator", "ground_truth", "--directions", "1"])
    assert seen["env_kwargs"] == {"bullet": {"estimator": "ground_truth"}}


# ------------------------------------------------------------------------------ trials = fresh episodes
def _check_rows_against_fresh_episodes(table, rows):
    s = table.settings
    for row in rows:
        survived = fr.fresh_episode_outcome(
            s, row.controller, fr.push_for(s, row.onset_s, row.direction_deg, row.threshold_Ns)
        )
        assert survived.survived
        if row.saturated:
            continue
        fell = fr.fresh_episode_outcome(s, row.controller, fr.push_for(s, row.onset_s, row.direction_deg, row.fall_Ns))
        assert not fell.survived
        assert (fell.fall_reason, fell.fall_time) == (row.fall_reason, row.fall_time_s)


def test_point_mass_frontier_trials_equal_fresh_episodes():
    table = fr.frontier("lipm", "thesis,nominal", directions=4, phases="R-late,L-early", workers=1)
    assert len(table.rows) == 2 * 4 * 2
    assert all(not r.saturated and 0 < r.threshold_Ns < 8 for r in table.rows)
    assert all(r.fall_reason in ("zmp_outside_support_polygon", "com_diverged") for r in table.rows)
    # a phase's onset is its foot's step after 2.0 s: right support on even 0.25 s steps
    onsets = {(r.controller, r.phase): r.onset_s for r in table.rows}
    assert onsets[("nominal", "R-late")] == pytest.approx(2.1875)
    assert onsets[("nominal", "L-early")] == pytest.approx(2.3125)
    _check_rows_against_fresh_episodes(table, table.rows[::3])


def test_multibody_frontier_trials_equal_fresh_episodes():
    table = fr.frontier(
        "bullet",
        "nominal",
        directions=1,
        phases="L-early",
        workers=1,
        resolution=1.0,
        max_impulse=4.0,
        horizon_after=0.8,
    )
    (row,) = table.rows
    assert row.trials <= 3 and row.support == "L" and row.mass_kg == pytest.approx(5.30535)
    _check_rows_against_fresh_episodes(table, [row])


def test_model_variations_give_wilson_survival_curves():
    table = fr.frontier(
        "bullet",
        "nominal",
        directions=1,
        phases="R-early",
        variations=2,
        workers=1,
        resolution=1.0,
        max_impulse=4.0,
        horizon_after=0.5,
    )
    assert [r.variation for r in table.rows] == [0, 1]
    assert table.variations[0] != table.variations[1]
    assert table.rows[0].mass_kg != table.rows[1].mass_kg  # the variation's mass factors
    again = fr._variations(table.settings)
    assert again == table.variations  # seeded: the same K variations in every run and cell
    curve = table.survival(grid_step=1.0)
    assert [c["impulse_Ns"] for c in curve] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert curve[0]["survived"] == 2 and curve[0]["n"] == 2
    for c in curve:
        assert c["ci_low"] <= c["p"] <= c["ci_high"]
        assert c["p"] == sum(r.threshold_Ns >= c["impulse_Ns"] for r in table.rows) / 2


# ------------------------------------------------------------------------------ outputs
@pytest.fixture(scope="module")
def small_table():
    return fr.frontier("lipm", "thesis,nominal,urata", directions=4, phases=2, workers=1)


def test_outputs_are_written_atomically_and_a_non_empty_out_is_refused(small_table, tmp_path):
    out = tmp_path / "run"
    rep.write_frontier(small_table, out, command=["nao-balance", "frontier"])
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            "frontier.csv",
            "frontier.json",
            "summary.md",
            "run.json",
            "diff_heatmap.png",
            "polar_R-mid.png",
            "polar_L-mid.png",
        ]
    )
    with open(out / "frontier.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 4 * 2 and list(rows[0]) == list(fr.ROW_FIELDS)
    doc = json.loads((out / "frontier.json").read_text())
    assert doc["rows"][0]["threshold_Ns"] == small_table.rows[0].threshold_Ns
    run = json.loads((out / "run.json").read_text())
    assert (
        run["command"] == "frontier"
        and run["argv"] == ["nao-balance", "frontier"]
        and run["trials"] == small_table.trials
    )
    assert run["versions"]["numpy"] == np.__version__ and "git_commit" in run
    summary = (out / "summary.md").read_text()
    assert "Wilcoxon" in summary and "`nominal`" in summary and "ratio of means" in summary
    with pytest.raises(OutputExistsError, match="non-empty directory"):
        rep.write_frontier(small_table, out)
    rep.write_frontier(small_table, out, overwrite=True)
    assert not [p for p in tmp_path.iterdir() if ".incomplete-" in p.name]


def test_paired_comparison_matches_scipy(small_table):
    from scipy.stats import wilcoxon

    c = rep.paired_comparison(small_table, "nominal", "thesis")
    x, y = small_table.thresholds("nominal"), small_table.thresholds("thesis")
    assert c["cells"] == 8 and c["ratio"] == pytest.approx(x.mean() / y.mean())
    assert c["wilcoxon_p"] == pytest.approx(wilcoxon(x, y).pvalue)
    assert c["above"] + c["below"] + c["equal"] == 8
    same = rep.paired_comparison(small_table, "thesis", "thesis")
    assert same["wilcoxon_p"] == 1.0 and same["equal"] == 8


def test_model_gap_ratio_per_cell(small_table):
    rows = rep.model_gap(small_table, small_table)
    assert len(rows) == len(small_table.rows)
    assert all(r["ratio"] == pytest.approx(1.0) for r in rows)
    text = rep.model_gap_markdown(rows, small_table, small_table)
    assert "Spearman" in text and "| `thesis` |" in text


def test_cli_end_to_end_on_the_point_mass(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["--backend", "lipm", "--controllers", "nominal,thesis", "--directions", "2", "--phases", "L-early"]
    assert _frontier([*argv, "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Push-recovery frontier" in printed and "`thesis`" in printed
    with open(out / "frontier.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 4
    assert _frontier([*argv, "--workers", "1", "--out", str(out), "--no-progress"]) == 2
