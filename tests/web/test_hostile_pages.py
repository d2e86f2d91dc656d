"""Names from a run cannot put markup into the pages: a run whose folder name, config and feature names are
attacks (`hostile.py`) is served by `jetx view` and `jetx label`; every markdown and HTML text the pages
send holds them escaped, and in headless Chromium no element is made from them, no script runs, and the
names read literally."""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import pytest
from websockets.sync.client import connect

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "label"))

from hostile import FEATURES, FOLDER, LOOP_ANNOTATOR, TAGS, TASK, make_hostile_run  # noqa: E402
from jetx.label.session import LabelSession  # noqa: E402
from jetx.viz.scene.run_view import load_run_view  # noqa: E402
from jetx.viz.scene.viewer import Viewer  # noqa: E402
from test_browser import LOAD_S, browser  # noqa: E402,F401  (the headless Chromium fixture)
from test_guard import CAMERA, SUBPROTOCOL, _viser_messages  # noqa: E402

# A tag or a link made from a payload, outside code blocks: raw HTML, or a markdown link that is not escaped.
LIVE = re.compile(r"<\s*/?\s*(?:" + "|".join(TAGS) + r")\b|\]\(javascript", re.I)
FENCE = "```text\n"


def assert_inert(markdown: str) -> None:
    """Outside its code blocks `markdown` makes no tag or link from a name; inside, nothing closes a block."""
    rest, blocks = markdown, []
    while FENCE in rest:
        before, _, after = rest.partition(FENCE)
        block, closing, rest = after.partition("\n```")
        assert closing and "`" not in block, markdown  # the block ends where the page ends it, not in a name
        blocks.append(block)
        rest = before + rest
    assert "`" not in rest.replace("\\`", ""), markdown  # every other backtick escaped: no code span
    assert LIVE.search(rest) is None, markdown


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return make_hostile_run(tmp_path_factory.mktemp("hostile"))


def _texts(url: str, origin: str, seconds: float = 6.0) -> list[str]:
    """Every markdown and HTML text the page at `url` sends a browser within `seconds`."""
    out = []
    with connect(url, subprotocols=[SUBPROTOCOL], origin=origin, open_timeout=20, max_size=None) as ws:
        ws.send(CAMERA)
        for msg in _viser_messages(ws, time.time() + seconds):
            props = msg.get("props") or msg.get("updates") or {}
            for key in ("_markdown", "content"):  # viser's markdown and HTML elements
                if isinstance(props.get(key), str):
                    out.append(props[key])
    return out


def test_viewer_sends_names_escaped(run):
    with Viewer(load_run_view(run), port=0) as v:
        v.set_time(2.0)
        texts = _texts(f"ws://127.0.0.1:{v.port}/", f"http://127.0.0.1:{v.port}")
    assert any("onerror" in t for t in texts) and any("iframe" in t for t in texts)  # the names are shown
    assert any(FENCE in t for t in texts)  # the story's code block
    for t in texts:
        assert_inert(t)


def test_label_page_sends_names_escaped(run):
    with LabelSession(run, ["alice"], port=0) as session:
        url = session.urls()["alice"]
        port = session.port
        texts = _texts(f"ws://127.0.0.1:{port}/l/alice", f"http://127.0.0.1:{port}")
    assert url.startswith("http://")
    header = next(t for t in texts if "labels" in t)
    assert "&lt;iframe srcdoc" in header and "\\*\\*task\\*\\*" in header and "onerror" in header
    assert any("training takes" in t and "&lt;img" in t for t in texts)  # the loop's annotator, escaped
    for t in texts:
        assert_inert(t)


# -- in the browser ----------------------------------------------------------------------------------


PROBE = """() => {
    const made = [];
    for (const el of document.querySelectorAll('*')) {
        const attrs = Array.from(el.attributes).map(a => a.value).join(' ');
        if (/pwned|javascript:/.test(attrs) || el.tagName === 'IFRAME') made.push(el.outerHTML.slice(0, 200));
        if (['B', 'STRONG'].includes(el.tagName) && /^(folder|bold)$/.test(el.textContent)) made.push(el.outerHTML);
    }
    return {pwned: window.pwned === undefined ? null : String(window.pwned), made: made,
            text: document.body.textContent};
}"""


def _check_page(page, literal: list[str], shot: Path) -> str:
    """Wait for the names, give a payload time to run, then: no script ran, no element made, names literal."""
    page.get_by_text(re.compile("onerror")).first.wait_for(state="attached", timeout=LOAD_S * 1000)
    page.wait_for_timeout(3000)
    page.screenshot(path=str(shot))
    seen = page.evaluate(PROBE)
    assert seen["pwned"] is None, seen["pwned"]
    assert seen["made"] == [], seen["made"]
    flat = " ".join(seen["text"].split())
    for text in literal:
        assert " ".join(text.split()) in flat, text
    return flat


@pytest.mark.browser
def test_viewer_page_in_chromium_shows_names_literally(run, browser, tmp_path):
    with Viewer(load_run_view(run), port=0) as v:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        try:
            page.goto(v.url)
            page.get_by_text("Story", exact=True).first.click(timeout=LOAD_S * 1000)
            v.set_time(2.0)
            _check_page(page, [FOLDER.split("\n")[0], TASK, FEATURES["dist"], "<b>bold</b> |a|b|"],
                        tmp_path / "viewer.png")
        finally:
            page.close()


@pytest.mark.browser
def test_label_page_in_chromium_shows_names_literally(run, browser, tmp_path):
    with LabelSession(run, ["alice"], port=0) as session:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        try:
            page.goto(session.urls()["alice"])
            flat = _check_page(page, [TASK, LOOP_ANNOTATOR], tmp_path / "label.png")
            assert "alice labels r <img src=x onerror=\"window.pwned=1\"> [a](javascript:window.pwned=2)" in flat
        finally:
            page.close()


def test_proxy_pages_and_terminal_lines_show_names_escaped(run):
    import os
    import signal
    import subprocess
    import urllib.error
    import urllib.request

    with LabelSession(run, ["alice"], port=0, require_token=True) as session:
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{session.port}/", timeout=10)
        page = refused.value.read().decode()
    assert refused.value.code == 403 and "<title>jetx label: r &lt;img src=x onerror=" in page
    assert "<img" not in page and "<b>" not in page
    root = Path(__file__).resolve().parents[2]
    code = "import sys; from jetx.cli import main; main(sys.argv[1:])"
    proc = subprocess.Popen([sys.executable, "-c", code, "view", str(run), "--port", "0"], cwd=root,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(root), "PYTHONUNBUFFERED": "1"})
    lines: list[str] = []
    try:
        for line in proc.stdout:  # type: ignore[union-attr]
            lines.append(line)
            if "press Ctrl-C" in line or len(lines) > 5:
                break
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    # the folder's newlines shown as \x0a: the name cannot forge lines in the operator's terminal
    assert len(lines) == 3 and lines[0].startswith("jetx view: "), lines
    assert "\\x0a```\\x0a<b>folder (6 trajectories" in lines[0], lines
