"""Tree diagrams: the feature subtree, threshold rounding, colour scale, SVG/dot/png/pdf output, errors."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from jetx.cli import main
from jetx.errors import JetxError
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.reward.tree import RewardTree
from jetx.viz.colors import RewardScale, format_number, reward_text, threshold_labels
from jetx.viz.trees import collapsed_reward, diagram, feature_subtree, render_tree, tree_graph
from viz_runs import chase_tree, make_run

needs_dot = pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("viz") / "chase-tree-0", seed=3)


@pytest.fixture(scope="module")
def tree(run):
    from jetx.trainer.loop.store import RunStore

    with RunStore.open(run) as store:
        return store.reward_tree()


def svg_texts(svg: str) -> list[str]:
    root = ET.fromstring(svg)
    return ["".join(el.itertext()) for el in root.iter() if el.tag.endswith("text")]


# -- subtree ----------------------------------------------------------------------------------------


def test_subtree_on_dist_alt_keeps_root_splits_and_collapses_the_rest(tree):
    sub = feature_subtree(tree, ["dist", "alt"])
    assert sub.tree.n_leaves == 3
    assert sub.source_leaves == {1: [1], 2: [2, 3], 3: [4, 5, 6]}
    assert sub.collapsed == {2, 3}
    # leaf 1 is the original leaf 1 untouched
    assert sub.tree.leaf_reward(1) == tree.leaf_reward(1)
    assert sub.tree.provenance[1].total_steps == tree.provenance[1].total_steps
    # a summary leaf: time-weighted reward of the leaves beneath it, worked out from provenance
    steps = np.array([tree.provenance[l].total_steps for l in (4, 5, 6)], float)
    values = np.array([tree.leaf_reward(l) for l in (4, 5, 6)])
    assert sub.tree.leaf_reward(3) == pytest.approx(np.dot(steps, values) / steps.sum())
    assert sub.tree.provenance[3].total_steps == int(steps.sum())
    # merged provenance counts each trajectory once, with its steps summed over the merged leaves
    ids = set().union(*(set(tree.provenance[l].traj.tolist()) for l in (4, 5, 6)))
    assert set(sub.tree.provenance[3].traj.tolist()) == ids
    assert sub.tree.rule(1)[0].feature == "alt" and sub.tree.rule(1)[0].op == "<"


def test_subtree_whose_root_splits_elsewhere_is_one_leaf_with_the_mean_reward(run, tree):
    from jetx.viz.report_data import load_report_data

    data = load_report_data(run)
    sub = feature_subtree(tree, ["dist"])  # the root splits on alt: nothing is kept
    assert sub.tree.n_leaves == 1 and sub.collapsed == {1}
    # leaf values are leaf means of the oracle reward, so their time-weighted mean is the global mean
    assert sub.tree.leaf_reward(1) == pytest.approx(data.oracle.mean())


def test_subtree_on_every_used_feature_is_the_tree(tree):
    sub = feature_subtree(tree, tree.used_features())
    assert sub.collapsed == set()
    np.testing.assert_array_equal(sub.tree.feature, tree.feature)
    np.testing.assert_array_equal(sub.tree.value, tree.value)


def test_collapsed_reward_without_provenance_uses_the_node_value():
    tree = chase_tree()  # no data: no provenance
    value, weighted = collapsed_reward(tree, 2)
    assert (value, weighted) == (tree.value[2], False)


def test_subtree_rejects_unknown_features(tree):
    with pytest.raises(JetxError, match="unknown feature bogus; valid: dist"):
        feature_subtree(tree, ["dist", "bogus"])


# -- formatting and colours -------------------------------------------------------------------------


def test_numbers_round_sensibly():
    assert format_number(43.3333) == "43.3"
    assert format_number(50.0) == "50"
    assert format_number(0.05) == "0.05"
    assert format_number(12345.6) == "12346"
    assert format_number(-0.000123456) == "-0.000123"
    assert reward_text(3.14159) == "+3.14" and reward_text(-9.41) == "-9.41"


def test_close_thresholds_get_enough_digits_to_differ():
    assert threshold_labels([43.31, 50.0, 43.34]) == ["43.31", "50", "43.34"]
    assert threshold_labels([43.3333, 73.0]) == ["43.3", "73"]


def test_reward_scale_is_diverging():
    straddle = RewardScale.from_values([-2.0, 1.0, 4.0])
    assert straddle.centre == 0.0 and straddle.position(0.0) == 0.5
    assert straddle.position(4.0) == 1.0 and straddle.position(-2.0) == pytest.approx(0.25)
    one_sign = RewardScale.from_values([-120.0, -20.0])
    assert one_sign.centre == -70.0 and one_sign.position(-120.0) == 0.0
    low, high = one_sign.rgb(-120.0), one_sign.rgb(-20.0)
    assert low[0] > low[2] and high[2] > high[0]  # red for low, blue for high


# -- diagrams ---------------------------------------------------------------------------------------


@needs_dot
def test_svg_parses_and_names_every_leaf_and_rule(run, tree, tmp_path):
    out = render_tree(run, tmp_path / "tree.svg")
    svg = out.read_text()
    texts = svg_texts(svg)
    assert sorted(t for t in texts if t.startswith("leaf ") and t[5:].isdigit()) == [
        f"leaf {i}" for i in range(1, tree.n_leaves + 1)
    ]
    for rule in ("alt < 50", "dist < 43.3", "los_error < 0.3", "closing_speed < 0", "dist < 73"):
        assert rule in texts
    prov = tree.provenance[1]
    assert f"{prov.total_steps} steps, {len(prov.traj)} traj" in texts
    assert "leaf reward" in texts  # the legend
    # leaf 1 (lowest reward) is filled red, leaf 2 (highest) blue
    root = ET.fromstring(svg)
    fills = {}
    for g in root.iter("{http://www.w3.org/2000/svg}g"):
        if g.get("id") in ("tree_n1", "tree_n4"):
            path = next(el for el in g.iter() if el.tag.endswith(("path", "polygon")))
            fills[g.get("id")] = path.get("fill")
    r1, b1 = int(fills["tree_n1"][1:3], 16), int(fills["tree_n1"][5:7], 16)
    r2, b2 = int(fills["tree_n4"][1:3], 16), int(fills["tree_n4"][5:7], 16)
    assert r1 > b1 and b2 > r2


@needs_dot
def test_dot_output_round_trips_through_dot(run, tree, tmp_path):
    out = render_tree(run, tmp_path / "tree.dot", features="dist,alt")
    text = out.read_text()
    assert text.startswith("digraph")
    svg = subprocess.run(["dot", "-Tsvg", str(out)], capture_output=True, check=True, text=True).stdout
    texts = svg_texts(svg[svg.index("<svg"):])
    assert {"leaf 1", "leaf 2", "leaf 3"} <= set(texts)
    assert "leaf 4" not in texts  # the subtree has three leaves
    assert any("tree leaves 4-6" in t for t in texts)
    canon = subprocess.run(["dot", "-Tcanon", str(out)], capture_output=True, check=True, text=True).stdout
    again = subprocess.run(["dot", "-Tsvg"], input=canon, capture_output=True, check=True, text=True).stdout
    assert sorted(svg_texts(again[again.index("<svg"):])) == sorted(texts)


@needs_dot
def test_png_and_pdf_and_tree_json(run, tree, tmp_path):
    assert render_tree(run, tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert render_tree(run, tmp_path / "t.pdf", update=12).read_bytes()[:5] == b"%PDF-"
    tree.save(str(tmp_path / "tree.json"))
    svg = render_tree(tmp_path / "tree.json", tmp_path / "json.svg").read_text()
    assert "leaf 6" in svg_texts(svg)


def test_dot_source_without_out_and_for_a_tree_object(tree):
    src = render_tree(tree)
    assert src.startswith("digraph") and "leaf 6" in src
    g = tree_graph(feature_subtree(tree, ["alt"]), graph_id="sub")
    assert "sub_n0" in g.source and "2 leaves merged" not in g.source and "5 leaves merged" in g.source
    assert "subtree on alt: 2 of 6 leaves" in diagram(tree, features=["alt"]).source


def test_missing_dot_says_how_to_install(run, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))  # no dot on PATH
    with pytest.raises(SystemExit) as exc:
        main(["tree", str(run), "--out", str(tmp_path / "t.svg")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "apt-get install graphviz" in err
    # .dot needs no dot binary
    with pytest.raises(SystemExit) as exc:
        main(["tree", str(run), "--out", str(tmp_path / "t.dot")])
    assert exc.value.code == 0
    assert (tmp_path / "t.dot").read_text().startswith("digraph")


# -- bad input through the CLI ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["--update", "31"], "update 31 does not exist in {run}: valid updates are 1..30"),
        (["--update", "0"], "valid updates are 1..30"),
        (["--features", "dist,nope"], "unknown feature nope"),
        (["--out", "{tmp}/missing/t.svg"], "{tmp}/missing': no such folder to write 't.svg'"),
        (["--out", "{tmp}/t.jpg"], "unknown diagram format ('.jpg')"),
        (["--out", "{tmp}/t"], "unknown diagram format (no extension)"),
    ],
)
def test_tree_bad_input_is_one_line_and_exit_2(run, tmp_path, capsys, args, message):
    args = [a.format(tmp=tmp_path) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "t.svg")]
    with pytest.raises(SystemExit) as exc:
        main(["tree", str(run), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message.format(tmp=tmp_path, run=run) in err
    assert not list(tmp_path.glob("t*"))  # nothing written


def test_tree_of_a_run_without_updates(tmp_path, capsys):
    run = make_run(tmp_path / "fresh", n_traj=3, updates=False)
    with pytest.raises(SystemExit) as exc:
        main(["tree", str(run), "--out", str(tmp_path / "t.svg")])
    assert exc.value.code == 2
    assert "no reward-model updates yet" in capsys.readouterr().err


def test_tree_of_missing_or_foreign_sources(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "bad.json").write_text('{"schema": "other"}')
    (tmp_path / "empty").mkdir()
    for src, message in (
        ("nowhere", "no such run folder or tree JSON"),
        ("notes.txt", "expected a run folder or a tree JSON"),
        ("bad.json", "not a jetx reward tree"),
        ("empty", "not a run folder"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["tree", str(tmp_path / src)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


def test_update_on_a_tree_json_is_refused(tmp_path):
    RewardTree.single_leaf(FEATURE_NAMES, 1.0).save(str(tmp_path / "t.json"))
    with pytest.raises(JetxError, match="--update applies to runs only"):
        render_tree(tmp_path / "t.json", update=1)


def test_linear_leaves_show_their_formula_and_survive_the_subtree():
    from jetx.trainer.reward.tree import LinearLeaves

    # alt < 50: leaf 1 (constant); else dist < 43.3: leaf 2 (constant) / leaf 3 linear in dist
    lin = LinearLeaves.constant(5)
    lin.feature[4, 0], lin.slope[4, 0], lin.centre[4, 0], lin.low[4, 0], lin.high[4, 0] = 0, -0.1, 60.0, 43.3, 80.0
    tree = RewardTree(["dist", "alt"], [1, -1, 0, -1, -1], [50.0, np.nan, 43.3, np.nan, np.nan],
                      [1, -1, 3, -1, -1], [2, -1, 4, -1, -1], [0.0, -9.4, 1.0, 2.0, 0.5], linear=lin)
    dot = tree_graph(tree).source
    assert "r = 6.5 - 0.1 x dist" in dot and "(dist 43.3..80)" in dot and "r = +2" in dot
    sub = feature_subtree(tree, ["alt", "dist"])
    assert sub.tree.is_linear(3) and sub.tree.leaf_formula(3) == tree.leaf_formula(3)
    X = np.array([[70.0, 60.0], [10.0, 60.0], [30.0, 10.0]])
    assert np.array_equal(sub.tree.predict(X), tree.predict(X))


def test_labels_are_table_rows_so_png_underscores_are_not_clipped():
    # <BR/>-separated lines let dot's PNG renderer clip the underscores of feature names; one table row
    # per line reserves each line's full height
    from jetx.trainer.reward.tree import LinearLeaves

    lin = LinearLeaves.constant(3)
    lin.feature[1, 0], lin.slope[1, 0], lin.low[1, 0], lin.high[1, 0] = 1, 0.5, 0.0, 2.0
    tree = RewardTree(["alt_error", "abs_roll"], [0, -1, -1], [3.0, np.nan, np.nan], [1, -1, -1], [2, -1, -1],
                      [0.0, -1.0, 1.0], linear=lin)
    src = tree_graph(tree).source
    assert "<BR/>" not in src and "<TR><TD>alt_error &lt; 3</TD></TR>" in src
    assert "<TD><FONT COLOR" in src and "abs_roll 0..2" in src
