"""Build a task's reference data (ORR medians + evaluation dataset) and write it where jetx looks for it.

Usage:
    python scripts/build_reference.py --task chase                 # -> jetx/assets/reference_chase.npz
    python scripts/build_reference.py --task land --out /tmp/r.npz [--config cheap.json]

The shipped files are made at the default `TrainConfig` settings (100 oracle + 100 random rollouts, 100
noisy evaluation trajectories, the paper's planner, the shipped dynamics). Re-run after changing the
simulator, features, oracles, dynamics or planner. `jetx train` notices other dynamics weights (their
sha256) and a changed simulator, task or oracle (the first random rollout no longer replays) and then
rebuilds the data into the user's cache on first use; a changed planner it cannot notice (planned
flights differ between CPUs anyway), so rebuilding after a planner change is up to you.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", required=True, choices=("follow", "chase", "land"))
    ap.add_argument("--out", help="output .npz (default: the shipped asset path)")
    ap.add_argument("--config", help="JSON file of TrainConfig settings (planner, counts)")
    args = ap.parse_args()

    from jetx.trainer.loop.config import TrainConfig, with_overrides

    from jetx.trainer.loop.online import reference_settings
    from jetx.trainer.loop.orr_reference import asset_path, build_reference
    from jetx.trainer.loop.config import read_config_file

    extra = read_config_file(args.config) if args.config else {}
    cfg = with_overrides(TrainConfig(), {**extra, "task": args.task})
    settings = reference_settings(cfg)
    out = Path(args.out) if args.out else asset_path(args.task)
    t0 = time.perf_counter()

    def progress(phase: str, done: int, total: int) -> None:
        if done % 10 == 0 or done == total:
            print(f"{phase}: {done}/{total} ({time.perf_counter() - t0:.0f} s)", flush=True)

    ref = build_reference(settings, progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".tmp{os.getpid()}")
    tmp.write_bytes(ref.to_bytes())
    os.replace(tmp, out)
    print(json.dumps({"task": args.task, "out": str(out), "bytes": out.stat().st_size,
                      "median_oracle": ref.median_oracle, "median_random": ref.median_random,
                      "eval_steps": int(ref.eval_X.shape[0]), "build_s": round(time.perf_counter() - t0, 1),
                      "key": settings.key()}))


if __name__ == "__main__":
    main()
