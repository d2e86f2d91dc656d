"""The viser web viewer: its state logic, the `jetx view` process, and the page in headless Chromium."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.viz.scene.paths import to_scene
from jetx.viz.scene.run_view import load_run_view
from jetx.viz.scene.sample_run import make_sample_run
from jetx.viz.scene.viewer import Viewer
from jetx.web.net import check_port_free

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_sample_run(tmp_path_factory.mktemp("viewer") / "chase", task="chase", n_trajectories=16, seed=7)


def viewer_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith("jetx-view")]


def test_viewer_state_filters_selection_and_playback(run_dir: Path) -> None:
    view = load_run_view(run_dir)
    v = Viewer(view, port=0)
    try:
        assert v.url.startswith("http://127.0.0.1:") and v.port > 0
        assert v.shown_ids == view.ids
        best = max(view.trajectories, key=lambda t: t.oracle_return)
        assert v.selected_id == best.id
        # leaf filter: exactly the trajectories visiting the leaf, and the selection follows
        leaf = int(view.traj(view.ids[-1]).leaves[-1])
        v._leaf_dd.value = str(leaf)
        assert v.shown_ids == [t.id for t in view.select(leaf=leaf)]
        assert v.selected_id in v.shown_ids
        # episode range
        v._leaf_dd.value = "any"
        v._ep_sl.value = (3, 6)
        assert v.shown_ids == [3, 4, 5, 6]
        v._ep_sl.value = (0, 15)
        # return range that nothing passes: no trajectory chosen, jets hidden
        v._ret_sl.value = (v._ret_sl.max, v._ret_sl.max)
        assert v.shown_ids == [] or all(view.traj(i).oracle_return >= v._ret_sl.max - 1e-9 for i in v.shown_ids)
        v._ret_sl.value = (v._ret_sl.min, v._ret_sl.max)
        assert len(v.shown_ids) == len(view.ids)
        # colour toggle re-sends the paths; segment count is independent of the colouring only for 'leaf'
        n_leaf = v.n_path_segments
        v._color_dd.value = "oracle return"
        assert v.n_path_segments <= n_leaf and "oracle return" in v._legend.content
        v._color_dd.value = "leaf"
        # choose a trajectory, pose at a time: the EJ mesh sits where the track says
        v.select(5)
        traj = view.traj(5)
        assert v.playback.time_slider.max == traj.length
        v.set_time(7.25)
        assert np.allclose(v._ej.position, to_scene(traj.ej.position(7.25)), atol=1e-6)
        assert f"step **7** of {traj.length}" in v._now_md.content
        assert f"leaf {traj.leaves[7]}" in v._now_md.content and "if " in v._now_md.content
        # playback advances time, pause stops it
        v.set_time(0.0)
        v.toggle_play()
        time.sleep(0.6)
        v.toggle_play()
        t_paused = v.time
        assert 0.2 < t_paused < 2.0 and not v.playing
        time.sleep(0.3)
        assert v.time == t_paused
        with pytest.raises(JetxError, match="trajectory 77 does not exist"):
            v.select(77)
    finally:
        v.stop()
    assert viewer_threads() == []
    check_port_free("127.0.0.1", v.port)  # released


def test_viewer_rejects_bad_input_in_one_line(run_dir: Path) -> None:
    view = load_run_view(run_dir)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        with pytest.raises(JetxError, match=rf"cannot listen on 127.0.0.1:{busy}: already in use"):
            Viewer(view, port=busy)
    with pytest.raises(JetxError, match="leaf 13 does not exist"):
        Viewer(view, port=0, leaf=13)
    with pytest.raises(JetxError, match="trajectory 40 does not exist"):
        Viewer(view, port=0, traj=40)
    assert viewer_threads() == []


@pytest.mark.parametrize("args, message", [
    (["--traj", str(2**70)], "Invalid value for '--traj'"), (["--traj", "-1"], "Invalid value for '--traj'"),
    (["--leaf", str(2**70)], "Invalid value for '--leaf'"), (["--leaf", "0"], "Invalid value for '--leaf'"),
    (["--update", str(2**70)], "does not exist"), (["--port", "65536"], "Invalid value for '--port'")])
def test_cli_refuses_out_of_range_numbers_in_one_line(run_dir: Path, args: list[str], message: str,
                                                      capsys: pytest.CaptureFixture) -> None:
    from jetx.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["view", str(run_dir), "--port", "0", *args])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and err.startswith("error: ") and message in err and "\n" not in err, err


def _start_cli(args: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "jetx.cli", "view", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 30
    line = ""
    while time.time() < deadline:
        line = proc.stdout.readline()
        if "http://" in line or not line:
            break
    m = re.search(r"(http://\S+)", line)
    if not m:
        proc.kill()
        raise AssertionError(f"no URL printed: {line!r} {proc.stderr.read()}")
    return proc, m.group(1)


def test_cli_serves_warns_off_loopback_and_stops_on_ctrl_c(run_dir: Path) -> None:
    db = run_dir / "run.sqlite"
    mtime = db.stat().st_mtime_ns
    proc, url = _start_cli([str(run_dir), "--port", "0", "--host", "0.0.0.0"])
    try:
        with urllib.request.urlopen(url, timeout=10) as resp:
            assert resp.status == 200 and b"<html" in resp.read().lower()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "anyone who can reach this port can see the run" in err
    assert "jetx view: stopped" in out
    assert db.stat().st_mtime_ns == mtime  # never written
    res = subprocess.run([sys.executable, "-m", "jetx.cli", "view", str(run_dir), "--leaf", "99"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.strip().startswith("error: leaf 99 does not exist")
    assert len(res.stderr.strip().splitlines()) == 1


def _colourful_pixels(png: bytes, region: tuple[int, int, int, int]) -> int:
    """Pixels in region (x0, y0, x1, y1) with clearly saturated colour (paths; grid and UI are grey/white)."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    x0, y0, x1, y1 = region
    sub = img[y0:y1, x0:x1]
    sat = sub.max(axis=2) - sub.min(axis=2)
    return int(np.sum(sat > 60))


def _descendant_pids(root: int) -> set[int]:
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = open(f"/proc/{name}/stat").read()
            except OSError:
                continue
            kids.setdefault(int(stat[stat.rindex(")") + 2 :].split()[1]), []).append(int(name))
    out, stack = set(), [root]
    while stack:
        for c in kids.get(stack.pop(), []):
            out.add(c)
            stack.append(c)
    return out


@pytest.mark.browser
def test_page_in_headless_chromium_shows_gui_and_paths(run_dir: Path, tmp_path: Path) -> None:
    playwright = pytest.importorskip("playwright.sync_api")
    pytest.importorskip("PIL")
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed")
    view = load_run_view(run_dir)
    v = Viewer(view, port=0)
    try:
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=30000)
            deadline = time.time() + 30
            while not v.server.get_clients() and time.time() < deadline:
                time.sleep(0.1)
            assert v.server.get_clients(), "the page never connected"
            for label in ["Colour by", "Visits leaf", "Return range", "Episodes", "Trajectory", "Time (s)",
                          "Speed", "RJ paths", "Jet size (x life)"]:
                # attached, not necessarily visible: the panel may be taller than the headless window
                page.get_by_text(label, exact=True).first.wait_for(state="attached", timeout=60000)
            for name in ["Play", "Chase", "Top", "Free"]:
                page.get_by_role("button", name=name).wait_for(timeout=15000)
            page.get_by_text(re.compile(r"showing 16 of 16 trajectories")).wait_for(timeout=15000)
            page.get_by_text(re.compile(r"predicted -?\d")).first.wait_for(timeout=15000)
            # top view of everything shown, then count colourful pixels left of the GUI panel
            v.select(v.shown_ids[0])
            page.get_by_role("button", name="Top").click()
            time.sleep(3.0)
            region = (0, 150, 800, 800)  # below the toast, left of the panel
            full = page.screenshot()
            (tmp_path / "viewer.png").write_bytes(full)
            n_all = _colourful_pixels(full, region)
            assert n_all > 1500, f"paths not visible: {n_all} coloured pixels"
            # negative control: only the chosen trajectory -> far fewer coloured pixels
            v._only_sel_cb.value = True
            time.sleep(2.0)
            n_one = _colourful_pixels(page.screenshot(), region)
            assert n_one < 0.6 * n_all, (n_one, n_all)
            v._only_sel_cb.value = False
            # Play from the browser: the server's time advances and the button says Pause
            page.get_by_role("button", name="Play").click()
            page.get_by_role("button", name="Pause").wait_for(timeout=10000)
            t0 = v.time
            time.sleep(1.0)
            assert v.time > t0
            page.get_by_role("button", name="Pause").click()
            browser_pids = _descendant_pids(os.getpid())
            browser.close()
    finally:
        v.stop()
    time.sleep(0.5)
    left = [pid for pid in browser_pids if Path(f"/proc/{pid}").exists()
            and b"chromium" in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert left == [], f"chromium processes left: {left}"
    assert viewer_threads() == []
