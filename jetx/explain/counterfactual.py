"""Counterfactuals for one timestep: the smallest feature change that would have earned more reward.

Beyond the paper. A leaf is a hyperrectangle (`RewardTree.bounds`), so the closest point of another leaf
to a feature vector x is found feature by feature: every bound x violates is moved to just inside it
(``x_f >= lo`` -> x_f = lo; ``x_f < hi`` -> x_f = hi - eps, eps a millionth of the feature's spread), and
all other features stay as they are. A leaf is offered when its reward is higher than the step's and at
most `max_changes` features must change; options are ranked by the size of the change, measured as the
sum over changed features of |change| / spread, the spread being the feature's standard deviation over
the source's timesteps (1 for a constant feature). Every option is checked by applying the tree to the
changed vector; only options that land in the named leaf are reported.

These are changes in feature space: they ignore how features are coupled through the flight (raising
``alt`` alone may not be physically reachable without changing ``pitch_error``), so they say what the
tree rewards, not how to fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.explain.render import signed
from jetx.explain.source import ExplainSource
from jetx.trainer.reward.tree import Condition, format_threshold

MAX_CHANGES = 2
MAX_OPTIONS = 3
_EPS_SPREAD = 1e-6  # how far inside a '<' bound a changed value goes, in units of the feature's spread


@dataclass
class Change:
    """One feature moved to satisfy one bound of the target leaf."""

    feature: str
    condition: Condition  # the bound it now satisfies
    old: float
    new: float
    spread: float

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
            "spread": self.spread, "distance": self.distance,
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
        """'with alt >= 50 at t = 17 this step would score +3.10 instead of -9.40 (leaf 12): alt 45.2 -> 50'."""
        conds = " and ".join(str(c.condition) for c in cf.changes)
        moves = ", ".join(self._move(c) for c in cf.changes)
        return (
            f"with {conds} at t = {self.t} this step would score {signed(cf.reward)} instead of "
            f"{signed(self.reward)} (leaf {cf.leaf}): {moves}; distance {cf.distance:.2f}"
        )

    def _move(self, c: Change) -> str:
        text = f"{c.feature} {format_threshold(c.old)} -> {format_threshold(c.new)}"
        if c.feature in self.metres:
            m = self.metres[c.feature]
            text += f" ({c.old * m:.0f} m -> {c.new * m:.0f} m)"
        return text

    def _title(self) -> str:
        text = f"trajectory {self.traj}, t = {self.t}: leaf {self.leaf}, reward {signed(self.reward)}"
        if self.oracle is not None:
            text += f" (oracle {signed(self.oracle)})"
        return text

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
        if self.n_reachable > len(self.options):
            lines.append(f"{self.n_reachable - len(self.options)} more reachable leaf/leaves score higher, further away")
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
            eps = _EPS_SPREAD * float(spreads[j])
            if math.isfinite(lo):
                eps = min(eps, (hi - lo) / 2.0)
            new = hi - eps
            if new >= hi:  # eps below float resolution at this magnitude
                new = float(np.nextafter(hi, -np.inf))
            changes.append(Change(name, Condition(name, "<", hi), v, new, float(spreads[j])))
    return changes


def explain_step(
    source: ExplainSource, traj_id: int, t: int, counterfactual: bool = True,
    max_changes: int = MAX_CHANGES, max_options: int = MAX_OPTIONS,
) -> StepExplanation:
    """Explain timestep `t` of trajectory `traj_id` and, if asked, its nearest better leaves."""
    if max_changes < 1:
        raise JetxError(f"max_changes must be at least 1, got {max_changes}")
    row = source.row_at(traj_id, t)
    tree = source.tree
    x = source.X[row]
    node = int(tree.apply_nodes(x[None, :])[0])
    leaf = int(tree.leaf_id[node])
    linear = tree.has_linear_leaves  # rewards then depend on x within a leaf
    reward = float(tree.predict(x[None, :])[0]) if linear else float(tree.value[node])
    path_conds = tree.node_rule(node)
    index = {n: i for i, n in enumerate(tree.feature_names)}
    path = [PathTest(c, float(x[index[c.feature]])) for c in path_conds]
    options: list[Counterfactual] | None = None
    n_better = n_far = n_reach = n_empty = 0
    notes = list(source.notes)
    if counterfactual:
        spreads = feature_spreads(source)
        found: list[Counterfactual] = []
        for other in tree.leaves():
            r = tree.leaf_reward_range(other)[1] if linear else tree.leaf_reward(other)
            if other == leaf or r <= reward:
                continue
            n_better += 1
            changes = reach_leaf(tree, x, other, spreads)
            if changes is None:
                n_empty += 1
                continue
            if len(changes) > max_changes:
                n_far += 1
                continue
            x2 = x.copy()
            for c in changes:
                x2[index[c.feature]] = c.new
            landed = int(tree.apply(x2[None, :])[0])
            if landed != other:  # cannot happen for a consistent tree; never report an unchecked claim
                notes.append(f"leaf {other}: the computed change landed in leaf {landed}; not shown")
                continue
            if linear:  # the reward at the changed point, which must itself be better
                r = float(tree.predict(x2[None, :])[0])
                if r <= reward:
                    continue
            found.append(Counterfactual(other, r, r - reward, changes, landed))
        found.sort(key=lambda cf: (cf.distance, -cf.reward, cf.leaf))
        options = found[:max_options]
        n_reach = len(found)
    oracle = None if source.oracle is None else float(source.oracle[row])
    return StepExplanation(
        traj=int(traj_id), t=int(t), leaf=leaf, reward=reward, oracle=oracle, path=path, options=options,
        n_better=n_better, n_reachable=n_reach, n_out_of_reach=n_far, n_empty=n_empty, max_changes=max_changes, header=source.header(),
        metres=_length_features(tree.feature_names), notes=notes,
    )


def _length_features(names: list[str]) -> dict[str, float]:
    """Metres per unit of each length feature, when the tree uses jetx's own feature set."""
    from jetx.trainer.flight.features import FEATURE_NAMES, FEATURE_UNITS
    from jetx.trainer.flight.units import LENGTH_UNIT_M

    if list(names) != list(FEATURE_NAMES):
        return {}
    return {n: LENGTH_UNIT_M for n in names if FEATURE_UNITS.get(n) == "u"}
