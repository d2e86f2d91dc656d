"""The text export of a tree: each slope of a linear leaf in its feature's unit, with its clip range."""

from __future__ import annotations

import numpy as np

from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES, FEATURE_UNITS, feature_units
from jetx.trainer.reward.export import export_text, slope_lines
from jetx.trainer.reward.tree import LinearLeaves, RewardTree


def jetx_feature_tree() -> RewardTree:
    """alt < 20 ? leaf 1 (constant -5) : leaf 2, linear in dist (u) and abs_roll (rad):
    1 - 0.25 (clip(dist, 2, 40) - 10) + 3 (clip(abs_roll, 0, 0.5) - 0.2)."""
    lin = LinearLeaves.constant(3, 2)
    lin.feature[2] = [FEATURE_INDEX["dist"], FEATURE_INDEX["abs_roll"]]
    lin.slope[2], lin.centre[2] = [-0.25, 3.0], [10.0, 0.2]
    lin.low[2], lin.high[2] = [2.0, 0.0], [40.0, 0.5]
    return RewardTree(list(FEATURE_NAMES), feature=[FEATURE_INDEX["alt"], -1, -1], threshold=[20.0, np.nan, np.nan],
                      left=[1, -1, -1], right=[2, -1, -1], value=[0.0, -5.0, 1.0], linear=lin)


def test_feature_units_are_known_only_for_jetx_features() -> None:
    assert feature_units(FEATURE_NAMES) == FEATURE_UNITS
    assert FEATURE_UNITS["dist"] == "u" and FEATURE_UNITS["abs_roll"] == "rad"
    assert feature_units(["dist", "alt"]) == {}  # other columns: their units are unknown


def test_export_prints_each_slope_in_its_unit_with_its_clip_range() -> None:
    tree = jetx_feature_tree()
    assert export_text(tree).splitlines() == [
        "alt < 20",
        "|   leaf 1: reward -5.000",
        "alt >= 20",
        "|   leaf 2: reward = 2.9 - 0.25 x dist + 3 x abs_roll",  # 1 + 0.25 x 10 - 3 x 0.2
        "|       dist: -0.25 per u, clipped to 2..40 u",
        "|       abs_roll: +3 per rad, clipped to 0..0.5 rad",
    ]
    assert slope_lines(tree, 1) == []


def test_export_of_other_columns_says_per_unit_without_inventing_one() -> None:
    tree = jetx_feature_tree()
    names = [f"c{i}" for i in range(len(FEATURE_NAMES))]
    names[FEATURE_INDEX["dist"]], names[FEATURE_INDEX["abs_roll"]] = "range", "bank"
    other = RewardTree(names, tree.feature, tree.threshold, tree.left, tree.right, tree.value, linear=tree.linear)
    assert slope_lines(other, 2) == ["range: -0.25 per unit, clipped to 2..40", "bank: +3 per unit, clipped to 0..0.5"]
