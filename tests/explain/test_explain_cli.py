"""`jetx explain` end to end on a small run store built here, with a text snapshot.

The snapshot (tests/snapshots/explain_run.txt) is the text of every kind of explanation of the fixture run.
After an intended change of the text, regenerate it with `JETX_UPDATE_SNAPSHOTS=1 pytest tests/explain/test_explain_cli.py`
and review the diff.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import explain_fixture as fx
from jetx.cli import main

SNAPSHOT = Path(__file__).parents[1] / "snapshots" / "explain_run.txt"
COMMANDS = [
    ["run"],
    ["run", "--leaf", "3"],
    ["run", "--compare", "3", "5"],
    ["run", "--traj", "10"],
    ["run", "--traj", "10", "--t", "3", "--counterfactual"],
    ["run", "--update", "1", "--leaf", "1"],
]


@pytest.fixture
def run_dir(tmp_path, monkeypatch):
    fx.build_run(tmp_path / "run")
    fx.build_run(tmp_path / "nnrun", nn=True)
    monkeypatch.chdir(tmp_path)  # headers then name the run 'run', the same on every machine
    return tmp_path


def test_text_snapshot(run_dir, run_cli):
    parts = []
    for args in COMMANDS:
        code, out, err = run_cli(["explain", *args])
        assert code == 0 and err == "", (args, err)
        parts.append(f"$ jetx explain {' '.join(args)}\n{out}")
    text = "\n".join(parts)
    if os.environ.get("JETX_UPDATE_SNAPSHOTS"):
        SNAPSHOT.parent.mkdir(exist_ok=True)
        SNAPSHOT.write_text(text, encoding="utf-8")
    assert SNAPSHOT.exists(), f"missing {SNAPSHOT}: run with JETX_UPDATE_SNAPSHOTS=1 once and review it"
    assert text == SNAPSHOT.read_text(encoding="utf-8")


def test_json_output_matches_the_library(run_dir, run_cli):
    from jetx.explain import load_run_source, story

    code, out, _ = run_cli(["explain", "run", "--traj", "12", "--json"])
    assert code == 0
    d = json.loads(out)
    expect = story(load_run_source("run"), 12).to_dict()
    assert d["segments"] == expect["segments"] and d["predicted_return"] == 3.5
    assert [s["leaf"] for s in d["segments"]] == [1, 5]
    code, out, _ = run_cli(["explain", "run", "--compare", "1", "2", "--json"])
    assert json.loads(out)["won"] == {"1": 0, "2": 3, "tie": 0}
    code, out, _ = run_cli(["explain", "run", "--leaf", "1", "--markdown"])
    assert out.startswith("### Leaf 1 of 5: reward +1.00") and "| 10 | 1 | 33.3% |" in out


@pytest.mark.parametrize("args, message", [
    (["run", "--traj", "99"], "error: trajectory 99 does not exist in run: valid trajectories are 10..12, 20"),
    (["run", "--leaf", "0"], "error: leaf 0 does not exist in run: valid leaves are 1..5"),
    (["run", "--update", "3"], "error: update 3 does not exist in run: valid updates are 1..2"),
    (["run", "--compare", "1", "9"], "error: leaf 9 does not exist in run: valid leaves are 1..5"),
    (["run", "--traj", "10", "--t", "7"], "error: timestep 7 does not exist in trajectory 10: valid timesteps are 0..3"),
    (["run", "--t", "3"], "error: --t needs --traj"),
    (["run", "--traj", "10", "--counterfactual"], "error: --counterfactual needs --traj and --t"),
    (["run", "--json", "--markdown"], "error: choose one of --json and --markdown"),
    (["nnrun"], "error: nnrun: update 1 is a 'nn' model, which has no rules to explain"),
    (["missing"], "error: missing: no such run folder or tree JSON"),
    (["run", "--trajectories", "T.csv"], "error: run is a run: --trajectories/--preferences only go with a tree JSON"),
    (["run", "--task", "loop"], "error: unknown task 'loop'; tasks are: follow, chase, land"),
])
def test_bad_input_is_one_line_and_exit_2(run_dir, run_cli, args, message):
    code, out, err = run_cli(["explain", *args])
    assert code == 2 and out == ""
    assert err.startswith(message) and err.count("\n") == 1, err


def test_tree_json_target(run_dir, run_cli):
    fx.make_tree().save("tree.json")
    code, out, _ = run_cli(["explain", "tree.json", "--leaf", "3"])
    assert code == 0 and "sum of contributions +3.00 = leaf reward +3.00" in out
    code, _, err = run_cli(["explain", "tree.json", "--traj", "10"])
    assert code == 2 and "pass --trajectories" in err


def _write_files(folder: Path, shuffle: bool = True) -> None:
    """The fixture as `jetx fit` inputs: T.csv (rows shuffled, an oracle_reward and a text column), P.csv."""
    import numpy as np

    rows = [(i, t, *r, fx.ORACLE[i][t]) for i in fx.ROWS for t, r in enumerate(fx.ROWS[i])]
    if shuffle:
        rows = [rows[k] for k in np.random.default_rng(0).permutation(len(rows))]
    lines = ["traj,t,task,alt,dist,speed,oracle_reward"]
    lines += [f"{i},{t},chase,{a},{d},{s},{o}" for i, t, a, d, s, o in rows]
    (folder / "T.csv").write_text("\n".join(lines) + "\n")
    (folder / "P.csv").write_text("a,b,p,annotator\n" + "".join(f"{a},{b},{p},{w}\n" for a, b, p, w in fx.PREFS))


def test_tree_json_with_fit_inputs(run_dir, run_cli):
    _write_files(run_dir)
    fx.make_tree().save("tree.json")
    files = ["--trajectories", "T.csv", "--preferences", "P.csv"]
    code, out, err = run_cli(["explain", "tree.json", *files, "--traj", "10"])
    assert code == 0, err
    _, from_run, _ = run_cli(["explain", "run", "--traj", "10"])
    # the same story (oracle rewards from the oracle_reward column) with the tree JSON's header
    assert out.splitlines()[2:] == from_run.splitlines()[2:] and out.splitlines()[1] == "[tree.json]"
    code, out, _ = run_cli(["explain", "tree.json", *files, "--compare", "3", "5", "--json"])
    d = json.loads(out)
    assert d["won"] == {"3": 4, "5": 0, "tie": 1} and [r["id"] for r in d["preferences"]] == [1, 2, 3, 6, 7]
    assert d["preferences"][-1]["annotator"] == "alice"
    code, out, _ = run_cli(["explain", "tree.json", *files, "--task", "chase"])
    assert code == 0 and "possible causal confusion): speed" in out and "correlation 0.801" in out


def test_tree_json_finds_the_inputs_jetx_fit_recorded(run_dir, run_cli):
    sub = run_dir / "fit"
    sub.mkdir()
    _write_files(sub)
    tree = fx.make_tree()
    tree.fit_info["inputs"] = {"trajectories": "T.csv", "preferences": "P.csv"}
    tree.save(str(sub / "tree.json"))
    code, out, err = run_cli(["explain", "fit/tree.json", "--traj", "12"])  # run from the parent folder
    assert code == 0, err
    assert "t=2-4  leaf 5" in out and "note: trajectories read from fit/T.csv" in out


def test_jetx_fit_output_is_explained_exactly(run_dir, capsys, run_cli):
    _write_files(run_dir, shuffle=False)
    for recipe in ("paper", "jetx"):
        with pytest.raises(SystemExit) as exc:
            main(["fit", "--trajectories", "T.csv", "--preferences", "P.csv", "--out", f"{recipe}.json",
                  "--features", "alt,dist,speed", "--recipe", recipe])
        assert exc.value.code in (0, None)
    capsys.readouterr()
    from jetx.explain import leaf_trace, load_source
    from jetx.trainer.reward.tree import RewardTree

    n = RewardTree.load("paper.json").n_leaves
    for leaf in range(1, n + 1):
        code, out, err = run_cli(["explain", "paper.json", "--leaf", str(leaf), "--json"])
        assert code == 0, err
        d = json.loads(out)
        assert abs(d["residual"]) < 1e-9 and d["n_trajectories"] >= 1
    src = load_source("paper.json")  # inputs found through fit_info
    assert src.has_data and len(src.prefs) == len(fx.PREFS)
    assert leaf_trace(src, 1).contribution_sum == pytest.approx(src.tree.leaf_reward(1))
    # the jetx recipe's rewards are fitted to the preferences: the trace says so and claims no sum
    code, out, err = run_cli(["explain", "jetx.json", "--leaf", "1"])
    assert code == 0, err
    assert "fitted jointly to the preferences" in out and "residual" not in out


@pytest.mark.parametrize("content, message", [
    ("traj,t,alt,dist\n10,0,1,2\n", "T.csv: no feature column(s) 'speed'"),
    ("traj,t,alt,dist,speed\n10,0,1,2,x\n", "T.csv row 1, column 'speed'"),
])
def test_bad_trajectory_files(run_dir, run_cli, content, message):
    (run_dir / "T.csv").write_text(content)
    fx.make_tree().save("tree.json")
    code, _, err = run_cli(["explain", "tree.json", "--trajectories", "T.csv"])
    assert code == 2 and message in err and err.count("\n") == 1, err
