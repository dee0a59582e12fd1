"""Chapter 5 reproduction: determinism, batch == single env, outputs, claims."""

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

import controllers
import nao_balance_env  # noqa: F401
from nao_balance_env import BalanceConfig
from nao_balance_env.backends.lipm import LipmBatch
from nao_balance_env.disturbances.suites import make_suite
from nao_balance_env.harness.reproduce import _deterministic, reproduce_thesis
from nao_balance_env.harness.rollout import run_batch

CFG = BalanceConfig()


def test_deterministic_protocols_repeat_exactly():
    for suite in ("thesis-single", "thesis-multi"):
        a, _ = _deterministic(suite, CFG, 0)
        b, _ = _deterministic(suite, CFG, 0)
        assert json.dumps(a) == json.dumps(b)


def test_undisturbed_column_is_the_nominal_plan():
    rows, _ = _deterministic("thesis-single", CFG, 0)
    plain = rows[0]
    assert plain["controller"] == "without_disturbance" and plain["support_foot"] == "left"
    assert plain["step_duration_ms"] == 250.0
    assert abs(plain["step_size_sagittal_mm"] - 30.0) < 1e-3 and abs(plain["step_size_lateral_mm"]) < 1e-3
    assert plain["zmp_stayed_inside"]


def test_batch_equals_single_env_runs_exactly():
    suite = make_suite("thesis-random", seed=3, episodes=4, sigma=0.003)
    for name in ("thesis", "nishiwaki_kagami", "urata"):
        ctl = controllers.make(name, CFG)
        batch = LipmBatch(CFG)
        batch.reset(suite.specs)
        envs = [gym.make("NaoBalanceLIPM-v0", max_episode_steps=1000) for _ in suite.specs]
        obs = [e.reset(options={"episode": s})[0] for e, s in zip(envs, suite.specs, strict=True)]
        ended = [False] * len(envs)  # a single env ends at its fall; the batch runs on
        for _ in range(suite.n_cycles):
            b_obs = batch.observe()
            for i, o in enumerate(obs):
                assert ended[i] or b_obs[i].tobytes() == o.tobytes()
            batch.step(ctl.predict(b_obs)[0])
            for i, e in enumerate(envs):
                if not ended[i]:
                    obs[i], _, ended[i], *_ = e.step(ctl.predict(obs[i])[0])
        res = run_batch(ctl, CFG, suite.specs, suite.n_cycles)
        for i, spec in enumerate(suite.specs):
            single = run_batch(ctl, CFG, [spec], suite.n_cycles)
            assert single.success[0] == res.success[i]
            assert np.array_equal(single.fall_time[:1], res.fall_time[i : i + 1], equal_nan=True)
            assert single.energy[0] == res.energy[i]


@pytest.mark.slow
def test_reproduce_writes_everything_and_ignores_worker_count(tmp_path):
    kw = dict(episodes=12, seed=1, sigmas=(0.003, 0.005), beta_sweep=(10.0,), progress=False)
    one = reproduce_thesis(tmp_path / "w1", workers=1, **kw)
    two = reproduce_thesis(tmp_path / "w2", workers=2, **kw)
    for key in ("5_1", "5_2", "5_3", "beta_sweep"):
        assert json.dumps(one[key]) == json.dumps(two[key])
    out = tmp_path / "w2"
    for f in (
        "table_5_1.csv",
        "table_5_2.csv",
        "table_5_3.csv",
        "table_5_1.md",
        "table_5_3.md",
        "manifest.json",
        "fig_5_1_without_disturbance.png",
        "fig_5_8_success_vs_sigma.png",
        "fig_thesis-single_thesis.png",
        "fig_thesis-multi_urata.png",
        "beta_sweep.csv",
    ):
        assert (out / f).stat().st_size > 0, f
    rows = list(csv.DictReader(open(out / "table_5_1.csv")))
    assert [r["controller"] for r in rows] == [
        "without_disturbance",
        "thesis",
        "nishiwaki_kagami",
        "urata",
        "thesis_constrained",
    ]
    assert set(rows[0]) >= {"support_foot", "step_duration_ms", "step_size_sagittal_mm", "step_size_lateral_mm"}
    t53 = list(csv.DictReader(open(out / "table_5_3.csv")))
    assert [float(r["sigma_mm"]) for r in t53] == [3.0, 5.0]
    assert all(0 <= int(r[n]) <= 12 for r in t53 for n in ("thesis", "nishiwaki_kagami", "urata", "thesis_constrained"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 1 and "numpy" in manifest["versions"] and manifest["config"]["dt"] == 0.01


def test_thesis_beats_baselines_under_large_random_disturbance():
    """Sec. 5.1 / Table 5.3: as sigma grows the baselines drop and the optimiser stays higher.

    In this model that ordering holds from sigma = 4 mm on; at 1-3 mm the thesis optimiser with
    the thesis's weights succeeds *less* often (README, findings) - not asserted here.
    """
    suite = make_suite("thesis-random", seed=0, episodes=200, sigma=0.005)
    wins = {
        n: int(run_batch(controllers.make(n, CFG), CFG, suite.specs, suite.n_cycles).success.sum())
        for n in ("thesis", "nishiwaki_kagami", "urata")
    }
    assert wins["thesis"] > wins["nishiwaki_kagami"] and wins["thesis"] > wins["urata"], wins


@pytest.mark.parametrize(("check", "remaining"), [("controlled", 14), ("disturbed", 21)])
def test_constrained_optimiser_beats_both_baselines_at_3mm(check, remaining):
    """``thesis_constrained`` (defaults) succeeds more often than the better of Nishiwaki-Kagami
    and Urata at sigma = 3 mm (README: 808 vs 462 and 785 vs 397 of 1000; 200 episodes here)."""
    suite = make_suite(
        "thesis-random", seed=0, episodes=200, sigma=0.003, remaining_at_disturbance=remaining, zmp_check=check
    )
    wins = {
        n: int(run_batch(controllers.make(n, CFG), CFG, suite.specs, suite.n_cycles, zmp_check=check).success.sum())
        for n in ("thesis_constrained", "nishiwaki_kagami", "urata")
    }
    assert wins["thesis_constrained"] >= 1.3 * max(wins["nishiwaki_kagami"], wins["urata"]), wins


@pytest.mark.parametrize("readings", [{}, {"zmp_check": "disturbed", "remaining_at_disturbance": 21}])
def test_constrained_optimiser_keeps_the_zmp_inside_table_5_2_and_sec_4_4(readings):
    """Table 5.2's multi-cycle case and both Sec. 4.4 cases at 1x: ``thesis_constrained`` stays up."""
    from nao_balance_env.harness.readings import Readings
    from nao_balance_env.harness.reproduce import deterministic_rows, sec44_rows

    rd = Readings(**readings)
    rows, _ = deterministic_rows("thesis-multi", CFG, 0, rd, ["thesis_constrained"])
    assert rows[0]["zmp_stayed_inside"] and rows[0]["step_duration_ms"] > 250.0  # it lengthens the step
    cases = sec44_rows(CFG, rd, ["thesis_constrained", "urata"])
    assert all(r["zmp_stayed_inside"] for r in cases if r["controller"] == "thesis_constrained")
    assert not all(r["zmp_stayed_inside"] for r in cases if r["controller"] == "urata")  # the cases bite
