"""Pair selection (`jetx.trainer.loop.query`): the strategies, and the online loop with `--query`.

Strategies are checked on small synthetic problems (random-walk features, the hidden reward
-100 [alt < 50] - |dist - 20|) and hand-made trees, the loop on cheap real runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.loop.query import (
    STRATEGIES, QueryData, candidate_pairs, partner_candidates, select_pairs, tree_columns,
)
from jetx.trainer.reward.recipes import recipe_for
from jetx.trainer.reward.synth import synthetic_problem
from jetx.trainer.reward.tree import RewardTree

from cheap_loop import CHEAP


def problem(n_traj: int = 24, n_prefs: int = 40, seed: int = 0):
    return synthetic_problem(n_traj=n_traj, n_prefs=n_prefs, n_feat=4, min_len=5, max_len=8, seed=seed)


def data_of(pr, k: int | None = None, tree=None) -> QueryData:
    k = len(pr.a) if k is None else k
    return QueryData(pr.X, pr.traj, pr.a[:k], pr.b[:k], pr.p[:k], pr.feature_names,
                     recipe_for("paper", return_sign="negative"), tree=tree)


def keys(queries) -> list[tuple[int, int]]:
    return [(min(q.a, q.b), max(q.a, q.b)) for q in queries]


# -- every strategy -------------------------------------------------------------------------------------


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("k", [0, 3, 40])
def test_strategies_give_distinct_unanswered_pairs_deterministically(strategy, k):
    pr = problem()
    data = data_of(pr, k)
    got = select_pairs(strategy, data, 12, np.random.default_rng(5))
    assert len(got) == 12
    ks = keys(got)
    assert len(set(ks)) == 12 and all(a != b for a, b in ks)
    assert not set(ks) & data.answered()
    ids = set(np.unique(pr.traj).tolist())
    assert all(q.a in ids and q.b in ids and q.reason for q in got)
    again = select_pairs(strategy, data, 12, np.random.default_rng(5))
    assert [(q.a, q.b, q.reason) for q in again] == [(q.a, q.b, q.reason) for q in got]
    # from given candidates, only those: here the online loop's, new trajectory 23 against 0..22
    cand = partner_candidates(23, 23)
    some = select_pairs(strategy, data, 5, np.random.default_rng(1), candidates=cand)
    assert len(some) == 5 and all(q.a == 23 and 0 <= q.b < 23 for q in some)
    assert len({q.b for q in some}) == 5 and not set(keys(some)) & data.answered()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_asking_for_more_than_remain_returns_every_remaining_pair(strategy):
    pr = problem(n_traj=6, n_prefs=12)
    data = data_of(pr)
    got = select_pairs(strategy, data, 50, np.random.default_rng(0))
    assert sorted(keys(got)) == sorted(map(tuple, candidate_pairs(np.unique(pr.traj), data.answered()).tolist()))
    assert select_pairs(strategy, data, 0, np.random.default_rng(0)) == []


def test_random_is_the_loops_draw_and_bad_names_fail():
    pr = problem()
    data = data_of(pr, 0)  # the loop's new trajectory is in no answer yet, so no candidate drops out
    for t, k in ((1, 1), (7, 3), (23, 5)):
        got = select_pairs("random", data, k, np.random.default_rng(t), candidates=partner_candidates(t, t))
        assert [q.b for q in got] == np.random.default_rng(t).choice(t, size=k, replace=False).tolist()
    with pytest.raises(JetxError, match="unknown query strategy 'best'.*random, disagreement, structure"):
        select_pairs("best", data, 3, np.random.default_rng(0))
    with pytest.raises(JetxError, match="positive integer"):
        select_pairs("random", data, -1, np.random.default_rng(0))


def test_candidates_answered_in_either_order_or_repeated_are_dropped():
    pr = problem()
    data = data_of(pr, 5)
    a0, b0 = int(pr.a[0]), int(pr.b[0])
    x, y = next(k for k in map(tuple, candidate_pairs(np.unique(pr.traj)).tolist()) if k not in data.answered())
    cand = np.array([[b0, a0], [a0, b0], [0, 0], [y, x], [x, y]])
    got = select_pairs("random", data, 10, np.random.default_rng(0), candidates=cand)
    assert [(q.a, q.b) for q in got] == [(y, x)]


# -- structure ------------------------------------------------------------------------------------------


def three_leaf_tree(value: float = 0.0) -> RewardTree:
    # x0 < 0.5 -> leaf 1; else x1 < 0.5 -> leaf 2; else leaf 3 (all rewards `value`)
    return RewardTree(["x0", "x1"], [0, -1, 1, -1, -1], [0.5, np.nan, 0.5, np.nan, np.nan], [1, -1, 3, -1, -1],
                      [2, -1, 4, -1, -1], [value] * 5)


COUNTS = [(4, 0, 0), (0, 4, 0), (2, 2, 0), (3, 1, 0), (2, 1, 1), (1, 1, 2), (0, 2, 2)]  # steps per leaf


def counts_data(a, b, p) -> QueryData:
    rows = []
    for n1, n2, n3 in COUNTS:
        rows += [(0.0, 0.0)] * n1 + [(1.0, 0.0)] * n2 + [(1.0, 1.0)] * n3
    traj = np.repeat(np.arange(len(COUNTS)), 4)
    return QueryData(np.array(rows), traj, a, b, p, ["x0", "x1"], tree=three_leaf_tree())


def test_structure_counts_steps_per_leaf_and_threshold_band():
    data = counts_data([0], [1], [1.0])
    cols = tree_columns(data.tree, data.X, data.traj)
    assert cols.labels == ["leaf 1", "leaf 2", "leaf 3", "just below x0 < 0.5", "just above x0 < 0.5",
                           "just below x1 < 0.5", "just above x1 < 0.5"]
    assert cols.Z[:, :3].tolist() == [list(c) for c in COUNTS]
    # every value sits 0.5 from the threshold, so each band holds its whole side (ties at the cut count)
    assert np.array_equal(cols.Z[:, 3], cols.Z[:, 0]) and np.array_equal(cols.Z[:, 4], cols.Z[:, 1] + cols.Z[:, 2])


def test_structure_joins_components_first():
    data = counts_data([0, 2], [1, 3], [1.0, 0.0])  # components {0,1} {2,3} {4} {5} {6}
    got = select_pairs("structure", data, 4, np.random.default_rng(0))
    assert all("joins two components" in q.reason for q in got)
    parent = list(range(len(COUNTS)))

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for q in got:  # four pairs join the five components into one, so each pair joins two
        assert find(q.a) != find(q.b)
        parent[find(q.a)] = find(q.b)


def test_structure_asks_the_most_informative_pairs_once_the_graph_is_connected():
    """With equal leaf rewards every answer is a coin flip to the tree (p (1 - p) = 1/4), so the order is
    the expected information z^T A^-1 z, A = I + 1/4 sum z_k z_k^T over the answers, updated per pick."""
    a, b = [0, 0, 1, 2, 3, 4, 5], [1, 2, 3, 3, 4, 5, 6]  # connected; few answers contrast leaf 3
    data = counts_data(a, b, [1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0])
    Z = tree_columns(data.tree, data.X, data.traj).Z
    A = np.eye(Z.shape[1]) + sum(0.25 * np.outer(Z[i] - Z[j], Z[i] - Z[j]) for i, j in zip(a, b))
    cand = candidate_pairs(range(len(COUNTS)), data.answered())
    got = select_pairs("structure", data, 3, np.random.default_rng(0))
    for q in got:
        d = [Z[i] - Z[j] for i, j in cand]
        info = [z @ np.linalg.solve(A, z) for z in d]
        best = max(info)
        k = next(m for m, (i, j) in enumerate(cand) if {i, j} == {q.a, q.b})
        assert info[k] == pytest.approx(best, rel=1e-9) and "joins" not in q.reason
        A = A + 0.25 * np.outer(d[k], d[k])
        cand = np.delete(cand, k, axis=0)


def test_disagreement_and_structure_fall_back_to_coverage_without_strict_answers():
    pr = problem()
    data = QueryData(pr.X, pr.traj, pr.a[:3], pr.b[:3], np.full(3, 0.5), pr.feature_names)
    seen = set(pr.a[:3].tolist()) | set(pr.b[:3].tolist())
    for s in ("disagreement", "structure"):
        got = select_pairs(s, data, 6, np.random.default_rng(0))
        assert all("no strict preference" in q.reason for q in got)
        touched = [t for q in got for t in (q.a, q.b)]
        assert len(set(touched)) == 12 and not set(touched) & seen  # six disjoint pairs of fresh trajectories


def test_mixed_asks_structures_pairs_and_random_ones_in_the_stated_share():
    from jetx.trainer.loop.query import StructurePairs

    pr = problem()
    data = data_of(pr, 40)
    n_random = 0
    for seed in range(300):  # the online loop's call: one pair, new flight 23 against the earlier ones
        (q,) = select_pairs("mixed", data, 1, np.random.default_rng(seed), candidates=partner_candidates(23, 23))
        assert q.a == 23
        n_random += "random share" in q.reason
    assert 120 <= n_random <= 180  # binomial(300, 1/2): 150 +- 8.7 sd
    # a batch: first structure's picks (given the generator after the share's draw), then random others
    got = select_pairs("mixed", data, 12, np.random.default_rng(3))
    active = [q for q in got if "random share" not in q.reason]
    rng = np.random.default_rng(3)
    assert len(active) == 12 - rng.binomial(12, 0.5) and 0 < len(active) < 12
    assert got[: len(active)] == active
    cand = candidate_pairs(np.unique(pr.traj), data.answered())
    assert keys(active) == keys(StructurePairs().select(data, cand, len(active), rng))


# -- the online loop ----------------------------------------------------------------------------------


def test_loop_with_query_random_asks_exactly_the_papers_pairs(cache_dir, tmp_path):
    """`--query random` is today's loop: the same rs.pairs draw, so the same run bit for bit (the other
    streams are untouched); here the stored pairs are recomputed from the episode streams alone."""
    from jetx.trainer.loop.config import TrainConfig
    from jetx.trainer.loop.online import episode_streams, n_new_prefs, train
    from jetx.trainer.loop.store import RunStore

    cfg = TrainConfig(**{**CHEAP, "task": "chase", "model": "tree", "episodes": 6, "prefs": 12, "seed": 3})
    assert cfg.query == "random"
    train(cfg, tmp_path / "run")
    with RunStore.open(tmp_path / "run") as store:
        prefs = store.preferences()
    done = 0
    for e in range(1, cfg.episodes + 1):
        k = n_new_prefs(cfg, e, done)
        expect = episode_streams(cfg.seed, e).pairs.choice(e - 1, size=k, replace=False).tolist() if k else []
        mine = prefs.episode == e
        assert prefs.b[mine].tolist() == expect and np.all(prefs.a[mine] == e - 1)
        done += k


@pytest.mark.parametrize("strategy", ["structure", "mixed"])
def test_loop_with_an_active_query_keeps_the_loops_contract(cache_dir, tmp_path, strategy):
    from jetx.trainer.loop.config import TrainConfig
    from jetx.trainer.loop.online import _prefs_after, resume, train
    from jetx.trainer.loop.runs import content_digest
    from jetx.trainer.loop.store import RunStore

    cfg = TrainConfig(**{**CHEAP, "task": "chase", "model": "tree", "episodes": 5, "prefs": 9, "seed": 3,
                         "query": strategy})

    class Crash(Exception):
        pass

    def crash_after_3(row, _cfg):
        if row["episode"] == 3:
            raise Crash

    train(cfg, tmp_path / "whole")
    with pytest.raises(Crash):
        train(cfg, tmp_path / "cut", progress=crash_after_3)
    resume(tmp_path / "cut")
    assert content_digest(tmp_path / "cut") == content_digest(tmp_path / "whole")
    with RunStore.open(tmp_path / "whole") as store:
        prefs = store.preferences()
        assert store.config["train"]["query"] == strategy
    assert len(prefs) == _prefs_after(cfg, 5)
    assert np.all(prefs.a == prefs.episode - 1) and np.all(prefs.b < prefs.a)
    assert len({frozenset(x) for x in zip(prefs.a.tolist(), prefs.b.tolist())}) == len(prefs)


def test_pair_contrast_script_measures_gaps_in_return_sd_and_the_worst_flights_share():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[3] / "scripts" / "pair_contrast.py"
    spec = importlib.util.spec_from_file_location("pair_contrast", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    G = np.array([0.0, 1.0, 2.0, 3.0, 10.0])  # sd 3.5214; 25th percentile 1.0
    gap, worst = module.pair_contrast(G, np.array([4, 2]), np.array([0, 3]))
    assert gap == pytest.approx(np.median([10.0, 1.0]) / G.std()) and worst == 0.5  # only (4, 0) has a worst flight
