"""`jetx verify`: exact answers about what a reward tree rewards over a box of feature space.

A reward tree partitions feature space into hyperrectangles (its leaves, `RewardTree.bounds`: low <= x <
high per feature), each with one reward formula. So questions such as "does it ever reward flying below the safe
altitude more than flying above it?" have exact answers, read from the boxes with no sampling: a region
given as conditions on features (`alt < 50`, `alt < 50 and dist >= 10`, `10 <= dist < 30`) is itself a
box, and

* the leaves that intersect the region are those whose box meets it (over the real numbers, minding
  which ends are open);
* the reward range inside the region is the range of those leaves' rewards over their part of it, and
  the range outside is that over the rest of feature space (a leaf not wholly inside the region also
  has a part outside);
* "every reward inside is below every reward outside" is max inside < min outside (and "above" the
  reverse), with the leaves that decide it named;
* the share of training timesteps in the region is counted on the training data (the trajectories the
  tree was fitted on) when per-step features are at hand; without them the leaf provenance bounds it:
  leaves wholly inside count fully, leaves partly inside may contribute anything up to their count.

A constant leaf gives one reward over its box. A linear leaf adds slope terms, each monotone in its
clipped feature, so over a box its extremes lie at the box's ends in each sloped feature after clipping
(or at a clip end inside the box when several terms share a feature); terms on different features vary
independently. `reward_extremes` computes them exactly, with a witness point of the box at each (an open
end of a box is approached, not attained: the report says so, and "below" / "above" take it into
account).

Conditions: `FEATURE OP NUMBER`, `NUMBER OP FEATURE` or `NUMBER OP FEATURE OP NUMBER`, with OP one of
`<`, `<=`, `>`, `>=`, `==`; several are combined with `and` (within one argument or across arguments).
An unknown feature, an unknown operator, a condition that does not parse and an empty region are
`JetxError`s naming the problem.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.explain.render import pct, text_table
from jetx.explain.source import ExplainSource
from jetx.explain.terms import SlopeTerm, formula_text, slope_terms
from jetx.trainer.reward.tree import RewardTree, format_threshold

OPERATORS = ("<", "<=", ">", ">=", "==")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf"
_OP = r"[<>=!~]+"
_NAME = r"[^\s<>=!~]+"


# --------------------------------------------------------------------------------------------------
# intervals and boxes
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Interval:
    """A set of reals between `lo` and `hi`; each end closed or open (infinite ends are open)."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_closed: bool = False
    hi_closed: bool = False

    @property
    def empty(self) -> bool:
        """Whether no real number lies in the interval."""
        if self.lo < self.hi:
            return False
        return not (self.lo == self.hi and self.lo_closed and self.hi_closed and math.isfinite(self.lo))

    def contains(self, x: Any) -> Any:
        """Membership of a value (or numpy array of values)."""
        above = (x >= self.lo) if self.lo_closed else (x > self.lo)
        below = (x <= self.hi) if self.hi_closed else (x < self.hi)
        return above & below

    def intersect(self, other: "Interval") -> "Interval":
        """The intersection of two intervals."""
        if self.lo > other.lo:
            lo, lo_c = self.lo, self.lo_closed
        elif other.lo > self.lo:
            lo, lo_c = other.lo, other.lo_closed
        else:
            lo, lo_c = self.lo, self.lo_closed and other.lo_closed
        if self.hi < other.hi:
            hi, hi_c = self.hi, self.hi_closed
        elif other.hi < self.hi:
            hi, hi_c = other.hi, other.hi_closed
        else:
            hi, hi_c = self.hi, self.hi_closed and other.hi_closed
        return Interval(lo, hi, lo_c and math.isfinite(lo), hi_c and math.isfinite(hi))

    def within(self, other: "Interval") -> bool:
        """Whether every point of this (non-empty) interval lies in `other`."""
        lo_ok = self.lo > other.lo or (self.lo == other.lo and (other.lo_closed or not self.lo_closed))
        hi_ok = self.hi < other.hi or (self.hi == other.hi and (other.hi_closed or not self.hi_closed))
        return lo_ok and hi_ok

    def complement(self) -> list["Interval"]:
        """The (at most two) intervals making up the reals outside this one."""
        out = []
        if self.lo > -math.inf:
            out.append(Interval(-math.inf, self.lo, False, not self.lo_closed))
        if self.hi < math.inf:
            out.append(Interval(self.hi, math.inf, not self.hi_closed, False))
        return [iv for iv in out if not iv.empty]

    def __str__(self) -> str:
        if self.lo == self.hi:
            return f"== {format_threshold(self.lo)}"
        parts = []
        if self.lo > -math.inf:
            parts.append(f"{'>=' if self.lo_closed else '>'} {format_threshold(self.lo)}")
        if self.hi < math.inf:
            parts.append(f"{'<=' if self.hi_closed else '<'} {format_threshold(self.hi)}")
        return " and ".join(parts) or "any"


Box = dict[str, Interval]  # feature name -> interval; features not named are unconstrained


def box_empty(box: Box) -> bool:
    """Whether a box holds no point."""
    return any(iv.empty for iv in box.values())


def box_intersect(a: Box, b: Box) -> Box:
    """The intersection of two boxes."""
    out = dict(a)
    for name, iv in b.items():
        out[name] = out[name].intersect(iv) if name in out else iv
    return out


def box_within(a: Box, b: Box) -> bool:
    """Whether every point of non-empty box `a` lies in box `b`."""
    return all(a.get(name, Interval()).within(iv) for name, iv in b.items())


def box_outside(a: Box, region: Box) -> list[Box]:
    """Boxes covering the points of `a` outside `region` (they may overlap; empty ones left out)."""
    out = []
    for name, iv in region.items():
        for piece in iv.complement():
            sub = box_intersect(a, {name: piece})
            if not box_empty(sub):
                out.append(sub)
    return out


def leaf_box(tree: RewardTree, leaf: int) -> Box:
    """The leaf's hyperrectangle: low <= x < high on every feature its path tests."""
    return {name: Interval(lo, hi, math.isfinite(lo), False) for name, (lo, hi) in tree.bounds(leaf).items()}


@dataclass(frozen=True)
class Extreme:
    """The lowest or highest reward of a leaf over a box: its value (an infimum or supremum), whether some
    point of the box attains it (not when it lies on an open end), and a point of the box at (or, for an
    open end, next to) it."""

    value: float
    attained: bool
    leaf: int
    point: dict[str, float]  # every feature of the tree -> a value; the point lies in the box and the leaf
    features: tuple[str, ...] = ()  # the features the leaf's rule tests or has slopes on (the rest: any value)

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "attained": self.attained, "leaf": self.leaf, "point": self.point,
                "features": list(self.features)}


def _point_in(iv: Interval) -> float:
    """Some real number in the non-empty interval `iv` (an end when it is closed)."""
    if iv.lo_closed:
        return iv.lo
    if iv.hi_closed:
        return iv.hi
    if math.isfinite(iv.lo) and math.isfinite(iv.hi):
        mid = iv.lo + (iv.hi - iv.lo) / 2.0
        return mid if iv.contains(mid) else float(np.nextafter(iv.lo, math.inf))
    if math.isfinite(iv.lo):
        return iv.lo + max(1.0, abs(iv.lo))
    if math.isfinite(iv.hi):
        return iv.hi - max(1.0, abs(iv.hi))
    return 0.0


def _inside(iv: Interval, x: float) -> float:
    """x (an end of `iv` or inside it) moved into `iv`: an open end becomes the next float inside."""
    if iv.contains(x):
        return x
    step = float(np.nextafter(x, math.inf if x <= iv.lo else -math.inf))
    return step if iv.contains(step) else _point_in(iv)


def _feature_extremes(terms: list[SlopeTerm], iv: Interval) -> tuple[tuple[float, bool, float], ...]:
    """((inf, attained, where), (sup, attained, where)) of the sum of `terms` (all on one feature) over `iv`.

    The sum is piecewise linear with kinks at the clip ends only, so its infimum and supremum are at the
    finite ends of `iv` or at clip ends inside it; an extreme at an open end is attained exactly when the
    sum is flat next to it, which a point between it and the next candidate shows.
    """
    ends = [e for e in (iv.lo, iv.hi) if math.isfinite(e)]
    kinks = [k for t in terms for k in (t.low, t.high) if iv.lo <= k <= iv.hi]
    closure = sorted(set(ends + kinks))
    inner = [x for x in closure if iv.contains(x)]
    inner += [a + (b - a) / 2.0 for a, b in zip(closure[:-1], closure[1:])]
    if iv.lo == -math.inf:
        inner.append(closure[0] - 1.0 - abs(closure[0]))
    if iv.hi == math.inf:
        inner.append(closure[-1] + 1.0 + abs(closure[-1]))
    f = lambda x: float(sum(t.value(x) for t in terms))
    at = [(f(x), x) for x in closure]
    reached = [(f(x), x) for x in inner if iv.contains(x)]
    tol = lambda v: 1e-12 * max(1.0, abs(v))
    lo, lo_x = min(at)
    hi, hi_x = max(at)
    lo_hit = [x for r, x in reached if r <= lo + tol(lo)]
    hi_hit = [x for r, x in reached if r >= hi - tol(hi)]
    return ((lo, bool(lo_hit), lo_hit[0] if lo_hit else _inside(iv, lo_x)),
            (hi, bool(hi_hit), hi_hit[0] if hi_hit else _inside(iv, hi_x)))


def reward_extremes(tree: RewardTree, leaf: int, box: Box) -> tuple[Extreme, Extreme]:
    """The lowest and highest reward of `leaf` over `box` (a non-empty part of the leaf's box), exactly.

    A constant leaf gives its reward everywhere. A linear leaf's reward is its `value` plus a sum of slope
    terms; terms on different features vary independently over a box, so the extremes are the sums of
    each feature's extremes (`_feature_extremes`).
    """
    base = float(tree.value[tree.leaf_node(leaf)])
    by_feature: dict[str, list[SlopeTerm]] = {}
    for term in slope_terms(tree, leaf, {}):
        by_feature.setdefault(term.feature, []).append(term)
    lo = hi = base
    lo_att = hi_att = True
    lo_pt = {name: _point_in(box.get(name, Interval())) for name in tree.feature_names}
    hi_pt = dict(lo_pt)
    for name, terms in by_feature.items():
        (a, a_att, a_x), (b, b_att, b_x) = _feature_extremes(terms, box.get(name, Interval()))
        lo, lo_att, lo_pt[name] = lo + a, lo_att and a_att, a_x
        hi, hi_att, hi_pt[name] = hi + b, hi_att and b_att, b_x
    features = tuple(dict.fromkeys([*tree.bounds(leaf), *by_feature]))
    return Extreme(lo, lo_att, leaf, lo_pt, features), Extreme(hi, hi_att, leaf, hi_pt, features)


def reward_range(tree: RewardTree, leaf: int, box: Box) -> tuple[float, float]:
    """(lowest, highest) reward of `leaf` over the part `box` of its box (a non-empty sub-box): the
    infimum and supremum, equal for a constant leaf."""
    lo, hi = reward_extremes(tree, leaf, box)
    return lo.value, hi.value


def _lowest(extremes: Sequence[Extreme]) -> Extreme:
    """The lowest of several minima; attained when one of those at that value is."""
    value = min(e.value for e in extremes)
    ties = [e for e in extremes if e.value == value]
    return next((e for e in ties if e.attained), min(ties, key=lambda e: e.leaf))


def _highest(extremes: Sequence[Extreme]) -> Extreme:
    """The highest of several maxima; attained when one of those at that value is."""
    value = max(e.value for e in extremes)
    ties = [e for e in extremes if e.value == value]
    return next((e for e in ties if e.attained), min(ties, key=lambda e: e.leaf))


def strictly_below(high: Extreme, low: Extreme) -> bool:
    """Whether every reward up to `high` is below every reward from `low` (sup < inf, or equal and
    not both attained)."""
    return high.value < low.value or (high.value == low.value and not (high.attained and low.attained))


# --------------------------------------------------------------------------------------------------
# conditions
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Region:
    """A box given by conditions: `conditions` as written, `box` per feature."""

    conditions: tuple[str, ...]
    box: Box

    def contains(self, X: np.ndarray, feature_names: Sequence[str]) -> np.ndarray:
        """Which rows of X [n, F] (columns in `feature_names` order) lie in the region."""
        inside = np.ones(X.shape[0], dtype=bool)
        for name, iv in self.box.items():
            inside &= iv.contains(X[:, list(feature_names).index(name)])
        return inside

    def __str__(self) -> str:
        return " and ".join(self.conditions)


def _bound(op: str, value: float) -> Interval:
    """The interval of x with `x op value`."""
    if op == "<":
        return Interval(hi=value)
    if op == "<=":
        return Interval(hi=value, hi_closed=math.isfinite(value))
    if op == ">":
        return Interval(lo=value)
    if op == ">=":
        return Interval(lo=value, lo_closed=math.isfinite(value))
    return Interval(value, value, True, True)


_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "=="}


def _check_op(op: str, text: str) -> str:
    if op not in OPERATORS:
        raise JetxError(f"unknown operator {op!r} in {text!r}; operators are: {', '.join(OPERATORS)}")
    return op


def _check_feature(name: str, text: str, names: Sequence[str]) -> str:
    if name not in names:
        shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
        raise JetxError(f"unknown feature {name!r} in {text!r}; the tree's features are: {shown}")
    return name


def parse_region(conditions: Sequence[str], feature_names: Sequence[str]) -> Region:
    """Parse conditions (each may hold several joined by 'and') into a non-empty region.

    Raises:
        JetxError: no condition, a condition that does not parse, an unknown feature or operator, or
            conditions that no point satisfies together.
    """
    names = list(feature_names)
    parts: list[str] = []
    for cond in conditions:
        parts += [p.strip() for p in re.split(r"\s+and\s+|\s*&&\s*", str(cond).strip()) if p.strip()]
    if not parts:
        raise JetxError("no condition given: write e.g. \"alt < 50\" or \"alt < 50 and dist >= 10\"")
    box: Box = {}
    num, op_, name = _NUMBER, _OP, _NAME
    for text in parts:
        found: list[tuple[str, Interval]] = []
        if m := re.fullmatch(rf"({num})\s*({op_})\s*({name})\s*({op_})\s*({num})", text):
            lo, op1, feat, op2, hi = m.groups()
            feat = _check_feature(feat, text, names)
            found.append((feat, _bound(_FLIP[_check_op(op1, text)], float(lo))))
            found.append((feat, _bound(_check_op(op2, text), float(hi))))
        elif m := re.fullmatch(rf"({name})\s*({op_})\s*({num})", text):
            feat, op, value = m.groups()
            if feat.lower() == "inf":
                raise JetxError(f"cannot read condition {text!r}: write FEATURE OP NUMBER, e.g. 'alt < 50'")
            found.append((_check_feature(feat, text, names), _bound(_check_op(op, text), float(value))))
        elif m := re.fullmatch(rf"({num})\s*({op_})\s*({name})", text):
            value, op, feat = m.groups()
            found.append((_check_feature(feat, text, names), _bound(_FLIP[_check_op(op, text)], float(value))))
        elif m := re.fullmatch(rf"({name})\s*(\S+?)\s*({num})", text):
            _check_feature(m.group(1), text, names)
            _check_op(m.group(2), text)  # raises: a valid operator would have matched above
        else:
            raise JetxError(f"cannot read condition {text!r}: write FEATURE OP NUMBER with OP one of "
                            f"{', '.join(OPERATORS)}, e.g. 'alt < 50'")
        for feat, iv in found:
            if math.isnan(iv.lo) or math.isnan(iv.hi):
                raise JetxError(f"condition {text!r} compares with NaN")
            box[feat] = box[feat].intersect(iv) if feat in box else iv
    for feat, iv in box.items():
        if iv.empty:
            raise JetxError(f"the region is empty: no value of {feat} satisfies {' and '.join(parts)}")
    return Region(tuple(parts), box)


# --------------------------------------------------------------------------------------------------
# the check
# --------------------------------------------------------------------------------------------------


@dataclass
class LeafInRegion:
    """One leaf that meets the region."""

    leaf: int
    reward: float  # the leaf's `value` (for a linear leaf its mean training reward)
    reward_min: float  # exact infimum over the leaf's part inside the region
    reward_max: float  # exact supremum there
    inside: bool  # the whole leaf lies in the region
    rule: str
    train_steps: int  # training timesteps of the leaf (provenance)
    train_steps_in_region: int | None  # of those, in the region (None without per-step data)
    formula: str = ""  # a linear leaf's reward with its clip ranges ("" for a constant leaf)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class Verification:
    """What `jetx verify` reports about one region of one tree.

    `low_in`, `high_in` are the exact lowest and highest reward inside the region, `low_out`, `high_out`
    outside it (None when nothing lies outside), each with its leaf and a witness point.
    """

    region: Region
    header: str
    n_leaves: int
    leaves: list[LeafInRegion]
    low_in: Extreme
    high_in: Extreme
    low_out: Extreme | None
    high_out: Extreme | None
    outside_leaves: list[int]  # leaves with a part outside the region
    n_train_steps: int
    train_steps_in_region: tuple[int, int]  # exact: equal ends; from provenance only: (at least, at most)
    exact_share: bool
    notes: list[str] = field(default_factory=list)

    @property
    def inside_range(self) -> tuple[float, float]:
        """(lowest, highest) reward inside the region (infimum and supremum)."""
        return self.low_in.value, self.high_in.value

    @property
    def outside_range(self) -> tuple[float, float] | None:
        """(lowest, highest) reward outside the region; None when the region is all of feature space."""
        return None if self.low_out is None or self.high_out is None else (self.low_out.value, self.high_out.value)

    @property
    def below(self) -> bool | None:
        """Every reward inside < every reward outside (None: nothing outside)."""
        return None if self.low_out is None else strictly_below(self.high_in, self.low_out)

    @property
    def above(self) -> bool | None:
        """Every reward inside > every reward outside (None: nothing outside)."""
        return None if self.high_out is None else strictly_below(self.high_out, self.low_in)

    @property
    def witness_below(self) -> tuple[int, int] | None:
        """(leaf with the highest reward inside, leaf with the lowest outside)."""
        return None if self.low_out is None else (self.high_in.leaf, self.low_out.leaf)

    @property
    def witness_above(self) -> tuple[int, int] | None:
        """(leaf with the lowest reward inside, leaf with the highest outside)."""
        return None if self.high_out is None else (self.low_in.leaf, self.high_out.leaf)

    @property
    def share(self) -> tuple[float, float]:
        """Share of training timesteps in the region (lower and upper bound; equal when exact)."""
        n = max(self.n_train_steps, 1)
        return self.train_steps_in_region[0] / n, self.train_steps_in_region[1] / n

    def to_dict(self) -> dict[str, Any]:
        pair = lambda a, b: None if a is None or b is None else {"inside": a.to_dict(), "outside": b.to_dict()}
        return {
            "region": list(self.region.conditions),
            "box": {k: {"lo": v.lo, "hi": v.hi, "lo_closed": v.lo_closed, "hi_closed": v.hi_closed}
                    for k, v in self.region.box.items()},
            "source": self.header,
            "n_leaves": self.n_leaves,
            "leaves": [leaf.to_dict() for leaf in self.leaves],
            "inside_range": list(self.inside_range),
            "outside_range": None if self.outside_range is None else list(self.outside_range),
            "range_attained": {"inside": [self.low_in.attained, self.high_in.attained],
                               "outside": None if self.low_out is None or self.high_out is None
                               else [self.low_out.attained, self.high_out.attained]},
            "outside_leaves": self.outside_leaves,
            "inside_below_outside": self.below,
            "inside_above_outside": self.above,
            "witness_below": None if self.witness_below is None else list(self.witness_below),
            "witness_above": None if self.witness_above is None else list(self.witness_above),
            "witness_points": {"below": pair(self.high_in, self.low_out), "above": pair(self.low_in, self.high_out)},
            "n_train_steps": self.n_train_steps,
            "train_steps_in_region": list(self.train_steps_in_region),
            "share": list(self.share),
            "exact_share": self.exact_share,
            "notes": self.notes,
        }

    def to_text(self) -> str:
        r = self.region
        lines = [f"region: {r}   [{self.header}]"]
        n_in = sum(leaf.inside for leaf in self.leaves)
        lines.append(f"{len(self.leaves)} of {self.n_leaves} leaves meet the region, {n_in} of them wholly:")
        rows = []
        for leaf in self.leaves:
            steps = ("-" if leaf.train_steps_in_region is None
                     else f"{leaf.train_steps_in_region} of {leaf.train_steps}")
            reward = (f"{leaf.reward_min:+.4g}" if leaf.reward_min == leaf.reward_max
                      else f"{leaf.reward_min:+.4g} .. {leaf.reward_max:+.4g}")
            rows.append([str(leaf.leaf), reward, "wholly" if leaf.inside else "partly", steps])
        table = text_table(["leaf", "reward in region", "inside", "training steps in region"], rows)
        rules = ["rule"] + [leaf.rule + (f": reward = {leaf.formula}" if leaf.formula else "") for leaf in self.leaves]
        lines += [f"{line}  {rule}" for line, rule in zip(table, rules)]
        lo, hi = self.inside_range
        lines.append(f"reward inside the region: {lo:+.4g} .. {hi:+.4g}")
        if self.outside_range is None:
            lines.append("the region is all of feature space: nothing lies outside it")
        else:
            olo, ohi = self.outside_range
            lines.append(f"reward outside the region: {olo:+.4g} .. {ohi:+.4g} "
                         f"({len(self.outside_leaves)} leaves have a part outside)")
            lines.append(self._relation("below", self.below, self.high_in, self.low_out))
            lines.append(self._relation("above", self.above, self.low_in, self.high_out))
        a, b = self.train_steps_in_region
        if self.exact_share:
            lines.append(f"training timesteps in the region: {a} of {self.n_train_steps} ({pct(self.share[0])})")
        else:
            lines.append(f"training timesteps in the region: between {a} and {b} of {self.n_train_steps} "
                         f"({pct(self.share[0])} to {pct(self.share[1])}; from the leaf provenance, without "
                         "per-step features)")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def _where(self, e: Extreme) -> str:
        shown = list(dict.fromkeys([*self.region.box, *e.features]))
        at = ", ".join(f"{n} = {format_threshold(e.point[n], 6)}" for n in shown)
        return f"leaf {e.leaf}" + (f" at {at}" if at else "") + ("" if e.attained else ", approached at an open end")

    def _relation(self, word: str, holds: bool | None, inside: Extreme, outside: Extreme | None) -> str:
        text = f"every reward inside is {word} every reward outside: {'yes' if holds else 'no'}"
        if outside is None:
            return text
        which, other = ("highest", "lowest") if word == "below" else ("lowest", "highest")
        return text + (f" ({which} inside {inside.value:+.4g}, {self._where(inside)}; "
                       f"{other} outside {outside.value:+.4g}, {self._where(outside)})")

    def to_markdown(self) -> str:
        return "```text\n" + self.to_text() + "\n```"


def _timestep_counts(tree: RewardTree, region: Region, X: np.ndarray | None, traj: np.ndarray | None,
                     train_ids: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(in region, leaf number) of every training timestep; (None, None) without per-step features."""
    if X is None or X.shape[0] == 0:
        return None, None
    rows = np.ones(X.shape[0], dtype=bool) if train_ids is None else np.isin(traj, train_ids)
    Xt = X[rows]
    return region.contains(Xt, tree.feature_names), (tree.apply(Xt) if Xt.shape[0] else np.zeros(0, np.int64))


def verify_tree(tree: RewardTree, region: Region, X: np.ndarray | None = None, traj: np.ndarray | None = None,
                train_ids: np.ndarray | None = None, header: str = "reward tree") -> Verification:
    """Check `region` against `tree` exactly from its leaves' boxes and reward formulas.

    Args:
        tree: the reward tree (constant or linear leaves).
        region: from `parse_region` with the tree's feature names.
        X, traj: per-step features (tree.feature_names order) and trajectory ids, for exact timestep
            counts; None to bound them from the leaf provenance.
        train_ids: trajectories the tree was fitted on (default: all in traj).
        header: what is checked, for the report.
    """
    in_rows, train_leaf = _timestep_counts(tree, region, X, traj, train_ids)
    leaves: list[LeafInRegion] = []
    ext_in: list[Extreme] = []
    ext_out: list[Extreme] = []
    for leaf in tree.leaves():
        box = leaf_box(tree, leaf)
        if box_empty(box):
            continue
        for sub in box_outside(box, region.box):
            ext_out += reward_extremes(tree, leaf, sub)
        part = box_intersect(box, region.box)
        if box_empty(part):
            continue
        lo, hi = reward_extremes(tree, leaf, part)
        ext_in += [lo, hi]
        prov = tree.provenance.get(leaf)
        steps_in, n_leaf = None, (prov.total_steps if prov is not None else 0)
        if in_rows is not None:
            mine = train_leaf == leaf
            steps_in, n_leaf = int(np.sum(in_rows & mine)), int(np.sum(mine))
        rule = " and ".join(str(c) for c in tree.simplified_rule(leaf)) or "(every point: a one-leaf tree)"
        leaves.append(LeafInRegion(leaf, tree.leaf_reward(leaf), lo.value, hi.value, box_within(box, region.box),
                                   rule, n_leaf, steps_in, formula_text(tree, leaf) if tree.is_linear(leaf) else ""))
    notes: list[str] = []
    if in_rows is not None:
        n_train = int(in_rows.shape[0])
        count = int(np.sum(in_rows))
        steps, exact = (count, count), True
    else:
        n_train = sum(p.total_steps for p in tree.provenance.values())
        sure = sum(x.train_steps for x in leaves if x.inside)
        maybe = sum(x.train_steps for x in leaves)
        steps, exact = (sure, maybe), sure == maybe
        if not tree.provenance:
            notes.append("the tree has no leaf provenance and no per-step features were given: no timestep counts")
    out_leaves = sorted({e.leaf for e in ext_out})
    return Verification(region, header, tree.n_leaves, leaves, _lowest(ext_in), _highest(ext_in),
                        _lowest(ext_out) if ext_out else None, _highest(ext_out) if ext_out else None,
                        out_leaves, n_train, steps, exact, notes)


def verify(source: ExplainSource, conditions: Sequence[str]) -> Verification:
    """`verify_tree` on an explanation source (a run's update or a `jetx fit` tree with its files)."""
    tree = source.tree
    region = parse_region(conditions, tree.feature_names)
    X = source.X if source.has_data else None
    return verify_tree(tree, region, X, source.traj if X is not None else None,
                       source.train_ids if X is not None else None, header=source.header())
