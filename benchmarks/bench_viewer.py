#!/usr/bin/env python
"""Benchmark: does `jetx view` stay interactive with all trajectories of a run shown?

Starts the viewer on a free loopback port with every trajectory of a run shown (default: a synthetic
200-trajectory Chase run from `jetx.viz.scene.sample_run`), opens it in headless Chromium (Debian's
/usr/bin/chromium through playwright, software WebGL: SwiftShader), chooses a trajectory, presses Play and
counts for a few seconds:

* raf_fps: requestAnimationFrame callbacks per second (the page's frame rate);
* render_fps: frames per second in which WebGL actually drew (viser renders on demand, so this is the
  playback frame rate the user sees: at most the server's update rate);
* server_fps: playback updates per second the server sent.

Each playback rate in --rates is measured in turn, with the free camera and with the chase camera (which
moves the camera every update as well). The last line of output is one JSON object.

    python benchmarks/bench_viewer.py [--run RUN] [--seconds 5] [--rates 30 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--no-first-run"]

# Counts rAF callbacks and the rAF intervals in which any WebGL draw call happened.
COUNTER_JS = """
(() => {
  window.__jetx = {raf: 0, drawn: 0, drew: false};
  for (const C of [window.WebGLRenderingContext, window.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const name of ['drawArrays', 'drawElements', 'drawArraysInstanced', 'drawElementsInstanced']) {
      const orig = C.prototype[name];
      if (!orig) continue;
      C.prototype[name] = function(...a) { window.__jetx.drew = true; return orig.apply(this, a); };
    }
  }
  const tick = () => {
    const s = window.__jetx; s.raf += 1; if (s.drew) { s.drawn += 1; s.drew = false; }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
})();
"""

RENDERER_JS = """
(() => {
  const gl = document.createElement('canvas').getContext('webgl2') || document.createElement('canvas').getContext('webgl');
  if (!gl) return 'no webgl';
  const ext = gl.getExtension('WEBGL_debug_renderer_info');
  return ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
})()
"""


def browser_cpu_s() -> float:
    """CPU seconds (user + system) used so far by this process's live descendants: the browser's processes.

    Frame rates measured on a shared machine depend on what else runs; CPU time per rendered frame does
    not (much), so it is reported too, with the frame rate it would allow on one free core.
    """
    tick = os.sysconf("SC_CLK_TCK")
    children: dict[int, list[tuple[int, int]]] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        children.setdefault(int(fields[1]), []).append((int(name), int(fields[11]) + int(fields[12])))
    total, stack = 0, [os.getpid()]
    while stack:
        for pid, ticks in children.get(stack.pop(), []):
            total += ticks
            stack.append(pid)
    return total / tick


def measure(page, viewer, seconds: float) -> dict[str, float]:
    """rAF, render and server frame rates over `seconds` of playback, and browser CPU per rendered frame."""
    page.evaluate("window.__jetx.raf = 0; window.__jetx.drawn = 0;")
    f0 = viewer.frames_sent
    c0 = browser_cpu_s()
    t0 = time.perf_counter()
    time.sleep(seconds)
    counts = page.evaluate("({raf: window.__jetx.raf, drawn: window.__jetx.drawn})")
    dt = time.perf_counter() - t0
    cpu = browser_cpu_s() - c0
    per_frame = cpu / max(counts["drawn"], 1)
    return {"raf_fps": round(counts["raf"] / dt, 1), "render_fps": round(counts["drawn"] / dt, 1),
            "server_fps": round((viewer.frames_sent - f0) / dt, 1),
            "browser_cpu_share": round(cpu / dt, 2), "cpu_ms_per_frame": round(1000 * per_frame, 1),
            "fps_per_free_core": round(1.0 / per_frame, 1) if counts["drawn"] else 0.0}


def main() -> None:
    parser = argparse.ArgumentParser(description="frame rate of jetx view in headless Chromium")
    parser.add_argument("--run", type=Path, default=None, help="run folder (default: synthetic 200-trajectory run)")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[30.0, 60.0], help="playback update rates (Hz)")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--query", default="", help="URL query, e.g. '?fixedDpr=0.5' (viser's fixed pixel ratio)")
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    from jetx.viz.scene.run_view import load_run_view
    from jetx.viz.scene.sample_run import make_sample_run
    from jetx.viz.scene.viewer import Viewer

    tmp = tempfile.TemporaryDirectory()
    run_dir = args.run or make_sample_run(Path(tmp.name) / "bench-run", task="chase", n_trajectories=200)
    t_load = time.perf_counter()
    run = load_run_view(run_dir)
    viewer = Viewer(run, port=0)
    startup_s = time.perf_counter() - t_load
    results = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.add_init_script(COUNTER_JS)
            t0 = time.perf_counter()
            page.goto(viewer.url + "/" + args.query)
            page.wait_for_selector("canvas", timeout=30000)
            while not viewer.server.get_clients() and time.perf_counter() - t0 < 30:
                time.sleep(0.1)
            page.wait_for_function("window.__jetx.drawn > 0", timeout=30000)
            first_frame_s = time.perf_counter() - t0
            time.sleep(2.0)  # let the initial scene settle
            renderer = page.evaluate(RENDERER_JS)
            idle = measure(page, viewer, 2.0)
            for rate in args.rates:
                for camera in ("Free", "Chase"):
                    page.get_by_role("button", name=camera).click()
                    viewer.fps = rate
                    if not viewer.playing:
                        viewer.toggle_play()
                    time.sleep(0.5)
                    m = measure(page, viewer, args.seconds)
                    results.append({"rate_hz": rate, "camera": camera.lower(), **m})
                    print(json.dumps(results[-1]), flush=True)
            browser.close()
    finally:
        viewer.stop()
        tmp.cleanup()
    worst = min(r["render_fps"] for r in results if r["rate_hz"] >= 30) if results else 0.0
    summary = {
        "benchmark": "viewer_playback", "trajectories": len(run.trajectories),
        "path_segments": viewer.n_path_segments, "viewport": f"{args.width}x{args.height}", "query": args.query,
        "webgl_renderer": renderer, "cpus": os.cpu_count(), "machine": platform.machine(),
        "startup_s": round(startup_s, 2), "first_frame_s": round(first_frame_s, 2), "idle": idle,
        "playback": results, "min_render_fps": worst, "ok_30fps": bool(worst >= 30.0),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
