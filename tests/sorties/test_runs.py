"""Imported sorties as a run folder: the run tools (replay to Tacview / Rerun, the run view) read it as is."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from exporter import export  # noqa: E402
from test_acmi_edges import _run_cli, _tree  # noqa: E402


def test_import_writes_a_run_the_viewers_replay(chase_flights, tmp_path, capsys):
    from jetx.viz.scene.acmi import read_acmi
    from jetx.viz.scene.run_view import load_run_view

    tree = _tree(tmp_path)
    src = tmp_path / "s.txt.acmi"
    src.write_text(export(chase_flights[:3], np.random.default_rng(11), same_pilots=True), encoding="utf-8")
    run = tmp_path / "sorties-run"
    code, out, err = _run_cli(["import", str(src), "--task", "chase", "--ego", "viper1", "--reference", "lead1",
                               "--out", str(tmp_path / "s.csv"), "--run", str(run), "--tree",
                               str(tmp_path / "tree.json")], capsys)
    assert code == 0, err
    view = load_run_view(run)
    assert view.ids == [0, 1, 2] and view.tree is not None
    imported = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1)
    for k, tv in enumerate(view.trajectories):
        np.testing.assert_allclose(tv.features, imported[imported[:, 0] == k, 2:])
        np.testing.assert_array_equal(tv.leaves, tree.apply(tv.features))
    code, _, err = _run_cli(["replay", str(run), "--traj", "0", "--traj", "2", "--out", str(tmp_path / "r.acmi")],
                            capsys)
    assert code == 0, err
    acmi = read_acmi(tmp_path / "r.acmi")
    assert len(acmi.objects) == 4 and acmi.events  # two jets per trajectory, leaf-change messages


def test_run_refused_with_a_tree_using_a_missing_feature(chase_flights, tmp_path, capsys):
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.reward.tree import RewardTree

    F = {n: i for i, n in enumerate(FEATURE_NAMES)}
    RewardTree(FEATURE_NAMES, [F["thrust"], -1, -1], [50.0, np.nan, np.nan], [1, -1, -1], [2, -1, -1],
               [0.0, -1.0, -2.0]).save(str(tmp_path / "thrust.json"))
    src = tmp_path / "s.txt.acmi"
    src.write_text(export(chase_flights[:1], np.random.default_rng(12), throttle=False), encoding="utf-8")
    code, _, err = _run_cli(["import", str(src), "--task", "chase", "--ego", "viper1-0", "--reference", "lead1-0",
                             "--out", str(tmp_path / "s.csv"), "--run", str(tmp_path / "run"), "--tree",
                             str(tmp_path / "thrust.json")], capsys)
    assert code == 2 and "'thrust'" in err and err.count("\n") == 1
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "run").exists()


@pytest.mark.parametrize("task, reference, what", [
    ("land", "runway:1,2,3", "four numbers"),
    ("land", "lead1", "Land measures against a runway"),
    ("chase", "runway:1,2,3,4", "is for the Land task"),
])
def test_reference_errors(task, reference, what, tmp_path, capsys):
    src = tmp_path / "x.txt.acmi"
    src.write_text("FileType=text/acmi/tacview\nFileVersion=2.2\n", encoding="utf-8")
    code, _, err = _run_cli(["import", str(src), "--task", task, "--ego", "a", "--reference", reference,
                             "--out", str(tmp_path / "o.csv")], capsys)
    assert code == 2 and what in err and not (tmp_path / "o.csv").exists()


def test_label_session_opens_on_imported_sorties(chase_flights, tmp_path):
    from jetx.label.session import LabelSession
    from jetx.sorties.acmi import parse_text
    from jetx.sorties.episodes import sorties
    from jetx.sorties.runs import write_sortie_run

    found = sorties(parse_text(export(chase_flights[:3], np.random.default_rng(13), same_pilots=True), "s"),
                    "chase", "viper1", "lead1")
    run = write_sortie_run(tmp_path / "run", "chase", found)
    with LabelSession(run, ["instructor1"], port=0) as session:
        assert "instructor1" in session.urls()["instructor1"]


def test_run_takes_a_tree_fitted_on_a_feature_subset(chase_flights, tmp_path):
    from jetx.sorties.acmi import parse_text
    from jetx.sorties.episodes import sorties
    from jetx.sorties.runs import write_sortie_run
    from jetx.trainer.flight.features import FEATURE_INDEX
    from jetx.trainer.reward.tree import RewardTree
    from jetx.viz.scene.run_view import load_run_view

    names = ["g_force", "dist"]  # a subset, in another order than the 30
    tree = RewardTree(names, [1, 0, -1, -1, -1], [20.0, 3.0, np.nan, np.nan, np.nan], [1, 3, -1, -1, -1],
                      [2, 4, -1, -1, -1], [0.0, -1.0, -5.0, -0.5, -2.0])
    found = sorties(parse_text(export(chase_flights[:2], np.random.default_rng(14), same_pilots=True), "s"),
                    "chase", "viper1", "lead1")
    view = load_run_view(write_sortie_run(tmp_path / "run", "chase", found, tree))
    for s, tv in zip(found, view.trajectories):
        X = s.features[:, [FEATURE_INDEX[n] for n in names]]
        np.testing.assert_array_equal(tv.leaves, tree.apply(X))
        np.testing.assert_allclose(tv.predicted, tree.predict(X))
