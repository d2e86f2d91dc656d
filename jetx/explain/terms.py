"""A leaf's reward term by term, for every reader of a tree: constant leaves and linear leaves alike.

A linear leaf (jetx's recipe, `jetx.trainer.reward.tree.LinearLeaves`) gives
``reward = value + sum_j slope_j * (clip(x[f_j], low_j, high_j) - centre_j)``. Each term is monotone in
its clipped feature, flat outside [low_j, high_j]: so over an interval of the feature its extremes lie at
the interval's ends after clipping, and a counterfactual can only gain along a slope up to the clip end.
This module lists the terms with the feature's unit (jetx's feature set, `docs/features.md`: lengths in
the oracle length unit u = `LENGTH_UNIT_M` metres) and writes them for people; `verify`, `leaf`, `story`,
`compare`, `summary`, `counterfactual` and the viewers all read leaves through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from jetx.trainer.flight.features import feature_units
from jetx.trainer.reward.tree import RewardTree, format_threshold


@dataclass(frozen=True)
class SlopeTerm:
    """One slope of a linear leaf: ``slope * (clip(x[index], low, high) - centre)``.

    `slope` is in reward per unit of the feature (`unit`, '' when the feature set is not jetx's).
    """

    feature: str
    index: int  # column of the feature in the tree's inputs
    slope: float
    centre: float
    low: float
    high: float
    unit: str = ""

    def value(self, x: Any) -> Any:
        """The term's reward at feature value(s) x."""
        return self.slope * (np.clip(x, self.low, self.high) - self.centre)

    @property
    def span(self) -> float:
        """How much the term can change the reward across its clip range (>= 0)."""
        return abs(self.slope) * (self.high - self.low)

    def clip_text(self) -> str:
        """'dist 20..80 u' : the range the feature is clipped to, in its unit."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.feature} {format_threshold(self.low)}..{format_threshold(self.high)}{unit}"

    def slope_text(self, digits: int = 3) -> str:
        """'-0.03 per u of dist' : the slope with its unit."""
        per = f"per {self.unit} of " if self.unit else "per unit of "
        return f"{self.slope:+.{digits}g} {per}{self.feature}"

    def to_dict(self) -> dict[str, Any]:
        return {"feature": self.feature, "slope": self.slope, "centre": self.centre, "low": self.low,
                "high": self.high, "unit": self.unit, "span": self.span, "text": self.slope_text(),
                "clip": self.clip_text()}


def metres_per_unit(names: Sequence[str]) -> dict[str, float]:
    """Metres per unit of each length feature ('u'), when `names` is jetx's own feature set."""
    from jetx.trainer.flight.units import LENGTH_UNIT_M

    return {n: LENGTH_UNIT_M for n, unit in feature_units(names).items() if unit == "u"}


def slope_terms(tree: RewardTree, leaf: int, units: dict[str, str] | None = None) -> list[SlopeTerm]:
    """The non-zero slope terms of leaf number `leaf` ([] for a constant leaf), in slot order."""
    node = tree.leaf_node(leaf)
    lin = tree.linear
    units = feature_units(tree.feature_names) if units is None else units
    out = []
    for j in np.flatnonzero((lin.feature[node] >= 0) & (lin.slope[node] != 0)):
        index = int(lin.feature[node, j])
        name = tree.feature_names[index]
        out.append(SlopeTerm(name, index, float(lin.slope[node, j]), float(lin.centre[node, j]),
                             float(lin.low[node, j]), float(lin.high[node, j]), units.get(name, "")))
    return out


def slope_features(tree: RewardTree) -> list[str]:
    """Features some leaf has a slope on, in leaf order then slot order."""
    units: dict[str, str] = {}
    seen: list[str] = []
    for leaf in tree.leaves():
        seen += [t.feature for t in slope_terms(tree, leaf, units) if t.feature not in seen]
    return seen


def leaf_value_at(tree: RewardTree, leaf: int, x: np.ndarray) -> float:
    """Leaf `leaf`'s reward formula evaluated at feature vector x (whether or not x lies in the leaf)."""
    base = float(tree.value[tree.leaf_node(leaf)])
    return base + float(sum(t.value(float(x[t.index])) for t in slope_terms(tree, leaf, {})))


def formula_text(tree: RewardTree, leaf: int, digits: int = 3) -> str:
    """The leaf's reward in one line with its clip ranges and units: '+2.100' for a constant leaf,
    '2.1 - 0.03 x dist + 0.5 x alt  (dist 20..80 u, alt 5..40 u)' for a linear one."""
    terms = slope_terms(tree, leaf)
    if not terms:
        return tree.leaf_formula(leaf, digits)
    return f"{tree.leaf_formula(leaf, digits)}  ({', '.join(t.clip_text() for t in terms)})"


@dataclass(frozen=True)
class Contribution:
    """One term's part in the reward at a point: the clipped feature value and the reward it adds."""

    term: SlopeTerm
    x: float  # the feature value
    clipped: float
    reward: float  # slope * (clipped - centre)

    def to_dict(self) -> dict[str, Any]:
        return {**self.term.to_dict(), "x": self.x, "clipped": self.clipped, "reward": self.reward}


def contributions(tree: RewardTree, leaf: int, x: np.ndarray) -> list[Contribution]:
    """Each slope term of `leaf` at feature vector x (the leaf's `value` plus their rewards is the reward)."""
    out = []
    for term in slope_terms(tree, leaf):
        v = float(x[term.index])
        clipped = float(np.clip(v, term.low, term.high))
        out.append(Contribution(term, v, clipped, float(term.value(v))))
    return out
