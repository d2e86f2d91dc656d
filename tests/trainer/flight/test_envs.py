"""The Gymnasium environments jetx/Follow-v0, jetx/Chase-v0, jetx/Land-v0."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jetx  # noqa: F401  (registers the environments)
from jetx.errors import JetxError
from jetx.trainer.flight.env_registry import ENV_IDS
from jetx.trainer.flight.features import FEATURE_NAMES, features
from jetx.trainer.flight.oracles import reward


@pytest.mark.parametrize("task, env_id", sorted(ENV_IDS.items()))
def test_check_env_passes(task, env_id):
    env = gym.make(env_id)
    assert env.unwrapped.task == task
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # The only warnings allowed are Gymnasium's remarks on the unbounded observation Box (positions,
    # speeds and accelerations have no hard physical bound).
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


@pytest.mark.parametrize("env_id", sorted(ENV_IDS.values()))
def test_episode_reward_is_the_oracle_reward_and_info_has_features(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=4)
    assert obs.shape == (37,) and obs.dtype == np.float64 and "initial_conditions" in info
    total, steps = 0.0, 0
    while True:
        prev = obs
        obs, r, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        f = info["features"]
        assert f.shape == (len(FEATURE_NAMES),) and np.all(np.isfinite(f))
        assert np.array_equal(f, features(prev, obs))
        assert r == float(reward(env.unwrapped.task, f))
        total += r
        if terminated or truncated:
            assert info["end_reason"] is not None and truncated == (info["end_reason"] == "time_limit")
            break
        assert info["end_reason"] is None
    assert 1 <= steps <= env.unwrapped._episode.max_steps


def test_same_seed_same_episode_across_environments():
    def run(seed):
        env = gym.make("jetx/Chase-v0")
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out, rewards = [obs], []
        for _ in range(6):
            obs, r, te, tr, _ = env.step(env.action_space.sample())
            out.append(obs)
            rewards.append(r)
        return np.array(out), rewards

    (a, ra), (b, rb) = run(7), run(7)
    assert np.array_equal(a, b) and ra == rb
    c, _ = run(8)
    assert not np.array_equal(a[0], c[0])


def test_bad_action_and_step_before_reset_raise_jetx_error():
    env = gym.make("jetx/Land-v0").unwrapped
    with pytest.raises(JetxError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=0)
    with pytest.raises(JetxError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(JetxError, match="finite"):
        env.step(np.array([0, np.nan, 0, 0], dtype=np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium's own warning about the unsupported render mode
        with pytest.raises(JetxError, match="render"):
            gym.make("jetx/Chase-v0", render_mode="human")


def test_module_prefixed_id_works_without_importing_jetx_first():
    code = (
        "import gymnasium as gym; e = gym.make('jetx.trainer.flight.envs:jetx/Follow-v0'); o, _ = e.reset(seed=1); "
        "print(o.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("(37,)")


def test_import_jetx_registers_without_loading_the_simulator():
    code = (
        "import sys, jetx, gymnasium as gym; "
        "print('jetx/Chase-v0' in gym.registry, 'jsbsim' in sys.modules, 'jetx.trainer.flight.tasks' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False", "False"]
