"""Playback and cameras of a viser flight page: the one component `jetx view` and `jetx label` share.

`Playback` owns the page's clock (the flight time on screen, playing or paused, speed, loop), its playback
controls (time slider, play button, speed, loop), the jets' drawn size, and each browser tab's camera mode
(fixed presets and chase modes that follow a jet); the app says through callbacks what is on screen and how
to pose it. `playback_frames`, `advance` and `move_camera` are its pure pieces.

Locking rule. Each page has one lock, `Playback.lock` (re-entrant), and it guards all of the page's state:
the component's (time, playing, speed, jet size, camera modes, the slider-echo flag) and the app's own
(the viewer's filters and selection, the labelling page's queue and shown pair). The app uses this lock as
its own and takes no other, so there is no lock order to get wrong. Every way into the page from another
thread takes it:

* viser's GUI callbacks and hotkeys, on viser's worker threads: through `guarded`;
* browser tabs connecting and leaving: `on_connect` and `on_disconnect`;
* each playback frame, on the playback thread: `playback_frames` yields with it held;
* the app's other threads (the labelling page's store poller) and its public methods (tests, scripts).

The callbacks given to `Playback` and every method not listed above run with the lock already held. It is
re-entrant because viser runs a widget's update callbacks synchronously on the thread that sets its value:
moving the time slider from the server (`push_slider`) re-enters `guarded` on the thread that holds the lock,
and the slider-echo flag tells that call apart from a user's scrub. The stop event and `fps` are read
without it (an Event, and a float only the owner sets).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, ContextManager, Iterator, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.viz.scene.mesh import JET_LENGTH_M
from jetx.viz.scene.paths import SCENE_UNIT_M, chase_camera
from jetx.viz.scene.run_view import TrajView
from jetx.web.backend import log_callback_error

DEFAULT_FPS = 30.0  # playback updates per second sent to the browser (viser renders on demand)
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
# A frame that comes late (the machine was busy, or a GUI callback held the lock) advances the flight by
# at most this much, so playback slows down instead of jumping.
MAX_FRAME_DT_S = 0.25
# GUI updates (time slider, strip plots) per second during playback: each one re-renders the browser's
# side panel, which would cost more than the 3D frame itself at the full frame rate.
SLIDER_HZ = 4.0
JET_SIZE = 10.0  # jets are drawn this many times larger than life at first
# A chase camera trails its jet by this many drawn jet lengths.
CHASE_JET_LENGTHS = 4.0

Pose = tuple[np.ndarray, np.ndarray]  # (camera position, look-at point), scene units


def playback_frames(stop: threading.Event, lock: ContextManager[Any], fps: Callable[[], float]
                    ) -> Iterator[tuple[float, float]]:
    """(now, dt) every 1 / fps() s until `stop` is set, the body of the caller's loop running with `lock` held.

    The clock is read under the lock: time spent waiting for it (a filter change rebuilding the paths)
    must not turn into a jump of the playback; dt (seconds of wall time since the last frame) is capped
    at MAX_FRAME_DT_S.
    """
    last = time.perf_counter()
    while not stop.wait(1.0 / max(fps(), 1.0)):
        with lock:
            now = time.perf_counter()
            dt, last = min(now - last, MAX_FRAME_DT_S), now
            yield now, dt


def advance(t: float, dt: float, speed: float, t_max: float, loop: bool) -> tuple[float, bool]:
    """Playback time after `dt` s of wall time at `speed` x real time, and whether playback goes on.

    Times are flight seconds; past `t_max` the time wraps to 0 when `loop`, else stops at `t_max`.
    """
    t = t + dt * speed
    if t < t_max:
        return t, True
    return (0.0, True) if loop else (float(t_max), False)


def move_camera(client: Any, pos: np.ndarray, look: np.ndarray) -> None:
    """Put a viser client's camera at `pos` looking at `look` (scene units), z up, in one update."""
    with client.atomic():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = tuple(float(v) for v in pos)
        client.camera.look_at = tuple(float(v) for v in look)


class Playback:
    """The clock, playback controls, jet size and camera modes of one viser page (see the module docstring).

    Args:
        server: the page's `viser.ViserServer`.
        name: the program named in log lines ('jetx view', 'jetx label: alice').
        thread: the playback thread's name.
        fps: playback updates sent per second.
        duration: seconds of flight on screen (None: nothing to play).
        pose: moves the page's jets to flight time t (s); runs inside one viser atomic update with the
            chase cameras.
        on_time: updates the page's texts for flight time t after each pose.
        on_tick: side-panel updates at flight time t, at most SLIDER_HZ times a second during playback,
            when playback stops, and after a scrub of the time slider.
        preset: the fixed camera pose of a mode for one client, None for a mode that is not a fixed preset.
        chased: the flight a chase mode follows and its offset in the scene (scene units), None for a mode
            that is not a chase mode (or with nothing to follow).
        first_camera: the camera mode of a tab that connects.
        key_hint: appended to the play button's label ('  [P]').
        on_error: shows a JetxError raised by a GUI callback (default: one log line, as other errors).
    """

    def __init__(self, server: Any, name: str, thread: str, fps: float, duration: Callable[[], float | None],
                 pose: Callable[[float], None], on_time: Callable[[float], None] = lambda t: None,
                 on_tick: Callable[[float], None] = lambda t: None,
                 preset: Callable[[str, Any], Pose | None] = lambda mode, client: None,
                 chased: Callable[[str], tuple[TrajView, np.ndarray] | None] = lambda mode: None,
                 first_camera: str = "Free", key_hint: str = "",
                 on_error: Callable[[JetxError], None] | None = None) -> None:
        self.server, self.name, self.thread_name, self.fps = server, name, thread, float(fps)
        self.duration, self.pose, self.on_time, self.on_tick = duration, pose, on_time, on_tick
        self.preset, self.chased, self.first_camera = preset, chased, first_camera
        self.key_hint, self.on_error = key_hint, on_error
        self.lock = threading.RLock()
        self.stop_event = threading.Event()
        self.t = 0.0  # flight time on screen, s
        self.playing = False
        self.speed = 1.0
        self.size = JET_SIZE
        self.jets: list[Any] = []  # the mesh handles that the size slider scales
        self.camera_modes: dict[int, str] = {}  # client id -> camera mode
        self.frames_sent = 0  # playback frames that moved the jets (the viewer's benchmark reads it)
        self._slider_echo = False
        self._thread: threading.Thread | None = None

    # -- wiring --------------------------------------------------------------------------------------

    def guarded(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        """`fn` as a GUI callback: run under the lock; a JetxError goes to `on_error`, and a browser event
        the page cannot apply costs one log line (`jetx.web.backend.log_callback_error`)."""

        def run(event: Any) -> None:
            with self.lock:
                try:
                    fn(event)
                except JetxError as exc:
                    if self.on_error is None:
                        log_callback_error(self.name, exc)
                    else:
                        self.on_error(exc)
                except Exception as exc:
                    log_callback_error(self.name, exc)

        return run

    def add_controls(self, gui: Any) -> None:
        """The time slider, play button, speed dropdown and loop checkbox, in the folder open in `gui`."""
        self.time_slider = gui.add_slider("Time (s)", min=0.0, max=1.0, step=0.05, initial_value=0.0)
        self.play_button = gui.add_button(self._play_label())
        self.speed_dropdown = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
        self.loop_checkbox = gui.add_checkbox("Loop", True)
        self.time_slider.on_update(self.guarded(self._on_slider))
        self.play_button.on_click(self.guarded(lambda _: self.toggle()))
        self.speed_dropdown.on_update(self.guarded(self._on_speed))

    def add_size_slider(self, gui: Any) -> None:
        """The jet-size slider (scales every handle in `jets`), in the folder open in `gui`."""
        self.size_slider = gui.add_slider("Jet size (x life)", min=1.0, max=40.0, step=1.0, initial_value=self.size)
        self.size_slider.on_update(self.guarded(self._on_size))

    def add_camera_buttons(self, gui: Any, label: str, modes: Sequence[str]) -> None:
        """The camera-mode buttons, in the folder open in `gui`."""
        self.camera_buttons = gui.add_button_group(label, tuple(modes))
        self.camera_buttons.on_click(self.guarded(self._on_camera))

    def start(self) -> None:
        """Start the playback thread."""
        self._thread = threading.Thread(target=self._loop, name=self.thread_name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the playback thread; returns when it has ended."""
        self.stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    # -- the clock -----------------------------------------------------------------------------------

    def load(self, playing: bool) -> None:
        """A new flight (or pair) is on screen: the slider spans it, playback restarts at 0."""
        duration = self.duration()
        if duration is not None:
            self.time_slider.max = float(max(duration, 1.0))
        self.set_playing(playing)
        self.set_time(0.0)

    def set_playing(self, playing: bool) -> None:
        """Play or pause (the button follows)."""
        self.playing = bool(playing)
        self.play_button.label = self._play_label()

    def toggle(self) -> None:
        """Play or pause; from the end, play restarts at 0."""
        duration = self.duration()
        if duration is None:
            return
        self.set_playing(not self.playing)
        if self.playing and self.t >= duration - 1e-9:
            self.set_time(0.0)

    def set_time(self, t: float) -> None:
        """Show flight time t (s, clamped to what is on screen) and put it on the slider."""
        self.show_time(t)
        self.push_slider(self.t)

    def show_time(self, t: float) -> None:
        """Pose the page at flight time t (s, clamped), the slider left as it is."""
        duration = self.duration()
        if duration is None:
            return
        self.t = float(np.clip(t, 0.0, duration))
        with self.server.atomic():
            self.pose(self.t)
            self.follow()
        self.on_time(self.t)

    def push_slider(self, t: float) -> None:
        """Show t on the time slider without re-running `show_time` through its callback."""
        self._slider_echo = True
        try:
            self.time_slider.value = round(t, 2)
        finally:
            self._slider_echo = False

    def _play_label(self) -> str:
        return ("Pause" if self.playing else "Play") + self.key_hint

    def _on_slider(self, _: Any) -> None:
        if not self._slider_echo:
            self.show_time(float(self.time_slider.value))
            self.on_tick(self.t)

    def _on_speed(self, _: Any) -> None:
        self.speed = float(self.speed_dropdown.value.rstrip("x"))

    def _on_size(self, _: Any) -> None:
        self.size = float(self.size_slider.value)
        for handle in self.jets:
            handle.scale = self.size
        self.follow()

    def _loop(self) -> None:
        last_gui = 0.0
        for now, dt in playback_frames(self.stop_event, self.lock, lambda: self.fps):
            duration = self.duration()
            if not self.playing or duration is None:
                continue
            t, playing = advance(self.t, dt, self.speed, duration, self.loop_checkbox.value)
            if not playing:
                self.set_playing(False)
            self.show_time(t)
            self.frames_sent += 1
            if now - last_gui >= 1.0 / SLIDER_HZ or not self.playing:
                last_gui = now
                self.push_slider(t)
                self.on_tick(t)

    # -- cameras -------------------------------------------------------------------------------------

    def on_connect(self, client: Any) -> None:
        """A browser tab connected: it starts in `first_camera`."""
        with self.lock:
            self.camera_modes[client.client_id] = self.first_camera
            self.apply_camera(client, self.first_camera)

    def on_disconnect(self, client: Any) -> None:
        """A browser tab left."""
        with self.lock:
            self.camera_modes.pop(client.client_id, None)

    def apply_camera(self, client: Any, mode: str) -> None:
        """Move one client's camera as `mode` says: to its preset pose, or behind the jet it chases."""
        pose = self.preset(mode, client)
        if pose is not None:
            move_camera(client, *pose)
        elif self.chased(mode) is not None:
            self.follow()

    def apply_presets(self) -> None:
        """Re-aim every client in a fixed preset mode (after what is on screen changed)."""
        for client in self.server.get_clients().values():
            mode = self.camera_modes.get(client.client_id, self.first_camera)
            pose = self.preset(mode, client)
            if pose is not None:
                move_camera(client, *pose)

    def follow(self) -> None:
        """Keep every client in a chase mode behind its jet at the current time."""
        if not self.camera_modes:
            return
        poses: dict[str, Pose | None] = {}
        clients = None
        for cid, mode in list(self.camera_modes.items()):
            if mode not in poses:
                poses[mode] = self._chase_pose(mode)
            if poses[mode] is None:
                continue
            clients = self.server.get_clients() if clients is None else clients
            if cid in clients:
                move_camera(clients[cid], *poses[mode])  # type: ignore[misc]

    def _chase_pose(self, mode: str) -> Pose | None:
        target = self.chased(mode)
        if target is None:
            return None
        view, offset = target
        dist_km = CHASE_JET_LENGTHS * JET_LENGTH_M * self.size / SCENE_UNIT_M
        pos, look = chase_camera(view.ej.position(self.t), view.ej.fwd[view.step_at(self.t)], dist_km)
        return pos + offset, look + offset

    def _on_camera(self, event: Any) -> None:
        client = event.client
        if client is None:
            return
        mode = self.camera_buttons.value
        self.camera_modes[client.client_id] = mode
        self.apply_camera(client, mode)
