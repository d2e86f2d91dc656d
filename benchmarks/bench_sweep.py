"""Sweep throughput: local parallel speed-up against workers, Ray against the process pool, memory per run.

Usage: python benchmarks/bench_sweep.py [--seeds 2] [--episodes 4] [--workers 1,2] [--no-ray] [--planner paper]

Runs the same small sweep (Chase and Follow x 0-1 tree and NN x SEEDS, EPISODES online episodes each, the
paper's PETS planner settings unless --planner tiny) into a fresh folder once per worker count with the
local process pool, and once with a private local Ray instance (``--ray local``) at the largest worker
count when Ray is installed. Reference data is built once beforehand into a private cache, so every timed
sweep does the same work: its runs (train + eval). Dynamics: the tasks' shipped ensembles when present,
else untrained ensembles of the paper's size (5 x 4 x 200; the same cost per decision).

Reported: wall time per configuration, speed-up against 1 worker, parallel efficiency, each run's CPU
seconds per wall second (at most 1 for a single-threaded run: jetx does not oversubscribe; below 1 when
other work contends for the core), and each run's peak RSS and proportional set size (PSS: the fork server's shared libraries split between the processes
using them) from its result. The machine's 1-minute load average is recorded before and after: on a
shared machine, other work competes for the cores. Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SPEC = """
[sweep]
name = "bench"
tasks = ["chase", "follow"]
models = ["tree", "nn"]
seeds = {seeds}
eval_rollouts = 2

[base]
episodes = {episodes}
prefs = {prefs}
reference_rollouts = 2
eval_trajectories = 4
{planner}{dynamics}
"""
TINY_PLANNER = "planner_horizon = 2\nplanner_iterations = 1\nplanner_candidates = 4\nplanner_elites = 2\n"


def _dynamics(root: Path) -> str:
    """A [base] dynamics line: '' when every task has shipped weights, else untrained paper-size ones."""
    from jetx.trainer.pets.dynamics import DynamicsConfig, DynamicsEnsemble, default_weights_path, save_dynamics

    if all(default_weights_path(t).exists() for t in ("chase", "follow")):
        return ""
    for task in ("chase", "follow"):
        save_dynamics(DynamicsEnsemble(DynamicsConfig(), seed=0), root / f"dynamics_{task}.pt", task)
    return f'dynamics = "{root}/dynamics_{{task}}.pt"\n'


def _results(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/sweep_result.json"))]


def main() -> None:
    from jetx.sweep.pools import available_cores
    from jetx.sweep.runner import run_sweep

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--workers", default=None, help="comma-separated worker counts (default 1 and the cores)")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray comparison")
    ap.add_argument("--planner", choices=("paper", "tiny"), default="paper")
    ap.add_argument("--keep", type=Path, default=None, help="keep the sweep folders here")
    args = ap.parse_args()

    cores = available_cores()
    counts = [int(w) for w in args.workers.split(",")] if args.workers else sorted({1, cores})
    root = Path(tempfile.mkdtemp(prefix="jetx-bench-sweep-")) if args.keep is None else args.keep
    root.mkdir(parents=True, exist_ok=True)
    os.environ["JETX_CACHE_DIR"] = str(root / "cache")
    prefs = min(args.episodes * (args.episodes - 1) // 2, 2 * args.episodes)
    spec = root / "bench.toml"
    spec.write_text(SPEC.format(seeds=args.seeds, episodes=args.episodes, prefs=prefs,
                                planner="" if args.planner == "paper" else TINY_PLANNER, dynamics=_dynamics(root)))
    load_before = os.getloadavg()[0]

    # untimed: reference data into the private cache, and the fork server's start-up
    warm = run_sweep(spec, root / "warm", workers=max(counts))
    if warm.failed:
        raise SystemExit(f"warm-up sweep failed: {warm.failed}")
    runs = warm.total

    timings: dict[str, float] = {}
    memory: list[dict] = []
    for w in counts:
        out = root / f"local-{w}"
        t0 = time.perf_counter()
        s = run_sweep(spec, out, workers=w)
        timings[f"local-{w}"] = time.perf_counter() - t0
        if s.failed:
            raise SystemExit(f"local sweep with {w} workers failed: {s.failed}")
        memory += [{"backend": f"local-{w}", "name": r["name"], "max_rss_mb": r["max_rss_mb"],
                    "pss_mb": r["pss_mb"], "wall_s": r["wall_s"], "cpu_s": r.get("cpu_s")} for r in _results(out)]
    ray_version = None
    if not args.no_ray:
        try:
            import ray

            ray_version = ray.__version__
        except ImportError:
            pass
    if ray_version is not None:
        w = max(counts)
        out = root / f"ray-{w}"
        t0 = time.perf_counter()
        s = run_sweep(spec, out, workers=w, ray="local")
        timings[f"ray-{w}"] = time.perf_counter() - t0  # includes starting the private Ray instance
        if s.failed:
            raise SystemExit(f"Ray sweep failed: {s.failed}")
        memory += [{"backend": f"ray-{w}", "name": r["name"], "max_rss_mb": r["max_rss_mb"],
                    "pss_mb": r["pss_mb"], "wall_s": r["wall_s"], "cpu_s": r.get("cpu_s")} for r in _results(out)]
    load_after = os.getloadavg()[0]

    base = timings.get("local-1")
    for key, t in timings.items():
        w = int(key.split("-")[1])
        extra = ""
        if base is not None:
            extra = f"  speed-up {base / t:.2f}  efficiency {base / t / w:.0%}"
        print(f"{key:>10}: {t:7.1f} s for {runs} runs{extra}")
    by_model: dict[str, list[float]] = {}
    for m in memory:
        by_model.setdefault(m["name"].split("-")[1], []).append(m["max_rss_mb"])
    for model, vals in by_model.items():
        print(f"peak RSS per run, {model}: median {statistics.median(vals):.0f} MB (max {max(vals):.0f})")
    summary = {
        "benchmark": "sweep",
        "runs": runs, "episodes": args.episodes, "prefs": prefs, "planner": args.planner,
        "wall_s": {k: round(v, 2) for k, v in timings.items()},
        "speedup_vs_1": {k: round(base / v, 3) for k, v in timings.items()} if base else None,
        "peak_rss_mb_median": {m: round(statistics.median(v), 1) for m, v in by_model.items()},
        "pss_mb_median": round(statistics.median([m["pss_mb"] for m in memory if m["pss_mb"]]), 1) if memory else None,
        "run_wall_s_median": {k: round(statistics.median([m["wall_s"] for m in memory if m["backend"] == k]), 2)
                              for k in timings},
        # CPU seconds per wall second of each run: <= 1 means single-threaded (no oversubscription by jetx)
        "run_cpu_per_wall_max": {k: round(max(m["cpu_s"] / m["wall_s"] for m in memory
                                              if m["backend"] == k and m["cpu_s"] is not None), 3) for k in timings},
        "run_cpu_s_median": {k: round(statistics.median([m["cpu_s"] for m in memory if m["backend"] == k]), 2)
                             for k in timings},
        "cores": cores, "load_avg_1min": [round(load_before, 2), round(load_after, 2)],
        "cpu": platform.processor() or platform.machine(), "ray": ray_version,
    }
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
