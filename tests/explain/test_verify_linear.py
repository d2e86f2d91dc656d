"""`jetx verify` on trees with linear leaves: exact ranges against a brute-force computation from the tree
JSON, every prediction inside them, and witness points that are where the report says."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.explain.verify import OPERATORS, parse_region, verify_tree
from jetx.trainer.reward.tree import LinearLeaves, RewardTree
from random_trees import NAMES, random_tree



def random_linear_tree(rng: np.random.Generator) -> RewardTree:
    return random_tree(rng, max_depth=3, slots=2)


def random_conditions(rng: np.random.Generator) -> list[str]:
    out = []
    for _ in range(int(rng.integers(1, 3))):
        f = NAMES[int(rng.integers(0, 3))]
        op = OPERATORS[int(rng.integers(0, len(OPERATORS)))]
        out.append(f"{f} {op} {int(rng.integers(-1, 6)) + (0.5 if rng.random() < 0.5 else 0)}")
    return out


# -- the brute force: from the JSON alone --------------------------------------------------------------


def json_leaves(data: dict) -> list[tuple[int, dict[int, list]]]:
    """(node, per-feature [lo, hi, lo_closed, hi_closed]) of every leaf, read from the JSON's node lists."""
    nodes = data["nodes"]
    out = []

    def walk(node: int, box: dict[int, list]) -> None:
        f = nodes["feature"][node]
        if f < 0:
            out.append((node, box))
            return
        t = nodes["threshold"][node]
        lo, hi, lc, hc = box.get(f, [-math.inf, math.inf, False, False])
        walk(nodes["left"][node], {**box, f: [lo, t, lc, False] if t <= hi else [lo, hi, lc, hc]})
        walk(nodes["right"][node], {**box, f: [t, hi, True, hc] if t >= lo else [lo, hi, lc, hc]})

    walk(0, {})
    return out


def condition_interval(cond: str) -> tuple[int, list]:
    name, op, v = cond.split()
    v = float(v)
    return NAMES.index(name), {"<": [-math.inf, v, False, False], "<=": [-math.inf, v, False, True],
                               ">": [v, math.inf, False, False], ">=": [v, math.inf, True, False],
                               "==": [v, v, True, True]}[op]


def meet(a: list, b: list) -> list:
    lo, lc = (a[0], a[2]) if a[0] > b[0] else (b[0], b[2]) if b[0] > a[0] else (a[0], a[2] and b[2])
    hi, hc = (a[1], a[3]) if a[1] < b[1] else (b[1], b[3]) if b[1] < a[1] else (a[1], a[3] and b[3])
    return [lo, hi, lc, hc]


def nonempty(iv: list) -> bool:
    return iv[0] < iv[1] or (iv[0] == iv[1] and iv[2] and iv[3])


def formula(data: dict, node: int, x: np.ndarray) -> float:
    """The leaf's reward formula of the JSON at x."""
    r = data["nodes"]["value"][node]
    lin = data.get("linear")
    if lin:
        for f, s, c, lo, hi in zip(*(lin[k][node] for k in ("feature", "slope", "centre", "low", "high"))):
            if f >= 0 and s != 0:
                r += s * (min(max(x[f], lo), hi) - c)
    return r


def brute_ranges(data: dict, pieces: list[list[tuple[int, list]]], crit: list[list[float]]) -> tuple[float, float]:
    """(inf, sup) of the reward over the union of boxes: each box's formula is piecewise linear between
    the critical values, so its extremes over the box's closure are on the critical grid."""
    values = []
    for node, box in pieces:
        axes = []
        for f in range(3):
            lo, hi, _, _ = box.get(f, [-math.inf, math.inf, False, False])
            pts = [c for c in crit[f] if lo <= c <= hi]
            pts += [p for p in (lo, hi) if math.isfinite(p)]
            axes.append(pts or [0.0])
        values += [formula(data, node, np.array(p)) for p in itertools.product(*axes)]
    return min(values), max(values)


def complement(iv: list) -> list[list]:
    out = []
    if iv[0] > -math.inf:
        out.append([-math.inf, iv[0], False, not iv[2]])
    if iv[1] < math.inf:
        out.append([iv[1], math.inf, not iv[3], False])
    return [p for p in out if nonempty(p)]


def test_verify_ranges_are_exact_on_random_linear_trees():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(250):
        tree = random_linear_tree(rng)
        conds = random_conditions(rng)
        try:
            region = parse_region(conds, NAMES)
        except JetxError:
            continue
        data = json.loads(tree.to_json())
        lin = data.get("linear", {})
        crit = [sorted({c for cond in conds for c in [float(cond.split()[2])] if NAMES.index(cond.split()[0]) == f}
                       | {t for g, t in zip(data["nodes"]["feature"], data["nodes"]["threshold"]) if g == f}
                       | {v for k in ("low", "high") for row_f, row in zip(lin.get("feature", []), lin.get(k, []))
                          for g, v in zip(row_f, row) if g == f}) for f in range(3)]
        region_box: dict[int, list] = {}
        for cond in conds:
            f, iv = condition_interval(cond)
            region_box[f] = meet(region_box[f], iv) if f in region_box else iv
        inside, outside = [], []
        for node, box in json_leaves(data):
            part = {f: meet(box.get(f, [-math.inf, math.inf, False, False]), iv) for f, iv in region_box.items()}
            part = {**box, **part}
            if all(nonempty(iv) for iv in part.values()):
                inside.append((node, part))
            for f, iv in region_box.items():
                for piece in complement(iv):
                    sub = {**box, f: meet(box.get(f, [-math.inf, math.inf, False, False]), piece)}
                    if all(nonempty(v) for v in sub.values()):
                        outside.append((node, sub))
        res = verify_tree(tree, region)
        want_in = brute_ranges(data, inside, crit)
        assert res.inside_range == pytest.approx(want_in, abs=1e-6)
        report = json.loads(json.dumps(res.to_dict()))
        assert report["inside_range"] == pytest.approx(list(want_in), abs=1e-6)
        if outside:
            want_out = brute_ranges(data, outside, crit)
            assert res.outside_range == pytest.approx(want_out, abs=1e-6)
        else:
            assert res.outside_range is None
        # every prediction in the region lies in the range; every one outside in the outside range
        P = rng.uniform(-2.0, 7.0, (400, 3))
        P[:100] = np.round(P[:100] * 2) / 2  # many points on thresholds and clip ends
        pred, mask = tree.predict(P), region.contains(P, NAMES)
        lo, hi = res.inside_range
        assert np.all(pred[mask] >= lo - 1e-9) and np.all(pred[mask] <= hi + 1e-9)
        if res.outside_range is not None:
            olo, ohi = res.outside_range
            assert np.all(pred[~mask] >= olo - 1e-9) and np.all(pred[~mask] <= ohi + 1e-9)
        # witness points: in the region (or outside), in the named leaf, scoring the extreme
        extremes = [(res.low_in, True), (res.high_in, True)]
        extremes += [] if res.low_out is None else [(res.low_out, False), (res.high_out, False)]
        for ext, want_inside in extremes:
            x = np.array([[ext.point[n] for n in NAMES]])
            assert bool(region.contains(x, NAMES)[0]) == want_inside
            assert int(tree.apply(x)[0]) == ext.leaf
            assert float(tree.predict(x)[0]) == pytest.approx(ext.value, abs=1e-6)
        if res.below is False:  # the witnesses show an inside reward at least an outside one
            x_in = np.array([[res.high_in.point[n] for n in NAMES]])
            x_out = np.array([[res.low_out.point[n] for n in NAMES]])
            assert tree.predict(x_in)[0] >= tree.predict(x_out)[0] - 1e-6
        if res.below:
            assert pred[~mask].size == 0 or pred[mask].size == 0 or pred[mask].max() < pred[~mask].min()
        checked += 1
    assert checked > 150


def test_open_ends_are_approached_not_attained():
    # reward = 1 x clip(f0, 0, 10) in one leaf: inside f0 < 5 the supremum 5 is never reached, outside the
    # minimum 5 is, so every reward inside is below every reward outside although the ranges touch
    lin = LinearLeaves(np.array([[0]]), np.array([[1.0]]), np.array([[0.0]]), np.array([[0.0]]), np.array([[10.0]]))
    tree = RewardTree(NAMES, [-1], [np.nan], [-1], [-1], [0.0], linear=lin)
    res = verify_tree(tree, parse_region(["f0 < 5"], NAMES))
    assert res.inside_range == (0.0, 5.0) and res.outside_range == (5.0, 10.0)
    assert not res.high_in.attained and res.low_out.attained and res.low_in.attained
    assert res.below is True and res.above is False
    res = verify_tree(tree, parse_region(["f0 <= 5"], NAMES))
    assert res.high_in.attained and not res.low_out.attained and res.below is True
    res = verify_tree(tree, parse_region(["f0 <= 5", "f1 < 1"], NAMES))  # now f0 = 5 lies outside too
    assert res.below is False and res.high_in.attained and res.low_out.attained
    assert "approached at an open end" not in res.to_text().split("every reward inside is below")[1].split("\n")[0]


def test_one_leaf_linear_tree_range_is_not_its_mean():
    lin = LinearLeaves(np.array([[0, 1]]), np.array([[2.0, -1.0]]), np.array([[1.0, 0.0]]),
                       np.array([[-1.0, -3.0]]), np.array([[4.0, 3.0]]))
    tree = RewardTree(NAMES, [-1], [np.nan], [-1], [-1], [0.5], linear=lin)
    res = verify_tree(tree, parse_region(["f0 < 2"], NAMES))
    # f0 term 2 x (clip - 1) over f0 < 2: -4 .. 2 (open); f1 term -(clip): -3 .. 3
    assert res.inside_range == (0.5 - 4 - 3, 0.5 + 2 + 3)
    assert res.leaves[0].reward == 0.5 and res.leaves[0].reward_max == 5.5
    assert "2 x f0" in res.to_text() and "f0 -1..4" in res.to_text()


def test_cli_json_ranges_are_the_exact_ones_for_a_fitted_jetx_tree(tmp_path, capsys):
    from jetx.cli import main
    from jetx.trainer.reward.fit import fit_reward_tree
    from jetx.trainer.reward.synth import synthetic_problem

    prob = synthetic_problem(n_traj=40, n_prefs=200, n_feat=4, seed=3)
    tree = fit_reward_tree(prob.X, prob.traj, prob, "tree-jetx", feature_names=prob.feature_names)
    assert tree.has_linear_leaves
    path = tmp_path / "tree.json"
    tree.save(str(path))
    for cond in ("alt < 50", "dist >= 30", "10 <= alt < 70"):
        try:
            main(["verify", str(path), cond, "--json"])
        except SystemExit as exc:
            assert not exc.code
        report = json.loads(capsys.readouterr().out)
        exact = verify_tree(RewardTree.load(str(path)), parse_region([cond], prob.feature_names))
        assert report["inside_range"] == pytest.approx(list(exact.inside_range), abs=1e-6)
        assert report["outside_range"] == pytest.approx(list(exact.outside_range), abs=1e-6)
        region = parse_region([cond], prob.feature_names)
        pred, mask = tree.predict(prob.X), region.contains(prob.X, prob.feature_names)
        lo, hi = report["inside_range"]
        assert lo - 1e-9 <= pred[mask].min() and pred[mask].max() <= hi + 1e-9
        for key in ("below", "above"):
            for side in ("inside", "outside"):
                w = report["witness_points"][key][side]
                x = np.array([[w["point"][n] for n in prob.feature_names]])
                assert tree.predict(x)[0] == pytest.approx(w["value"], abs=1e-6)
