"""Time the online preference-learning loop (`jetx train`) and split it into flying, fitting and metrics.

Usage:
    python benchmarks/bench_train.py                      # shortened: 40 episodes, 200 preferences, 0-1 tree, Chase
    python benchmarks/bench_train.py --full               # the paper's scale: 200 episodes, 1000 preferences
    python benchmarks/bench_train.py --model nn --episodes 20 --prefs 100 --task land

The task's reference data (ORR medians, evaluation dataset) is loaded or built before the clock starts
and reported separately as `reference_s`: it is made once per task, not once per run. Everything else a
run does is inside `run_s`: store creation, every episode's flight (PETS planning + JSBSim), preference
labels, the refit, the metrics and the per-episode transaction.

Prints one line per 10 episodes, then a summary, and as the last line one JSON object:
    {"run_s", "cpu_s", "settings": {...}, "split": {"fly_s", "label_s", "fit_s", "metrics_s", "commit_s", "setup_s"},
     "per_episode_s": {...}, "last": {...final metrics...}, "machine": {"cpus", "loadavg_start", "loadavg_end"}}
Goal: the full paper-scale run (200 episodes, 1000 preferences, 0-1 tree, Chase) in at most
5 minutes on 2 CPU cores. The load average is printed because a shared machine slows every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="chase")
    ap.add_argument("--model", default="tree")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--prefs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--full", action="store_true", help="the paper's 200 episodes and 1000 preferences")
    ap.add_argument("--config", help="JSON file of further TrainConfig settings")
    ap.add_argument("--run", help="keep the run in this folder (default: a temporary one, removed)")
    args = ap.parse_args()

    from jetx.trainer.loop.config import TrainConfig, with_overrides

    from jetx.trainer.loop.online import reference_settings, train
    from jetx.trainer.loop.orr_reference import load_reference
    from jetx.trainer.loop.config import read_config_file

    episodes, prefs = (200, 1000) if args.full else (args.episodes, args.prefs)
    extra = read_config_file(args.config) if args.config else {}
    cfg = with_overrides(TrainConfig(), {**extra, "task": args.task, "model": args.model, "episodes": episodes,
                                         "prefs": prefs, "seed": args.seed})
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    _, origin = load_reference(reference_settings(cfg))
    reference_s = time.perf_counter() - t0
    print(f"reference data for {cfg.task}: {origin} in {reference_s:.1f} s")

    tmp = None
    if args.run:
        run_dir = Path(args.run)
    else:
        tmp = tempfile.mkdtemp(prefix="jetx-bench-train-")
        run_dir = Path(tmp) / "run"
    marks = {"t": time.perf_counter()}

    def progress(row: dict, _cfg: TrainConfig) -> None:
        if row["episode"] % 10 == 0 or row["episode"] == cfg.episodes:
            now = time.perf_counter()
            print(f"episode {row['episode']:4d}  prefs {row['n_prefs']:5d}  leaves {row.get('n_leaves')}  "
                  f"loss {row.get('loss_01')}  return {row['oracle_return']:9.1f}  "
                  f"(+{now - marks['t']:.1f} s)", flush=True)
            marks["t"] = now

    try:
        t0, c0 = time.perf_counter(), time.process_time()
        res = train(cfg, run_dir, progress=progress)
        run_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    split = {k: round(v, 3) for k, v in res.timings.items() if k != "run_s"}
    per_ep = {k: round(v / cfg.episodes, 4) for k, v in split.items() if k != "setup_s"}
    last = {k: v for k, v in (res.last_metrics or {}).items() if not k.endswith("_s")}
    print(f"run {run_s:.1f} s wall, {cpu_s:.1f} s CPU: " + ", ".join(f"{k} {v:.1f}" for k, v in split.items()))
    out = {
        "run_s": round(run_s, 3),
        "cpu_s": round(cpu_s, 3),  # CPU time of this process: ~ the wall time on an idle machine (1 thread)
        "reference_s": round(reference_s, 3),
        "reference_origin": origin,
        "settings": {"task": cfg.task, "model": cfg.model, "episodes": cfg.episodes, "prefs": cfg.prefs,
                     "seed": cfg.seed, "planner": cfg.planner, "torch_threads": cfg.torch_threads},
        "split": split,
        "per_episode_s": per_ep,
        "last": last,
        "machine": {"cpus": os.cpu_count(), "loadavg_start": load_start, "loadavg_end": os.getloadavg()},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
