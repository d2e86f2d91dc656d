"""`jetx experts` on a hand-built two-expert run, with every figure worked out by hand; the temperature
MLE on synthetic Bradley-Terry labels; the report's experts section."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.explain.experts import compare_experts, consistency, expert_temperature, format_report, verdict, verdicts
from jetx.viz.experts import experts_html
from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory

# Five trajectories that differ only in altitude (10 k for trajectory k), so each expert's tree can split
# on nothing else.
ALICE = [(1, 0, 1.0), (2, 1, 1.0), (3, 2, 1.0), (2, 0, 1.0), (3, 1, 0.5), (0, 3, 0.0)]  # higher is better
BOB = [(0, 1, 1.0), (1, 2, 1.0), (2, 0, 1.0), (2, 3, 1.0), (3, 2, 1.0), (3, 1, 0.5), (4, 0, 1.0)]


@pytest.fixture()
def two_experts(tmp_path):
    run = tmp_path / "two"
    with RunStore.create(run, {"task": "chase", "seed": 0}) as store:
        for k in range(5):
            f = np.zeros((5, 30))
            f[:, FEATURE_INDEX["alt"]] = 10.0 * k
            store.add_trajectory(Trajectory("chase", np.zeros((6, 37)), np.zeros((5, 4)), f, np.zeros(5)))
        for a, b, p in ALICE:
            store.add_preference(a, b, p, "alice")
        for a, b, p in BOB[:4] + BOB[5:]:
            store.add_preference(a, b, p, "bob")
        # The store now refuses a second answer to a pair in either order; runs written before it did can
        # hold one, so bob's repeat of {2, 3} goes in as such a run has it.
        a, b, p = BOB[4]
        store._conn.execute("INSERT INTO preferences(a, b, p, annotator, created) VALUES (?, ?, ?, 'bob', 0)",
                            (a, b, p))
    return run


def test_verdicts_read_pairs_unordered():
    assert verdict(1, 0, 1.0) == ((0, 1), -1)  # 1 beat 0: the larger id is better
    assert verdict(0, 1, 1.0) == ((0, 1), 1)
    assert verdict(3, 1, 0.5) == ((1, 3), 0)
    v = verdicts([2, 3], [3, 2], [1.0, 1.0])  # the same pair both ways, each side winning once
    assert v == {(2, 3): [1, -1]}
    assert consistency(v).n_repeat_contradictions == 1


def test_hand_built_figures(two_experts):
    rep = compare_experts(two_experts)
    assert rep.experts == ["alice", "bob"]
    assert rep.n_answers == {"alice": 6, "bob": 7} and rep.n_strict == {"alice": 5, "bob": 6}
    # Pairs both answered: {0,1} alice 1>0, bob 0>1 (differ); {1,2} 2>1 vs 1>2 (differ); {0,2} both 2>0
    # (same); {2,3} alice 3>2, bob first said 2>3 (differ); {1,3} both "same" (same): 2 of 5 agree; of the
    # 4 answered strictly by both only {0,2} agrees.
    ag = rep.agreement["alice"]["bob"]
    assert (ag.n_common, ag.n_same, ag.n_strict, ag.n_strict_same) == (5, 2, 4, 1)
    assert ag.rate == pytest.approx(0.4) and ag.strict_rate == pytest.approx(0.25)
    assert rep.agreement["bob"]["alice"].rate == pytest.approx(0.4)
    # alice: no repeats; her strict triangles {0,1,2} (2>1>0, 2>0) and {0,2,3} (3>2>0, 3>0) are transitive.
    ca = rep.consistency["alice"]
    assert (ca.n_repeated, ca.n_repeat_contradictions, ca.n_triangles, ca.n_cyclic) == (0, 0, 2, 0)
    # bob: {2,3} answered both ways with opposite winners; {0,1,2} is 0>1, 1>2, 2>0: a cycle.
    cb = rep.consistency["bob"]
    assert (cb.n_repeated, cb.n_repeat_contradictions, cb.n_triangles, cb.n_cyclic) == (1, 1, 1, 1)
    # alice's tree orders trajectories by altitude as she does: all 5 of her strict answers; of bob's 5
    # strict first answers it agrees with {0,2} (2 better) and {0,4} (4 better, the highest) only.
    assert rep.tree_agreement["alice"]["alice"] == (5, 5)
    assert rep.tree_agreement["bob"]["alice"] == (5, 2)
    t = rep.temperature["alice"]
    assert t.beta is not None and 0 < t.beta < math.inf  # the tie (3 ~ 1) keeps beta off 0
    text = format_report(rep)
    assert "alice / bob  5       40%" in text and "1 of 1" in text


def test_temperature_mle_recovers_a_known_beta():
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, 10.0, 4000)
    for beta in (1.0, 5.0):
        p = (rng.random(len(d)) < 1.0 / (1.0 + np.exp(-d / beta))).astype(float)
        fit = expert_temperature(d, p, scale=10.0)
        assert fit.beta == pytest.approx(beta, rel=0.15)
        assert fit.beta_rel == pytest.approx(fit.beta / 10.0)
    exact = expert_temperature(np.array([3.0, -2.0, 1.0]), np.array([1.0, 0.0, 1.0]), scale=2.0)
    assert exact.beta == 0.0 and "deterministic" in exact.note
    assert expert_temperature(np.zeros(0), np.zeros(0), 1.0).beta is None
    unrelated = expert_temperature(np.array([3.0, -2.0, 1.0]), np.full(3, 0.5), scale=2.0)
    assert unrelated.beta == math.inf and "unrelated" in unrelated.note
    flat = expert_temperature(np.zeros(2), np.array([1.0, 0.0]), scale=2.0)
    assert flat.beta is None and "equal returns" in flat.note


def test_cli_json_text_trees_and_errors(two_experts, tmp_path, run_cli):
    out = json.loads(run_cli.ok(["experts", str(two_experts), "--json", "--save-trees", str(tmp_path / "trees")]).out)
    assert out["agreement"]["alice"]["bob"]["rate"] == pytest.approx(0.4)
    assert out["consistency"]["bob"]["cyclic_rate"] == 1.0
    assert sorted(p.name for p in (tmp_path / "trees").iterdir()) == ["alice.json", "bob.json"]
    assert "1 expert" in run_cli.ok(["experts", str(two_experts), "--annotator", "bob"]).out
    for args, msg in ((["experts", str(two_experts), "--annotator", "carol"], "no answers by 'carol'"),
                      (["experts", str(tmp_path / "nothing")], "no such run")):
        assert msg in run_cli.error(args)


def test_no_preferences_is_an_error_and_a_single_annotator_has_no_report_section(tmp_path, two_experts):
    empty = tmp_path / "empty"
    RunStore.create(empty, {"task": "chase"}).close()
    with pytest.raises(JetxError, match="no preferences"):
        compare_experts(empty)
    assert experts_html(empty) is None
    section = experts_html(two_experts)
    assert section is not None and "alice / bob" in section and "Tree agreement" in section


def write_csvs(tmp_path):
    """The hand-built run as `jetx fit` files: altitude per trajectory, both experts' answers."""
    traj = tmp_path / "t.csv"
    traj.write_text("traj,t,alt,noise\n" + "".join(f"{k},{t},{10 * k},{(k * 7 + t) % 3}\n"
                                                    for k in range(5) for t in range(5)))
    prefs = tmp_path / "p.csv"
    prefs.write_text("a,b,p,annotator\n" + "".join(f"{a},{b},{p},alice\n" for a, b, p in ALICE)
                     + "".join(f"{a},{b},{p},bob\n" for a, b, p in BOB))
    only_alice = tmp_path / "pa.csv"
    only_alice.write_text("a,b,p\n" + "".join(f"{a},{b},{p}\n" for a, b, p in ALICE))
    return traj, prefs, only_alice


def test_fit_annotator_learns_one_experts_tree(tmp_path, run_cli):
    from jetx.trainer.reward.tree import RewardTree

    traj, prefs, only_alice = write_csvs(tmp_path)
    run_cli.ok(["fit", "--trajectories", str(traj), "--preferences", str(prefs), "--annotator", "alice",
                "--out", str(tmp_path / "alice.json")])
    run_cli.ok(["fit", "--trajectories", str(traj), "--preferences", str(only_alice), "--out", str(tmp_path / "ref.json")])
    alice, ref = RewardTree.load(str(tmp_path / "alice.json")), RewardTree.load(str(tmp_path / "ref.json"))
    np.testing.assert_array_equal(alice.threshold, ref.threshold)
    np.testing.assert_array_equal(alice.value, ref.value)
    assert alice.fit_info["inputs"]["annotator"] == "alice"
    err = run_cli.error(["fit", "--trajectories", str(traj), "--preferences", str(prefs), "--annotator", "carol",
                         "--out", str(tmp_path / "c.json")])
    assert "no preferences by annotator 'carol' (annotators: alice, bob)" in err
    assert "no annotator column" in run_cli.error(["fit", "--trajectories", str(traj), "--preferences",
                                                   str(only_alice), "--annotator", "alice", "--out",
                                                   str(tmp_path / "c.json")])


def test_report_gets_an_experts_section(two_experts, tmp_path):
    from jetx.trainer.reward.tree import RewardTree
    from jetx.viz.report import build_report

    with RunStore.open(two_experts, readonly=False) as store:  # reports need a reward-model update
        store.add_update(None, "tree", tree=RewardTree.single_leaf(FEATURE_NAMES, 0.0))
    page = build_report([two_experts], tmp_path / "r.html").read_text()
    assert '<a href="#experts">Experts</a>' in page and "alice / bob" in page
