"""The reward-tree fit's inputs: pairwise preferences, their checks, and the compact form the builder uses.

`check_inputs` validates the arrays of the trajectory-data contract (docs/architecture.md) with a
`JetxError` naming the first problem; `FitData` re-indexes the trajectories that some preference
compares as 0..N-1, the form every recipe (`jetx.trainer.reward.paper_fit`, `jetx.trainer.reward.jetx_fit`)
works on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.reward.criteria.base import zero_one_loss
from jetx.trainer.reward.bradley_terry import n_components


class TreeFitWarning(UserWarning):
    """A fit that completed but whose result deserves a look (disconnected graph, capped optimiser...)."""


@dataclass(frozen=True)
class PreferencePairs:
    """Pairwise preferences between trajectories: a[k] against b[k], p[k] = P(a[k] preferred to b[k]).

    p is in [0, 1], 0.5 a tie. Any object with `a`, `b`, `p` attributes (a run store's `Preferences`,
    `jetx.trainer.reward.tabular.PreferenceTable`) fits as well.

    Attributes:
        a, b: [K] trajectory ids.
        p: [K] preference probabilities.
    """

    a: Any
    b: Any
    p: Any


def check_inputs(
    X: Any, traj: Any, a: Any, b: Any, p: Any, feature_names: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Validate the arrays of the trajectory-data contract; JetxError naming the first problem.

    A feature column that is NaN in every row (``thrust`` of recordings without a Throttle) has no
    value to learn from: it is fitted as a constant, so no split and no slope ever reads it; a NaN
    among values is an error.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise JetxError(f"features must be a non-empty 2-D array [steps, features], got shape {X.shape}")
    blank = np.isnan(X).all(axis=0)
    if blank.any():
        X = np.where(blank, 0.0, X)
    bad = ~np.isfinite(X)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise JetxError(f"feature row {r}, column {c}: value {X[r, c]} is not finite")
    traj = np.asarray(traj)
    if traj.shape != (X.shape[0],):
        raise JetxError(f"traj must have one id per feature row ({X.shape[0]}), got shape {traj.shape}")
    if not np.issubdtype(traj.dtype, np.integer):
        raise JetxError("traj ids must be integers")
    traj = traj.astype(np.int64)
    # rows of one trajectory must be contiguous: each id starts exactly one run
    starts = np.flatnonzero(np.r_[True, traj[1:] != traj[:-1]])
    run_ids = traj[starts]
    if len(np.unique(run_ids)) != len(run_ids):
        uniq, first = np.unique(run_ids, return_index=True)
        dup = run_ids[np.setdiff1d(np.arange(len(run_ids)), first)[0]]
        raise JetxError(f"rows of trajectory {dup} are not contiguous")
    a = np.asarray(a)
    b = np.asarray(b)
    p = np.asarray(p, dtype=np.float64)
    if not (a.shape == b.shape == p.shape) or a.ndim != 1:
        raise JetxError(f"preference arrays a, b, p must be 1-D of equal length, got {a.shape}, {b.shape}, "
                        f"{p.shape}")
    if a.shape[0] == 0:
        raise JetxError("there are no preferences to learn from")
    if not (np.issubdtype(a.dtype, np.integer) and np.issubdtype(b.dtype, np.integer)):
        raise JetxError("preference trajectory ids a, b must be integers")
    a = a.astype(np.int64)
    b = b.astype(np.int64)
    known = np.unique(traj)
    for name, ids in (("a", a), ("b", b)):
        unknown = ~np.isin(ids, known)
        if unknown.any():
            k = int(np.flatnonzero(unknown)[0])
            raise JetxError(f"preference {k}: {name} = {ids[k]} is not a known trajectory id")
    same = np.flatnonzero(a == b)
    if len(same):
        raise JetxError(f"preference {same[0]}: compares trajectory {a[same[0]]} with itself")
    badp = np.flatnonzero(~(np.isfinite(p) & (p >= 0.0) & (p <= 1.0)))
    if len(badp):
        raise JetxError(f"preference {badp[0]}: p = {p[badp[0]]} is outside [0, 1]")
    if feature_names is None:
        names = [f"x{j}" for j in range(X.shape[1])]
    else:
        names = [str(n) for n in feature_names]
        if len(names) != X.shape[1]:
            raise JetxError(f"{len(names)} feature names for {X.shape[1]} feature columns")
        if len(set(names)) != len(names):
            raise JetxError("feature names must be distinct")
    return X, traj, a, b, p, names



class FitData:
    """Validated fit inputs in compact form: the trajectories in some preference, indexed 0..N-1."""

    def __init__(self, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray) -> None:
        self.X, self.traj, self.a, self.b, self.p = X, traj, a, b, p
        self.all_ids = np.unique(traj)
        self.used_ids = np.unique(np.concatenate([a, b]))
        self.unused_ids = np.setdiff1d(self.all_ids, self.used_ids)
        self.step_mask = np.isin(traj, self.used_ids)
        self.Xu = X[self.step_mask]
        self.step_traj = np.searchsorted(self.used_ids, traj[self.step_mask])
        self.n_traj = len(self.used_ids)
        self.lengths = np.bincount(self.step_traj, minlength=self.n_traj)
        self.ia = np.searchsorted(self.used_ids, a)
        self.ib = np.searchsorted(self.used_ids, b)
        self.n_comp = n_components(self.n_traj, self.ia, self.ib)

    def subset(self, keep: np.ndarray) -> "FitData":
        """The same trajectories with only the preferences marked in `keep`."""
        return FitData(self.X, self.traj, self.a[keep], self.b[keep], self.p[keep])



def loss_01(ga: np.ndarray, gb: np.ndarray, p: np.ndarray) -> float:
    """`zero_one_loss` of predicted returns ga, gb against labels p; 0.0 without strict preferences."""
    loss = zero_one_loss(ga, gb, p)
    return 0.0 if loss is None else loss
