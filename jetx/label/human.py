"""The online loop's annotator when people give the labels (``jetx train --annotator human``).

After each episode the loop hands the new trajectory and its partners to `HumanAnnotator.compare_many`,
which publishes them for the labelling sessions (`jetx.label.answers.publish_pending`), then waits until
every pair has an answer from an eligible person (anyone for ``human``, one named expert otherwise),
claims those answers and returns them; the loop then refits and flies on. While it waits it reports a
"waiting for labels" line through `notify`, and every session shows the pairs at the head of its queue.

Killing the loop while it waits loses nothing: the answers stay staged in the store, a resumed run
re-flies the same episode (its random streams depend only on the run seed and the episode) and asks the
same pairs, and finds them already answered.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from jetx.label import answers as A
from jetx.label.queue import Request
from jetx.trainer.loop.annotators import ANY_HUMAN, Label, check_annotator
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class HumanAnnotator:
    """Labels from people in `jetx label` sessions; satisfies `jetx.trainer.loop.annotators.BatchAnnotator`.

    Args:
        store: the run's store, opened for writing (the loop's own connection; used on the loop's thread).
        who: 'human' (the first answer from anyone counts) or one annotator's name (only theirs count).
        poll_s: how often to look for new answers.
        notify: receives the "waiting for labels" status lines (default: stderr).
    """

    def __init__(self, store: RunStore, who: str = ANY_HUMAN, poll_s: float = 0.5,
                 notify: Callable[[str], None] | None = None) -> None:
        if who != ANY_HUMAN:
            check_annotator(who)
        self.store = store
        self.name = who
        self.poll_s = float(poll_s)
        self.notify = notify or _stderr

    def _hint(self) -> str:
        run = Path(self.store.path).parent
        who = "NAME" if self.name == ANY_HUMAN else self.name
        return f"jetx label {run} --annotator {who}"

    def compare_many(self, episode: int, new_id: int, new: Trajectory,
                     partners: Sequence[tuple[int, Trajectory]], rng: np.random.Generator) -> list[Label]:
        """Publish the pairs (new_id, partner) and block until people have answered all of them.

        `rng` is unused: people bring their own randomness.
        """
        del rng
        store = self.store
        requests = [Request(int(new_id), int(pid), int(episode)) for pid, _ in partners]
        with store.transaction():
            A.collect_stale(store)
            art = store.artifact(A.PENDING)
            same = (art is not None and int(art[1]["episode"]) == int(episode) and art[1]["who"] == self.name
                    and art[1]["requests"] == [[r.a, r.b] for r in requests])
            if not same:
                # Answers staged for another version of this episode would belong to a flight nobody will
                # store (a resumed run re-flies identically, so this is only a safety net).
                for s in A.staged_answers(store, episode):
                    store.delete_artifact(s.name)
                store.delete_artifact(f"{A.CLAIM_PREFIX}{int(episode)}")
                A.publish_pending(store, episode, new_id, new, requests, self.name)
        pending = A.read_pending(store)
        assert pending is not None  # just published, and the episode is not committed yet
        said = None
        while True:
            taken = A.claim(store, pending)
            if taken is not None:
                break
            got = len(A.first_answers(pending, A.staged_answers(store, episode)))
            msg = (f"episode {episode}: waiting for labels ({got}/{len(requests)} answered by "
                   f"{'anyone' if self.name == ANY_HUMAN else self.name}); label with: {self._hint()}")
            if msg != said:
                self.notify(msg)
                said = msg
            time.sleep(self.poll_s)
        self.notify(f"episode {episode}: {len(taken)} labels in; refitting")
        return [Label(s.p, s.annotator, s.time_spent_s, s.confidence) for s in taken]
