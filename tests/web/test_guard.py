"""Same-origin servers: `jetx label` and `jetx view` over real sockets and real websockets (loopback only).

A foreign Origin or Host is refused and saves nothing; the pages' viser backends have no TCP port at all
(only the proxy reaches their private Unix sockets); malformed browser messages are dropped with one log
line; the right origin and token still label end to end.
"""

from __future__ import annotations

import os
import socket
import stat
import time
import urllib.error
import urllib.request

import msgspec
import numpy as np
import pytest
import zstandard
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from jetx.label.session import LabelSession
from jetx.trainer.loop.store import RunStore
from jetx.viz.scene.sample_run import make_sample_run
from jetx.web import frames
from jetx.web.guard import Site, split_host_port
from jetx.web.net import http_url, is_loopback, local_url

SUBPROTOCOL = "viser-v" + __import__("viser").__version__


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_sample_run(tmp_path_factory.mktemp("guard") / "run", "chase", n_trajectories=6, seed=4)


# -- the rules -----------------------------------------------------------------------------------------


def test_host_and_origin_rules():
    site = Site("127.0.0.1", 8090)
    ok = [("127.0.0.1:8090", None), ("localhost:8090", "http://localhost:8090"),
          ("127.0.0.1:8090", "http://127.0.0.1:8090")]
    for host, origin in ok:
        assert site.refusal(host, origin, "127.0.0.1") is None, (host, origin)
    bad = [(None, None), ("evil.example:8090", None), ("127.0.0.1:8091", None), ("127.0.0.1", None),
           ("127.0.0.1:8090", "http://evil.example"), ("127.0.0.1:8090", "null"),
           ("127.0.0.1:8090", "https://127.0.0.1:8090"), ("127.0.0.1:8090", "http://127.0.0.1:8091"),
           ("127.0.0.1:8090", "http://user@127.0.0.1:8090"), ("127.0.0.1:8090 x", None), ("[::1:8090", None)]
    for host, origin in bad:
        assert site.refusal(host, origin, "127.0.0.1") is not None, (host, origin)
    wild = Site("0.0.0.0", 80)
    assert wild.refusal("192.0.2.7", "http://192.0.2.7", "192.0.2.7") is None  # the address it arrived on
    assert wild.refusal("192.0.2.8", None, "192.0.2.7") is not None
    assert split_host_port("[::1]:9", 80) == ("::1", 9) and split_host_port("A.Example.:7", 80) == ("a.example", 7)
    assert split_host_port("a:0", 80) is None and split_host_port("a:", 80) is None


def test_one_loopback_rule_for_hosts_and_connections():
    assert is_loopback("127.0.0.1") and is_loopback("127.3.4.5") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("::")
    assert not is_loopback("no-such-host.invalid")
    # the guard applies the same rule to the address a connection arrived on: 'localhost' only on loopback
    assert "localhost" in Site("127.0.0.1", 80).names("127.0.0.1")
    assert "localhost" not in Site("192.0.2.7", 80).names("192.0.2.7")
    assert http_url("::1", 8) == "http://[::1]:8" and local_url("0.0.0.0", 8) == "http://127.0.0.1:8"


def _frame(payload: bytes, opcode: int = frames.BINARY) -> frames.Message:
    return frames.Message(opcode, payload, b"")


def test_message_checks():
    enc = msgspec.msgpack.encode
    assert frames.message_problem(_frame(enc({"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": 1.5}}))) is None
    bad = [b"\x00garbage", enc([1, 2]), enc({"type": "NoSuchMessage"}), enc({"type": "GuiUpdateMessage"}),
           enc({"type": "ShareUrlRequest"}),
           enc({"type": "GuiUpdateMessage", "uuid": "u", "updates": {"label": "x"}}),
           enc({"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": {"a": 1}}}),
           enc({"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": [[1]]}}),
           enc({"type": "GuiUpdateMessage", "uuid": 3, "updates": {"value": 1}})]
    for payload in bad:
        assert frames.message_problem(_frame(payload)) is not None, payload
    assert frames.message_problem(_frame(b"{}", frames.TEXT)) is not None


# -- real servers ------------------------------------------------------------------------------------


def _listening_tcp_ports() -> set[int]:
    """TCP ports this process listens on (from /proc: the sockets among its open files)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                    ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def _raw(port: int, head: str) -> str:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(head.encode("latin-1"))
        return s.recv(4096).decode("latin-1").split("\r\n", 1)[0]


def _viser_messages(ws, until: float):
    """Decode the server's frames (viser's wire format: sizes, zstd msgpack, binary buffers) as dicts."""
    dctx = zstandard.ZstdDecompressor()
    while time.time() < until:
        try:
            data = ws.recv(timeout=max(0.1, until - time.time()))
        except TimeoutError:
            return
        n_in, n_c = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
        inner = msgspec.msgpack.decode(dctx.decompress(data[16:16 + n_c], max_output_size=n_in))
        yield from inner["messages"]


def _find_button(ws, label: str) -> str:
    for msg in _viser_messages(ws, time.time() + 30):
        if msg.get("type") == "GuiButtonMessage" and msg.get("props", {}).get("label") == label:
            return msg["uuid"]
    raise AssertionError(f"no button {label!r} arrived")


CAMERA = msgspec.msgpack.encode({
    "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, -5.0, 2.0], "fov": 1.0,
    "near": 0.01, "far": 1000.0, "image_height": 600, "image_width": 800, "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0]})  # what a browser sends first: viser counts a client from then on


def _click(uuid: str) -> bytes:
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})


def _wait(cond, timeout: float = 20.0) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def test_label_session_only_its_own_origin_and_token_can_answer(run_dir, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    before = _listening_tcp_ports()
    logs: list[str] = []
    with LabelSession(run, ["alice"], port=0, require_token=True, poll_s=0.2, min_answer_s=0.0) as session:
        session.proxy.log = logs.append
        port, tok = session.port, session.tokens["alice"]
        # The proxy is the only listener: the page's viser backend has no TCP port, its Unix socket sits
        # in a folder only this user may enter.
        assert _listening_tcp_ports() - before == {port}
        backend = session.apps["alice"].backend
        assert stat.S_ISSOCK(os.stat(backend).st_mode)
        assert stat.S_IMODE(os.stat(os.path.dirname(backend)).st_mode) == 0o700
        url, own = f"ws://127.0.0.1:{port}/l/{tok}", f"http://127.0.0.1:{port}"
        # A page on another site: refused at the handshake, with or without the token.
        for origin in ("http://evil.example", f"http://127.0.0.1:{port + 1}", "null"):
            with pytest.raises(InvalidStatus) as exc:
                connect(url, subprotocols=[SUBPROTOCOL], origin=origin, open_timeout=10)
            assert exc.value.response.status_code == 403
        # DNS rebinding: the right token, the wrong Host.
        assert "403" in _raw(port, f"GET /l/{tok}/ HTTP/1.1\r\nHost: evil.example:{port}\r\n\r\n")
        assert "405" in _raw(port, f"POST /l/{tok}/ HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n")
        # The right origin without the token.
        with pytest.raises(InvalidStatus):
            connect(f"ws://127.0.0.1:{port}/l/alice", subprotocols=[SUBPROTOCOL], origin=own, open_timeout=10)
        with RunStore.open(run) as store:
            assert store.n_preferences() == 0
        # The right origin and token: garbage is dropped (one line each), then an answer is saved.
        with connect(url, subprotocols=[SUBPROTOCOL], origin=own, open_timeout=10, max_size=None) as ws:
            a_btn = _find_button(ws, "A better  [A]")
            ws.send(CAMERA)
            ws.send(b"\x93not viser")
            ws.send("text")
            ws.send(msgspec.msgpack.encode({"type": "ShareUrlRequest"}))
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": a_btn, "updates": {"label": "x"}}))
            ws.send(_click(a_btn))
            assert _wait(lambda: session.apps["alice"].answers_this_session == 1)
        with RunStore.open(run) as store:
            prefs = store.preferences()
        assert len(prefs) == 1 and prefs.annotator == ["alice"] and prefs.p[0] == 1.0
        dropped = [line for line in logs if "dropped a websocket message" in line]
        assert len(dropped) == 4 and session.proxy.dropped == 4
        assert all("\n" not in line and "Traceback" not in line for line in logs)
        refused = [line for line in logs if "refused" in line]
        assert len(refused) == session.proxy.refused >= 6


def test_label_session_on_open_loopback_refuses_foreign_origins(run_dir, tmp_path, capfd):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    with LabelSession(run, ["alice"], port=0, poll_s=0.2, min_answer_s=0.0) as session:
        port = session.port
        url = f"ws://127.0.0.1:{port}/l/alice"
        with pytest.raises(InvalidStatus):
            connect(url, subprotocols=[SUBPROTOCOL], origin="http://evil.example", open_timeout=10)
        with connect(url, subprotocols=[SUBPROTOCOL], origin=f"http://localhost:{port}", open_timeout=10,
                     max_size=None) as ws:
            speed = a_btn = slider = None
            for msg in _viser_messages(ws, time.time() + 30):
                label = msg.get("props", {}).get("label")
                if msg.get("type") == "GuiDropdownMessage" and label == "Speed":
                    speed = msg["uuid"]
                if msg.get("type") == "GuiButtonMessage" and label == "A better  [A]":
                    a_btn = msg["uuid"]
                if msg.get("type") == "GuiSliderMessage" and label == "Time (s)":
                    slider = msg["uuid"]
                if speed and a_btn and slider:
                    break
            # Well-formed but unusable values: the page logs one line and keeps serving.
            ws.send(CAMERA)
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": speed, "updates": {"value": "fast"}}))
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": slider, "updates": {"value": "late"}}))
            ws.send(_click(a_btn))
            assert _wait(lambda: session.apps["alice"].answers_this_session == 1)
    err = capfd.readouterr().err
    assert "Traceback" not in err
    assert "dropped a browser event the page could not apply (ValueError" in err  # our callback
    assert "dropped a browser message the page could not apply (ValueError" in err  # viser's cast
    with RunStore.open(run) as store:
        assert store.n_preferences() == 1


def test_viewer_refuses_other_sites_and_serves_its_own(run_dir):
    from jetx.viz.scene.run_view import load_run_view
    from jetx.viz.scene.viewer import Viewer

    before = _listening_tcp_ports()
    with Viewer(load_run_view(run_dir), port=0) as v:
        port = v.port
        assert _listening_tcp_ports() - before == {port}
        with urllib.request.urlopen(v.url, timeout=10) as resp:
            assert resp.status == 200 and b"<html" in resp.read(4000).lower()
        assert "403" in _raw(port, f"GET / HTTP/1.1\r\nHost: rebind.example:{port}\r\n\r\n")
        assert "403" in _raw(port, f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nOrigin: http://evil.example\r\n\r\n")
        assert "403" in _raw(port, f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nHost: 127.0.0.1:{port}\r\n\r\n")
        assert "400" in _raw(port, "BOGUS\r\n\r\n")
        with pytest.raises(InvalidStatus):
            connect(f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL], origin="http://evil.example",
                    open_timeout=10)
        with connect(f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL], origin=f"http://127.0.0.1:{port}",
                     open_timeout=10, max_size=None) as ws:
            kinds = {m.get("type") for m in _viser_messages(ws, time.time() + 3)}
            assert "GuiDropdownMessage" in kinds  # the scene and GUI arrive through the proxy
            # A broken frame (unmasked) closes that connection with one log line.
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                       "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                       f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
            assert b"101" in s.recv(200)
            s.sendall(b"\x82\x03abc")  # unmasked
            s.settimeout(10)
            data = b"x"
            while data:
                try:
                    data = s.recv(65536)
                except (ConnectionError, TimeoutError):
                    break
        assert v._proxy.dropped == 0 and v._proxy.refused == 5


def test_unknown_host_fails_at_once_in_one_line(run_dir):
    from jetx.errors import JetxError
    from jetx.viz.scene.run_view import load_run_view
    from jetx.viz.scene.viewer import Viewer

    t0 = time.perf_counter()
    with pytest.raises(JetxError, match="cannot listen on no.such.host.invalid:0: unknown host"):
        Viewer(load_run_view(run_dir), host="no.such.host.invalid", port=0)
    assert time.perf_counter() - t0 < 30
    np.testing.assert_equal(_listening_tcp_ports() & {0}, set())
