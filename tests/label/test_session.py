"""`jetx label` without a browser: the proxy's routing and token checks over real sockets, the session's
answer / skip / undo / restart logic driven from Python, the pure drawing helpers, and bad input."""

from __future__ import annotations

import socket
import sqlite3
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from jetx.label.proxy import Route, TokenProxy
from jetx.label.queue import pair_key
from jetx.label.pair_view import LAYOUTS, pair_layout, strip_data, strip_series, traj_view
from jetx.label.session import LabelSession
from jetx.trainer.loop.store import RunStore
from jetx.viz.scene.sample_run import make_sample_run


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory):
    return make_sample_run(tmp_path_factory.mktemp("label") / "run", "chase", n_trajectories=6, seed=4)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def raw_request(port: int, target: str, websocket: bool = False) -> str:
    """The status line of one raw HTTP request (optionally a websocket handshake)."""
    head = f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
    if websocket:
        head += ("Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
                 "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Protocol: viser-v1.1.1\r\n")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall((head + "\r\n").encode())
        data = s.recv(4096).decode("latin-1")
    return data.split("\r\n", 1)[0]


def test_routing_decisions():
    open_ = TokenProxy("127.0.0.1", 0, [Route("alice", "alice", "/a"), Route("bob", "bob", "/b")], require_token=False)
    assert b"303" in open_.decide("/?annotator=bob").response and b"/l/bob/" in open_.decide("/?annotator=bob").response
    assert b"Label as" in open_.decide("/").response  # two annotators: an index page
    d = open_.decide("/l/alice/some/asset.js?x=1")
    assert d.route_name == "alice" and d.target == "/some/asset.js?x=1"
    assert open_.decide("/l/alice").target == "/"  # the websocket URL of the page /l/alice/
    assert open_.decide("/l/carol/").refused
    gated = TokenProxy("0.0.0.0", 0, [Route("alice", "tokA", "/a"), Route("bob", "tokB", "/b")], require_token=True)
    for target in ("/", "/?annotator=alice", "/?token=nope", "/l/alice/", "/favicon.ico", "/l//"):
        assert gated.decide(target).refused, target
    assert gated.decide("/l/tokB/").route_name == "bob"  # the token alone says who is labelling
    assert b"/l/tokA/" in gated.decide("/?token=tokA").response
    assert gated.entry_url(gated.routes[0], host="10.1.2.3") == "http://10.1.2.3:0/?token=tokA"


def test_token_is_required_for_the_page_and_the_websocket(sample_run):
    with LabelSession(sample_run, ["alice", "bob"], port=0, require_token=True, poll_s=0.2) as session:
        port = session.port
        tok = session.tokens["alice"]
        assert session.urls()["alice"].endswith(f"/?token={tok}")
        for target in ("/", "/?annotator=alice", f"/?token={tok[:-1]}x", "/l/alice/"):
            with pytest.raises(urllib.error.HTTPError) as exc:
                urllib.request.urlopen(f"http://127.0.0.1:{port}{target}", timeout=10)
            assert exc.value.code == 403
        assert "403" in raw_request(port, "/", websocket=True)
        assert "403" in raw_request(port, "/l/wrong", websocket=True)
        assert "101" in raw_request(port, f"/l/{tok}", websocket=True)  # handshake passes with the token
        page = urllib.request.urlopen(session.urls()["alice"], timeout=10)
        assert page.status == 200 and page.url.endswith(f"/l/{tok}/") and b"<html" in page.read(2000)
        assert session.proxy.refused >= 6
        assert session.proxy.decide(f"/l/{session.tokens['bob']}/").route_name == "bob"


def test_answers_skip_undo_and_restart_from_python(sample_run, tmp_path):
    run = tmp_path / "copy"
    make_sample_run(run, "chase", n_trajectories=5, seed=9)
    with LabelSession(run, ["alice"], port=0, poll_s=0.2) as session:
        app = session.apps["alice"]
        seen = []
        for choice, p in (("A", 1.0), ("B", 0.0), ("same", 0.5)):
            pair = app.current
            seen.append((pair.a, pair.b, p))
            app.answer(choice)
        skipped = app.current
        app.answer("skip")
        assert app.current.key != skipped.key and app.answered == 3
        app.undo()  # the last answer ("same") is withdrawn and its pair comes back first
        assert app.current.key == pair_key(seen[-1][0], seen[-1][1]) and app.answered == 2
        app.answer("same")
        assert "answered **3** / 10" in app.queue.progress()[1]  # 5 trajectories: 10 pairs in all
        assert app.current.key != skipped.key and app.queue.pairs[-1].key == skipped.key  # skipped: at the back
    con = sqlite3.connect(run / "run.sqlite")
    got = con.execute("SELECT a, b, p, annotator, episode FROM preferences ORDER BY id").fetchall()
    times = [r[0] for r in con.execute("SELECT time_spent_s FROM preferences")]
    con.close()
    assert got == [(a, b, p, "alice", None) for a, b, p in seen]
    assert all(t is not None and t >= 0 for t in times)
    with LabelSession(run, ["alice"], port=0, budget=4, poll_s=0.2) as session:  # a restart continues
        app = session.apps["alice"]
        assert app.answered == 3 and app.current.key not in {pair_key(a, b) for a, b, _ in seen}
        app.answer("A")
        assert app.current is None and "budget reached" in app.status_text


def test_an_active_query_fills_the_queue_after_each_answer(tmp_path, run_cli):
    run = tmp_path / "active"
    make_sample_run(run, "chase", n_trajectories=8, seed=5)
    answered = []
    with LabelSession(run, ["alice"], port=0, poll_s=0.2, query="structure") as session:
        app = session.apps["alice"]
        for choice in ("A", "B", "A", "A", "B", "A"):
            pair = app.current
            assert pair.source == "query" and pair.key not in answered
            assert 1 <= len(app.queue.pairs) <= 5  # the strategy's next batch, recomputed after every answer
            answered.append(pair.key)
            app.answer(choice)
    with RunStore.open(run) as store:
        prefs = store.preferences("alice")
    assert [pair_key(a, b) for a, b in zip(prefs.a, prefs.b)] == answered
    assert "unknown query strategy" in run_cli.error(["label", str(run), "--annotator", "a", "--query", "best"])


def test_drawing_helpers(sample_run):
    with RunStore.open(sample_run) as store:
        a, b = (traj_view(store.trajectory(i), i) for i in (0, 1))
    sa, sb = strip_series(a), strip_series(b)
    assert len(sa["alt"]) == a.length + 1 and np.all(sa["dist"] >= 0)
    np.testing.assert_allclose(sa["alt"], a.states[:, 2])
    short = {k: v[:6] for k, v in sb.items()}
    data = strip_data(sa, short, t=7.5)
    x, ya, yb, na, nb = data["alt"]
    assert 7.5 in x and np.isnan(yb[x > 5]).all() and np.isfinite(ya).all()
    k = int(np.flatnonzero(x == 7.5)[0])
    assert np.isfinite(na[k]) and np.isnan(nb[k]) and np.isnan(np.delete(na, k)).all()
    off, ext = pair_layout(a, b, "chase", LAYOUTS[0])
    assert off[0] > 0 and ext.hi[0] >= off[0]
    off2, _ = pair_layout(a, b, "chase", LAYOUTS[1])
    assert not off2.any()


def test_bad_input_is_one_line_with_exit_2(sample_run, tmp_path, run_cli):
    assert "no such run" in run_cli.error(["label", str(tmp_path / "nothing"), "--annotator", "alice"])
    lonely = tmp_path / "lonely"
    make_sample_run(lonely, "chase", n_trajectories=1, seed=0)
    assert "at least two" in run_cli.error(["label", str(lonely), "--annotator", "alice"])
    assert "not valid" in run_cli.error(["label", str(sample_run), "--annotator", "al ice"])
    assert "not valid" in run_cli.error(["label", str(sample_run), "--annotator", "bob;rm"])
    assert "reserved" in run_cli.error(["label", str(sample_run), "--annotator", "human"])
    assert "given twice" in run_cli.error(["label", str(sample_run), "--annotator", "a", "--annotator", "a"])
    assert "--queue" in run_cli.error(["label", str(sample_run), "--annotator", "a", "--queue", "best"])
    assert "--budget" in run_cli.error(["label", str(sample_run), "--annotator", "a", "--budget", "0"])
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert "already in use" in run_cli.error(
            ["label", str(sample_run), "--annotator", "alice", "--port", str(port)])


def test_page_states_while_a_human_driven_loop_runs(tmp_path):
    from jetx.label import answers as A
    from jetx.label.queue import Request

    run = tmp_path / "live"
    with RunStore.open(make_sample_run(tmp_path / "src", "chase", n_trajectories=3, seed=1)) as src:
        trajs = [src.trajectory(i) for i in range(3)]
    with RunStore.create(run, {"task": "chase", "seed": 0,
                               "train": {"annotator": "human", "episodes": 5, "prefs": 8}}) as store:
        store.add_trajectory(trajs[0], episode=1)
        store.add_trajectory(trajs[1], episode=2)
        store.set_meta("episodes_done", 2)
        store.set_status("running")
    with LabelSession(run, ["alice"], port=0, poll_s=0.1) as session:
        app = session.apps["alice"]
        assert app.current is None  # no extra pairs while the loop trains on alice's answers
        assert "waiting for the training loop** to fly episode 3" in app.status_text
        with RunStore.open(run, readonly=False) as store:  # the loop flies episode 3 and asks two pairs
            A.publish_pending(store, 3, 2, trajs[2], [Request(2, 0, 3), Request(2, 1, 3)], "human")
        deadline = time.time() + 10
        while app.current is None and time.time() < deadline:
            time.sleep(0.05)
        assert app.current.source == "training" and 2 in (app.current.a, app.current.b)
        assert "waiting for this answer** (episode 3, 2 left)" in app.status_text
        app.answer("A")
        assert "(episode 3, 1 left)" in app.status_text
        app.answer("same")
        assert app.current is None and "episode 3's answers are in" in app.status_text
        app.undo()  # not yet taken by the loop: the answer can still be withdrawn
        assert app.current.source == "training"
    with RunStore.open(run) as store:
        staged = A.staged_answers(store, 3)
    assert len(staged) == 1 and staged[0].annotator == "alice"
