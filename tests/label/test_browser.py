"""`jetx label` in a real browser (headless Chromium through playwright): answers by click and key, a page
reload, a SIGKILLed and restarted server, two experts at once, and the token gate.

The token check is exercised with ``--require-token`` on loopback: this machine has no non-loopback
address to bind to in tests, and the proxy applies exactly the same check whatever the host (off
loopback the token is simply always required).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jetx.label.session import LabelSession
from jetx.viz.scene.sample_run import make_sample_run

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--no-first-run"]
LOAD_S = 60.0  # a first page load with software WebGL on a busy 2-core machine takes ~10 s


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian chromium is not installed")
    playwright = pytest.importorskip("playwright.sync_api")
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_sample_run(tmp_path_factory.mktemp("label-browser") / "run", "chase", n_trajectories=8, seed=7)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`jetx label` as its own process, so it can be killed like a real one."""

    def __init__(self, run: Path, names: list[str], port: int) -> None:
        args = ["label", str(run), "--port", str(port)] + [x for n in names for x in ("--annotator", n)]
        code = "import sys; from jetx.cli import main; main(sys.argv[1:])"
        self.proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.urls: dict[str, str] = {}
        deadline = time.time() + 60
        for line in self.proc.stdout:  # type: ignore[union-attr]
            m = re.match(r"\s+(\w+): (http://\S+)", line)
            if m:
                self.urls[m.group(1)] = m.group(2)
            if "press Ctrl-C" in line or time.time() > deadline:
                break
        assert set(self.urls) == set(names), f"server did not start: {self.urls}"

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)


def rows(run: Path, who: str) -> list[tuple]:
    con = sqlite3.connect(run / "run.sqlite")
    try:
        return con.execute("SELECT a, b, p, annotator, episode, time_spent_s FROM preferences WHERE annotator = ? "
                           "ORDER BY id", (who,)).fetchall()
    finally:
        con.close()


def wait_until(cond, timeout: float = 30.0, what: str = "condition") -> None:
    deadline = time.time() + timeout
    while not cond():
        if time.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def answered(page) -> int:
    text = page.get_by_text(re.compile(r"^answered \d+")).first.inner_text(timeout=LOAD_S * 1000)
    return int(re.match(r"answered (\d+)", text).group(1))


def shown_pair(page) -> tuple[int, int]:
    """The ids on screen, from the collapsed Details folder (opened if needed)."""
    details = page.get_by_text(re.compile(r"^A = trajectory"))
    if not details.first.is_visible():
        page.get_by_text("Details", exact=True).first.click()
    text = details.first.inner_text(timeout=10000)
    m = re.search(r"A = trajectory (\d+).*B = trajectory (\d+)", text, re.S)
    return int(m.group(1)), int(m.group(2))


class Socket:
    """One websocket the page opened, and how many frames the server has sent on it."""

    def __init__(self, ws) -> None:
        self.frames = 0
        ws.on("framereceived", self._count)

    def _count(self, _payload) -> None:
        self.frames += 1


SOCKETS: dict[int, list[Socket]] = {}  # id(page) -> its websockets, oldest first


def wait_for_new_connection(page, before: int, timeout: float) -> None:
    """Wait until a websocket the page opened after its first `before` ones has heard from the server.

    After a server restart the page still shows the old GUI until it has reconnected; an answer clicked
    before that goes nowhere. Playwright delivers events only inside its own calls, hence the
    page.wait_for_timeout polling.
    """
    deadline = time.time() + timeout
    while not any(s.frames > 0 for s in SOCKETS[id(page)][before:]):
        if time.time() > deadline:
            raise AssertionError("timed out waiting for the page to reconnect")
        page.wait_for_timeout(100)


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1280, "height": 860})
    sockets = SOCKETS.setdefault(id(page), [])
    page.on("websocket", lambda ws: sockets.append(Socket(ws)))
    page.goto(url)
    page.get_by_text("A better").first.wait_for(timeout=LOAD_S * 1000)
    return page


def give(page, how: str) -> float:
    """Answer with a click or a key; returns the p that means."""
    kind, what = how.split(":")
    if kind == "click":
        page.get_by_role("button", name=re.compile(rf"^{re.escape(what)}")).first.click()
    else:
        page.keyboard.press(what)
    return {"A better": 1.0, "B better": 0.0, "About the same": 0.5, "a": 1.0, "b": 0.0, "s": 0.5}[what]


def test_ten_answers_survive_a_reload_and_a_killed_server(browser, run):
    port = free_port()
    server = Server(run, ["alice", "bob", "carol"], port)
    plan = ["click:A better", "key:b", "click:About the same", "key:s", "key:a", "click:B better", "key:a",
            "click:A better", "key:s", "key:b"]
    expected: list[tuple[int, int, float]] = []
    page = open_page(browser, server.urls["alice"])
    try:
        for i, how in enumerate(plan):
            if i == 4:
                page.reload()
                page.get_by_text("A better").first.wait_for(timeout=LOAD_S * 1000)
            if i == 7:
                before = len(SOCKETS[id(page)])
                server.kill()  # no clean-up at all: the store must already hold everything
                server = Server(run, ["alice", "bob", "carol"], port)  # the open tab reconnects by itself
                wait_for_new_connection(page, before, LOAD_S)
            wait_until(lambda: answered(page) == i, LOAD_S, f"the page to show {i} answers")
            time.sleep(1.1)  # answers within 1 s of a new pair are taken for double presses
            a, b = shown_pair(page)
            page.mouse.click(500, 300)  # focus the 3D view, as a user would before pressing keys
            p = give(page, how)
            expected.append((a, b, p))
            wait_until(lambda: len(rows(run, "alice")) == i + 1, 20, f"answer {i + 1} in the store")
        got = rows(run, "alice")
        assert [(a, b, p) for a, b, p, *_ in got] == expected  # exactly the ten, in order, as shown
        assert all(who == "alice" and ep is None and spent > 0 for _, _, _, who, ep, spent in got)
        assert len({frozenset(r[:2]) for r in got}) == 10
    finally:
        page.close()
        server.kill()


def test_two_experts_at_once_produce_no_duplicates(browser, run):
    server = Server(run, ["bob", "carol"], free_port())
    pages = {who: open_page(browser, server.urls[who]) for who in ("bob", "carol")}
    try:
        for i in range(5):
            for who, key in (("bob", "a"), ("carol", "b")):
                page = pages[who]
                wait_until(lambda: answered(page) == i, 30, f"{who}'s page at {i} answers")
                time.sleep(1.1)
                page.mouse.click(500, 300)
                page.keyboard.press(key)  # no wait for the store: the two sessions write concurrently
        for who, p in (("bob", 1.0), ("carol", 0.0)):
            wait_until(lambda: len(rows(run, who)) == 5, 20, f"{who}'s answers")
            time.sleep(0.5)
            got = rows(run, who)
            assert len(got) == 5 and {r[2] for r in got} == {p}
            assert len({frozenset(r[:2]) for r in got}) == 5
        # both were shown the run's asked pairs first (alice's, replayed), so their answers overlap
        assert {frozenset(r[:2]) for r in rows(run, "bob")} == {frozenset(r[:2]) for r in rows(run, "carol")}
    finally:
        for page in pages.values():
            page.close()
        server.kill()


def test_a_request_without_the_token_is_refused(browser, run):
    with LabelSession(run, ["alice", "bob"], port=0, require_token=True) as session:
        page = browser.new_page()
        try:
            resp = page.goto(f"http://127.0.0.1:{session.port}/?annotator=alice")
            assert resp.status == 403 and "403 forbidden" in page.content()
            resp = page.goto(f"http://127.0.0.1:{session.port}/?token=not-the-token")
            assert resp.status == 403
            page.goto(session.urls()["bob"])
            page.get_by_text("A better").first.wait_for(timeout=LOAD_S * 1000)
            assert page.get_by_text(re.compile(r"^bob labels")).first.is_visible()  # the token says who
            assert session.proxy.refused >= 2
        finally:
            page.close()
