"""The servers under load and abuse, on 127.0.0.1 only, every loop bounded: the connection cap, running out of
file descriptors, escape sequences in what they log, dual-stack `--host ::`, and a repeated signal while
stopping."""

from __future__ import annotations

import os
import signal
import socket
import socketserver
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from jetx.limits import MAX_CONNECTIONS
from jetx.viz.scene.sample_run import make_sample_run
from jetx.web.guard import Site, normalise_host
from jetx.web.log import ServerLog
from jetx.web.net import dual_stack, is_loopback
from jetx.web.proxy import GuardedProxy, connection_cap

ROOT = Path(__file__).resolve().parents[2]


class _Answer(socketserver.StreamRequestHandler):
    def handle(self) -> None:
        while self.rfile.readline() not in (b"\r\n", b""):
            pass
        self.wfile.write(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\nConnection: close\r\n\r\nok")


@pytest.fixture()
def backend(tmp_path):
    """A Unix-socket HTTP server that answers every request 200 'ok' (a stand-in for a viser backend)."""
    path = str(tmp_path / "b.sock")
    server = socketserver.ThreadingUnixStreamServer(path, _Answer)
    server.daemon_threads = True
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    yield path
    server.shutdown()
    server.server_close()


def _get(port: int, host: str = "127.0.0.1", family: int = socket.AF_INET, head: str | None = None) -> bytes:
    addr = (host, port) if family == socket.AF_INET else (host, port, 0, 0)
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.settimeout(10)
        s.connect(addr)
        s.sendall((head or f"GET / HTTP/1.1\r\nHost: {'[' + host + ']' if ':' in host else host}:{port}\r\n\r\n")
                  .encode("latin-1"))
        out = b""
        while True:
            data = s.recv(65536)
            if not data:
                return out
            out += data


def test_server_log_escapes_lines_and_sums_up_floods():
    lines: list[str] = []
    log = ServerLog("jetx label", lines.append, repeat_s=0.3)
    log("refused GET /\x1b]0;owned\x07\x1b[2J from 127.0.0.1\nfake: line")
    assert lines == ["jetx label: refused GET /\\x1b]0;owned\\x07\\x1b[2J from 127.0.0.1\\x0afake: line"]
    lines.clear()
    for _ in range(500):
        log.repeated("accept", "cannot accept connections")
    assert lines == ["jetx label: cannot accept connections"]
    time.sleep(0.35)
    log.repeated("accept", "cannot accept connections")
    assert lines[1] == "jetx label: cannot accept connections (499 more like this since the last such line)"
    ServerLog("x", lambda line: 1 / 0)("a failing sink is ignored")


def test_connection_cap_answers_the_excess_503_and_keeps_serving(backend):
    assert 8 <= connection_cap() <= MAX_CONNECTIONS
    lines: list[str] = []
    proxy = GuardedProxy("127.0.0.1", 0, backend=backend, log=lines.append, max_connections=4)
    proxy.start()
    try:
        port = proxy.port
        assert b"200 OK" in _get(port)
        idle = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(4)]
        deadline = time.time() + 10
        while proxy.open_connections < 4 and time.time() < deadline:
            time.sleep(0.02)
        assert proxy.open_connections == 4
        for _ in range(20):  # more than the cap: answered at once, without reaching the backend
            with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                assert s.recv(200).startswith(b"HTTP/1.1 503 Service Unavailable")
        assert proxy.over_cap == 20
        assert [x for x in lines if "refused a connection" in x] == [
            "jetx: refused a connection from 127.0.0.1: 4 are open, the most this server takes at once"]
        for s in idle:
            s.close()
        deadline = time.time() + 10
        while proxy.open_connections > 0 and time.time() < deadline:
            time.sleep(0.02)
        assert b"200 OK" in _get(port)  # serving again once the idle ones are gone
    finally:
        proxy.stop()


def test_refusal_log_lines_carry_no_escape_sequences(backend):
    lines: list[str] = []
    proxy = GuardedProxy("127.0.0.1", 0, backend=backend, log=lines.append)
    proxy.start()
    try:
        port = proxy.port
        evil = "\x1b]0;pwned\x07\x1b[31m"
        assert b"403" in _get(port, head=f"GET /{evil} HTTP/1.1\r\nHost: evil{evil}.example:{port}\r\n\r\n")
        assert b"405" in _get(port, head=f"P\x1b[2JST / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n")
    finally:
        proxy.stop()
    assert len(lines) == 2 and all(line.startswith("jetx: refused ") for line in lines)
    assert not any(c in line for line in lines for c in "\x1b\x07\r\n")
    assert "\\x1b]0;pwned\\x07" in lines[0]


def test_ipv4_mapped_addresses_are_their_ipv4_address():
    assert normalise_host("::ffff:127.0.0.1") == "127.0.0.1" == normalise_host("[::FFFF:7f00:1]")
    assert is_loopback("::ffff:127.0.0.1") and not is_loopback("::ffff:192.0.2.1")
    site = Site("::", 8080)
    # what a dual-stack socket reports for an IPv4 browser on this machine
    assert site.refusal("127.0.0.1:8080", "http://127.0.0.1:8080", "::ffff:127.0.0.1") is None
    assert site.refusal("localhost:8080", None, "::ffff:127.0.0.1") is None
    assert site.refusal("evil.example:8080", None, "::ffff:127.0.0.1") is not None


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="no IPv6 on this machine")
def test_host_any_ipv6_takes_ipv4_connections_too(backend):
    assert dual_stack("::") and not dual_stack("0.0.0.0")
    proxy = GuardedProxy("::", 0, backend=backend)
    proxy.start()
    try:
        assert b"200 OK" in _get(proxy.port)  # over IPv4, as the printed 127.0.0.1 / host-name URLs are
        assert b"200 OK" in _get(proxy.port, "::1", socket.AF_INET6)
    finally:
        proxy.stop()


EMFILE_SERVER = textwrap.dedent("""
    import resource, socketserver, sys, threading, time
    from jetx.web.proxy import GuardedProxy

    class Answer(socketserver.StreamRequestHandler):
        def handle(self):
            while self.rfile.readline() not in (b"\\r\\n", b""):
                pass
            self.wfile.write(b"HTTP/1.1 200 OK\\r\\nContent-Length: 2\\r\\nConnection: close\\r\\n\\r\\nok")

    server = socketserver.ThreadingUnixStreamServer(sys.argv[1], Answer)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    resource.setrlimit(resource.RLIMIT_NOFILE, (64, 64))
    proxy = GuardedProxy("127.0.0.1", 0, backend=sys.argv[1], max_connections=10_000)  # no cap: run out
    proxy.start()
    print(proxy.port, flush=True)
    sys.stdin.readline()
    proxy.stop()
""")


def test_out_of_file_descriptors_costs_one_log_line_and_serving_resumes(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", EMFILE_SERVER, str(tmp_path / "b.sock")], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    held: list[socket.socket] = []
    try:
        port = int(proc.stdout.readline())  # type: ignore[union-attr]
        for _ in range(150):  # idle connections (each waits for its request head): more than 64 descriptors
            held.append(socket.create_connection(("127.0.0.1", port), timeout=10))
        time.sleep(3.0)  # asyncio retries accept() every second: a few rounds out of descriptors
        for s in held:
            s.close()
        held.clear()
        deadline = time.time() + 30
        answer = b""
        while b"200 OK" not in answer and time.time() < deadline:
            try:
                answer = _get(port)
            except OSError:
                time.sleep(0.2)
        assert b"200 OK" in answer
        proc.stdin.write("\n")  # type: ignore[union-attr]
        proc.stdin.flush()  # type: ignore[union-attr]
        _, err = proc.communicate(timeout=30)
    finally:
        for s in held:
            s.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0
    lines = err.splitlines()
    assert "Traceback" not in err
    # one line for the full table, and at most one per kind of error of the sockets torn down meanwhile
    assert lines[0].startswith("jetx: cannot accept connections ([Errno 24] Too many open files)"), err
    assert len(lines) <= 3, err


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_sample_run(tmp_path_factory.mktemp("limits") / "run", "chase", n_trajectories=4, seed=3)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_during_shutdown_still_remove_the_private_folder(run_dir, tmp_path, sig):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = "import sys; from jetx.cli import main; main(sys.argv[1:])"
    proc = subprocess.Popen([sys.executable, "-c", code, "view", str(run_dir), "--port", "0"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.time() + 120
        for line in proc.stdout:  # type: ignore[union-attr]
            if "press Ctrl-C" in line or time.time() > deadline:
                break
        assert [p.name for p in tmp.iterdir() if p.name.startswith("jetx-web-")], "no private folder made"
        time.sleep(1.0)  # past the prompt, into the serving loop
        for _ in range(200):  # the first signal starts the shutdown; the rest arrive while it runs
            if proc.poll() is not None:
                break
            proc.send_signal(sig)
            time.sleep(0.002)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0 and out.rstrip().endswith("jetx view: stopped"), out
    assert [p.name for p in tmp.iterdir() if p.name.startswith("jetx-web-")] == [], (proc.returncode, out)
