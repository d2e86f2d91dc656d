"""The 3D viewer's colouring by each step's predicted reward: a linear leaf's slope shows along a path,
constant leaves keep their colours."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jetx.trainer.flight.features import FEATURE_INDEX
from jetx.trainer.reward.tree import LinearLeaves, RewardTree
from jetx.viz.colors import leaf_colors, return_colors
from jetx.viz.scene.paths import PathCache, color_modes, default_color_mode, return_ranges, segment_colors
from jetx.viz.scene.run_view import RunView, load_run_view
from jetx.viz.scene.sample_run import make_sample_run
from jetx.viz.scene.viewer import Viewer


@pytest.fixture(scope="module")
def constant_view(tmp_path_factory: pytest.TempPathFactory) -> RunView:
    return load_run_view(make_sample_run(tmp_path_factory.mktemp("colours") / "chase", task="chase",
                                         n_trajectories=10, seed=5))


def busiest_leaf(view: RunView) -> int:
    leaves = np.concatenate([t.leaves for t in view.trajectories])
    return int(np.bincount(leaves).argmax())


def with_linear_leaf(view: RunView, leaf: int) -> RunView:
    """`view` under its tree with leaf `leaf` made linear in dist over the leaf's dist range (reward up by
    1 per u of dist), predictions recomputed."""
    tree = view.tree
    assert tree is not None
    node = tree.leaf_node(leaf)
    d = FEATURE_INDEX["dist"]
    dist = np.concatenate([t.features[t.leaves == leaf, d] for t in view.trajectories])
    lin = LinearLeaves.constant(tree.n_nodes, 1)
    lin.feature[node, 0], lin.slope[node, 0], lin.centre[node, 0] = d, 1.0, float(dist.mean())
    lin.low[node, 0], lin.high[node, 0] = float(dist.min()), float(dist.max())
    linear = RewardTree(tree.feature_names, tree.feature, tree.threshold, tree.left, tree.right, tree.value,
                        linear=lin)
    trajs = [replace(t, leaves=linear.apply(t.features), predicted=linear.predict(t.features))
             for t in view.trajectories]
    return RunView(view.run_dir, view.task, view.config, trajs, linear, view.update, view.leaf_source)


def test_steps_of_one_linear_leaf_take_the_colours_of_their_rewards(constant_view: RunView) -> None:
    leaf = busiest_leaf(constant_view)
    view = with_linear_leaf(constant_view, leaf)
    assert default_color_mode(view) == "step reward" and {"leaf", "step reward"} <= set(color_modes(view))
    scale, ranges = view.step_reward_scale, return_ranges(view)
    traj = max(view.trajectories, key=lambda t: int(np.sum(t.leaves == leaf)))
    steps = np.flatnonzero(traj.leaves == leaf)
    colours = segment_colors(traj, steps, "step reward", ranges, scale).astype(int)
    expected = return_colors(np.array([scale.position(r) for r in traj.predicted[steps]]), 0.0, 1.0)
    assert np.array_equal(colours, expected)  # where each reward sits on the tree's scale
    assert len(np.unique(colours, axis=0)) > len(steps) // 3  # the slope shows: many colours in one leaf
    # the step with the larger reward is the bluer one
    lo, hi = steps[np.argmin(traj.predicted[steps])], steps[np.argmax(traj.predicted[steps])]
    c_lo, c_hi = segment_colors(traj, np.array([lo, hi]), "step reward", ranges, scale).astype(int)
    assert c_hi[2] - c_hi[0] > c_lo[2] - c_lo[0]
    # by leaf, the same steps all keep the leaf's one colour
    assert len(np.unique(segment_colors(traj, steps, "leaf", ranges), axis=0)) == 1
    # overview paths: split finely enough that every segment has the colour of its own step
    cache = PathCache()
    seg, seg_step = cache.ej(traj, "step reward", scale)
    batch = cache.batch([traj], "step reward", ranges, scale=scale)
    assert np.array_equal(batch.ej_colors, segment_colors(traj, seg_step, "step reward", ranges, scale))
    assert len(np.unique(batch.ej_colors[np.isin(seg_step, steps)], axis=0)) > 1


def test_constant_leaves_default_to_leaf_colours_and_one_colour_per_leaf(constant_view: RunView) -> None:
    view = constant_view
    assert not view.has_linear_leaves and default_color_mode(view) == "leaf"
    assert "step reward" in color_modes(view)  # still selectable: the leaf's value on the red-blue scale
    scale, ranges = view.step_reward_scale, return_ranges(view)
    for traj in view.trajectories[:4]:
        steps = np.arange(traj.length)
        by_leaf = segment_colors(traj, steps, "leaf", ranges)
        assert np.array_equal(by_leaf, leaf_colors(traj.leaves))  # unchanged
        by_reward = segment_colors(traj, steps, "step reward", ranges, scale)
        for leaf in np.unique(traj.leaves):
            assert len(np.unique(by_reward[traj.leaves == leaf], axis=0)) == 1
            at = scale.position(view.tree.leaf_reward(int(leaf)))
            assert np.array_equal(by_reward[traj.leaves == leaf][0], return_colors(np.array(at), 0.0, 1.0))


def test_viewer_offers_and_defaults_to_step_reward_on_linear_leaves(constant_view: RunView) -> None:
    view = with_linear_leaf(constant_view, busiest_leaf(constant_view))
    v = Viewer(view, port=0)
    try:
        assert v._color_dd.value == "step reward" and "leaf" in v._color_dd.options
        assert "predicted reward of each step" in v._legend.content
        n_step = v.n_path_segments
        v._color_dd.value = "leaf"
        assert "predicted reward of each step" not in v._legend.content and v.n_path_segments <= n_step
    finally:
        v.stop()
    v = Viewer(constant_view, port=0)
    try:
        assert v._color_dd.value == "leaf"
    finally:
        v.stop()


def test_runs_without_a_tree_offer_no_reward_colours(constant_view: RunView, tmp_path: Path) -> None:
    bare = RunView(constant_view.run_dir, constant_view.task, constant_view.config,
                   [replace(t, predicted=np.full(t.length, np.nan)) for t in constant_view.trajectories],
                   None, None, "stored leaf ids")
    assert color_modes(bare) == ["leaf", "oracle return"] and default_color_mode(bare) == "leaf"
    assert bare.step_reward_scale is None
