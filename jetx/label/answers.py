"""Answers in the run store: record, undo, and the hand-over between the online loop and labelling sessions.

Every answer is one short SQLite transaction (``BEGIN IMMEDIATE``, so it is serialised against every
other writer, in this process or another, and waits up to the store's 30 s busy timeout). Inside it the
pair is checked against the annotator's earlier answers in *either* order, so a double click, a second
tab or a second session never stores a pair twice; the store's UNIQUE (a, b, annotator) backs that up.

Ordinary answers go straight into the ``preferences`` table with ``episode = NULL`` (they were not asked
by the online loop, which learns only from the pairs it asked: see `jetx.trainer.loop.online`).

**Hand-over with the online loop** (``jetx train --annotator human``). The loop's new trajectory is not
in the ``trajectories`` table until its episode commits (one transaction per episode), so the loop
publishes it, with the pairs it wants answered, as the artifact ``label/pending``; answers to those
pairs are staged as artifacts ``label/answer/<episode>/<a>-<b>/<annotator>`` (already in the loop's
orientation: a = the new trajectory). When every request has an eligible answer the loop claims them
(``label/claimed/<episode>``, after which they can no longer be undone), fits, and commits the episode
with those answers as its preferences. Staged answers the loop did not take (a second expert answering
the same request) become ordinary preferences once the trajectory is stored, so nothing is lost; see
`collect_stale`.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from jetx.errors import JetxError
from jetx.label.queue import Request, pair_key
from jetx.trainer.loop.annotators import ANY_HUMAN, check_annotator
from jetx.trainer.loop.query import QueryData
from jetx.trainer.reward.recipes import is_tree_model, recipe_for, task_return_sign
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory

PENDING = "label/pending"
ANSWER_PREFIX = "label/answer/"
CLAIM_PREFIX = "label/claimed/"


# -- the loop's pending episode --------------------------------------------------------------------


@dataclass
class Pending:
    """The episode the online loop is waiting on: its new trajectory and the pairs it asked for.

    Attributes:
        episode: the loop episode (1-based).
        traj_id: the id the new trajectory will have once stored.
        trajectory: the new trajectory.
        requests: the pairs asked, (traj_id, partner), in the loop's order.
        who: 'human' (anyone may answer) or the one annotator whose answers the loop takes.
        created: unix time it was published.
    """

    episode: int
    traj_id: int
    trajectory: Trajectory
    requests: list[Request]
    who: str
    created: float

    def eligible(self, annotator: str) -> bool:
        """Whether `annotator`'s answers count for the loop."""
        return self.who == ANY_HUMAN or self.who == annotator


def _traj_to_bytes(tr: Trajectory) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, states=tr.states, actions=tr.actions, features=tr.features, oracle_rewards=tr.oracle_rewards)
    return buf.getvalue()


def _traj_from_bytes(data: bytes, info: dict[str, Any]) -> Trajectory:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in ("states", "actions", "features", "oracle_rewards")}
    return Trajectory(task=info["task"], seed=info.get("seed"), end_reason=info.get("end_reason", "time_limit"),
                      info={"id": info["traj_id"], "episode": info["episode"], "leaf_ids": None, "pending": True},
                      **arrays)


def episodes_done(store: RunStore) -> int:
    """Episodes the online loop has committed (0 for runs not made by the loop)."""
    done = store.get_meta("episodes_done", None)
    return int(done) if done is not None else 0


def publish_pending(store: RunStore, episode: int, traj_id: int, tr: Trajectory, requests: list[Request],
                    who: str) -> None:
    """Make the loop's new trajectory and its requests visible to labelling sessions (joins a transaction)."""
    info = {"episode": int(episode), "traj_id": int(traj_id), "task": tr.task, "seed": tr.seed,
            "end_reason": tr.end_reason, "who": who, "created": time.time(),
            "requests": [[r.a, r.b] for r in requests]}
    store.put_artifact(PENDING, _traj_to_bytes(tr), info)


def read_pending(store: RunStore) -> Pending | None:
    """The episode the loop waits on, or None (none published, or that episode is already committed)."""
    art = store.artifact(PENDING)
    if art is None:
        return None
    data, info = art
    if int(info["episode"]) <= episodes_done(store):
        return None
    tr = _traj_from_bytes(data, info)
    reqs = [Request(int(a), int(b), int(info["episode"])) for a, b in info["requests"]]
    return Pending(int(info["episode"]), int(info["traj_id"]), tr, reqs, str(info["who"]), float(info["created"]))


# -- staged answers ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Staged:
    """An answer to one of the loop's requests, waiting for the loop (oriented as the request)."""

    name: str  # its artifact name
    episode: int
    a: int
    b: int
    p: float
    annotator: str
    created: float
    time_spent_s: float | None
    confidence: float | None


def _answer_name(episode: int, a: int, b: int, annotator: str) -> str:
    return f"{ANSWER_PREFIX}{int(episode)}/{int(a)}-{int(b)}/{annotator}"


def staged_answers(store: RunStore, episode: int | None = None) -> list[Staged]:
    """Staged answers (of one episode, or all), in order of arrival."""
    prefix = ANSWER_PREFIX if episode is None else f"{ANSWER_PREFIX}{int(episode)}/"
    out = []
    for name in store.artifact_names():
        if not name.startswith(prefix):
            continue
        art = store.artifact(name)
        if art is None:
            continue
        i = art[1]
        out.append(Staged(name, int(i["episode"]), int(i["a"]), int(i["b"]), float(i["p"]), str(i["annotator"]),
                          float(i["created"]), i.get("time_spent_s"), i.get("confidence")))
    out.sort(key=lambda s: (s.created, s.name))
    return out


def claimed(store: RunStore, episode: int) -> set[str]:
    """Names of the staged answers the loop has taken for `episode` (empty if not claimed yet)."""
    art = store.artifact(f"{CLAIM_PREFIX}{int(episode)}")
    return set() if art is None else set(art[1].get("answers", []))


def first_answers(pending: Pending, staged: list[Staged]) -> dict[tuple[int, int], Staged]:
    """Per request (a, b): the earliest staged answer by an eligible annotator."""
    wanted = {(r.a, r.b) for r in pending.requests}
    out: dict[tuple[int, int], Staged] = {}
    for s in staged:
        if s.episode == pending.episode and (s.a, s.b) in wanted and pending.eligible(s.annotator):
            out.setdefault((s.a, s.b), s)
    return out


def open_requests(store: RunStore, annotator: str) -> tuple[Pending | None, list[Request]]:
    """The pending episode and its requests `annotator` may still answer (eligible, no answer yet)."""
    pending = read_pending(store)
    if pending is None or not pending.eligible(annotator) or claimed(store, pending.episode):
        return pending, []
    done = first_answers(pending, staged_answers(store, pending.episode))
    return pending, [r for r in pending.requests if (r.a, r.b) not in done]


def claim(store: RunStore, pending: Pending) -> list[Staged] | None:
    """The loop takes one eligible answer per request, in request order; None while any is missing."""
    with store.transaction():
        firsts = first_answers(pending, staged_answers(store, pending.episode))
        if len(firsts) < len(pending.requests):
            return None
        taken = [firsts[(r.a, r.b)] for r in pending.requests]
        store.put_artifact(f"{CLAIM_PREFIX}{pending.episode}", b"", {"answers": [s.name for s in taken]})
        return taken


def collect_stale(store: RunStore) -> int:
    """Tidy the hand-over of committed episodes (joins a transaction); returns answers moved.

    For every episode the loop has committed: staged answers it did not take become ordinary
    preferences (episode NULL; the trajectory now exists), the rest are dropped (their preference is in
    the table), and the claim and pending artifacts go.
    """
    moved = 0
    with store.transaction():
        done = episodes_done(store)
        names = store.artifact_names()
        existing = None
        for s in staged_answers(store):
            if s.episode > done:
                continue
            if existing is None:
                prefs = store.preferences()
                existing = {(pair_key(a, b), who) for a, b, who in zip(prefs.a, prefs.b, prefs.annotator)}
            if (pair_key(s.a, s.b), s.annotator) not in existing:
                store.add_preference(s.a, s.b, s.p, s.annotator, episode=None, time_spent_s=s.time_spent_s,
                                     confidence=s.confidence)
                existing.add((pair_key(s.a, s.b), s.annotator))
                moved += 1
            store.delete_artifact(s.name)
        for name in names:
            if name.startswith(CLAIM_PREFIX) and int(name[len(CLAIM_PREFIX):]) <= done:
                store.delete_artifact(name)
        art = store.artifact(PENDING)
        if art is not None and int(art[1]["episode"]) <= done:
            store.delete_artifact(PENDING)
    return moved


# -- what a session reads ---------------------------------------------------------------------------


@dataclass
class RunState:
    """A snapshot of everything a labelling session's queue and status line depend on.

    Attributes:
        traj_ids: stored trajectory ids in episode (id) order.
        answers: every answer, (a, b, annotator), in order of arrival: stored preferences, then staged ones.
        pending: the episode the loop waits on (None if it waits on nothing).
        requests: the pending requests the session's annotator may still answer.
        status: the run's status ('created', 'running', 'finished', 'stopped').
        episodes_done: episodes the loop has committed.
        loop_annotator: the run's TrainConfig.annotator ('oracle', 'human', a name; None: not a loop run).
        signature: changes whenever any of the above does (cheap change detection).
    """

    traj_ids: list[int]
    answers: list[tuple[int, int, str]]
    pending: Pending | None
    requests: list[Request]
    status: str
    episodes_done: int
    loop_annotator: str | None
    signature: tuple = field(default=())


def loop_annotator(config: dict[str, Any]) -> str | None:
    """The annotator setting of a `jetx train` run's config (None for runs not made by the loop)."""
    train = config.get("train")
    if not isinstance(train, dict):
        return None
    return str(train.get("annotator", "oracle"))


def read_state(store: RunStore, annotator: str) -> RunState:
    """Snapshot the run for `annotator`'s session."""
    ids = store.trajectory_ids()
    prefs = store.preferences()
    answers = [(int(a), int(b), who) for a, b, who in zip(prefs.a, prefs.b, prefs.annotator)]
    staged = staged_answers(store)
    answers += [(s.a, s.b, s.annotator) for s in staged]
    pending, requests = open_requests(store, annotator)
    sig = (len(ids), ids[-1] if ids else -1, len(prefs), int(prefs.id[-1]) if len(prefs) else -1,
           tuple(s.name for s in staged), None if pending is None else (pending.episode, pending.created),
           tuple(requests), store.status, episodes_done(store))
    return RunState(ids, answers, pending, requests, store.status, episodes_done(store),
                    loop_annotator(store.config), sig)


def query_data(store: RunStore, annotator: str) -> QueryData:
    """What an active queue strategy looks at: every stored trajectory's features and `annotator`'s own
    answers between them (stored and staged), with the run's reward-tree settings."""
    from jetx.trainer.flight.features import FEATURE_NAMES

    X, traj = store.features()
    ids = set(np.unique(traj).tolist())
    prefs = store.preferences(annotator)
    rows = [(int(a), int(b), float(p)) for a, b, p in zip(prefs.a, prefs.b, prefs.p)]
    rows += [(s.a, s.b, s.p) for s in staged_answers(store) if s.annotator == annotator]
    rows = [r for r in rows if r[0] in ids and r[1] in ids]
    config = store.config if isinstance(store.config, dict) else {}
    train = config.get("train") if isinstance(config.get("train"), dict) else {}
    sign = train.get("return_sign") or task_return_sign(config.get("task"))
    model = train.get("model") if is_tree_model(str(train.get("model"))) else "tree"
    fit = recipe_for(model, alpha=train.get("alpha"), max_leaves=train.get("max_leaves"), return_sign=str(sign))
    if X.shape[0] == 0:
        X = np.zeros((0, len(FEATURE_NAMES)))
    return QueryData(X, traj, np.array([r[0] for r in rows], dtype=np.int64),
                     np.array([r[1] for r in rows], dtype=np.int64), np.array([r[2] for r in rows]),
                     FEATURE_NAMES, fit)


# -- recording and undoing --------------------------------------------------------------------------


@dataclass(frozen=True)
class Recorded:
    """Where an answer went: a preference row, or a staged answer for the loop."""

    kind: str  # 'preference' or 'staged'
    ref: str  # preference id or artifact name
    a: int
    b: int
    p: float
    episode: int | None = None


def _mine(store: RunStore, annotator: str) -> Iterator[tuple[float, str, Any, int, int, int | None]]:
    """(created, kind, ref, a, b, episode) of every answer `annotator` has in the store."""
    prefs = store.preferences(annotator)
    for i, a, b, ep, created in zip(prefs.id, prefs.a, prefs.b, prefs.episode, prefs.created):
        yield float(created), "preference", int(i), int(a), int(b), (None if ep < 0 else int(ep))
    for s in staged_answers(store):
        if s.annotator == annotator:
            yield s.created, "staged", s.name, s.a, s.b, s.episode


def record_answer(store: RunStore, annotator: str, a: int, b: int, p: float, time_spent_s: float | None = None,
                  confidence: float | None = None) -> Recorded | None:
    """Store one answer p = P(a preferred to b) in one transaction; None if `annotator` already answered
    the pair (either order), so repeats are no-ops rather than duplicates.

    An answer to one of the loop's open requests is staged for the loop (oriented as the request);
    anything else becomes a preference with episode NULL.
    """
    check_annotator(annotator)
    a, b, p = int(a), int(b), float(p)
    if a == b:
        raise JetxError(f"a pair compares trajectory {a} with itself")
    if not 0.0 <= p <= 1.0:
        raise JetxError(f"answer p = {p} is outside [0, 1]")
    if confidence is not None and not 0.0 <= float(confidence) <= 1.0:
        raise JetxError(f"confidence {confidence} is outside [0, 1]")
    key = pair_key(a, b)
    with store.transaction():
        if any(pair_key(x, y) == key for _, _, _, x, y, _ in _mine(store, annotator)):
            return None
        pending = read_pending(store)
        if pending is not None and any(pair_key(r.a, r.b) == key for r in pending.requests):
            req = next(r for r in pending.requests if pair_key(r.a, r.b) == key)
            p_req = p if (a, b) == (req.a, req.b) else 1.0 - p
            name = _answer_name(pending.episode, req.a, req.b, annotator)
            store.put_artifact(name, b"", {
                "episode": pending.episode, "a": req.a, "b": req.b, "p": p_req, "annotator": annotator,
                "created": time.time(), "time_spent_s": time_spent_s, "confidence": confidence})
            return Recorded("staged", name, req.a, req.b, p_req, pending.episode)
        pid = store.add_preference(a, b, p, annotator, episode=None, time_spent_s=time_spent_s,
                                   confidence=confidence)
        return Recorded("preference", str(pid), a, b, p)


def undo_last(store: RunStore, annotator: str) -> Recorded:
    """Withdraw `annotator`'s most recent answer; JetxError if there is none or the loop already used it."""
    with store.transaction():
        latest = max(_mine(store, annotator), default=None, key=lambda r: (r[0], r[1] == "staged"))
        if latest is None:
            raise JetxError(f"{annotator} has no answer to undo in this run")
        created, kind, ref, a, b, episode = latest
        if kind == "preference":
            if episode is not None:
                raise JetxError(f"the last answer ({a} vs {b}) was used by training episode {episode}; "
                                "it can no longer be undone")
            prefs = store.preferences(annotator)
            p = float(prefs.p[prefs.id == ref][0])
            store.delete_preference(ref)
            return Recorded("preference", str(ref), a, b, p)
        if ref in claimed(store, int(episode)):
            raise JetxError(f"the last answer ({a} vs {b}) was taken by training episode {episode}; "
                            "it can no longer be undone")
        art = store.artifact(ref)
        p = float(art[1]["p"]) if art is not None else float("nan")
        store.delete_artifact(ref)
        return Recorded("staged", ref, a, b, p, int(episode))
