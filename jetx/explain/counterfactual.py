"""Counterfactuals for one timestep: the smallest feature change that would have earned more reward.

Beyond the paper. A leaf is a hyperrectangle (`RewardTree.bounds`), so the closest point of another leaf
to a feature vector x is found feature by feature: every bound x violates is moved to just inside it
(``x_f >= lo`` -> x_f = lo; ``x_f < hi`` -> x_f = hi - eps, eps a millionth of the feature's spread), and
all other features stay as they are. A leaf is offered when its reward is higher than the step's and at
most `max_changes` features must change; options are ranked by the size of the change, measured as the
sum over changed features of |change| / spread, the spread being the feature's standard deviation over
the source's timesteps (1 for a constant feature). Every option is checked by applying the tree to the
changed vector; only options that land in the named leaf are reported.

In a linear leaf (jetx's recipe) the reward also changes along the leaf's slopes, so an option may move
features inside a leaf as well: in the step's own leaf, the smallest change that gains at least
`MIN_GAIN_SHARE` of the tree's reward range; in another linear leaf, when its nearest point does not
score more, the smallest further moves along its slopes that do. Each slope term rises linearly up to a
clip end and is flat beyond, so the cheapest moves go feature by feature in order of gain per distance
(`slope_moves`), and the reward of every option is the tree's prediction at the changed point.

These are changes in feature space: they ignore how features are coupled through the flight (raising
``alt`` alone may not be physically reachable without changing ``pitch_error``), so they say what the
tree rewards, not how to fly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.explain.render import oracle_note, signed
from jetx.explain.source import ExplainSource
from jetx.explain.terms import SlopeTerm, metres_per_unit, slope_terms
from jetx.trainer.reward.tree import Condition, format_threshold

MAX_CHANGES = 2
MAX_OPTIONS = 3
MIN_GAIN_SHARE = 0.01  # a move along slopes must gain this share of the tree's reward range to be offered
_EPS_SPREAD = 1e-6  # how far inside a '<' bound a changed value goes, in units of the feature's spread


@dataclass
class Change:
    """One feature moved to satisfy one bound of the target leaf."""

    feature: str
    condition: Condition  # the bound it now satisfies
    old: float
    new: float
    spread: float
    along_slope: bool = False  # moved along a linear leaf's slope (else: onto the bound `condition`)

    @property
    def delta(self) -> float:
        return self.new - self.old

    @property
    def distance(self) -> float:
        return abs(self.delta) / self.spread

    def to_dict(self) -> dict[str, Any]:
        return {
            "feature": self.feature, "condition": str(self.condition), "op": self.condition.op,
            "threshold": self.condition.threshold, "old": self.old, "new": self.new, "delta": self.delta,
            "spread": self.spread, "distance": self.distance, "along_slope": self.along_slope,
        }


@dataclass
class Counterfactual:
    """A higher-reward leaf and the change that reaches it."""

    leaf: int
    reward: float
    gain: float
    changes: list[Change]
    landed_leaf: int  # tree.apply of the changed vector (== leaf: checked before reporting)

    @property
    def distance(self) -> float:
        return float(sum(c.distance for c in self.changes))

    def to_dict(self) -> dict[str, Any]:
        return {
            "leaf": self.leaf, "reward": self.reward, "gain": self.gain, "distance": self.distance,
            "landed_leaf": self.landed_leaf, "changes": [c.to_dict() for c in self.changes],
        }


@dataclass
class PathTest:
    """One test on the step's path, with the step's value."""

    condition: Condition
    value: float

    def to_dict(self) -> dict[str, Any]:
        return {"condition": str(self.condition), "feature": self.condition.feature, "op": self.condition.op,
                "threshold": self.condition.threshold, "value": self.value}


@dataclass
class StepExplanation:
    """Why one timestep earns its reward, and (optionally) what would have earned more."""

    traj: int
    t: int
    leaf: int
    reward: float
    oracle: float | None
    path: list[PathTest]
    options: list[Counterfactual] | None  # None: counterfactuals not asked for
    n_better: int  # leaves with a higher reward than the step's
    n_reachable: int  # of those, leaves reachable with at most max_changes features changed
    n_out_of_reach: int  # of those, leaves needing more than max_changes features to change
    n_empty: int  # of those, leaves whose rule no feature vector satisfies (contradictory path)
    max_changes: int
    header: str
    metres: dict[str, float] = field(default_factory=dict)  # feature -> metres per unit (length features)
    notes: list[str] = field(default_factory=list)

    def option_sentence(self, cf: Counterfactual) -> str:
        """'with alt >= 50 at t = 17 this step would score +3.10 instead of -9.40 (leaf 12): alt 45.2 -> 50';
        moves along a linear leaf's slopes read 'dist 30 -> 34.5 along the slope'."""
        conds = " and ".join(str(c.condition) for c in cf.changes if not c.along_slope)
        slopes = [c.feature for c in cf.changes if c.along_slope]
        how = " and ".join(([f"with {conds}"] if conds else [])
                           + ([f"moving {', '.join(slopes)} along {'its' if cf.leaf == self.leaf else 'the'} "
                               f"leaf's slope{'s' * (len(slopes) > 1)}"] if slopes else []))
        where = "the same leaf" if cf.leaf == self.leaf else f"leaf {cf.leaf}"
        moves = ", ".join(self._move(c) for c in cf.changes)
        return (
            f"{how} at t = {self.t} this step would score {signed(cf.reward)} instead of "
            f"{signed(self.reward)} ({where}): {moves}; distance {cf.distance:.2f}"
        )

    def _move(self, c: Change) -> str:
        digits = 6 if c.along_slope else 4
        text = f"{c.feature} {format_threshold(c.old, digits)} -> {format_threshold(c.new, digits)}"
        if c.feature in self.metres:
            m = self.metres[c.feature]
            text += f" ({c.old * m:.0f} m -> {c.new * m:.0f} m)"
        return text

    def _title(self) -> str:
        return f"trajectory {self.traj}, t = {self.t}: leaf {self.leaf}, reward {signed(self.reward)}" + \
            oracle_note(self.oracle)

    def _path_text(self) -> str:
        if not self.path:
            return "(the tree is a single leaf)"
        return " -> ".join(f"{p.condition} [{p.condition.feature} = {format_threshold(p.value)}]" for p in self.path)

    def _option_lines(self) -> list[str]:
        if self.options is None:
            return []
        lines = [
            f"counterfactuals: nearest leaves with a higher reward, changing at most {self.max_changes} "
            "feature(s); distance = sum of |change| / the feature's standard deviation over the data"
        ]
        if self.n_better == 0:
            lines.append("no leaf scores higher than this one")
        lines += [self.option_sentence(cf) for cf in self.options]
        shown = sum(cf.leaf != self.leaf for cf in self.options)  # the step's own leaf is not among n_reachable
        if self.n_reachable > shown:
            lines.append(f"{self.n_reachable - shown} more reachable leaf/leaves score higher, further away")
        if self.n_out_of_reach:
            lines.append(
                f"{self.n_out_of_reach} more leaf/leaves score higher but need more than {self.max_changes} "
                "features to change"
            )
        if self.n_empty:
            lines.append(f"{self.n_empty} higher leaf/leaves have contradictory rules that no timestep can satisfy")
        return lines

    def to_text(self) -> str:
        lines = [f"{self._title()}   [{self.header}]", f"  path: {self._path_text()}"]
        opts = self._option_lines()
        if opts:
            lines.append(f"  {opts[0]}:")
            lines += [f"    {s}" for s in opts[1:]]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        lines = [f"### Trajectory {self.traj}, t = {self.t}", "", self._title()[0].upper() + self._title()[1:], "",
                 f"*{self.header}*", "", f"Path: `{self._path_text()}`", ""]
        opts = self._option_lines()
        if opts:
            lines += [opts[0][0].upper() + opts[0][1:] + ":", ""] + [f"- {s}" for s in opts[1:]] + [""]
        lines += [f"> note: {n}" for n in self.notes]
        return "\n".join(lines).rstrip() + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "step", "source": self.header, "traj": self.traj, "t": self.t, "leaf": self.leaf,
            "reward": self.reward, "oracle": self.oracle, "path": [p.to_dict() for p in self.path],
            "counterfactuals": None if self.options is None else [cf.to_dict() for cf in self.options],
            "n_better": self.n_better, "n_reachable": self.n_reachable, "n_out_of_reach": self.n_out_of_reach, "n_empty": self.n_empty, "max_changes": self.max_changes,
            "notes": self.notes,
        }


def feature_spreads(source: ExplainSource) -> np.ndarray:
    """Standard deviation of each feature over the source's timesteps (1 where it is 0 or undefined)."""
    sd = np.std(source.X, axis=0) if source.has_data else np.ones(len(source.tree.feature_names))
    return np.where(np.isfinite(sd) & (sd > 0), sd, 1.0)


def reach_leaf(
    tree: Any, x: np.ndarray, leaf: int, spreads: np.ndarray
) -> list[Change] | None:
    """The smallest per-feature moves putting x inside `leaf`'s hyperrectangle ([] if already inside).

    None when the hyperrectangle is empty (a path such as `x < 1` then `x >= 2`, which a fitted tree never
    makes but a hand-built one can): no feature vector reaches that leaf.
    """
    index = {n: i for i, n in enumerate(tree.feature_names)}
    bounds = tree.bounds(leaf)
    if any(lo >= hi for lo, hi in bounds.values()):
        return None
    changes: list[Change] = []
    for name, (lo, hi) in bounds.items():
        j = index[name]
        v = float(x[j])
        if v < lo:
            changes.append(Change(name, Condition(name, ">=", lo), v, lo, float(spreads[j])))
        elif v >= hi:
            changes.append(Change(name, Condition(name, "<", hi), v, _below(hi, lo, float(spreads[j])),
                                  float(spreads[j])))
    return changes


def _slope_path(terms: list[SlopeTerm], v: float, lo: float, hi: float) -> tuple[float, float]:
    """(where, gain): the nearest value in [lo, hi] to v where the terms (all on one feature) reward most,
    and what moving there adds. The terms are flat outside their clip ranges, so their best lies at a clip
    end or at an end of [lo, hi]."""
    f = lambda u: float(sum(t.value(u) for t in terms))
    cands = [c for c in [lo, hi, v] + [e for t in terms for e in (t.low, t.high)] if lo <= c <= hi and math.isfinite(c)]
    best = max(f(c) for c in cands)
    where = min((c for c in cands if f(c) >= best), key=lambda c: (abs(c - v), c))
    return where, best - f(v)


def _partial(terms: list[SlopeTerm], v: float, where: float, need: float) -> float:
    """The value between v and `where` nearest to v whose terms add at least `need` over v (bisection on
    the segment, where the terms of one slope rise monotonically)."""
    f = lambda u: float(sum(t.value(u) for t in terms)) - float(sum(t.value(v) for t in terms))
    a, b = v, where
    for _ in range(80):
        mid = a + (b - a) / 2.0
        a, b = (a, mid) if f(mid) >= need else (mid, b)
    return b


def slope_moves(tree: Any, leaf: int, x: np.ndarray, need: float, spreads: np.ndarray, free: set[str],
                max_new: int) -> list[Change] | None:
    """The smallest moves along `leaf`'s slopes, from x (a point of the leaf), adding at least `need` to its
    reward; None when no such moves exist with at most `max_new` features outside `free` changed.

    Distance is sum |change| / spread. Each feature's gain rises linearly up to a clip end and then stays
    flat, so for a chosen set of features the cheapest way is to move them in order of gain per distance,
    the last one only as far as needed (a fractional knapsack); every set of at most `max_new` new
    features is tried.
    """
    index = {n: i for i, n in enumerate(tree.feature_names)}
    bounds = tree.bounds(leaf)
    groups: dict[str, list[SlopeTerm]] = {}
    for term in slope_terms(tree, leaf, {}):
        groups.setdefault(term.feature, []).append(term)
    paths = {}
    for name, terms in groups.items():
        j = index[name]
        lo, hi = bounds.get(name, (-math.inf, math.inf))
        hi = _below(hi, lo, float(spreads[j]))
        where, gain = _slope_path(terms, float(x[j]), lo, hi)
        if gain > 0:
            paths[name] = (where, gain, abs(where - float(x[j])) / float(spreads[j]))
    best: tuple[float, list[Change]] | None = None
    optional = [n for n in paths if n not in free]
    for k in range(min(max_new, len(optional)) + 1):
        for chosen in itertools.combinations(optional, k):
            names = [n for n in paths if n in free] + list(chosen)
            names.sort(key=lambda n: -paths[n][1] / max(paths[n][2], 1e-300))
            left, changes = need, []
            for name in names:
                if left <= 0:
                    break
                j = index[name]
                where, gain, _ = paths[name]
                new = where if gain <= left else _partial(groups[name], float(x[j]), where, left)
                changes.append(Change(name, Condition(name, ">=" if new > x[j] else "<=", new), float(x[j]), new,
                                      float(spreads[j]), along_slope=True))
                left -= gain
            if left <= 0:
                cost = sum(c.distance for c in changes)
                if best is None or cost < best[0]:
                    best = (cost, changes)
    return None if best is None else best[1]


def _below(hi: float, lo: float, spread: float) -> float:
    """The value just inside an open upper bound `hi`: eps below it, eps a millionth of the feature's
    spread (at most half the interval; the next float down when eps is below float resolution there)."""
    if not math.isfinite(hi):
        return hi
    eps = _EPS_SPREAD * spread
    if math.isfinite(lo):
        eps = min(eps, (hi - lo) / 2.0)
    new = hi - eps
    return new if new < hi else float(np.nextafter(hi, -np.inf))


def _option(tree: Any, x: np.ndarray, leaf: int, reward: float, min_gain: float, spreads: np.ndarray,
            max_changes: int) -> Counterfactual | str:
    """The smallest change putting x in `leaf` and scoring more than `reward` (at least `min_gain` more when
    the move into the leaf alone does not score more), or why there is none: 'empty' (no point in the
    leaf), 'far' (more than `max_changes` features to change)."""
    index = {n: i for i, n in enumerate(tree.feature_names)}
    changes = reach_leaf(tree, x, leaf, spreads)
    if changes is None:
        return "empty"
    if len(changes) > max_changes:
        return "far"
    x2 = x.copy()
    for c in changes:
        x2[index[c.feature]] = c.new
    r = float(tree.predict(x2[None, :])[0])
    if r <= reward:
        moved = {c.feature for c in changes}
        extra = slope_moves(tree, leaf, x2, reward + min_gain - r, spreads, moved, max_changes - len(moved))
        if extra is None:
            return "far"
        by_name = {c.feature: c for c in changes}
        for c in extra:
            x2[index[c.feature]] = c.new
            first = by_name.get(c.feature)
            by_name[c.feature] = c if first is None else Change(c.feature, c.condition, first.old, c.new, c.spread,
                                                                along_slope=True)
        changes = list(by_name.values())
        r = float(tree.predict(x2[None, :])[0])
    return Counterfactual(leaf, r, r - reward, changes, int(tree.apply(x2[None, :])[0]))


def explain_step(
    source: ExplainSource, traj_id: int, t: int, counterfactual: bool = True,
    max_changes: int = MAX_CHANGES, max_options: int = MAX_OPTIONS,
) -> StepExplanation:
    """Explain timestep `t` of trajectory `traj_id` and, if asked, its nearest better leaves (and, in a
    linear leaf, the nearest better point along its own slopes)."""
    if max_changes < 1:
        raise JetxError(f"max_changes must be at least 1, got {max_changes}")
    row = source.row_at(traj_id, t)
    tree = source.tree
    x = source.X[row]
    node = int(tree.apply_nodes(x[None, :])[0])
    leaf = int(tree.leaf_id[node])
    reward = float(tree.predict(x[None, :])[0])
    index = {n: i for i, n in enumerate(tree.feature_names)}
    path = [PathTest(c, float(x[index[c.feature]])) for c in tree.node_rule(node)]
    options: list[Counterfactual] | None = None
    counts = {"better": 0, "far": 0, "empty": 0}
    found: list[Counterfactual] = []
    notes = list(source.notes)
    if counterfactual:
        spreads = feature_spreads(source)
        min_gain = min_gain_of(tree)
        for other in tree.leaves():
            if tree.leaf_reward_range(other)[1] <= reward + (min_gain if tree.is_linear(other) else 0.0):
                continue
            counts["better"] += other != leaf
            cf = _option(tree, x, other, reward, min_gain, spreads, max_changes)
            if isinstance(cf, str):
                counts[cf] += other != leaf
            elif cf.landed_leaf != other:  # cannot happen for a consistent tree; never report an unchecked claim
                notes.append(f"leaf {other}: the computed change landed in leaf {cf.landed_leaf}; not shown")
            elif cf.reward > reward:
                found.append(cf)
        found.sort(key=lambda cf: (cf.distance, -cf.reward, cf.leaf))
        options = found[:max_options]
    oracle = None if source.oracle is None else float(source.oracle[row])
    return StepExplanation(
        traj=int(traj_id), t=int(t), leaf=leaf, reward=reward, oracle=oracle, path=path, options=options,
        n_better=counts["better"], n_reachable=sum(cf.leaf != leaf for cf in found), n_out_of_reach=counts["far"],
        n_empty=counts["empty"],
        max_changes=max_changes, header=source.header(), metres=metres_per_unit(tree.feature_names), notes=notes,
    )


def min_gain_of(tree: Any) -> float:
    """The least gain a move along slopes must bring to count as scoring more: `MIN_GAIN_SHARE` of the
    range of the tree's rewards (1e-9 for a tree rewarding everything alike)."""
    ranges = [tree.leaf_reward_range(leaf) for leaf in tree.leaves()]
    return max(MIN_GAIN_SHARE * (max(hi for _, hi in ranges) - min(lo for lo, _ in ranges)), 1e-9)


