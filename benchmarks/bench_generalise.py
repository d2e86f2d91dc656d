"""Held-out generalisation of reward models: how well they order flights they were not fitted on.

Protocol (per task and seed; data from `benchmarks.heldout`, flights disjoint from Table 1's evaluation
set): 200 training trajectories with random oracle preferences between them, 100 test trajectories from
the same mix of agents (noisy oracle PETS, random, tree-PETS); every model is fitted on the training
part and scored on the test part by

* **pair accuracy**: the share of the 4950 test pairs (those with unequal oracle returns) whose order
  the predicted returns get right (a predicted tie is wrong, the 0-1 rule of the fit);
* **Kendall tau** of predicted against oracle test returns;

and sized by its **terms**: a tree's splits plus the slopes of its linear leaves (a constant leaf adds
none), the linear model's nonzero feature weights.

Models: ``paper`` (the paper's 0-1 tree, `recipe="paper"`, return sign as the authors set it per task:
negative for Land), ``var`` (the authors' variance baseline: variance growth, cross-entropy pruning),
``nn`` (the NN baseline, `NNRewardModel`, `--nn-updates` updates of 100 minibatches), ``linear``
(Bradley-Terry on summed standardised features plus trajectory length, ridge 1e-4: the reference to
reach), ``jetx`` (jetx's recipe, `JetxRecipe()`: at most 2 slopes per leaf and 15 terms) and ``jetx-wide``
(the recipe before those limits: up to 5 slopes per leaf, no term budget, leaves of 5 timesteps, no slope
swaps). A jetx model name may add recipe settings after ``+``: ``jetx+max_terms=10``,
``jetx-wide+max_slopes=2`` (integers, floats, ``None``, ``True``/``False``). Conditions: ``base`` (1000 preferences, deterministic oracle),
``noisy`` (1000 preferences, Bradley-Terry oracle with error rate 0.2) and ``small`` (250 preferences).
Fit times are per fit, single-threaded (CPU seconds, and wall seconds of a loaded machine).

    python benchmarks/bench_generalise.py                      # 3 tasks x 5 seeds x 3 conditions
    python benchmarks/bench_generalise.py --tasks chase --seeds 2 --conditions base --models paper,jetx
    python benchmarks/bench_generalise.py --conditions base --models jetx+max_terms=5,jetx+max_terms=10,jetx

The last line is one JSON object: per condition, task and model the per-seed figures and summaries.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.heldout import heldout_split, pair_accuracy  # noqa: E402

CONDITIONS = {"base": (1000, 0.0), "noisy": (1000, 0.2), "small": (250, 0.0)}
MODELS = ("paper", "var", "nn", "linear", "jetx", "jetx-wide")
# jetx's recipe as it was before the readability limits (docs/reward-trees.md, "A tree a pilot can read")
JETX_WIDE = {"max_slopes": 5, "max_terms": None, "min_steps": 5, "slope_swaps": False}
LINEAR_RIDGE = 1e-4


class LinearBT:
    """Bradley-Terry on per-trajectory sums of standardised features and a constant (the length)."""

    def fit(self, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray) -> "LinearBT":
        from jetx.trainer.reward.criteria.bradley_terry import newton_bt

        self.mean, std = X.mean(axis=0), X.std(axis=0)
        self.std = np.where(std > 0, std, 1.0)
        ids, inv = np.unique(traj, return_inverse=True)
        S = np.zeros((len(ids), X.shape[1] + 1))
        np.add.at(S, inv, self._design(X))
        D = np.ascontiguousarray(S[np.searchsorted(ids, a)] - S[np.searchsorted(ids, b)])
        self.w = newton_bt(D, np.ascontiguousarray(p, dtype=np.float64), np.zeros(S.shape[1]), LINEAR_RIDGE,
                           1e-10, 100)
        return self

    def _design(self, X: np.ndarray) -> np.ndarray:
        return np.c_[(X - self.mean) / self.std, np.ones(len(X))]

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self._design(X) @ self.w

    @property
    def n_terms(self) -> int:
        """Features with a nonzero weight (the length constant is the intercept, not a term)."""
        return int(np.count_nonzero(self.w[:-1]))


def _setting(text: str) -> object:
    """A recipe setting from the command line: None, True/False, an integer or a float."""
    if text in ("None", "True", "False"):
        return {"None": None, "True": True, "False": False}[text]
    try:
        return int(text)
    except ValueError:
        return float(text)


def jetx_recipe(name: str):
    """The JetxRecipe of a model name: 'jetx' or 'jetx-wide', then optional '+setting=value' parts."""
    from jetx.trainer.reward.recipes import JetxRecipe

    base, *extra = name.split("+")
    settings = dict(JETX_WIDE) if base == "jetx-wide" else {}
    settings.update((k, _setting(v)) for k, v in (part.split("=", 1) for part in extra))
    return JetxRecipe(return_sign="positive", **settings)


def fit_model(name: str, task: str, d: dict, a: np.ndarray, b: np.ndarray, p: np.ndarray, seed: int,
              nn_updates: int):
    """Fit one model on the training part; returns (model with .predict, leaves or None)."""
    from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import PaperRecipe, task_return_sign

    X, traj, names = d["X_train"], d["traj_train"], d["feature_names"]
    sign = task_return_sign(task)
    prefs = PreferencePairs(a, b, p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        if name == "paper":
            tree = fit_reward_tree(X, traj, prefs, PaperRecipe(return_sign=sign), feature_names=names, rng=seed)
            return tree, tree.n_leaves
        if name == "var":
            tree = fit_reward_tree(X, traj, prefs, PaperRecipe(split="var", return_sign=sign), feature_names=names,
                                   rng=seed)
            return tree, tree.n_leaves
        if name.split("+")[0] in ("jetx", "jetx-wide"):
            tree = fit_reward_tree(X, traj, prefs, jetx_recipe(name), feature_names=names, rng=seed)
            return tree, tree.n_leaves
    if name == "linear":
        return LinearBT().fit(X, traj, a, b, p), None
    from jetx.trainer.reward.nn import NNRewardModel

    nn = NNRewardModel(names, seed=seed)
    rng = np.random.default_rng([seed, 3])
    for _ in range(nn_updates):
        nn.update(X, traj, a, b, p, rng)
    return nn, None


def summary(values: list[float]) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
            "iqr": float(np.percentile(v, 75) - np.percentile(v, 25)), "sd": float(v.std())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default="follow,chase,land")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--conditions", default=",".join(CONDITIONS))
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--nn-updates", type=int, default=50)
    args = parser.parse_args(argv)
    import torch

    from jetx.trainer.loop.metrics import kendall

    torch.set_num_threads(1)
    tasks = args.tasks.split(",")
    models = args.models.split(",")
    conditions = args.conditions.split(",")
    out: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                             "load_start": os.getloadavg()[0]}, "nn_updates": args.nn_updates, "results": {}}
    t_all = time.perf_counter()
    for cond in conditions:
        n_prefs, err = CONDITIONS[cond]
        for task in tasks:
            rows: dict[str, list[dict]] = {m: [] for m in models}
            for seed in range(args.seeds):
                d = heldout_split(task, seed)
                a, b, p = d["sample_prefs"](n_prefs, np.random.default_rng([seed, 1]), error_rate=err)
                for m in models:
                    w0, c0 = time.perf_counter(), time.process_time()
                    model, leaves = fit_model(m, task, d, a, b, p, seed, args.nn_updates)
                    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                    terms = model.n_terms if leaves is not None else getattr(model, "n_terms", None)
                    ids = np.unique(d["traj_test"])
                    G = np.bincount(np.searchsorted(ids, d["traj_test"]),
                                    weights=np.asarray(model.predict(d["X_test"]), dtype=np.float64))
                    rows[m].append({"seed": seed, "acc": pair_accuracy(d["returns_test"], G),
                                    "tau": kendall(G, d["returns_test"]), "leaves": leaves, "terms": terms,
                                    "cpu_s": cpu, "wall_s": wall})
            res = out["results"].setdefault(cond, {}).setdefault(task, {})
            for m in models:
                r = rows[m]
                leaves = [x["leaves"] for x in r if x["leaves"] is not None]
                terms = [x["terms"] for x in r if x["terms"] is not None]
                res[m] = {"seeds": r, "acc": summary([x["acc"] for x in r]),
                          "tau": summary([x["tau"] if x["tau"] is not None else 0.0 for x in r]),
                          "leaves_median": float(np.median(leaves)) if leaves else None,
                          "terms_median": float(np.median(terms)) if terms else None,
                          "terms_max": int(max(terms)) if terms else None,
                          "cpu_s_median": float(np.median([x["cpu_s"] for x in r])),
                          "wall_s_median": float(np.median([x["wall_s"] for x in r]))}
                s = res[m]
                print(f"{cond:6s} {task:7s} {m:7s} acc {s['acc']['median']:.3f} [{s['acc']['min']:.3f}, "
                      f"{s['acc']['max']:.3f}] sd {s['acc']['sd']:.3f}  tau {s['tau']['median']:.3f}  leaves "
                      f"{s['leaves_median'] if leaves else '-'}  terms {s['terms_median'] if terms else '-'}  "
                      f"cpu {s['cpu_s_median']:.2f} s  "
                      f"wall {s['wall_s_median']:.2f} s", flush=True)
    out["machine"]["load_end"] = os.getloadavg()[0]
    out["total_s"] = time.perf_counter() - t_all
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
