"""The plotly figures: their data checked against numbers worked out from the hand-built runs."""

from __future__ import annotations

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.viz import report_data as vdata
from jetx.viz.plots import (
    _pooled_quantiles,
    learning_curves,
    partition_plot,
    reward_scatter,
    reward_timeline,
    trajectory_plot,
    trajectory_regret,
)
from viz_runs import make_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("plots")
    return [vdata.load_report_data(make_run(base / f"chase-tree-{s}", seed=s)) for s in range(3)]


def finite(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[np.isfinite(a)]


def test_load_run_reads_the_store(runs):
    run = runs[0]
    assert run.task == "chase" and run.group == "chase tree" and run.update.number == 30
    assert run.X.shape == (30 * 20, 30) and run.traj_ids.tolist() == list(range(30))
    assert run.episodes.tolist() == list(range(30)) and set(run.lengths.tolist()) == {20}
    assert run.tree.n_leaves == 6 and run.n_preferences > 50
    eps, orr = run.metric_series("orr")
    assert eps.tolist() == list(range(30)) and orr.shape == (30,)


def test_pooled_quantiles_per_episode_and_windowed():
    series = [(np.array([0, 1, 2]), np.array([1.0, 2.0, 3.0])), (np.array([0, 1, 2]), np.array([3.0, 4.0, 5.0]))]
    eps, med, q1, q3 = _pooled_quantiles(series, 1)
    assert eps.tolist() == [0, 1, 2] and med.tolist() == [2.0, 3.0, 4.0]
    assert q1.tolist() == [1.5, 2.5, 3.5] and q3.tolist() == [2.5, 3.5, 4.5]
    _, med3, _, _ = _pooled_quantiles(series, 3)  # episode 1 pools episodes 0-2 of both runs
    assert med3[1] == 3.0 and med3[0] == np.median([1, 2, 3, 4])


def test_learning_curves_single_run_draws_its_values(runs):
    fig = learning_curves(runs[0])
    assert len(fig.data) == 5  # one line per panel, no bands for a single run
    assert all(t.mode == "lines" and t.fill is None for t in fig.data)
    assert [t.showlegend for t in fig.data] == [True, False, False, False, False]
    for trace, (key, _, _) in zip(fig.data, vdata.METRICS):
        eps, values = runs[0].metric_series(key)
        np.testing.assert_allclose(trace.x, eps)
        np.testing.assert_allclose(trace.y, values)


def test_learning_curves_several_runs_show_median_and_iqr(runs):
    fig = learning_curves(runs)
    panel = [t for t in fig.data if t.xaxis == "x4"]  # reward correlation
    assert len(panel) == 3 and panel[1].fill == "tonexty"
    values = np.stack([r.metric_series("reward_corr")[1] for r in runs])
    np.testing.assert_allclose(panel[2].y, np.median(values, axis=0))
    np.testing.assert_allclose(panel[0].y, np.percentile(values, 75, axis=0))
    np.testing.assert_allclose(panel[1].y, np.percentile(values, 25, axis=0))
    assert "3 runs" in panel[2].name


def test_learning_curves_note_metrics_a_run_did_not_record(tmp_path):
    nn = vdata.load_report_data(make_run(tmp_path / "nn", n_traj=6, model="nn"))
    assert nn.tree is None
    fig = learning_curves([nn])
    leaves_panel = [t for t in fig.data if t.xaxis == "x2"]  # no leaves for an NN: one empty trace
    assert len(leaves_panel) == 1 and list(leaves_panel[0].y) == [None]
    assert any(a.text == "not recorded" for a in fig.layout.annotations)
    with pytest.raises(JetxError, match="not a reward tree"):
        reward_scatter(nn)
    with pytest.raises(JetxError, match="at least 1"):
        learning_curves([nn], window=0)


def leaf_traces(fig) -> list:
    return [t for t in fig.data if t.name and t.name.startswith("leaf ")]


def test_reward_scatter_has_every_timestep_on_its_leaf_line(runs):
    run = runs[0]
    fig = reward_scatter(run)
    assert sum(len(t.x) for t in leaf_traces(fig)) == run.X.shape[0]
    leaves = run.tree.apply(run.X)
    for t in leaf_traces(fig):
        leaf = int(t.name.split()[1])
        assert set(np.asarray(t.y).tolist()) == {run.tree.leaf_reward(leaf)}
        assert len(t.x) == int((leaves == leaf).sum())
    r = np.corrcoef(run.oracle, run.tree.predict(run.X))[0, 1]
    assert f"correlation = {r:.3f}" in fig.layout.title.text


def linearised(run, one_leaf: bool = False):
    """The run with its tree's leaves made linear in `dist` (clipped to the data's range), or with a one-leaf
    tree whose mean is round-off (2.4e-15) and whose slope on dist spreads the rewards around it."""
    import dataclasses

    from jetx.trainer.reward.tree import LinearLeaves, RewardTree

    t = RewardTree.single_leaf(run.tree.feature_names, 2.44e-15) if one_leaf else run.tree
    lin = LinearLeaves.constant(t.n_nodes)
    j = t.feature_names.index("dist")
    lo, hi = float(run.X[:, j].min()), float(run.X[:, j].max())
    for node in np.flatnonzero(t.feature < 0):
        lin.feature[node, 0], lin.slope[node, 0], lin.centre[node, 0] = j, 0.05, (lo + hi) / 2
        lin.low[node, 0], lin.high[node, 0] = lo, hi
    tree = RewardTree(t.feature_names, t.feature, t.threshold, t.left, t.right, t.value, linear=lin)
    return dataclasses.replace(run, tree=tree)


def test_reward_scatter_colours_linear_leaves_by_step_reward(runs):
    from jetx.viz.colors import RewardScale

    for one_leaf in (False, True):
        run = linearised(runs[0], one_leaf)
        fig = reward_scatter(run)
        pred = run.tree.predict(run.X)
        scale = RewardScale.of_tree(run.tree, pred)
        leaves = run.tree.apply(run.X)
        for t in leaf_traces(fig):
            leaf = int(t.name.split()[1])
            assert list(t.marker.color) == [scale.css(v) for v in pred[leaves == leaf]]
        assert "leaf value" not in fig.layout.yaxis.title.text
        (bar,) = [t for t in fig.data if t.marker.colorbar.tickvals is not None]
        ticks = list(bar.marker.colorbar.tickvals)
        assert ticks[0] >= scale.low and ticks[-1] <= scale.high and len(ticks) >= 3
        if one_leaf:  # symmetric about 0, from the real rewards; round ticks, 0 among them
            assert scale.centre == 0.0 and scale.low < pred.min() + 1e-9 and scale.high >= pred.max() - 1e-9
            assert 0.0 in ticks and all(abs(v * 100 - round(v * 100)) < 1e-6 for v in ticks)


def test_one_leaf_constant_scale_is_round_and_symmetric():
    from jetx.trainer.reward.tree import RewardTree
    from jetx.viz.colors import RewardScale

    scale = RewardScale.of_tree(RewardTree.single_leaf(["a"], 2.44e-15))
    assert (scale.low, scale.centre, scale.high) == (-1.0, 0.0, 1.0) and scale.ticks() == [-1.0, -0.5, 0.0, 0.5, 1.0]
    scale = RewardScale.of_tree(RewardTree.single_leaf(["a"], -3.0))
    assert (scale.low, scale.centre, scale.high) == (-3.0, 0.0, 3.0)


def test_regret_recovers_the_recorded_orr_for_every_trajectory(runs):
    run = runs[1]
    regret, label = trajectory_regret(run)
    assert label == "oracle regret ratio"
    np.testing.assert_allclose(regret, run.metric_series("orr")[1], atol=1e-9)


def test_regret_without_metrics_is_relative(tmp_path):
    run = vdata.load_report_data(make_run(tmp_path / "r", n_traj=5))
    run.metrics = []
    regret, label = trajectory_regret(run)
    assert label.startswith("relative") and regret.min() == 0.0 and regret.max() == 1.0
    assert regret[np.argmax(run.oracle_returns())] == 0.0


def test_trajectory_plot_draws_every_step_and_dashes_the_best(runs):
    run = runs[0]
    fig = trajectory_plot(run, ["alt", "dist"], highlight=[3])
    alt = run.feature_names.index("alt")
    binned = [t for t in fig.data if t.yaxis == "y" and t.showlegend is False and t.customdata is not None]
    assert sum(finite(t.y).size for t in binned) == run.X.shape[0]
    assert sorted(np.concatenate([finite(t.y) for t in binned])) == sorted(run.X[:, alt])
    best = int(np.argmax(run.predicted_returns()))
    dashed = [t for t in fig.data if t.line.dash == "dash" and t.yaxis == "y"]
    assert len(dashed) == 1 and dashed[0].name == f"best predicted ({best})"
    np.testing.assert_allclose(dashed[0].y, run.X[run.traj == best, alt])
    assert any(t.name == "trajectory 3" for t in fig.data)
    assert fig.layout.yaxis.title.text == "alt" and fig.layout.yaxis2.title.text == "dist"
    with pytest.raises(JetxError, match="unknown feature altitude"):
        trajectory_plot(run, "altitude")
    with pytest.raises(JetxError, match="trajectory 99 does not exist"):
        trajectory_plot(run, "alt", highlight=[99])


def test_trajectory_plot_default_features_are_the_oracles(runs):
    fig = trajectory_plot(runs[0])
    titles = [fig.layout[f"yaxis{i if i > 1 else ''}"].title.text for i in range(1, 5)]
    assert titles == ["dist", "los_error", "abs_roll", "alt"]


def test_partition_plot_regions_match_the_subtree(runs):
    run = runs[0]
    fig = partition_plot(run, "dist,alt")
    regions = [t for t in fig.data if t.fill == "toself"]
    assert len(regions) == 3
    by_leaf = {t.name: t for t in regions}
    # leaf 1 is alt < 50: its top edge is at 50 and it spans the whole dist axis
    assert max(by_leaf["leaf 1"].y) == 50.0
    assert min(by_leaf["leaf 1"].x) == fig.layout.xaxis.range[0]
    # leaf 2 is alt >= 50 and dist < 43.3
    assert min(by_leaf["leaf 2"].y) == 50.0 and max(by_leaf["leaf 2"].x) == 43.3
    assert "summary of tree leaves 2, 3" in by_leaf["leaf 2"].text
    grey = next(t for t in fig.data if t.name == "trajectories")
    assert finite(grey.x).size == run.X.shape[0]
    with pytest.raises(JetxError, match="exactly two features"):
        partition_plot(run, "dist")


def test_reward_timeline_follows_the_leaves(runs):
    run = runs[0]
    fig = reward_timeline(run, 3)
    pred = next(t for t in fig.data if t.name == "predicted")
    rows = run.traj == 3
    np.testing.assert_allclose(pred.y, run.tree.predict(run.X[rows]))
    assert list(pred.text) == [str(l) for l in run.tree.apply(run.X[rows])]
    oracle = next(t for t in fig.data if t.name == "oracle (rescaled)")
    np.testing.assert_allclose(oracle.customdata, run.oracle[rows])
    with pytest.raises(JetxError, match=r"valid: 0\.\.29"):
        reward_timeline(run, 30)
