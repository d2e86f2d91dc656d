"""One annotator's place in a run, as a labelling page keeps it: the store's snapshot, the queue built from
it (`jetx.label.queue`), the pairs skipped in this session and the one just undone, and the flights loaded
for drawing. No viser here: `jetx.label.app` shows what this says.

Store access opens a short-lived connection each time (SQLite connections are per thread), so the page's
GUI and poller threads, other pages and other processes all write to one run safely (WAL, BEGIN
IMMEDIATE, 30 s busy timeout). Every method runs under the page's lock (`jetx.viz.scene.playback`).
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Iterator

from jetx import escape
from jetx.errors import JetxError
from jetx.label import answers as A
from jetx.label.pair_view import traj_view
from jetx.label.queue import DEFAULT_K_BATCH, MODES, Pair, build_queue, pair_key
from jetx.trainer.loop.annotators import ANY_HUMAN, check_annotator
from jetx.trainer.loop.query import check_strategy
from jetx.trainer.loop.store import RunStore, store_path
from jetx.viz.scene.run_view import TrajView


class QueueState:
    """What `annotator` is asked next in the run at `run_dir`, rebuilt from the store by `refresh`.

    Args:
        run_dir: the run folder.
        annotator: who answers (a valid name, see `jetx.trainer.loop.annotators.check_annotator`).
        mode: queue mode, 'online' or 'all' (`jetx.label.queue`).
        budget: cap on this annotator's answers in the run (None: no cap).
        query: pair-selection strategy after the replayed pairs (`jetx.trainer.loop.query`; 'random': the
            queue mode's own order).
    """

    def __init__(self, run_dir: str | Path, annotator: str, mode: str = "online", budget: int | None = None,
                 query: str = "random") -> None:
        self.run_dir = store_path(run_dir).parent
        self.annotator = check_annotator(annotator)
        if mode not in MODES:
            raise JetxError(f"unknown queue {mode!r}; queues are: {', '.join(MODES)}")
        if budget is not None and budget < 1:
            raise JetxError(f"--budget must be >= 1, got {budget}")
        self.mode, self.budget, self.query = mode, budget, check_strategy(query)
        with self.store() as store:
            config = store.config
            self.task = str(config.get("task") or "chase")
            self.seed = int(config.get("seed") or 0) & 0xFFFFFFFF
            train = config.get("train") if isinstance(config.get("train"), dict) else {}
            episodes, prefs = train.get("episodes"), train.get("prefs")
            self.k_batch = max(1, math.ceil(prefs / episodes)) if episodes and prefs else DEFAULT_K_BATCH
        self.views: dict[int, TrajView] = {}  # the flights loaded for drawing, by trajectory id
        self.state: A.RunState | None = None
        self.pairs: list[Pair] = []  # the queue, first pair first
        self.deferred: list[tuple[int, int]] = []  # pairs skipped in this session, oldest skip first
        self.front: tuple[int, int] | None = None  # the pair just undone: it comes back first
        self.answered = 0  # this annotator's answers in the run
        self._pending_key: tuple[int, float] | None = None
        self._last_done = -1

    @contextlib.contextmanager
    def store(self, readonly: bool = True) -> Iterator[RunStore]:
        """A short-lived connection to the run store."""
        store = RunStore.open(self.run_dir, readonly=readonly)
        try:
            yield store
        finally:
            store.close()

    def tidy(self) -> None:
        """Fold finished hand-overs with the loop into ordinary preferences (see answers.collect_stale)."""
        with self.store(readonly=False) as store:
            A.collect_stale(store)

    def refresh(self, on_screen: Pair | None, force: bool = False) -> tuple[bool, Pair | None]:
        """Re-read the store: (whether anything changed or `force`, the pair to show next or None).

        The pair to show is the one on screen if still queued, else the undone one, else the first; its
        flights are in `views` afterwards.
        """
        with self.store() as store:
            state = A.read_state(store, self.annotator)
            if not force and self.state is not None and state.signature == self.state.signature:
                return False, on_screen
            self.state = state
            pending = state.pending
            if pending is not None and self._pending_key != (pending.traj_id, pending.created):
                self.views.pop(pending.traj_id, None)  # a new pending flight replaces a stale view
                self.views[pending.traj_id] = traj_view(pending.trajectory, pending.traj_id)
                self._pending_key = (pending.traj_id, pending.created)
            data = None if self.query == "random" else A.query_data(store, self.annotator)
            self.pairs = build_queue(state.traj_ids, state.answers, self.annotator, self.mode, state.requests,
                                     self.k_batch, self.seed, self.deferred, self.budget, self.query, data)
            if self.mode == "online" and self.feeds_loop():
                # While the loop trains on this annotator's answers, their effort goes to its pairs only.
                self.pairs = [p for p in self.pairs if p.source == "training"]
            self.answered = len({pair_key(a, b) for a, b, who in state.answers if who == self.annotator})
            nxt = self._pick(on_screen)
            if nxt is not None:
                for tid in (nxt.a, nxt.b):
                    if tid not in self.views:
                        self.views[tid] = traj_view(store.trajectory(tid), tid)
        if state.episodes_done != self._last_done:
            if self._last_done >= 0:
                self.tidy()
            self._last_done = state.episodes_done
        return True, nxt

    def feeds_loop(self) -> bool:
        """Whether a running `jetx train` loop takes this annotator's answers."""
        state = self.state
        return (state is not None and state.status == "running"
                and state.loop_annotator in (ANY_HUMAN, self.annotator))

    def _pick(self, on_screen: Pair | None) -> Pair | None:
        if not self.pairs:
            return None
        keys = {p.key: p for p in self.pairs}
        if self.front is not None and self.front in keys:
            return keys[self.front]
        if on_screen is not None and on_screen.key in keys:
            cur = keys[on_screen.key]
            # a training pair always goes first; an ordinary pair on screen stays until answered
            if self.pairs[0].source != "training" or cur.source == "training":
                return cur
        return self.pairs[0]

    # -- answering -----------------------------------------------------------------------------------

    def record(self, pair: Pair, p: float, spent_s: float, confidence: float | None) -> A.Recorded | None:
        """Store the answer p (1 = A better, 0 = B better, 0.5 = about the same) to `pair`, `spent_s` seconds
        on screen; None if this annotator had already answered it."""
        with self.store(readonly=False) as store:
            rec = A.record_answer(store, self.annotator, pair.a, pair.b, p, time_spent_s=spent_s,
                                  confidence=confidence)
        self._undefer(pair.key)
        return rec

    def skip(self, key: tuple[int, int]) -> None:
        """Send the pair `key` to the back of the queue (for this session only: a skip is not stored)."""
        self._undefer(key)
        self.deferred.append(key)

    def undo(self) -> None:
        """Withdraw this annotator's last answer; its pair comes back first (JetxError if it cannot)."""
        with self.store(readonly=False) as store:
            rec = A.undo_last(store, self.annotator)
        self.front = pair_key(rec.a, rec.b)
        self._undefer(self.front)

    def _undefer(self, key: tuple[int, int]) -> None:
        if key in self.deferred:
            self.deferred.remove(key)

    # -- what the page says --------------------------------------------------------------------------

    def progress(self) -> tuple[float, str]:
        """(percent answered, the progress line in markdown)."""
        total = self.budget if self.budget is not None else self.answered + len(self.pairs)
        frac = 100.0 * min(self.answered, total) / total if total else 100.0
        left = len(self.pairs)
        return float(frac), (f"answered **{self.answered}** / {total}"
                             + ("" if self.budget is None else " (budget)")
                             + f" · {left} pair{'s' if left != 1 else ''} in the queue")

    def status(self, on_screen: Pair | None) -> str:
        """The status line above the answer buttons (markdown), with `on_screen` the pair shown or None."""
        state = self.state
        training = state is not None and state.loop_annotator not in (None, "oracle")
        if on_screen is not None and on_screen.source == "training":
            n_left = len(state.requests) if state is not None else 0
            return (f"**the training loop is waiting for this answer** (episode {on_screen.episode}, "
                    f"{n_left} left)")
        if on_screen is not None:
            status = "**which is better, A or B?**"
            if training and state is not None and state.loop_annotator not in (ANY_HUMAN, self.annotator):
                status += (f"  \n(training takes {escape.markdown(state.loop_annotator)}'s answers; yours are kept "
                           "for comparison)")
            return status
        if self.feeds_loop() and state is not None:
            pend = state.pending
            if pend is not None:
                return f"**waiting for the training loop**: episode {pend.episode}'s answers are in; refitting"
            return (f"**waiting for the training loop** to fly episode {state.episodes_done + 1}; "
                    "its pairs will appear here")
        if self.budget is not None and self.answered >= self.budget:
            return f"**budget reached**: {self.answered} answers. Thank you!"
        return "**no pairs left to answer** in this run. Thank you!"
