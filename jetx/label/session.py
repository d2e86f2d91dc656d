"""`jetx label`: a browser labelling session over a run, one viser page per annotator.

The page shows the annotator's next pair (`jetx.label.queue`) as two flights, **A** (blue) and **B**
(orange), played back together on one clock, side by side or overlaid, with `jetx view`'s ground, jet
meshes, interpolation and camera presets (overview, top, chase either jet, free), playback speed and
a scrub bar, and a strip of altitude, distance to the reference jet and g over time for both. The
expert answers **A better**, **B better**, **about the same** or **skip**, optionally with a
confidence, by button or key (viser hotkeys: A, B, S, X; U undoes the last answer; P plays or pauses;
O toggles the layout; 1/2/3 set the confidence, 0 clears it).

Every answer is committed to the run store at once, in one transaction, with the annotator's name, the
time and the seconds the pair was on screen (`jetx.label.answers.record_answer`); the queue is then
rebuilt from the store. So closing the tab, reloading it, or killing the server loses nothing, and a
new session continues where the last one stopped. All tabs of one annotator show the same pair.

Nothing on the page names a trajectory, its episode, its return or the reward tree's opinion: a label
should reflect the flights only (the ids are in the collapsed "Details" folder for the curious).

Layout of the process: one `LabelApp` (a viser server on a private Unix socket, `jetx.web.backend`) per
annotator, and `jetx.label.proxy.TokenProxy` on the public ``host:port`` as the only listener: it refuses
requests from other sites (`jetx.web.guard`), routes each browser to its annotator and, in token mode,
checks the per-session token. While a `jetx train --annotator human` loop waits on
labels, its pairs come first in the queue and the page says so; when they are answered it says that it
waits for the loop to fly the next episode.

Concurrency: viser runs GUI callbacks on its worker threads; playback and store polling run on two
more; every change of session state happens under one re-entrant lock. Store access opens a short-lived
connection each time (SQLite connections are per thread), so several annotators, in this process or
others, write to one run safely (WAL, BEGIN IMMEDIATE, 30 s busy timeout).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from jetx.trainer.loop.annotators import ANY_HUMAN, check_annotator
from jetx.errors import JetxError
from jetx.label import answers as A
from jetx.label.proxy import Route, TokenProxy, new_token
from jetx.web.backend import PrivateViser, log_callback_error
from jetx.label.queue import DEFAULT_K_BATCH, MODES, Pair, build_queue, pair_key
from jetx.trainer.loop.query import check_strategy
from jetx.trainer.loop.store import RunStore, store_path
from jetx.trainer.flight.trajectory import Trajectory
from jetx.viz.scene.mesh import JET_LENGTH_M, jet_mesh
from jetx.viz.scene.playback import SLIDER_HZ, advance, move_camera, playback_frames
from jetx.viz.scene.paths import (
    RJ_SAMPLES_PER_STEP,
    SCENE_UNIT_M,
    SELECTED_SAMPLES_PER_STEP,
    Extent,
    chase_camera,
    extent,
    segments,
    to_scene,
    top_camera,
)
from jetx.viz.scene.run_view import TrajView
from jetx.viz.scene.viewer import DEFAULT_FPS, SPEEDS, add_ground, check_port_free, is_loopback

DEFAULT_PORT = 8090
A_RGB = (30, 90, 200)
B_RGB = (225, 115, 15)
A_RJ_RGB = (120, 150, 205)
B_RJ_RGB = (215, 170, 125)
LAYOUTS = ("Side by side", "Overlaid")
CAMERAS = ("Overview", "Top", "Chase A", "Chase B", "Free")
CONFIDENCE_LEVELS = (("unsure", 1.0 / 3.0), ("fairly sure", 2.0 / 3.0), ("sure", 1.0))
SHORTCUTS = (("A", "A better"), ("B", "B better"), ("S", "about the same"), ("X", "skip (ask again later)"),
             ("U", "undo the last answer"), ("P", "play / pause"), ("O", "side by side / overlaid"),
             ("1 2 3", "confidence: unsure / fairly sure / sure"), ("0", "no confidence"))
STRIP = (("alt", "altitude", "m"), ("dist", "distance to RJ", "m"), ("g", "g load", "g"))
MIN_ANSWER_S = 1.0  # ignore an answer this soon after a pair appears: a double press, not a judgement


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("*", "\\*").replace("_", "\\_")


# -- pure pieces (tested without a browser) -----------------------------------------------------------


def traj_view(tr: Trajectory, traj_id: int) -> TrajView:
    """A trajectory as the 3D pieces of `jetx view` take it (no tree: labellers see flights only)."""
    T = tr.length
    return TrajView(id=int(traj_id), episode=tr.info.get("episode"), task=tr.task,
                    states=np.asarray(tr.states, dtype=np.float64),
                    features=np.asarray(tr.features, dtype=np.float64).reshape(T, -1),
                    oracle_rewards=np.asarray(tr.oracle_rewards, dtype=np.float64),
                    leaves=np.zeros(T, np.int64), predicted=np.full(T, np.nan), end_reason=tr.end_reason)


def strip_series(view: TrajView) -> dict[str, np.ndarray]:
    """Key quantities at the state times 0..T: altitude (m), EJ-RJ distance (m), g load.

    Altitude and distance come from the states, so they match the playback exactly; g is the g_force
    feature of each transition, shown at the transition's end (and its first value at t = 0).
    """
    from jetx.trainer.flight.features import FEATURE_INDEX
    from jetx.trainer.flight.state import EJ_POS, RJ_POS

    s = view.states
    alt = s[:, EJ_POS][:, 2]
    dist = np.linalg.norm(s[:, EJ_POS] - s[:, RJ_POS], axis=1)
    gf = view.features[:, FEATURE_INDEX["g_force"]] if view.length else np.zeros(0)
    g = np.concatenate([gf[:1], gf]) if view.length else np.full(len(s), np.nan)
    return {"alt": alt, "dist": dist, "g": g}


def strip_data(sa: dict[str, np.ndarray], sb: dict[str, np.ndarray], t: float) -> dict[str, tuple[np.ndarray, ...]]:
    """uPlot data per quantity: (time, A, B, A now, B now) on whole seconds plus the playback time t.

    A flight that has ended has NaN there (no line); the "now" series are NaN except at t, where they
    mark each flight's current value.
    """
    n_a, n_b = len(sa["alt"]), len(sb["alt"])
    t_max = max(n_a, n_b) - 1
    t = float(np.clip(t, 0.0, t_max))
    x = np.union1d(np.arange(t_max + 1, dtype=np.float64), [t])
    k = int(np.searchsorted(x, t))
    out = {}
    for key in sa:
        cols = []
        for s in (sa[key], sb[key]):
            grid = np.arange(len(s), dtype=np.float64)
            y = np.interp(x, grid, s)
            y[x > grid[-1] + 1e-9] = np.nan
            cols.append(y)
        now = [np.full(len(x), np.nan), np.full(len(x), np.nan)]
        for c, col in enumerate(cols):
            now[c][k] = col[k]
        out[key] = (x, cols[0], cols[1], now[0], now[1])
    return out


def strip_scales(ya: np.ndarray, yb: np.ndarray, t_max: float) -> dict[str, dict[str, Any]]:
    """uPlot scales of one strip chart: x = 0..t_max seconds (not dates), y = the values' range + 5 %."""
    vals = np.concatenate([ya, yb])
    vals = vals[np.isfinite(vals)]
    lo, hi = (float(vals.min()), float(vals.max())) if len(vals) else (0.0, 1.0)
    pad = 0.05 * (hi - lo) if hi > lo else max(1.0, 0.05 * abs(hi))
    return {"x": {"time": False, "range": (0.0, float(max(t_max, 1.0)))}, "y": {"range": (lo - pad, hi + pad)}}


def pair_layout(a: TrajView, b: TrajView, task: str, layout: str) -> tuple[np.ndarray, Extent]:
    """(offset of B in scene units, extent of both): overlaid B stays put; side by side B moves east of A
    with a gap and is centred on A north-south, each flight keeping its own ground frame."""
    land = task == "land"
    ea, eb = extent([a], include_runway=land), extent([b], include_runway=land)
    off = np.zeros(3)
    if layout == LAYOUTS[0]:
        gap = max(1.0, 0.15 * max(ea.size, eb.size))
        off[0] = float(ea.hi[0] - eb.lo[0]) + gap
        off[1] = float(ea.centre[1] - eb.centre[1])
    lo = np.minimum(ea.lo, eb.lo + off)
    hi = np.maximum(ea.hi, eb.hi + off)
    return off, Extent(lo, hi)


def pair_camera(ext: Extent, aspect: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) of the oblique view of both flights from the south-south-west.

    Unlike the viewer's overview (which looks at the ground under a whole run) it aims at the flights'
    mid-height and frames their horizontal extent, backing off for narrow views (`aspect` = width /
    height of the 3D view), so two flights at altitude fill the picture.
    """
    c = ext.centre.astype(np.float64).copy()
    d = 0.85 * ext.size * max(1.0, 1.25 / max(float(aspect), 0.2))
    # from the south-south-west, so side-by-side flights (B east of A) spread across the picture
    return c + np.array([-0.25 * d, -0.85 * d, 0.45 * d]), c


@dataclass
class _Shown:
    """The pair on screen, with everything its drawing needs."""

    pair: Pair
    a: TrajView
    b: TrajView
    sa: dict[str, np.ndarray]
    sb: dict[str, np.ndarray]
    offset: np.ndarray
    ext: Extent

    @property
    def t_max(self) -> float:
        return float(max(self.a.length, self.b.length))


# -- one annotator's page --------------------------------------------------------------------------


class LabelApp:
    """One annotator's labelling page over a run: a viser server on a private Unix socket (see the module
    docstring); `backend` is the socket's path, for the proxy.

    Args:
        run_dir: the run folder.
        annotator: who answers (a valid name, see `jetx.label.answers.check_annotator`).
        mode: queue mode, 'online' or 'all' (`jetx.label.queue`).
        budget: cap on this annotator's answers in the run (None: no cap).
        query: pair-selection strategy after the replayed pairs (`jetx.trainer.loop.query`; 'random': the
            queue mode's own order).
        fps: playback updates per second.
        poll_s: how often the store is checked for changes made elsewhere.
        min_answer_s: answers this soon after a pair appears are ignored (double clicks).
    """

    def __init__(self, run_dir: str | Path, annotator: str, mode: str = "online", budget: int | None = None,
                 fps: float = DEFAULT_FPS, poll_s: float = 1.0, min_answer_s: float = MIN_ANSWER_S,
                 query: str = "random") -> None:
        self.run_dir = store_path(run_dir).parent
        self.annotator = check_annotator(annotator)
        if mode not in MODES:
            raise JetxError(f"unknown queue {mode!r}; queues are: {', '.join(MODES)}")
        if budget is not None and budget < 1:
            raise JetxError(f"--budget must be >= 1, got {budget}")
        self.mode, self.budget, self.query = mode, budget, check_strategy(query)
        self.fps, self.poll_s, self.min_answer_s = float(fps), float(poll_s), float(min_answer_s)
        with self._store() as store:
            config = store.config
            self.task = str(config.get("task") or "chase")
            self.seed = int(config.get("seed") or 0) & 0xFFFFFFFF
            train = config.get("train") if isinstance(config.get("train"), dict) else {}
            episodes, prefs = train.get("episodes"), train.get("prefs")
            self.k_batch = max(1, math.ceil(prefs / episodes)) if episodes and prefs else DEFAULT_K_BATCH
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._views: dict[int, TrajView] = {}
        self._pending_key: tuple[int, float] | None = None
        self._state: A.RunState | None = None
        self._queue: list[Pair] = []
        self._shown: _Shown | None = None
        self._deferred: list[tuple[int, int]] = []
        self._front: tuple[int, int] | None = None
        self._answered = 0
        self._since = time.monotonic()
        self._shown_at = time.monotonic()
        self._spent = 0.0
        self._n_clients = 0
        self._t = 0.0
        self._playing = False
        self._speed = 1.0
        self._size = 10.0
        self._layout = LAYOUTS[0]
        self._confidence: float | None = None
        self._message = ""
        self._cam_mode: dict[int, str] = {}
        self._slider_echo = False
        self._last_done = -1
        self.answers_this_session = 0

        self._backend = PrivateViser(f"jetx label: {annotator}", name=f"jetx label: {annotator}")
        self.server = self._backend.server
        self.backend = self._backend.socket_path
        try:
            self._build_scene()
            self._build_gui()
            self.server.on_client_connect(self._on_connect)
            self.server.on_client_disconnect(self._on_disconnect)
            with self._lock:
                self._tidy()
                self._refresh(force=True)
        except BaseException:
            self._backend.stop()
            raise
        self._threads = [threading.Thread(target=self._playback_loop, name="jetx-label-playback", daemon=True),
                         threading.Thread(target=self._poll_loop, name="jetx-label-poll", daemon=True)]
        for th in self._threads:
            th.start()

    # -- lifecycle -----------------------------------------------------------------------------------

    def stop(self) -> None:
        """Stop the threads and the viser server."""
        if self._stop.is_set():
            return
        self._stop.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self._backend.stop()

    @contextlib.contextmanager
    def _store(self, readonly: bool = True) -> Iterator[RunStore]:
        store = RunStore.open(self.run_dir, readonly=readonly)
        try:
            yield store
        finally:
            store.close()

    # -- what tests and the CLI read -----------------------------------------------------------------

    @property
    def current(self) -> Pair | None:
        """The pair on screen (None while there is nothing to answer)."""
        with self._lock:
            return None if self._shown is None else self._shown.pair

    @property
    def status_text(self) -> str:
        """The status line shown above the answer buttons."""
        with self._lock:
            return self._status_md.content

    @property
    def answered(self) -> int:
        """This annotator's answers in the run."""
        with self._lock:
            return self._answered

    def answer(self, choice: str) -> None:
        """Answer the pair on screen as the buttons do: 'A', 'B', 'same' or 'skip' (for scripts and tests)."""
        fn = {"A": lambda: self._answer(1.0), "B": lambda: self._answer(0.0), "same": lambda: self._answer(0.5),
              "skip": self._skip}.get(choice)
        if fn is None:
            raise JetxError(f"unknown answer {choice!r}: use A, B, same or skip")
        with self._lock:
            self._shown_at = -math.inf  # a scripted answer is deliberate, not a double click
            fn()

    def undo(self) -> None:
        """Withdraw the annotator's last answer, as the Undo button does (JetxError if it cannot be)."""
        with self._lock:
            self._undo()

    # -- scene ---------------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        mesh = jet_mesh()
        verts = mesh.vertices / SCENE_UNIT_M
        self._frames = {side: scene.add_frame(f"/{side}", show_axes=False) for side in ("a", "b")}
        self._jets: dict[str, Any] = {}
        for side, ej_rgb, rj_rgb in (("a", A_RGB, A_RJ_RGB), ("b", B_RGB, B_RJ_RGB)):
            for jet, rgb in (("ej", ej_rgb), ("rj", rj_rgb)):
                self._jets[side + jet] = scene.add_mesh_simple(
                    f"/{side}/{jet}", verts, mesh.faces, color=rgb, flat_shading=True, scale=self._size,
                    cast_shadow=False, receive_shadow=False, visible=False)
            letter = side.upper()
            scene.add_label(f"/{side}/ej/label", letter, position=(0.0, 0.0, 0.006), font_screen_scale=1.4)
            scene.add_label(f"/{side}/rj/label", f"{letter}: RJ", position=(0.0, 0.0, 0.006),
                            font_screen_scale=0.7)
        cam = self.server.initial_camera
        cam.up = (0.0, 0.0, 1.0)
        cam.near = 0.002
        cam.far = 2000.0

    def _draw_pair(self, shown: _Shown) -> None:
        """Paths, ground and start labels of the pair; the jets move in `_set_time`."""
        scene = self.server.scene
        runway = ((0.0, 0.0), (float(shown.offset[0]), float(shown.offset[1]))) if self.task == "land" else ()
        if self._layout == LAYOUTS[1]:
            runway = runway[:1]
        add_ground(scene, shown.ext, self.task, runway_shifts=runway or ((0.0, 0.0),))
        self._frames["a"].position = (0.0, 0.0, 0.0)
        self._frames["b"].position = tuple(float(v) for v in shown.offset)
        for side, view, ej_rgb, rj_rgb in (("a", shown.a, A_RGB, A_RJ_RGB), ("b", shown.b, B_RGB, B_RJ_RGB)):
            seg, _ = segments(view.ej, SELECTED_SAMPLES_PER_STEP)
            scene.add_line_segments(f"/{side}/ej_path", seg, ej_rgb, thickness=4.0, thickness_units="screen")
            rseg, _ = segments(view.rj, RJ_SAMPLES_PER_STEP)
            moving = np.linalg.norm(rseg[:, 1] - rseg[:, 0], axis=1) > 1e-6 if len(rseg) else np.zeros(0, bool)
            if np.any(moving):
                scene.add_line_segments(f"/{side}/rj_path", rseg[moving], rj_rgb, thickness=2.0,
                                        thickness_units="screen")
            else:
                scene.add_line_segments(f"/{side}/rj_path", np.zeros((1, 2, 3), np.float32), rj_rgb,
                                        thickness=0.1, thickness_units="screen", visible=False)
            start = to_scene(view.states[0, 0:3])
            scene.add_label(f"/{side}/start", f"{side.upper()} start", position=tuple(float(v) for v in start),
                            font_screen_scale=0.8)
            for jet in ("ej", "rj"):
                self._jets[side + jet].visible = True
        pos, look = pair_camera(shown.ext)
        cam = self.server.initial_camera
        cam.position = tuple(float(v) for v in pos)
        cam.look_at = tuple(float(v) for v in look)
        for client in self.server.get_clients().values():
            mode = self._cam_mode.get(client.client_id, "Overview")
            if mode in ("Overview", "Top"):
                self._apply_camera(client, mode)

    def _hide_pair(self) -> None:
        for handle in self._jets.values():
            handle.visible = False
        scene = self.server.scene
        for side in ("a", "b"):
            for part in ("ej_path", "rj_path", "start"):
                scene.remove_by_name(f"/{side}/{part}")

    # -- GUI -----------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        with contextlib.suppress(Exception):
            gui.configure_theme(control_width="large", show_share_button=False)
        self._head_md = gui.add_markdown(
            f"**{self.annotator}** labels **{_md(self.run_dir.name)}** ({self.task})  \n"
            "Which flight handles the task better?")
        self._progress = gui.add_progress_bar(0.0, color="blue")
        self._progress_md = gui.add_markdown("")
        self._status_md = gui.add_markdown("")
        with gui.add_folder("Answer"):
            self._a_btn = gui.add_button("A better  [A]", color="blue")
            self._b_btn = gui.add_button("B better  [B]", color="orange")
            self._same_btn = gui.add_button("About the same  [S]", color="gray")
            self._skip_btn = gui.add_button("Skip  [X]")
            self._conf_bg = gui.add_button_group("Confidence", [name for name, _ in CONFIDENCE_LEVELS] + ["none"])
            self._conf_md = gui.add_markdown("confidence: not given (optional)")
            self._undo_btn = gui.add_button("Undo last answer  [U]", color="red")
            self._msg_md = gui.add_markdown("")
        with gui.add_folder("Playback"):
            self._time_sl = gui.add_slider("Time (s)", min=0.0, max=1.0, step=0.05, initial_value=0.0)
            self._play_btn = gui.add_button("Pause  [P]")
            self._speed_dd = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self._loop_cb = gui.add_checkbox("Loop", True)
        with gui.add_folder("View"):
            self._layout_bg = gui.add_button_group("Layout  [O]", LAYOUTS)
            self._cam_bg = gui.add_button_group("Camera", CAMERAS)
            self._size_sl = gui.add_slider("Jet size (x life)", min=1.0, max=40.0, step=1.0, initial_value=self._size)
            self._view_md = gui.add_markdown("")
        # The strip of key quantities over time: its own panel, so answers and curves are both in sight.
        self._strip_panel = gui.add_panel()
        with self._strip_panel.add_tab("Over time"):
            self._plots = {}
            for key, title, unit in STRIP:
                self._plots[key] = gui.add_uplot(
                    data=(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, np.nan), np.full(2, np.nan)),
                    series=({"label": "t (s)"},
                            {"label": "A", "stroke": "#1e5ac8", "width": 2, "points": {"show": False}},
                            {"label": "B", "stroke": "#e1730f", "width": 2, "points": {"show": False}},
                            {"label": "A now", "stroke": "#1e5ac8", "width": 0,
                             "points": {"show": True, "size": 8, "fill": "#1e5ac8"}},
                            {"label": "B now", "stroke": "#e1730f", "width": 0,
                             "points": {"show": True, "size": 8, "fill": "#e1730f"}}),
                    title=f"{title} ({unit})", height=150, legend={"show": False})
        # Both panels docked (strip left, controls right), so nothing covers the flights in between.
        gui.main_panel.dock_right()
        self._strip_panel.dock_left()
        self._strip_panel.set_width(360)
        with gui.add_folder("Keys", expand_by_default=False):
            rows = "\n".join(f"| {k} | {d} |" for k, d in SHORTCUTS)
            gui.add_markdown(f"| key | action |\n| --- | --- |\n{rows}")
        with gui.add_folder("Details", expand_by_default=False):
            self._details_md = gui.add_markdown("")

        g = self._guarded
        self._a_btn.on_click(g(lambda _: self._answer(1.0)))
        self._b_btn.on_click(g(lambda _: self._answer(0.0)))
        self._same_btn.on_click(g(lambda _: self._answer(0.5)))
        self._skip_btn.on_click(g(lambda _: self._skip()))
        self._undo_btn.on_click(g(lambda _: self._undo()))
        self._conf_bg.on_click(g(lambda _: self._set_confidence(self._conf_bg.value)))
        self._time_sl.on_update(g(self._on_slider))
        self._play_btn.on_click(g(lambda _: self._toggle_play()))
        self._speed_dd.on_update(g(lambda _: self._on_speed()))
        self._layout_bg.on_click(g(lambda _: self._set_layout(self._layout_bg.value)))
        self._cam_bg.on_click(g(self._on_camera))
        self._size_sl.on_update(g(lambda _: self._on_size()))
        # Keyboard shortcuts: viser's command hotkeys (ignored while typing in a text field).
        keys: list[tuple[str, str, Callable[[], None]]] = [
            ("A", "A better", lambda: self._answer(1.0)),
            ("B", "B better", lambda: self._answer(0.0)),
            ("S", "About the same", lambda: self._answer(0.5)),
            ("X", "Skip this pair", self._skip),
            ("U", "Undo the last answer", self._undo),
            ("P", "Play / pause", self._toggle_play),
            ("O", "Side by side / overlaid", lambda: self._set_layout(
                LAYOUTS[1] if self._layout == LAYOUTS[0] else LAYOUTS[0])),
            ("0", "No confidence", lambda: self._set_confidence("none")),
        ] + [(str(i + 1), f"Confidence: {name}", (lambda n=name: self._set_confidence(n)))
             for i, (name, _) in enumerate(CONFIDENCE_LEVELS)]
        for key, label, fn in keys:
            cmd = gui.add_command(label, hotkey=key)  # type: ignore[arg-type]
            cmd.on_trigger(g(lambda _, fn=fn: fn()))

    def _guarded(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        """Run a callback under the session lock; a bad answer becomes a message, not a dead thread, and a
        browser event the page cannot apply one log line (`jetx.web.backend.log_callback_error`)."""

        def run(event: Any) -> None:
            with self._lock:
                try:
                    fn(event)
                except JetxError as exc:
                    self._say(f"not saved: {exc}")
                except Exception as exc:
                    log_callback_error(f"jetx label: {self.annotator}", exc)

        return run

    def _say(self, text: str) -> None:
        self._message = text
        self._msg_md.content = _md(text)

    # -- queue and state -----------------------------------------------------------------------------

    def _tidy(self) -> None:
        """Fold finished hand-overs with the loop into ordinary preferences (see answers.collect_stale)."""
        with self._store(readonly=False) as store:
            A.collect_stale(store)

    def _refresh(self, force: bool = False) -> None:
        """Re-read the store; rebuild the queue and the screen if anything changed (or `force`)."""
        with self._store() as store:
            state = A.read_state(store, self.annotator)
            if not force and self._state is not None and state.signature == self._state.signature:
                return
            self._state = state
            pending = state.pending
            if pending is not None and self._pending_key != (pending.traj_id, pending.created):
                self._views.pop(pending.traj_id, None)  # a new pending flight replaces a stale view
                self._views[pending.traj_id] = traj_view(pending.trajectory, pending.traj_id)
                self._pending_key = (pending.traj_id, pending.created)
            data = None if self.query == "random" else A.query_data(store, self.annotator)
            self._queue = build_queue(state.traj_ids, state.answers, self.annotator, self.mode, state.requests,
                                      self.k_batch, self.seed, self._deferred, self.budget, self.query, data)
            if self.mode == "online" and self._feeds_loop(state):
                # While the loop trains on this annotator's answers, their effort goes to its pairs only.
                self._queue = [p for p in self._queue if p.source == "training"]
            self._answered = len({pair_key(a, b) for a, b, who in state.answers if who == self.annotator})
            nxt = self._pick()
            if nxt is not None:
                for tid in (nxt.a, nxt.b):
                    if tid not in self._views:
                        self._views[tid] = traj_view(store.trajectory(tid), tid)
        if state.episodes_done != self._last_done:
            if self._last_done >= 0:
                self._tidy()
            self._last_done = state.episodes_done
        current = None if self._shown is None else self._shown.pair
        if nxt is None:
            if current is not None:
                self._shown = None
                self._hide_pair()
                self._playing = False
        elif current is None or current.key != nxt.key or current.a != nxt.a or current.source != nxt.source:
            self._show(nxt)
        elif current != nxt:
            self._shown.pair = nxt  # type: ignore[union-attr]
        self._update_texts()

    def _feeds_loop(self, state: A.RunState | None) -> bool:
        """Whether a running `jetx train` loop takes this annotator's answers."""
        return (state is not None and state.status == "running"
                and state.loop_annotator in (ANY_HUMAN, self.annotator))

    def _pick(self) -> Pair | None:
        """The pair to show: the one on screen if still queued, else the undone one, else the first."""
        if not self._queue:
            return None
        keys = {p.key: p for p in self._queue}
        if self._front is not None and self._front in keys:
            return keys[self._front]
        if self._shown is not None and self._shown.pair.key in keys:
            cur = keys[self._shown.pair.key]
            # a training pair always goes first; an ordinary pair on screen stays until answered
            if self._queue[0].source != "training" or cur.source == "training":
                return cur
        return self._queue[0]

    def _show(self, pair: Pair) -> None:
        a, b = self._views[pair.a], self._views[pair.b]
        off, ext = pair_layout(a, b, self.task, self._layout)
        self._shown = _Shown(pair, a, b, strip_series(a), strip_series(b), off, ext)
        self._front = None
        self._since = time.monotonic()
        self._spent = 0.0
        self._set_confidence("none")
        self._draw_pair(self._shown)
        self._time_sl.max = max(self._shown.t_max, 1.0)
        self._playing = True
        self._play_btn.label = "Pause  [P]"
        self._set_time(0.0)
        self._push_slider(0.0)
        self._update_strip(force=True)
        # Measured from here, after the drawing: a second click or key that was queued behind the answer
        # that brought this pair runs right after it, and must not answer a pair nobody has seen yet.
        self._shown_at = time.monotonic()

    def _time_on_screen(self) -> float:
        """Seconds the current pair has been visible in at least one browser tab."""
        extra = time.monotonic() - self._since if self._n_clients > 0 else 0.0
        return self._spent + extra

    def _update_texts(self) -> None:
        state = self._state
        total = self.budget if self.budget is not None else self._answered + len(self._queue)
        frac = 100.0 * min(self._answered, total) / total if total else 100.0
        self._progress.value = float(frac)
        left = len(self._queue)
        self._progress_md.content = (f"answered **{self._answered}** / {total}"
                                     + ("" if self.budget is None else " (budget)")
                                     + f" · {left} pair{'s' if left != 1 else ''} in the queue")
        shown = self._shown
        training = state is not None and state.loop_annotator not in (None, "oracle")
        feeds = self._feeds_loop(state)
        if shown is not None and shown.pair.source == "training":
            n_left = len(state.requests) if state is not None else 0
            status = (f"**the training loop is waiting for this answer** (episode {shown.pair.episode}, "
                      f"{n_left} left)")
        elif shown is not None:
            status = "**which is better, A or B?**"
            if training and state is not None and state.loop_annotator not in (ANY_HUMAN, self.annotator):
                status += f"  \n(training takes {state.loop_annotator}'s answers; yours are kept for comparison)"
        elif feeds and state is not None:
            pend = state.pending
            if pend is not None:
                status = f"**waiting for the training loop**: episode {pend.episode}'s answers are in; refitting"
            else:
                status = (f"**waiting for the training loop** to fly episode {state.episodes_done + 1}; "
                          "its pairs will appear here")
        elif self.budget is not None and self._answered >= self.budget:
            status = f"**budget reached**: {self._answered} answers. Thank you!"
        else:
            status = "**no pairs left to answer** in this run. Thank you!"
        self._status_md.content = status
        for btn in (self._a_btn, self._b_btn, self._same_btn, self._skip_btn):
            btn.disabled = shown is None
        if shown is not None:
            p = shown.pair
            ea = "" if shown.a.episode is None else f" (episode {shown.a.episode})"
            eb = "" if shown.b.episode is None else f" (episode {shown.b.episode})"
            self._details_md.content = (f"A = trajectory {p.a}{ea}, {shown.a.length} s  \n"
                                        f"B = trajectory {p.b}{eb}, {shown.b.length} s  \nfrom: {p.source}")
        else:
            self._details_md.content = ""

    # -- answering -----------------------------------------------------------------------------------

    def _answer(self, p: float) -> None:
        shown = self._shown
        if shown is None:
            return
        if time.monotonic() - self._shown_at < self.min_answer_s:
            return
        pair = shown.pair
        spent = round(self._time_on_screen(), 3)
        with self._store(readonly=False) as store:
            rec = A.record_answer(store, self.annotator, pair.a, pair.b, p, time_spent_s=spent,
                                  confidence=self._confidence)
        word = {1.0: "A better", 0.0: "B better", 0.5: "about the same"}[p]
        if rec is None:
            self._say(f"that pair was already answered by {self.annotator}; moving on")
        else:
            self.answers_this_session += 1
            conf = "" if self._confidence is None else f", {self._conf_name()}"
            self._say(f"saved: {word} ({spent:.1f} s{conf}) · U undoes it")
        if pair.key in self._deferred:
            self._deferred.remove(pair.key)
        self._refresh(force=True)

    def _skip(self) -> None:
        shown = self._shown
        if shown is None or time.monotonic() - self._shown_at < self.min_answer_s:
            return
        key = shown.pair.key
        if key in self._deferred:
            self._deferred.remove(key)
        self._deferred.append(key)
        self._say("skipped: this pair comes back after the others" if len(self._queue) > 1
                  else "skipped, but it is the only pair left")
        self._shown = None  # let the queue's new head replace it (an unanswered pair otherwise stays)
        self._refresh(force=True)

    def _undo(self) -> None:
        with self._store(readonly=False) as store:
            rec = A.undo_last(store, self.annotator)
        self._front = pair_key(rec.a, rec.b)
        if self._front in self._deferred:
            self._deferred.remove(self._front)
        self._say("undone: the last answer is withdrawn; answer the pair again")
        self._refresh(force=True)

    def _conf_name(self) -> str:
        return next((n for n, v in CONFIDENCE_LEVELS if self._confidence == v), "none")

    def _set_confidence(self, name: str) -> None:
        self._confidence = dict(CONFIDENCE_LEVELS).get(name)
        self._conf_md.content = ("confidence: not given (optional)" if self._confidence is None
                                 else f"confidence: **{name}**")

    # -- playback ------------------------------------------------------------------------------------

    def _toggle_play(self) -> None:
        shown = self._shown
        if shown is None:
            return
        self._playing = not self._playing
        if self._playing and self._t >= shown.t_max - 1e-9:
            self._set_time(0.0)
            self._push_slider(0.0)
        self._play_btn.label = "Pause  [P]" if self._playing else "Play  [P]"

    def _on_speed(self) -> None:
        self._speed = float(self._speed_dd.value.rstrip("x"))

    def _on_slider(self, _: Any) -> None:
        if not self._slider_echo:
            self._set_time(float(self._time_sl.value))
            self._update_strip(force=True)

    def _push_slider(self, t: float) -> None:
        self._slider_echo = True
        try:
            self._time_sl.value = round(t, 2)
        finally:
            self._slider_echo = False

    def _set_time(self, t: float) -> None:
        shown = self._shown
        if shown is None:
            return
        self._t = float(np.clip(t, 0.0, shown.t_max))
        with self.server.atomic():
            for side, view in (("a", shown.a), ("b", shown.b)):
                for jet, track in (("ej", view.ej), ("rj", view.rj)):
                    handle = self._jets[side + jet]
                    handle.position = tuple(to_scene(track.position(self._t)).tolist())
                    handle.wxyz = tuple(track.quaternion(self._t).tolist())
            self._update_chasers()
        ended = [s.upper() for s, v in (("a", shown.a), ("b", shown.b)) if self._t > v.length + 1e-9]
        text = f"t = {self._t:4.1f} s of A {shown.a.length} s, B {shown.b.length} s"
        self._view_md.content = text + (f" · {' and '.join(ended)} ended" if ended else "")

    def _update_strip(self, force: bool = False) -> None:
        shown = self._shown
        if shown is None:
            return
        data = strip_data(shown.sa, shown.sb, self._t)
        for key, title, unit in STRIP:
            x, ya, yb, na, nb = data[key]
            k = int(np.searchsorted(x, min(self._t, x[-1])))
            va = "ended" if math.isnan(na[k]) else f"{na[k]:.0f}" if unit == "m" else f"{na[k]:.1f}"
            vb = "ended" if math.isnan(nb[k]) else f"{nb[k]:.0f}" if unit == "m" else f"{nb[k]:.1f}"
            plot = self._plots[key]
            if force:
                # Fixed ranges: uPlot's auto-range breaks on the NaN that marks an ended flight.
                plot.scales = strip_scales(shown.sa[key], shown.sb[key], shown.t_max)
            plot.data = (x, ya, yb, na, nb)
            plot.title = f"{title} ({unit}) · A {va} · B {vb}"

    def _playback_loop(self) -> None:
        last_gui = 0.0
        for now, dt in playback_frames(self._stop, self._lock, lambda: self.fps):
            shown = self._shown
            if not self._playing or shown is None:
                continue
            t, self._playing = advance(self._t, dt, self._speed, shown.t_max, self._loop_cb.value)
            if not self._playing:
                self._play_btn.label = "Play  [P]"
            self._set_time(t)
            if now - last_gui >= 1.0 / SLIDER_HZ or not self._playing:
                last_gui = now
                self._push_slider(t)
                self._update_strip()

    def _poll_loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                try:
                    self._refresh()
                except JetxError as exc:  # e.g. the run folder vanished: say so, keep serving
                    self._status_md.content = f"**cannot read the run**: {_md(str(exc))}"
                except Exception as exc:  # a transient SQLite hiccup must not kill the poller
                    if "locked" not in str(exc):
                        self._status_md.content = f"**store error**: {_md(str(exc))}"

    # -- view options and cameras --------------------------------------------------------------------

    def _set_layout(self, layout: str) -> None:
        self._layout = layout
        if self._layout_bg.value != layout:
            self._layout_bg.value = layout
        shown = self._shown
        if shown is None:
            return
        shown.offset, shown.ext = pair_layout(shown.a, shown.b, self.task, layout)
        self._draw_pair(shown)
        self._set_time(self._t)

    def _on_size(self) -> None:
        self._size = float(self._size_sl.value)
        for handle in self._jets.values():
            handle.scale = self._size
        self._update_chasers()

    def _on_connect(self, client: Any) -> None:
        with self._lock:
            if self._n_clients == 0:
                self._since = time.monotonic()
            self._n_clients += 1
            self._cam_mode[client.client_id] = "Overview"
            if self._shown is not None:
                self._apply_camera(client, "Overview")

    def _on_disconnect(self, client: Any) -> None:
        with self._lock:
            self._n_clients = max(0, self._n_clients - 1)
            if self._n_clients == 0:
                self._spent += time.monotonic() - self._since
            self._cam_mode.pop(client.client_id, None)

    def _on_camera(self, event: Any) -> None:
        client = event.client
        if client is None:
            return
        mode = self._cam_bg.value
        self._cam_mode[client.client_id] = mode
        self._apply_camera(client, mode)

    def _apply_camera(self, client: Any, mode: str) -> None:
        shown = self._shown
        if shown is None:
            return
        if mode == "Overview":
            move_camera(client, *pair_camera(shown.ext, float(client.camera.aspect or 1.6)))
        elif mode == "Top":
            move_camera(client, *top_camera(shown.ext, float(client.camera.fov)))
        elif mode.startswith("Chase"):
            self._update_chasers()

    def _update_chasers(self) -> None:
        """Keep every client in a chase mode behind its jet at the current time."""
        shown = self._shown
        if shown is None or not any(m.startswith("Chase") for m in self._cam_mode.values()):
            return
        clients = self.server.get_clients()
        dist_km = 4.0 * JET_LENGTH_M * self._size / SCENE_UNIT_M
        for cid, mode in list(self._cam_mode.items()):
            if not mode.startswith("Chase") or cid not in clients:
                continue
            view, off = (shown.a, np.zeros(3)) if mode == "Chase A" else (shown.b, shown.offset)
            pos, look = chase_camera(view.ej.position(self._t), view.ej.fwd[view.step_at(self._t)], dist_km)
            move_camera(clients[cid], pos + off, look + off)


# -- the whole session -----------------------------------------------------------------------------


def check_run(run: str | Path) -> Path:
    """The run folder if it can be labelled; JetxError otherwise (missing, not a run, < 2 trajectories).

    A run that `jetx train --annotator human` is making may start with fewer: its pairs arrive as it flies.
    """
    with RunStore.open(run, readonly=True) as store:
        n = store.n_trajectories()
        human_loop = A.loop_annotator(store.config) not in (None, "oracle")
        path = store.path.parent
    if n < 2 and not human_loop:
        raise JetxError(f"{path}: the run has {n} trajector{'y' if n == 1 else 'ies'}; labelling needs at least two")
    return path


class LabelSession:
    """Labelling pages for several annotators behind one proxy (what `jetx label` runs).

    Args:
        run: the run folder.
        annotators: one or more annotator names (duplicates are an error).
        host, port: where browsers connect (port 0: any free port).
        mode, budget, query: queue settings shared by all annotators.
        require_token: demand a per-session token (None: only when `host` is not loopback).
        app_options: passed to each `LabelApp` (fps, poll_s, min_answer_s).
    """

    def __init__(self, run: str | Path, annotators: Sequence[str], host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, mode: str = "online", budget: int | None = None,
                 require_token: bool | None = None, query: str = "random", **app_options: Any) -> None:
        names = [check_annotator(n) for n in annotators]
        if not names:
            raise JetxError("give at least one --annotator")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise JetxError(f"annotator {dup[0]!r} is given twice")
        if mode not in MODES:
            raise JetxError(f"unknown --queue {mode!r}; queues are: {', '.join(MODES)}")
        if budget is not None and budget < 1:
            raise JetxError(f"--budget must be >= 1, got {budget}")
        check_strategy(query)
        self.run_dir = check_run(run)
        check_port_free(host, port)
        self.host = host
        self.require_token = (not is_loopback(host)) if require_token is None else bool(require_token)
        if not is_loopback(host) and not self.require_token:
            raise JetxError(f"--host {host} is not loopback: a labelling session there always needs its token")
        self.apps: dict[str, LabelApp] = {}
        try:
            for name in names:
                self.apps[name] = LabelApp(self.run_dir, name, mode=mode, budget=budget, query=query, **app_options)
            self.tokens = {name: new_token() for name in names}
            routes = [Route(name, self.tokens[name] if self.require_token else name, app.backend)
                      for name, app in self.apps.items()]
            self.proxy = TokenProxy(host, port, routes, self.require_token, title=f"jetx label: {self.run_dir.name}")
            self.proxy.start()
        except BaseException:
            for app in self.apps.values():
                app.stop()
            raise
        self.port = self.proxy.port

    def urls(self) -> dict[str, str]:
        """The address each annotator opens (a wildcard host is shown as this machine's name)."""
        import socket

        shown = socket.gethostname() if self.host in ("0.0.0.0", "::", "") else self.host
        return {r.annotator: self.proxy.entry_url(r, host=shown) for r in self.proxy.routes}

    def stop(self) -> None:
        """Stop the proxy, then every page."""
        self.proxy.stop()
        for app in self.apps.values():
            app.stop()

    def __enter__(self) -> "LabelSession":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_labels(run: str | Path, annotators: Sequence[str], host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 mode: str = "online", budget: int | None = None, require_token: bool | None = None,
                 out: Callable[[str], None] | None = None, query: str = "random") -> None:
    """`jetx label`: start the session, print each annotator's URL, serve until Ctrl-C or SIGTERM."""
    say = out or (lambda s: print(s, flush=True))
    session = LabelSession(run, annotators, host=host, port=port, mode=mode, budget=budget,
                           require_token=require_token, query=query)
    say(f"jetx label: {session.run_dir} ({mode} queue" + ("" if query == "random" else f", pairs by {query}")
        + ("" if budget is None else f", budget {budget} answers each") + ")")
    for name, url in session.urls().items():
        say(f"  {name}: {url}")
    if session.require_token:
        say("  each link carries its annotator's token: give it only to that person")
    say("answers are saved as they are given; press Ctrl-C to stop")

    def on_term(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        session.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        n = sum(app.answers_this_session for app in session.apps.values())
        say(f"jetx label: stopped ({n} answer{'s' if n != 1 else ''} saved this session)")
