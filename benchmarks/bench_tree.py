"""Benchmark of one complete reward-tree update (return estimation, growth, pruning).

A synthetic problem at the paper's scale (200 trajectories of 20-25 steps, 30 features, 1000
preferences from the known reward -100 [alt < 50] - |dist - 20|, see jetx.trainer.reward.synth) is fitted
with the 0-1 and the var criterion. Two kinds of random features:

* ``walk`` (the headline): each trajectory is a random walk in feature space, so consecutive timesteps
  are correlated as in flown trajectories;
* ``iid``: every timestep's features drawn independently, the worst case for the 0-1 search (every leaf
  is visited by nearly every trajectory, so every split invalidates every leaf's cached best split).

Reports the median wall and CPU seconds of several runs (the first, which loads the numba cache, is timed
separately), the peak memory, and a scaling table over trajectories {50, 200, 800} x preferences
{250, 1000, 4000}. The yardstick, measured in the same run: a naive root-split scan (`naive_root_scan`,
numba), which evaluates every root candidate (feature, midpoint) of the walk problem from scratch, and
the ratio of the complete 0-1 update's CPU time to it. The last line is one JSON object with the figures.

    python benchmarks/bench_tree.py            # ~1-3 minutes on 2 cores
    python benchmarks/bench_tree.py --quick    # fewer runs, no scaling table
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
import warnings

import numpy as np
from numba import njit



def _rss_mb() -> float:
    """Peak resident set size of this process so far, MiB (Linux reports KiB)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2**20


@njit(cache=True)
def naive_root_scan(Xt: np.ndarray, order: np.ndarray, step_traj: np.ndarray, y: np.ndarray,
                    lengths: np.ndarray, pa: np.ndarray, pb: np.ndarray, sgn: np.ndarray, tol: float) -> int:
    """Fewest wrong strict preferences over every root split, each candidate evaluated from scratch.

    For each feature and each midpoint between adjacent distinct values, the left child's timesteps
    per trajectory and target sum are counted over all timesteps (O(steps)), then every preference is
    scored (O(K)): the O(F x steps x (steps + K)) search the fast criterion replaces.
    """
    n_feat, n = Xt.shape
    cl = np.zeros(lengths.shape[0])
    total = y.sum()
    best = pa.shape[0] + 1
    for f in range(n_feat):
        for j in range(n - 1):
            lo = Xt[f, order[f, j]]
            hi = Xt[f, order[f, j + 1]]
            if not lo < hi:
                continue
            t = lo + 0.5 * (hi - lo)
            cl[:] = 0.0
            sum_left = 0.0
            n_left = 0
            for s in range(n):
                if Xt[f, s] < t:
                    cl[step_traj[s]] += 1.0
                    sum_left += y[s]
                    n_left += 1
            r_left = sum_left / n_left
            r_right = (total - sum_left) / (n - n_left)
            wrong = 0
            for k in range(pa.shape[0]):
                a = pa[k]
                b = pb[k]
                ga = cl[a] * r_left + (lengths[a] - cl[a]) * r_right
                gb = cl[b] * r_left + (lengths[b] - cl[b]) * r_right
                if sgn[k] * (ga - gb) <= tol:
                    wrong += 1
            best = min(best, wrong)
    return best


def time_naive_scan(pr, tree, runs: int) -> dict:
    """Median CPU seconds of `naive_root_scan` on problem `pr` with the fitted tree's targets g / T."""
    est = tree.fit_info["return_estimation"]
    used = np.asarray(est["traj"])  # every trajectory of the synthetic problem is in some preference
    traj = np.searchsorted(used, pr.traj).astype(np.int64)
    lengths = np.bincount(traj).astype(np.float64)
    y = (np.asarray(est["g"]) / lengths)[traj]
    Xt = np.ascontiguousarray(np.asarray(pr.X, dtype=np.float64).T)
    order = np.ascontiguousarray(np.argsort(Xt, axis=1, kind="stable"))
    strict = pr.p != 0.5
    pa, pb = (np.searchsorted(used, ends[strict]).astype(np.int64) for ends in (pr.a, pr.b))
    sgn = np.where(pr.p[strict] > 0.5, 1.0, -1.0)
    args = (Xt, order, traj, y, lengths, pa, pb, sgn, float(tree.fit_info["equal_tol"]))
    naive_root_scan(*args)  # compile / load
    cpus = []
    wrong = 0
    for _ in range(runs):
        c0 = time.process_time()
        wrong = naive_root_scan(*args)
        cpus.append(time.process_time() - c0)
    return {"cpu_s": statistics.median(cpus), "best_wrong": int(wrong)}


def _fit(pr, split: str):
    from jetx.trainer.reward.fit import TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import PaperRecipe

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        return fit_reward_tree(pr.X, pr.traj, pr, PaperRecipe(split=split, return_sign="negative"),
                               feature_names=pr.feature_names)


def time_updates(pr, split: str, runs: int) -> dict:
    """Median wall / CPU seconds of `runs` complete updates, with the tree's sizes and loss."""
    walls, cpus = [], []
    tree = None
    for _ in range(runs):
        w0, c0 = time.perf_counter(), time.process_time()
        tree = _fit(pr, split)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    fi = tree.fit_info
    return {"wall_s": statistics.median(walls), "cpu_s": statistics.median(cpus), "min_wall_s": min(walls),
            "leaves_grown": fi["n_leaves_grown"], "leaves": fi["n_leaves"], "loss_01": fi["loss_01"],
            "timings": {k: round(v, 4) for k, v in fi["timings"].items() if isinstance(v, float)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="timed runs per configuration (median reported)")
    parser.add_argument("--quick", action="store_true", help="3 runs, no scaling table")
    parser.add_argument("--scaling-iid", action="store_true", help="also run the scaling table on iid features")
    args = parser.parse_args()
    runs = 3 if args.quick else args.runs

    from jetx.trainer.reward.synth import synthetic_problem

    rss_start = _rss_mb()
    results: dict = {}
    pr = synthetic_problem(seed=0, walk=True)
    w0 = time.perf_counter()
    _fit(pr, "0-1")
    _fit(pr, "var")
    first_call = time.perf_counter() - w0
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs visible, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}; python {platform.python_version()}")
    print(f"first 0-1 + var fits in this process (numba cache load / JIT): {first_call:.2f} s")
    print(f"\npaper scale: 200 trajectories x 20-25 steps, 30 features, 1000 preferences; median of {runs}")
    for kind in ("walk", "iid"):
        prk = synthetic_problem(seed=0, walk=(kind == "walk"))
        for split in ("0-1", "var"):
            r = time_updates(prk, split, runs)
            results[f"{kind}/{split}"] = r
            print(f"  {kind:4s} {split:3s}: wall {r['wall_s']:.3f} s (min {r['min_wall_s']:.3f}), "
                  f"cpu {r['cpu_s']:.3f} s; {r['leaves_grown']} leaves grown -> {r['leaves']}, "
                  f"0-1 loss {r['loss_01']:.3f}; {r['timings']}")
    naive_runs = max(1, runs // 2)
    naive = time_naive_scan(pr, _fit(pr, "0-1"), naive_runs)
    ratio = results["walk/0-1"]["cpu_s"] / naive["cpu_s"]
    print(f"\nyardstick: naive root-split scan (walk, every root candidate from scratch), median of {naive_runs}: "
          f"cpu {naive['cpu_s']:.3f} s (best root split {naive['best_wrong']} wrong); walk 0-1 update / naive "
          f"= {ratio:.3f}")
    # peak memory of one paper-scale 0-1 update: Python/numpy allocations (tracemalloc) and process RSS
    tracemalloc.start()
    _fit(pr, "0-1")
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    peak_mb = _rss_mb()
    print(f"\npeak memory: process RSS {peak_mb:.0f} MiB (at start {rss_start:.0f} MiB, incl. interpreter, "
          f"numpy, numba); traced numpy/Python allocations of one 0-1 update {traced_peak / 2**20:.1f} MiB")

    scaling: list[dict] = []
    if not args.quick:
        kinds = ("walk", "iid") if args.scaling_iid else ("walk",)
        for kind in kinds:
            print(f"\nscaling ({kind} features, 30 features, one run each; wall s / leaves grown):")
            print(f"  {'trajectories':>12} {'preferences':>11} {'0-1 s':>8} {'L':>4} {'var s':>8} {'L':>4}")
            for n_traj in (50, 200, 800):
                for n_prefs in (250, 1000, 4000):
                    pairs = n_traj * (n_traj - 1) // 2
                    if n_prefs > pairs:
                        print(f"  {n_traj:>12} {n_prefs:>11}   n/a: only {pairs} distinct pairs")
                        continue
                    prs = synthetic_problem(n_traj=n_traj, n_prefs=n_prefs, seed=0, walk=(kind == "walk"))
                    r01 = time_updates(prs, "0-1", 1)
                    rv = time_updates(prs, "var", 1)
                    scaling.append({
                        "features": kind, "trajectories": n_traj, "preferences": n_prefs,
                        "update_s_01": round(r01["wall_s"], 4), "leaves_grown_01": r01["leaves_grown"],
                        "update_s_var": round(rv["wall_s"], 4), "leaves_grown_var": rv["leaves_grown"],
                    })
                    print(f"  {n_traj:>12} {n_prefs:>11} {r01['wall_s']:>8.3f} {r01['leaves_grown']:>4} "
                          f"{rv['wall_s']:>8.3f} {rv['leaves_grown']:>4}")
        peak_mb = max(peak_mb, _rss_mb())
        print(f"peak process RSS after the scaling table: {peak_mb:.0f} MiB")

    summary = {
        "update_s_01": round(results["walk/0-1"]["wall_s"], 4),
        "update_s_var": round(results["walk/var"]["wall_s"], 4),
        "update_cpu_s_01": round(results["walk/0-1"]["cpu_s"], 4),
        "update_cpu_s_var": round(results["walk/var"]["cpu_s"], 4),
        "update_s_01_iid": round(results["iid/0-1"]["wall_s"], 4),
        "update_s_var_iid": round(results["iid/var"]["wall_s"], 4),
        "update_cpu_s_01_iid": round(results["iid/0-1"]["cpu_s"], 4),
        "naive_root_scan_cpu_s": round(naive["cpu_s"], 4),
        "ratio_01_to_naive": round(ratio, 4),
        "leaves_grown_01": results["walk/0-1"]["leaves_grown"],
        "leaves_01": results["walk/0-1"]["leaves"],
        "loss_01": round(results["walk/0-1"]["loss_01"], 4),
        "first_call_s": round(first_call, 3),
        "peak_mb": round(peak_mb, 1),
        "traced_peak_mb_01": round(traced_peak / 2**20, 2),
        "runs": runs,
        "cpus": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "scaling": scaling,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
