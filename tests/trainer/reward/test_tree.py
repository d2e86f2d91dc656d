"""The RewardTree data class: lookup, rules, JSON, validation (no fitting involved)."""

import json

import numpy as np
import pytest
import torch

from jetx.errors import JetxError
from jetx.trainer.reward.tree import LeafProvenance, LinearLeaves, RewardTree
from jetx.trainer.reward.export import export_text

NAMES = ["dist", "alt"]


def small_tree() -> RewardTree:
    # node 0: alt < 50 ? node 1 (leaf 1) : node 2;  node 2: dist < 43.3 ? node 3 (leaf 2) : node 4 (leaf 3)
    return RewardTree(
        NAMES,
        feature=[1, -1, 0, -1, -1],
        threshold=[50.0, np.nan, 43.3, np.nan, np.nan],
        left=[1, -1, 3, -1, -1],
        right=[2, -1, 4, -1, -1],
        value=[0.0, -9.4, 1.0, 2.0, 0.5],
        provenance={1: LeafProvenance(np.array([3, 4]), np.array([2, 5]), np.array([-1.0, -2.0]))},
        fit_info={"g": {"3": -1.0, "4": -2.0}, "loss_01": 0.125},
    )


def test_leaf_numbering_is_depth_first_left_first():
    tree = small_tree()
    assert tree.leaf_id.tolist() == [0, 1, 0, 2, 3]
    assert tree.n_leaves == 3 and tree.depth == 2


def test_apply_and_predict_follow_the_rules():
    tree = small_tree()
    X = np.array([[10.0, 10.0], [10.0, 60.0], [50.0, 60.0], [43.3, 50.0]])
    assert tree.apply(X).tolist() == [1, 2, 3, 3]  # x < t goes left, so the thresholds go right
    assert tree.predict(X).tolist() == [-9.4, 2.0, 0.5, 0.5]


def test_numpy_and_torch_lookup_agree_on_batched_shapes():
    tree = small_tree()
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 100, size=(4, 7, 2))
    for dtype in (torch.float32, torch.float64):
        Xt = torch.tensor(X, dtype=dtype)
        assert torch.equal(tree.apply(Xt), torch.tensor(tree.apply(X)))
        np.testing.assert_allclose(tree.predict(Xt).numpy(), tree.predict(X), rtol=1e-6)
    assert tree.predict(X).shape == (4, 7)


def test_returns_sum_rewards_per_trajectory():
    tree = small_tree()
    X = np.array([[10.0, 10.0], [10.0, 60.0], [50.0, 60.0]])
    ids, rets = tree.returns(X, np.array([5, 5, 2]))
    assert ids.tolist() == [2, 5]
    np.testing.assert_allclose(rets, [0.5, -7.4])


def test_rules_bounds_and_used_features():
    tree = small_tree()
    assert [str(c) for c in tree.rule(3)] == ["alt >= 50", "dist >= 43.3"]
    assert tree.bounds(2) == {"alt": (50.0, np.inf), "dist": (-np.inf, 43.3)}
    assert tree.used_features() == ["alt", "dist"]
    with pytest.raises(JetxError, match="valid leaves are 1..3"):
        tree.rule(4)


def test_json_round_trip_is_exact_and_versioned():
    tree = small_tree()
    text = tree.to_json()
    again = RewardTree.from_json(text)
    assert again == tree
    assert again.to_json() == text
    data = json.loads(text)
    assert data["schema"] == "jetx.reward_tree" and data["version"] == 2
    assert "linear" not in data  # constant leaves only
    assert data["provenance"]["1"]["n_steps"] == [2, 5]
    data["version"] = 1  # written before linear leaves existed: still loads
    assert RewardTree.from_dict(data) == tree
    data["version"] = 99
    with pytest.raises(JetxError, match="newer"):
        RewardTree.from_dict(data)


@pytest.mark.parametrize(
    "text, message",
    [("not json", "not valid JSON"), ('{"a": 1}', "not a jetx reward tree")],
)
def test_bad_json_gives_one_line_errors(text, message):
    with pytest.raises(JetxError, match=message):
        RewardTree.from_json(text, source="t.json")


def test_malformed_structure_is_rejected():
    with pytest.raises(JetxError, match="exactly one parent|distinct"):
        RewardTree(NAMES, [0, -1, -1], [1.0, np.nan, np.nan], [1, -1, -1], [1, -1, -1], [0, 1, 2])


def linear_tree() -> RewardTree:
    """small_tree with leaf 3 linear in dist: reward 0.5 - 0.1 (clip(dist, 43.3, 80) - 60), and leaf 2
    linear in alt and dist: 2 + 0.5 (clip(alt, 50, 70) - 60) + 0.2 (clip(dist, 0, 43.3) - 20)."""
    t = small_tree()
    lin = LinearLeaves.constant(t.n_nodes, 2)
    lin.feature[4, 0], lin.slope[4, 0], lin.centre[4, 0], lin.low[4, 0], lin.high[4, 0] = 0, -0.1, 60.0, 43.3, 80.0
    lin.feature[3], lin.slope[3], lin.centre[3] = [1, 0], [0.5, 0.2], [60.0, 20.0]
    lin.low[3], lin.high[3] = [50.0, 0.0], [70.0, 43.3]
    return RewardTree(t.feature_names, t.feature, t.threshold, t.left, t.right, t.value,
                      provenance=t.provenance, fit_info=t.fit_info, linear=lin)


def test_linear_leaves_predict_clip_and_round_trip():
    tree = linear_tree()
    X = np.array([[10.0, 10.0], [60.0, 60.0], [70.0, 60.0], [200.0, 60.0], [43.3, 55.0], [10.0, 90.0]])
    # leaf 1 constant; leaf 3 is 0.5 - 0.1 (dist - 60), dist clipped to [43.3, 80]; leaf 2 two terms
    np.testing.assert_allclose(tree.predict(X), [-9.4, 0.5, -0.5, -1.5, 0.5 + 0.1 * 16.7, 2 + 5 - 2])
    for dtype in (torch.float32, torch.float64):
        np.testing.assert_allclose(tree.predict(torch.tensor(X, dtype=dtype)).numpy(), tree.predict(X), rtol=1e-6)
    assert tree.is_linear(3) and tree.is_linear(2) and not tree.is_linear(1)
    assert tree.leaf_formula(3) == "6.5 - 0.1 x dist" and tree.leaf_formula(1) == "-9.400"
    assert tree.leaf_formula(2) == "-32 + 0.5 x alt + 0.2 x dist"
    assert tree.leaf_clips(3) == [("dist", 43.3, 80.0)] and tree.leaf_clips(1) == []
    assert tree.leaf_reward_range(3) == pytest.approx((-1.5, 2.17))
    assert "|   |   leaf 3: reward = 6.5 - 0.1 x dist\n|   |       dist: -0.1 per unit, clipped to 43.3..80" in export_text(tree)
    text = tree.to_json()
    assert json.loads(text)["linear"]["feature"] == [[-1, -1], [-1, -1], [-1, -1], [1, 0], [0, -1]]
    again = RewardTree.from_json(text)
    assert again == tree and np.array_equal(again.predict(X), tree.predict(X))


def test_bad_linear_leaves_are_rejected():
    t = small_tree()
    lin = LinearLeaves.constant(t.n_nodes)
    lin.feature[0, 0], lin.slope[0, 0] = 1, 1.0  # an internal node
    with pytest.raises(JetxError, match="only leaves may be linear"):
        RewardTree(t.feature_names, t.feature, t.threshold, t.left, t.right, t.value, linear=lin)


def test_export_text_gives_each_slope_its_feature_unit_and_clip_range():
    from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES

    lin = LinearLeaves.constant(1, 2)
    lin.feature[0] = [FEATURE_INDEX["dist"], FEATURE_INDEX["abs_roll"]]
    lin.slope[0], lin.centre[0] = [-0.02, -0.5], [50.0, 0.5]
    lin.low[0], lin.high[0] = [4.0, 0.0], [290.0, 3.14]
    tree = RewardTree(FEATURE_NAMES, np.array([-1]), np.array([np.nan]), np.array([-1]), np.array([-1]),
                      np.array([1.0]), linear=lin)
    assert export_text(tree).splitlines() == ["leaf 1: reward = 2.25 - 0.02 x dist - 0.5 x abs_roll",
                                              "    dist: -0.02 per u, clipped to 4..290 u",
                                              "    abs_roll: -0.5 per rad, clipped to 0..3.14 rad"]


def test_export_text_prints_indented_rules_with_counts():
    text = export_text(small_tree())
    assert text.splitlines() == [
        "alt < 50",
        "|   leaf 1: reward -9.400  (7 steps, 2 trajectories)",
        "alt >= 50",
        "|   dist < 43.3",
        "|   |   leaf 2: reward +2.000",
        "|   dist >= 43.3",
        "|   |   leaf 3: reward +0.500",
    ]


def _random_tree(n_leaves: int, n_features: int, rng: np.random.Generator) -> RewardTree:
    feature, threshold, left, right, value = [-1], [np.nan], [-1], [-1], [float(rng.normal())]
    leaves = [0]
    while len(leaves) < n_leaves:
        node = leaves.pop(int(rng.integers(len(leaves))))
        feature[node], threshold[node] = int(rng.integers(n_features)), float(rng.normal())
        for side in (left, right):
            side[node] = len(feature)
            leaves.append(len(feature))
            feature.append(-1), threshold.append(np.nan), left.append(-1), right.append(-1)
            value.append(float(rng.normal()))
    return RewardTree([f"f{i}" for i in range(n_features)], feature, threshold, left, right, value)


@pytest.mark.parametrize("n_leaves", [1, 2, 7, 40])
def test_torch_predict_without_a_level_loop_equals_the_walk(n_leaves, monkeypatch):
    # the planner's lookup (all splits at once, leaf by path counts) against the level-by-level walk,
    # with NaN and +-inf features and values exactly on thresholds
    rng = np.random.default_rng(n_leaves)
    tree = _random_tree(n_leaves, 6, rng)
    X = rng.normal(size=(5, 40, 6))
    X[0, :6] = np.nan
    X[1, :3, 2] = np.inf
    X[1, 3:6, 4] = -np.inf
    internal = np.flatnonzero(tree.feature >= 0)
    for k, node in enumerate(internal[:10]):
        X[2, k, tree.feature[node]] = tree.threshold[node]  # ties go right
    for dtype in (torch.float64, torch.float32):
        Xt = torch.as_tensor(X, dtype=dtype)
        got = tree.predict(Xt)
        walk = tree.torch_lookup.arrays(Xt.device, Xt.dtype)[5][tree.torch_lookup.nodes(Xt)]
        assert got.shape == (5, 40) and got.dtype == dtype
        assert torch.equal(got, walk)
    np.testing.assert_array_equal(tree.predict(torch.as_tensor(X)).numpy(), tree.predict(X))
    # big batches walk the tree instead (memory): same rewards
    matrix = tree.predict(torch.as_tensor(X))
    from jetx.trainer.reward import tree_torch

    monkeypatch.setattr(tree_torch, "MATRIX_LOOKUP_MAX", 0)
    assert torch.equal(tree.predict(torch.as_tensor(X)), matrix)
    with pytest.raises(JetxError):
        tree.predict(torch.zeros(3, 5))
