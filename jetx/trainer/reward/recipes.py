"""Reward-tree recipes as data: the paper's and jetx's, each setting with its default and its source.

A recipe is a frozen dataclass, validated when it is made; `jetx.trainer.reward.fit.fit_reward_tree(X,
traj, prefs, recipe)` fits it. `RECIPES` names every recipe jetx offers, under the names of `jetx train
--model` and the sweeps' ``models`` (``tree``, ``tree-var``, ``tree-var-01``, ``tree-jetx``); `jetx fit
--recipe` and `jetx query --recipe` also take the family names ``paper`` (= ``tree``) and ``jetx`` (=
``tree-jetx``). `recipe_for(name, **overrides)` is the one place that turns a name and some options into
a recipe, and refuses an option that does not belong to it, for the command line, `TrainConfig`, the
sweeps, the query strategies and the experts' trees alike.

**One default** (`DEFAULT_RECIPE`): jetx's recipe, readable (at most 2 slopes per leaf, 15 terms) and
above the paper's and the linear model on unseen Follow and Chase flights (docs/reward-trees.md, "A
tree a pilot can read"), for `jetx fit`, `jetx train`, `jetx query` and the Python API; the paper's is
one name away (``paper`` / ``tree``).

This module imports no fitting code, so the loop and the command line can name recipes without numba's
start-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Union

from jetx.errors import JetxError
from jetx.limits import MAX_LEAVES

SIGNS = ("positive", "negative", "auto")
SPLITS = ("0-1", "var")
PRUNES = ("0-1", "ce")
GROWTH_ORDERS = ("linear_first", "greedy")
# Pruning loss of each split when none is given: the paper's 0-1 tree; the authors' variance baseline
# pruned on the Bradley-Terry cross-entropy (original-implementation-facts.md, "Reward tree").
DEFAULT_PRUNE = {"0-1": "0-1", "var": "ce"}
# Size penalty per leaf on each pruning loss: the paper's alpha = 5e-3 was on its code's [0, 2] 0-1 scale,
# 2.5e-3 on jetx's fractional one (original-implementation-facts.md); 5e-3 on the mean cross-entropy
# (nats), as the authors ran their variance baseline.
DEFAULT_ALPHA = {"0-1": 2.5e-3, "ce": 5e-3}


def task_return_sign(task: str | None) -> str:
    """The default common sign of a task's normalised returns: 'negative' for Land, 'positive' else.

    The authors' choice per task (original-implementation-facts.md, "Reward tree": g - max g when the
    task's rewards are all negative, as Land's are). Land's episodes end early at touchdown, so the sign
    decides whether ending early looks good (docs/reward-trees.md, "The return sign").
    """
    return "negative" if task == "land" else "positive"


def _check_max_leaves(value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_LEAVES:
        raise JetxError(f"--max-leaves must be an integer in 1..{MAX_LEAVES}, got {value}")


def _check_sign(value: Any) -> None:
    if value not in SIGNS:
        raise JetxError(f"--sign must be one of {', '.join(SIGNS)}, got {value!r}")


@dataclass(frozen=True)
class PaperRecipe:
    """The paper's four stages, exactly (section "Interpretable Reward Learning with Trees").

    Attributes:
        split: growth criterion: "0-1" (eq. split_criterion, the paper's proposal) or "var" (CART variance
            reduction of the targets g_i / T_i, the authors' earlier method and baseline).
        prune: pruning loss, "0-1" or "ce" (Bradley-Terry cross-entropy of sigmoid(dG / mean_T)); None:
            `DEFAULT_PRUNE` of the split.
        alpha: size penalty per leaf on the pruning loss's scale; None: `DEFAULT_ALPHA` of the loss.
        max_leaves: growth limit L_max (section "Experiments and Results": 100).
        return_sign: common sign of the normalised return estimates g: "positive" (g - min g, the paper's),
            "negative" (g - max g, the authors' choice for all-negative rewards) or "auto" (both fitted on
            80% of the preferences, the lower held-out 0-1 loss kept: jetx's, docs/reward-trees.md).
        max_iter: cap on the full-batch Adam steps of return estimation (the authors' code has none; the
            cap warns when reached).
    """

    family: ClassVar[str] = "paper"

    split: str = "0-1"
    prune: str | None = None
    alpha: float | None = None
    max_leaves: int = 100
    return_sign: str = "positive"
    max_iter: int = 100_000

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise JetxError(f"--split must be one of {', '.join(SPLITS)}, got {self.split!r}")
        if self.prune is not None and self.prune not in PRUNES:
            raise JetxError(f"prune must be one of {', '.join(PRUNES)}, got {self.prune!r}")
        if self.alpha is not None:
            if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)) \
                    or not (math.isfinite(self.alpha) and self.alpha >= 0):
                raise JetxError(f"--alpha must be a finite number >= 0, got {self.alpha}")
            object.__setattr__(self, "alpha", float(self.alpha))
        _check_max_leaves(self.max_leaves)
        _check_sign(self.return_sign)
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise JetxError(f"max_iter must be a positive integer, got {self.max_iter}")

    @property
    def prune_loss(self) -> str:
        """The pruning loss used: `prune`, or the split's default."""
        return DEFAULT_PRUNE[self.split] if self.prune is None else self.prune

    @property
    def leaf_penalty(self) -> float:
        """The alpha used: `alpha`, or the pruning loss's default."""
        return DEFAULT_ALPHA[self.prune_loss] if self.alpha is None else self.alpha


@dataclass(frozen=True)
class JetxRecipe:
    """jetx's recipe: the tree as a model of the preferences (docs/reward-trees.md, "jetx recipe").

    Every default is jetx's own tuning on held-out flights (docs/reward-trees.md, "Held-out protocol and
    results", "What won, what lost" and "A tree a pilot can read"). The defaults make a readable tree:
    at most `max_slopes` = 2 slopes per leaf and `max_terms` = 15 terms in all.

    Attributes:
        max_leaves: leaf limit (readable trees).
        folds: cross-validation folds over the preferences that choose the growth order and the number of
            moves (at most the number of preferences).
        ridge: L2 penalty on the leaf parameters, added to the mean Bradley-Terry cross-entropy.
        lam: regulariser of the split search's score statistic.
        min_steps: fewest training timesteps in a leaf.
        patience: a fold stops growing this many moves after its best held-out loss.
        max_slopes: linear terms per leaf (reward = a + b1 x1 + b2 x2, one line).
        max_terms: budget of the whole tree in terms, splits plus slopes (a split of a leaf with s slopes
            costs 1 + s: both children keep them); growth makes only moves the budget affords, so every
            size cross-validation can pick stays within it. None: no budget.
        slope_swaps: after every move, swap a slope of a full leaf for a better feature while that lowers
            the training loss (`BradleyTerryGrowth.swap_slopes`): with few slopes per leaf, the first
            greedy picks are often not the best pair.
        orders: growth orders cross-validated against each other on the same folds, the lower held-out
            loss winning (ties: the first). "linear_first": a split only once no leaf can take a slope
            that lowers the loss; "greedy": the split or slope that most lowers it. Additive rewards
            (Land's) generalise better linear first; thresholds and optima (Chase's distance) want splits.
        return_sign: sign of the g kept for provenance: "auto" (the sign of the fitted tree's median
            return, which this recipe learns rather than assumes), "positive" or "negative".
    """

    family: ClassVar[str] = "jetx"

    max_leaves: int = 30
    folds: int = 5
    ridge: float = 1e-2
    lam: float = 1e-3
    min_steps: int = 50
    patience: int = 4
    max_slopes: int = 2
    max_terms: int | None = 15
    slope_swaps: bool = True
    orders: tuple[str, ...] = GROWTH_ORDERS
    return_sign: str = "auto"

    def __post_init__(self) -> None:
        _check_max_leaves(self.max_leaves)
        if isinstance(self.folds, bool) or not isinstance(self.folds, int) or self.folds < 2:
            raise JetxError(f"--folds must be an integer >= 2, got {self.folds}")
        for name in ("ridge", "lam"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise JetxError(f"{name} must be a finite number > 0, got {value}")
        for name in ("min_steps", "patience", "max_slopes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise JetxError(f"{name} must be a positive integer, got {value}")
        if self.max_terms is not None and (isinstance(self.max_terms, bool) or not isinstance(self.max_terms, int)
                                           or self.max_terms < 0):
            raise JetxError(f"max_terms must be an integer >= 0 or None, got {self.max_terms}")
        if not isinstance(self.slope_swaps, bool):
            raise JetxError(f"slope_swaps must be true or false, got {self.slope_swaps!r}")
        object.__setattr__(self, "orders", tuple(self.orders))
        if not self.orders or any(o not in GROWTH_ORDERS for o in self.orders):
            raise JetxError(f"orders must be some of {', '.join(GROWTH_ORDERS)}, got {self.orders}")
        _check_sign(self.return_sign)

    def settings(self) -> dict[str, Any]:
        """The growth settings a fit records in `fit_info["settings"]`."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "return_sign"}


TreeRecipe = Union[PaperRecipe, JetxRecipe]

RECIPES: dict[str, TreeRecipe] = {
    "tree": PaperRecipe(),                                 # the paper's 0-1 tree (Table 1)
    "tree-var": PaperRecipe(split="var"),                  # the authors' variance baseline (CE pruning)
    "tree-var-01": PaperRecipe(split="var", prune="0-1"),  # variance growth, 0-1 pruning
    "tree-jetx": JetxRecipe(),                             # jetx's own recipe
}
FAMILY_NAMES = {"paper": "tree", "jetx": "tree-jetx"}  # `jetx fit --recipe` / `jetx query --recipe`
DEFAULT_RECIPE = "tree-jetx"


def recipe_for(name: str = DEFAULT_RECIPE, **overrides: Any) -> TreeRecipe:
    """The recipe `name` (a key of `RECIPES` or `FAMILY_NAMES`) with the given settings replaced.

    Overrides that are None count as not given. JetxError for an unknown name, a setting the recipe does
    not have (e.g. `folds` for the paper's, `alpha` for jetx's) or a bad value.
    """
    key = FAMILY_NAMES.get(name, name)
    if key not in RECIPES:
        names = ", ".join([*FAMILY_NAMES, *RECIPES])
        raise JetxError(f"unknown recipe {name!r}; recipes are: {names}")
    base = RECIPES[key]
    given = {k: v for k, v in overrides.items() if v is not None}
    own = {f.name for f in fields(base)}
    foreign = [k for k in given if k not in own]
    if foreign:
        flags = " and ".join("--" + k.replace("_", "-") for k in foreign)
        others = [r.family for r in RECIPES.values() if r.family != base.family
                  and all(k in {f.name for f in fields(r)} for k in foreign)]
        owner = f"the {others[0]} recipe" if others else "no recipe"
        raise JetxError(f"{flags} belong{'s' if len(foreign) == 1 else ''} to {owner}, not to {name} "
                        f"(the {base.family} recipe)")
    return replace(base, **given) if given else base


def is_tree_model(name: str) -> bool:
    """Whether `name` is a tree recipe's model name (`jetx train --model`)."""
    return name in RECIPES
