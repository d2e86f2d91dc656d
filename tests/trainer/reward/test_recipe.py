"""Fit recipes of reward trees: the paper's recipe pinned to the trees it gave before jetx's own recipe
existed, the variance baseline's cross-entropy pruning, and the 0-1 rule shared with the metrics."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
from jetx.trainer.reward.recipes import JetxRecipe, PaperRecipe, recipe_for
from jetx.trainer.reward.synth import synthetic_problem
from jetx.trainer.reward.tree import RewardTree

SNAPSHOT = Path(__file__).parents[2] / "snapshots" / "paper_trees.json"


def _snapshot_problem(case: dict) -> tuple:
    """The synthetic problem of a pinned case; 'soft' cases get 10% ties and 10% soft labels."""
    pr = synthetic_problem(n_traj=case["n_traj"], n_prefs=case["n_prefs"], n_feat=case["n_feat"],
                           seed=case["seed"], walk=case["walk"])
    p = pr.p.copy()
    if case["soft"]:
        rng = np.random.default_rng(case["seed"])
        k = len(p)
        p[rng.choice(k, k // 10, replace=False)] = 0.5
        soft = rng.choice(k, k // 10, replace=False)
        p[soft] = np.where(p[soft] > 0.5, 0.8, np.where(p[soft] < 0.5, 0.3, 0.5))
    return pr, p


@pytest.mark.parametrize("index", range(5))
def test_paper_recipe_reproduces_the_pinned_trees_exactly(index: int) -> None:
    """Five fixed problems (0-1 and 0-1-pruned var, both signs, ties and soft labels, alpha 0, a leaf
    cap): every node array, provenance, g and pruning loss equal what the paper recipe gave when pinned."""
    want = json.loads(SNAPSHOT.read_text())[index]
    case = want["case"]
    pr, p = _snapshot_problem(case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        recipe = PaperRecipe(split=case["split"], prune=case["prune"], alpha=case["alpha"],
                             max_leaves=case["max_leaves"], return_sign=case["sign"])
        tree = fit_reward_tree(pr.X, pr.traj, PreferencePairs(pr.a, pr.b, p), recipe,
                               feature_names=pr.feature_names, rng=case["seed"])
    got = json.loads(tree.to_json())
    assert got["nodes"] == want["nodes"]
    assert got["provenance"] == want["provenance"]
    fi = tree.fit_info
    assert fi["return_estimation"]["g"] == want["g"]
    assert fi["loss_01"] == want["loss_01"] and fi["n_leaves_grown"] == want["n_leaves_grown"]
    assert [s["loss_01"] for s in fi["pruning"]] == want["pruning"]


# -------------------------------------------------------------------------------------------------
# the variance baseline's cross-entropy pruning
# -------------------------------------------------------------------------------------------------


def test_cross_entropy_and_01_pruning_merge_different_leaves() -> None:
    """Four 2-step trajectories at x = 0, 1, 2, 3 with targets g / T = 0, 0.5, 1, 5 in four leaves.
    Either merge ties one preference (0-1: one wrong each, the tie goes to the latest split, node 2);
    the cross-entropy of sigmoid(dG / mean_T) rises less when merging node 1 (hand-computed below)."""
    from jetx.trainer.reward.criteria.cross_entropy import CrossEntropyLoss
    from jetx.trainer.reward.criteria.variance import VarianceSplit
    from jetx.trainer.reward.criteria.zero_one import ZeroOneLoss
    from jetx.trainer.reward.builder import TreeGrower, node_capacity, prune_sequence

    X = np.array([[0.0], [0.0], [1.0], [1.0], [2.0], [2.0], [3.0], [3.0]])
    step_traj = np.repeat(np.arange(4), 2)
    y = np.repeat([0.0, 0.5, 1.0, 5.0], 2)
    grower = TreeGrower(X, step_traj, y, 4, 4, VarianceSplit(1e-12, node_capacity(4)))
    grower.split(0, 0, 1.5)  # nodes 1 (x < 1.5), 2
    grower.split(1, 0, 0.5)  # nodes 3, 4
    grower.split(2, 0, 2.5)  # nodes 5, 6
    np.testing.assert_allclose(grower.G, [0.0, 1.0, 2.0, 10.0])
    ia, ib, p = np.array([1, 3, 2]), np.array([0, 2, 1]), np.ones(3)  # 1 > 0, 3 > 2, 2 > 1: all right
    zero_one = ZeroOneLoss(ia, ib, np.ones(3), 1e-9)
    ce = CrossEntropyLoss(ia, ib, p, scale=2.0)
    sp = lambda d: float(np.log1p(np.exp(-d)))  # -log sigmoid(d)
    assert ce.loss(grower.G) == pytest.approx((sp(0.5) + sp(4.0) + sp(0.5)) / 3)
    # merging node 1: G = 0.5, 0.5, 2, 10; merging node 2: G = 0, 1, 6, 6
    after_1 = (sp(0.0) + sp(4.0) + sp(0.75)) / 3
    after_2 = (sp(0.5) + sp(0.0) + sp(2.5)) / 3
    assert after_1 < after_2
    seq_01 = prune_sequence(grower, zero_one)
    seq_ce = prune_sequence(grower, ce)
    assert seq_01[1]["merged"] == 2 and seq_01[1]["loss"] == pytest.approx(1 / 3)
    assert seq_ce[1]["merged"] == 1 and seq_ce[1]["loss"] == pytest.approx(after_1)
    np.testing.assert_allclose(seq_ce[1]["G"], [0.5, 0.5, 2.0, 10.0])


def test_variance_tree_prunes_on_cross_entropy_by_default() -> None:
    pr = synthetic_problem(n_traj=60, n_prefs=300, n_feat=5, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        ce = fit_reward_tree(pr.X, pr.traj, pr, recipe_for("tree-var", return_sign="negative", max_leaves=40),
                             feature_names=pr.feature_names)
        zo = fit_reward_tree(pr.X, pr.traj, pr, recipe_for("tree-var-01", return_sign="negative", max_leaves=40),
                             feature_names=pr.feature_names)
    assert ce.fit_info["prune"] == "ce" and ce.fit_info["alpha"] == 5e-3
    assert zo.fit_info["prune"] == "0-1" and zo.fit_info["alpha"] == 2.5e-3
    seq = ce.fit_info["pruning"]
    kept = seq[[s["n_leaves"] for s in seq].index(ce.n_leaves)]
    assert kept["objective"] == min(s["loss"] + 5e-3 * s["n_leaves"] for s in seq)
    assert kept["loss"] != kept["loss_01"]  # the objective is the cross-entropy, not the 0-1 loss


# -------------------------------------------------------------------------------------------------
# jetx's recipe
# -------------------------------------------------------------------------------------------------


def _smooth_problem(seed: int, n_traj: int, n_prefs: int, n_feat: int = 6):
    """Random-walk trajectories of 12-20 steps; the hidden per-step reward is smooth, -x0 - 0.5 x1."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(12, 21, n_traj)
    traj = np.repeat(np.arange(n_traj), lengths)
    X = np.concatenate([rng.uniform(0, 10, n_feat) + np.cumsum(rng.normal(0, 1, (T, n_feat)), axis=0)
                        for T in lengths])
    ret = np.bincount(traj, weights=-X[:, 0] - 0.5 * X[:, 1])
    pairs = rng.choice(n_traj * (n_traj - 1) // 2, n_prefs, replace=False)
    iu, ju = np.triu_indices(n_traj, 1)
    a, b = iu[pairs], ju[pairs]
    return X, traj, a, b, (ret[a] > ret[b]).astype(float), ret


def _pair_accuracy(true: np.ndarray, pred: np.ndarray) -> float:
    i, j = np.triu_indices(len(true), 1)
    return float(np.mean(np.sign(true[i] - true[j]) * (pred[i] - pred[j]) > 0))


def test_jetx_recipe_beats_the_paper_recipe_on_a_smooth_reward() -> None:
    """Fitted on 100 trajectories and 500 preferences, scored on 60 unseen trajectories."""
    X, traj, a, b, p, _ = _smooth_problem(0, 100, 500)
    Xt, tt, _, _, _, ret_t = _smooth_problem(1, 60, 10)
    names = [f"x{k}" for k in range(X.shape[1])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        paper = fit_reward_tree(X, traj, PreferencePairs(a, b, p), PaperRecipe(return_sign="negative"),
                                feature_names=names)
        jetx = fit_reward_tree(X, traj, PreferencePairs(a, b, p), JetxRecipe(return_sign="positive"),
                               feature_names=names)
    acc_paper = _pair_accuracy(ret_t, paper.returns(Xt, tt)[1])
    acc_jetx = _pair_accuracy(ret_t, jetx.returns(Xt, tt)[1])
    assert acc_jetx >= acc_paper + 0.03, (acc_jetx, acc_paper)  # measured: 0.989 against 0.932
    assert jetx.n_leaves <= 30 and jetx.has_linear_leaves
    fi = jetx.fit_info
    assert fi["recipe"] == "jetx" and fi["cv"]["folds"] == 5 and fi["cv"]["moves"] == len(fi["moves"])
    # a linear leaf's formula reproduces its rewards; the JSON round trip is exact
    back = RewardTree.from_json(jetx.to_json())
    assert back == jetx and np.array_equal(back.predict(Xt), jetx.predict(Xt))


def _order_problem(kind: str, seed: int = 0) -> tuple:
    """100 random-walk trajectories, 500 preferences; the hidden per-step reward is additive in four
    features ('additive') or a penalty outside the band |x0 - 5| <= 2 ('band': a threshold, no slope)."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(12, 21, 100)
    traj = np.repeat(np.arange(100), lengths)
    X = np.concatenate([rng.uniform(0, 10, 6) + np.cumsum(rng.normal(0, 1, (T, 6)), axis=0) for T in lengths])
    if kind == "additive":
        r = -X[:, 0] - 0.5 * X[:, 1] - 0.3 * X[:, 2] - 0.2 * X[:, 3]
    else:
        r = -(np.abs(X[:, 0] - 5.0) > 2.0).astype(float)
    ret = np.bincount(traj, weights=r)
    iu, ju = np.triu_indices(100, 1)
    pick = rng.choice(len(iu), 500, replace=False)
    a, b = iu[pick], ju[pick]
    return X, traj, a, b, (ret[a] > ret[b]).astype(float)


@pytest.mark.parametrize("kind, order", [("additive", "linear_first"), ("band", "greedy")])
def test_jetx_recipe_cross_validates_the_growth_order(kind: str, order: str) -> None:
    """Slopes first suit an additive reward, splits first a band; the held-out loss tells them apart
    (measured: additive .014 against .026, band .046 against .100) and the fit is deterministic."""
    X, traj, a, b, p = _order_problem(kind)
    recipe = recipe_for("jetx", max_slopes=4)  # room for the four slopes of the additive reward
    tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe, rng=0)
    cv = tree.fit_info["cv"]
    assert set(cv["by_order"]) == {"linear_first", "greedy"}
    other = "greedy" if order == "linear_first" else "linear_first"
    assert cv["order"] == order and cv["by_order"][order]["heldout_loss_01"] < cv["by_order"][other]["heldout_loss_01"]
    assert cv["moves"] == cv["by_order"][order]["moves"] == len(tree.fit_info["moves"])
    if order == "linear_first":  # slopes until none lowers the loss: here one leaf, linear in x0..x3
        assert tree.n_leaves == 1 and all(m["move"] == "slope" for m in tree.fit_info["moves"])
    else:
        assert tree.fit_info["moves"][0]["move"] == "split" and tree.fit_info["moves"][0]["feature"] == "x0"
    again = fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe, rng=0)
    without_info = [{k: v for k, v in json.loads(t.to_json()).items() if k != "fit_info"} for t in (tree, again)]
    assert without_info[0] == without_info[1] and again.fit_info["cv"] == cv  # fit_info differs in timings


def test_jetx_recipe_settings_and_small_graphs() -> None:
    X, traj, a, b, p, _ = _smooth_problem(3, 12, 8)
    with pytest.raises(JetxError, match=r"folds must be an integer from 2 to the number of preferences \(8\)"):
        fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe_for("jetx", folds=9))
    with pytest.raises(JetxError, match="unknown recipe 'cart'"):
        fit_reward_tree(X, traj, PreferencePairs(a, b, p), "cart")
    with pytest.warns(TreeFitWarning, match=r"too few strict preferences \(8\) to cross-validate"):
        tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p))  # jetx's recipe by default
    assert tree.fit_info["cv"]["fallback"] == "bic"


# -------------------------------------------------------------------------------------------------
# the return sign
# -------------------------------------------------------------------------------------------------


def test_auto_sign_picks_negative_for_an_all_penalty_reward_of_variable_length() -> None:
    """Every step costs 1 + |x0|, and trajectories last 4 to 30 steps: longer is worse. The paper's
    positive shift would make the extra steps look good; --sign auto must find that out on held-out
    preferences."""
    rng = np.random.default_rng(4)
    n = 80
    lengths = rng.integers(4, 31, n)
    traj = np.repeat(np.arange(n), lengths)
    X = rng.normal(0, 1, (len(traj), 3))
    ret = np.bincount(traj, weights=-(1.0 + np.abs(X[:, 0])))
    iu, ju = np.triu_indices(n, 1)
    pick = rng.choice(len(iu), 400, replace=False)
    a, b = iu[pick], ju[pick]
    p = (ret[a] > ret[b]).astype(float)
    tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), PaperRecipe(return_sign="auto"))
    choice = tree.fit_info["sign_choice"]
    assert choice["chosen"] == "negative" and choice["by"] == "held-out"
    assert choice["loss"]["negative"]["heldout"] < choice["loss"]["positive"]["heldout"]
    assert tree.fit_info["return_estimation"]["sign"] == "negative"
    assert "return sign negative: held-out 0-1 loss" in choice["message"]
