"""Residual RL: the wrapper, training (PPO, SAC, resume), the trained controller and ``residual:DIR``."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import controllers
import nao_balance_env.rl
from nao_balance_env import BalanceConfig
from nao_balance_env.disturbances.suites import make_suite
from nao_balance_env.harness.evaluation import evaluate
from nao_balance_env.rl import DEFAULT_RESIDUAL_SCALE, ResidualWrapper, heldout_seed, load_residual, train


def test_residual_wrapper_composes_and_checks():
    env = ResidualWrapper(gym.make("NaoBalanceLIPM-v0"), "thesis")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (env.observation_space.shape[0],) and env.action_space.shape == (5,)
    _, _, _, _, info = env.step(np.zeros(5, np.float32))
    base = info["base_action"]
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1, 0, 0, 0, 0], np.float32))
    assert info["base_action"][0] == base[0]
    assert info["zmp_rate_applied"][0] == pytest.approx(
        base[0] + DEFAULT_RESIDUAL_SCALE[0], abs=1e-5
    )  # base + scale x residual
    penalised = ResidualWrapper(gym.make("NaoBalanceLIPM-v0"), "thesis", residual_penalty=0.5)
    penalised.reset(seed=0)
    _, reward, _, _, info = penalised.step(np.array([1, 0, 0, 0, 0.5], np.float32))
    assert info["reward_terms"]["residual"] == pytest.approx(-0.5 * 1.25)
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


@pytest.mark.slow
def test_ppo_residual_trains_saves_reloads_and_evaluates(tmp_path):
    out = tmp_path / "run"
    meta = train("thesis", out, algo="ppo", timesteps=2000, n_envs=2, seed=0, checkpoint_every=1000)
    assert meta["steps"] >= 2000 and (out / "model.zip").exists() and (out / "vecnormalize.pkl").exists()
    assert any((out / "checkpoints").iterdir())
    again = train("thesis", out, algo="ppo", timesteps=1024, n_envs=2, seed=0, resume=True)
    assert again["total_timesteps"] > meta["total_timesteps"]
    cfg = BalanceConfig()
    policy = controllers.make(f"residual:{out}", cfg)
    suite = make_suite("push-random", seed=heldout_seed(0), episodes=6)
    res = evaluate(["thesis", f"residual:{out}"], suite)
    assert res[f"residual:{out}"]["summary"]["episodes"] == 6
    env = gym.make("NaoBalanceLIPM-v0")
    obs, _ = env.reset(seed=1)
    a, _ = policy.predict(obs)
    assert a.shape == (5,) and env.action_space.contains(a)


@pytest.mark.slow
def test_sac_residual_trains_and_reloads(tmp_path):
    out = tmp_path / "sac"
    meta = train("urata", out, algo="sac", timesteps=1200, n_envs=1, seed=3)
    assert meta["algo"] == "sac" and meta["steps"] >= 1200
    policy = controllers.make(f"residual:{out}", BalanceConfig())
    env = gym.make("NaoBalanceLIPM-v0")
    obs, _ = env.reset(seed=2)
    actions, _ = policy.predict(np.stack([obs, obs]))
    assert actions.shape == (2, 5) and np.array_equal(actions[0], actions[1])


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_controllers_import_only_the_core_of_the_package():
    code = (
        "import sys, controllers\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('nao_balance_env.rl', 'nao_balance_env.harness',"
        " 'nao_balance_env.backends', 'stable_baselines3', 'pybullet')))\n"
        "print(bad)\n"
    )
    proc = _python(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_residual_names_without_the_rl_package_say_what_to_import():
    code = (
        "import controllers\n"
        "from nao_balance_env import BalanceConfig\n"
        "controllers.make('residual:/some/run', BalanceConfig())\n"
    )
    proc = _python(code)
    assert proc.returncode != 0
    assert "ValueError" in proc.stderr and "import nao_balance_env.rl" in proc.stderr


def test_importing_rl_registers_the_residual_prefix(tmp_path):
    assert "residual:" in controllers.registered_prefixes()
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        controllers.make(f"residual:{tmp_path}", BalanceConfig())
    with pytest.raises(TypeError, match="no parameters"):
        load_residual(str(tmp_path), BalanceConfig(), beta=1.0)
    controllers.register_prefix("residual:", load_residual)  # the same factory again: no-op
    with pytest.raises(ValueError, match="already registered"):
        controllers.register_prefix("residual:", lambda rest, env: None)


def test_register_prefix_routes_names_to_the_factory(monkeypatch):
    monkeypatch.setattr(controllers, "_PREFIX_FACTORIES", dict(controllers._PREFIX_FACTORIES))
    seen = []

    def factory(rest, env, **params):
        seen.append((rest, env, params))
        return controllers.make("nominal", env)

    controllers.register_prefix("fixed:", factory)
    cfg = BalanceConfig()
    ctl = controllers.make("fixed:abc", cfg, gain=2)
    assert isinstance(ctl, controllers.NominalController) and seen == [("abc", cfg, {"gain": 2})]
    for bad in ("", "thesis"):
        with pytest.raises(ValueError, match="prefix"):
            controllers.register_prefix(bad, factory)
    with pytest.raises(ValueError, match="unknown controller 'fixed'"):
        controllers.make("fixed", cfg)


def test_training_rejects_bad_arguments_naming_them(tmp_path):
    with pytest.raises(ValueError, match="'dqn'"):
        train("thesis", tmp_path, algo="dqn")
    with pytest.raises(ValueError, match="unknown backend 'mujoco'"):
        train("thesis", tmp_path, backend="mujoco")
    with pytest.raises(ValueError, match="'lqr'"):
        train("lqr", tmp_path)
    with pytest.raises(ValueError, match="seed"):
        train("thesis", tmp_path, seed=-1)
    assert heldout_seed(3) == nao_balance_env.rl.EVAL_SEED_OFFSET + 3 >= nao_balance_env.rl.TRAIN_SEED_LIMIT
