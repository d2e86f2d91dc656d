"""Answers in the run store: one transaction each, no duplicates under concurrency, undo, and the
hand-over with the online loop (pending episode, staged answers, claim, tidy-up)."""

from __future__ import annotations

import multiprocessing as mp
import random
import sqlite3
import threading
import time

import numpy as np
import pytest

from jetx.trainer.loop.annotators import check_annotator
from jetx.errors import JetxError
from jetx.label import answers as A
from jetx.label.human import HumanAnnotator
from jetx.label.queue import Request, pair_key
from jetx.trainer.loop.annotators import BatchAnnotator, Label, ask
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory


def make_traj(rng: np.random.Generator, T: int = 4) -> Trajectory:
    return Trajectory("chase", rng.normal(size=(T + 1, 37)), rng.uniform(-1, 1, (T, 4)), rng.normal(size=(T, 30)),
                      rng.normal(size=T))


def make_run(path, n: int = 6) -> None:
    rng = np.random.default_rng(0)
    with RunStore.create(path, {"task": "chase", "seed": 0}) as store:
        for i in range(n):
            store.add_trajectory(make_traj(rng), episode=i + 1)


def rows(path) -> list[tuple]:
    con = sqlite3.connect(path / "run.sqlite")
    try:
        return con.execute("SELECT a, b, p, annotator, episode, time_spent_s, confidence FROM preferences "
                           "ORDER BY id").fetchall()
    finally:
        con.close()


def test_annotator_names_are_checked():
    for ok in ("alice", "Bob_2", "x-y"):
        assert check_annotator(ok) == ok
    for bad, why in (("al ice", "not valid"), ("", "not valid"), ("é", "not valid"), ("a" * 65, "not valid"),
                     ("a/b", "not valid"), ("human", "reserved"), ("oracle-chase", "reserved"), ("Oracle", "reserved")):
        with pytest.raises(JetxError, match=why):
            check_annotator(bad)


def test_record_stores_one_row_with_extras_and_ignores_repeats_in_either_order(tmp_path):
    run = tmp_path / "run"
    make_run(run)
    with RunStore.open(run, readonly=False) as store:
        rec = A.record_answer(store, "alice", 3, 1, 1.0, time_spent_s=4.25, confidence=2 / 3)
        assert rec is not None and rec.kind == "preference"
        assert A.record_answer(store, "alice", 3, 1, 0.0) is None  # same order
        assert A.record_answer(store, "alice", 1, 3, 0.5) is None  # reversed
        assert A.record_answer(store, "bob", 1, 3, 0.0) is not None  # another expert may answer it
        with pytest.raises(JetxError, match="outside"):
            A.record_answer(store, "alice", 0, 1, 1.5)
        with pytest.raises(JetxError, match="itself"):
            A.record_answer(store, "alice", 2, 2, 1.0)
        with pytest.raises(JetxError, match="confidence"):
            A.record_answer(store, "alice", 0, 1, 1.0, confidence=2.0)
        with pytest.raises(JetxError, match="not valid"):
            A.record_answer(store, "al ice", 0, 1, 1.0)
    assert rows(run) == [(3, 1, 1.0, "alice", None, 4.25, pytest.approx(2 / 3)), (1, 3, 0.0, "bob", None, None, None)]


def test_undo_withdraws_the_latest_answer_only_while_the_loop_has_not_used_it(tmp_path):
    run = tmp_path / "run"
    make_run(run)
    with RunStore.open(run, readonly=False) as store:
        with pytest.raises(JetxError, match="no answer to undo"):
            A.undo_last(store, "alice")
        A.record_answer(store, "alice", 0, 1, 1.0)
        time.sleep(0.01)
        A.record_answer(store, "alice", 2, 1, 0.0)
        A.record_answer(store, "bob", 4, 5, 1.0)
        rec = A.undo_last(store, "alice")
        assert (rec.a, rec.b, rec.p) == (2, 1, 0.0)
        assert [(a, b) for a, b, *_ in rows(run)] == [(0, 1), (4, 5)]
        assert A.record_answer(store, "alice", 1, 2, 1.0) is not None  # the withdrawn pair can be answered again
        store.add_preference(3, 0, 1.0, "alice", episode=4)  # an answer a training episode used
        with pytest.raises(JetxError, match="can no longer be undone"):
            A.undo_last(store, "alice")


def _hammer(run, annotator: str, pairs: list[tuple[int, int]], seed: int, out) -> None:
    rng = random.Random(seed)
    order = pairs[:]
    rng.shuffle(order)
    stored = 0
    for a, b in order:
        if rng.random() < 0.5:
            a, b = b, a  # the same pair, asked the other way round
        with RunStore.open(run, readonly=False) as store:  # a connection per answer, as the web app does
            if A.record_answer(store, annotator, a, b, rng.choice([0.0, 0.5, 1.0])) is not None:
                stored += 1
    out.put((annotator, stored))


def test_parallel_writers_lose_nothing_and_duplicate_nothing(tmp_path):
    run = tmp_path / "run"
    make_run(run, n=8)
    pairs = [(i, j) for i in range(8) for j in range(i + 1, 8)]  # 28 pairs
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    procs = [ctx.Process(target=_hammer, args=(run, who, pairs, k, out))
             for k, who in enumerate(["alice", "alice", "bob", "bob"])]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    stored: dict[str, int] = {}
    for _ in procs:
        who, n = out.get(timeout=5)
        stored[who] = stored.get(who, 0) + n
    assert stored == {"alice": 28, "bob": 28}  # each pair stored by exactly one of the two writers
    got = rows(run)
    for who in ("alice", "bob"):
        keys = [pair_key(a, b) for a, b, _, w, *_ in got if w == who]
        assert len(keys) == 28 and set(keys) == set(pairs)


def test_hand_over_with_the_loop_stages_claims_and_tidies(tmp_path):
    run = tmp_path / "run"
    make_run(run, n=3)
    rng = np.random.default_rng(1)
    new = make_traj(rng, T=5)
    reqs = [Request(3, 0, 4), Request(3, 2, 4)]
    with RunStore.open(run, readonly=False) as store:
        store.set_meta("episodes_done", 3)
        A.publish_pending(store, 4, 3, new, reqs, "alice")
        pend, open_ = A.open_requests(store, "alice")
        assert pend is not None and pend.traj_id == 3 and open_ == reqs
        np.testing.assert_array_equal(pend.trajectory.states, new.states)
        assert A.open_requests(store, "bob")[1] == []  # only alice's answers count for this loop
        # alice answers the first request shown the other way round: stored in the loop's orientation
        rec = A.record_answer(store, "alice", 0, 3, 1.0, time_spent_s=2.0)
        assert rec.kind == "staged" and (rec.a, rec.b, rec.p) == (3, 0, 0.0)
        assert A.claim(store, pend) is None  # one request still open
        assert [r.b for r in A.open_requests(store, "alice")[1]] == [2]
        # bob's answer to the pending pair is kept too (it is not the loop's, so it waits as an extra)
        assert A.record_answer(store, "bob", 3, 2, 1.0).kind == "staged"
        A.record_answer(store, "alice", 3, 2, 0.5)
        taken = A.claim(store, pend)
        assert [(s.a, s.b, s.p, s.annotator) for s in taken] == [(3, 0, 0.0, "alice"), (3, 2, 0.5, "alice")]
        with pytest.raises(JetxError, match="taken by training"):
            A.undo_last(store, "alice")
        # the loop commits episode 4 with alice's answers...
        with store.transaction():
            store.add_trajectory(new, episode=4, traj_id=3)
            for s in taken:
                store.add_preference(s.a, s.b, s.p, s.annotator, episode=4)
            store.set_meta("episodes_done", 4)
        assert A.read_pending(store) is None
        # ...and the tidy-up turns bob's extra answer into an ordinary preference and drops the rest
        assert A.collect_stale(store) == 1
        assert [n for n in store.artifact_names() if n.startswith("label/")] == []
    assert rows(run) == [(3, 0, 0.0, "alice", 4, None, None), (3, 2, 0.5, "alice", 4, None, None),
                         (3, 2, 1.0, "bob", None, None, None)]


def test_human_annotator_waits_for_answers_and_reports_who_gave_them(tmp_path):
    run = tmp_path / "run"
    make_run(run, n=2)
    rng = np.random.default_rng(2)
    new = make_traj(rng)
    said: list[str] = []
    store = RunStore.open(run, readonly=False)
    human = HumanAnnotator(store, "human", poll_s=0.05, notify=said.append)
    assert isinstance(human, BatchAnnotator)

    def expert() -> None:
        while True:
            with RunStore.open(run, readonly=False) as st:
                _, reqs = A.open_requests(st, "carol")
                if len(reqs) == 2:
                    time.sleep(0.2)
                    A.record_answer(st, "carol", reqs[0].a, reqs[0].b, 1.0, time_spent_s=3.0, confidence=1.0)
                    A.record_answer(st, "dave", reqs[1].b, reqs[1].a, 1.0)
                    return
            time.sleep(0.05)

    th = threading.Thread(target=expert)
    th.start()
    labels = ask(human, 3, 2, new, [(0, make_traj(rng)), (1, make_traj(rng))], np.random.default_rng(0))
    th.join()
    store.close()
    assert labels == [Label(1.0, "carol", 3.0, 1.0), Label(0.0, "dave", None, None)]
    assert any("waiting for labels (0/2" in s for s in said) and "2 labels in" in said[-1]


def test_ask_wraps_a_plain_annotator():
    class Coin:
        name = "coin"

        def compare(self, a, b, rng):
            return float(rng.random() < 0.5)

    rng = np.random.default_rng(0)
    t = make_traj(rng)
    labels = ask(Coin(), 2, 1, t, [(0, t)], np.random.default_rng(3))
    assert len(labels) == 1 and labels[0].annotator == "coin" and labels[0].p in (0.0, 1.0)
    assert ask(Coin(), 1, 0, t, [], rng) == []
