"""The reward-learner registry: one learner per model name, and a tree-jetx run through all of it."""

from __future__ import annotations

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.loop.config import MODELS, TrainConfig, load_config
from jetx.trainer.loop.learners import LEARNERS, NNLearner, OracleLearner, TreeLearner, learner_for
from jetx.trainer.reward.recipes import RECIPES
from jetx.trainer.reward.tree import RewardTree

from cheap_loop import CHEAP


def test_every_model_has_one_learner() -> None:
    assert MODELS == tuple(LEARNERS) and set(RECIPES) < set(MODELS)
    assert all(isinstance(learner_for(name), TreeLearner) for name in RECIPES)
    assert isinstance(learner_for("nn"), NNLearner) and isinstance(learner_for("oracle"), OracleLearner)
    assert [learner_for(m).fits_likelihood for m in ("tree", "nn", "oracle")] == [False, True, False]
    assert [learner_for(m).policy for m in ("tree-jetx", "nn", "oracle")] == ["learnt", "learnt", "oracle"]
    with pytest.raises(JetxError, match="unknown model 'cart'; models are: tree, tree-var"):
        learner_for("cart")
    with pytest.raises(JetxError, match="unknown model 'cart'"):
        TrainConfig(model="cart")


def test_initial_models_and_refits() -> None:
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.reward.models import OracleReward

    cfg = TrainConfig(model="tree-var")
    tree = learner_for("tree-var").initial_model(cfg)
    assert isinstance(tree, RewardTree) and tree.n_leaves == 1 and learner_for("tree-var").as_tree(tree) is tree
    assert isinstance(learner_for("oracle").initial_model(cfg), OracleReward)
    assert learner_for("nn").as_tree(learner_for("nn").initial_model(TrainConfig(model="nn"))) is None
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, len(FEATURE_NAMES)))
    traj = np.repeat(np.arange(8), 5)
    none = np.zeros(0, dtype=np.int64)
    same, info = learner_for("tree-var").refit(cfg, tree, X, traj, none, none, np.zeros(0), rng)
    assert same.n_leaves == 1  # no preferences yet: one leaf
    a, b = np.arange(7), np.arange(1, 8)
    fitted, info = learner_for("tree-var").refit(cfg, tree, X, traj, a, b, np.ones(7), rng)
    assert fitted.fit_info["split"] == "var" and fitted.fit_info["prune"] == "ce"
    assert set(info) == {"n_leaves_grown", "loss_01_grown", "n_used", "n_components", "timings"}


def test_tree_jetx_run_stores_and_loads_its_trees(cache_dir, tmp_path) -> None:
    from jetx.trainer.loop.evaluate import load_model
    from jetx.trainer.loop.online import train
    from jetx.trainer.loop.store import RunStore

    cfg = TrainConfig(**{**CHEAP, "task": "chase", "episodes": 4, "prefs": 6, "seed": 2})
    assert cfg.model == "tree-jetx"  # the default
    train(cfg, tmp_path / "run")
    with RunStore.open(tmp_path / "run", readonly=True) as store:
        assert load_config(store) == cfg
        tree = load_model(store)
        assert isinstance(tree, RewardTree) and tree.fit_info["recipe"] == "jetx"
        assert tree == store.reward_tree()
        assert store.last_metrics()["n_leaves"] == tree.n_leaves
