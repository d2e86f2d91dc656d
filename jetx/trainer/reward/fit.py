"""Reward-tree induction from pairwise preferences: the paper's recipe, exact and fast, and jetx's own.

`fit_reward_tree(..., recipe="paper")` (the default) is the paper's induction, unchanged; `recipe="jetx"`
is jetx's recipe (below), which orders unseen flights better (docs/reward-trees.md, "jetx recipe").
Growth is driven by the split criteria of `jetx.trainer.reward.criteria` through `TreeGrower` (the
splitter), pruning by their pruning losses through `prune_sequence`.

**The paper's recipe**, section "Interpretable Reward Learning with Trees" (Bewley et al.):

1. **Return estimation** (eq. proxy_loss_trajectory_level): g = argmin of the Bradley-Terry negative
   log-likelihood over the preferences, with soft labels p = P(a preferred to b) (0.5 is a tie). As in
   the authors' code the loss is the *mean* cross-entropy, minimised by full-batch Adam (lr 0.1) from a
   seeded standard-normal start until it changes by < 1e-5 between steps; `max_iter` (default 100 000)
   caps it with a warning. g is then post-normalised to a common sign and a standard deviation equal to
   the mean trajectory length: ``(g - min g) / std g * mean_T`` (all returns >= 0, the default) or
   ``(g - max g) / std g * mean_T`` (all <= 0, ``return_sign="negative"``, what the authors used for tasks
   whose rewards are all negative, such as Land). std is the population std (ddof 0); mean_T is over the
   trajectories used. Trajectories in no preference have no g: they are left out of the fit and listed
   in ``fit_info["unused_traj"]``.
2. **Leaf rewards** (eq. reward_prediction): a leaf's reward is the mean over its timesteps of
   g_i / T_i, i.e. the time-weighted average of the g of the trajectories visiting it.
3. **Growth**: greedily add the split (leaf, feature, threshold) minimising the 0-1 loss of the enlarged
   tree over all preferences (eq. split_criterion), or, for the baseline ``split="var"``, maximising the
   CART variance reduction of the per-timestep targets g_i / T_i (best-first over leaves). Candidates are
   every midpoint between adjacent distinct values of each feature within the leaf; ``x < t`` goes
   left. 0-1 growth stops when no split lowers the 0-1 loss, var growth when no split lowers the
   variance; both stop at ``max_leaves``.
4. **Pruning**: the nested subtree sequence obtained by repeatedly merging the sibling leaf pair whose
   merge gives the lowest pruning loss (ties: the most recently grown split), back to the root; the
   subtree minimising ``loss + alpha * leaves`` is kept (ties to the smaller tree). The loss is the 0-1
   loss for the 0-1 split (alpha 2.5e-3) and, as the authors ran their variance baseline, the
   Bradley-Terry cross-entropy of sigmoid(dG / mean_T) for ``split="var"`` (alpha 5e-3;
   ``prune="0-1"`` gives the variance tree pruned on the 0-1 loss instead).
5. **Return sign** (``return_sign="auto"``): both signs are fitted on 80% of the preferences and the one
   with the lower 0-1 loss on the other 20% is kept (`choose_sign`); too few preferences to hold some
   out fall back to the training 0-1 loss, and the fit says so.

**0-1 loss** here is the fraction of strict preferences (p != 0.5) whose direction the tree gets wrong;
equal predicted returns count as wrong, and ties inform return estimation only. The default
alpha = 2.5e-3 on this fractional scale equals the paper's 5e-3 on the [0, 2] scale of its code. Returns
are "equal" when they differ by at most ``1e-9 * max_i T_i * max_s |g_s / T_s|`` (a bound on any
predicted return), so that sums that are equal up to rounding compare the same whichever order they
were added in; the fast search and a from-scratch evaluation therefore agree exactly.

**Speed** (why this is ~100x faster than the authors' code while exact): splitting leaf l at threshold c
changes only the returns of trajectories visiting l, and each such return is linear in the trajectory's
timestep counts on the two sides (``G_i' = base_i + c_i r_R + cL_i (r_L - r_R)``). So for each feature the
leaf's timesteps are swept once in sorted order (kept sorted per leaf by stable partitioning, never
re-sorted), updating the two child rewards by running sums and the margin coefficients of only the
preferences that touch the moved timestep's trajectory; at each distinct threshold one SIMD pass over the
preferences touching the leaf counts the wrong ones. A leaf's best split is cached until a split changes
a return that one of its touching preferences depends on, and leaves whose untouchable wrong count
already rules them out are skipped (exact branch-and-bound). The kernels are numba
(`jetx.trainer.reward.kernels`, which explains the choice over torch).

**jetx's recipe** (`JETX_RECIPE`): the tree is a model of the preferences themselves. Leaf rewards are
constants or linear in up to five features of the leaf, all fitted jointly by ridge Bradley-Terry on
the predicted returns; growth (`criteria.bradley_terry`) adds the slope or split that most lowers
that loss, in one of two orders: greedy, or linear first (a split only once no leaf can take a slope
that lowers the loss). The order and the number of moves are chosen by 5-fold cross-validation over
the preferences (held-out 0-1 loss; too few preferences fall back to a BIC test on the linear-first
path, with a warning); at most 30 leaves. Rewards are then scaled so the training returns have the
paper's spread (std = mean length). Return estimates g are still computed (ridge Bradley-Terry) for
provenance and explanations only.

Disconnected preference graphs fit with a warning (returns of different components are not comparable).
"""

from __future__ import annotations

import os
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.limits import MAX_LEAVES
from jetx.trainer.reward import kernels as K
from jetx.trainer.reward.bradley_terry import n_components
from jetx.trainer.reward.criteria.base import PruneLoss, SplitCriterion, equal_tolerance, zero_one_loss
from jetx.trainer.reward.criteria.bradley_terry import BradleyTerryGrowth, newton_bt
from jetx.trainer.reward.criteria.cross_entropy import CrossEntropyLoss
from jetx.trainer.reward.criteria.variance import VarianceSplit
from jetx.trainer.reward.criteria.zero_one import ZeroOneLoss, ZeroOneSplit
from jetx.trainer.reward.tree import LeafProvenance, LinearLeaves, RewardTree

RECIPES = ("paper", "jetx")
SIGNS = ("positive", "negative", "auto")
SPLITS = ("0-1", "var")
PRUNES = ("0-1", "ce")
DEFAULT_PRUNE = {"0-1": "0-1", "var": "ce"}  # the paper's 0-1 tree; the authors' variance baseline
DEFAULT_ALPHA = {"0-1": 2.5e-3, "ce": 5e-3}  # per leaf, on the fractional 0-1 loss / the mean CE (nats)
RETURN_LR = 0.1
RETURN_TOL = 1e-5
RETURN_MAX_ITER = 100_000
_EQ_REL_TOL = 1e-9
_fits_in_process = 0  # the first fit of a process also pays numba's start-up (~0.7 s, cache loading)


class TreeFitWarning(UserWarning):
    """A fit that completed but whose result deserves a look (disconnected graph, capped optimiser...)."""


# -------------------------------------------------------------------------------------------------
# input checking
# -------------------------------------------------------------------------------------------------


def _check_inputs(
    X: Any, traj: Any, a: Any, b: Any, p: Any, feature_names: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Validate the arrays of the trajectory-data contract; JetxError naming the first problem."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise JetxError(f"features must be a non-empty 2-D array [steps, features], got shape {X.shape}")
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


# -------------------------------------------------------------------------------------------------
# stage 1: return estimation
# -------------------------------------------------------------------------------------------------


def estimate_returns(
    n_traj: int,
    a: np.ndarray,
    b: np.ndarray,
    p: np.ndarray,
    lengths: np.ndarray,
    rng: np.random.Generator,
    return_sign: str = "positive",
    max_iter: int = RETURN_MAX_ITER,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Bradley-Terry return estimates g for trajectories 0..n_traj-1, post-normalised.

    Args:
        n_traj: number of trajectories (all of them appear in some preference).
        a, b, p: preferences as compact trajectory indices and P(a preferred to b).
        lengths: T_i of each trajectory.
        rng: source of the standard-normal initial g.
        return_sign: "positive" (g - min g) or "negative" (g - max g) for the common sign.
        max_iter: Adam step cap; reaching it warns.

    Returns:
        (g, info) with info = {iterations, converged, nll, sign}.
    """
    if return_sign not in ("positive", "negative"):
        raise JetxError(f"return_sign must be 'positive' or 'negative', got {return_sign!r}")
    g = rng.standard_normal(n_traj)
    steps, nll, converged = K.bt_nll_adam(
        g, a.astype(np.int64), b.astype(np.int64), p.astype(np.float64), RETURN_LR, RETURN_TOL, int(max_iter)
    )
    info: dict[str, Any] = {"iterations": int(steps), "converged": bool(converged), "nll": float(nll),
                            "sign": return_sign}
    std = float(np.std(g))
    if std > 0.0:
        shift = g.min() if return_sign == "positive" else g.max()
        g = (g - shift) / std * float(np.mean(lengths))
    else:
        g = np.zeros_like(g)
    return g, info


# -------------------------------------------------------------------------------------------------
# stages 3 and 4: growth and pruning on a partition of the timesteps
# -------------------------------------------------------------------------------------------------


def node_capacity(max_leaves: int) -> int:
    """Node slots of a tree of at most `max_leaves` leaves."""
    return 2 * int(max_leaves) - 1


class TreeGrower:
    """A growing tree over a fixed training set: the splitter that a split criterion drives.

    Attributes (growth-time node ids; node 0 is the root):
        feature, threshold, left, right, parent: node arrays (leaves: feature -1).
        node_sum, node_n: sum of targets y and number of timesteps under each node; value = sum / n.
        counts: [N, nodes] timesteps of each trajectory under each node.
        G: current predicted return of each trajectory.
        criterion: the `SplitCriterion` that `best_split` asks and `split` tells.

    Args:
        X: [n, F] features of the training timesteps.
        step_traj: [n] compact trajectory index 0..N-1 of each timestep.
        y: [n] per-timestep targets g_i / T_i.
        n_traj: N.
        max_leaves: leaf limit, fixes the node capacity (`node_capacity`).
        criterion: the split criterion, made for this capacity and N.
    """

    def __init__(
        self,
        X: np.ndarray,
        step_traj: np.ndarray,
        y: np.ndarray,
        n_traj: int,
        max_leaves: int,
        criterion: SplitCriterion,
    ) -> None:
        self.Xt = np.ascontiguousarray(np.asarray(X, dtype=np.float64).T)
        self.n_feat, self.n = self.Xt.shape
        self.order = np.ascontiguousarray(np.argsort(self.Xt, axis=1, kind="stable").astype(np.int64))
        self.step_traj = np.ascontiguousarray(step_traj, dtype=np.int64)
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.n_traj = int(n_traj)
        self.max_leaves = int(max_leaves)
        self.criterion = criterion
        cap = self.capacity = node_capacity(self.max_leaves)
        self.feature = np.full(cap, -1, dtype=np.int64)
        self.threshold = np.full(cap, np.nan)
        self.left = np.full(cap, -1, dtype=np.int64)
        self.right = np.full(cap, -1, dtype=np.int64)
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.seg_start = np.zeros(cap, dtype=np.int64)
        self.seg_end = np.zeros(cap, dtype=np.int64)
        self.node_sum = np.zeros(cap)
        self.node_n = np.zeros(cap, dtype=np.int64)
        self.counts = np.zeros((self.n_traj, cap), dtype=np.int64)
        self.n_nodes = 1
        self.seg_end[0] = self.n
        self.node_sum[0] = float(np.sum(self.y))
        self.node_n[0] = self.n
        self.counts[:, 0] = np.bincount(self.step_traj, minlength=self.n_traj)
        self.leaf_of_step = np.zeros(self.n, dtype=np.int64)
        self.leaves: list[int] = [0]
        self._refresh_returns()

    # -- state ---------------------------------------------------------------------------------------

    @property
    def value(self) -> np.ndarray:
        """Reward of every node (mean target of its timesteps)."""
        n = self.node_n[: self.n_nodes]
        return self.node_sum[: self.n_nodes] / np.maximum(n, 1)

    def _refresh_returns(self) -> None:
        """Recompute G from scratch (the reference the fast searches must match)."""
        value = self.value
        self.G = np.bincount(self.step_traj, weights=value[self.leaf_of_step], minlength=self.n_traj)

    def threshold_at(self, node: int, feature: int, pos: int) -> float:
        """Threshold of sweep position `pos` of `feature` in leaf `node`."""
        lo = self.Xt[feature, self.order[feature, pos]]
        hi = self.Xt[feature, self.order[feature, pos + 1]]
        return float(K.midpoint(lo, hi))

    def best_split(self) -> tuple[float, int, int, int] | None:
        """The criterion's next split (score, node, feature, position), or None to stop."""
        return self.criterion.best_split(self)

    def split(self, node: int, feature: int, threshold: float) -> tuple[int, int]:
        """Split leaf `node` by `x[feature] < threshold`; returns the (left, right) child ids."""
        if self.feature[node] >= 0:
            raise ValueError(f"node {node} is not a leaf")
        st, en = int(self.seg_start[node]), int(self.seg_end[node])
        n_left = int(K.partition_segment(self.Xt, self.order, st, en, int(feature), float(threshold)))
        if n_left == 0 or n_left == en - st:
            raise ValueError("split leaves one side empty")
        lc, rc = self.n_nodes, self.n_nodes + 1
        self.n_nodes += 2
        self.feature[node] = feature
        self.threshold[node] = threshold
        self.left[node], self.right[node] = lc, rc
        for child, (s0, s1) in ((lc, (st, st + n_left)), (rc, (st + n_left, en))):
            steps = self.order[0, s0:s1]
            self.parent[child] = node
            self.seg_start[child], self.seg_end[child] = s0, s1
            self.node_sum[child] = float(np.sum(self.y[steps]))
            self.node_n[child] = s1 - s0
            self.leaf_of_step[steps] = child
            self.counts[:, child] = np.bincount(self.step_traj[steps], minlength=self.n_traj)
        self.leaves.remove(node)
        self.leaves += [lc, rc]
        self.leaves.sort()
        self.criterion.node_split(self, node)
        self._refresh_returns()
        return lc, rc


def prune_sequence(grower: TreeGrower, loss: PruneLoss) -> list[dict[str, Any]]:
    """Merge sibling leaves greedily back to the root, lowest `loss` after the merge first.

    Does not change the grower. Returns one entry per tree size, from the grown size down to 1:
    {n_leaves, loss, G, merged} with G the predicted returns at that size and `merged` the node whose
    children were merged to reach it (None for the grown tree). Ties go to the highest node id (the
    most recent split).
    """
    n_nodes = grower.n_nodes
    is_leaf = grower.feature[:n_nodes] < 0
    value = grower.value
    counts = np.ascontiguousarray(grower.counts[:, :n_nodes])
    left, right = grower.left[:n_nodes], grower.right[:n_nodes]
    G = grower.G.copy()
    seq: list[dict[str, Any]] = [{"n_leaves": int(is_leaf.sum()), "loss": loss.loss(G), "G": G, "merged": None}]
    while not is_leaf[0]:
        internal = ~is_leaf
        cands = np.flatnonzero(internal & is_leaf[np.maximum(left, 0)] & is_leaf[np.maximum(right, 0)])
        after = loss.merge_losses(cands, left, right, value, counts, G)
        best = np.min(after)
        node = int(cands[np.flatnonzero(after == best)[-1]])
        is_leaf[node] = True
        leaves = np.flatnonzero(is_leaf & _reachable(left, right, is_leaf))
        G = counts[:, leaves] @ value[leaves]
        seq.append({"n_leaves": len(leaves), "loss": loss.loss(G), "G": G, "merged": node})
    return seq


def _reachable(left: np.ndarray, right: np.ndarray, is_leaf: np.ndarray) -> np.ndarray:
    """Nodes reachable from the root when the nodes marked in is_leaf are treated as leaves."""
    seen = np.zeros(len(left), dtype=bool)
    stack = [0]
    while stack:
        node = stack.pop()
        seen[node] = True
        if not is_leaf[node]:
            stack += [int(left[node]), int(right[node])]
    return seen


# -------------------------------------------------------------------------------------------------
# the whole fit
# -------------------------------------------------------------------------------------------------


def fit_reward_tree(
    X: Any,
    traj: Any,
    prefs_a: Any,
    prefs_b: Any,
    prefs_p: Any,
    split: str | None = None,
    alpha: float | None = None,
    max_leaves: int | None = None,
    feature_names: Sequence[str] | None = None,
    rng: np.random.Generator | int | None = None,
    return_sign: str = "positive",
    max_iter: int = RETURN_MAX_ITER,
    prune: str | None = None,
    recipe: str = "paper",
    folds: int | None = None,
) -> RewardTree:
    """Fit a reward tree to trajectories and pairwise preferences.

    Args:
        X: [n_steps, F] features, trajectories concatenated (rows of one trajectory contiguous).
        traj: [n_steps] integer trajectory id of each row.
        prefs_a, prefs_b, prefs_p: preferences; p = P(a preferred to b) in [0, 1], 0.5 a tie.
        split: paper recipe: "0-1" (the paper's criterion, default) or "var" (CART variance baseline).
        alpha: paper recipe: size penalty per leaf in pruning, on the scale of the pruning loss (default
            `DEFAULT_ALPHA`: 2.5e-3 on the fractional 0-1 loss, 5e-3 on the cross-entropy).
        max_leaves: growth limit L_max (default 100 for the paper recipe, 30 for jetx's).
        feature_names: F names (default x0, x1, ...).
        rng: generator or seed for the initial g (default seed 0); the fit is deterministic given it.
        return_sign: common sign of the normalised g: "positive", "negative" or "auto" (paper recipe:
            fit both and keep the one with the lower held-out 0-1 loss, see `choose_sign`; jetx recipe:
            the sign of the fitted tree's returns, which that recipe learns rather than assumes).
        max_iter: cap on Adam steps of the paper's return estimation (warns when reached).
        prune: paper recipe: the pruning loss, "0-1" or "ce" (Bradley-Terry cross-entropy of
            sigmoid(dG / mean_T)); default `DEFAULT_PRUNE`: 0-1 for the 0-1 split, ce for var (as the
            authors' baseline ran).
        recipe: "paper" (the paper's four stages, exactly) or "jetx" (jetx's own: Bradley-Terry growth
            with linear leaves, size by cross-validation; see `JETX_RECIPE`).
        folds: jetx recipe: cross-validation folds over the preferences (default 5).

    Returns:
        The RewardTree, with provenance for every leaf and `fit_info` holding g per trajectory, losses,
        the growth (and, for the paper recipe, pruning) history, warnings and timings.

    Raises:
        JetxError: for inputs that break the trajectory-data contract or unknown settings.
    """
    global _fits_in_process
    t_start = time.perf_counter()
    if recipe not in RECIPES:
        raise JetxError(f"recipe must be one of {', '.join(RECIPES)}, got {recipe!r}")
    if return_sign not in SIGNS:
        raise JetxError(f"return_sign must be one of {', '.join(SIGNS)}, got {return_sign!r}")
    if recipe == "jetx":
        given = [name for name, v in (("split", split), ("alpha", alpha), ("prune", prune)) if v is not None]
        if given:
            raise JetxError(f"{', '.join(given)} belong{'s' if len(given) == 1 else ''} to the paper recipe; "
                            "the jetx recipe grows by its own Bradley-Terry criterion")
    elif folds is not None:
        raise JetxError("folds belong to the jetx recipe (the paper recipe prunes with a fixed alpha)")
    split = "0-1" if split is None else split
    if split not in SPLITS:
        raise JetxError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    prune = DEFAULT_PRUNE[split] if prune is None else prune
    if prune not in PRUNES:
        raise JetxError(f"prune must be one of {', '.join(PRUNES)}, got {prune!r}")
    alpha = DEFAULT_ALPHA[prune] if alpha is None else float(alpha)
    if not (np.isfinite(alpha) and alpha >= 0):
        raise JetxError(f"alpha must be a finite number >= 0, got {alpha}")
    max_leaves = (100 if recipe == "paper" else JETX_RECIPE["max_leaves"]) if max_leaves is None else max_leaves
    if not 1 <= int(max_leaves) <= MAX_LEAVES:
        raise JetxError(f"max_leaves must be in 1..{MAX_LEAVES}, got {max_leaves}")
    max_leaves = int(max_leaves)
    X, traj, a, b, p, names = _check_inputs(X, traj, prefs_a, prefs_b, prefs_p, feature_names)
    if folds is not None and not (isinstance(folds, (int, np.integer)) and 2 <= folds <= len(p)):
        raise JetxError(f"folds must be an integer from 2 to the number of preferences ({len(p)}), got {folds}")
    folds = JETX_RECIPE["folds"] if folds is None else int(folds)
    if rng is None or isinstance(rng, (int, np.integer)):
        seed = 0 if rng is None else int(rng)
        rng = np.random.default_rng(seed)
    else:
        seed = None
    notes: list[str] = []

    def warn(msg: str) -> None:
        notes.append(msg)
        warnings.warn(msg, TreeFitWarning, stacklevel=3)

    data = _Data(X, traj, a, b, p)
    if data.n_comp > 1:
        warn(f"the preference graph has {data.n_comp} disconnected parts; returns of different parts are "
             "not comparable, so the tree may order them arbitrarily")
    if recipe == "jetx":
        tree = _fit_jetx(data, names, max_leaves, int(folds), rng, return_sign, warn, notes)
    else:
        sign_info = None
        if return_sign == "auto":
            sign_info = choose_sign(data, names, split, prune, alpha, max_leaves, rng, max_iter)
            return_sign = sign_info["chosen"]
            notes.append(sign_info["message"])
        tree = _fit_paper(data, names, split, prune, alpha, max_leaves, rng, return_sign, max_iter, warn, notes)
        if sign_info is not None:
            tree.fit_info["sign_choice"] = sign_info
    tree.fit_info.update({
        "recipe": recipe,
        "seed": seed,
        "n_steps": int(X.shape[0]),
        "n_trajectories": int(len(data.all_ids)),
        "n_used": int(data.n_traj),
        "unused_traj": data.unused_ids.tolist(),
        "n_preferences": int(len(p)),
        "n_components": int(data.n_comp),
        "warnings": notes,
        "kernel": "numba",
    })
    tree.fit_info["timings"].update(total_s=time.perf_counter() - t_start, first_in_process=_fits_in_process == 0)
    _fits_in_process += 1
    return tree


class _Data:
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

    def subset(self, keep: np.ndarray) -> "_Data":
        """The same trajectories with only the preferences marked in `keep`."""
        return _Data(self.X, self.traj, self.a[keep], self.b[keep], self.p[keep])


# -------------------------------------------------------------------------------------------------
# the paper's recipe
# -------------------------------------------------------------------------------------------------


def _fit_paper(data: _Data, names: list[str], split: str, prune: str, alpha: float, max_leaves: int,
               rng: np.random.Generator, return_sign: str, max_iter: int, warn: Any, notes: list[str]) -> RewardTree:
    """The paper's four stages on prepared data (the body of `fit_reward_tree` for recipe "paper")."""
    n_traj, lengths, ia, ib, p = data.n_traj, data.lengths, data.ia, data.ib, data.p
    step_traj = data.step_traj

    # -- stage 1: return estimation ---------------------------------------------------------------------
    t0 = time.perf_counter()
    g, ret_info = estimate_returns(n_traj, ia, ib, p, lengths, rng, return_sign, max_iter)
    if not ret_info["converged"]:
        warn(f"return estimation stopped at the {max_iter}-step cap before the loss settled "
             f"(last change >= {RETURN_TOL})")
    t_ret = time.perf_counter() - t0

    # -- stage 2 targets and the strict preferences ---------------------------------------------------
    y = (g / lengths)[step_traj]
    strict = p != 0.5
    pa, pb = ia[strict], ib[strict]
    sgn = np.where(p[strict] > 0.5, 1.0, -1.0)
    n_strict = int(strict.sum())
    if n_strict == 0:
        warn("all preferences are ties (p = 0.5): the 0-1 loss is undefined, so the tree stays a single leaf"
             if split == "0-1" else "all preferences are ties (p = 0.5): the 0-1 loss is undefined"
             + (", so pruning has no loss to use" if prune == "0-1" else ""))
    tol = equal_tolerance(float(lengths.max()) * float(np.max(np.abs(y))))
    zero_one = ZeroOneLoss(pa, pb, sgn, tol)
    frac = zero_one.fraction

    # -- stage 3: growth ---------------------------------------------------------------------------------
    t0 = time.perf_counter()
    cap = node_capacity(max_leaves)
    criterion: SplitCriterion = (ZeroOneSplit(zero_one, n_traj, cap) if split == "0-1"
                                 else VarianceSplit(_EQ_REL_TOL * float(np.max(np.abs(y))), cap))
    grower = TreeGrower(data.Xu, step_traj, y, n_traj, max_leaves, criterion)
    growth: list[dict[str, Any]] = []
    mismatches = 0
    while len(grower.leaves) < max_leaves:
        cand = grower.best_split()
        if cand is None:
            break
        expect, node, f, pos = cand
        thr = grower.threshold_at(node, f, pos)
        grower.split(node, f, thr)
        wrong = zero_one.count(grower.G)
        if split == "0-1" and expect != wrong:
            mismatches += 1  # cannot happen unless returns sit exactly at the tolerance edge
        growth.append({"node": int(node), "feature": names[f], "threshold": thr,
                       "n_leaves": len(grower.leaves), "loss_01": frac(wrong)})
    if mismatches:
        notes.append(f"{mismatches} split(s) where the fast and from-scratch 0-1 losses differed")
    t_grow = time.perf_counter() - t0

    # -- stage 4: pruning -------------------------------------------------------------------------------
    t0 = time.perf_counter()
    prune_loss: PruneLoss = zero_one if prune == "0-1" else CrossEntropyLoss(ia, ib, p, float(np.mean(lengths)))
    seq = prune_sequence(grower, prune_loss)
    loss_01 = [s["loss"] if prune == "0-1" else zero_one.loss(s["G"]) for s in seq]
    objective = [s["loss"] + alpha * s["n_leaves"] for s in seq]
    best_obj = min(objective)
    # ties go to the smaller tree: the last (smallest) size reaching the minimum
    keep = max(i for i, o in enumerate(objective) if o == best_obj)
    is_leaf = grower.feature[: grower.n_nodes] < 0
    for s in seq[1 : keep + 1]:
        is_leaf[s["merged"]] = True
    tree = _build_tree(grower, is_leaf, names, data.used_ids, g)
    t_prune = time.perf_counter() - t0

    # -- report ------------------------------------------------------------------------------------------
    rows = np.flatnonzero(data.step_mask)
    final_ids, final_returns = tree.returns(data.X[rows], data.traj[rows])
    final_wrong = zero_one.count(final_returns)
    grown_n = grower.n_nodes
    tree.fit_info = {
        "split": split,
        "prune": prune,
        "alpha": float(alpha),
        "max_leaves": max_leaves,
        "n_ties": int(len(p) - n_strict),
        "n_strict": n_strict,
        "equal_tol": tol,
        "return_estimation": {**ret_info, "traj": data.used_ids.tolist(), "g": g.tolist(),
                              "mean_length": float(np.mean(lengths))},
        "loss_01": frac(final_wrong),
        "loss_01_root": loss_01[-1],
        "loss_01_grown": loss_01[0],
        "n_leaves": int(tree.n_leaves),
        "n_leaves_grown": int(seq[0]["n_leaves"]),
        "growth": growth,
        "pruning": [
            {"n_leaves": s["n_leaves"], "loss_01": l01, "loss": s["loss"], "objective": o,
             "merged": s["merged"],
             "removed": None if s["merged"] is None else
             {"feature": names[int(grower.feature[s["merged"]])],
              "threshold": float(grower.threshold[s["merged"]])}}
            for s, l01, o in zip(seq, loss_01, objective)
        ],
        "pruned_to": int(seq[keep]["n_leaves"]),
        "grown_tree": {
            "feature": grower.feature[:grown_n].tolist(),
            "threshold": [None if not np.isfinite(t) else float(t) for t in grower.threshold[:grown_n]],
            "left": grower.left[:grown_n].tolist(),
            "right": grower.right[:grown_n].tolist(),
        },
        "timings": {"return_s": t_ret, "growth_s": t_grow, "pruning_s": t_prune},
    }
    return tree


SIGN_HELDOUT_SHARE = 0.2
SIGN_MIN_HELDOUT = 10  # fewest strict held-out preferences worth comparing the two signs on


def choose_sign(data: _Data, names: list[str], split: str, prune: str, alpha: float, max_leaves: int,
                rng: np.random.Generator, max_iter: int) -> dict[str, Any]:
    """The common sign of g for the paper recipe, chosen on held-out preferences.

    Both signs are fitted on a random 80% of the preferences (seeded from `rng`) and scored by the
    0-1 loss on the other 20%; the lower wins (a tie goes to the lower training loss, then to
    "positive"). When fewer than `SIGN_MIN_HELDOUT` strict preferences would be held out, both signs
    are fitted on all preferences and compared on that training 0-1 loss instead, and the message says
    so. Returns {chosen, by ("held-out" or "training"), loss {sign: (held-out, training)}, message}.
    """
    k = len(data.p)
    sub_rng = rng.spawn(3)
    perm = sub_rng[0].permutation(k)
    held = np.zeros(k, dtype=bool)
    held[perm[: int(round(SIGN_HELDOUT_SHARE * k))]] = True
    n_held = int(np.sum(held & (data.p != 0.5)))
    by = "held-out" if n_held >= SIGN_MIN_HELDOUT and n_held < int(np.sum(data.p != 0.5)) else "training"
    fit_on = data.subset(~held) if by == "held-out" else data
    losses: dict[str, tuple[float | None, float]] = {}
    for sign, r in zip(SIGNS[:2], sub_rng[1:]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TreeFitWarning)
            tree = _fit_paper(fit_on, names, split, prune, alpha, max_leaves, r, sign, max_iter,
                              lambda msg: None, [])
        ids, G = tree.returns(data.X, data.traj)
        Gi = dict(zip(ids.tolist(), G.tolist()))
        ga = np.array([Gi[int(i)] for i in data.a])
        gb = np.array([Gi[int(i)] for i in data.b])
        heldout = _loss01(ga[held], gb[held], data.p[held]) if by == "held-out" else None
        losses[sign] = (heldout, float(tree.fit_info["loss_01"]))
    order = sorted(SIGNS[:2], key=lambda s: (losses[s][0] if losses[s][0] is not None else 0.0, losses[s][1],
                                             s != "positive"))
    chosen = order[0]
    if by == "held-out":
        message = (f"return sign {chosen}: held-out 0-1 loss {losses[chosen][0]:.4f} against "
                   f"{losses[order[1]][0]:.4f} for {order[1]} ({n_held} held-out strict preferences)")
    else:
        message = (f"return sign {chosen}: too few preferences to hold some out ({n_held} would be), so "
                   f"chosen on the training 0-1 loss, {losses[chosen][1]:.4f} against "
                   f"{losses[order[1]][1]:.4f} for {order[1]}")
    return {"chosen": chosen, "by": by, "n_heldout": n_held,
            "loss": {s: {"heldout": v[0], "training": v[1]} for s, v in losses.items()}, "message": message}


def _loss01(ga: np.ndarray, gb: np.ndarray, p: np.ndarray) -> float:
    """`zero_one_loss`, 0.0 without strict preferences."""
    loss = zero_one_loss(ga, gb, p)
    return 0.0 if loss is None else loss


# -------------------------------------------------------------------------------------------------
# jetx's recipe
# -------------------------------------------------------------------------------------------------


JETX_RECIPE = {
    "max_leaves": 30,   # readable trees
    "folds": 5,         # cross-validation of the number of moves over the preferences
    "ridge": 1e-2,      # L2 on the leaf parameters, added to the mean cross-entropy
    "lam": 1e-3,        # regulariser of the score statistic
    "min_steps": 5,     # fewest training timesteps in a leaf
    "patience": 4,      # a fold stops growing after this many moves without a better held-out loss
    "max_slopes": 5,    # linear terms per leaf (reward = a + b1 x1 + ... + b5 x5, one line)
    # Growth orders cross-validated against each other (same folds); the lower held-out loss wins, ties
    # to the first. "linear_first": a split only once no leaf can take a slope that lowers the loss;
    # "greedy": the split or slope that most lowers it. Additive rewards (Land) generalise better linear
    # first (a split always fits the training pairs better than a slope, and displaces slopes that
    # would generalise); rewards with a threshold or an optimum (Chase's ideal distance) want the splits.
    "orders": ("linear_first", "greedy"),
}
CV_MIN_STRICT_PER_FOLD = 4  # fewer strict preferences per fold than this: too small to cross-validate
RIDGE_RETURNS = 1e-3        # ridge of the jetx recipe's return estimates (provenance only)


def _standardised(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Z, mean, std) with Z = (X - mean) / std per column, 0 where a column is constant."""
    mean = X.mean(axis=0) if len(X) else np.zeros(X.shape[1])
    std = X.std(axis=0) if len(X) else np.zeros(X.shape[1])
    safe = np.where(std > 0, std, 1.0)
    Z = np.where(std > 0, (X - mean) / safe, 0.0)
    return np.ascontiguousarray(Z), mean, std


def _bt_path(data: _Data, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, max_leaves: int, n_moves: int,
             order: str, on_move: Any = None) -> tuple[TreeGrower, BradleyTerryGrowth, list[dict[str, Any]]]:
    """Grow by `BradleyTerryGrowth` on the preferences (ia, ib, p) for at most `n_moves` moves, in growth
    `order` ("linear_first" or "greedy", see `JETX_RECIPE`).

    `on_move(t, crit)` is called after move t (and with t = 0 before any) and may return False to stop.
    """
    Z, _, _ = _standardised(data.Xu)
    cap = node_capacity(max_leaves)
    crit = BradleyTerryGrowth(Z, ia, ib, p, data.n_traj, cap, JETX_RECIPE["ridge"], JETX_RECIPE["lam"],
                              JETX_RECIPE["min_steps"], JETX_RECIPE["max_slopes"])
    grower = TreeGrower(data.Xu, data.step_traj, np.zeros(len(data.Xu)), data.n_traj, max_leaves, crit)
    crit.start(grower)
    moves: list[dict[str, Any]] = []
    if on_move is not None and on_move(0, crit) is False:
        return grower, crit, moves
    for t in range(1, n_moves + 1):
        slope = crit.best_slope(grower)
        split = None if (slope is not None and order == "linear_first") else crit.best_split(grower)
        if split is None and slope is None:
            break
        if slope is None or (split is not None and split[0] >= slope[0]):
            gain, node, f, pos = split
            thr = grower.threshold_at(node, f, pos)
            grower.split(node, f, thr)
            moves.append({"move": "split", "node": int(node), "feature": int(f), "threshold": thr, "gain": gain})
        else:
            gain, node, f = slope
            crit.add_slope(grower, node, f)
            moves.append({"move": "slope", "node": int(node), "feature": int(f), "gain": gain})
        moves[-1].update(n_leaves=len(grower.leaves), loss=crit.loss())
        if on_move is not None and on_move(t, crit) is False:
            break
    return grower, crit, moves


def _cross_validate(data: _Data, max_leaves: int, fold: np.ndarray, order: str) -> dict[str, Any]:
    """The number of moves of growth `order` with the lowest mean held-out 0-1 loss over the folds of the
    preferences (`fold[i]` is preference i's fold).

    Each fold grows on the other folds' preferences (all trajectories stay in the partition, so every
    held-out preference has predicted returns) and records its held-out 0-1 loss after every move; a fold
    stops `patience` moves after its best, and its last loss carries on. Ties go to fewer moves.
    """
    folds = int(fold.max()) + 1
    max_moves = 2 * max_leaves - 1
    curves = np.full((folds, max_moves + 1), np.nan)
    for j in range(folds):
        train, held = fold != j, fold == j
        ha, hb, hp = data.ia[held], data.ib[held], data.p[held]
        best = [np.inf, 0]

        def record(t: int, crit: BradleyTerryGrowth) -> bool:
            loss = _loss01(crit.G[ha], crit.G[hb], hp)
            curves[j, t] = loss
            if loss < best[0]:
                best[0], best[1] = loss, t
            return t - best[1] < JETX_RECIPE["patience"]

        _bt_path(data, data.ia[train], data.ib[train], data.p[train], max_leaves, max_moves, order, record)
        last = curves[j, 0]
        for t in range(max_moves + 1):  # carry the last loss on
            if np.isnan(curves[j, t]):
                curves[j, t] = last
            last = curves[j, t]
    mean = curves.mean(axis=0)
    n_moves = int(np.argmin(mean))
    return {"folds": folds, "order": order, "moves": n_moves, "mean_heldout_loss_01": mean.tolist(),
            "heldout_loss_01": float(mean[n_moves])}


def _bic_moves(moves: list[dict[str, Any]], n_prefs: int) -> int:
    """Moves kept while each one's loss decrease passes the BIC test, gain > log(K) / (2 K)."""
    kept = 0
    for mv in moves:
        if mv["gain"] <= np.log(max(n_prefs, 2)) / (2.0 * n_prefs):
            break
        kept += 1
    return kept


def _fit_jetx(data: _Data, names: list[str], max_leaves: int, folds: int, rng: np.random.Generator,
              return_sign: str, warn: Any, notes: list[str]) -> RewardTree:
    """jetx's recipe (see `JETX_RECIPE` and the module docstring)."""
    strict = data.p != 0.5
    n_strict = int(strict.sum())
    t0 = time.perf_counter()
    if n_strict >= CV_MIN_STRICT_PER_FOLD * folds:
        fold = rng.permutation(len(data.p)) % folds  # the same folds for every growth order
        orders = JETX_RECIPE["orders"]
        # One thread per order: the paths share nothing but read-only data, and their kernels release
        # the GIL, so two cores halve most of the wall time (the result does not depend on the threads).
        with ThreadPoolExecutor(max_workers=min(len(orders), os.cpu_count() or 1)) as pool:
            by_order = list(pool.map(lambda order: _cross_validate(data, max_leaves, fold, order), orders))
        cv = min(by_order, key=lambda c: c["heldout_loss_01"])  # first of equals
        cv = dict(cv, by_order={c["order"]: {"moves": c["moves"], "heldout_loss_01": c["heldout_loss_01"]}
                                for c in by_order})
        order, n_moves = cv["order"], cv["moves"]
        t_cv = time.perf_counter() - t0
        grower, crit, moves = _bt_path(data, data.ia, data.ib, data.p, max_leaves, n_moves, order)
    else:
        order = JETX_RECIPE["orders"][0]  # the smaller commitment: slopes before thresholds
        grower, crit, moves = _bt_path(data, data.ia, data.ib, data.p, max_leaves, 2 * max_leaves - 1, order)
        n_moves = _bic_moves(moves, len(data.p))
        cv = {"folds": folds, "order": order, "moves": n_moves, "fallback": "bic"}
        warn(f"too few strict preferences ({n_strict}) to cross-validate the tree size over {folds} folds "
             f"(at least {CV_MIN_STRICT_PER_FOLD * folds}): moves kept while their loss decrease passes the "
             "BIC test")
        t_cv = time.perf_counter() - t0
        grower, crit, moves = _bt_path(data, data.ia, data.ib, data.p, max_leaves, n_moves, order)
    t_grow = time.perf_counter() - t0 - t_cv

    # -- the tree: per-node rewards on the scale of the paper's (returns with std = mean length) -------
    t0 = time.perf_counter()
    n_nodes = grower.n_nodes
    is_leaf = grower.feature[:n_nodes] < 0
    node_of_step = grower.leaf_of_step
    r = crit.step_rewards(grower, node_of_step)
    G = np.bincount(data.step_traj, weights=r, minlength=data.n_traj)
    mean_T = float(np.mean(data.lengths))
    scale = mean_T / float(np.std(G)) if np.std(G) > 0 else 1.0
    r = r * scale
    X = data.Xu
    _, mu, sd = _standardised(X)
    value = np.zeros(n_nodes)
    slots = crit.f.shape[1]
    lin = LinearLeaves.constant(n_nodes, slots)
    for node in range(n_nodes):
        st, en = int(grower.seg_start[node]), int(grower.seg_end[node])
        steps = grower.order[0, st:en]
        value[node] = float(np.mean(r[steps])) if len(steps) else 0.0
        if not is_leaf[node]:
            continue
        for j in range(slots):
            f = int(crit.f[node, j])
            if f < 0 or crit.b[node, j] == 0.0:
                continue
            x = X[steps, f]
            lin.feature[node, j] = f
            lin.slope[node, j] = float(crit.b[node, j] * scale / sd[f])
            lin.centre[node, j] = float(np.mean(x))
            lin.low[node, j], lin.high[node, j] = float(np.min(x)), float(np.max(x))
    sign = return_sign
    if sign == "auto":
        sign = "negative" if float(np.median(G * scale)) < 0 else "positive"
    g = ridge_returns(data.n_traj, data.ia, data.ib, data.p, data.lengths, sign)
    tree = _build_tree(grower, is_leaf, names, data.used_ids, g, value=value, linear=lin)
    t_build = time.perf_counter() - t0

    rows = np.flatnonzero(data.step_mask)
    _, returns = tree.returns(data.X[rows], data.traj[rows])
    loss_01 = _loss01(returns[data.ia], returns[data.ib], data.p)
    tree.fit_info = {
        "split": "bt",
        "max_leaves": max_leaves,
        "n_ties": int(len(data.p) - n_strict),
        "n_strict": n_strict,
        "return_estimation": {"method": "ridge", "ridge": RIDGE_RETURNS, "sign": sign,
                              "traj": data.used_ids.tolist(), "g": g.tolist(), "mean_length": mean_T},
        "loss_01": loss_01,
        "loss_01_grown": loss_01,
        "loss_bt": crit.loss(),
        "n_leaves": int(tree.n_leaves),
        "n_leaves_grown": int(tree.n_leaves),
        "n_linear": int(np.sum(np.any(lin.feature >= 0, axis=1))),
        "cv": cv,
        "moves": [{**mv, "feature": names[mv["feature"]]} for mv in moves],
        "growth": [{"node": mv["node"], "feature": names[mv["feature"]], "threshold": mv["threshold"],
                    "n_leaves": mv["n_leaves"]} for mv in moves if mv["move"] == "split"],
        "pruning": [],
        "reward_scale": scale,
        "settings": dict(JETX_RECIPE, max_leaves=max_leaves, folds=folds),
        "timings": {"cv_s": t_cv, "growth_s": t_grow, "build_s": t_build},
    }
    return tree


def ridge_returns(n_traj: int, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, lengths: np.ndarray,
                  return_sign: str) -> np.ndarray:
    """Return estimates g of the jetx recipe (for provenance): Bradley-Terry with ridge `RIDGE_RETURNS`
    (unique even on separable labels), normalised like the paper's (common sign, std = mean length)."""
    D = np.zeros((len(ia), n_traj))
    D[np.arange(len(ia)), ia] += 1.0
    D[np.arange(len(ia)), ib] -= 1.0
    g = newton_bt(D, np.ascontiguousarray(p, dtype=np.float64), np.zeros(n_traj), RIDGE_RETURNS, 1e-9, 100)
    std = float(np.std(g))
    if std == 0.0:
        return np.zeros(n_traj)
    shift = g.min() if return_sign == "positive" else g.max()
    return (g - shift) / std * float(np.mean(lengths))


def _build_tree(
    grower: TreeGrower, is_leaf: np.ndarray, names: list[str], used_ids: np.ndarray, g: np.ndarray,
    value: np.ndarray | None = None, linear: LinearLeaves | None = None,
) -> RewardTree:
    """The RewardTree of the grower's tree cut at `is_leaf`, nodes renumbered depth first.

    `value` and `linear` (per growth-time node) default to the grower's mean targets, all constant.
    """
    order: list[int] = []
    stack = [0]
    while stack:
        node = stack.pop()
        order.append(node)
        if not is_leaf[node]:
            stack += [int(grower.right[node]), int(grower.left[node])]  # left popped first
    new_id = {old: i for i, old in enumerate(order)}
    n = len(order)
    feature = np.full(n, -1, dtype=np.int64)
    threshold = np.full(n, np.nan)
    left = np.full(n, -1, dtype=np.int64)
    right = np.full(n, -1, dtype=np.int64)
    value = (grower.value if value is None else value)[order].astype(np.float64)
    lin = None
    if linear is not None:
        lin = LinearLeaves(*(np.asarray(getattr(linear, k))[order] for k in ("feature", "slope", "centre", "low", "high")))
    for old, i in new_id.items():
        if not is_leaf[old]:
            feature[i] = grower.feature[old]
            threshold[i] = grower.threshold[old]
            left[i] = new_id[int(grower.left[old])]
            right[i] = new_id[int(grower.right[old])]
    tree = RewardTree(names, feature, threshold, left, right, value, linear=lin)
    provenance: dict[int, LeafProvenance] = {}
    for old, i in new_id.items():
        if is_leaf[old]:
            c = grower.counts[:, old]
            idx = np.flatnonzero(c > 0)
            provenance[int(tree.leaf_id[i])] = LeafProvenance(
                traj=used_ids[idx].astype(np.int64), n_steps=c[idx].astype(np.int64),
                g=g[idx].astype(np.float64),
            )
    tree.provenance = provenance
    return tree
