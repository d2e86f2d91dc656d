"""Human-driven training: the real online loop (`jetx train --annotator ...`) waits for people's answers,
survives a SIGKILL while it waits without losing an answer, and keeps other experts' answers apart.

Like tests/trainer/loop/test_online.py this flies the real JSBSim Chase task with the shipped PETS dynamics and a
cheap planner; the "people" answer through the same library calls the web page makes.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import threading
import time

import numpy as np

from jetx.label import answers as A
from jetx.explain.experts import compare_experts
from jetx.label.human import HumanAnnotator
from jetx.trainer.loop.config import TrainConfig
from jetx.trainer.loop.online import _prefs_after, resume
from jetx.trainer.loop.store import RunStore

from cheap_loop import CHEAP


def answer_open(run, who: str, only: int | None = None, spent: float = 2.0, before: int | None = None) -> int:
    """Answer `who`'s open training requests (at most `only`, of episodes before `before`), preferring the
    lower id; returns how many."""
    if not (run / "run.sqlite").exists():
        return 0
    try:
        with RunStore.open(run, readonly=False) as store:
            _, reqs = A.open_requests(store, who)
            reqs = [r for r in reqs if before is None or r.episode < before]
            done = 0
            for r in reqs[:only]:
                if A.record_answer(store, who, r.a, r.b, 1.0 if r.a < r.b else 0.0, time_spent_s=spent) is not None:
                    done += 1
            return done
    except Exception as exc:  # the store is created under a temporary name first
        if "no such run" in str(exc) or "not a jetx run" in str(exc):
            return 0
        raise


def test_loop_waits_for_its_expert_and_resumes_after_a_kill_without_losing_answers(cache_dir, tmp_path):
    run = tmp_path / "alice-chase"
    cfg = TrainConfig(**CHEAP, task="chase", model="tree", episodes=4, prefs=5, seed=3, annotator="alice")
    code = ("import json, sys; from jetx.trainer.loop.config import TrainConfig; "
            "from jetx.trainer.loop.online import train; from jetx.label.human import HumanAnnotator; "
            "train(TrainConfig(**json.loads(sys.argv[1])), sys.argv[2], people=HumanAnnotator)")
    log = open(tmp_path / "train.log", "w")
    proc = subprocess.Popen([sys.executable, "-c", code, json.dumps(cfg.to_dict()), str(run)], stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 240
        while True:  # alice answers episode 2 and one of episode 3's two pairs
            assert proc.poll() is None, (tmp_path / "train.log").read_text()[-2000:]
            assert time.time() < deadline, "the loop never asked for episode 3"
            if (run / "run.sqlite").exists():
                with RunStore.open(run) as store:
                    pend = A.read_pending(store)
                if pend is not None and pend.episode == 3 and answer_open(run, "alice", only=1, spent=7.25):
                    break
                answer_open(run, "alice", before=3)
            time.sleep(0.2)
        time.sleep(1.0)  # the loop is now waiting for the second answer of episode 3
        with RunStore.open(run) as store:
            assert A.episodes_done(store) == 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    stop = threading.Event()

    def alice() -> None:
        while not stop.is_set():
            answer_open(run, "alice", spent=3.0)
            time.sleep(0.2)

    th = threading.Thread(target=alice, daemon=True)
    th.start()
    try:
        result = resume(run, people=HumanAnnotator)  # re-flies episode 3 identically and finds the answer given before the kill
    finally:
        stop.set()
        th.join(5)
    assert result.status == "finished"
    with RunStore.open(run, readonly=False) as store:
        A.collect_stale(store)
        for a, b in list(zip(store.preferences().a, store.preferences().b))[:3]:  # bob labels alice's pairs
            assert A.record_answer(store, "bob", int(b), int(a), 1.0).kind == "preference"
        prefs = store.preferences()
        leftover = [n for n in store.artifact_names() if n.startswith("label/")]
    con = sqlite3.connect(run / "run.sqlite")
    con_rows = con.execute("SELECT episode, annotator, time_spent_s FROM preferences ORDER BY id").fetchall()
    con.close()
    loop = prefs.select(prefs.episode >= 1)
    assert len(loop) == _prefs_after(cfg, 4) == 5 and set(loop.annotator) == {"alice"}
    assert (3, "alice", 7.25) in con_rows  # the pre-kill answer made it into episode 3
    extras = [(ep, who) for ep, who, _ in con_rows if ep is None]
    assert len(extras) == 3 and {who for _, who in extras} == {"bob"}  # kept apart from the loop's graph
    assert leftover == []  # the hand-over of committed episodes is tidied away
    rep = compare_experts(run)
    assert rep.experts == ["alice", "bob"] and rep.agreement["alice"]["bob"].n_common >= 1


def test_any_human_may_answer_and_the_first_answer_counts(cache_dir, tmp_path):
    from jetx.trainer.loop.online import train

    run = tmp_path / "crowd"
    cfg = TrainConfig(**CHEAP, task="chase", model="tree", episodes=3, prefs=3, seed=5, annotator="human")
    stop = threading.Event()
    turn = {"n": 0}

    def crowd() -> None:
        while not stop.is_set():
            who = ("carol", "dave")[turn["n"] % 2]  # they take turns; each answer is one person's
            turn["n"] += answer_open(run, who)
            time.sleep(0.1)

    th = threading.Thread(target=crowd, daemon=True)
    th.start()
    try:
        train(cfg, run, people=HumanAnnotator)
    finally:
        stop.set()
        th.join(5)
    with RunStore.open(run) as store:
        prefs = store.preferences()
        assert store.status == "finished"
    assert len(prefs) == 3 and set(prefs.annotator) <= {"carol", "dave"} and np.all(prefs.episode >= 1)
