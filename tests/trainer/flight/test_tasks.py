"""Follow / Chase / Land: initial conditions, reference jets, termination, determinism, random flying."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.flight import tasks
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.oracles import CHASE_SAFE_ALT, reward
from jetx.trainer.flight.policies import RandomPolicy, policy_rng
from jetx.trainer.pets.policies import make_policy
from jetx.trainer.flight.sim import InitialCondition
from jetx.trainer.flight.state import RJ_FWD, RJ_POS, RJ_VEL, STATE_DIM
from jetx.trainer.flight.tasks import (
    END_REASONS,
    FAILURE_REASONS,
    MAX_STEPS,
    TaskEpisode,
    fly_episode,
)
from jetx.trainer.flight import reference_jet
from jetx.trainer.flight.reference_jet import chase_reference
from jetx.trainer.flight.task_names import TASKS
from jetx.trainer.flight.units import LENGTH_UNIT_M


# Columns of an RJ table row [18] (reference_jet.chase_reference, TaskEpisode.rj_table).
T_POS, T_VEL, T_ACC, T_FWD, T_UP = slice(0, 3), slice(3, 6), slice(6, 9), slice(12, 15), slice(15, 18)


def random_episode(task: str, seed: int):
    return fly_episode(task, RandomPolicy(policy_rng(seed)), seed)


# --- determinism ----------------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_trajectory(task):
    a, b = random_episode(task, 11), random_episode(task, 11)
    for name in ("states", "actions", "features", "oracle_rewards"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.end_reason == b.end_reason and a.info["initial_conditions"] == b.info["initial_conditions"]
    c = random_episode(task, 12)
    assert not np.array_equal(a.states[0], c.states[0])


def test_initial_conditions_come_only_from_the_generator():
    s1 = TaskEpisode("chase", np.random.default_rng(5)).state
    s2 = TaskEpisode("chase", np.random.default_rng(5)).state
    s3 = TaskEpisode("chase", np.random.default_rng(6)).state
    assert np.array_equal(s1, s2) and not np.array_equal(s1, s3)


# --- 100 random episodes per task -----------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_random_policy_flies_100_episodes_without_nan(task):
    reasons = {}
    for seed in range(100):
        tr = random_episode(task, seed)
        assert tr.states.shape == (tr.length + 1, STATE_DIM) and tr.features.shape == (tr.length, len(FEATURE_NAMES))
        assert 1 <= tr.length <= MAX_STEPS[task]
        assert np.all(np.isfinite(tr.states)) and np.all(np.isfinite(tr.features))
        assert np.all(np.isfinite(tr.oracle_rewards)) and np.all(np.abs(tr.actions) <= 1.0)
        assert tr.end_reason in END_REASONS
        if tr.end_reason == "time_limit":
            assert tr.length == MAX_STEPS[task]
        if tr.end_reason in FAILURE_REASONS:  # absorbing failure: padded to the limit with the last step
            flown = tr.info["flown_steps"]
            assert tr.length == MAX_STEPS[task] and 1 <= flown <= MAX_STEPS[task]
            assert np.all(tr.features[flown:] == tr.features[flown - 1])
            assert np.all(tr.oracle_rewards[flown:] == tr.oracle_rewards[flown - 1])
            assert np.all(tr.states[flown:] == tr.states[flown])
        else:
            assert tr.info["flown_steps"] == tr.length
        assert tr.info["trim_ok"]
        assert np.allclose(tr.oracle_rewards, reward(task, tr.features))
        reasons[tr.end_reason] = reasons.get(tr.end_reason, 0) + 1
    # Random flying is violent but the starts are flyable: most Follow/Chase episodes run to the limit.
    if task in ("follow", "chase"):
        assert reasons.get("time_limit", 0) >= 60, reasons
    else:
        assert reasons.get("passed_touchdown", 0) >= 10, reasons


# --- task definitions -----------------------------------------------------------------------------


def test_follow_rj_flies_straight_level_opposite_to_ej():
    for seed in range(5):
        ep = TaskEpisode("follow", np.random.default_rng(seed))
        s = ep.state
        ej_v, rj_v = s[3:6], s[RJ_VEL]
        cos = ej_v @ rj_v / np.linalg.norm(ej_v) / np.linalg.norm(rj_v)
        assert cos == pytest.approx(-1.0, abs=1e-6)
        table = ep.rj_table
        assert np.allclose(table[:, 5], 0.0) and np.allclose(table[:, T_ACC], 0.0)  # level, unaccelerated
        assert np.allclose(table[:, T_VEL], table[0, T_VEL])  # constant velocity
        assert np.allclose(np.diff(table[:, 0:3], axis=0), table[1:, 3:6] * 0.1)
        lateral = abs(ep.info["initial_conditions"]["rj_lateral_m"])
        assert tasks.FOLLOW_RJ_LATERAL_M[0] <= lateral <= tasks.FOLLOW_RJ_LATERAL_M[1]


def test_chase_starts_behind_rj_near_the_oracle_separation():
    for seed in range(5):
        s = TaskEpisode("chase", np.random.default_rng(seed)).state
        d = s[RJ_POS] - s[0:3]
        dist_u = np.linalg.norm(d) / LENGTH_UNIT_M
        assert 15.0 < dist_u < 28.0
        assert d @ s[12:15] > 0.9 * np.linalg.norm(d)  # RJ ahead, within line of sight
        assert s[2] > CHASE_SAFE_ALT * LENGTH_UNIT_M + 500.0


def test_chase_rj_never_goes_below_the_safe_floor():
    floor = CHASE_SAFE_ALT * LENGTH_UNIT_M
    lowest = np.inf
    for seed in range(300):
        r = chase_reference(np.random.default_rng(seed), (0.0, 0.0, floor + 50.0), 0.0, 240.0, 20, floor)
        lowest = min(lowest, r[:, 2].min())
        assert r[:, 2].min() > floor
    assert lowest < floor + 20.0  # the guard is exercised: some paths dive right down to it


def test_chase_path_kernel_is_bit_for_bit_the_python_loop(monkeypatch):
    # The compiled integration loop must equal the same source interpreted exactly (any difference would
    # change every Chase episode), over random starts, floors right below the start and inputs beyond
    # the +-1 the task draws (clamps on both sides of every limit).
    rng = np.random.default_rng(5)
    compiled = reference_jet._chase_path_kernel

    def interpreted(*args):  # noqa: ANN002, ANN202
        with monkeypatch.context() as m:
            m.setattr(reference_jet, "_chase_path_kernel", compiled.py_func)
            return reference_jet.chase_path(*args)
    for k in range(300):
        n = int(rng.integers(1, 30))
        u = rng.uniform(-1.0, 1.0, (n, 3)) * (1.0 if k % 2 else 3.0)
        h = rng.uniform(760.0, 3000.0)
        floor = [tasks.CHASE_FLOOR_M, h - rng.uniform(0.1, 5.0), 0.0][k % 3]
        args = (u, (rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3), h), rng.uniform(-7.0, 7.0),
                rng.uniform(100.0, 320.0), floor)
        ref = interpreted(*args)
        fast = reference_jet.chase_path(*args)
        assert fast.shape == ref.shape == (n * reference_jet.RJ_SUBSTEPS + 1, 11)
        assert np.array_equal(fast, ref), k


def test_chase_rj_is_erratic_but_kinematically_consistent():
    r = chase_reference(np.random.default_rng(3), (0.0, 0.0, 2000.0), 1.0, 220.0, 20, tasks.CHASE_FLOOR_M)
    dt = 0.1
    assert np.allclose((r[1:, 0:3] - r[:-1, 0:3]) / dt, r[1:, 3:6], atol=1e-6)  # position follows velocity
    dv = (r[1:, 3:6] - r[:-1, 3:6]) / dt
    err = np.linalg.norm(dv - r[1:, T_ACC], axis=1)  # acceleration is dv/dt, to first order in the 0.1 s step
    assert np.all(err < 0.03 * np.linalg.norm(r[1:, T_ACC], axis=1) + 0.05)
    assert np.allclose(np.linalg.norm(r[:, T_FWD], axis=1), 1) and np.allclose(np.linalg.norm(r[:, T_UP], axis=1), 1)
    assert np.allclose(np.sum(r[:, T_FWD] * r[:, T_UP], axis=1), 0, atol=1e-12)


def test_chase_rj_weaves():
    """Over many seeds RJ banks hard both ways, pulls g and changes heading: an erratic target."""
    turns, reversals, peak_g = [], [], []
    for seed in range(40):
        r = chase_reference(np.random.default_rng(seed), (0.0, 0.0, 2500.0), 0.0, 220.0, 20, tasks.CHASE_FLOOR_M)
        turns.append(np.ptp(np.unwrap(np.arctan2(r[:, 12], r[:, 13]))))
        right_wing_down = -np.cross(r[:, T_FWD], r[:, T_UP])[:, 2]  # bank sign: right axis pointing down
        reversals.append(np.sum(np.diff(np.sign(right_wing_down[1:])) != 0))
        peak_g.append(np.max(np.linalg.norm(r[:, T_ACC] + [0, 0, 9.81], axis=1) / 9.81))
    assert np.median(turns) > math.radians(20) and np.max(turns) > math.radians(60)
    assert np.median(reversals) >= 2
    assert np.median(peak_g) > 2.5 and np.max(peak_g) < 6.5


def test_land_rj_is_the_touchdown_pose_and_ej_starts_short_of_it():
    for seed in range(5):
        ep = TaskEpisode("land", np.random.default_rng(seed))
        s = ep.state
        assert np.allclose(s[RJ_POS], 0.0) and np.allclose(s[RJ_VEL], 0.0)
        assert math.degrees(math.asin(s[RJ_FWD][2])) == pytest.approx(tasks.LAND_RJ_PITCH_DEG)
        assert s[RJ_FWD][1] > 0.99  # runway along +y
        assert -1900 <= s[1] <= -1400 and abs(s[0]) <= 150 and 50 <= s[2] <= 180
        assert ep.jet.gear_down and ep.jet.fdm["gear/gear-pos-norm"] == 1.0


def test_land_ends_when_ej_passes_the_touchdown_point():
    # A scripted start 180 m short, on a 3 deg glide at 90 m/s: EJ passes y = 0 in its third step.
    ic = InitialCondition(x=0.0, y=-180.0, height=10.0, airspeed=90.0, heading=0.0, gamma=math.radians(-3),
                          gear_down=True)
    ep = TaskEpisode("land", np.random.default_rng(0), initial_condition=ic)
    results = []
    while not ep.done:
        results.append(ep.step([0.0, 0.0, 0.0, -0.5]))
    last = results[-1]
    assert last.end_reason == "passed_touchdown" and last.terminated and not last.truncated
    assert len(results) == 2 or len(results) == 3
    assert last.state[1] >= 0.0 and all(r.state[1] < 0.0 for r in results[:-1])
    with pytest.raises(JetxError, match="has ended"):
        ep.step([0.0, 0.0, 0.0, 0.0])


def test_time_limit_truncates():
    ep = TaskEpisode("follow", np.random.default_rng(0))
    res = [ep.step([0.0, 0.0, 0.0, 0.0]) for _ in range(20)]
    assert [r.truncated for r in res] == [False] * 19 + [True]
    assert res[-1].end_reason == "time_limit" and not res[-1].terminated and ep.done


# --- bad input ------------------------------------------------------------------------------------


def test_bad_task_seed_and_action_are_jetx_errors():
    with pytest.raises(JetxError, match="unknown task 'dogfight'"):
        TaskEpisode("dogfight", np.random.default_rng(0))
    with pytest.raises(JetxError, match="Generator"):
        TaskEpisode("chase", 3)
    for seed in (-1, 2**32, 1.5, True):
        with pytest.raises(JetxError, match="seed"):
            fly_episode("chase", RandomPolicy(np.random.default_rng(0)), seed)
    ep = TaskEpisode("chase", np.random.default_rng(0))
    for bad in ([0.0, 0.0, 0.0], [0.0, np.nan, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]):
        with pytest.raises(JetxError):
            ep.step(bad)
    assert ep.t == 0


def test_a_policy_returning_nan_is_a_jetx_error():
    class Broken:
        def reset(self):
            pass

        def act(self, state):
            return np.full(4, np.nan)

    with pytest.raises(JetxError, match="finite"):
        fly_episode("follow", Broken(), 0)


def test_policies():
    with pytest.raises(JetxError, match="unknown policy 'aces'"):
        make_policy("aces", "chase", np.random.default_rng(0))
    p = make_policy("random", "chase", np.random.default_rng(0))
    a = np.array([p.act(np.zeros(STATE_DIM)) for _ in range(2000)])
    assert a.shape == (2000, 4) and a.min() >= -1 and a.max() <= 1 and abs(a.mean()) < 0.05
    assert not np.array_equal(policy_rng(3).uniform(size=4), np.random.default_rng(3).uniform(size=4))
