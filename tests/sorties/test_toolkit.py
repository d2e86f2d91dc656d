"""A recording without Throttle through the whole toolkit: import -> fit -> score -> explain -> verify -> report,
the instructors' answers in the run fitted, and a tree that reads the missing thrust refused by name."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from exporter import export  # noqa: E402
from test_acmi_edges import _run_cli  # noqa: E402


def _prefs(flights, path: Path) -> None:
    """Every pair ordered by the flights' oracle returns: an instructor's answers."""
    ret = [f.oracle_return for f in flights]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["a", "b", "p"])
        w.writerows([a, b, float(ret[a] > ret[b])] for a in range(len(ret)) for b in range(a + 1, len(ret)))


def test_recording_without_throttle_through_the_toolkit(chase_flights, tmp_path, capsys):
    from jetx.sorties.grading import grade
    from jetx.sorties.tables import import_sorties
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.loop.store import RunStore
    from jetx.trainer.reward.fit import fit_reward_tree
    from jetx.trainer.reward.tabular import PreferenceTable
    from jetx.trainer.reward.tree import RewardTree

    flights = chase_flights[:6]
    src = tmp_path / "s.txt.acmi"
    src.write_text(export(flights, np.random.default_rng(21), throttle=False, same_pilots=True), encoding="utf-8")
    table, prefs, run = tmp_path / "s.csv", tmp_path / "prefs.csv", tmp_path / "run"
    _prefs(flights, prefs)
    code, _, err = _run_cli(["import", str(src), "--task", "chase", "--ego", "viper1", "--reference", "lead1",
                             "--out", str(table), "--run", str(run)], capsys)
    assert code == 0 and "thrust, delta_thrust: NaN" in err, err

    # fit's default selection leaves the empty columns out with one note; asked for, one is refused
    tree_path = tmp_path / "tree.json"
    code, out, err = _run_cli(["fit", "--trajectories", str(table), "--preferences", str(prefs), "--out",
                               str(tree_path), "--recipe", "paper"], capsys)
    assert code == 0, err
    assert "note: " in err and "'thrust', 'delta_thrust' have no values" in err
    tree = RewardTree.load(str(tree_path))
    assert "thrust" not in tree.feature_names and len(tree.feature_names) == len(FEATURE_NAMES) - 2
    code, _, err = _run_cli(["fit", "--trajectories", str(table), "--preferences", str(prefs), "--out",
                             str(tmp_path / "x.json"), "--features", "dist,thrust"], capsys)
    assert code == 2 and "'thrust' has no values" in err and err.count("\n") == 1
    code, out, err = _run_cli(["query", "--trajectories", str(table), "--preferences", str(prefs), "--n", "1",
                               "--recipe", "paper", "--strategy", "disagreement"], capsys)
    assert code == 0 and out.startswith("a,b,why") and "note: " in err and "'thrust'" in err, err

    # a tree over all 30 features (the run's answers fitted: thrust is all NaN there) scores the table,
    # since it never reads thrust; its returns are what grading the recording gives
    with RunStore.open(run) as store:
        X, traj = store.features()
    a, b = np.triu_indices(len(flights), 1)
    ret = np.array([f.oracle_return for f in flights])
    tree30 = fit_reward_tree(X, traj, PreferenceTable(a, b, (ret[a] > ret[b]).astype(float), [""] * len(a)),
                             "paper", feature_names=FEATURE_NAMES)
    assert "thrust" in tree30.feature_names and "thrust" not in tree30.input_features()
    tree30.save(str(tmp_path / "tree30.json"))
    found = import_sorties([src], "chase", "viper1", "lead1").sorties
    for path, t in ((tree_path, tree), (tmp_path / "tree30.json", tree30)):
        code, out, err = _run_cli(["score", "--tree", str(path), "--trajectories", str(table)], capsys)
        assert code == 0, err
        returns = np.loadtxt(out.splitlines()[1:], delimiter=",")[:, 1]
        assert np.all(np.isfinite(returns)) and len(returns) == len(flights)
        np.testing.assert_allclose(returns, [grade(t, s, k).ret for k, s in enumerate(found)], rtol=1e-9)

    # explain: summary, a trajectory's story, a step's counterfactuals; verify a region
    base = ["--trajectories", str(table), "--preferences", str(prefs)]
    code, out, err = _run_cli(["explain", str(tree_path), *base, "--traj", "0"], capsys)
    assert code == 0 and out.startswith("trajectory 0 (20 steps)") and "nan" not in out, err
    code, out, err = _run_cli(["explain", str(tree_path), *base, "--traj", "0", "--t", "3", "--counterfactual"],
                              capsys)
    assert code == 0 and "counterfactuals" in out and "nan" not in out, err
    name = tree.used_features()[0]
    code, out, err = _run_cli(["verify", str(tmp_path / "tree30.json"), f"{name} < 1", *base], capsys)
    assert code == 0 and "training timesteps in the region" in out, err

    # a tree that splits on thrust: one line naming the feature and the file, for every reader
    F = FEATURE_NAMES.index("thrust")
    RewardTree(FEATURE_NAMES, [F, -1, -1], [50.0, np.nan, np.nan], [1, -1, -1], [2, -1, -1],
               [0.0, -1.0, -2.0]).save(str(tmp_path / "thrust.json"))
    for argv in (["score", "--tree", str(tmp_path / "thrust.json"), "--trajectories", str(table)],
                 ["explain", str(tmp_path / "thrust.json"), "--trajectories", str(table), "--traj", "0"],
                 ["verify", str(tmp_path / "thrust.json"), "dist < 3", "--trajectories", str(table)]):
        code, _, err = _run_cli(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and "'thrust'" in err and str(table) in err, err

    # instructors' answers stored in the run (as `jetx label` stores them) are fitted into their tree,
    # which then colours a report of the set
    with RunStore.open(run, readonly=False) as store:
        for i, j in zip(a.tolist(), b.tolist()):
            store.add_preference(i, j, float(ret[i] > ret[j]), "instructor1")
    code, out, err = _run_cli(["experts", str(run), "--save-trees", str(tmp_path / "trees")], capsys)
    assert code == 0 and "instructor1" in out, err
    learnt = RewardTree.load(str(tmp_path / "trees" / "instructor1.json"))
    assert learnt.n_leaves >= 2 and "thrust" not in learnt.input_features()
    rerun = tmp_path / "run2"
    code, _, err = _run_cli(["import", str(src), "--task", "chase", "--ego", "viper1", "--reference", "lead1",
                             "--out", str(tmp_path / "s2.csv"), "--run", str(rerun), "--tree",
                             str(tmp_path / "trees" / "instructor1.json")], capsys)
    assert code == 0, err
    code, out, err = _run_cli(["report", str(rerun), "--out", str(tmp_path / "report.html")], capsys)
    assert code == 0 and (tmp_path / "report.html").stat().st_size > 0, err
    code, out, err = _run_cli(["explain", str(rerun), "--traj", "1"], capsys)
    assert code == 0 and "oracle return" in out, err
