"""The paper's recipe: return estimation, 0-1 (or variance) growth, pruning, and the return-sign choice.

Section "Interpretable Reward Learning with Trees" (Bewley et al.), with the authors' choices where the
paper is silent (original-implementation-facts.md); the stages are described in
`jetx.trainer.reward.fit`'s docstring and the settings in `jetx.trainer.reward.recipes.PaperRecipe`.
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Callable

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.reward import kernels as K
from jetx.trainer.reward.builder import TreeGrower, build_tree, node_capacity, prune_sequence
from jetx.trainer.reward.criteria.base import EQ_REL_TOL, PruneLoss, SplitCriterion, equal_tolerance
from jetx.trainer.reward.criteria.cross_entropy import CrossEntropyLoss
from jetx.trainer.reward.criteria.variance import VarianceSplit
from jetx.trainer.reward.criteria.zero_one import ZeroOneLoss, ZeroOneSplit
from jetx.trainer.reward.fit_data import FitData, TreeFitWarning, loss_01
from jetx.trainer.reward.recipes import PaperRecipe
from jetx.trainer.reward.tree import RewardTree

# Return estimation (original-implementation-facts.md, "Reward tree"): full-batch Adam at this learning
# rate until the mean cross-entropy changes by less than RETURN_TOL between steps.
RETURN_LR = 0.1
RETURN_TOL = 1e-5
RETURN_MAX_ITER = PaperRecipe.max_iter
SIGN_HELDOUT_SHARE = 0.2
SIGN_MIN_HELDOUT = 10  # fewest strict held-out preferences worth comparing the two signs on

Warn = Callable[[str], None]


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



def fit_paper(data: FitData, names: list[str], recipe: PaperRecipe, rng: np.random.Generator, return_sign: str,
              warn: Warn, notes: list[str]) -> RewardTree:
    """The paper's four stages on prepared data with a given (not "auto") return sign."""
    lengths, ia, ib, p = data.lengths, data.ia, data.ib, data.p
    split, prune = recipe.split, recipe.prune_loss

    # -- stage 1: return estimation ---------------------------------------------------------------------
    t0 = time.perf_counter()
    g, ret_info = estimate_returns(data.n_traj, ia, ib, p, lengths, rng, return_sign, recipe.max_iter)
    if not ret_info["converged"]:
        warn(f"return estimation stopped at the {recipe.max_iter}-step cap before the loss settled "
             f"(last change >= {RETURN_TOL})")
    t_ret = time.perf_counter() - t0

    # -- stage 2 targets and the strict preferences ---------------------------------------------------
    y = (g / lengths)[data.step_traj]
    strict = p != 0.5
    n_strict = int(strict.sum())
    if n_strict == 0:
        warn("all preferences are ties (p = 0.5): the 0-1 loss is undefined, so the tree stays a single leaf"
             if split == "0-1" else "all preferences are ties (p = 0.5): the 0-1 loss is undefined"
             + (", so pruning has no loss to use" if prune == "0-1" else ""))
    tol = equal_tolerance(float(lengths.max()) * float(np.max(np.abs(y))))
    zero_one = ZeroOneLoss(ia[strict], ib[strict], np.where(p[strict] > 0.5, 1.0, -1.0), tol)

    # -- stage 3: growth ---------------------------------------------------------------------------------
    t0 = time.perf_counter()
    cap = node_capacity(recipe.max_leaves)
    criterion: SplitCriterion = (ZeroOneSplit(zero_one, data.n_traj, cap) if split == "0-1"
                                 else VarianceSplit(EQ_REL_TOL * float(np.max(np.abs(y))), cap))
    grower = TreeGrower(data.Xu, data.step_traj, y, data.n_traj, recipe.max_leaves, criterion)
    growth = _grow(grower, zero_one, split == "0-1", names, notes)
    t_grow = time.perf_counter() - t0

    # -- stage 4: pruning -------------------------------------------------------------------------------
    t0 = time.perf_counter()
    prune_loss: PruneLoss = zero_one if prune == "0-1" else CrossEntropyLoss(ia, ib, p, float(np.mean(lengths)))
    seq = prune_sequence(grower, prune_loss)
    loss_01s = [s["loss"] if prune == "0-1" else zero_one.loss(s["G"]) for s in seq]
    objective = [s["loss"] + recipe.leaf_penalty * s["n_leaves"] for s in seq]
    best_obj = min(objective)
    # ties go to the smaller tree: the last (smallest) size reaching the minimum
    keep = max(i for i, o in enumerate(objective) if o == best_obj)
    is_leaf = grower.feature[: grower.n_nodes] < 0
    for s in seq[1 : keep + 1]:
        is_leaf[s["merged"]] = True
    tree = build_tree(grower, is_leaf, names, data.used_ids, g)
    t_prune = time.perf_counter() - t0

    rows = np.flatnonzero(data.step_mask)
    _, final_returns = tree.returns(data.X[rows], data.traj[rows])
    tree.fit_info = {
        "split": split, "prune": prune, "alpha": float(recipe.leaf_penalty), "max_leaves": recipe.max_leaves,
        "n_ties": int(len(p) - n_strict), "n_strict": n_strict, "equal_tol": tol,
        "return_estimation": {**ret_info, "traj": data.used_ids.tolist(), "g": g.tolist(),
                              "mean_length": float(np.mean(lengths))},
        "loss_01": zero_one.fraction(zero_one.count(final_returns)),
        "loss_01_root": loss_01s[-1],
        "loss_01_grown": loss_01s[0],
        "n_leaves": int(tree.n_leaves),
        "n_leaves_grown": int(seq[0]["n_leaves"]),
        "growth": growth,
        **_pruning_record(grower, names, seq, loss_01s, objective, keep),
        "timings": {"return_s": t_ret, "growth_s": t_grow, "pruning_s": t_prune},
    }
    return tree


def _grow(grower: TreeGrower, zero_one: ZeroOneLoss, check: bool, names: list[str],
          notes: list[str]) -> list[dict[str, Any]]:
    """Grow until the criterion stops or the leaf limit; one record per split. `check`: compare each
    split's expected wrong count with a from-scratch count (the 0-1 criterion's exactness)."""
    growth: list[dict[str, Any]] = []
    mismatches = 0
    while len(grower.leaves) < grower.max_leaves:
        cand = grower.best_split()
        if cand is None:
            break
        expect, node, f, pos = cand
        thr = grower.threshold_at(node, f, pos)
        grower.split(node, f, thr)
        wrong = zero_one.count(grower.G)
        if check and expect != wrong:
            mismatches += 1  # cannot happen unless returns sit exactly at the tolerance edge
        growth.append({"node": int(node), "feature": names[f], "threshold": thr,
                       "n_leaves": len(grower.leaves), "loss_01": zero_one.fraction(wrong)})
    if mismatches:
        notes.append(f"{mismatches} split(s) where the fast and from-scratch 0-1 losses differed")
    return growth


def _pruning_record(grower: TreeGrower, names: list[str], seq: list[dict[str, Any]], loss_01s: list[float],
                    objective: list[float], keep: int) -> dict[str, Any]:
    """fit_info's "pruning" (one entry per size), "pruned_to" and "grown_tree" (the unpruned arrays)."""
    grown_n = grower.n_nodes
    return {
        "pruning": [
            {"n_leaves": s["n_leaves"], "loss_01": l01, "loss": s["loss"], "objective": o,
             "merged": s["merged"],
             "removed": None if s["merged"] is None else
             {"feature": names[int(grower.feature[s["merged"]])],
              "threshold": float(grower.threshold[s["merged"]])}}
            for s, l01, o in zip(seq, loss_01s, objective)
        ],
        "pruned_to": int(seq[keep]["n_leaves"]),
        "grown_tree": {
            "feature": grower.feature[:grown_n].tolist(),
            "threshold": [None if not np.isfinite(t) else float(t) for t in grower.threshold[:grown_n]],
            "left": grower.left[:grown_n].tolist(),
            "right": grower.right[:grown_n].tolist(),
        },
    }


def choose_sign(data: FitData, names: list[str], recipe: PaperRecipe, rng: np.random.Generator) -> dict[str, Any]:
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
    signs = ("positive", "negative")
    for sign, r in zip(signs, sub_rng[1:]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TreeFitWarning)
            tree = fit_paper(fit_on, names, recipe, r, sign, lambda msg: None, [])
        ids, G = tree.returns(data.X, data.traj)
        Gi = dict(zip(ids.tolist(), G.tolist()))
        ga = np.array([Gi[int(i)] for i in data.a])
        gb = np.array([Gi[int(i)] for i in data.b])
        heldout = loss_01(ga[held], gb[held], data.p[held]) if by == "held-out" else None
        losses[sign] = (heldout, float(tree.fit_info["loss_01"]))
    order = sorted(signs, key=lambda s: (losses[s][0] if losses[s][0] is not None else 0.0, losses[s][1],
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
