"""`jetx verify`: exact answers about what a reward tree rewards over a box of feature space.

A reward tree partitions feature space into hyperrectangles (its leaves, `RewardTree.bounds`: low <= x <
high per feature), each with one reward. So questions such as "does it ever reward flying below the safe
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

Leaf rewards are constant over a leaf's box. The range of a leaf's reward over a box is computed in one
place, `reward_range`; a leaf whose reward were linear in one feature over its box would take its range
at the box's two ends in that feature there.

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


def reward_range(tree: RewardTree, leaf: int, box: Box) -> tuple[float, float]:
    """(lowest, highest) reward of `leaf` over the part `box` of its box (a non-empty sub-box).

    Leaf rewards are constant over their box, so both are the leaf's reward.
    """
    value = tree.leaf_reward(leaf)
    return value, value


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
    reward: float
    reward_min: float  # over the leaf's part inside the region
    reward_max: float
    inside: bool  # the whole leaf lies in the region
    rule: str
    train_steps: int  # training timesteps of the leaf (provenance)
    train_steps_in_region: int | None  # of those, in the region (None without per-step data)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class Verification:
    """What `jetx verify` reports about one region of one tree."""

    region: Region
    header: str
    n_leaves: int
    leaves: list[LeafInRegion]
    inside_range: tuple[float, float]
    outside_range: tuple[float, float] | None  # None when the region is all of feature space
    outside_leaves: list[int]  # leaves with a part outside the region
    below: bool | None  # every reward inside < every reward outside (None: nothing outside)
    above: bool | None  # every reward inside > every reward outside
    witness_below: tuple[int, int] | None  # (leaf with the highest reward inside, lowest outside)
    witness_above: tuple[int, int] | None  # (lowest inside, highest outside)
    n_train_steps: int
    train_steps_in_region: tuple[int, int]  # exact: equal ends; from provenance only: (at least, at most)
    exact_share: bool
    notes: list[str] = field(default_factory=list)

    @property
    def share(self) -> tuple[float, float]:
        """Share of training timesteps in the region (lower and upper bound; equal when exact)."""
        n = max(self.n_train_steps, 1)
        return self.train_steps_in_region[0] / n, self.train_steps_in_region[1] / n

    def to_dict(self) -> dict[str, Any]:
        return {
            "region": list(self.region.conditions),
            "box": {k: {"lo": v.lo, "hi": v.hi, "lo_closed": v.lo_closed, "hi_closed": v.hi_closed}
                    for k, v in self.region.box.items()},
            "source": self.header,
            "n_leaves": self.n_leaves,
            "leaves": [leaf.to_dict() for leaf in self.leaves],
            "inside_range": list(self.inside_range),
            "outside_range": None if self.outside_range is None else list(self.outside_range),
            "outside_leaves": self.outside_leaves,
            "inside_below_outside": self.below,
            "inside_above_outside": self.above,
            "witness_below": None if self.witness_below is None else list(self.witness_below),
            "witness_above": None if self.witness_above is None else list(self.witness_above),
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
            rows.append([str(leaf.leaf), f"{leaf.reward:+.4g}", "wholly" if leaf.inside else "partly", steps])
        table = text_table(["leaf", "reward", "inside", "training steps in region"], rows)
        rules = ["rule"] + [leaf.rule for leaf in self.leaves]
        lines += [f"{line}  {rule}" for line, rule in zip(table, rules)]
        lo, hi = self.inside_range
        lines.append(f"reward inside the region: {lo:+.4g} .. {hi:+.4g}")
        if self.outside_range is None:
            lines.append("the region is all of feature space: nothing lies outside it")
        else:
            olo, ohi = self.outside_range
            lines.append(f"reward outside the region: {olo:+.4g} .. {ohi:+.4g} "
                         f"({len(self.outside_leaves)} leaves have a part outside)")
            lines.append(self._relation("below", self.below, self.witness_below, hi, olo))
            lines.append(self._relation("above", self.above, self.witness_above, lo, ohi))
        a, b = self.train_steps_in_region
        if self.exact_share:
            lines.append(f"training timesteps in the region: {a} of {self.n_train_steps} ({pct(self.share[0])})")
        else:
            lines.append(f"training timesteps in the region: between {a} and {b} of {self.n_train_steps} "
                         f"({pct(self.share[0])} to {pct(self.share[1])}; from the leaf provenance, without "
                         "per-step features)")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    @staticmethod
    def _relation(word: str, holds: bool | None, witness: tuple[int, int] | None, inside: float,
                  outside: float) -> str:
        text = f"every reward inside is {word} every reward outside: {'yes' if holds else 'no'}"
        if witness is None:
            return text
        a, b = witness
        which = "highest" if word == "below" else "lowest"
        other = "lowest" if word == "below" else "highest"
        if not holds and a == b:
            return text + f" (leaf {a} lies partly inside and partly outside)"
        return text + (f" ({which} inside {inside:+.4g}, leaf {a}; {other} outside {outside:+.4g}, leaf {b})")

    def to_markdown(self) -> str:
        return "```text\n" + self.to_text() + "\n```"


def verify_tree(tree: RewardTree, region: Region, X: np.ndarray | None = None, traj: np.ndarray | None = None,
                train_ids: np.ndarray | None = None, header: str = "reward tree") -> Verification:
    """Check `region` against `tree` exactly from its leaves' boxes.

    Args:
        tree: the reward tree.
        region: from `parse_region` with the tree's feature names.
        X, traj: per-step features (tree.feature_names order) and trajectory ids, for exact timestep
            counts; None to bound them from the leaf provenance.
        train_ids: trajectories the tree was fitted on (default: all in traj).
        header: what is checked, for the report.
    """
    in_rows = None
    train_leaf = None
    if X is not None and X.shape[0] > 0:
        rows = np.ones(X.shape[0], dtype=bool) if train_ids is None else np.isin(traj, train_ids)
        Xt = X[rows]
        in_rows = region.contains(Xt, tree.feature_names)
        train_leaf = tree.apply(Xt) if Xt.shape[0] else np.zeros(0, dtype=np.int64)
    leaves: list[LeafInRegion] = []
    outside: list[tuple[int, float, float]] = []
    for leaf in tree.leaves():
        box = leaf_box(tree, leaf)
        if box_empty(box):
            continue
        prov = tree.provenance.get(leaf)
        n_prov = prov.total_steps if prov is not None else 0
        part = box_intersect(box, region.box)
        for sub in box_outside(box, region.box):
            lo, hi = reward_range(tree, leaf, sub)
            outside.append((leaf, lo, hi))
        if box_empty(part):
            continue
        lo, hi = reward_range(tree, leaf, part)
        steps_in = None
        n_leaf = n_prov
        if in_rows is not None:
            mine = train_leaf == leaf
            steps_in, n_leaf = int(np.sum(in_rows & mine)), int(np.sum(mine))
        rule = " and ".join(str(c) for c in tree.simplified_rule(leaf)) or "(every point: a one-leaf tree)"
        leaves.append(LeafInRegion(leaf, tree.leaf_reward(leaf), lo, hi, box_within(box, region.box), rule,
                                   n_leaf, steps_in))
    inside_range = (min(x.reward_min for x in leaves), max(x.reward_max for x in leaves))
    out_leaves = sorted({leaf for leaf, _, _ in outside})
    if outside:
        outside_range: tuple[float, float] | None = (min(lo for _, lo, _ in outside), max(hi for _, _, hi in outside))
        hi_in = max(leaves, key=lambda x: (x.reward_max, -x.leaf))
        lo_in = min(leaves, key=lambda x: (x.reward_min, x.leaf))
        lo_out = min(outside, key=lambda o: (o[1], o[0]))
        hi_out = max(outside, key=lambda o: (o[2], -o[0]))
        below: bool | None = inside_range[1] < outside_range[0]
        above: bool | None = inside_range[0] > outside_range[1]
        w_below: tuple[int, int] | None = (hi_in.leaf, lo_out[0])
        w_above: tuple[int, int] | None = (lo_in.leaf, hi_out[0])
    else:
        outside_range, below, above, w_below, w_above = None, None, None, None, None
    notes: list[str] = []
    if in_rows is not None:
        n_train = int(in_rows.shape[0])
        count = int(np.sum(in_rows))
        steps = (count, count)
        exact = True
    else:
        n_train = sum(p.total_steps for p in tree.provenance.values())
        sure = sum(x.train_steps for x in leaves if x.inside)
        maybe = sum(x.train_steps for x in leaves)
        steps = (sure, maybe)
        exact = sure == maybe
        if not tree.provenance:
            notes.append("the tree has no leaf provenance and no per-step features were given: no timestep counts")
    return Verification(region, header, tree.n_leaves, leaves, inside_range, outside_range, out_leaves, below,
                        above, w_below, w_above, n_train, steps, exact, notes)


def verify(source: ExplainSource, conditions: Sequence[str]) -> Verification:
    """`verify_tree` on an explanation source (a run's update or a `jetx fit` tree with its files)."""
    tree = source.tree
    region = parse_region(conditions, tree.feature_names)
    X = source.X if source.has_data else None
    return verify_tree(tree, region, X, source.traj if X is not None else None,
                       source.train_ids if X is not None else None, header=source.header())


def verify_command(target: Any, conditions: Sequence[str], update: int | None = None, trajectories: Any = None,
                   preferences: Any = None, fmt: str = "text") -> str:
    """`jetx verify TARGET CONDITION...`: the report as text, JSON or Markdown."""
    from jetx.explain.command import render
    from jetx.explain.source import load_source

    source = load_source(target, update=update, trajectories=trajectories, preferences=preferences)
    return render(verify(source, conditions), fmt)
