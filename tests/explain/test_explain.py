"""jetx.explain on the hand-built fixture of tests/explain_fixture.py (answers worked out by hand there)."""

from __future__ import annotations

import json
import re

import networkx as nx
import numpy as np
import pytest

import explain_fixture as fx
from jetx.errors import JetxError
from jetx.explain import (
    compare_leaves, explain_step, explanation, leaf_trace, load_run_source, preference_graph, render, story,
    tree_summary,
)
from jetx.explain import leaf as leaf_mod
from jetx.jsonable import to_jsonable as _plain
from jetx.explain.counterfactual import reach_leaf
from jetx.explain.graph import record
from jetx.explain.render import id_ranges
from jetx.explain.story import segments_of
from jetx.trainer.reward.tree import RewardTree


@pytest.fixture
def src():
    return fx.source()


# -- source ------------------------------------------------------------------------------------------


def test_source_resolves_g_and_visits(src):
    assert src.g_origin == "fit_info" and src.g == fx.G
    assert src.visits == fx.VISITS
    assert src.train_ids.tolist() == [10, 11, 12, 20]
    assert [src.length(i) for i in (10, 11, 12, 20)] == [4, 3, 5, 2]
    assert {i: src.leaves[src.rows(i)].tolist() for i in fx.ROWS} == fx.LEAVES


def test_visits_without_provenance_come_from_the_data():
    s = fx.source(with_provenance=False)
    assert s.visits == fx.VISITS  # same answer by applying the tree to the training rows
    assert s.g_origin == "fit_info"


def test_g_from_provenance_when_fit_info_lacks_it():
    s = fx.source(with_fit_info=False)
    assert s.g_origin == "provenance" and s.g == fx.G
    assert any("fit_info" in n for n in s.notes)


def test_g_recomputed_from_the_preferences_when_nothing_records_it():
    s = fx.source(with_provenance=False, with_fit_info=False)
    assert s.g_origin == "recomputed" and set(s.g) == {10, 11, 12, 20}
    # 11 wins every preference it is in and 12 loses every strict one: the extremes of g
    assert max(s.g, key=s.g.get) == 11 and min(s.g, key=s.g.get) == 12
    assert "recomputed" in leaf_trace(s, 1).to_text()
    none = fx.source(with_provenance=False, with_fit_info=False, prefs=False)
    assert none.g_origin == "none" and leaf_trace(none, 1).contribution_sum is None


def test_id_ranges_lists_non_contiguous_ids():
    assert id_ranges([10, 11, 12, 20]) == "10..12, 20"
    assert id_ranges([]) == "none"
    assert id_ranges(list(range(0, 40, 2))).endswith("..., 38")


# -- preference graph -----------------------------------------------------------------------------------


def test_preference_graph_nodes_and_edges(src):
    G = preference_graph(src)
    assert isinstance(G, nx.DiGraph)
    assert G.nodes[10] == {"g": 8.0, "length": 4, "oracle_return": -111.0, "train": True}
    assert G.nodes[12]["oracle_return"] == pytest.approx(-444.0)
    # winner -> loser; (11, 12, 1) and (12, 11, 0.2) join into one edge with the mean P(11 over 12)
    assert G.edges[11, 12]["p"] == pytest.approx(0.9) and len(G.edges[11, 12]["prefs"]) == 2
    assert G.edges[11, 10]["p"] == 1.0 and not G.has_edge(10, 11)
    # two annotators on (12, 20): oracle 20 > 12, alice a tie
    e = G.edges[20, 12]
    assert e["p"] == pytest.approx(0.75) and e["annotator"] == "alice,oracle" and not e["tie"]
    assert G.edges[10, 20]["tie"] and G.edges[10, 20]["p"] == 0.5
    assert G.number_of_edges() == 5
    assert record(G, 11) == (2, 0, 0) and record(G, 12) == (0, 3, 0) and record(G, 10) == (1, 1, 1)


# -- leaf trace -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("leaf", [1, 2, 3, 4, 5])
def test_leaf_contributions_sum_to_the_leaf_reward(src, leaf):
    tr = leaf_trace(src, leaf)
    assert tr.reward == fx.LEAF_REWARD[leaf]
    assert tr.contribution_sum == pytest.approx(fx.LEAF_REWARD[leaf], abs=1e-12)
    assert {c.traj: c.n_steps for c in tr.contributions} == fx.VISITS[leaf]
    assert tr.total_steps == sum(fx.VISITS[leaf].values())
    assert sum(c.share for c in tr.contributions) == pytest.approx(1.0)


def test_leaf_trace_by_hand(src):
    tr = leaf_trace(src, 1)
    # leaf 1: traj 10 (1 step, g/T 2.0) contributes 1/3 * 2.0, traj 12 (2 steps, g/T 0.5) 2/3 * 0.5
    assert [c.traj for c in tr.contributions] == [10, 12]  # most influential first
    c10, c12 = tr.contributions
    assert c10.contribution == pytest.approx(2 / 3) and c12.contribution == pytest.approx(1 / 3)
    assert c10.per_step == 2.0 and c12.per_step == 0.5
    assert c10.reward_without == pytest.approx(0.5) and c12.reward_without == pytest.approx(2.0)
    assert (c10.wins, c10.losses, c10.ties) == (1, 1, 1) and (c12.wins, c12.losses) == (0, 3)
    assert [str(c) for c in tr.rule] == ["alt < 50"]
    three = leaf_trace(src, 3)
    assert [str(c) for c in three.rule] == ["alt >= 50", "dist >= 43.3", "dist < 73"]
    assert [str(c) for c in three.path] == ["alt >= 50", "dist < 73", "dist >= 43.3"]
    assert [c.traj for c in three.contributions] == [20, 11, 10]  # 1.5, 1.0, 0.5


def test_leaf_trace_reports_a_residual_for_a_reward_not_made_by_the_equation(src):
    src.tree.value[src.tree.leaf_node(2)] = 5.0
    tr = leaf_trace(src, 2)
    assert tr.residual == pytest.approx(1.0)
    assert "residual +1.0000" in tr.to_text()


def test_fragile_leaves(src, monkeypatch):
    assert leaf_trace(src, 2).fragile[0].startswith("only 1 trajectory (11)")
    monkeypatch.setattr(leaf_mod, "FRAGILE_MIN_STEPS", 3)
    assert leaf_trace(src, 3).fragile == []  # 4 steps from 3 trajectories
    assert leaf_trace(src, 1).fragile == []  # 3 steps, 2 trajectories
    assert leaf_mod.fragility({77: 1}) == [
        "only 1 trajectory (77): the reward is that trajectory's g / T", "only 1 timestep"]
    assert leaf_mod.fragility({1: 9, 2: 1}) == ["trajectory 1 holds 90.0% of its timesteps"]
    assert leaf_mod.fragility({}) and leaf_mod.fragility({1: 5, 2: 5}) == []


def test_leaf_trace_text_agrees_with_its_json(src):
    tr = leaf_trace(src, 3)
    d = json.loads(render(tr, "json"))
    rows = [ln.split() for ln in tr.to_text().splitlines() if re.match(r"^\s+\d+\s+\d+\s+[\d.]+%", ln)]
    assert len(rows) == len(d["contributions"]) == 3
    for cells, c in zip(rows, d["contributions"]):
        traj, steps, share, g, T, per_step, contrib, without, record_ = cells
        assert int(traj) == c["traj"] and int(steps) == c["n_steps"] and int(T) == c["length"]
        assert float(share[:-1]) == pytest.approx(100 * c["share"], abs=0.05)
        for text, value in ((g, c["g"]), (per_step, c["per_step"]), (contrib, c["contribution"]),
                            (without, c["reward_without"])):
            assert float(text) == pytest.approx(value, abs=0.005)
        assert record_ == f"{c['wins']}/{c['losses']}"
    assert d["contribution_sum"] == pytest.approx(3.0) and d["reward"] == 3.0


# -- compare ----------------------------------------------------------------------------------------------


def test_compare_counts_by_hand(src):
    c = compare_leaves(src, 1, 2)
    assert (c.only_a, c.only_b, c.n_both) == ([10, 12], [11], 0)
    assert [r.id for r in c.preferences] == [1, 4, 6]
    assert (c.won_a, c.won_b, c.ties) == (0, 3, 0)
    assert [(r.winner, r.loser) for r in c.preferences] == [(11, 12), (11, 10), (11, 12)]
    assert c.preferences[2].p == pytest.approx(0.8)
    rep = {r.traj: r for r in c.repeated}
    assert list(rep) == [11, 12] and rep[11].beat == [10, 12, 12] and rep[12].lost_to == [11, 11]
    assert c.g_median == 7.0 and c.low_g_wins == []
    assert "the leaf 1 side won 0, the leaf 2 side won 3, ties 0" in c.to_text()


def test_compare_low_g_winner_ties_and_shared_trajectories(src):
    c = compare_leaves(src, 3, 5)
    assert (c.only_a, c.only_b) == ([10, 11, 20], [12])
    assert [r.id for r in c.preferences] == [1, 2, 3, 6, 7]
    assert (c.won_a, c.won_b, c.ties) == (4, 0, 1)
    # 20 (g 6, below the median 7) is still preferred to 12
    assert [(r.id, r.winner) for r in c.low_g_wins] == [(3, 20)]
    assert c.repeated[0].traj == 12 and c.repeated[0].n_prefs == 5 and c.repeated[0].tied == [20]
    shared = compare_leaves(src, 1, 3)
    assert (shared.only_a, shared.only_b, shared.n_both) == ([12], [11, 20], 1)
    assert [r.id for r in shared.preferences] == [1, 3, 6, 7]  # pref 2 (10 vs 12) is excluded: 10 is in both
    with pytest.raises(JetxError, match="two different leaves"):
        compare_leaves(src, 2, 2)
    with pytest.raises(JetxError, match="valid leaves are 1..5"):
        compare_leaves(src, 1, 6)


# -- story ---------------------------------------------------------------------------------------------------

STORY_10 = """\
if alt >= 50:
  if dist >= 73:
    if speed < 10:
      t=0-1  leaf 4  reward +2.00 x 2 = +4.00  (oracle -9.00)
  if dist < 73:
    if dist >= 43.3:
      t=2  leaf 3  reward +3.00 x 1 = +3.00  (oracle -2.00)
if alt < 50:
  t=3  leaf 1  reward +1.00 x 1 = +1.00  (oracle -100.00)
return +8.00 (oracle -111.00)"""


def test_story_segments_and_program(src):
    st = story(src, 10)
    assert [(s.t_start, s.t_end, s.leaf) for s in st.segments] == [(0, 1, 4), (2, 2, 3), (3, 3, 1)]
    assert st.predicted_return == 8.0 and st.oracle_return == -111.0 and st.leaves_visited == [4, 3, 1]
    assert STORY_10 in st.to_text()
    st12 = story(src, 12)
    assert [(s.t_start, s.t_end, s.leaf, s.total) for s in st12.segments] == [(0, 1, 1, 2.0), (2, 4, 5, 1.5)]
    # leaf 5 shares only 'alt >= 50' with nothing above it (leaf 1 is 'alt < 50'): the full path is printed
    assert [pl.text for pl in st12.program() if pl.kind == "if"] == [
        "if alt < 50:", "if alt >= 50:", "if dist >= 73:", "if speed >= 10:"]


def test_segments_merge_runs_and_break_at_gaps():
    assert segments_of(np.array([3, 3, 1, 1, 1, 3]), np.arange(6)) == [(0, 1, 0, 1), (2, 4, 2, 4), (5, 5, 5, 5)]
    assert segments_of(np.array([1, 1, 1]), np.array([0, 1, 3])) == [(0, 1, 0, 1), (2, 2, 3, 3)]
    assert segments_of(np.array([], dtype=int), np.array([], dtype=int)) == []


def test_story_text_json_and_markdown_agree(src):
    st = story(src, 12)
    d = json.loads(render(st, "json"))
    leaf_lines = [ln.strip() for ln in st.to_text().splitlines() if ln.strip().startswith("t=")]
    assert len(leaf_lines) == len(d["segments"])
    pattern = r"t=(\d+)(?:-(\d+))?  leaf (\d+)  reward ([+-][\d.]+) x (\d+) = ([+-][\d.]+)  \(oracle ([+-][\d.]+)\)"
    for line, seg in zip(leaf_lines, d["segments"]):
        m = re.fullmatch(pattern, line)
        assert m, line
        t0, t1, leaf, r, n, total, oracle = m.groups()
        assert (int(t0), int(t1 or t0), int(leaf), int(n)) == (seg["t_start"], seg["t_end"], seg["leaf"], seg["steps"])
        assert float(r) == pytest.approx(seg["reward"], abs=0.005)
        assert float(total) == pytest.approx(seg["total"], abs=0.005)
        assert float(oracle) == pytest.approx(seg["oracle_total"], abs=0.005)
    assert [p["text"] for p in d["program"]] == [ln.strip() for ln in st.to_text().splitlines()[2:2 + len(d["program"])]]
    md = st.to_markdown()
    assert "```text\n" + "\n".join("  " * p["depth"] + p["text"] for p in d["program"]) in md
    assert "| t=2-4 | 5 | alt >= 50 and dist >= 73 and speed >= 10 | +0.50 | +1.50 | -224.00 |" in md


def test_story_without_oracle_and_outside_training(src):
    s = fx.source()
    s.oracle = None
    st = story(s, 20)
    assert st.oracle_return is None and "oracle" not in st.to_text()
    s.train_ids  # noqa: B018 - cached before the change below
    s.__dict__["train_ids"] = np.array([10, 11, 12])
    assert "not in the tree's training data" in story(s, 20).to_text()
    with pytest.raises(JetxError, match=r"trajectory 13 does not exist in fixture: valid trajectories are 10..12, 20"):
        story(src, 13)


# -- counterfactuals -------------------------------------------------------------------------------------------


def test_counterfactual_by_hand(src):
    ex = explain_step(src, 10, 3)  # alt 40, dist 50, speed 5: leaf 1, reward 1.0
    assert (ex.leaf, ex.reward, ex.oracle) == (1, 1.0, -100.0)
    assert [cf.leaf for cf in ex.options] == [3, 2, 4]  # 1, then 2 changed features, nearest first
    cf3 = ex.options[0]
    assert [(c.feature, c.old, c.new) for c in cf3.changes] == [("alt", 40.0, 50.0)]
    assert ex.option_sentence(cf3).startswith("with alt >= 50 at t = 3 this step would score +3.00 instead of +1.00")
    cf2 = ex.options[1]
    assert [c.feature for c in cf2.changes] == ["alt", "dist"]
    assert 43.3 - 1e-3 < cf2.changes[1].new < 43.3  # just inside 'dist < 43.3'
    assert (ex.n_better, ex.n_reachable, ex.n_out_of_reach) == (3, 3, 0)
    one = explain_step(src, 10, 3, max_changes=1)
    assert [cf.leaf for cf in one.options] == [3] and one.n_out_of_reach == 2
    best = explain_step(src, 11, 0)  # leaf 2, the highest reward: nothing better
    assert best.options == [] and best.n_better == 0 and "no leaf scores higher" in best.to_text()
    plain = explain_step(src, 10, 3, counterfactual=False)
    assert plain.options is None and "counterfactual" not in plain.to_text()
    with pytest.raises(JetxError, match="timestep 4 does not exist in trajectory 10: valid timesteps are 0..3"):
        explain_step(src, 10, 4)


def _check_options(tree: RewardTree, x: np.ndarray, ex, max_changes: int) -> None:
    names = tree.feature_names
    for cf in ex.options:
        x2 = x.copy()
        for c in cf.changes:
            x2[names.index(c.feature)] = c.new
        assert tree.apply(x2[None])[0] == cf.leaf  # the change really lands in the named leaf
        assert cf.reward == tree.leaf_reward(cf.leaf) > ex.reward
        assert 1 <= len(cf.changes) <= max_changes
        # minimal: undoing any single change leaves the target leaf
        for c in cf.changes:
            x3 = x2.copy()
            x3[names.index(c.feature)] = c.old
            assert tree.apply(x3[None])[0] != cf.leaf
    d = [cf.distance for cf in ex.options]
    assert d == sorted(d)


def test_counterfactuals_verify_on_every_step_of_the_fixture(src):
    for tid, rows in fx.ROWS.items():
        for t in range(len(rows)):
            ex = explain_step(src, tid, t, max_options=10)
            _check_options(src.tree, src.X[src.row_at(tid, t)], ex, 2)
            assert len(ex.options) + ex.n_out_of_reach == ex.n_better and ex.n_empty == 0


def _random_tree(rng: np.random.Generator, n_features: int, depth: int) -> RewardTree:
    feature, threshold, left, right, value = [], [], [], [], []

    def grow(d: int) -> int:
        node = len(feature)
        feature.append(-1), threshold.append(np.nan), left.append(-1), right.append(-1)
        value.append(float(rng.normal()))
        if d < depth and rng.random() < 0.85:
            feature[node] = int(rng.integers(n_features))
            threshold[node] = float(np.round(rng.normal(), 2))
            left[node] = grow(d + 1)
            right[node] = grow(d + 1)
        return node

    grow(0)
    return RewardTree([f"x{j}" for j in range(n_features)], feature, threshold, left, right, value)


def test_counterfactuals_verify_on_random_trees():
    from jetx.explain.source import source_from_arrays

    rng = np.random.default_rng(7)
    for _ in range(30):
        tree = _random_tree(rng, 4, 5)
        X = rng.normal(size=(40, 4))
        s = source_from_arrays(tree, X, np.repeat(np.arange(4), 10), g={})
        for row in rng.choice(40, 5, replace=False):
            tid, t = int(s.traj[row]), int(s.t[row])
            for k in (1, 2, 3):
                ex = explain_step(s, tid, t, max_changes=k, max_options=50)
                _check_options(tree, X[row], ex, k)
                # every better leaf is offered, needs more than k changes, or is empty (contradictory path)
                assert len(ex.options) + ex.n_out_of_reach + ex.n_empty == ex.n_better
                assert not any("landed in" in n for n in ex.notes)
                for cf in ex.options:
                    assert len(reach_leaf(tree, X[row], cf.leaf, np.ones(4))) == len(cf.changes)


# -- summary -------------------------------------------------------------------------------------------------


def test_tree_summary_by_hand(src):
    sm = tree_summary(src)
    assert [(s.node, s.rule(), s.n_left, s.n_right) for s in sm.splits] == [
        (0, "alt < 50", 3, 11), (2, "dist < 73", 6, 5), (3, "dist < 43.3", 2, 4), (6, "speed < 10", 2, 3)]
    assert sm.usage() == {"alt": {"splits": 1, "timesteps": 14}, "dist": {"splits": 2, "timesteps": 17},
                          "speed": {"splits": 1, "timesteps": 5}}
    assert sm.agreement() == {"both": ["dist", "alt"], "oracle_only": ["los_error", "abs_roll"],
                              "tree_only": ["speed"]}
    X, traj, oracle = fx.arrays()
    pred = np.array([fx.LEAF_REWARD[leaf] for i in sorted(fx.LEAVES) for leaf in fx.LEAVES[i]])
    assert sm.correlation == pytest.approx(np.corrcoef(pred, oracle)[0, 1])
    assert sm.n_train_steps == 14 and sm.loss_01 == 0.0 and set(sm.fragile) == {1, 2, 3, 4, 5}
    text = sm.to_text()
    assert "tree features the oracle does not use (possible causal confusion): speed" in text
    assert "alt < 50: 3 | 11" in text
    d = json.loads(render(sm, "json"))
    assert d["feature_usage"] == sm.usage() and d["agreement"]["tree_only"] == ["speed"]
    s = fx.source()
    s.task = None
    assert "oracle features: not shown (task unknown)" in tree_summary(s).to_text()


# -- dispatch and rendering -------------------------------------------------------------------------------------


def test_explanation_dispatch_and_bad_combinations(src):
    assert explanation(src).__class__.__name__ == "TreeSummary"
    assert explanation(src, leaf=2).leaf == 2
    assert explanation(src, compare=(1, 2)).leaf_b == 2
    assert explanation(src, traj=10).traj == 10
    assert explanation(src, traj=10, t=3, counterfactual=True).options
    for kwargs, msg in (({"leaf": 1, "traj": 10}, "choose one"), ({"t": 3}, "--t needs --traj"),
                        ({"traj": 10, "counterfactual": True}, "--counterfactual needs")):
        with pytest.raises(JetxError, match=msg):
            explanation(src, **kwargs)
    with pytest.raises(JetxError, match="unknown format"):
        render(tree_summary(src), "yaml")


def test_every_report_renders_in_every_format(src):
    for rep in (tree_summary(src), leaf_trace(src, 1), compare_leaves(src, 3, 5), story(src, 10),
                explain_step(src, 10, 3)):
        assert rep.to_text() and rep.to_markdown().startswith("### ")
        assert json.loads(render(rep, "json")) == _plain(rep.to_dict())


# -- run stores ---------------------------------------------------------------------------------------------------


def test_load_run_picks_the_update_and_its_preferences(tmp_path):
    fx.build_run(tmp_path / "run")
    last = load_run_source(tmp_path / "run")
    assert (last.update, last.n_updates, last.task) == (2, 2, "chase")
    assert len(last.prefs) == 7 and last.visits == fx.VISITS and last.g == fx.G
    assert last.oracle is not None and last.oracle.tolist() == fx.arrays()[2].tolist()
    first = load_run_source(tmp_path / "run", update=1)
    assert first.tree.n_leaves == 1 and first.train_ids.tolist() == [10, 11]
    assert first.prefs.id.tolist() == [4]  # only the preference given by episode 1
    assert leaf_trace(first, 1).contribution_sum == pytest.approx(0.5)
    with pytest.raises(JetxError, match="update 3 does not exist in .*valid updates are 1..2"):
        load_run_source(tmp_path / "run", update=3)


def test_load_run_rejects_nn_and_empty_runs(tmp_path):
    from jetx.trainer.loop.store import RunStore

    fx.build_run(tmp_path / "nn", nn=True)
    with pytest.raises(JetxError, match="'nn' model, which has no rules to explain"):
        load_run_source(tmp_path / "nn")
    RunStore.create(tmp_path / "empty", {"task": "chase"}).close()
    with pytest.raises(JetxError, match="no reward-model updates yet"):
        load_run_source(tmp_path / "empty")


def test_tree_json_alone_supports_summary_and_leaf_traces(tmp_path):
    from jetx.explain import load_source

    path = tmp_path / "tree.json"
    fx.make_tree().save(str(path))
    s = load_source(path)
    assert not s.has_data and s.visits == fx.VISITS and s.g_origin == "fit_info"
    assert tree_summary(s).usage()["dist"] == {"splits": 2, "timesteps": 17}
    assert leaf_trace(s, 3).contribution_sum == pytest.approx(3.0)  # T_i from the provenance
    with pytest.raises(JetxError, match="needs the trajectories' features: pass --trajectories"):
        story(s, 10)
    with pytest.raises(JetxError, match="has no updates"):
        load_source(path, update=1)


# -- with the real fitting module ----------------------------------------------------------------------------


def test_explanations_of_a_tree_fitted_by_tree_fit():
    from jetx.explain.source import make_preferences, source_from_arrays
    from jetx.trainer.reward.fit import PreferencePairs, fit_reward_tree

    rng = np.random.default_rng(3)
    n_traj, T = 30, 8
    X = rng.normal(size=(n_traj * T, 3)) * [30, 40, 5] + [55, 50, 10]
    ids = np.arange(n_traj) * 3 + 1  # non-contiguous ids
    traj = np.repeat(ids, T)
    ret = np.bincount(np.repeat(np.arange(n_traj), T), weights=-100 * (X[:, 0] < 50) - np.abs(X[:, 1] - 20))
    a, b = rng.integers(0, n_traj, 120), rng.integers(0, n_traj, 120)
    a, b = a[a != b], b[a != b]
    p = (ret[a] > ret[b]).astype(float)
    tree = fit_reward_tree(X, traj, PreferencePairs(ids[a], ids[b], p), "paper", feature_names=["alt", "dist", "speed"])
    prefs = make_preferences(ids[a], ids[b], p)
    s = source_from_arrays(tree, X, traj, prefs)
    assert s.g_origin == "fit_info" and tree.n_leaves > 2
    for leaf in tree.leaves():  # the fitter's leaf rewards are exactly eq. reward_prediction
        assert abs(leaf_trace(s, leaf).residual) < 1e-9
    # provenance and the data agree on who visits what
    bare = RewardTree(tree.feature_names, tree.feature, tree.threshold, tree.left, tree.right, tree.value,
                      fit_info=tree.fit_info)
    assert source_from_arrays(bare, X, traj, prefs).visits == s.visits
    # without g recorded anywhere, return estimation with the fit's seed and sign gives the same g back
    info = {k: v for k, v in tree.fit_info.items() if k != "return_estimation"}
    info["return_estimation"] = {"sign": tree.fit_info["return_estimation"]["sign"]}
    again = source_from_arrays(
        RewardTree(tree.feature_names, tree.feature, tree.threshold, tree.left, tree.right, tree.value,
                   fit_info=info), X, traj, prefs)
    assert again.g_origin == "recomputed"
    assert again.g == pytest.approx(s.g)
    for tid in (1, 4, 88):
        st = story(s, tid)
        assert st.predicted_return == pytest.approx(float(tree.predict(X[traj == tid]).sum()))
        assert sum(seg.steps for seg in st.segments) == T


def test_run_update_before_any_preference(tmp_path):
    from jetx.trainer.loop.store import RunStore
    from jetx.trainer.flight.trajectory import Trajectory

    with RunStore.create(tmp_path / "run", {"task": "chase"}) as store:
        for i in (10, 11, 12):
            T = len(fx.ROWS[i])
            store.add_trajectory(Trajectory("chase", np.zeros((T + 1, 37)), np.zeros((T, 4)),
                                            np.array(fx.ROWS[i], float), np.zeros(T)), episode=fx.EPISODE[i],
                                 traj_id=i)
        store.add_update(0, "tree", tree=RewardTree.single_leaf(fx.NAMES, 0.0))  # after episode 0, no prefs
        store.add_preference(11, 10, 1.0, "oracle", episode=1)
        store.add_update(1, "tree", tree=fx.make_tree())
    s = load_run_source(tmp_path / "run", update=1)
    assert len(s.prefs) == 0 and s.train_ids.tolist() == [10] and s.g_origin == "none"
    tr = leaf_trace(s, 1)
    assert {c.traj: c.n_steps for c in tr.contributions} == {10: 4} and tr.contribution_sum is None
    assert "no preferences yet" in tr.to_text()


# -- trees of jetx's recipe: leaf rewards fitted to the preferences, linear leaves -------------------


def _linear_source():
    """The fixture with leaf 4 made linear in dist: 2 + 0.1 (clip(dist, 80, 85) - 82.5), fitted by jetx."""
    from jetx.explain.source import make_preferences, source_from_arrays
    from jetx.trainer.reward.tree import LinearLeaves

    t = fx.make_tree()
    lin = LinearLeaves.constant(t.n_nodes)
    node = t.leaf_node(4)
    lin.feature[node, 0], lin.slope[node, 0], lin.centre[node, 0] = 1, 0.1, 82.5
    lin.low[node, 0], lin.high[node, 0] = 80.0, 85.0
    tree = RewardTree(t.feature_names, t.feature, t.threshold, t.left, t.right, t.value, provenance=t.provenance,
                      fit_info={**t.fit_info, "recipe": "jetx", "settings": {"ridge": 0.01}}, linear=lin)
    X, traj, oracle = fx.arrays()
    a, b, p, who = zip(*fx.PREFS)
    return source_from_arrays(tree, X, traj, make_preferences(a, b, p, who), oracle=oracle, task="chase",
                              origin="fixture")


def test_fitted_and_linear_leaves_are_explained_as_such():
    s = _linear_source()
    tr = leaf_trace(s, 4)
    text = tr.to_text()
    assert "fitted jointly to the preferences" in text and "ridge 0.01" in text
    assert tr.contribution_sum is None and tr.residual is None
    assert "reward = -6.25 + 0.1 x dist  (dist 80..85); from +1.75 to +2.25, mean +2.00" in text
    # the slope term and what it added on the leaf's timesteps (dist 80 and 85: -0.25 and +0.25)
    assert [u.term.feature for u in tr.terms] == ["dist"]
    assert (tr.terms[0].mean, tr.terms[0].low, tr.terms[0].high) == pytest.approx((0.0, -0.25, 0.25))
    assert "g/T" not in text and "without it" not in text  # no columns of '-' for a fitted leaf
    assert tr.to_dict()["terms"][0]["slope"] == 0.1
    # the summary counts the slope feature as used, the comparison shows the formula
    sm = tree_summary(s)
    assert "slopes" in sm.usage()["dist"] and "slope in leaf 4: +0.1, clipped within 80..85" in sm.to_text()
    cmp = compare_leaves(s, 4, 1)
    assert "reward = -6.25 + 0.1 x dist  (dist 80..85)" in cmp.to_text() and "+2.00 on average" in cmp.to_text()
    # trajectory 10 flies leaf 4 at dist 80 and 85: rewards 1.75 and 2.25, summed 4.0
    st = story(s, 10)
    seg = st.segments[0]
    assert seg.leaf == 4 and seg.formula == "= -6.25 + 0.1 x dist  (dist 80..85)" and seg.total == pytest.approx(4.0)
    assert "reward = -6.25 + 0.1 x dist  (dist 80..85): mean +2.00 x 2 = +4.00" in st.to_text()
    assert st.predicted_return == pytest.approx(float(np.sum(s.tree.predict(s.X[s.rows(10)]))))
    # counterfactuals compare predicted rewards at the changed point
    ex = explain_step(s, 10, 0)
    assert ex.reward == pytest.approx(1.75)
    assert all(cf.reward > 1.75 for cf in ex.options)
