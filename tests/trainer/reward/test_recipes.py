"""The recipe registry: names, defaults, overrides that do not belong, and the one default everywhere."""

from __future__ import annotations

import dataclasses

import pytest

from jetx.errors import JetxError
from jetx.trainer.reward.recipes import (
    DEFAULT_RECIPE, FAMILY_NAMES, RECIPES, JetxRecipe, PaperRecipe, recipe_for, task_return_sign,
)


def test_model_names_keep_their_meaning() -> None:
    """Sweeps and results files name these models; each must stay the recipe it was."""
    assert RECIPES["tree"] == PaperRecipe(split="0-1") and RECIPES["tree"].prune_loss == "0-1"
    assert RECIPES["tree"].leaf_penalty == 2.5e-3 and RECIPES["tree"].max_leaves == 100
    assert (RECIPES["tree-var"].split, RECIPES["tree-var"].prune_loss, RECIPES["tree-var"].leaf_penalty) == \
        ("var", "ce", 5e-3)
    assert (RECIPES["tree-var-01"].prune_loss, RECIPES["tree-var-01"].leaf_penalty) == ("0-1", 2.5e-3)
    assert RECIPES["tree-jetx"] == JetxRecipe() and RECIPES["tree-jetx"].max_leaves == 30
    assert recipe_for("paper") is RECIPES["tree"] and recipe_for("jetx") is RECIPES["tree-jetx"]
    assert set(FAMILY_NAMES.values()) <= set(RECIPES)


def test_one_default_is_jetx() -> None:
    from jetx.trainer.loop.config import DEMO, TrainConfig

    assert DEFAULT_RECIPE == "tree-jetx" and recipe_for() == JetxRecipe()
    assert TrainConfig().model == DEFAULT_RECIPE and DEMO.model == DEFAULT_RECIPE
    assert isinstance(TrainConfig().tree_recipe, JetxRecipe)
    assert isinstance(TrainConfig(model="tree").tree_recipe, PaperRecipe)
    # NN runs' query strategies fit the paper's tree, as they always have
    assert TrainConfig(model="nn", alpha=0.01).tree_recipe == PaperRecipe(alpha=0.01)


def test_overrides_replace_settings_and_none_is_not_given() -> None:
    r = recipe_for("paper", split="var", alpha=None, max_leaves=12, return_sign="auto")
    assert r == PaperRecipe(split="var", max_leaves=12, return_sign="auto") and r.prune_loss == "ce"
    assert recipe_for("jetx", folds=3, max_leaves=None).folds == 3
    assert JetxRecipe().settings() == {"max_leaves": 30, "folds": 5, "ridge": 1e-2, "lam": 1e-3, "min_steps": 50,
                                       "patience": 4, "max_slopes": 2, "max_terms": 15, "slope_swaps": True,
                                       "orders": ("linear_first", "greedy")}


@pytest.mark.parametrize("name, overrides, message", [
    ("jetx", {"split": "var"}, "--split belongs to the paper recipe, not to jetx"),
    ("tree-jetx", {"alpha": 0.1, "prune": "ce"}, "--alpha and --prune belong to the paper recipe"),
    ("paper", {"folds": 3}, "--folds belongs to the jetx recipe, not to paper"),
    ("tree", {"colour": 3}, "--colour belongs to no recipe"),
    ("cart", {}, "unknown recipe 'cart'; recipes are: paper, jetx, tree, tree-var, tree-var-01, tree-jetx"),
    ("paper", {"split": "gini"}, "--split must be one of 0-1, var, got 'gini'"),
    ("paper", {"alpha": -1.0}, "--alpha must be a finite number >= 0"),
    ("paper", {"alpha": float("nan")}, "--alpha must be a finite number >= 0"),
    ("jetx", {"max_leaves": 0}, "--max-leaves must be an integer in 1.."),
    ("jetx", {"folds": 1}, "--folds must be an integer >= 2"),
    ("jetx", {"return_sign": "up"}, "--sign must be one of positive, negative, auto, got 'up'"),
    ("jetx", {"orders": ("sideways",)}, "orders must be some of linear_first, greedy"),
])
def test_bad_recipes_are_one_jetx_error(name, overrides, message) -> None:
    with pytest.raises(JetxError, match="^" + message.replace("(", r"\(").replace(".", r"\.")):
        recipe_for(name, **overrides)


def test_recipes_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        RECIPES["tree"].alpha = 1.0  # type: ignore[misc]


def test_train_config_validates_tree_settings_through_the_recipe() -> None:
    from jetx.trainer.loop.config import TrainConfig

    with pytest.raises(JetxError, match="--alpha belongs to the paper recipe, not to tree-jetx"):
        TrainConfig(model="tree-jetx", alpha=0.01)
    with pytest.raises(JetxError, match="--max-leaves must be an integer"):
        TrainConfig(model="tree", max_leaves=0)
    cfg = TrainConfig(task="land", model="tree-var", alpha=0.02, max_leaves=9)
    assert cfg.tree_recipe == PaperRecipe(split="var", alpha=0.02, max_leaves=9, return_sign="negative")


def test_task_return_sign_is_the_one_rule() -> None:
    from jetx.trainer.loop.config import TrainConfig

    assert [task_return_sign(t) for t in ("land", "chase", "follow", None)] == \
        ["negative", "positive", "positive", "positive"]
    assert TrainConfig(task="land").tree_return_sign == "negative"
    assert TrainConfig(task="land", return_sign="positive").tree_return_sign == "positive"
