"""Bad input to every command: generated bad files, damaged run stores and out-of-range options.

Each case must end with exit code 2 and exactly one line ``error: ...`` on stderr, no traceback, and leave
everything already saved (the run store, the input files) byte for byte as it was. Generated cases (seeded
mutations of a valid tree JSON) may happen to stay valid: they must then succeed, still without a traceback.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from jetx.trainer.reward.tree import SCHEMA_VERSION
from jetx.viz.scene.sample_run import make_sample_run

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TRAJ_CSV = str(EXAMPLES / "tiny_trajectories.csv")
PREF_CSV = str(EXAMPLES / "tiny_preferences.csv")

# How a run store gets damaged: SQL run on a copy of a good run.
DAMAGES = {
    "schema_version_word": "UPDATE meta SET value = 'one' WHERE key = 'schema_version'",
    "schema_version_future": "UPDATE meta SET value = '99' WHERE key = 'schema_version'",
    "config_not_json": "UPDATE meta SET value = '{not json' WHERE key = 'config'",
    "config_not_object": "UPDATE meta SET value = '[1, 2]' WHERE key = 'config'",
    "features_blob": "UPDATE trajectories SET features = x'00112233' WHERE id = 1",
    "states_pickle": "UPDATE trajectories SET states = x'934e554d5059010076007b276465736372273a20277c4f272c2027666f727472616e5f6f72646572273a2046616c73652c20277368617065273a2028312c292c207d20202020202020202020202020202020202020202020202020202020202020202020202020202020202020202020202020202020200a' WHERE id = 0",
    "features_truncated": "UPDATE trajectories SET features = substr(features, 1, length(features) - 8) WHERE id = 2",
    "preference_dangling": "INSERT INTO preferences(a, b, p, annotator, created) VALUES (999, 1, 1.0, 'x', 0)",
    "schema_other": "UPDATE meta SET value = 'something.else' WHERE key = 'schema'",
}


def _digest(paths: list[Path]) -> dict[str, str]:
    out = {}
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for p in files:
            if p.name.endswith(("-shm", "-wal")):
                continue
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _assert_one_error_line(args, code, err):
    lines = err.strip().splitlines()
    assert code == 2, (args, code, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, err[-2000:])
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    return make_sample_run(tmp_path_factory.mktemp("fuzz") / "run", "chase", n_trajectories=8, seed=2)


@pytest.fixture(scope="module")
def damaged_runs(good_run, tmp_path_factory):
    root = tmp_path_factory.mktemp("damaged")
    out = {}
    for name, sql in DAMAGES.items():
        d = root / name
        shutil.copytree(good_run, d)
        con = sqlite3.connect(d / "run.sqlite")
        con.execute("PRAGMA foreign_keys = OFF")
        con.execute(sql)
        con.commit()
        con.close()
        out[name] = d
    (root / "dir_store" / "run.sqlite").mkdir(parents=True)
    out["dir_store"] = root / "dir_store"
    (root / "text_store").mkdir()
    (root / "text_store" / "run.sqlite").write_text("not sqlite")
    out["text_store"] = root / "text_store"
    return out


def _store_commands(run: Path, tmp: Path) -> list[list[str]]:
    r = str(run)
    return [["explain", r], ["explain", r, "--traj", "1"], ["tree", r], ["report", r, "--out", str(tmp / "r.html")],
            ["replay", r, "--traj", "1", "--out", str(tmp / "x.acmi")], ["eval", r, "--rollouts", "1"],
            ["experts", r], ["view", r, "--port", "0"], ["label", r, "--annotator", "alice", "--port", "0"],
            ["train", "--resume", r]]


def test_damaged_stores_are_refused_and_left_alone(damaged_runs, tmp_path, run_cli):
    for name, run in damaged_runs.items():
        before = _digest([run])
        for args in _store_commands(run, tmp_path):
            code, _, err = run_cli(args)
            _assert_one_error_line(args, code, err)
        assert _digest([run]) == before, name


def _tree_dict() -> dict:
    return {"schema": "jetx.reward_tree", "version": 1, "feature_names": ["dist", "alt"],
            "nodes": {"feature": [0, -1, 1, -1, -1], "threshold": [20.0, None, 50.0, None, None],
                      "left": [1, -1, 3, -1, -1], "right": [2, -1, 4, -1, -1],
                      "value": [0.0, 1.0, 0.0, -1.0, 0.5], "leaf_id": [0, 1, 0, 2, 3]}}


def _bad_trees() -> dict[str, bytes]:
    t = _tree_dict
    cases: dict[str, object] = {}
    d = t(); d["version"] = 0; cases["version_0"] = d
    d = t(); d["version"] = "1"; cases["version_string"] = d
    d = t(); d["version"] = True; cases["version_bool"] = d
    d = t(); d["version"] = SCHEMA_VERSION + 1; cases["version_future"] = d
    lin = {"feature": [[-1]] * 5, "slope": [[0.0]] * 5, "centre": [[0.0]] * 5, "low": [[0.0]] * 5, "high": [[0.0]] * 5}
    d = t(); d["version"] = 2; d["linear"] = {**lin, "feature": [[0], [-1], [-1], [-1], [-1]],
                                             "slope": [[1.0], [0.0], [0.0], [0.0], [0.0]]}
    cases["linear_internal_node"] = d
    d = t(); d["version"] = 2; d["linear"] = {**lin, "slope": [[0.0]] * 4}; cases["linear_short"] = d
    d = t(); d["version"] = 2; d["linear"] = {**lin, "feature": [[-1], [7], [-1], [-1], [-1]],
                                             "slope": [[0.0], [1.0], [0.0], [0.0], [0.0]]}
    cases["linear_feature_index"] = d
    d = t(); d["nodes"]["left"][2] = 2; cases["self_cycle"] = d
    d = t(); d["nodes"] = {"feature": [0, -1, -1, 0, -1], "threshold": [0.5, None, None, 0.1, None],
                           "left": [1, -1, -1, 3, -1], "right": [2, -1, -1, 4, -1], "value": [0, 1, 2, 0, 3]}
    cases["unreachable_cycle"] = d
    d = t(); d["nodes"]["leaf_id"] = [0, 2, 0, 1, 3]; cases["leaf_numbering"] = d
    d = t(); d["nodes"]["feature"][0] = 5; cases["feature_index"] = d
    d = t(); d["nodes"]["feature"][0] = "0"; cases["feature_string"] = d
    d = t(); d["nodes"]["value"][1] = "high"; cases["value_string"] = d
    d = t(); d["nodes"]["threshold"][0] = None; cases["threshold_missing"] = d
    d = t(); d["nodes"]["left"] = [1, -1]; cases["short_column"] = d
    d = t(); d["feature_names"] = ["dist", "dist"]; cases["duplicate_names"] = d
    d = t(); d["feature_names"] = "dist"; cases["names_string"] = d
    d = t(); d["provenance"] = {"9": {"traj": [1], "n_steps": [1], "g": [0.0]}}; cases["provenance_leaf"] = d
    d = t(); d["provenance"] = {"1": {"traj": [1, 2], "n_steps": [1], "g": [0.0]}}; cases["provenance_lengths"] = d
    d = t(); del d["nodes"]["value"]; cases["no_values"] = d
    cases["list"] = [1, 2, 3]
    out = {k: json.dumps(v).encode() for k, v in cases.items()}
    out["not_utf8"] = b"\xff\xfe{\x00"
    out["deep"] = b"[" * 100_000 + b"]" * 100_000
    out["truncated"] = json.dumps(_tree_dict()).encode()[:-7]
    out["empty"] = b""
    return out


def _tree_commands(path: Path, tmp: Path) -> list[list[str]]:
    p = str(path)
    return [["tree", p], ["score", "--tree", p, "--trajectories", TRAJ_CSV],
            ["explain", p, "--trajectories", TRAJ_CSV, "--preferences", PREF_CSV]]


def test_bad_tree_files_are_refused(tmp_path, run_cli):
    for name, data in _bad_trees().items():
        path = tmp_path / f"{name}.json"
        path.write_bytes(data)
        for args in _tree_commands(path, tmp_path):
            code, _, err = run_cli(args)
            _assert_one_error_line(args, code, err)
        assert path.read_bytes() == data


def test_generated_tree_mutations_never_trace_back(tmp_path, run_cli):
    rng = np.random.default_rng(17)
    junk = [None, -1, 0, 7, 10**30, -2.5, "x", [], {}, True, 1e308]
    for k in range(40):
        d = _tree_dict()
        for _ in range(int(rng.integers(1, 4))):
            col = str(rng.choice(["feature", "threshold", "left", "right", "value", "leaf_id"]))
            d["nodes"][col][int(rng.integers(0, 5))] = junk[int(rng.integers(0, len(junk)))]
        text = json.dumps(d)
        if k % 5 == 4:  # and some cut short
            text = text[: int(rng.integers(1, len(text)))]
        path = tmp_path / f"m{k}.json"
        path.write_text(text)
        code, _, err = run_cli(["score", "--tree", str(path), "--trajectories", TRAJ_CSV])
        assert "Traceback" not in err, (text, err)
        if code != 0:
            _assert_one_error_line(text, code, err)


def test_out_of_range_options_are_refused_with_their_range(good_run, tmp_path, run_cli):
    r = str(good_run)
    tree = tmp_path / "t.json"
    tree.write_text(json.dumps(_tree_dict()))
    before = _digest([good_run, tree])
    cases = [
        (["train", "--episodes", "0"], "--episodes"), (["train", "--episodes", "99999999999999999999999"], "100000"),
        (["train", "--episodes", "1e20"], "--episodes"), (["train", "--prefs", "-1"], "--prefs"),
        (["train", "--seed", "-1"], "--seed"), (["train", "--seed", str(2**32)], "--seed"),
        (["train", "--max-leaves", "0"], "--max-leaves"), (["train", "--task", "nope", "--run", str(tmp_path / "n")], "task"),
        (["train", "--run", str(tree), "--episodes", "2", "--prefs", "1"], "file"),
        (["train", "--run", str(tree / "sub"), "--episodes", "2", "--prefs", "1"], "file"),
        (["eval", r, "--rollouts", "0"], "--rollouts"), (["eval", r, "--rollouts", "1e20"], "--rollouts"),
        (["eval", r, "--rollouts", "100001"], "100000"),
        (["fit", "--trajectories", TRAJ_CSV, "--preferences", PREF_CSV, "--out", str(tmp_path / "o.json"),
          "--max-leaves", "1e20"], "--max-leaves"),
        (["fit", "--trajectories", TRAJ_CSV, "--preferences", PREF_CSV, "--out", str(tmp_path / "o.json"),
          "--max-leaves", "100000000000000000000"], "--max-leaves"),
        (["replay", r, "--traj", "1", "--rate", "nan", "--out", str(tmp_path / "x.acmi")], "--rate"),
        (["replay", r, "--traj", "1", "--rate", "0", "--out", str(tmp_path / "x.acmi")], "--rate"),
        (["replay", r, "--traj", "1", "--rate", "inf", "--out", str(tmp_path / "x.acmi")], "--rate"),
        (["replay", r, "--traj", "1", "--rate", "-3", "--out", str(tmp_path / "x.rrd")], "--rate"),
        (["view", r, "--port", "70000"], "--port"), (["view", r, "--port", "-1"], "--port"),
        (["view", r, "--host", "no.such.host.invalid", "--port", "0"], "unknown host"),
        (["label", r, "--annotator", "a", "--port", "70000"], "--port"),
        (["label", r, "--annotator", "a", "--budget", "0"], "--budget"),
        (["report", r, "--out", str(tmp_path / "r.html"), "--window", "0"], "--window"),
        (["explain", r, "--leaf", "0"], "valid leaves are"), (["explain", r, "--max-changes", "0"], "--max-changes"),
        (["pretrain", "--task", "chase", "--transitions", "0"], "--transitions"),
        (["pretrain", "--task", "chase", "--batch", "0"], "--batch"),
        (["fly", "--seed", "-1"], "--seed"), (["demo", "--seed", str(2**32)], "--seed"),
        (["sweep-report", str(tmp_path), "--window", "0"], "--window"),
        (["score", "--tree", str(tree), "--trajectories", TRAJ_CSV, "--out", str(tmp_path / "x.xlsx")], "xlsx"),
        (["fly", "--bogus"], "--bogus"), (["fit"], "--trajectories"), (["eval"], "RUN"),
        (["nosuchcommand"], "nosuchcommand"),
    ]
    for args, named in cases:
        code, _, err = run_cli(args)
        _assert_one_error_line(args, code, err)
        assert named.lower() in err.lower(), (args, err)
    assert _digest([good_run, tree]) == before
    assert not (tmp_path / "x.xlsx").exists() and not (tmp_path / "n").exists()
