"""`jetx verify`: exact region checks of reward trees, against exhaustive enumeration and by hand."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import explain_fixture as fx
from jetx.errors import JetxError
from jetx.explain.verify import OPERATORS, parse_region, verify_tree
from jetx.trainer.reward.tree import LeafProvenance, RewardTree
from random_trees import NAMES, random_tree

def random_conditions(rng: np.random.Generator) -> list[str]:
    out = []
    for _ in range(int(rng.integers(1, 4))):
        f = NAMES[int(rng.integers(0, 3))]
        op = OPERATORS[int(rng.integers(0, len(OPERATORS)))]
        v = int(rng.integers(-1, 6)) + (0.5 if rng.random() < 0.5 else 0)  # half of them on a threshold's value
        out.append(f"{v} {op} {f}" if rng.random() < 0.3 else f"{f} {op} {v}")
    return out


def representatives(tree: RewardTree, bounds: dict[str, list[float]]) -> np.ndarray:
    """One point in every cell of the arrangement the tree's thresholds and the region's bounds make:
    per feature every critical value, a point between neighbours and one beyond each end."""
    axes = []
    for j, name in enumerate(NAMES):
        crit = sorted(set(tree.threshold[tree.feature == j].tolist()) | set(bounds.get(name, [])))
        if not crit:
            axes.append([0.0])
            continue
        pts = [crit[0] - 1.0]
        for c, nxt in zip(crit, crit[1:] + [None]):
            pts.append(c)
            pts.append(c + 1.0 if nxt is None else (c + nxt) / 2)
        axes.append(pts)
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


def holds(cond: str, X: np.ndarray) -> np.ndarray:
    """Brute-force evaluation of one condition (as written) on rows of X."""
    tok = cond.split()
    ops = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal, "==": np.equal}
    if tok[0] in NAMES:
        return ops[tok[1]](X[:, NAMES.index(tok[0])], float(tok[2]))
    return ops[tok[1]](float(tok[0]), X[:, NAMES.index(tok[2])])


def test_verify_agrees_with_exhaustive_enumeration_on_random_trees_and_regions():
    rng = np.random.default_rng(2024)
    checked = empty = 0
    for _ in range(300):
        tree = random_tree(rng)
        conds = random_conditions(rng)
        bounds: dict[str, list[float]] = {}
        for c in conds:
            tok = c.split()
            name, v = (tok[0], tok[2]) if tok[0] in NAMES else (tok[2], tok[0])
            bounds.setdefault(name, []).append(float(v))
        P = representatives(tree, bounds)
        inside = np.all([holds(c, P) for c in conds], axis=0)
        if not inside.any():
            with pytest.raises(JetxError, match="the region is empty"):
                parse_region(conds, NAMES)
            empty += 1
            continue
        region = parse_region(conds, NAMES)
        assert np.array_equal(region.contains(P, NAMES), inside)
        # training data: a random sample of the representatives, as trajectories of 3 steps
        rows = P[rng.integers(0, len(P), 30)]
        traj = np.repeat(np.arange(10), 3)
        res = verify_tree(tree, region, rows, traj)
        leaf, reward = tree.apply(P), tree.predict(P)
        want_leaves = sorted(set(leaf[inside].tolist()))
        assert [x.leaf for x in res.leaves] == want_leaves
        for x in res.leaves:
            assert x.inside == (not np.any((leaf == x.leaf) & ~inside))
            assert x.reward_min == x.reward_max == tree.leaf_reward(x.leaf)
        assert res.inside_range == (reward[inside].min(), reward[inside].max())
        if inside.all():
            assert res.outside_range is None and res.below is None and res.above is None
        else:
            assert res.outside_range == (reward[~inside].min(), reward[~inside].max())
            assert res.outside_leaves == sorted(set(leaf[~inside].tolist()))
            assert res.below == (reward[inside].max() < reward[~inside].min())
            assert res.above == (reward[inside].min() > reward[~inside].max())
        in_rows = np.all([holds(c, rows) for c in conds], axis=0)
        assert res.exact_share and res.train_steps_in_region == (int(in_rows.sum()),) * 2
        for x in res.leaves:
            assert x.train_steps_in_region == int(np.sum(in_rows & (tree.apply(rows) == x.leaf)))
        checked += 1
    assert checked > 150 and empty > 10  # both kinds of region were exercised


def test_without_per_step_data_the_provenance_bounds_the_share():
    rng = np.random.default_rng(7)
    for _ in range(40):
        tree = random_tree(rng)
        X = rng.integers(-1, 7, (60, 3)).astype(float) + rng.choice([0.0, 0.5], (60, 3))
        traj = np.repeat(np.arange(12), 5)
        leaf = tree.apply(X)
        tree.provenance = {}
        for lf in np.unique(leaf):
            ids, counts = np.unique(traj[leaf == lf], return_counts=True)
            tree.provenance[int(lf)] = LeafProvenance(ids, counts, np.zeros(len(ids)))
        conds = random_conditions(rng)
        try:
            region = parse_region(conds, NAMES)
        except JetxError:
            continue
        exact = int(region.contains(X, NAMES).sum())
        res = verify_tree(tree, region)
        lo, hi = res.train_steps_in_region
        assert lo <= exact <= hi and res.n_train_steps == 60
        assert res.exact_share == (lo == hi)


def test_the_fixture_tree_by_hand():
    src = fx.source()
    res = verify_tree(src.tree, parse_region(["alt < 50"], fx.NAMES), src.X, src.traj)
    assert [(x.leaf, x.inside, x.train_steps_in_region, x.train_steps) for x in res.leaves] == [(1, True, 3, 3)]
    assert res.inside_range == (1.0, 1.0) and res.outside_range == (0.5, 4.0)
    assert res.below is False and res.witness_below == (1, 5) and res.above is False
    assert res.train_steps_in_region == (3, 3) and res.n_train_steps == 14
    res = verify_tree(src.tree, parse_region(["dist >= 73 and speed < 10"], fx.NAMES), src.X, src.traj)
    assert [(x.leaf, x.inside, x.train_steps_in_region) for x in res.leaves] == [(1, False, 0), (4, True, 2)]
    assert res.inside_range == (1.0, 2.0) and res.outside_range == (0.5, 4.0) and res.outside_leaves == [1, 2, 3, 5]
    # alt == 50 lies on leaf 1's upper threshold, which belongs to the other side
    res = verify_tree(src.tree, parse_region(["alt >= 50", "alt <= 50"], fx.NAMES))
    assert [x.leaf for x in res.leaves] == [2, 3, 4, 5] and not any(x.inside for x in res.leaves)
    res = verify_tree(src.tree, parse_region(["50 <= alt < 60", "dist < 43.3"], fx.NAMES))
    assert [x.leaf for x in res.leaves] == [2] and res.leaves[0].inside is False


@pytest.mark.parametrize("conds, message", [
    (["alt ~ 50"], "unknown operator '~'"),
    (["alt != 50"], "unknown operator '!='"),
    (["alt => 50"], "unknown operator '=>'"),
    (["height < 50"], "unknown feature 'height'"),
    (["alt < 50 and alt > 60"], "the region is empty"),
    (["alt == 3", "alt < 3"], "the region is empty"),
    (["alt <"], "cannot read condition"),
    ([""], "no condition given"),
])
def test_bad_conditions(conds, message):
    with pytest.raises(JetxError, match=message):
        parse_region(conds, fx.NAMES)


def test_cli_on_a_run_and_a_tree_json(tmp_path, run_cli, monkeypatch):
    fx.build_run(tmp_path / "run")
    monkeypatch.chdir(tmp_path)
    code, out, _ = run_cli(["verify", "run", "alt < 50"])
    assert code == 0
    assert "region: alt < 50   [run, update 2 of 2 (task chase)]" in out
    assert "every reward inside is below every reward outside: no" in out
    assert "training timesteps in the region: 3 of 14 (21.4%)" in out
    code, out, _ = run_cli(["verify", "run", "alt < 50", "dist >= 10", "--json"])
    data = json.loads(out)
    assert code == 0 and data["region"] == ["alt < 50", "dist >= 10"] and data["inside_below_outside"] is False
    assert [x["leaf"] for x in data["leaves"]] == [1] and data["train_steps_in_region"] == [3, 3]
    fx.make_tree().save(str(tmp_path / "tree.json"))
    code, out, _ = run_cli(["verify", "tree.json", "alt >= 50 and dist >= 73"])
    assert code == 0 and "between 5 and 5 of 14" not in out and "training timesteps in the region: 5 of 14" in out
    for args, message in ((["run", "alt ~ 5"], "unknown operator"), (["run", "foo < 5"], "unknown feature 'foo'"),
                          (["run", "alt < 5", "alt > 6"], "the region is empty"),
                          (["nowhere.json", "alt < 5"], "no such run folder")):
        code, _, err = run_cli(["verify", *args])
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
