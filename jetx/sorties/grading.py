"""Grading imported or live sorties with a reward tree: the return, the steps and the leaves visited.

The return is the sum of the tree's per-step rewards over the episode's features, exactly what
`jetx score` computes from the imported features table (`RewardTree.returns`). A tree that splits on, or
has a linear leaf over, a feature the recording cannot give (NaN: ``thrust`` without a Throttle) is an
error naming the feature, never a silent NaN return.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.sorties.episodes import Sortie
from jetx.trainer.flight.features import FEATURE_INDEX


@dataclass
class LeafVisit:
    """A leaf an episode visited: its number, how many steps, their summed reward and its rule."""

    leaf: int
    steps: int
    reward: float
    rule: str


@dataclass
class Grade:
    """One graded episode."""

    episode: int
    source: str
    ego: str
    reference: str
    start_s: float
    steps: int
    ret: float
    end_reason: str
    leaves: list[LeafVisit] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"episode": self.episode, "return": self.ret, "steps": self.steps, "start_s": self.start_s,
                "source": self.source, "ego": self.ego, "reference": self.reference, "end_reason": self.end_reason,
                "leaves": [{"leaf": v.leaf, "steps": v.steps, "reward": v.reward, "rule": v.rule} for v in self.leaves]}


def tree_columns(tree: Any) -> list[int]:
    """Feature columns of the 30 that the tree reads, in its order; JetxError for a feature jetx has not."""
    unknown = [n for n in tree.feature_names if n not in FEATURE_INDEX]
    if unknown:
        raise JetxError(f"the tree uses {', '.join(repr(u) for u in unknown)}, which are not jetx features; "
                        "a recording gives only the 30 handling features")
    return [FEATURE_INDEX[n] for n in tree.feature_names]


def grade(tree: Any, sortie: Sortie, episode: int) -> Grade:
    """Score one episode (module docstring)."""
    X = sortie.features[:, tree_columns(tree)]
    used = set(tree.input_features())
    for j, name in enumerate(tree.feature_names):
        if name in used and np.isnan(X[:, j]).any():
            raise JetxError(f"the tree uses {name!r}, which {sortie.source} does not give (NaN: "
                            + ("no Throttle property for the ego jet)" if name in ("thrust", "delta_thrust") else
                               "not estimable from the recording)"))
    rewards = np.asarray(tree.predict(np.nan_to_num(X)), dtype=np.float64)
    leaves = np.asarray(tree.apply(np.nan_to_num(X)), dtype=np.int64)
    visits = []
    for leaf in sorted(set(leaves.tolist())):
        rows = leaves == leaf
        conds = tree.simplified_rule(leaf)
        visits.append(LeafVisit(int(leaf), int(rows.sum()), float(rewards[rows].sum()),
                                " and ".join(str(c) for c in conds) if conds else "(all)"))
    _, ret = tree.returns(np.nan_to_num(X), np.zeros(len(X), dtype=np.int64))
    return Grade(episode, sortie.source, sortie.ego, sortie.reference, sortie.start_s, sortie.steps,
                 float(ret[0]), sortie.end_reason, visits)
