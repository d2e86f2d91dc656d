"""Atomic outputs, safe file names and read-only SQLite URIs (jetx/fs.py)."""

from __future__ import annotations

import os
import re
import sqlite3
import subprocess
import sys

import pytest

from jetx import fs
from jetx.errors import JetxError


def test_atomic_write_replaces_and_keeps_mode(tmp_path):
    out = tmp_path / "tree.json"
    out.write_text("old")
    os.chmod(out, 0o640)
    fs.write_text_atomic(out, "new")
    assert out.read_text() == "new"
    assert os.stat(out).st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tree.json"]


def test_failed_write_leaves_old_file_and_no_temporary(tmp_path):
    out = tmp_path / "report.html"
    out.write_text("the old report")
    with pytest.raises(RuntimeError):
        with fs.atomic_output(out) as tmp:
            tmp.write_text("half a rep")
            raise RuntimeError("writer died")
    assert out.read_text() == "the old report"
    assert [p.name for p in tmp_path.iterdir()] == ["report.html"]


def test_file_size_limit_leaves_old_file_intact(tmp_path):
    out = tmp_path / "scores.csv"
    out.write_text("traj,return\n1,2.0\n")
    code = ("import resource, sys; from jetx import fs; from jetx.errors import JetxError\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))\n"
            "import signal; signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "try:\n    fs.write_text_atomic(sys.argv[1], 'x' * 100000)\n"
            "except JetxError as e:\n    print('error:', e); sys.exit(2)\n")
    proc = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "scores.csv" in proc.stdout and "Traceback" not in proc.stderr
    assert out.read_text() == "traj,return\n1,2.0\n"
    assert [p.name for p in tmp_path.iterdir()] == ["scores.csv"]


def test_output_into_a_folder_or_a_missing_folder_is_one_clear_error(tmp_path):
    with pytest.raises(JetxError, match="is a folder"):
        fs.write_text_atomic(tmp_path, "x")
    with pytest.raises(JetxError, match="no such folder"):
        fs.write_text_atomic(tmp_path / "missing" / "x.json", "x")


@pytest.mark.parametrize("name", ["/etc/passwd", "../../../x", "..", ".", "", ".hidden", "a/b", "a_b",
                                  "x" * 5000, "caf\u00e9", "nul\x00byte", "\udcff", "C:\\win", "ok-name.1"])
def test_safe_filename_has_no_separator_no_dot_start_and_is_bounded(name):
    out = fs.safe_filename(name, ".json")
    stem = out[: -len(".json")]
    assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]*", stem), out
    assert len(stem) <= fs.MAX_FILENAME_CHARS
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,79}", name):
        assert stem == name  # a name that is already safe is kept as it is


def test_safe_filenames_of_different_names_differ():
    names = ["a/b", "a_b", "a:b", "x" * 200, "x" * 201, "\u00e9", "\u00e8"]
    assert len({fs.safe_filename(n) for n in names}) == len(names)


def test_inside_refuses_paths_that_leave_the_folder(tmp_path):
    (tmp_path / "out").mkdir()
    assert fs.inside(tmp_path / "out", tmp_path / "out" / "a.json") == (tmp_path / "out" / "a.json").resolve()
    with pytest.raises(JetxError, match="outside"):
        fs.inside(tmp_path / "out", tmp_path / "out" / ".." / "a.json")
    os.symlink(tmp_path, tmp_path / "out" / "link")
    with pytest.raises(JetxError, match="outside"):
        fs.inside(tmp_path / "out", tmp_path / "out" / "link" / "a.json")


@pytest.mark.parametrize("folder", ["a#b", "q?mode=rw", "pct%41%2F", "sp ace", "semi;colon", "\udcffbytes"])
def test_readonly_uri_opens_exactly_that_file(tmp_path, folder):
    where = tmp_path / folder
    where.mkdir()
    db = where / "runs.sqlite"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE t(x)")
        conn.execute("INSERT INTO t VALUES (42)")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    conn = sqlite3.connect(fs.sqlite_readonly_uri(db), uri=True)
    assert conn.execute("SELECT x FROM t").fetchall() == [(42,)]
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        conn.execute("INSERT INTO t VALUES (1)")
    conn.close()
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
