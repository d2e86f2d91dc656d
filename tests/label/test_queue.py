"""The labelling queue (pure): order, exclusions in either order, budget, skips, presentation sides."""

from __future__ import annotations

import numpy as np
import pytest

from jetx.label.queue import (
    Request, all_pairs, answered_by, build_queue, online_pairs, pair_key, presented,
)


def test_presentation_side_is_fixed_per_pair_and_not_always_newest_first():
    sides = [presented(a, b, seed=0) for a in range(1, 30) for b in range(a)]
    assert all(set(s) == {a, b} for s, (a, b) in zip(sides, [(a, b) for a in range(1, 30) for b in range(a)]))
    assert presented(7, 3, 0) == presented(3, 7, 0)  # a pair looks the same whichever way it is asked
    newest_first = sum(s[0] > s[1] for s in sides)
    assert 0.35 * len(sides) < newest_first < 0.65 * len(sides)  # a coin flip, not a side bias
    assert any(presented(a, b, 0) != presented(a, b, 1) for a in range(1, 10) for b in range(a))


def test_online_pairs_are_newest_against_distinct_earlier_ones():
    ids = [0, 1, 2, 3, 4, 5, 6, 7]
    pairs = online_pairs(ids, k_batch=3, seed=5)
    assert pairs == online_pairs(ids, k_batch=3, seed=5)  # seeded
    assert pairs != online_pairs(ids, k_batch=3, seed=6)
    per_new: dict[int, list[int]] = {}
    for new, old in pairs:
        assert old < new  # always against an earlier trajectory
        per_new.setdefault(new, []).append(old)
    assert [len(per_new[i]) for i in range(1, 8)] == [1, 2, 3, 3, 3, 3, 3]  # min(k, earlier ones)
    assert all(len(set(v)) == len(v) for v in per_new.values())
    assert [p[0] for p in pairs] == sorted(p[0] for p in pairs)  # in episode order
    with pytest.raises(ValueError):
        online_pairs(ids, k_batch=0)


def test_all_pairs_covers_every_pair_once():
    pairs = all_pairs([4, 1, 9, 2], seed=3)
    assert sorted(pair_key(*p) for p in pairs) == [(1, 2), (1, 4), (1, 9), (2, 4), (2, 9), (4, 9)]
    assert all_pairs([3], seed=0) == []


def test_queue_never_offers_a_pair_the_annotator_answered_in_either_order():
    ids = list(range(6))
    answers = [(1, 0, "alice"), (0, 2, "alice"), (2, 1, "bob")]
    for mode in ("online", "all"):
        q = build_queue(ids, answers, "alice", mode=mode, k_batch=5)
        keys = [p.key for p in q]
        assert (0, 1) not in keys and (0, 2) not in keys
        assert len(keys) == len(set(keys))  # no pair twice
    assert answered_by(answers, "alice") == {(0, 1), (0, 2)}
    # bob's queue does not know alice's answers, but replays them first in online mode
    qb = build_queue(ids, answers, "bob", mode="online", k_batch=5)
    assert [p.key for p in qb[:2]] == [(0, 1), (0, 2)] and all(p.source == "replay" for p in qb[:2])
    assert (1, 2) not in [p.key for p in qb]


def test_all_mode_asks_pairs_others_answered_first_then_every_other_pair():
    ids = list(range(5))
    q = build_queue(ids, [(3, 4, "bob"), (0, 2, "carol")], "alice", mode="all")
    assert [p.key for p in q[:2]] == [(3, 4), (0, 2)]
    assert len(q) == 10 and {p.key for p in q} == {(i, j) for i in range(5) for j in range(i + 1, 5)}


def test_training_requests_come_first_and_ignore_the_budget():
    ids = list(range(4))
    reqs = [Request(4, 2, episode=5), Request(4, 0, episode=5)]  # trajectory 4 is the loop's pending one
    q = build_queue(ids, [], "alice", requests=reqs, budget=0)
    assert [p.source for p in q] == ["training", "training"]  # budget 0: nothing else
    assert {p.key for p in q} == {(2, 4), (0, 4)} and all(p.episode == 5 for p in q)
    q = build_queue(ids, [], "alice", requests=reqs, budget=2, k_batch=1)
    assert [p.source for p in q] == ["training", "training", "online", "online"]


def test_budget_counts_the_annotators_answers_so_far():
    ids = list(range(6))
    answers = [(1, 0, "alice"), (2, 0, "alice"), (3, 0, "bob")]
    q = build_queue(ids, answers, "alice", budget=5, k_batch=5)
    assert len(q) == 3  # 5 answers wanted, 2 given
    assert build_queue(ids, answers, "alice", budget=2) == []


def test_skipped_pairs_go_to_the_end_in_skip_order():
    ids = list(range(6))
    q0 = build_queue(ids, [], "alice", k_batch=2)
    first, second = q0[0].key, q0[1].key
    q = build_queue(ids, [], "alice", k_batch=2, deferred=[second, first])
    assert [p.key for p in q[-2:]] == [second, first]
    assert len(q) == len(q0)
    # a skipped training pair stays ahead of ordinary pairs, behind the other training pairs
    reqs = [Request(6, 1, 7), Request(6, 2, 7)]
    q = build_queue(ids, [], "alice", requests=reqs, deferred=[(1, 6)])
    assert [p.key for p in q[:2]] == [(2, 6), (1, 6)]


def test_bad_arguments():
    with pytest.raises(ValueError, match="mode"):
        build_queue([0, 1], [], "alice", mode="random")
    with pytest.raises(ValueError, match="budget"):
        build_queue([0, 1], [], "alice", budget=-1)


def test_label_queue_asks_the_strategys_pairs_after_the_replayed_ones():
    from jetx.trainer.loop.query import QueryData
    from jetx.trainer.reward.recipes import recipe_for
    from jetx.trainer.reward.synth import synthetic_problem

    pr = synthetic_problem(n_traj=24, n_prefs=40, n_feat=4, min_len=5, max_len=8, seed=0)
    ids = np.unique(pr.traj).tolist()
    answers = [(int(a), int(b), "oracle") for a, b in zip(pr.a[:6], pr.b[:6])]
    mine = [(int(a), int(b), "alice") for a, b in zip(pr.a[6:10], pr.b[6:10])]
    data = QueryData(pr.X, pr.traj, pr.a[6:10], pr.b[6:10], pr.p[6:10], pr.feature_names,
                     recipe_for("paper", return_sign="negative"))
    q = build_queue(ids, answers + mine, "alice", mode="online", seed=3, query="structure", query_data=data,
                    query_batch=4)
    assert [p.source for p in q] == ["replay"] * 6 + ["query"] * 4
    answered = {(min(a, b), max(a, b)) for a, b, _ in answers + mine}
    assert not {p.key for p in q if p.source == "query"} & answered
    again = build_queue(ids, answers + mine, "alice", mode="online", seed=3, query="structure", query_data=data,
                        query_batch=4)
    assert again == q
    capped = build_queue(ids, answers + mine, "alice", mode="all", seed=3, query="disagreement", query_data=data,
                         budget=4 + 8)
    assert [p.source for p in capped] == ["all"] * 6 + ["query"] * 2
    with pytest.raises(ValueError, match="needs query_data"):
        build_queue(ids, answers, "alice", query="structure")
