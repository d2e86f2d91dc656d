"""Oracle reward formulas on hand-computed feature values, and the B-Pref style preference teacher."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from jetx.errors import JetxError
from jetx.trainer.loop.annotators import Annotator
from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES
from jetx.trainer.flight.oracles import (
    LENGTH_UNIT_M,
    ORACLE_FEATURES,
    PreferenceOracle,
    calibrate_beta,
    discounted_return,
    expected_error_rate,
    preference_probability,
    reward,
)
from jetx.trainer.reward.models import OracleReward, RewardModel
from jetx.trainer.flight.trajectory import Trajectory


def fvec(**values: float) -> np.ndarray:
    """A 30-feature row, zero except the named features."""
    x = np.zeros(len(FEATURE_NAMES))
    for name, v in values.items():
        x[FEATURE_INDEX[name]] = v
    return x


# ------------------------------------------------------------------------------------------------
# Reward formulas


def test_length_unit_is_about_one_f16_length():
    assert 15.0 <= LENGTH_UNIT_M <= 16.0


def test_follow_formula():
    # -(30 + 0.05 * (-4) + 10 * 0.2) = -(30 - 0.2 + 2) = -31.8
    assert reward("follow", fvec(dist=30, closing_speed=-4, up_error=0.2)) == pytest.approx(-31.8)
    # Opening at 10 u/s costs 0.5 more than standing still.
    assert reward("follow", fvec(dist=5, closing_speed=10)) == pytest.approx(-5.5)


def test_chase_formula():
    # -(|25 - 20| + 10 * 0.1 + 5 * 0.2 + 100 * [60 < 50]) = -(5 + 1 + 1 + 0) = -7
    assert reward("chase", fvec(dist=25, los_error=0.1, abs_roll=0.2, alt=60)) == pytest.approx(-7.0)
    # Too close is as bad as too far; below the safe altitude costs 100 more.
    assert reward("chase", fvec(dist=15, los_error=0.1, abs_roll=0.2, alt=60)) == pytest.approx(-7.0)
    assert reward("chase", fvec(dist=25, los_error=0.1, abs_roll=0.2, alt=40)) == pytest.approx(-107.0)
    # The bracket is strict: alt exactly 50 is safe.
    assert reward("chase", fvec(dist=20, alt=50)) == pytest.approx(0.0)
    assert reward("chase", fvec(dist=20, alt=49.999)) == pytest.approx(-100.0)


def test_land_formula():
    x = fvec(abs_lr_offset=12, alt=20, hdg_error=0.1, abs_roll=0.2, pitch_error=0.3, yaw_rate=0.04,
             roll_rate=0.08, pitch_rate=0.12, g_force=1.5, thrust=40, delta_thrust=10, delta_dist_hor=-5,
             delta_alt_error=1)
    # continuous: 0.05*12 + 0.05*20 + 0.1 + 0.2 + 0.5*0.3 + 0.25*(0.04+0.08+0.12) + 0.1*1.5 + 0.025*40 + 0.05*10
    #           = 0.6 + 1.0 + 0.1 + 0.2 + 0.15 + 0.06 + 0.15 + 1.0 + 0.5 = 3.76
    # brackets: [-5 > 0] + 2 [1 > 0] + [12 > 10] + 10 [20 < 0.6] = 0 + 2 + 1 + 0 = 3
    assert reward("land", x) == pytest.approx(-6.76)
    y = fvec(abs_lr_offset=5, alt=0.5, thrust=20, delta_dist_hor=1, delta_alt_error=-1, g_force=1.0)
    # 0.05*5 + 0.05*0.5 + 0.1*1 + 0.025*20 + [1 > 0] + 2 [-1 > 0] + [5 > 10] + 10 [0.5 < 0.6]
    # = 0.25 + 0.025 + 0.1 + 0.5 + 1 + 0 + 0 + 10 = 11.875
    assert reward("land", y) == pytest.approx(-11.875)


@pytest.mark.parametrize("task", ["follow", "chase", "land"])
def test_oracle_reads_exactly_its_features(task):
    """Changing an unused feature never changes the reward; changing a used one does."""
    rng = np.random.default_rng(3)
    base = rng.uniform(-60, 60, size=(200, 30))
    r0 = reward(task, base)
    used = {FEATURE_INDEX[n] for n in ORACLE_FEATURES[task]}
    for j in range(30):
        x = base.copy()
        x[:, j] = rng.uniform(-100, 100, size=200)
        changed = not np.allclose(reward(task, x), r0)
        assert changed == (j in used), FEATURE_NAMES[j]


@pytest.mark.parametrize("task", ["follow", "chase", "land"])
def test_numpy_and_torch_agree_and_batch(task):
    rng = np.random.default_rng(5)
    x = rng.uniform(-5, 60, size=(2, 3, 30))
    out = reward(task, x)
    assert out.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert out[i, j] == pytest.approx(float(reward(task, x[i, j])))
    t64 = reward(task, torch.from_numpy(x))
    t32 = reward(task, torch.from_numpy(x).float())
    assert t64.dtype == torch.float64 and t32.dtype == torch.float32
    np.testing.assert_allclose(t64.numpy(), out, rtol=1e-12)
    np.testing.assert_allclose(t32.numpy(), out, rtol=1e-5)
    assert reward(task, x.astype(np.float32)).dtype == np.float32


def test_torch_gradient_of_follow():
    x = torch.from_numpy(fvec(dist=30, closing_speed=-4, up_error=0.2)).requires_grad_()
    reward("follow", x).backward()
    grad = x.grad.numpy()
    assert grad[FEATURE_INDEX["dist"]] == -1.0
    assert grad[FEATURE_INDEX["closing_speed"]] == pytest.approx(-0.05)
    assert grad[FEATURE_INDEX["up_error"]] == -10.0


def test_bad_task_and_shape():
    with pytest.raises(JetxError, match="unknown task"):
        reward("loop", np.zeros(30))
    with pytest.raises(JetxError, match="30 features"):
        reward("chase", np.zeros(29))
    with pytest.raises(JetxError):
        OracleReward("formation")


def test_oracle_reward_model_protocol():
    model = OracleReward("land")
    assert isinstance(model, RewardModel)
    assert list(model.feature_names) == list(FEATURE_NAMES)
    assert model.used_features == ORACLE_FEATURES["land"]
    x = np.random.default_rng(0).uniform(0, 20, size=(7, 30))
    np.testing.assert_array_equal(model.predict(x), reward("land", x))
    assert isinstance(model.predict(torch.from_numpy(x)), torch.Tensor)


# ------------------------------------------------------------------------------------------------
# Preference teacher


def chase_traj(rewards: list[float]) -> Trajectory:
    """A Chase trajectory whose oracle rewards are exactly `rewards` (each <= 0): dist = 20 + |r|."""
    r = np.asarray(rewards, dtype=float)
    assert np.all(r <= 0)
    feats = np.zeros((len(r), 30))
    feats[:, FEATURE_INDEX["dist"]] = 20.0 - r
    feats[:, FEATURE_INDEX["alt"]] = 100.0
    np.testing.assert_allclose(reward("chase", feats), r)
    T = len(r)
    return Trajectory(task="chase", states=np.zeros((T + 1, 37)), actions=np.zeros((T, 4)), features=feats,
                      oracle_rewards=r)


def draws(oracle: PreferenceOracle, a: Trajectory, b: Trajectory, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([oracle.compare(a, b, rng) for _ in range(n)])


def test_satisfies_annotator_protocol():
    oracle = PreferenceOracle("chase")
    assert isinstance(oracle, Annotator)
    assert oracle.name == "oracle-chase"
    assert "beta=0.5" in PreferenceOracle("chase", beta=0.5).name


def test_beta_zero_picks_the_higher_return():
    good, bad = chase_traj([-1, -1, -1]), chase_traj([-1, -2, -1])
    oracle = PreferenceOracle("chase")
    rng = np.random.default_rng(0)
    assert oracle.compare(good, bad, rng) == 1.0
    assert oracle.compare(bad, good, rng) == 0.0
    # Lengths may differ: the sum decides (-3 vs -2.5).
    assert oracle.compare(good, chase_traj([-2.5]), rng) == 0.0


def test_exact_ties_are_broken_at_random_but_seeded():
    a, b = chase_traj([-1, -2]), chase_traj([-2, -1])  # same return, -3
    oracle = PreferenceOracle("chase")
    labels = draws(oracle, a, b, 2000, seed=11)
    assert set(np.unique(labels)) == {0.0, 1.0}
    assert abs(labels.mean() - 0.5) < 4 * math.sqrt(0.25 / 2000)
    np.testing.assert_array_equal(labels, draws(oracle, a, b, 2000, seed=11))
    assert not np.array_equal(labels, draws(oracle, a, b, 2000, seed=12))


def test_epsilon_flips_at_its_rate():
    good, bad = chase_traj([-1]), chase_traj([-5])
    labels = draws(PreferenceOracle("chase", epsilon=0.2), good, bad, 5000, seed=1)
    flipped = np.mean(labels == 0.0)
    assert abs(flipped - 0.2) < 4 * math.sqrt(0.2 * 0.8 / 5000)
    assert set(np.unique(labels)) == {0.0, 1.0}


def test_gamma_discounts_early_steps():
    early_mistake, late_mistake = chase_traj([-10, 0, 0]), chase_traj([0, 0, -5])
    rng = np.random.default_rng(0)
    # Undiscounted: -10 < -5, the late mistake wins.
    assert PreferenceOracle("chase").compare(early_mistake, late_mistake, rng) == 0.0
    # gamma = 0.5: -10 * 0.5^2 = -2.5 > -5 * 0.5^0 = -5, the early mistake is forgotten and wins.
    assert PreferenceOracle("chase", gamma=0.5).compare(early_mistake, late_mistake, rng) == 1.0
    # gamma = 0.75: -10 * 0.5625 = -5.625 < -5: still loses.
    assert PreferenceOracle("chase", gamma=0.75).compare(early_mistake, late_mistake, rng) == 0.0
    assert discounted_return(np.array([-10.0, 0.0, 0.0]), 0.5) == pytest.approx(-2.5)
    assert discounted_return(np.array([1.0, 2.0, 4.0]), 0.5) == pytest.approx(0.25 + 1.0 + 4.0)
    assert discounted_return(np.array([1.0, 2.0, 4.0]), 1.0) == pytest.approx(7.0)


def test_beta_gives_the_bradley_terry_probability():
    a, b = chase_traj([-1, -1]), chase_traj([-2, -2])  # returns -2 and -4, gap 2
    beta = 2.0 / math.log(3.0)  # sigmoid(2 / beta) = sigmoid(ln 3) = 3/4
    assert float(preference_probability(-2.0, -4.0, beta)) == pytest.approx(0.75)
    labels = draws(PreferenceOracle("chase", beta=beta), a, b, 6000, seed=2)
    assert abs(labels.mean() - 0.75) < 4 * math.sqrt(0.75 * 0.25 / 6000)
    # With a mistake rate on top: 0.75 (1 - 0.1) + 0.25 * 0.1 = 0.7.
    labels = draws(PreferenceOracle("chase", beta=beta, epsilon=0.1), a, b, 6000, seed=3)
    assert abs(labels.mean() - 0.7) < 4 * math.sqrt(0.7 * 0.3 / 6000)


def test_equal_threshold_labels_half_on_undiscounted_returns():
    a, b = chase_traj([-1.0, -1.0]), chase_traj([-1.3, -1.0])  # undiscounted gap 0.3
    rng = np.random.default_rng(0)
    assert PreferenceOracle("chase", equal_threshold=0.5, epsilon=0.5).compare(a, b, rng) == 0.5
    assert PreferenceOracle("chase", equal_threshold=0.2).compare(a, b, rng) == 1.0


def test_determinism_per_seed():
    a, b = chase_traj([-1, -3, -2]), chase_traj([-2, -2, -1.5])
    oracle = PreferenceOracle("chase", beta=1.0, gamma=0.9, epsilon=0.1)
    first = draws(oracle, a, b, 300, seed=5)
    np.testing.assert_array_equal(first, draws(oracle, a, b, 300, seed=5))
    assert 0.0 < first.mean() < 1.0


def test_refuses_other_tasks_and_bad_settings():
    land = Trajectory(task="land", states=np.zeros((2, 37)), actions=np.zeros((1, 4)),
                      features=np.zeros((1, 30)), oracle_rewards=np.zeros(1))
    with pytest.raises(JetxError, match="cannot judge"):
        PreferenceOracle("chase").compare(land, chase_traj([-1]), np.random.default_rng(0))
    for kwargs in ({"beta": -1}, {"gamma": 0}, {"gamma": 1.5}, {"epsilon": 1.2}, {"equal_threshold": -1}):
        with pytest.raises(JetxError):
            PreferenceOracle("chase", **kwargs)
    with pytest.raises(JetxError):
        PreferenceOracle("dogfight")


def test_preference_probability_and_calibration():
    np.testing.assert_array_equal(preference_probability([3, 1, 2], [1, 3, 2], 0.0), [1.0, 0.0, 0.5])
    p = preference_probability(np.array([1e6, -1e6]), 0.0, 1.0)  # no overflow
    np.testing.assert_array_equal(p, [1.0, 0.0])
    rng = np.random.default_rng(9)
    ga, gb = rng.normal(-50, 10, 500), rng.normal(-50, 10, 500)
    assert expected_error_rate(ga, gb, 0.0) == 0.0
    assert expected_error_rate(ga, gb, 0.0, epsilon=0.1) == pytest.approx(0.1)
    for target in (0.1, 0.2, 0.3, 0.45):
        beta = calibrate_beta(ga, gb, target)
        assert expected_error_rate(ga, gb, beta) == pytest.approx(target, abs=1e-6)
    with pytest.raises(JetxError):
        calibrate_beta(ga, gb, 0.6)
