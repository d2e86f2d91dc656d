"""The paper's metrics on hand-built data with hand-computed answers."""

import math

import numpy as np
import pytest

from jetx.trainer.loop import metrics as M


def test_returns_by_id_sums_each_trajectory():
    r = np.array([1.0, 2.0, 3.0, -1.0, 0.5])
    traj = np.array([7, 7, 7, 2, 2])
    assert M.returns_by_id(r, traj) == {7: 6.0, 2: -0.5}


def test_loss_01_counts_wrong_directions_and_predicted_ties_as_wrong():
    returns = {0: 1.0, 1: 2.0, 2: 2.0, 3: 0.0}
    a = np.array([1, 0, 1, 2, 3])
    b = np.array([0, 1, 2, 3, 0])
    p = np.array([1.0, 1.0, 1.0, 0.5, 0.0])
    # (1 > 0, says a): right; (0 vs 1, says a): wrong; (1 == 2): predicted tie -> wrong;
    # p = 0.5 ignored; (3 < 0, says b): right  -> 2 wrong of 4 strict
    assert M.loss_01(returns, a, b, p) == 0.5
    assert M.loss_01(returns, a[3:4], b[3:4], p[3:4]) is None  # only a tie: undefined


def test_loss_01_uses_the_tree_fits_rule() -> None:
    """Returns equal up to rounding are a predicted tie (wrong), as in the fit; the fit's reported 0-1
    loss and metrics.loss_01 of the fitted tree's returns agree."""
    import warnings

    from jetx.trainer.reward.fit import TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import recipe_for
    from jetx.trainer.reward.synth import synthetic_problem

    # 0.1 + 0.2 = 0.30000000000000004 > 0.3 in floating point, but the two returns are the same sum
    returns = {0: 0.1 + 0.2, 1: 0.3, 2: 1.0}
    a, b, p = np.array([0, 2]), np.array([1, 1]), np.array([1.0, 1.0])
    assert M.loss_01(returns, a, b, p) == 0.5
    pr = synthetic_problem(n_traj=40, n_prefs=200, n_feat=4, seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        tree = fit_reward_tree(pr.X, pr.traj, pr, recipe_for("paper", return_sign="negative", max_leaves=6),
                               feature_names=pr.feature_names)
    ids, G = tree.returns(pr.X, pr.traj)
    assert M.loss_01(dict(zip(ids.tolist(), G.tolist())), pr.a, pr.b, pr.p) == tree.fit_info["loss_01"]


def test_loss_nll_matches_hand_computation():
    returns = {0: 0.0, 1: math.log(3.0)}  # sigmoid(log 3) = 3/4
    nll = M.loss_nll(returns, np.array([1, 1]), np.array([0, 0]), np.array([1.0, 0.5]))
    expected = (-math.log(0.75) + (-0.5 * math.log(0.75) - 0.5 * math.log(0.25))) / 2
    assert nll == pytest.approx(expected, rel=1e-12)
    assert M.loss_nll(returns, np.zeros(0), np.zeros(0), np.zeros(0)) is None


def test_oracle_regret_ratio():
    assert M.oracle_regret_ratio(-60.0, -40.0, -140.0) == pytest.approx(0.2)
    assert M.oracle_regret_ratio(-40.0, -40.0, -140.0) == 0.0
    assert M.oracle_regret_ratio(-30.0, -40.0, -140.0) == pytest.approx(-0.1)  # beats the oracle agent
    assert M.oracle_regret_ratio(-140.0, -40.0, -140.0) == pytest.approx(1.0)
    assert M.oracle_regret_ratio(-1.0, -5.0, -5.0) is None


def test_pearson_and_kendall_on_small_series():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert M.pearson(x, 2 * x + 1) == pytest.approx(1.0)
    assert M.pearson(x, -x) == pytest.approx(-1.0)
    # r of (1,2,3) with (1,3,2): cov = 0.5, var = 1 each -> 0.5
    assert M.pearson(np.array([1.0, 2.0, 3.0]), np.array([1.0, 3.0, 2.0])) == pytest.approx(0.5)
    # tau of (1,2,3,4) vs (1,3,2,4): 5 concordant, 1 discordant of 6 pairs -> 4/6
    assert M.kendall(x, np.array([1.0, 3.0, 2.0, 4.0])) == pytest.approx(4 / 6)
    assert M.pearson(np.ones(4), x) is None and M.kendall(x, np.ones(4)) is None


def test_eval_fidelity_combines_per_step_and_per_trajectory():
    oracle = np.array([-1.0, -2.0, -3.0, -4.0, -5.0, -6.0])
    traj = np.array([0, 0, 1, 1, 2, 2])  # returns -3, -7, -11
    pred = np.array([0.0, 0.0, 5.0, 0.0, 1.0, 1.0])  # returns 0, 5, 2 -> ranks (0 < 2 < 5) vs oracle
    out = M.eval_fidelity(pred, oracle, traj)
    # oracle ranks trajectories 0 > 1 > 2; pred 1 > 2 > 0: pairs (0,1) disc, (0,2) disc, (1,2) conc -> -1/3
    assert out["eval_kendall"] == pytest.approx(-1 / 3)
    assert out["eval_pearson"] == pytest.approx(float(np.corrcoef(pred, oracle)[0, 1]))
