"""One annotator's labelling page: a viser server on a private Unix socket (`jetx.web.backend`) that shows
the annotator's next pair (`jetx.label.queue_state`) as two flights played back together on one clock
(`jetx.label.pair_view`, `jetx.viz.scene.playback`), with `jetx view`'s camera presets (overview, top,
chase either jet, free), playback speed and a scrub bar.

The expert answers **A better**, **B better**, **about the same** or **skip**, optionally with a
confidence, by button or key (viser hotkeys: A, B, S, X; U undoes the last answer; P plays or pauses;
O toggles the layout; 1/2/3 set the confidence, 0 clears it). Every answer is committed to the run store at
once, in one transaction, with the annotator's name, the time and the seconds the pair was on screen
(`jetx.label.answers.record_answer`); the queue is then rebuilt from the store. So closing the tab,
reloading it, or killing the server loses nothing, and a new session continues where the last one
stopped. All tabs of one annotator show the same pair.

Nothing on the page names a trajectory, its episode, its return or the reward tree's opinion: a label
should reflect the flights only (the ids are in the collapsed "Details" folder for the curious).

Concurrency: viser runs GUI callbacks on its worker threads; playback and store polling run on two more.
The page follows the locking rule of `jetx.viz.scene.playback`: one re-entrant lock, `Playback.lock`,
guards all of its state (the queue, the pair shown, the answer being given, the clock and cameras).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from pathlib import Path
from typing import Any, Callable

from jetx import escape
from jetx.errors import JetxError
from jetx.label.pair_view import CAMERAS, LAYOUTS, PairScene
from jetx.label.queue import Pair
from jetx.label.queue_state import QueueState
from jetx.viz.scene.playback import DEFAULT_FPS, Playback
from jetx.web.backend import PrivateViser

CONFIDENCE_LEVELS = (("unsure", 1.0 / 3.0), ("fairly sure", 2.0 / 3.0), ("sure", 1.0))
SHORTCUTS = (("A", "A better"), ("B", "B better"), ("S", "about the same"), ("X", "skip (ask again later)"),
             ("U", "undo the last answer"), ("P", "play / pause"), ("O", "side by side / overlaid"),
             ("1 2 3", "confidence: unsure / fairly sure / sure"), ("0", "no confidence"))
MIN_ANSWER_S = 1.0  # ignore an answer this soon after a pair appears: a double press, not a judgement
CHOICES = {"A": 1.0, "B": 0.0, "same": 0.5}  # answer -> p, the probability that A is better
WORDS = {1.0: "A better", 0.0: "B better", 0.5: "about the same"}


class ScreenTime:
    """Seconds the pair on screen has been visible in at least one browser tab (monotonic clock)."""

    def __init__(self) -> None:
        self.clients = 0
        self.since = time.monotonic()  # when the current stretch with a tab open began
        self.spent = 0.0  # seconds of earlier stretches

    def restart(self) -> None:
        """A new pair is on screen."""
        self.since, self.spent = time.monotonic(), 0.0

    def connect(self) -> None:
        if self.clients == 0:
            self.since = time.monotonic()
        self.clients += 1

    def disconnect(self) -> None:
        self.clients = max(0, self.clients - 1)
        if self.clients == 0:
            self.spent += time.monotonic() - self.since

    def seconds(self) -> float:
        return self.spent + (time.monotonic() - self.since if self.clients > 0 else 0.0)


class LabelApp:
    """One annotator's labelling page over a run (see the module docstring); `backend` is its viser
    server's Unix socket, for the proxy (`jetx.label.proxy.TokenProxy`).

    Args:
        run_dir, annotator, mode, budget, query: whose queue over which run, as `QueueState` takes them.
        fps: playback updates per second.
        poll_s: how often the store is checked for changes made elsewhere.
        min_answer_s: answers this soon after a pair appears are ignored (double clicks).
    """

    def __init__(self, run_dir: str | Path, annotator: str, mode: str = "online", budget: int | None = None,
                 fps: float = DEFAULT_FPS, poll_s: float = 1.0, min_answer_s: float = MIN_ANSWER_S,
                 query: str = "random") -> None:
        self.queue = QueueState(run_dir, annotator, mode=mode, budget=budget, query=query)
        self.run_dir, self.annotator = self.queue.run_dir, self.queue.annotator
        self.poll_s, self.min_answer_s = float(poll_s), float(min_answer_s)
        self.screen = ScreenTime()
        self._shown_at = time.monotonic()
        self._confidence: float | None = None
        self.answers_this_session = 0

        self._backend = PrivateViser(f"jetx label: {annotator}", name=f"jetx label: {annotator}")
        self.server = self._backend.server
        self.backend = self._backend.socket_path
        try:
            self.pair = PairScene(self.server, self.queue.task)
            self.playback = Playback(
                self.server, f"jetx label: {annotator}", "jetx-label-playback", fps, duration=self.pair.duration,
                pose=self.pair.pose, on_time=lambda t: setattr(self._view_md, "content", self.pair.time_text(t)),
                on_tick=self.pair.update_strip, preset=self.pair.preset, chased=self.pair.chased,
                first_camera="Overview", key_hint="  [P]", on_error=lambda exc: self._say(f"not saved: {exc}"))
            self.playback.jets = list(self.pair.jets.values())
            self._lock = self.playback.lock
            self._build_gui()
            self.server.on_client_connect(self._on_connect)
            self.server.on_client_disconnect(self._on_disconnect)
            with self._lock:
                self.queue.tidy()
                self._refresh(force=True)
        except BaseException:
            self._backend.stop()
            raise
        self.playback.start()
        self._poller = threading.Thread(target=self._poll_loop, name="jetx-label-poll", daemon=True)
        self._poller.start()

    # -- lifecycle -----------------------------------------------------------------------------------

    def stop(self) -> None:
        """Stop the threads and the viser server."""
        if self.playback.stop_event.is_set():
            return
        self.playback.stop()
        self._poller.join(timeout=5.0)
        self._backend.stop()

    # -- what tests and the CLI read -----------------------------------------------------------------

    @property
    def current(self) -> Pair | None:
        """The pair on screen (None while there is nothing to answer)."""
        with self._lock:
            return self._on_screen()

    @property
    def status_text(self) -> str:
        """The status line shown above the answer buttons."""
        with self._lock:
            return self._status_md.content

    @property
    def answered(self) -> int:
        """This annotator's answers in the run."""
        with self._lock:
            return self.queue.answered

    def answer(self, choice: str) -> None:
        """Answer the pair on screen as the buttons do: 'A', 'B', 'same' or 'skip' (for scripts and tests)."""
        if choice not in CHOICES and choice != "skip":
            raise JetxError(f"unknown answer {choice!r}: use A, B, same or skip")
        with self._lock:
            self._shown_at = -math.inf  # a scripted answer is deliberate, not a double click
            if choice == "skip":
                self._skip()
            else:
                self._answer(CHOICES[choice])

    def undo(self) -> None:
        """Withdraw the annotator's last answer, as the Undo button does (JetxError if it cannot be)."""
        with self._lock:
            self._undo()

    # -- GUI -----------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        with contextlib.suppress(Exception):
            gui.configure_theme(control_width="large", show_share_button=False)
        gui.add_markdown(f"**{escape.markdown(self.annotator)}** labels **{escape.markdown(self.run_dir.name)}** "
                         f"({escape.markdown(self.queue.task)})  \n"
                         "Which flight handles the task better?")
        self._progress = gui.add_progress_bar(0.0, color="blue")
        self._progress_md = gui.add_markdown("")
        self._status_md = gui.add_markdown("")
        with gui.add_folder("Answer"):
            self._answer_buttons = [gui.add_button("A better  [A]", color="blue"),
                                    gui.add_button("B better  [B]", color="orange"),
                                    gui.add_button("About the same  [S]", color="gray"),
                                    gui.add_button("Skip  [X]")]
            self._conf_bg = gui.add_button_group("Confidence", [name for name, _ in CONFIDENCE_LEVELS] + ["none"])
            self._conf_md = gui.add_markdown("confidence: not given (optional)")
            undo_btn = gui.add_button("Undo last answer  [U]", color="red")
            self._msg_md = gui.add_markdown("")
        with gui.add_folder("Playback"):
            self.playback.add_controls(gui)
        with gui.add_folder("View"):
            self._layout_bg = gui.add_button_group("Layout  [O]", LAYOUTS)
            self.playback.add_camera_buttons(gui, "Camera", CAMERAS)
            self.playback.add_size_slider(gui)
            self._view_md = gui.add_markdown("")
        strip_panel = self.pair.add_strip(gui)
        # Both panels docked (strip left, controls right), so nothing covers the flights in between.
        gui.main_panel.dock_right()
        strip_panel.dock_left()
        strip_panel.set_width(360)
        with gui.add_folder("Keys", expand_by_default=False):
            rows = "\n".join(f"| {k} | {d} |" for k, d in SHORTCUTS)
            gui.add_markdown(f"| key | action |\n| --- | --- |\n{rows}")
        with gui.add_folder("Details", expand_by_default=False):
            self._details_md = gui.add_markdown("")

        g = self.playback.guarded
        for btn, fn in zip(self._answer_buttons, self._answer_actions()):
            btn.on_click(g(lambda _, fn=fn: fn()))
        undo_btn.on_click(g(lambda _: self._undo()))
        self._conf_bg.on_click(g(lambda _: self._set_confidence(self._conf_bg.value)))
        self._layout_bg.on_click(g(lambda _: self._set_layout(self._layout_bg.value)))
        self._add_hotkeys(gui)

    def _answer_actions(self) -> list[Callable[[], None]]:
        """A better, B better, about the same, skip: what the four answer buttons and keys do."""
        return [lambda: self._answer(1.0), lambda: self._answer(0.0), lambda: self._answer(0.5), self._skip]

    def _add_hotkeys(self, gui: Any) -> None:
        """Keyboard shortcuts: viser's command hotkeys (ignored while typing in a text field)."""
        answer_a, answer_b, same, skip = self._answer_actions()
        keys: list[tuple[str, str, Callable[[], None]]] = [
            ("A", "A better", answer_a),
            ("B", "B better", answer_b),
            ("S", "About the same", same),
            ("X", "Skip this pair", skip),
            ("U", "Undo the last answer", self._undo),
            ("P", "Play / pause", self.playback.toggle),
            ("O", "Side by side / overlaid", lambda: self._set_layout(
                LAYOUTS[1] if self.pair.layout == LAYOUTS[0] else LAYOUTS[0])),
            ("0", "No confidence", lambda: self._set_confidence("none")),
        ] + [(str(i + 1), f"Confidence: {name}", (lambda n=name: self._set_confidence(n)))
             for i, (name, _) in enumerate(CONFIDENCE_LEVELS)]
        for key, label, fn in keys:
            cmd = gui.add_command(label, hotkey=key)  # type: ignore[arg-type]
            cmd.on_trigger(self.playback.guarded(lambda _, fn=fn: fn()))

    def _say(self, text: str) -> None:
        self._msg_md.content = escape.markdown(text)

    # -- queue and screen ----------------------------------------------------------------------------

    def _on_screen(self) -> Pair | None:
        shown = self.pair.shown
        return None if shown is None else shown.pair

    def _refresh(self, force: bool = False) -> None:
        """Re-read the store; rebuild the queue and the screen if anything changed (or `force`)."""
        current = self._on_screen()
        changed, nxt = self.queue.refresh(current, force)
        if not changed:
            return
        if nxt is None:
            if current is not None:
                self.pair.hide()
                self.playback.set_playing(False)
        elif current is None or current.key != nxt.key or current.a != nxt.a or current.source != nxt.source:
            self._show(nxt)
        elif current != nxt:
            self.pair.shown.pair = nxt  # type: ignore[union-attr]
        self._update_texts()

    def _show(self, pair: Pair) -> None:
        self.pair.show(pair, self.queue.views[pair.a], self.queue.views[pair.b])
        self.playback.apply_presets()
        self.queue.front = None
        self.screen.restart()
        self._set_confidence("none")
        self.playback.load(playing=True)
        self.pair.update_strip(0.0, force=True)
        # Measured from here, after the drawing: a second click or key that was queued behind the answer
        # that brought this pair runs right after it, and must not answer a pair nobody has seen yet.
        self._shown_at = time.monotonic()

    def _update_texts(self) -> None:
        self._progress.value, self._progress_md.content = self.queue.progress()
        current = self._on_screen()
        self._status_md.content = self.queue.status(current)
        for btn in self._answer_buttons:
            btn.disabled = current is None
        self._details_md.content = "" if self.pair.shown is None else self.pair.shown.details()

    def _poll_loop(self) -> None:
        while not self.playback.stop_event.wait(self.poll_s):
            with self._lock:
                try:
                    self._refresh()
                except JetxError as exc:  # e.g. the run folder vanished: say so, keep serving
                    self._status_md.content = f"**cannot read the run**: {escape.markdown(str(exc))}"
                except Exception as exc:  # a transient SQLite hiccup must not kill the poller
                    if "locked" not in str(exc):
                        self._status_md.content = f"**store error**: {escape.markdown(str(exc))}"

    # -- answering -----------------------------------------------------------------------------------

    def _answer(self, p: float) -> None:
        pair = self._on_screen()
        if pair is None or time.monotonic() - self._shown_at < self.min_answer_s:
            return
        spent = round(self.screen.seconds(), 3)
        if self.queue.record(pair, p, spent, self._confidence) is None:
            self._say(f"that pair was already answered by {self.annotator}; moving on")
        else:
            self.answers_this_session += 1
            conf = "" if self._confidence is None else f", {self._conf_name()}"
            self._say(f"saved: {WORDS[p]} ({spent:.1f} s{conf}) · U undoes it")
        self._refresh(force=True)

    def _skip(self) -> None:
        pair = self._on_screen()
        if pair is None or time.monotonic() - self._shown_at < self.min_answer_s:
            return
        self.queue.skip(pair.key)
        self._say("skipped: this pair comes back after the others" if len(self.queue.pairs) > 1
                  else "skipped, but it is the only pair left")
        self.pair.shown = None  # let the queue's new head replace it (an unanswered pair otherwise stays)
        self._refresh(force=True)

    def _undo(self) -> None:
        self.queue.undo()
        self._say("undone: the last answer is withdrawn; answer the pair again")
        self._refresh(force=True)

    def _conf_name(self) -> str:
        return next((n for n, v in CONFIDENCE_LEVELS if self._confidence == v), "none")

    def _set_confidence(self, name: str) -> None:
        self._confidence = dict(CONFIDENCE_LEVELS).get(name)
        self._conf_md.content = ("confidence: not given (optional)" if self._confidence is None
                                 else f"confidence: **{name}**")

    # -- view options and tabs -----------------------------------------------------------------------

    def _set_layout(self, layout: str) -> None:
        if self._layout_bg.value != layout:
            self._layout_bg.value = layout
        self.pair.set_layout(layout)
        if self.pair.shown is not None:
            self.playback.apply_presets()
            self.playback.show_time(self.playback.t)

    def _on_connect(self, client: Any) -> None:
        with self._lock:
            self.screen.connect()
            self.playback.on_connect(client)

    def _on_disconnect(self, client: Any) -> None:
        with self._lock:
            self.screen.disconnect()
            self.playback.on_disconnect(client)
