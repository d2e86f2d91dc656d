"""Offline study of pair selection: held-out pair accuracy against the number of answered pairs.

Per task and seed, the held-out protocol of `benchmarks/heldout.py` gives disjoint training and test
trajectories of flown flights with their oracle returns. Each strategy of `jetx.trainer.loop.query` then
asks pairs of training trajectories in rounds, a simulated expert (the deterministic oracle: the higher
oracle return wins, equal returns at random, or Bradley-Terry noise with ``--error-rate``) answers them,
and at each budget in ``--budgets`` a reward tree (``--recipe paper``, the default: the paper's recipe,
0-1 splits, alpha 2.5e-3, at most 100 leaves; ``--recipe jetx``: jetx's, what `jetx fit` and so `jetx
query`'s users fit; fit seed 0) is fitted to every answer so far and scored on the test trajectories: the share of
test pairs with unequal oracle returns whose order the tree's predicted returns get right
(`heldout.pair_accuracy`). Rounds hold 10 % of the answers so far (at least 10, at most 50 pairs, and
never past the next budget), so active strategies see the answers to earlier rounds; ``structure`` is
given the tree fitted after the previous round, as the online loop gives its current tree.

``--data synthetic`` runs the same protocol on the random-walk problem of `jetx.trainer.reward.synth`
(hidden reward -100 [alt < 50] - |dist - 20|), 200 training and 100 test trajectories per seed, with no
simulator and no pool to build.

The second part times one `jetx query` of 10 pairs at the paper's scale (200 trajectories, 1000 answered
preferences of the synthetic problem, from CSV files) per strategy: in this process after a warm-up (wall
and CPU seconds, with one tree fit of the same data as the yardstick) and as a fresh `python -m jetx.cli
query` process, the way a user runs it (imports and numba's start-up included; the child's CPU seconds).

    python benchmarks/bench_query.py --tasks chase,follow --seeds 5        # the study (pools from heldout.py)
    python benchmarks/bench_query.py --data synthetic --seeds 2 --budgets 50,100,200
    python benchmarks/bench_query.py --speed-only

The last line of output is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BUDGETS = (50, 100, 150, 200, 250, 300, 400, 600, 800, 1000)


def _fit(X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray, names: list[str],
         sign: str, recipe: str = "paper") -> Any:
    from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import recipe_for

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        return fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe_for(recipe, return_sign=sign),
                               feature_names=names, rng=0)


def synthetic_split(seed: int, n_train: int = 200, n_test: int = 100) -> dict[str, Any]:
    """The synthetic problem as a held-out split (the keys `heldout.heldout_split` returns that we use)."""
    from jetx.trainer.reward.synth import synthetic_problem

    pr = synthetic_problem(n_traj=n_train + n_test, n_prefs=0, seed=1000 + seed)
    rets = np.bincount(pr.traj, weights=pr.true_reward)
    ids = np.arange(n_train + n_test)
    perm = np.random.default_rng([seed, 7]).permutation(ids)
    out: dict[str, Any] = {"feature_names": pr.feature_names}
    for part, chosen in (("train", np.sort(perm[:n_train])), ("test", np.sort(perm[n_train:]))):
        rows = np.isin(pr.traj, chosen)
        out[f"X_{part}"], out[f"traj_{part}"] = pr.X[rows], pr.traj[rows]
        out[f"ids_{part}"], out[f"returns_{part}"] = chosen, rets[chosen]
    return out


def answer(ga: np.ndarray, gb: np.ndarray, rng: np.random.Generator, beta: float) -> np.ndarray:
    """The simulated expert's p for pairs with oracle returns ga, gb (beta 0: deterministic, ties at random)."""
    if beta == 0.0:
        tie = (rng.random(len(ga)) < 0.5).astype(float)
        return np.where(ga > gb, 1.0, np.where(ga < gb, 0.0, tie))
    from jetx.trainer.flight.oracles import preference_probability

    return (rng.random(len(ga)) < preference_probability(ga, gb, beta)).astype(float)


def curve(split: dict[str, Any], strategy: str, budgets: tuple[int, ...], seed: int, sign: str, beta: float,
          accuracy: Callable[[np.ndarray, np.ndarray], float], recipe: str = "paper") -> dict[str, Any]:
    """Held-out accuracy at each budget for one strategy and seed, and the time its selections took."""
    from jetx.trainer.loop.query import QueryData, select_pairs
    from jetx.trainer.reward.recipes import recipe_for

    X, traj, names = split["X_train"], split["traj_train"], list(split["feature_names"])
    ids, rets = split["ids_train"], split["returns_train"]
    ret_of = dict(zip(ids.tolist(), rets.tolist()))
    rng = np.random.default_rng([seed, 11])  # the strategy's generator
    oracle_rng = np.random.default_rng([seed, 12])
    a = np.zeros(0, dtype=np.int64)
    b = np.zeros(0, dtype=np.int64)
    p = np.zeros(0)
    tree = None
    acc: dict[int, float] = {}
    select_s = 0.0
    fits = 0
    for target in budgets:
        while len(a) < target:
            n = min(target - len(a), max(10, min(50, math.ceil(0.1 * len(a)))))
            data = QueryData(X, traj, a, b, p, names, recipe_for(recipe, return_sign=sign), tree=tree)
            t0 = time.process_time()
            picks = select_pairs(strategy, data, n, rng)
            select_s += time.process_time() - t0
            qa = np.array([q.a for q in picks], dtype=np.int64)
            qb = np.array([q.b for q in picks], dtype=np.int64)
            qp = answer(np.array([ret_of[i] for i in qa]), np.array([ret_of[i] for i in qb]), oracle_rng, beta)
            a, b, p = np.concatenate([a, qa]), np.concatenate([b, qb]), np.concatenate([p, qp])
            tree = _fit(X, traj, a, b, p, names, sign, recipe) if strategy == "structure" or len(a) == target else None
            fits += tree is not None
        if tree is None:
            tree = _fit(X, traj, a, b, p, names, sign, recipe)
        test_ids, test_ret = tree.returns(split["X_test"], split["traj_test"])
        assert np.array_equal(test_ids, split["ids_test"])
        acc[target] = accuracy(split["returns_test"], test_ret)
        if strategy != "structure":
            tree = None
    return {"accuracy": acc, "select_cpu_s": select_s, "n_answers": int(len(a))}


def study(args: argparse.Namespace) -> dict[str, Any]:
    strategies = args.strategies.split(",")
    budgets = tuple(int(x) for x in args.budgets.split(","))
    active_budgets = tuple(k for k in budgets if args.max_active is None or k <= args.max_active)
    tasks = ["synthetic"] if args.data == "synthetic" else args.tasks.split(",")
    out: dict[str, Any] = {}
    for task in tasks:
        if task == "synthetic":
            from benchmarks.heldout import pair_accuracy

            def get(seed: int) -> dict[str, Any]:
                return synthetic_split(seed)
            sign = "negative"
        else:
            from benchmarks.heldout import heldout_split, pair_accuracy
            from jetx.trainer.reward.recipes import task_return_sign

            def get(seed: int, task: str = task) -> dict[str, Any]:
                return heldout_split(task, seed)
            sign = task_return_sign(task)
        res: dict[str, dict[str, Any]] = {s: {"per_seed": []} for s in strategies}
        for seed in range(args.seeds):
            split = get(seed)
            beta = 0.0
            if args.error_rate > 0:
                beta = float(split["beta_for"](args.error_rate))
            for s in strategies:
                t0 = time.perf_counter()
                c = curve(split, s, budgets if s == "random" else active_budgets, seed, sign, beta, pair_accuracy,
                          args.recipe)
                c["wall_s"] = time.perf_counter() - t0
                res[s]["per_seed"].append(c)
                print(f"{task} seed {seed} {s:12s} " + " ".join(f"{k}:{v:.3f}" for k, v in c["accuracy"].items())
                      + f"  ({c['wall_s']:.0f} s, selection {c['select_cpu_s']:.1f} CPU s)", flush=True)
        for s in strategies:
            per = res[s]["per_seed"]
            ks = budgets if s == "random" else active_budgets
            res[s]["median"] = {k: statistics.median(c["accuracy"][k] for c in per) for k in ks}
            res[s]["q25"] = {k: float(np.percentile([c["accuracy"][k] for c in per], 25)) for k in ks}
            res[s]["q75"] = {k: float(np.percentile([c["accuracy"][k] for c in per], 75)) for k in ks}
            res[s]["select_cpu_s_per_seed"] = statistics.median(c["select_cpu_s"] for c in per)
        if "random" in res and budgets[-1] in res["random"]["median"]:
            goal = res["random"]["median"][budgets[-1]]
            for s in strategies:
                reach = [k for k in res[s]["median"] if res[s]["median"][k] >= goal]
                res[s][f"first_budget_reaching_random_{budgets[-1]}"] = reach[0] if reach else None
        out[task] = res
    return out


def speed(repeats: int) -> dict[str, Any]:
    """`jetx query --n 10` at the paper's scale per strategy, with a tree fit as the yardstick."""
    import contextlib
    import io

    from jetx.commands.query import query_command
    from jetx.trainer.reward.synth import synthetic_problem
    from jetx.trainer.reward.tabular import write_rows

    pr = synthetic_problem(seed=0)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    with tempfile.TemporaryDirectory() as tmp:
        tpath, ppath = Path(tmp) / "t.csv", Path(tmp) / "p.csv"
        cols = {"traj": pr.traj, "t": np.concatenate([np.arange(n) for n in np.bincount(pr.traj)])}
        cols.update({name: pr.X[:, j] for j, name in enumerate(pr.feature_names)})
        write_rows(cols, tpath)
        write_rows({"a": pr.a, "b": pr.b, "p": pr.p}, ppath)
        _fit(pr.X, pr.traj, pr.a, pr.b, pr.p, pr.feature_names, "negative")  # numba start-up, not timed
        out: dict[str, Any] = {}
        fit_w, fit_c = [], []
        for _ in range(repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            _fit(pr.X, pr.traj, pr.a, pr.b, pr.p, pr.feature_names, "negative")
            fit_w.append(time.perf_counter() - w0)
            fit_c.append(time.process_time() - c0)
        out["tree_fit"] = {"wall_s": statistics.median(fit_w), "cpu_s": statistics.median(fit_c)}
        from jetx.trainer.loop.query import STRATEGIES

        for s in STRATEGIES:
            walls, cpus = [], []
            for r in range(repeats):
                w0, c0 = time.perf_counter(), time.process_time()
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    query_command(tpath, ppath, n=10, strategy=s, seed=r, return_sign="negative")
                walls.append(time.perf_counter() - w0)
                cpus.append(time.process_time() - c0)
            # the command as a user runs it: a fresh process (imports and numba's start-up included)
            pw, pc = [], []
            for r in range(repeats):
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                w0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "jetx.cli", "query", "--trajectories", str(tpath),
                                "--preferences", str(ppath), "--n", "10", "--strategy", s, "--seed", str(r),
                                "--sign", "negative"], check=True, capture_output=True, env=env)
                pw.append(time.perf_counter() - w0)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                pc.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            out[s] = {"wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus), "max_wall_s": max(walls),
                      "cpu_vs_tree_fit": statistics.median(cpus) / out["tree_fit"]["cpu_s"],
                      "process_wall_s": statistics.median(pw), "process_cpu_s": statistics.median(pc)}
            print(f"jetx query --n 10 --strategy {s}: in-process median {out[s]['wall_s']:.2f} s wall, "
                  f"{out[s]['cpu_s']:.2f} s CPU ({out[s]['cpu_vs_tree_fit']:.1f} x one tree fit's CPU); "
                  f"as a fresh process {out[s]['process_wall_s']:.2f} s wall, {out[s]['process_cpu_s']:.2f} s CPU",
                  flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", choices=("heldout", "synthetic"), default="heldout")
    parser.add_argument("--tasks", default="chase,follow")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--strategies", default="random,disagreement,structure")
    parser.add_argument("--budgets", default=",".join(map(str, BUDGETS)))
    parser.add_argument("--max-active", type=int, default=None,
                        help="largest budget of the active strategies (default: all of --budgets; random always)")
    parser.add_argument("--error-rate", type=float, default=0.0, help="oracle mistake rate (0: deterministic)")
    parser.add_argument("--recipe", choices=("paper", "jetx"), default="paper",
                        help="recipe of the fitted trees (the scored ones and those the strategies see)")
    parser.add_argument("--speed-only", action="store_true", help="only time `jetx query` at the paper's scale")
    parser.add_argument("--no-speed", action="store_true", help="skip the `jetx query` timing")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats per strategy")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    result: dict[str, Any] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs visible",
        "load_avg_start": [round(x, 2) for x in os.getloadavg()],
        "python": platform.python_version(),
    }
    print(f"machine: {result['machine']}, load average {result['load_avg_start']}", flush=True)
    if not args.speed_only:
        result["study"] = study(args)
        result["settings"] = {"data": args.data, "seeds": args.seeds, "budgets": args.budgets,
                              "max_active": args.max_active, "error_rate": args.error_rate, "recipe": args.recipe}
    if not args.no_speed:
        result["speed"] = speed(args.repeats)
    result["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
