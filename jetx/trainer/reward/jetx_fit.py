"""jetx's recipe: Bradley-Terry growth with linear leaves, size and order chosen by cross-validation.

The tree is a model of the preferences themselves (`jetx.trainer.reward.fit`'s docstring; settings in
`jetx.trainer.reward.recipes.JetxRecipe`; docs/reward-trees.md, "jetx recipe").
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

import numpy as np

from jetx.trainer.reward.builder import TreeGrower, build_tree, node_capacity
from jetx.trainer.reward.criteria.bradley_terry import BradleyTerryGrowth, newton_bt
from jetx.trainer.reward.fit_data import FitData, loss_01
from jetx.trainer.reward.recipes import JetxRecipe
from jetx.trainer.reward.tree import LinearLeaves, RewardTree

CV_MIN_STRICT_PER_FOLD = 4  # fewer strict preferences per fold than this: too small to cross-validate
RIDGE_RETURNS = 1e-3        # ridge of the jetx recipe's return estimates (provenance only)

Path = tuple[TreeGrower, BradleyTerryGrowth, list[dict[str, Any]]]


def _standardised(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Z, mean, std) with Z = (X - mean) / std per column, 0 where a column is constant."""
    mean = X.mean(axis=0) if len(X) else np.zeros(X.shape[1])
    std = X.std(axis=0) if len(X) else np.zeros(X.shape[1])
    safe = np.where(std > 0, std, 1.0)
    Z = np.where(std > 0, (X - mean) / safe, 0.0)
    return np.ascontiguousarray(Z), mean, std


def _bt_path(data: FitData, recipe: JetxRecipe, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, n_moves: int,
             order: str, on_move: Callable[[int, BradleyTerryGrowth], bool] | None = None) -> Path:
    """Grow by `BradleyTerryGrowth` on the preferences (ia, ib, p) for at most `n_moves` moves, in growth
    `order` ("linear_first" or "greedy", see `JetxRecipe.orders`), within the recipe's term budget.

    Each move adds terms (a slope one, a split one plus the slopes its leaf hands on to the second child);
    only moves the budget still affords are considered, and growth ends when none is left.
    `on_move(t, crit)` is called after move t (and with t = 0 before any) and may return False to stop.
    """
    Z, _, _ = _standardised(data.Xu)
    cap = node_capacity(recipe.max_leaves)
    crit = BradleyTerryGrowth(Z, ia, ib, p, data.n_traj, cap, recipe.ridge, recipe.lam, recipe.min_steps,
                              recipe.max_slopes)
    grower = TreeGrower(data.Xu, data.step_traj, np.zeros(len(data.Xu)), data.n_traj, recipe.max_leaves, crit)
    crit.start(grower)
    moves: list[dict[str, Any]] = []
    if on_move is not None and on_move(0, crit) is False:
        return grower, crit, moves
    terms = 0
    for t in range(1, n_moves + 1):
        left = np.inf if recipe.max_terms is None else recipe.max_terms - terms
        slope = crit.best_slope(grower) if left >= 1 else None
        affordable = [n for n in grower.leaves if 1 + crit.n_slopes(n) <= left]
        split = None if (slope is not None and order == "linear_first") else crit.best_split(grower, affordable)
        if split is None and slope is None:
            break
        if slope is None or (split is not None and split[0] >= slope[0]):
            gain, node, f, pos = split
            terms += 1 + crit.n_slopes(node)
            thr = grower.threshold_at(node, f, pos)
            grower.split(node, f, thr)
            moves.append({"move": "split", "node": int(node), "feature": int(f), "threshold": thr, "gain": gain})
        else:
            gain, node, f = slope
            terms += 1
            crit.add_slope(grower, node, f)
            moves.append({"move": "slope", "node": int(node), "feature": int(f), "gain": gain})
        swaps = crit.swap_slopes(grower) if recipe.slope_swaps else 0
        moves[-1].update(n_leaves=len(grower.leaves), loss=crit.loss(), terms=terms, swaps=swaps)
        if on_move is not None and on_move(t, crit) is False:
            break
    return grower, crit, moves


def _max_moves(recipe: JetxRecipe) -> int:
    """The most moves a path can make: every split adds a leaf, and every move at least one term."""
    most = 2 * recipe.max_leaves - 1
    return most if recipe.max_terms is None else min(most, recipe.max_terms)


def _cross_validate(data: FitData, recipe: JetxRecipe, fold: np.ndarray, order: str) -> dict[str, Any]:
    """The number of moves of growth `order` with the lowest mean held-out 0-1 loss over the folds of the
    preferences (`fold[i]` is preference i's fold).

    Each fold grows on the other folds' preferences (all trajectories stay in the partition, so every
    held-out preference has predicted returns) and records its held-out 0-1 loss after every move; a fold
    stops `patience` moves after its best, and its last loss carries on. Ties go to fewer moves.
    """
    folds = int(fold.max()) + 1
    max_moves = _max_moves(recipe)
    curves = np.full((folds, max_moves + 1), np.nan)
    for j in range(folds):
        train, held = fold != j, fold == j
        ha, hb, hp = data.ia[held], data.ib[held], data.p[held]
        best = [np.inf, 0]

        def record(t: int, crit: BradleyTerryGrowth) -> bool:
            loss = loss_01(crit.G[ha], crit.G[hb], hp)
            curves[j, t] = loss
            if loss < best[0]:
                best[0], best[1] = loss, t
            return t - best[1] < recipe.patience

        _bt_path(data, recipe, data.ia[train], data.ib[train], data.p[train], max_moves, order, record)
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


def _grow_chosen(data: FitData, recipe: JetxRecipe, rng: np.random.Generator,
                 warn: Callable[[str], None]) -> tuple[Path, dict[str, Any], float]:
    """The growth path of the cross-validated order and size (or, with too few preferences, the BIC's);
    returns (path, the choice for fit_info["cv"], seconds spent choosing)."""
    folds = recipe.folds
    n_strict = int(np.sum(data.p != 0.5))
    all_moves = _max_moves(recipe)
    t0 = time.perf_counter()
    if n_strict >= CV_MIN_STRICT_PER_FOLD * folds:
        fold = rng.permutation(len(data.p)) % folds  # the same folds for every growth order
        # One thread per order: the paths share nothing but read-only data, and their kernels release
        # the GIL, so two cores halve most of the wall time (the result does not depend on the threads).
        with ThreadPoolExecutor(max_workers=min(len(recipe.orders), os.cpu_count() or 1)) as pool:
            by_order = list(pool.map(lambda order: _cross_validate(data, recipe, fold, order), recipe.orders))
        cv = min(by_order, key=lambda c: c["heldout_loss_01"])  # first of equals
        cv = dict(cv, by_order={c["order"]: {"moves": c["moves"], "heldout_loss_01": c["heldout_loss_01"]}
                                for c in by_order})
        order, n_moves = cv["order"], cv["moves"]
    else:
        order = recipe.orders[0]  # the smaller commitment: slopes before thresholds
        _, _, moves = _bt_path(data, recipe, data.ia, data.ib, data.p, all_moves, order)
        n_moves = _bic_moves(moves, len(data.p))
        cv = {"folds": folds, "order": order, "moves": n_moves, "fallback": "bic"}
        warn(f"too few strict preferences ({n_strict}) to cross-validate the tree size over {folds} folds "
             f"(at least {CV_MIN_STRICT_PER_FOLD * folds}): moves kept while their loss decrease passes the "
             "BIC test")
    t_cv = time.perf_counter() - t0
    return _bt_path(data, recipe, data.ia, data.ib, data.p, n_moves, order), cv, t_cv


def _leaf_rewards(data: FitData, grower: TreeGrower,
                  crit: BradleyTerryGrowth) -> tuple[np.ndarray, LinearLeaves, np.ndarray, float]:
    """Per-node rewards on the scale of the paper's (training returns with std = mean length): (value,
    linear leaves in the features' own units, training returns G before scaling, scale)."""
    n_nodes = grower.n_nodes
    is_leaf = grower.feature[:n_nodes] < 0
    r = crit.step_rewards(grower, grower.leaf_of_step)
    G = np.bincount(data.step_traj, weights=r, minlength=data.n_traj)
    scale = float(np.mean(data.lengths)) / float(np.std(G)) if np.std(G) > 0 else 1.0
    r = r * scale
    X = data.Xu
    _, _, sd = _standardised(X)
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
    return value, lin, G, scale


def fit_jetx(data: FitData, names: list[str], recipe: JetxRecipe, rng: np.random.Generator,
             warn: Callable[[str], None]) -> RewardTree:
    """jetx's recipe on prepared data (see `JetxRecipe` and `jetx.trainer.reward.fit`'s docstring)."""
    n_strict = int(np.sum(data.p != 0.5))
    t0 = time.perf_counter()
    (grower, crit, moves), cv, t_cv = _grow_chosen(data, recipe, rng, warn)
    t_grow = time.perf_counter() - t0 - t_cv

    t0 = time.perf_counter()
    value, lin, G, scale = _leaf_rewards(data, grower, crit)
    sign = recipe.return_sign
    if sign == "auto":
        sign = "negative" if float(np.median(G * scale)) < 0 else "positive"
    g = ridge_returns(data.n_traj, data.ia, data.ib, data.p, data.lengths, sign)
    is_leaf = grower.feature[: grower.n_nodes] < 0
    tree = build_tree(grower, is_leaf, names, data.used_ids, g, value=value, linear=lin)
    t_build = time.perf_counter() - t0

    rows = np.flatnonzero(data.step_mask)
    _, returns = tree.returns(data.X[rows], data.traj[rows])
    loss = loss_01(returns[data.ia], returns[data.ib], data.p)
    tree.fit_info = {
        "split": "bt",
        "max_leaves": recipe.max_leaves,
        "n_ties": int(len(data.p) - n_strict),
        "n_strict": n_strict,
        "return_estimation": {"method": "ridge", "ridge": RIDGE_RETURNS, "sign": sign,
                              "traj": data.used_ids.tolist(), "g": g.tolist(),
                              "mean_length": float(np.mean(data.lengths))},
        "loss_01": loss,
        "loss_01_grown": loss,
        "loss_bt": crit.loss(),
        "n_leaves": int(tree.n_leaves),
        "n_leaves_grown": int(tree.n_leaves),
        "n_linear": int(np.sum(np.any(lin.feature >= 0, axis=1))),
        "n_terms": tree.n_terms,
        "cv": cv,
        "moves": [{**mv, "feature": names[mv["feature"]]} for mv in moves],
        "growth": [{"node": mv["node"], "feature": names[mv["feature"]], "threshold": mv["threshold"],
                    "n_leaves": mv["n_leaves"]} for mv in moves if mv["move"] == "split"],
        "pruning": [],
        "reward_scale": scale,
        "settings": recipe.settings(),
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
