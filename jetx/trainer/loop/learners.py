"""The reward learners of `jetx train --model`, one entry each: how a model starts, refits and is stored.

The online loop (`jetx.trainer.loop.online`) and `jetx eval` (`jetx.trainer.loop.evaluate`) ask
`learner_for(cfg.model)` instead of branching on the model's name. Every tree recipe of
`jetx.trainer.reward.recipes.RECIPES` is a `TreeLearner` (regrown from one leaf on the whole graph at every
update, stored as tree JSON); ``nn`` is the paper's NN baseline (100 more Adam steps per update, never
reset; stored as weights, with its optimiser state for resuming); ``oracle`` learns nothing (PETS plans on
the true reward: the ORR = 0 reference).
"""

from __future__ import annotations

import warnings
from typing import Any, Protocol

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.loop.store import RunStore
from jetx.trainer.reward.recipes import RECIPES, TreeRecipe
from jetx.trainer.reward.tree import RewardTree


class RunSettings(Protocol):
    """What a learner reads of a run's settings (`jetx.trainer.loop.config.TrainConfig`)."""

    task: str
    seed: int
    nn_inputs: str

    @property
    def tree_return_sign(self) -> str: ...

    @property
    def tree_recipe(self) -> TreeRecipe: ...


class RewardLearner(Protocol):
    """One kind of reward model the loop can learn.

    Attributes:
        name: the model name (`TrainConfig.model`).
        policy: the PETS policy that flies with it (`jetx.trainer.pets.policies.make_policy`): 'learnt'
            (plans on the model) or 'oracle' (plans on the task's oracle reward).
        fits_likelihood: whether the model is fitted to the Bradley-Terry likelihood of the preferences
            (then its negative log-likelihood is a metric of every update).
    """

    name: str
    policy: str
    fits_likelihood: bool

    def initial_model(self, cfg: RunSettings) -> Any:
        """The reward model before any preference."""
        ...

    def refit(self, cfg: RunSettings, model: Any, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray,
              p: np.ndarray, rng: np.random.Generator) -> tuple[Any, dict[str, Any]]:
        """(the model after an update on all preferences so far, the update's fit details)."""
        ...

    def as_tree(self, model: Any) -> RewardTree | None:
        """The model as a reward tree (leaf ids, sizes, query strategies), or None if it is not one."""
        ...

    def blob(self, model: Any) -> bytes | None:
        """The model's stored form in an update when it is not a tree (weights), else None."""
        ...

    def save_state(self, store: RunStore, model: Any, episode: int) -> None:
        """Keep what resuming needs beyond the update itself (inside the episode's transaction)."""
        ...

    def resume_model(self, store: RunStore, cfg: RunSettings) -> Any:
        """The model of the store's latest update, ready to continue learning."""
        ...

    def load_model(self, store: RunStore, update: int | None, cfg: RunSettings) -> Any:
        """The model of an update (default the last), for evaluation."""
        ...


class TreeLearner:
    """A reward tree of one recipe, regrown from a single leaf on the whole graph at every update
    (paper section "Iterated Policy and Reward Learning": growing from the current tree locked in poor
    solutions)."""

    policy = "learnt"
    fits_likelihood = False

    def __init__(self, name: str) -> None:
        self.name = name

    def initial_model(self, cfg: RunSettings) -> RewardTree:
        from jetx.trainer.flight.features import FEATURE_NAMES

        return RewardTree.single_leaf(FEATURE_NAMES, 0.0)

    def refit(self, cfg: RunSettings, model: Any, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray,
              p: np.ndarray, rng: np.random.Generator) -> tuple[RewardTree, dict[str, Any]]:
        tree = fit_tree(cfg.tree_recipe, X, traj, a, b, p, rng)
        return tree, {k: tree.fit_info.get(k) for k in ("n_leaves_grown", "loss_01_grown", "n_used",
                                                        "n_components", "timings")}

    def as_tree(self, model: Any) -> RewardTree:
        return model

    def blob(self, model: Any) -> None:
        return None

    def save_state(self, store: RunStore, model: Any, episode: int) -> None:
        return None  # the update's tree is all there is

    def resume_model(self, store: RunStore, cfg: RunSettings) -> RewardTree:
        return store.reward_tree()

    def load_model(self, store: RunStore, update: int | None, cfg: RunSettings) -> RewardTree:
        return store.reward_tree(store.update(update).number)


def fit_tree(recipe: TreeRecipe, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray,
             rng: np.random.Generator) -> RewardTree:
    """A reward tree of `recipe` on the whole graph (a one-leaf tree without preferences); the fit's
    notes stay in its fit_info (early graphs are small and may be disconnected)."""
    from jetx.trainer.flight.features import FEATURE_NAMES

    if a.shape[0] == 0:
        return RewardTree.single_leaf(FEATURE_NAMES, 0.0)
    from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        return fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe, feature_names=FEATURE_NAMES, rng=rng)


class NNLearner:
    """The paper's NN baseline: 100 more Adam steps per update, never reset (`jetx.trainer.reward.nn`)."""

    name = "nn"
    policy = "learnt"
    fits_likelihood = True

    def initial_model(self, cfg: RunSettings) -> Any:
        from jetx.trainer.flight.features import FEATURE_NAMES
        from jetx.trainer.reward.nn import NNConfig, NNRewardModel

        return NNRewardModel(FEATURE_NAMES, seed=cfg.seed, config=NNConfig(input_scaling=cfg.nn_inputs),
                             output_sign=cfg.tree_return_sign)

    def refit(self, cfg: RunSettings, model: Any, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray,
              p: np.ndarray, rng: np.random.Generator) -> tuple[Any, dict[str, Any]]:
        return model, model.update(X, traj, a, b, p, rng)  # updated in place

    def as_tree(self, model: Any) -> None:
        return None

    def blob(self, model: Any) -> bytes:
        return model.to_bytes(optimizer=False)

    def save_state(self, store: RunStore, model: Any, episode: int) -> None:
        store.put_artifact("nn_state", model.to_bytes(optimizer=True), {"update": episode, "episode": episode})

    def resume_model(self, store: RunStore, cfg: RunSettings) -> Any:
        from jetx.trainer.reward.nn import NNRewardModel

        n = store.n_updates
        state = store.artifact("nn_state")
        if state is None or int(state[1].get("update", -1)) != n:
            raise JetxError(f"{store.path}: the NN state does not match update {n}; the run store is damaged")
        return NNRewardModel.from_bytes(state[0], source=f"{store.path} NN state")

    def load_model(self, store: RunStore, update: int | None, cfg: RunSettings) -> Any:
        from jetx.trainer.reward.nn import NNRewardModel

        up = store.update(update)
        if up.model_blob is None:
            raise JetxError(f"{store.path}: update {up.number} holds no NN weights")
        return NNRewardModel.from_bytes(up.model_blob, source=f"{store.path} update {up.number}")


class OracleLearner:
    """No learning: PETS plans on the task's oracle reward (the ORR = 0 reference)."""

    name = "oracle"
    policy = "oracle"
    fits_likelihood = False

    def initial_model(self, cfg: RunSettings) -> Any:
        from jetx.trainer.reward.models import OracleReward

        return OracleReward(cfg.task)

    def refit(self, cfg: RunSettings, model: Any, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray,
              p: np.ndarray, rng: np.random.Generator) -> tuple[Any, dict[str, Any]]:
        return model, {}

    def as_tree(self, model: Any) -> None:
        return None

    def blob(self, model: Any) -> None:
        return None

    def save_state(self, store: RunStore, model: Any, episode: int) -> None:
        return None

    def resume_model(self, store: RunStore, cfg: RunSettings) -> Any:
        return self.initial_model(cfg)

    def load_model(self, store: RunStore, update: int | None, cfg: RunSettings) -> Any:
        return self.initial_model(cfg)


LEARNERS: dict[str, RewardLearner] = {**{name: TreeLearner(name) for name in RECIPES},
                                      "nn": NNLearner(), "oracle": OracleLearner()}


def learner_for(model: str) -> RewardLearner:
    """The learner of model name `model`; JetxError naming the models for an unknown one."""
    if model not in LEARNERS:
        raise JetxError(f"unknown model {model!r}; models are: {', '.join(LEARNERS)}")
    return LEARNERS[model]
