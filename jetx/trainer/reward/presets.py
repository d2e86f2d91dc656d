"""Named reward-tree fit settings: the tree models of `jetx train`, sweeps and query strategies.

Each name maps to keyword arguments of `jetx.trainer.reward.fit.fit_reward_tree` (this module imports no
fitting code, so the loop can name models without numba's start-up).
"""

from __future__ import annotations

from typing import Any

TREE_MODELS: dict[str, dict[str, Any]] = {
    "tree": {"recipe": "paper", "split": "0-1"},                         # the paper's 0-1 tree (Table 1)
    "tree-var": {"recipe": "paper", "split": "var"},                     # the authors' variance baseline (CE pruning)
    "tree-var-01": {"recipe": "paper", "split": "var", "prune": "0-1"},  # variance growth, 0-1 pruning
    "tree-jetx": {"recipe": "jetx"},                                     # jetx's own recipe
}


def tree_fit_kwargs(model: str, alpha: float | None = None, max_leaves: int | None = None) -> dict[str, Any]:
    """The `fit_reward_tree` keyword arguments of tree model `model` with an optional alpha and leaf limit
    (alpha is dropped for tree-jetx, whose size is cross-validated)."""
    kwargs = dict(TREE_MODELS[model], max_leaves=max_leaves)
    if kwargs["recipe"] == "paper":
        kwargs["alpha"] = alpha
    return kwargs
