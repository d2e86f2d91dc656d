"""Reward-tree induction (jetx.trainer.reward.fit): exactness of the fast searches against brute force,
recovery of a known reward, pruning, determinism, serialisation and numpy/torch agreement."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.reward.tree import RewardTree
from jetx.trainer.reward.criteria.variance import VarianceSplit
from jetx.trainer.reward.criteria.zero_one import ZeroOneLoss, ZeroOneSplit
from jetx.trainer.reward.builder import TreeGrower, node_capacity
from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
from jetx.trainer.reward.recipes import PaperRecipe


def _grower_01(X, step_traj, y, n_traj, pa, pb, sgn, tol, max_leaves, **window) -> TreeGrower:
    crit = ZeroOneSplit(ZeroOneLoss(pa, pb, sgn, tol), n_traj, node_capacity(max_leaves), **window)
    return TreeGrower(X, step_traj, y, n_traj, max_leaves, crit)


def _wrong_now(gr: TreeGrower) -> int:
    return gr.criterion.loss.count(gr.G)

# -------------------------------------------------------------------------------------------------
# brute force: rebuild every candidate tree and recompute its loss from scratch
# -------------------------------------------------------------------------------------------------


def _midpoint(lo: float, hi: float) -> float:
    t = lo + 0.5 * (hi - lo)
    return t if lo < t <= hi else hi


def _wrong(leaf_of_step, y, step_traj, n_traj, pa, pb, sgn, tol) -> int:
    """Wrong strict preferences of the tree whose partition is leaf_of_step, from scratch."""
    lab = leaf_of_step - leaf_of_step.min()  # small non-negative labels
    counts = np.bincount(lab)
    rewards = np.bincount(lab, weights=y) / np.maximum(counts, 1)
    G = np.bincount(step_traj, weights=rewards[lab], minlength=n_traj)
    return int(np.sum(sgn * (G[pa] - G[pb]) <= tol))


def _brute_best_01(X, y, step_traj, n_traj, pa, pb, sgn, tol, leaf_of_step):
    """Every (leaf, feature, midpoint) candidate: the (loss, leaf, feature, threshold) minimum."""
    best = None
    for leaf in np.unique(leaf_of_step):
        rows = np.flatnonzero(leaf_of_step == leaf)
        for f in range(X.shape[1]):
            vals = np.unique(X[rows, f])
            for lo, hi in zip(vals[:-1], vals[1:]):
                t = _midpoint(lo, hi)
                part = leaf_of_step.copy()
                part[rows[X[rows, f] < t]] = -1  # the new left child
                loss = _wrong(part, y, step_traj, n_traj, pa, pb, sgn, tol)
                key = (loss, int(leaf), f, t)
                if best is None or key < best:
                    best = key
    return best


def _brute_best_var(X, y, leaf_of_step, min_diff):
    best = None
    for leaf in np.unique(leaf_of_step):
        rows = np.flatnonzero(leaf_of_step == leaf)
        for f in range(X.shape[1]):
            vals = np.unique(X[rows, f])
            for lo, hi in zip(vals[:-1], vals[1:]):
                t = _midpoint(lo, hi)
                left = rows[X[rows, f] < t]
                right = rows[X[rows, f] >= t]
                d = y[left].mean() - y[right].mean()
                if abs(d) <= min_diff:
                    continue
                gain = len(left) * len(right) / len(rows) * d * d
                # scan order is (leaf, feature, threshold): a later candidate wins only by a clear margin
                if best is None or gain > best[0] * (1 + 1e-10):
                    best = (gain, int(leaf), f, t)
    return best


def _random_problem(rng: np.random.Generator):
    """A small problem with many equal feature values, equal lengths and some exactly tied returns."""
    n_traj = int(rng.integers(3, 10))
    lengths = rng.integers(1, 6, n_traj)
    step_traj = np.repeat(np.arange(n_traj), lengths)
    n = len(step_traj)
    n_feat = int(rng.integers(1, 4))
    levels = int(rng.choice([2, 3, 5, 1000]))
    X = rng.integers(0, levels, (n, n_feat)).astype(float) + (0.0 if levels < 1000 else rng.random((n, n_feat)))
    if rng.random() < 0.3:
        g = rng.integers(-2, 3, n_traj).astype(float) * 5.0  # equal g: exact ties in predicted returns
    else:
        g = rng.normal(size=n_traj) * 20
    y = (g / lengths)[step_traj]
    k = int(rng.integers(1, 25))
    pa = rng.integers(0, n_traj, k)
    pb = (pa + rng.integers(1, n_traj, k)) % n_traj
    sgn = rng.choice([-1.0, 1.0], k)
    tol = 1e-9 * lengths.max() * max(np.abs(y).max(), 1e-300)
    return X, y, step_traj, n_traj, pa, pb, sgn, tol


@pytest.mark.parametrize("seed", range(4))
def test_fast_01_search_equals_brute_force(seed: int) -> None:
    """At every step of growth, the fast search returns the brute-force best (loss and identity)."""
    rng = np.random.default_rng(1000 + seed)
    checked = improving = 0
    for _ in range(40):
        X, y, step_traj, n_traj, pa, pb, sgn, tol = _random_problem(rng)
        window = int(rng.choice([1, 2, 3, 256]))
        leaf_window = int(rng.choice([1, 2, 4]))
        gr = _grower_01(X, step_traj, y, n_traj, pa, pb, sgn, tol, max_leaves=8,
                        window=window, leaf_window=leaf_window)
        mine = np.zeros(len(y), dtype=np.int64)  # the brute force's own partition
        while len(gr.leaves) < 8:
            brute = _brute_best_01(X, y, step_traj, n_traj, pa, pb, sgn, tol, gr.leaf_of_step)
            assert _wrong_now(gr) == _wrong(gr.leaf_of_step, y, step_traj, n_traj, pa, pb, sgn, tol)
            fast_any = gr.criterion.best_split(gr, use_bound=False)
            fast = gr.criterion.best_split(gr, use_bound=True)
            if brute is None:
                assert fast_any is None and fast is None
                break
            checked += 1
            loss, node, f, pos = fast_any
            assert (loss, node, f, gr.threshold_at(node, f, pos)) == brute
            if brute[0] < _wrong_now(gr):
                improving += 1
                assert fast is not None and fast == fast_any
            else:
                assert fast is None
            # split on the best and carry on; the brute force keeps its own partition as a cross-check
            in_leaf = gr.leaf_of_step == node
            gr.split(node, f, gr.threshold_at(node, f, pos))
            mine[in_leaf & (X[:, f] < brute[3])] = mine.max() + 1
            assert len(np.unique(mine)) == len(gr.leaves)
            # both partitions group the same timesteps
            assert len(np.unique(np.stack([mine, gr.leaf_of_step]), axis=1).T) == len(gr.leaves)
    assert checked > 80 and improving > 30


@pytest.mark.parametrize("seed", range(3))
def test_fast_var_search_equals_brute_force(seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    for _ in range(30):
        X, y, step_traj, n_traj, pa, pb, sgn, tol = _random_problem(rng)
        min_diff = 1e-9 * np.abs(y).max()
        gr = TreeGrower(X, step_traj, y, n_traj, 6, VarianceSplit(min_diff, node_capacity(6)))
        while len(gr.leaves) < 6:
            brute = _brute_best_var(X, y, gr.leaf_of_step, min_diff)
            fast = gr.best_split()
            if brute is None:
                assert fast is None
                break
            gain, node, f, pos = fast
            assert (node, f, gr.threshold_at(node, f, pos)) == brute[1:]
            assert gain == pytest.approx(brute[0], rel=1e-9)
            gr.split(node, f, gr.threshold_at(node, f, pos))


def test_fast_search_matches_brute_force_at_moderate_scale() -> None:
    """A larger problem (continuous features, soft labels, ties) where the sweep pruning matters."""
    rng = np.random.default_rng(7)
    n_traj, n_feat = 30, 3
    lengths = rng.integers(4, 9, n_traj)
    step_traj = np.repeat(np.arange(n_traj), lengths)
    X = rng.normal(size=(len(step_traj), n_feat)).round(2)
    g = -np.bincount(step_traj, weights=(X[:, 0] < 0.3) * 10 + np.abs(X[:, 1]))
    y = (g / lengths)[step_traj]
    pa = rng.integers(0, n_traj, 150)
    pb = (pa + rng.integers(1, n_traj, 150)) % n_traj
    sgn = np.where(g[pa] > g[pb], 1.0, -1.0) * np.where(rng.random(150) < 0.1, -1.0, 1.0)
    tol = 1e-9 * lengths.max() * np.abs(y).max()
    gr = _grower_01(X, step_traj, y, n_traj, pa, pb, sgn, tol, max_leaves=6, window=16, leaf_window=2)
    while len(gr.leaves) < 6:
        brute = _brute_best_01(X, y, step_traj, n_traj, pa, pb, sgn, tol, gr.leaf_of_step)
        loss, node, f, pos = gr.criterion.best_split(gr, use_bound=False)
        assert (loss, node, f, gr.threshold_at(node, f, pos)) == brute
        gr.split(node, f, gr.threshold_at(node, f, pos))


# -------------------------------------------------------------------------------------------------
# the whole fit
# -------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_problem():
    from jetx.trainer.reward.synth import synthetic_problem

    return synthetic_problem(n_traj=200, n_prefs=1000, n_feat=30, seed=0)


@pytest.fixture(scope="module")
def paper_tree(paper_problem):
    pr = paper_problem
    return fit_reward_tree(pr.X, pr.traj, pr, PaperRecipe(return_sign="negative"), feature_names=pr.feature_names)


def test_known_threshold_reward_is_recovered(paper_problem, paper_tree) -> None:
    """-100 [alt < 50] - |dist - 20|: the first split is alt near 50, dist comes next, the fit is good."""
    growth = paper_tree.fit_info["growth"]
    assert growth[0]["feature"] == "alt" and abs(growth[0]["threshold"] - 50) < 2
    assert "dist" in [s["feature"] for s in growth[1:4]]
    assert paper_tree.fit_info["loss_01"] < 0.08
    # the root rule survives pruning, and the alt < 50 side is the low-reward one
    assert paper_tree.feature_names[paper_tree.feature[0]] == "alt"
    pr = paper_problem
    low = pr.X[:, 0] < paper_tree.threshold[0]
    assert paper_tree.predict(pr.X[low]).mean() < paper_tree.predict(pr.X[~low]).mean()


@pytest.mark.parametrize("split", ["0-1", "var"])
def test_pruning_sequence_is_nested_and_ends_at_the_root(paper_problem, split) -> None:
    pr = paper_problem
    tree = paper_tree_for(pr, split)
    fi = tree.fit_info
    grown = fi["grown_tree"]
    left, right = np.array(grown["left"]), np.array(grown["right"])
    is_leaf = np.array(grown["feature"]) < 0
    seq = fi["pruning"]
    assert seq[0]["merged"] is None and seq[0]["n_leaves"] == is_leaf.sum() == fi["n_leaves_grown"]
    for prev, step in zip(seq, seq[1:]):
        node = step["merged"]
        # each step removes one rule whose children are both leaves of the previous subtree
        assert not is_leaf[node] and is_leaf[left[node]] and is_leaf[right[node]]
        is_leaf[node] = True
        assert step["n_leaves"] == prev["n_leaves"] - 1
        assert step["objective"] == pytest.approx(step["loss"] + fi["alpha"] * step["n_leaves"])
    assert seq[-1]["n_leaves"] == 1 and is_leaf[0]
    # the kept tree is the sequence's minimiser (ties to the smaller tree), and its loss is the recorded one
    objectives = [s["objective"] for s in seq]
    kept = max(i for i, o in enumerate(objectives) if o == min(objectives))
    assert tree.n_leaves == seq[kept]["n_leaves"] == fi["pruned_to"]
    assert fi["loss_01"] == pytest.approx(seq[kept]["loss_01"])
    # growth history: the loss after each 0-1 split strictly decreases
    if split == "0-1":
        losses = [fi["loss_01_root"]] + [s["loss_01"] for s in fi["growth"]]
        assert all(b < a for a, b in zip(losses, losses[1:]))


_TREES: dict = {}


def paper_tree_for(pr, split):
    if split not in _TREES:
        _TREES[split] = fit_reward_tree(pr.X, pr.traj, pr, PaperRecipe(split=split, return_sign="negative"),
                                        feature_names=pr.feature_names)
    return _TREES[split]


def test_leaf_rewards_are_time_weighted_credit_assignment(paper_problem, paper_tree) -> None:
    """eq. reward_prediction: r_l = sum_i g_i / T_i * (steps of i in l) / (steps in l)."""
    tree = paper_tree
    est = tree.fit_info["return_estimation"]
    g = dict(zip(est["traj"], est["g"]))
    lengths = dict(zip(*np.unique(paper_problem.traj, return_counts=True)))
    for leaf in tree.leaves():
        prov = tree.provenance[leaf]
        r = sum(g[int(i)] / lengths[int(i)] * n for i, n in zip(prov.traj, prov.n_steps)) / prov.total_steps
        assert tree.leaf_reward(leaf) == pytest.approx(r, rel=1e-12)
        assert np.allclose(prov.g, [g[int(i)] for i in prov.traj])
    # post-normalisation: common sign, std = mean trajectory length
    gv = np.array(est["g"])
    assert gv.max() == 0.0 and np.std(gv) == pytest.approx(np.mean(list(lengths.values())))


def test_same_inputs_give_the_same_tree(paper_problem, paper_tree) -> None:
    pr = paper_problem
    again = fit_reward_tree(pr.X, pr.traj, pr, PaperRecipe(return_sign="negative"), feature_names=pr.feature_names)
    strip = lambda t: {k: v for k, v in json.loads(t.to_json())["fit_info"].items() if k != "timings"}
    assert np.array_equal(again.threshold, paper_tree.threshold, equal_nan=True)
    assert np.array_equal(again.value, paper_tree.value) and np.array_equal(again.feature, paper_tree.feature)
    assert strip(again) == strip(paper_tree)


def test_json_round_trip_is_exact(paper_problem, paper_tree) -> None:
    text = paper_tree.to_json()
    back = RewardTree.from_json(text)
    assert back.to_json() == text
    assert np.array_equal(back.value, paper_tree.value)
    assert np.array_equal(back.threshold, paper_tree.threshold, equal_nan=True)
    X = paper_problem.X
    assert np.array_equal(back.predict(X), paper_tree.predict(X))
    assert back.provenance.keys() == paper_tree.provenance.keys()


def test_numpy_and_torch_predict_agree(paper_problem, paper_tree) -> None:
    torch = pytest.importorskip("torch")
    X = paper_problem.X
    rng = np.random.default_rng(0)
    Xb = np.concatenate([X, X[rng.integers(0, len(X), 500)] + rng.normal(0, 5, (500, X.shape[1]))])
    out = paper_tree.predict(torch.as_tensor(Xb, dtype=torch.float64))
    assert isinstance(out, torch.Tensor)
    assert np.array_equal(out.numpy(), paper_tree.predict(Xb))
    assert np.array_equal(paper_tree.apply(torch.as_tensor(Xb)).numpy(), paper_tree.apply(Xb))


def test_fit_details(paper_problem) -> None:
    """Unused trajectories are left out and reported; ties only inform g."""
    pr = paper_problem
    keep = ~np.isin(pr.a, [3, 7]) & ~np.isin(pr.b, [3, 7])
    p = pr.p[keep].copy()
    p[:20] = 0.5
    tree = fit_reward_tree(pr.X, pr.traj, PreferencePairs(pr.a[keep], pr.b[keep], p),
                           PaperRecipe(split="var", max_leaves=20), feature_names=pr.feature_names)
    fi = tree.fit_info
    assert fi["unused_traj"] == [3, 7] and fi["n_used"] == 198
    assert fi["n_ties"] == 20 and fi["n_strict"] == keep.sum() - 20
    assert all(3 not in prov.traj and 7 not in prov.traj for prov in tree.provenance.values())
    assert fi["n_leaves_grown"] == 20
    assert min(fi["return_estimation"]["g"]) == 0.0  # default sign: positive


def test_disconnected_graph_fits_with_a_warning() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 2))
    traj = np.repeat(np.arange(8), 5)
    a, b, p = np.array([0, 1, 2, 4, 5, 6]), np.array([1, 2, 3, 5, 6, 7]), np.array([1.0, 1, 1, 0, 0, 0])
    with pytest.warns(TreeFitWarning, match="2 disconnected parts"):
        tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), PaperRecipe())
    assert tree.fit_info["n_components"] == 2
    assert any("disconnected" in w for w in tree.fit_info["warnings"])


def test_return_estimation_cap_warns() -> None:
    X = np.arange(12.0).reshape(6, 2)
    traj = np.repeat(np.arange(3), 2)
    with pytest.warns(TreeFitWarning, match="cap"):
        tree = fit_reward_tree(X, traj, PreferencePairs([0, 1], [1, 2], [1.0, 1.0]), PaperRecipe(max_iter=3))
    assert tree.fit_info["return_estimation"]["converged"] is False


@pytest.mark.parametrize("a, b, p, bad_x, match", [
    ([0, 1], [1, 9], [1.0, 0.0], False, "b = 9 is not a known trajectory"),
    ([0, 1], [0, 2], [1.0, 0.0], False, "compares trajectory 0 with itself"),
    ([0, 1], [1, 2], [1.5, 0.0], False, "p = 1.5 is outside"),
    ([0, 1], [1, 2], [np.nan, 0.0], False, "p = nan is outside"),
    ([], [], [], False, "no preferences"),
    ([0, 1], [1, 2], [1.0, 0.0], True, "row 3, column 1: value inf is not finite"),
])
def test_bad_arrays_raise_jetx_errors(a, b, p, bad_x, match) -> None:
    X = np.arange(12.0).reshape(6, 2)
    if bad_x:
        X[3, 1] = np.inf
    traj = np.repeat(np.arange(3), 2)
    with pytest.raises(JetxError, match=match):
        fit_reward_tree(X, traj, PreferencePairs(np.array(a, dtype=int), np.array(b, dtype=int), p), PaperRecipe())


def test_kernels_compile_where_no_cache_folder_is_writable() -> None:
    """numba refuses ``cache=True`` without a writable cache folder (a read-only install and home);
    `cached_njit` then compiles per process. No cache locator at all stands in for that machine."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_LOCATOR_CLASSES": "ZipCacheLocator"}
    code = ("from numba import njit\nfrom jetx.trainer.reward.jit import cached_njit\n"
            "f = cached_njit()(lambda x: x + 1)\nprint(f(1))\n"
            "try:\n    njit(cache=True)(lambda x: x)\nexcept RuntimeError:\n    print('refused')\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "refused"]
