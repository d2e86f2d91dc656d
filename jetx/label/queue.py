"""Which pairs an annotator is shown, in which order, and which way round: pure functions, no I/O.

A labelling session rebuilds its queue from the run store after every answer, so the queue is a pure
function of what the store holds (trajectory ids, every answer so far, the online loop's open requests)
and of a seed. That is what makes a session resumable: kill it, reopen it, and the same queue comes
back minus what was answered.

Order of the queue, first to last:

1. **training**: pairs the online loop (`jetx train --annotator human`) is waiting for, oldest first.
   They ignore the budget: the loop cannot fly on until they are answered.
2. mode ``online`` ("newest against random earlier ones", as the loop asks):
   a. **replay**: pairs other annotators (the oracle included) have already answered, in their order of
      arrival. In a run made by the online loop these are exactly the pairs the loop asked, in its
      order, and answering the same pairs is what makes experts comparable (`jetx experts`).
   b. **online**: for each trajectory in episode order, `k_batch` partners drawn uniformly without
      replacement from the earlier ones (seeded per trajectory).
   mode ``all``: every pair of the run, the ones other annotators answered first (in arrival order),
   then the rest in a seeded random order.
   With an active pair-selection strategy (``query`` other than ``random``, `jetx.trainer.loop.query`),
   the part after the replayed / others' pairs is instead **query**: the strategy's next `query_batch`
   pairs among every pair of the run this annotator has not answered, judged on this annotator's own
   answers (`query_data`) with a generator seeded by (seed, number of the annotator's answers), so it is
   recomputed, deterministically, after each answer.
3. Pairs skipped in this session go to the end, in the order they were skipped (a skip is not an
   answer: it is not stored, and after a restart the pair is back in its place).

Never in the queue: a pair this annotator has answered, in either order. The budget caps answers, not
pairs: with ``budget = N`` the queue holds at most N minus the annotator's answers so far (plus the
training pairs).

Which way round: each pair is shown as (A, B) in an order drawn from the seed and the pair alone, so
the newest trajectory is not always on the same side (a side bias would otherwise line up with
recency), and a pair always looks the same after a restart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from jetx.trainer.loop.query import QueryData, candidate_pairs, pair_key, select_pairs

MODES = ("online", "all")
DEFAULT_K_BATCH = 5  # the paper's K_batch = K_max / N_max = 1000 / 200
SOURCES = ("training", "replay", "online", "all", "query")
QUERY_BATCH = 5  # pairs an active strategy puts in the queue at a time



@dataclass(frozen=True)
class Request:
    """A pair the online loop waits for: trajectory `a` (the new one) against `b`, in `episode`."""

    a: int
    b: int
    episode: int


@dataclass(frozen=True)
class Pair:
    """One comparison to show: `a` as "A" (left / blue), `b` as "B" (right / orange).

    Attributes:
        a, b: trajectory ids in presentation order.
        source: 'training', 'replay', 'online', 'all' or 'query' (see the module docstring).
        episode: for 'training', the loop episode that waits for the answer.
    """

    a: int
    b: int
    source: str
    episode: int | None = None

    @property
    def key(self) -> tuple[int, int]:
        """The pair's unordered identity."""
        return pair_key(self.a, self.b)


def presented(a: int, b: int, seed: int) -> tuple[int, int]:
    """(A, B): the pair in the order it is shown, a fixed coin flip per (seed, pair)."""
    lo, hi = pair_key(a, b)
    flip = np.random.default_rng([int(seed) & 0xFFFFFFFF, lo, hi]).random() < 0.5
    return (hi, lo) if flip else (lo, hi)


def online_pairs(traj_ids: Sequence[int], k_batch: int = DEFAULT_K_BATCH, seed: int = 0) -> list[tuple[int, int]]:
    """(newest, earlier) pairs as the online loop draws them: each trajectory after the first against
    min(k_batch, number of earlier ones) earlier trajectories, uniformly without replacement."""
    if k_batch < 1:
        raise ValueError(f"k_batch must be >= 1, got {k_batch}")
    ids = [int(i) for i in traj_ids]
    out: list[tuple[int, int]] = []
    for pos in range(1, len(ids)):
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 7, ids[pos]])
        k = min(int(k_batch), pos)
        for j in rng.choice(pos, size=k, replace=False):
            out.append((ids[pos], ids[int(j)]))
    return out


def all_pairs(traj_ids: Sequence[int], seed: int = 0) -> list[tuple[int, int]]:
    """Every unordered pair of `traj_ids` once, in a seeded random order."""
    ids = sorted(int(i) for i in traj_ids)
    n = len(ids)
    if n < 2:
        return []
    ii, jj = np.triu_indices(n, k=1)
    order = np.random.default_rng([int(seed) & 0xFFFFFFFF, 11]).permutation(len(ii))
    arr = np.asarray(ids)
    return [(int(arr[ii[k]]), int(arr[jj[k]])) for k in order]


def answered_by(answers: Iterable[tuple[int, int, str]], annotator: str) -> set[tuple[int, int]]:
    """Unordered pairs `annotator` has answered (either order)."""
    return {pair_key(a, b) for a, b, who in answers if who == annotator}


def build_queue(
    traj_ids: Sequence[int],
    answers: Sequence[tuple[int, int, str]],
    annotator: str,
    mode: str = "online",
    requests: Sequence[Request] = (),
    k_batch: int = DEFAULT_K_BATCH,
    seed: int = 0,
    deferred: Sequence[tuple[int, int]] = (),
    budget: int | None = None,
    query: str = "random",
    query_data: QueryData | None = None,
    query_batch: int = QUERY_BATCH,
) -> list[Pair]:
    """The annotator's queue, first pair first (see the module docstring for the order).

    Args:
        traj_ids: the run's stored trajectory ids in episode order (a pending trajectory the loop has not
            stored yet appears only through `requests`).
        answers: every answer in the run, (a, b, annotator) in order of arrival, including answers the
            loop has not collected yet.
        annotator: whose queue.
        mode: 'online' or 'all'.
        requests: the loop's open requests this annotator may answer (already-answered ones left out).
        k_batch: partners per trajectory in 'online' mode.
        seed: seed of the partner draws, the 'all' order and the presentation order.
        deferred: pairs skipped in this session (unordered keys or either order), oldest skip first.
        budget: cap on this annotator's answers in the run (None: no cap).
        query: pair-selection strategy of the pairs after the replayed ones ('random': the online / all
            order above).
        query_data: what an active strategy looks at: the run's trajectories and this annotator's answers
            (needed unless query is 'random').
        query_batch: how many pairs an active strategy puts in the queue.
    """
    if mode not in MODES:
        raise ValueError(f"unknown queue mode {mode!r}; modes are: {', '.join(MODES)}")
    if budget is not None and budget < 0:
        raise ValueError(f"budget must be >= 0, got {budget}")
    valid = {int(i) for i in traj_ids}
    mine = answered_by(answers, annotator)
    taken = set(mine)  # pairs already placed in the queue or answered: never offered (again)
    training = _training_pairs(requests, taken, seed)
    others_first = [(int(a), int(b)) for a, b, who in answers
                    if who != annotator and int(a) in valid and int(b) in valid]
    if query != "random":
        if query_data is None:
            raise ValueError(f"query strategy {query!r} needs query_data")
        candidates = [(p, "replay" if mode == "online" else "all") for p in others_first]
        exclude = taken | {pair_key(a, b) for a, b in others_first}
        n = int(query_batch)
        if budget is not None:
            n = min(n, max(0, int(budget) - len(mine) - len(exclude - taken)))
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 13, len(mine)])
        picks = select_pairs(query, query_data, n, rng, candidates=candidate_pairs(traj_ids, exclude)) if n else []
        candidates += [((q.a, q.b), "query") for q in picks]
    elif mode == "online":
        candidates = [(p, "replay") for p in others_first]
        candidates += [(p, "online") for p in online_pairs(traj_ids, k_batch, seed)]
    else:
        candidates = [(p, "all") for p in others_first] + [(p, "all") for p in all_pairs(traj_ids, seed)]

    later = [pair_key(a, b) for a, b in deferred]
    rest = _untaken_pairs(candidates, taken, later, seed)
    if budget is not None:
        rest = rest[: max(0, int(budget) - len(mine))]
    # a skipped training pair goes behind the other training pairs, never behind the rest: the loop needs it
    training.sort(key=lambda p: later.index(p.key) + 1 if p.key in later else 0)
    return training + rest


def _training_pairs(requests: Sequence[Request], taken: set[tuple[int, int]], seed: int) -> list[Pair]:
    """The loop's open requests not yet taken, oldest episode first, as shown (adds them to `taken`)."""
    training: list[Pair] = []
    for req in sorted(requests, key=lambda r: (r.episode, r.b)):
        k = pair_key(req.a, req.b)
        if k in taken:
            continue
        taken.add(k)
        a, b = presented(req.a, req.b, seed)
        training.append(Pair(a, b, "training", int(req.episode)))
    return training


def _untaken_pairs(candidates: Sequence[tuple[tuple[int, int], str]], taken: set[tuple[int, int]],
                   later: Sequence[tuple[int, int]], seed: int) -> list[Pair]:
    """The candidates (pair, source) not yet taken, each once and as shown, the skipped ones (`later`, in
    skip order) at the end (adds them to `taken`)."""
    later_set = set(later)
    rest: list[Pair] = []
    parked: dict[tuple[int, int], Pair] = {}
    for (a, b), source in candidates:
        k = pair_key(a, b)
        if k in taken or a == b:
            continue
        taken.add(k)
        pa, pb = presented(a, b, seed)
        pair = Pair(pa, pb, source)
        if k in later_set:
            parked[k] = pair
        else:
            rest.append(pair)
    return rest + [parked[k] for k in dict.fromkeys(later) if k in parked]
