"""The Bradley-Terry preference model, written once: its likelihood, its temperature and its graph.

Paper eq. bradley-terry: P(a preferred to b) = sigmoid((G_a - G_b) / beta) for returns G and a temperature
beta. Every loss, metric and estimate in jetx that scores preferences against returns goes through here:

* `pair_nll(d, p)`: the negative log-likelihood (nats) of one soft label p = P(a preferred to b) given the
  logit d = (G_a - G_b) / beta, in plain scalar arithmetic so that numba compiles it inline into the
  kernels (`jetx.trainer.reward.kernels.bt_pair_nll` and `bt_mean_nll`, the numba twins), as the 0-1 rule
  of `criteria.base` is compiled;
* `mean_nll(d, p)`: its mean over arrays of pairs, in numpy (metrics, temperatures);
* `fit_temperature`: the maximum-likelihood beta of labels given return differences;
* `component_labels` / `n_components`: the connected components of the preference graph (trajectories
  are nodes, every preference an undirected edge); returns of different components have no common scale;
* `incidence`: the preferences that touch each trajectory, for the kernels that update per trajectory.

This module imports no numba (and scipy only inside `fit_temperature`), so metrics and the pair-selection
strategies use it without numba's start-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TEMPERATURE_XATOL = 1e-6  # `fit_temperature`: tolerance of the search, in log beta
UPPER_LIMIT_LOG = 1e-3  # `fit_temperature`: a maximum this close to log(hi) counts as beta -> infinity


def pair_nll(d: float, p: float) -> float:
    """-[p log sigmoid(d) + (1 - p) log sigmoid(-d)] (nats) of label p at logit d, without overflow.

    Uses softplus(x) = -log sigmoid(-x) = max(x, 0) + log1p(exp(-|x|)); scalar code that numba compiles.
    """
    tail = np.log1p(np.exp(-abs(d)))
    return p * (max(-d, 0.0) + tail) + (1.0 - p) * (max(d, 0.0) + tail)


def mean_nll(d: np.ndarray, p: np.ndarray) -> float:
    """Mean `pair_nll` (nats) of labels p at logits d (equal-length arrays, at least one pair)."""
    d = np.asarray(d, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    # -log sigmoid(d) = logaddexp(0, -d), stable for large |d|
    return float(np.mean(p * np.logaddexp(0.0, -d) + (1.0 - p) * np.logaddexp(0.0, d)))


@dataclass(frozen=True)
class TemperatureFit:
    """What `fit_temperature` found.

    Attributes:
        beta: the maximiser of the likelihood on [lo, hi], in the units of d; None where the likelihood
            does not depend on beta (no pairs, or d = 0 for every pair).
        limit: "" for an ordinary maximum; "zero" when every label is the verdict of its d (p = 1 with
            d > 0, p = 0 with d < 0, p = 1/2 with d = 0): the likelihood then rises as beta -> 0, so the
            unbounded maximiser is 0 and `beta` is lo; "infinity" when the maximum is at hi (within
            `UPPER_LIMIT_LOG` in log beta): labels unrelated to d, whose unbounded maximiser is infinite.
    """

    beta: float | None
    limit: str = ""


def fit_temperature(d: np.ndarray, p: np.ndarray, lo: float, hi: float) -> TemperatureFit:
    """Maximum-likelihood Bradley-Terry temperature of labels p given return differences d = G_a - G_b.

    Maximises the mean log-likelihood ``mean_k [p_k log sigmoid(d_k / beta) + (1 - p_k) log sigmoid(-d_k /
    beta)]`` (minimises ``mean_nll(d / beta, p)``) over beta in [lo, hi] (0 < lo < hi, units of d): exactly
    where the maximum is at a limit (see `TemperatureFit.limit`), else by bounded Brent search on log beta
    to `TEMPERATURE_XATOL`. Ties (p = 1/2) count as soft labels.
    """
    if not 0.0 < lo < hi:
        raise ValueError(f"temperature bounds must satisfy 0 < lo < hi, got {lo}, {hi}")
    d = np.asarray(d, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    if not np.any(d != 0):
        return TemperatureFit(None)
    if np.all(((p == 1.0) & (d > 0)) | ((p == 0.0) & (d < 0)) | ((p == 0.5) & (d == 0))):
        return TemperatureFit(float(lo), "zero")
    from scipy.optimize import minimize_scalar  # imported on first use: scipy.optimize costs start-up

    log_lo, log_hi = math.log(lo), math.log(hi)
    res = minimize_scalar(lambda lb: mean_nll(d / math.exp(lb), p), bounds=(log_lo, log_hi), method="bounded",
                          options={"xatol": TEMPERATURE_XATOL})
    lb = float(res.x)
    return TemperatureFit(math.exp(lb), "infinity" if lb >= log_hi - UPPER_LIMIT_LOG else "")


def component_labels(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected component of each of n nodes of the undirected graph with edges (a[k], b[k]): [n] int64.

    Labels are 0, 1, ... numbered in the order of each component's smallest node (a node in no edge is a
    component of its own). Union-find with path halving, each root the smallest node of its set.
    """
    parent = list(range(int(n)))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for u, v in zip(np.asarray(a).tolist(), np.asarray(b).tolist()):
        ru, rv = find(u), find(v)
        if ru != rv:
            parent[max(ru, rv)] = min(ru, rv)
    roots = np.array([find(i) for i in range(int(n))], dtype=np.int64)
    return np.unique(roots, return_inverse=True)[1].astype(np.int64).reshape(-1)


def n_components(n: int, a: np.ndarray, b: np.ndarray) -> int:
    """Number of connected components of the preference graph on n nodes (`component_labels`)."""
    return int(component_labels(n, a, b).max()) + 1 if n else 0


def incidence(a: np.ndarray, b: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The preferences touching each of n trajectories, as CSR: (ptr [n + 1], idx) int64, contiguous.

    idx[ptr[i]:ptr[i + 1]] are the indices k with a[k] == i, ascending, then those with b[k] == i, ascending.
    """
    k = len(a)
    ends = np.concatenate([np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)])
    srt = np.argsort(ends, kind="stable")
    idx = np.ascontiguousarray(np.concatenate([np.arange(k), np.arange(k)])[srt], dtype=np.int64)
    ptr = np.zeros(int(n) + 1, dtype=np.int64)
    np.cumsum(np.bincount(ends, minlength=int(n)), out=ptr[1:])
    return ptr, idx
