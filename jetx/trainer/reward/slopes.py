"""The slope terms of a linear leaf, each with its feature's unit: the one description every reader of a tree
(the text export, `jetx explain`, `jetx verify`, the viewers) prints a slope from.

A linear leaf (`jetx.trainer.reward.tree.LinearLeaves`) gives
``reward = value + sum_j slope_j * (clip(x[f_j], low_j, high_j) - centre_j)``. Units are those of jetx's
feature set (`jetx.trainer.flight.features.FEATURE_UNITS`: lengths in the oracle length unit u =
`LENGTH_UNIT_M` metres), and unknown ('') for a tree fitted on other columns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from jetx.trainer.flight.features import feature_units
from jetx.trainer.reward.tree import RewardTree, format_threshold


@dataclass(frozen=True)
class SlopeTerm:
    """One slope of a linear leaf: ``slope * (clip(x[index], low, high) - centre)``.

    `slope` is in reward per unit of the feature (`unit`, '' when the feature set is not jetx's); `low`,
    `high` and `centre` are in the feature's unit.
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

    def range_text(self) -> str:
        """'20..80 u': the range the feature is clipped to, in its unit."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{format_threshold(self.low)}..{format_threshold(self.high)}{unit}"

    def clip_text(self) -> str:
        """'dist 20..80 u': the feature and the range it is clipped to."""
        return f"{self.feature} {self.range_text()}"

    def slope_text(self, digits: int = 3) -> str:
        """'-0.03 per u of dist': the slope with its unit."""
        per = f"per {self.unit} of " if self.unit else "per unit of "
        return f"{self.slope:+.{digits}g} {per}{self.feature}"

    def unit_text(self, digits: int = 3) -> str:
        """'dist: -0.03 per u, clipped to 20..80 u': the slope in the feature's unit with its clip range."""
        return f"{self.feature}: {self.slope:+.{digits}g} per {self.unit or 'unit'}, clipped to {self.range_text()}"

    def to_dict(self) -> dict[str, Any]:
        return {"feature": self.feature, "slope": self.slope, "centre": self.centre, "low": self.low,
                "high": self.high, "unit": self.unit, "span": self.span, "text": self.slope_text(),
                "clip": self.clip_text()}


def slope_terms(tree: RewardTree, leaf: int, units: dict[str, str] | None = None) -> list[SlopeTerm]:
    """The non-zero slope terms of leaf number `leaf` ([] for a constant leaf), in slot order.

    Args:
        units: feature name -> unit; default `feature_units` of the tree's features ({} leaves units out).
    """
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
