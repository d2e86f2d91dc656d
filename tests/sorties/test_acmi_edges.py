"""Hand-written ACMI edge cases, bad input (one line, exit 2, nothing written) and the live client against an
in-test Tacview real-time telemetry host."""

from __future__ import annotations

import socket
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.sorties.acmi import decode_spans, parse_text
from jetx.sorties.live import LiveGrader, grade_live, password_hash
from jetx.sorties.recording import read_recording
from jetx.sorties.tables import import_sorties
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.reward.tabular import load_trajectories, score_rows, write_rows
from jetx.trainer.reward.tree import RewardTree

sys.path.insert(0, str(Path(__file__).parent))
from exporter import export  # noqa: E402

HEAD = "FileType=text/acmi/tacview\nFileVersion=2.2\n"


def test_format_as_exporters_write_it():
    text = ("\ufeff" + HEAD + "0,ReferenceLongitude=41\r\n0,ReferenceLatitude=42\n// a comment\n"
            "0,Briefing=two\\\nlines\\, and a comma\n#0.5\na1,T=0.1|0.2|1000|1|2|3,Name=Jet\\,One,Pilot=A\n"
            "b2,T=0.1|0.2|500,Type=Weapon+Missile\n#1.25\na1,T=|0.3||||4\n-b2\n#2\na1,T=0.2|0.3|1100\n")
    rec = parse_text(text, "edge.acmi")
    assert rec.globals["Briefing"] == "two\nlines, and a comma"
    a1 = rec.objects["a1"]
    assert a1.names["Name"] == {"Jet,One"} and a1.names["Pilot"] == {"A"}
    (span,) = decode_spans(rec, a1)
    np.testing.assert_allclose(span.times, [0.5, 1.25, 2.0])
    np.testing.assert_allclose(span.lla[1], [42.3, 41.1, 1000.0])  # empty fields keep their value
    np.testing.assert_allclose(span.rpy[1], [1.0, 2.0, 4.0])
    np.testing.assert_allclose(span.lla[2], [42.3, 41.2, 1100.0])  # a 3-field T keeps the attitude
    assert rec.objects["b2"].removed == {0: 1.25}


@pytest.mark.parametrize("body, line, what", [
    ("#1\na1,T=1|2\n", 4, "2 fields"),
    ("#1\na1,T=1|x|3\n", 4, "not a number"),
    ("#1\na1,T=1|nan|3\n", 4, "not finite"),
    ("#2\n#1\n", 4, "time goes backwards"),
    ("#1\nzz,T=1|2|3\n", 4, "not hexadecimal"),
    ("#1\nthis is not acmi\n", 4, "not an ACMI line"),
    ("#one\n", 3, "frame time"),
    ("#1\na1,T=1|2|3,Name\n", 4, "has no '='"),
])
def test_malformed_lines_name_their_line(body, line, what):
    with pytest.raises(JetxError, match=rf"^bad\.acmi line {line}: .*{what}"):
        rec = parse_text(HEAD + body, "bad.acmi")
        for obj in rec.objects.values():
            decode_spans(rec, obj)


def test_header_utf8_and_zip_bounds(tmp_path, monkeypatch):
    with pytest.raises(JetxError, match="line 1: not an ACMI recording"):
        parse_text("FileVersion=2.2\n", "x.acmi")
    with pytest.raises(JetxError, match="line 2: the second line must be FileVersion"):
        parse_text("FileType=text/acmi/tacview\nFileVersion=9\n", "x.acmi")
    bad = tmp_path / "latin1.txt.acmi"
    bad.write_bytes((HEAD + "0,Title=caf\xe9\n").encode("latin-1"))
    with pytest.raises(JetxError, match="line 3: not UTF-8"):
        read_recording(bad)
    bomb = tmp_path / "bomb.zip.acmi"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("b.txt.acmi", HEAD + "0," + "x" * 3_000_000 + "=1\n")
    with pytest.raises(JetxError, match="zip bomb"):
        read_recording(bomb)
    two = tmp_path / "two.zip.acmi"
    with zipfile.ZipFile(two, "w") as zf:
        zf.writestr("a.txt.acmi", HEAD)
        zf.writestr("b.txt.acmi", HEAD)
    with pytest.raises(JetxError, match="holds one .txt.acmi"):
        read_recording(two)
    import jetx.sorties.recording as recording

    monkeypatch.setattr(recording, "MAX_RECORDING_BYTES", 10)
    small = tmp_path / "s.txt.acmi"
    small.write_text(HEAD, encoding="utf-8")
    with pytest.raises(JetxError, match="over the limit"):
        read_recording(small)


def _run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    from jetx.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return int(exc.value.code or 0), out, err


def test_cli_refuses_a_malformed_line_and_writes_nothing(chase_flights, tmp_path, capsys):
    text = export(chase_flights[:1], np.random.default_rng(7)).split("\n")
    text[40] = "102,T=1|2|three|4|5|6"
    src = tmp_path / "broken.txt.acmi"
    src.write_text("\n".join(text), encoding="utf-8")
    out = tmp_path / "out.csv"
    code, _, err = _run_cli(["import", str(src), "--task", "chase", "--ego", "viper1-0", "--reference", "lead1-0",
                             "--out", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"error: {src} line 41: ")
    assert not out.exists() and not (tmp_path / "out.states.csv").exists()


def _tree(tmp_path: Path) -> RewardTree:
    """A small hand-made tree on dist and g_force."""
    F = {n: i for i, n in enumerate(FEATURE_NAMES)}
    tree = RewardTree(FEATURE_NAMES, [F["dist"], F["g_force"], -1, -1, -1], [20.0, 3.0, np.nan, np.nan, np.nan],
                      [1, 3, -1, -1, -1], [2, 4, -1, -1, -1], [0.0, -1.0, -5.0, -0.5, -2.0])
    tree.save(str(tmp_path / "tree.json"))
    return tree


def _host(text: str, password: str, chunks: np.random.Generator, ready: threading.Event, port: list,
          answers: list) -> None:
    """A Tacview real-time telemetry host serving `text` to one client, in random chunks, then gone."""
    with socket.create_server(("127.0.0.1", 0)) as srv:
        srv.settimeout(20.0)
        port.append(srv.getsockname()[1])
        ready.set()
        conn, _ = srv.accept()
        with conn:
            conn.settimeout(20.0)
            conn.sendall(b"XtraLib.Stream.0\nTacview.RealTimeTelemetry.0\ntest host\n\0")
            reply = b""
            while not reply.endswith(b"\0"):
                reply += conn.recv(1024)
            answers.append(reply.decode())
            if reply.decode().split("\n")[3].rstrip("\0") != password_hash(password):
                return
            data = text.encode("utf-8")
            k = 0
            while k < len(data):
                n = int(chunks.integers(1, 5000))
                conn.sendall(data[k:k + n])
                k += n


def test_live_grade_equals_score_of_the_imported_recording(chase_flights, tmp_path):
    tree = _tree(tmp_path)
    text = export(chase_flights[:5], np.random.default_rng(8), same_pilots=True)
    src = tmp_path / "live.txt.acmi"
    src.write_text(text, encoding="utf-8")
    write_rows(import_sorties([src], "chase", "viper1", "lead1").features_table(), tmp_path / "imported.csv")
    expected = score_rows(tree, load_trajectories(tmp_path / "imported.csv", tree.feature_names))["return"]

    ready, port, answers = threading.Event(), [], []
    host = threading.Thread(target=_host, args=(text, "s3cret", np.random.default_rng(9), ready, port, answers))
    host.start()
    ready.wait(10.0)
    grader = LiveGrader(tree, "chase", "viper1", "lead1", source="live")
    grades = grade_live(f"127.0.0.1:{port[0]}", grader, password="s3cret", retries=1, retry_delay_s=0.05,
                        timeout_s=20.0)
    host.join(20.0)
    assert not host.is_alive()
    assert answers and answers[0].startswith("XtraLib.Stream.0\nTacview.RealTimeTelemetry.0\njetx\n")
    assert [g.steps for g in grades] == [f.length for f in chase_flights[:5]]
    np.testing.assert_allclose([g.ret for g in grades], expected, rtol=0, atol=1e-6)
    assert all(g.end_reason == "removed" and g.leaves for g in grades)


def test_live_needs_a_telemetry_host():
    with socket.create_server(("127.0.0.1", 0)) as srv:
        port = srv.getsockname()[1]

        def serve() -> None:
            conn, _ = srv.accept()
            with conn:
                conn.sendall(b"HTTP/1.1 200 OK\n\0")

        t = threading.Thread(target=serve)
        t.start()
        grader = LiveGrader(RewardTree.single_leaf(FEATURE_NAMES), "chase", "a", "b")
        with pytest.raises(JetxError, match="not a Tacview real-time telemetry host"):
            grade_live(f"127.0.0.1:{port}", grader, retries=0)
        t.join(5.0)


def test_live_reconnects_after_a_drop_and_keeps_only_the_graded_jets(chase_flights, tmp_path):
    tree = _tree(tmp_path)
    text = export(chase_flights[:2], np.random.default_rng(10), same_pilots=True)
    served = []

    def host(srv: socket.socket) -> None:
        for part in (text[: len(text) // 3], text):  # the first stream drops a third of the way in
            conn, _ = srv.accept()
            with conn:
                conn.sendall(b"XtraLib.Stream.0\nTacview.RealTimeTelemetry.0\nhost\n\0")
                while not conn.recv(1024).endswith(b"\0"):
                    pass
                conn.sendall(part.encode())
            served.append(len(part))

    with socket.create_server(("127.0.0.1", 0)) as srv:
        srv.settimeout(20.0)
        t = threading.Thread(target=host, args=(srv,))
        t.start()
        grader = LiveGrader(tree, "chase", "viper1", "lead1")
        seen = []
        grades = grade_live(f"127.0.0.1:{srv.getsockname()[1]}", grader, retries=1, retry_delay_s=0.05, timeout_s=2.0,
                            on_grade=lambda g: seen.append(grader.parser.recording.objects))
        t.join(20.0)
    assert len(served) == 2
    full = [g for g in grades if g.steps == 20]
    assert len(full) == 2  # the second, complete stream's two episodes (the dropped one graded what it had)
    tanker = [o for objects in seen for o in objects.values() if "KC-135" in o.names.get("Name", set())]
    assert tanker and all(not o.times for o in tanker)  # other traffic: properties only, no samples
