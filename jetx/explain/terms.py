"""A leaf's reward term by term, for every reader of a tree: constant leaves and linear leaves alike.

A linear leaf (jetx's recipe, `jetx.trainer.reward.tree.LinearLeaves`) gives
``reward = value + sum_j slope_j * (clip(x[f_j], low_j, high_j) - centre_j)``. Each term is monotone in
its clipped feature, flat outside [low_j, high_j]: so over an interval of the feature its extremes lie at
the interval's ends after clipping, and a counterfactual can only gain along a slope up to the clip end.
The terms themselves, with the feature's unit, are `jetx.trainer.reward.slopes` (the text export prints
them too); this module evaluates and writes them for people, and `verify`, `leaf`, `story`, `compare`,
`summary`, `counterfactual` and the viewers read leaves through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from jetx.trainer.flight.features import feature_units
from jetx.trainer.reward.slopes import SlopeTerm, slope_terms
from jetx.trainer.reward.tree import RewardTree


def metres_per_unit(names: Sequence[str]) -> dict[str, float]:
    """Metres per unit of each length feature ('u'), when `names` is jetx's own feature set."""
    from jetx.trainer.flight.units import LENGTH_UNIT_M

    return {n: LENGTH_UNIT_M for n, unit in feature_units(names).items() if unit == "u"}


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
