"""Compile every numba kernel into numba's on-disk cache, so no later command pays the JIT.

The kernels are ``@njit(cache=True)``: the first process that calls one compiles it (seconds each, about
30 s for a first `jetx fit`) and writes the machine code next to the module (``__pycache__``, or
``NUMBA_CACHE_DIR``); later processes load it. `compile_kernels` makes that first call at install time
(``scripts/install.sh`` runs ``scripts/warm_numba.py``) by running each kernel's real entry point
once on a small problem: a reward-tree fit of every tree recipe (`jetx.trainer.reward.recipes.RECIPES`)
on a synthetic problem, a Chase reference-jet track and the planner's fused rollout step. The argument
types are those of real runs, so the cached signatures are the ones later processes look up.

`cache_report` lists, per kernel, how this process got its machine code (``loaded`` from the cache,
``compiled`` here, or ``unused``): a fresh process after the warm-up should report no ``compiled``.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any, Callable

# Modules that define numba kernels (every njit dispatcher at their top level is reported).
KERNEL_MODULES: tuple[str, ...] = (
    "jetx.trainer.reward.kernels",
    "jetx.trainer.reward.criteria.zero_one",
    "jetx.trainer.reward.criteria.variance",
    "jetx.trainer.reward.criteria.cross_entropy",
    "jetx.trainer.reward.criteria.bradley_terry",
    "jetx.trainer.flight.reference_jet",
    "jetx.trainer.pets.fused_rollout",
)


def _fit_every_tree_model() -> None:
    from jetx.trainer.reward.fit import TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import RECIPES, recipe_for
    from jetx.trainer.reward.synth import synthetic_problem

    pr = synthetic_problem(n_traj=30, n_prefs=120, seed=0, walk=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        for name in RECIPES:
            fit_reward_tree(pr.X, pr.traj, pr, recipe_for(name, max_leaves=8), feature_names=pr.feature_names)


def _reference_jet_track() -> None:
    import numpy as np

    from jetx.trainer.flight.tasks import TASK_SETUPS

    TASK_SETUPS["chase"](np.random.default_rng(0))


def _planner_rollout() -> None:
    import torch

    from jetx.trainer.pets.dynamics import DynamicsEnsemble
    from jetx.trainer.pets.fused_rollout import FusedRollout

    model = DynamicsEnsemble().eval()
    FusedRollout(model)(torch.zeros(37), torch.zeros(2, 2, 4), 0)


# What `compile_kernels` runs, by name.
WARMUPS: dict[str, Callable[[], None]] = {
    "reward-tree fits": _fit_every_tree_model,
    "reference-jet track": _reference_jet_track,
    "planner rollout": _planner_rollout,
}


def compile_kernels() -> dict[str, str]:
    """Run every warm-up; {name: "ok" or the error's one-line text} (never raises: caching is an
    optimisation, so a failure here must not stop an install)."""
    out = {}
    for name, run in WARMUPS.items():
        try:
            run()
            out[name] = "ok"
        except Exception as exc:  # any failure only means a later process compiles it itself
            out[name] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    return out


def _dispatchers() -> dict[str, Any]:
    from numba.core.registry import CPUDispatcher

    found = {}
    for mod_name in KERNEL_MODULES:
        mod = importlib.import_module(mod_name)
        for attr, value in vars(mod).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == mod_name:
                found[f"{mod_name}.{attr}"] = value
    return found


def cache_report() -> dict[str, str]:
    """Per kernel of KERNEL_MODULES: "loaded" (from numba's cache), "compiled" (in this process) or "unused"."""
    report = {}
    for name, disp in _dispatchers().items():
        stats = disp.stats
        if sum(stats.cache_misses.values()):
            report[name] = "compiled"
        elif sum(stats.cache_hits.values()):
            report[name] = "loaded"
        else:
            report[name] = "unused"
    return report
