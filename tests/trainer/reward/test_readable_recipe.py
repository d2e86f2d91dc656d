"""jetx's readable recipe: at most 2 slopes per leaf and 15 terms (splits + slopes) on any data, sizes
cross-validated within that budget, slope swaps that only ever lower the loss, and accuracy on unseen
trajectories of a problem with a threshold and a slope."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.reward.criteria.bradley_terry import BradleyTerryGrowth
from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
from jetx.trainer.reward.fit_data import FitData
from jetx.trainer.reward.jetx_fit import _bt_path
from jetx.trainer.reward.recipes import JetxRecipe, recipe_for
from jetx.trainer.reward.tree import RewardTree


def _random_problem(seed: int) -> tuple:
    """Random-walk trajectories whose hidden reward uses every feature (so growth always wants more),
    labelled with 20% flipped answers and some ties."""
    rng = np.random.default_rng(seed)
    n_traj, n_feat = int(rng.integers(40, 120)), int(rng.integers(3, 12))
    lengths = rng.integers(5, 30, n_traj)
    traj = np.repeat(np.arange(n_traj), lengths)
    X = np.concatenate([rng.normal(0, 3, n_feat) + np.cumsum(rng.normal(0, 1, (T, n_feat)), axis=0)
                        for T in lengths])
    w = rng.normal(0, 1, n_feat)
    r = X @ w - 5.0 * (X[:, 0] > 0) + np.abs(X[:, -1])
    ret = np.bincount(traj, weights=r)
    iu, ju = np.triu_indices(n_traj, 1)
    pick = rng.choice(len(iu), min(len(iu), int(rng.integers(100, 800))), replace=False)
    a, b = iu[pick], ju[pick]
    p = (ret[a] > ret[b]).astype(float)
    flip = rng.random(len(p)) < 0.2
    p[flip] = 1.0 - p[flip]
    p[rng.random(len(p)) < 0.05] = 0.5
    return X, traj, a, b, p


def _slopes_per_leaf(tree: RewardTree) -> list[int]:
    return [int(np.sum(tree.linear.feature[tree.leaf_node(leaf)] >= 0)) for leaf in tree.leaves()]


@pytest.mark.parametrize("seed", range(8))
def test_default_recipe_keeps_the_budget_on_random_data(seed: int) -> None:
    X, traj, a, b, p = _random_problem(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), rng=seed)
    assert tree.fit_info["recipe"] == "jetx"
    assert max(_slopes_per_leaf(tree)) <= 2
    assert tree.n_terms <= 15 and tree.fit_info["n_terms"] == tree.n_terms
    assert tree.n_terms == tree.n_leaves - 1 + sum(_slopes_per_leaf(tree))
    path_terms = [m["terms"] for m in tree.fit_info["moves"]]
    assert path_terms == sorted(path_terms) and all(t <= 15 for t in path_terms)
    assert tree.n_terms <= (path_terms[-1] if path_terms else 0)  # zero slopes are dropped, never added


@pytest.mark.parametrize("budget", [0, 1, 4, 9])
def test_growth_affords_only_moves_within_the_budget(budget: int) -> None:
    """The whole path, as far as it can grow, never exceeds the budget: so no size cross-validation picks
    can either; a split of a leaf with slopes costs them again (both children keep them)."""
    X, traj, a, b, p = _random_problem(100 + budget)
    recipe = JetxRecipe(max_terms=budget, min_steps=5)
    data = FitData(X, traj, a, b, p)
    grower, crit, moves = _bt_path(data, recipe, data.ia, data.ib, data.p, 2 * recipe.max_leaves - 1,
                                   "greedy")
    assert len(moves) <= budget
    splits = int(np.sum(grower.feature[: grower.n_nodes] >= 0))
    slopes = sum(crit.n_slopes(n) for n in grower.leaves)
    assert splits + slopes == (moves[-1]["terms"] if moves else 0) <= budget
    assert all(crit.n_slopes(n) <= 2 for n in grower.leaves)


@pytest.mark.parametrize("seed", range(3))
def test_cross_validation_chooses_within_the_budget(seed: int) -> None:
    X, traj, a, b, p = _random_problem(200 + seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe_for("jetx", max_terms=6), rng=seed)
    cv = tree.fit_info["cv"]
    if "fallback" not in cv:
        assert len(cv["mean_heldout_loss_01"]) == 6 + 1  # one held-out loss per affordable size
        assert cv["heldout_loss_01"] == min(cv["mean_heldout_loss_01"])
    assert cv["moves"] == len(tree.fit_info["moves"]) <= 6 and tree.n_terms <= 6
    assert tree.fit_info["settings"]["max_terms"] == 6 and tree.fit_info["settings"]["max_slopes"] == 2


def test_slope_swaps_never_raise_the_loss_nor_change_the_terms() -> None:
    X, traj, a, b, p = _random_problem(7)
    recipe = JetxRecipe(slope_swaps=False, min_steps=5, max_terms=None)
    data = FitData(X, traj, a, b, p)
    grower, crit, _ = _bt_path(data, recipe, data.ia, data.ib, data.p, 8, "linear_first")
    before, slopes = crit.loss(), {n: crit.n_slopes(n) for n in grower.leaves}
    features = {n: sorted(crit.f[n][crit.f[n] >= 0].tolist()) for n in grower.leaves}
    swaps = crit.swap_slopes(grower)
    assert crit.loss() <= before + 1e-12
    assert {n: crit.n_slopes(n) for n in grower.leaves} == slopes
    changed = sum(sorted(crit.f[n][crit.f[n] >= 0].tolist()) != features[n] for n in grower.leaves)
    assert (swaps > 0) == (changed > 0) and (swaps == 0 or crit.loss() < before)
    assert isinstance(crit, BradleyTerryGrowth)


def _problem(seed: int, n_traj: int, n_prefs: int) -> tuple:
    """Random-walk trajectories; the hidden per-step reward has an optimum and a slope,
    -|x0 - 5| - 0.5 x1 (like Chase's distance term plus another cost), six distractors besides."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(12, 21, n_traj)
    traj = np.repeat(np.arange(n_traj), lengths)
    X = np.concatenate([rng.uniform(0, 10, 8) + np.cumsum(rng.normal(0, 1, (T, 8)), axis=0) for T in lengths])
    ret = np.bincount(traj, weights=-np.abs(X[:, 0] - 5.0) - 0.5 * X[:, 1])
    iu, ju = np.triu_indices(n_traj, 1)
    pick = rng.choice(len(iu), n_prefs, replace=False)
    return X, traj, iu[pick], ju[pick], ret


def test_readable_recipe_orders_unseen_trajectories_of_an_optimum_and_a_slope() -> None:
    """200 trajectories and 1000 answers to fit, 100 unseen ones to score (measured: 0.968, 5 leaves,
    14 terms, every split on x0; the recipe before the limits, up to 5 slopes and no budget: 0.947 in
    17 terms)."""
    X, traj, a, b, ret = _problem(0, 200, 1000)
    Xt, tt, _, _, ret_t = _problem(1, 100, 10)
    p = (ret[a] > ret[b]).astype(float)
    tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), rng=0)
    i, j = np.triu_indices(len(ret_t), 1)
    pred = tree.returns(Xt, tt)[1]
    acc = float(np.mean(np.sign(ret_t[i] - ret_t[j]) * (pred[i] - pred[j]) > 0))
    assert acc >= 0.95, acc
    assert tree.n_terms <= 15 and max(_slopes_per_leaf(tree)) <= 2
    assert "x0" in {tree.feature_names[f] for f in tree.feature[tree.feature >= 0]}  # the optimum is a split


def test_budget_settings_are_checked() -> None:
    with pytest.raises(JetxError, match="max_terms must be an integer >= 0 or None"):
        JetxRecipe(max_terms=-1)
    with pytest.raises(JetxError, match="slope_swaps must be true or false"):
        JetxRecipe(slope_swaps=1)
    assert JetxRecipe().max_slopes == 2 and JetxRecipe().max_terms == 15
