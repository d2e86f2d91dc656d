"""Hostile inputs through the real CLI: output paths, failed writes, names that become file names, ids,
sizes and seeds out of bounds, undecodable names.

Every refused case must end with exit code 2, exactly one stderr line ``error: ...``, no traceback, and
the folder it ran in byte for byte as it was (`tree_digest`): no output written, no old output damaged,
no temporary file left behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from jetx.trainer.reward import tabular

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
REPO = Path(__file__).resolve().parent.parent


def tree_digest(folder: Path) -> dict[str, str]:
    """Every file under `folder` (relative path -> SHA-256 of its bytes), folders included as entries."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs:
            out[os.path.relpath(os.path.join(root, name), folder) + "/"] = "dir"
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def refused(run_cli, argv: list, folder: Path) -> str:
    """Run `argv`; assert exit 2, one `error:` line, no traceback and `folder` unchanged; the message."""
    before = tree_digest(folder)
    result = run_cli(argv)
    err = result.err.strip()
    assert result.code == 2, (result.code, result.err[-2000:])
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err[-2000:]
    assert "Traceback" not in result.err + result.out
    assert tree_digest(folder) == before
    return err


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    """A folder with the tiny example files, a fitted tree and an old output to protect."""
    for name in ("tiny_trajectories.csv", "tiny_preferences.csv"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    return tmp_path


def _fit(run_cli, work: Path, out: Path) -> Path:
    run_cli.ok(["fit", "--trajectories", work / "tiny_trajectories.csv", "--preferences",
                work / "tiny_preferences.csv", "--recipe", "paper", "--out", out])
    return out


# -- output paths and failed writes ----------------------------------------------------------------


def test_bad_output_paths_are_one_line_and_write_nothing(run_cli, work):
    tree = _fit(run_cli, work, work / "tree.json")
    (work / "folder.json").mkdir()
    (work / "folder.csv").mkdir()
    (work / "folder.svg").mkdir()
    t, p = work / "tiny_trajectories.csv", work / "tiny_preferences.csv"
    fit = ["fit", "--trajectories", t, "--preferences", p, "--recipe", "paper", "--out"]
    assert "is a folder" in refused(run_cli, fit + [work / "folder.json"], work)
    assert "cannot write" in refused(run_cli, fit + ["/proc/jetx-tree.json"], work)
    assert "no such folder" in refused(run_cli, fit + [work / "nowhere" / "t.json"], work)
    score = ["score", "--tree", tree, "--trajectories", t, "--out"]
    assert "is a folder" in refused(run_cli, score + [work / "folder.csv"], work)
    assert "cannot write" in refused(run_cli, score + ["/proc/jetx-scores.parquet"], work)
    assert "unknown output format" in refused(run_cli, score + [work / "s.xlsx"], work)
    query = ["query", "--trajectories", t, "--n", "2", "--out"]
    msg = refused(run_cli, query + [work / "q.txt"], work)
    assert ".csv, .parquet, .pq" in msg  # the valid suffixes are named
    assert "cannot write" in refused(run_cli, query + ["/proc/jetx-q.csv"], work)
    assert "is a folder" in refused(run_cli, query + [work / "folder.csv"], work)
    assert "is a folder" in refused(run_cli, ["tree", tree, "--out", work / "folder.svg"], work)
    assert "cannot write" in refused(run_cli, ["tree", tree, "--out", "/proc/jetx-tree.dot"], work)


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(run_cli, work, monkeypatch):
    import jetx.fs

    tree = _fit(run_cli, work, work / "tree.json")
    (work / "scores.csv").write_text("old scores\n")
    (work / "tree.dot").write_text("old diagram\n")

    def disk_full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(jetx.fs.os, "fsync", disk_full)  # fails after the data went to the temporary file
    t, p = work / "tiny_trajectories.csv", work / "tiny_preferences.csv"
    for argv in (["fit", "--trajectories", t, "--preferences", p, "--recipe", "paper", "--out", tree],
                 ["score", "--tree", tree, "--trajectories", t, "--out", work / "scores.csv"],
                 ["tree", tree, "--out", work / "tree.dot"],
                 ["query", "--trajectories", t, "--n", "2", "--out", work / "scores.csv"]):
        assert "No space left on device" in refused(run_cli, argv, work)


def test_a_file_size_limit_keeps_the_old_tree_diagram(run_cli, work):
    """A real failed write: RLIMIT_FSIZE below the diagram's size, in a child process."""
    tree = _fit(run_cli, work, work / "tree.json")
    old = b"old diagram, shorter than the new one\n"
    (work / "tree.dot").write_bytes(old)
    limit = len(old) + 10  # reading is not limited; the dot source is larger, so writing it fails

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    before = tree_digest(work)
    proc = subprocess.run([sys.executable, "-m", "jetx.cli", "tree", str(tree), "--out", str(work / "tree.dot")],
                          capture_output=True, text=True, preexec_fn=small_files, cwd=work,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert tree_digest(work) == before


# -- names that become file names ------------------------------------------------------------------


def test_save_trees_names_stay_inside_the_folder(run_cli, tmp_path):
    from jetx.trainer.loop.store import RunStore
    from jetx.viz.scene.sample_run import make_sample_run

    victim = tmp_path / "victim.json"
    victim.write_text("precious\n")
    names = ["../../../escaped", str(victim.with_suffix("")), "a/b", "a_b"]
    run = make_sample_run(tmp_path / "run", n_trajectories=6)
    with RunStore.open(run, readonly=False) as store:
        for name in names:
            for a, b in ((1, 0), (2, 1), (3, 2), (4, 3), (2, 0), (5, 4)):
                store.add_preference(a, b, 1.0, name)
    trees = tmp_path / "out" / "trees"
    run_cli.ok(["experts", run, "--save-trees", trees])
    assert victim.read_text() == "precious\n"
    written = sorted(p.name for p in trees.iterdir())
    assert len(written) == len(names)  # a/b and a_b do not collide
    assert all(not n.startswith(".") and "/" not in n and n.endswith(".json") for n in written)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "run", "victim.json"]


def test_readonly_store_open_quotes_the_path(tmp_path):
    from jetx.sweep.worker import _usable_store  # noqa: the worker's resume check, as a sweep calls it
    from jetx.trainer.loop.store import store_path

    run_dir = tmp_path / "odd #name?mode=rwc%41"
    run_dir.mkdir()
    conn = sqlite3.connect(store_path(run_dir))  # a torn store: an SQLite file without the run's tables
    conn.execute("CREATE TABLE other (x)")
    conn.commit()
    conn.close()
    assert _usable_store(run_dir) is False  # removed as empty, no stray file made by a cut-off URI
    assert sorted(os.listdir(tmp_path)) == [run_dir.name] and os.listdir(run_dir) == []


# -- ids, sizes, seeds -----------------------------------------------------------------------------


def test_ids_are_exact_int64(run_cli, tmp_path):
    big = 2**53
    t = tmp_path / "t.csv"
    t.write_text(f"traj,t,x\n{big + 1},0,1\n{big},0,2\n3,0,1\n")
    p = tmp_path / "p.csv"
    p.write_text(f"a,b,p\n{big + 1},3,1\n{big},3,0\n")
    run_cli.ok(["fit", "--trajectories", t, "--preferences", p, "--recipe", "paper", "--out", tmp_path / "t.json"])
    scores = run_cli.ok(["score", "--tree", tmp_path / "t.json", "--trajectories", t]).out.split()
    assert [int(row.split(",")[0]) for row in scores[1:]] == [3, big, big + 1]  # not merged into one
    cases = {
        f"a,b,p\n1,{2**63},1\n": f"row 1, column 'b': id {2**63} is outside the 64-bit integer range",
        f"a,b,p\n{-2**63 - 1},1,1\n": "row 1, column 'a': id",
        "a,b,p\n3,2.5,1\n": "row 1, column 'b': 2.5 is not an integer id",
        "a,b,p\n3,1e999999999,1\n": "is outside the 64-bit integer range",
        "a,b,p\n3,x,1\n": "row 1, column 'b': x is not an integer id",
        "a,b,p\n3,,1\n": "row 1, column 'b': missing value",
    }
    for text, expect in cases.items():
        p.write_text(text)
        assert expect in refused(run_cli, ["fit", "--trajectories", t, "--preferences", p, "--out",
                                           tmp_path / "x.json"], tmp_path)
    t.write_text(f"traj,t,x\n{2**64},0,1\n")
    assert "column 'traj': id" in refused(run_cli, ["score", "--tree", tmp_path / "t.json", "--trajectories", t],
                                          tmp_path)


def test_parquet_ids_beyond_int64_or_float_precision_are_refused(run_cli, tmp_path):
    t = tmp_path / "t.parquet"
    pq.write_table(pa.table({"traj": pa.array([1, 2], pa.int64()), "t": [0, 0], "x": [1.0, 2.0]}), t)
    p = tmp_path / "p.parquet"
    for col, expect in ((pa.array([2**63, 1], pa.uint64()), "outside the 64-bit integer range"),
                        (pa.array([2.0**60, 1.0]), "stored as a float beyond 2**53")):
        pq.write_table(pa.table({"a": col, "b": pa.array([2, 2], pa.int64()), "p": [1.0, 0.0]}), p)
        assert expect in refused(run_cli, ["fit", "--trajectories", t, "--preferences", p, "--out",
                                           tmp_path / "x.json"], tmp_path)


def test_table_bounds_are_checked_before_reading(run_cli, tmp_path, monkeypatch):
    t = tmp_path / "t.parquet"
    n = 1000
    pq.write_table(pa.table({"traj": np.repeat(np.arange(10), n // 10), "t": np.tile(np.arange(n // 10), 10),
                             "x": np.zeros(n)}), t, row_group_size=100)
    tree = tmp_path / "tree.json"
    tree.write_text(json.dumps({"schema": "jetx.reward_tree", "version": 1, "feature_names": ["x"],
                                "nodes": {"feature": [-1], "threshold": [None], "left": [-1], "right": [-1],
                                          "value": [0.0]}}))

    def no_read(*args, **kwargs):
        raise AssertionError("the table was read before its metadata was checked")

    monkeypatch.setattr(pq, "read_table", no_read)
    score = ["score", "--tree", tree, "--trajectories", t]
    monkeypatch.setattr(tabular, "MAX_TABLE_ROWS", n - 1)
    assert f"{n} rows (at most {n - 1})" in refused(run_cli, score, tmp_path)
    monkeypatch.setattr(tabular, "MAX_TABLE_ROWS", 10**9)
    monkeypatch.setattr(tabular, "MAX_PARQUET_ROW_GROUPS", 9)
    assert "10 Parquet row groups (at most 9)" in refused(run_cli, score, tmp_path)
    monkeypatch.setattr(tabular, "MAX_PARQUET_ROW_GROUPS", 10**6)
    monkeypatch.setattr(tabular, "MAX_TABLE_BYTES", 100)
    assert "once uncompressed (at most 100)" in refused(run_cli, score, tmp_path)
    c = tmp_path / "t.csv"
    c.write_text("traj,t,x\n" + "".join(f"1,{i},0\n" for i in range(50)))
    monkeypatch.setattr(tabular, "MAX_TABLE_BYTES", 10**9)
    monkeypatch.setattr(tabular, "MAX_TABLE_ROWS", 20)
    assert "more than 20 rows" in refused(run_cli, ["score", "--tree", tree, "--trajectories", c], tmp_path)


def test_seeds_out_of_range_are_one_line(run_cli, work):
    t = work / "tiny_trajectories.csv"
    for seed in ("-1", str(2**32), str(2**64)):
        assert "--seed" in refused(run_cli, ["query", "--trajectories", t, "--seed", seed], work)
    from jetx.commands.query import query_files
    from jetx.errors import JetxError

    with pytest.raises(JetxError, match="0..4294967295"):
        query_files(t, seed=-1)


# -- names that are too long, undecodable or not text ---------------------------------------------


def test_feature_names_long_latin1_or_surrogate(run_cli, work):
    t, p = work / "tiny_trajectories.csv", work / "tiny_preferences.csv"
    long_csv = work / "long.csv"
    lines = t.read_text().splitlines()
    long_csv.write_text("\n".join([lines[0].replace("speed", "s" * 16384)] + lines[1:]) + "\n")
    fit = ["fit", "--preferences", p, "--out", work / "x.json", "--trajectories"]
    assert "a feature name of 16384 characters (at most 256)" in refused(run_cli, fit + [long_csv], work)
    latin = work / "latin.csv"
    latin.write_bytes(t.read_bytes().replace(b"speed", b"sp\xe9ed", 1))
    assert "column names are not UTF-8" in refused(run_cli, fit + [latin], work)
    tree = _fit(run_cli, work, work / "tree.json")
    data = json.loads(tree.read_text())
    for name, expect in (("s" * 16384, "16384 characters"), ("\ud800", "lone surrogate")):
        data["feature_names"][-1] = name
        bad = work / "bad.json"
        bad.write_text(json.dumps(data))  # json writes the lone surrogate as the escape \ud800
        assert expect in refused(run_cli, ["tree", bad, "--out", work / "bad.svg"], work)
        bad.unlink()
    surrogate = os.fsdecode(b"\xff")
    assert "no feature column" in refused(run_cli, fit + [t, "--features", surrogate], work)


def test_dot_errors_are_one_line_without_dot_stderr(run_cli, work, monkeypatch):
    import graphviz

    tree = _fit(run_cli, work, work / "tree.json")

    def failing_pipe(self, format=None, quiet=False, **kwargs):  # what graphviz does when dot fails
        if not quiet:
            sys.stderr.write("Error: <stdin>: syntax error in line 6\n")
        raise graphviz.CalledProcessError(1, ["dot"], stderr=b"Error: <stdin>: syntax error in line 6\nmore\n")

    monkeypatch.setattr(graphviz.Digraph, "pipe", failing_pipe)
    msg = refused(run_cli, ["tree", tree, "--out", work / "t.svg"], work)
    assert msg == "error: dot failed to render the tree: Error: <stdin>: syntax error in line 6"


def test_feature_lists_given_as_names_are_not_split_on_commas():
    from jetx.viz.report_data import parse_features

    # The report's default partition features come as a list of names; a name may hold a comma.
    assert parse_features(["dist,alt", "x"], ["dist,alt", "x"]) == ["dist,alt", "x"]
    assert parse_features("dist,x", ["dist", "x"]) == ["dist", "x"]  # --features text is split


def test_undecodable_run_folder_names_with_a_strict_utf8_stdout(tmp_path):
    from jetx.viz.scene.sample_run import make_sample_run

    runs = tmp_path / "runs"
    runs.mkdir()
    run = make_sample_run(os.fsdecode(os.fsencode(runs) + b"/bad\xff\x1b[31m#?%41"), n_trajectories=12)
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONIOENCODING": "utf-8:strict"}
    shown = {}
    for argv in (["runs", str(runs)], ["explain", str(run)]):
        proc = subprocess.run([sys.executable, "-m", "jetx.cli", *argv], capture_output=True, env=env, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
        shown[argv[0]] = proc.stdout.decode("utf-8")  # valid UTF-8
        assert "\x1b" not in shown[argv[0]] and b"Traceback" not in proc.stderr
    assert "bad\\udcff\\x1b[31m#?%41" in shown["runs"]  # the name, with its bytes made visible
    before = tree_digest(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "jetx.cli", "explain", str(run / "nothing.json")],
                          capture_output=True, env=env, cwd=tmp_path)
    err = proc.stderr.decode("utf-8")
    assert proc.returncode == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert tree_digest(tmp_path) == before
