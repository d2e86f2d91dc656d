"""`jetx fly` and `jetx demo`: the per-step table, the CSV, the one-line errors, the demo's summary."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.policies import RandomPolicy, policy_rng
from jetx.trainer.flight.state import state_names
from jetx.trainer.flight.task_names import TASKS
from jetx.trainer.flight.tasks import fly_episode
from jetx.trainer.pets.policies import fly_policy


def random_episode(task: str, seed: int):
    return fly_episode(task, RandomPolicy(policy_rng(seed)), seed)


def test_fly_policy_flies_the_named_policy_from_the_seed():
    traj, same = fly_policy("land", "random", 5), random_episode("land", 5)
    assert np.array_equal(traj.states, same.states) and np.array_equal(traj.actions, same.actions)
    assert traj.info["policy"] == "random" and traj.seed == 5


def test_cli_fly_prints_a_table_and_writes_the_csv(tmp_path, run_cli):
    path = tmp_path / "chase.csv"
    code, out, err = run_cli(["fly", "--task", "chase", "--policy", "random", "--seed", "3", "--csv", str(path)])
    assert code in (0, None), err
    assert "return" in out and "end: " in out and "reward" in out
    rows = list(csv.reader(open(path)))
    header = rows[0]
    assert header == ["step", *state_names(), "action_pitch", "action_roll", "action_yaw", "action_thrust",
                      *FEATURE_NAMES, "oracle_reward"]
    tr = random_episode("chase", 3)
    assert len(rows) == tr.length + 2
    last = [float(v) for v in rows[-1]]
    assert last[0] == tr.length
    assert np.array_equal(last[1:38], tr.states[-1]) and np.array_equal(last[38:42], tr.actions[-1])
    assert np.array_equal(last[42:72], tr.features[-1]) and last[72] == tr.oracle_rewards[-1]
    assert f"return {tr.oracle_return:.2f}" in out


@pytest.mark.parametrize(
    "args, words",
    [
        (("fly", "--task", "dogfight"), "unknown task"),
        (("fly", "--seed", "-1"), "'--seed': Input should be greater than or equal to 0 (valid: 0..4294967295)"),
        (("fly", "--seed", str(2**32)), "'--seed': Input should be less than or equal to 4294967295 (valid: 0..4294967295)"),
        (("fly", "--policy", "aces"), "unknown policy"),
        (("fly", "--csv", "/nonexistent-dir/x.csv"), "no such folder to write"),
    ],
)
def test_cli_fly_errors_are_one_line_with_exit_code_2(run_cli, args, words):
    assert words in run_cli.error(list(args))


def test_cli_demo_summarises_each_task(run_cli):
    code, out, _ = run_cli(["demo"])
    assert code in (0, None)
    lines = out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list(TASKS)
    assert all("return" in ln and "min altitude" in ln for ln in lines)
