"""What the tree builder asks of a split or pruning criterion, and the 0-1 rule all of them share.

The builder (`jetx.trainer.reward.builder.TreeGrower`, the splitter) owns the partition of the training
timesteps and drives a criterion, as scikit-learn's splitter drives its `Criterion`: a **split
criterion** names the next split (or says stop) and is told about every split made, so it can keep
what is still valid of its search; a **pruning loss** scores the predicted returns of a tree and of
every sibling merge the greedy pruning could make next. Each rule lives in one module of this package.

**The 0-1 rule** (`is_wrong`): a strict preference (p != 0.5) is predicted wrongly iff
``sgn * (G_a - G_b) <= tol``, with sgn = +1 when a is preferred, -1 when b is: equal predicted returns
count as wrong. ``tol`` (`equal_tolerance`) is 1e-9 times a bound on the predicted returns, so returns
that are equal up to rounding compare the same however they were summed. Every 0-1 count in jetx (the
0-1 split search and its branch-and-bound, 0-1 pruning, the fit's reported loss and
`jetx.trainer.loop.metrics.loss_01`) goes through this one function; numba kernels compile it inline.
This module imports no numba, so metrics can use the rule without numba's start-up.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

EQ_REL_TOL = 1e-9


def is_wrong(signed_margin: Any, tol: float) -> Any:
    """The 0-1 rule: whether ``sgn * (G_a - G_b)`` (a float or an array of them) is a wrong prediction."""
    return signed_margin <= tol


def equal_tolerance(return_bound: float) -> float:
    """Absolute tolerance below which two predicted returns count as equal, for returns bounded by
    `return_bound` in absolute value (the fit uses max_i T_i * max_s |y_s|, metrics max_i |G_i|)."""
    return EQ_REL_TOL * float(return_bound)


def zero_one_loss(ga: np.ndarray, gb: np.ndarray, p: np.ndarray) -> float | None:
    """The 0-1 loss of predicted returns ga, gb of preferences with labels p: the share of the strict ones
    (p != 0.5) predicted wrongly, returns within 1e-9 of the largest |return| counting as equal (wrong).
    None without strict preferences."""
    p = np.asarray(p, dtype=np.float64)
    strict = p != 0.5
    if not np.any(strict):
        return None
    ga = np.asarray(ga, dtype=np.float64)[strict]
    gb = np.asarray(gb, dtype=np.float64)[strict]
    sgn = np.where(p[strict] > 0.5, 1.0, -1.0)
    tol = equal_tolerance(max(float(np.max(np.abs(ga))), float(np.max(np.abs(gb)))))
    return float(np.mean(is_wrong(sgn * (ga - gb), tol)))


class GrowerState(Protocol):
    """The builder state a split criterion reads (growth-time node ids; see `builder.TreeGrower`)."""

    Xt: np.ndarray          # [F, n] features of the training timesteps, feature-major
    order: np.ndarray       # [F, n] per-feature sort order; each leaf owns a sorted segment of it
    step_traj: np.ndarray   # [n] compact trajectory index of each timestep
    y: np.ndarray           # [n] per-timestep targets g_i / T_i
    n_traj: int
    G: np.ndarray           # [N] current predicted returns
    leaves: list[int]       # current leaf node ids, ascending
    seg_start: np.ndarray   # [capacity] segment of each node in `order`
    seg_end: np.ndarray
    node_sum: np.ndarray    # [capacity] sum of y under each node
    counts: np.ndarray      # [N, capacity] timesteps of each trajectory under each node
    feature: np.ndarray     # [capacity] split feature of each node (-1: leaf)
    left: np.ndarray        # [capacity] child node ids (-1: leaf)
    right: np.ndarray
    capacity: int           # node slots (2 max_leaves - 1)


class SplitCriterion(Protocol):
    """Chooses splits. `best_split` returns (score, node, feature, position) or None to stop growth;
    position j of a feature means the threshold between the j-th and (j+1)-th timesteps of its order."""

    name: str

    def best_split(self, grower: GrowerState) -> tuple[float, int, int, int] | None: ...

    def node_split(self, grower: GrowerState, node: int) -> None: ...
        # called by the grower after it split leaf `node` (its children are grower.left/right[node])


class PruneLoss(Protocol):
    """Scores trees by their predicted returns G [N] of the training trajectories (lower is better)."""

    name: str

    def loss(self, G: np.ndarray) -> float: ...

    def merge_losses(self, cands: np.ndarray, left: np.ndarray, right: np.ndarray, value: np.ndarray,
                     counts: np.ndarray, G: np.ndarray) -> np.ndarray: ...
        # the loss after merging each candidate node's two leaf children into one leaf of reward
        # value[node] (counts [N, nodes]: timesteps of each trajectory under each node)
