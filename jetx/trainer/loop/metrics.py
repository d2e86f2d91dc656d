"""The paper's evaluation metrics (section "Quantitative Performance", Table 1 and Figure 4).

All functions are pure and take plain arrays, so they can be checked on hand-built data:

* `oracle_regret_ratio`: ORR = (median oracle-agent return - return) / (median oracle-agent return -
  median random-agent return). 0 = as good as planning on the true reward, 1 = as bad as random; lower is
  better and negative values beat the oracle agent.
* `loss_01`: the fraction of non-tie preferences (p != 0.5) whose direction the model's predicted returns
  get wrong, by the reward-tree fit's own 0-1 rule (`jetx.trainer.reward.criteria.base.is_wrong`):
  returns equal up to 1e-9 of the largest |return| count as equal, and equal counts as wrong. Random
  guessing gives 0.5.
* `loss_nll`: mean Bradley-Terry NLL (nats) of the soft labels under sigmoid(G_a - G_b), temperature 1
  (`jetx.trainer.reward.bradley_terry.mean_nll`).
* `pearson`: Pearson correlation of per-step predicted rewards with the oracle's, on the evaluation dataset
  (Figure 4 d).
* `kendall`: Kendall's tau-b between predicted and oracle returns of the evaluation trajectories (Figure 4 e).

Correlations are undefined when either side is constant (e.g. a one-leaf tree): they return None, which
the run store writes as JSON null.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jetx.trainer.reward.bradley_terry import mean_nll
from jetx.trainer.reward.criteria.base import zero_one_loss


def returns_by_id(rewards: np.ndarray, traj: np.ndarray) -> dict[int, float]:
    """Summed per-step rewards of each trajectory id: {id: return}."""
    ids, inv = np.unique(np.asarray(traj), return_inverse=True)
    sums = np.bincount(inv, weights=np.asarray(rewards, dtype=np.float64), minlength=ids.shape[0])
    return {int(i): float(s) for i, s in zip(ids, sums)}


def _pair_returns(returns: dict[int, float], a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ga = np.array([returns[int(i)] for i in a], dtype=np.float64)
    gb = np.array([returns[int(i)] for i in b], dtype=np.float64)
    return ga, gb


def loss_01(returns: dict[int, float], a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float | None:
    """Fraction of non-tie preferences predicted in the wrong direction (ties in prediction are wrong).

    Args:
        returns: predicted return of every trajectory named in a and b.
        a, b, p: preferences, p = P(a preferred to b).

    Returns:
        The loss in [0, 1], or None when there is no non-tie preference.
    """
    ga, gb = _pair_returns(returns, np.asarray(a), np.asarray(b))
    return zero_one_loss(ga, gb, p)


def loss_nll(returns: dict[int, float], a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float | None:
    """Mean Bradley-Terry NLL (nats) of soft labels p under sigmoid(G_a - G_b); None without preferences."""
    p = np.asarray(p, dtype=np.float64)
    if p.shape[0] == 0:
        return None
    ga, gb = _pair_returns(returns, a, b)
    return mean_nll(ga - gb, p)


def oracle_regret_ratio(model_return: float, median_oracle: float, median_random: float) -> float | None:
    """ORR of a (median) return against the oracle and random agents' medians; None if they are equal."""
    gap = float(median_oracle) - float(median_random)
    if gap == 0.0 or not math.isfinite(gap):
        return None
    return (float(median_oracle) - float(model_return)) / gap


def pearson(pred: np.ndarray, target: np.ndarray) -> float | None:
    """Pearson r of two equal-length series; None when either is constant or shorter than 2."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if pred.shape[0] < 2 or np.ptp(pred) == 0.0 or np.ptp(target) == 0.0:
        return None
    from scipy import stats  # imported on first use: scipy.stats costs ~1 s of start-up

    return float(stats.pearsonr(pred, target).statistic)


def kendall(pred: np.ndarray, target: np.ndarray) -> float | None:
    """Kendall's tau-b of two equal-length series; None when either is constant or shorter than 2."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if pred.shape[0] < 2 or np.ptp(pred) == 0.0 or np.ptp(target) == 0.0:
        return None
    from scipy import stats

    tau = stats.kendalltau(pred, target).statistic
    return None if not math.isfinite(tau) else float(tau)


def eval_fidelity(
    pred_rewards: np.ndarray, oracle_rewards: np.ndarray, traj: np.ndarray
) -> dict[str, Any]:
    """Figure 4 (d, e) on an evaluation dataset: per-step Pearson and per-trajectory Kendall tau.

    Args:
        pred_rewards, oracle_rewards: [n_steps] per-step rewards of the model and the oracle.
        traj: [n_steps] trajectory id of each step.
    """
    pr = returns_by_id(pred_rewards, traj)
    orc = returns_by_id(oracle_rewards, traj)
    ids = sorted(pr)
    return {
        "eval_pearson": pearson(pred_rewards, oracle_rewards),
        "eval_kendall": kendall(np.array([pr[i] for i in ids]), np.array([orc[i] for i in ids])),
    }
