"""Reward-tree induction from pairwise preferences: the paper's recipe, exact and fast, and jetx's own.

`fit_reward_tree(X, traj, prefs, recipe)` fits a recipe of `jetx.trainer.reward.recipes`: jetx's
(`JetxRecipe`, the default, below), which orders unseen flights better (docs/reward-trees.md, "jetx
recipe"), or the paper's induction, unchanged (`PaperRecipe`). The parts, as in scikit-learn's
`sklearn.tree`: the inputs (`fit_data`), the builder (`builder.TreeGrower`, the splitter, and
`builder.prune_sequence`), the criteria (`jetx.trainer.reward.criteria`) and one module per recipe
(`paper_fit`, `jetx_fit`) that puts them together.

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

**jetx's recipe** (`JetxRecipe`): the tree is a model of the preferences themselves. Leaf rewards are
constants or linear in at most two features of the leaf, all fitted jointly by ridge Bradley-Terry on
the predicted returns; growth (`criteria.bradley_terry`) adds the slope or split that most lowers
that loss, in one of two orders: greedy, or linear first (a split only once no leaf can take a slope
that lowers the loss), among the moves a budget of 15 terms (splits plus slopes) still affords, and
swaps a full leaf's slope for a better feature when that lowers the loss. The order and the number of
moves are chosen by 5-fold cross-validation over the preferences (held-out 0-1 loss; too few
preferences fall back to a BIC test on the linear-first path, with a warning); at most 30 leaves. Rewards are then scaled so the training returns have the
paper's spread (std = mean length). Return estimates g are still computed (ridge Bradley-Terry) for
provenance and explanations only.

Disconnected preference graphs fit with a warning (returns of different components are not comparable).
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.reward.fit_data import FitData, PreferencePairs, TreeFitWarning, check_inputs
from jetx.trainer.reward.jetx_fit import fit_jetx
from jetx.trainer.reward.paper_fit import choose_sign, estimate_returns, fit_paper
from jetx.trainer.reward.recipes import DEFAULT_RECIPE, JetxRecipe, PaperRecipe, TreeRecipe, recipe_for
from jetx.trainer.reward.tree import RewardTree

__all__ = ["PreferencePairs", "TreeFitWarning", "estimate_returns", "fit_reward_tree"]

_fits_in_process = 0  # the first fit of a process also pays numba's start-up (~0.7 s, cache loading)


def fit_reward_tree(
    X: Any,
    traj: Any,
    prefs: Any,
    recipe: TreeRecipe | str = DEFAULT_RECIPE,
    feature_names: Sequence[str] | None = None,
    rng: np.random.Generator | int | None = None,
) -> RewardTree:
    """Fit a reward tree to trajectories and pairwise preferences.

    Args:
        X: [n_steps, F] features, trajectories concatenated (rows of one trajectory contiguous).
        traj: [n_steps] integer trajectory id of each row.
        prefs: the preferences, a `PreferencePairs` (or anything with arrays `a`, `b`, `p`); p = P(a
            preferred to b) in [0, 1], 0.5 a tie.
        recipe: a `PaperRecipe` or `JetxRecipe`, or a name of `jetx.trainer.reward.recipes.RECIPES`
            (default jetx's; build one with options by `recipe_for`).
        feature_names: F names (default x0, x1, ...).
        rng: generator or seed for the fit's random draws (default seed 0); the fit is deterministic
            given it.

    Returns:
        The RewardTree, with provenance for every leaf and `fit_info` holding g per trajectory, losses,
        the growth (and, for the paper recipe, pruning) history, warnings and timings.

    Raises:
        JetxError: for inputs that break the trajectory-data contract or a bad recipe.
    """
    global _fits_in_process
    t_start = time.perf_counter()
    if isinstance(recipe, str):
        recipe = recipe_for(recipe)
    if not isinstance(recipe, (PaperRecipe, JetxRecipe)):
        raise JetxError(f"recipe must be a PaperRecipe, a JetxRecipe or a recipe name, got {recipe!r}")
    X, traj, a, b, p, names = check_inputs(X, traj, prefs.a, prefs.b, prefs.p, feature_names)
    # A chosen number of folds must fit the preferences; the default one falls back to the BIC test on
    # graphs too small to cross-validate (`jetx_fit`).
    if isinstance(recipe, JetxRecipe) and recipe.folds != JetxRecipe.folds and recipe.folds > len(p):
        raise JetxError(f"folds must be an integer from 2 to the number of preferences ({len(p)}), "
                        f"got {recipe.folds}")
    if rng is None or isinstance(rng, (int, np.integer)):
        seed: int | None = 0 if rng is None else int(rng)
        rng = np.random.default_rng(seed)
    else:
        seed = None
    notes: list[str] = []

    def warn(msg: str) -> None:
        notes.append(msg)
        warnings.warn(msg, TreeFitWarning, stacklevel=4)

    data = FitData(X, traj, a, b, p)
    if data.n_comp > 1:
        warn(f"the preference graph has {data.n_comp} disconnected parts; returns of different parts are "
             "not comparable, so the tree may order them arbitrarily")
    if isinstance(recipe, JetxRecipe):
        tree = fit_jetx(data, names, recipe, rng, warn)
    else:
        tree = _fit_paper_signed(data, names, recipe, rng, warn, notes)
    tree.fit_info.update({
        "recipe": recipe.family,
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


def _fit_paper_signed(data: FitData, names: list[str], recipe: PaperRecipe, rng: np.random.Generator,
                      warn: Any, notes: list[str]) -> RewardTree:
    """The paper's recipe, its return sign first chosen on held-out preferences when it is "auto"."""
    if recipe.return_sign != "auto":
        return fit_paper(data, names, recipe, rng, recipe.return_sign, warn, notes)
    sign_info = choose_sign(data, names, recipe, rng)
    notes.append(sign_info["message"])
    tree = fit_paper(data, names, recipe, rng, sign_info["chosen"], warn, notes)
    tree.fit_info["sign_choice"] = sign_info
    return tree
