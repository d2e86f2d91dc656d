"""Benchmark of recorded-sortie import and live grading; prints a JSON object last.

* import: a generated ACMI recording of `--aircraft` (50) jets at 10 Hz, every frame a full 9-field T
  (the costlier case: delta-encoded files are smaller per sample), grown to `--mb` (100) MB, imported for one ego / reference pair (`jetx.sorties.tables.import_sorties`:
  read, parse every line, decode the pair, estimate, features). Goal: <= 10 s.
* live: `--objects` (100) jets at 10 Hz fed to `LiveGrader` for `--live-s` (120) stream seconds; the CPU time
  it takes per stream second is the share of a core live grading needs. Goal: <= 5%.

Run: cpuslot python benchmarks/bench_import.py
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

HEAD = ("FileType=text/acmi/tacview\nFileVersion=2.2\n0,ReferenceTime=2024-05-01T09:00:00Z\n"
        "0,ReferenceLongitude=41\n0,ReferenceLatitude=42\n")


def frames(n_objects: int, t0: float, t1: float, rate_hz: float = 10.0):
    """ACMI frame texts of `n_objects` jets circling at 200 m/s, from t0 to t1 (s)."""
    k = np.arange(n_objects)
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        ang = 0.02 * t + k
        lon = 0.5 + 0.03 * np.cos(ang) + 0.001 * k
        lat = 0.5 + 0.02 * np.sin(ang)
        alt = 3000.0 + 10 * k + 50 * np.sin(0.1 * t)
        yaw = (np.degrees(ang) + 90) % 360
        lines = [f"#{t:.2f}"]
        for i in range(n_objects):
            first = t == t0
            tail = f",Type=Air+FixedWing,Name=F-16C_50,Pilot=P{i}" if first else ""
            lines.append(f"{i + 0x101:x},T={lon[i]:.7f}|{lat[i]:.7f}|{alt[i]:.2f}|30.0|2.1|{yaw[i]:.1f}"
                         f"|{1000 * lon[i]:.2f}|{1000 * lat[i]:.2f}|{yaw[i]:.1f}{tail}")
        yield "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mb", type=float, default=100.0)
    ap.add_argument("--aircraft", type=int, default=50)
    ap.add_argument("--objects", type=int, default=100)
    ap.add_argument("--live-s", type=float, default=120.0)
    args = ap.parse_args()
    from jetx.sorties.live import LiveGrader
    from jetx.sorties.tables import import_sorties
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.reward.tree import RewardTree

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.txt.acmi"
        size, t = 0, 0.0
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(HEAD)
            while size < args.mb * 1e6:
                for chunk in frames(args.aircraft, t, t + 60.0):
                    fh.write(chunk)
                    size += len(chunk)
                t += 60.0
        t_start = time.perf_counter()
        cpu_start = time.process_time()
        result = import_sorties([path], "chase", "P0", "P1")
        import_s = time.perf_counter() - t_start
        import_cpu = time.process_time() - cpu_start
        steps = sum(s.steps for s in result.sorties)

    tree = RewardTree.single_leaf(FEATURE_NAMES, -1.0)
    grader = LiveGrader(tree, "chase", "P0", "P1")
    stream = [c.encode() for c in frames(args.objects, 0.0, args.live_s)]
    cpu0 = time.process_time()
    grader.feed(HEAD.encode())
    for chunk in stream:
        grader.feed(chunk)
    graded = grader.close()
    live_cpu = time.process_time() - cpu0
    print(json.dumps({
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}",
        "recording_mb": round(size / 1e6, 1), "aircraft": args.aircraft, "recording_s": t,
        "import_s": round(import_s, 2), "import_cpu_s": round(import_cpu, 2), "import_steps": steps,
        "import_goal_s": 10.0,
        "live_objects": args.objects, "live_stream_s": args.live_s, "live_cpu_s": round(live_cpu, 3),
        "live_core_share": round(live_cpu / args.live_s, 4), "live_goal_share": 0.05,
        "live_episodes": len(graded), "live_steps": sum(g.steps for g in graded),
        "live_return_per_step": None if not graded else graded[0].ret / max(graded[0].steps, 1),
    }))


if __name__ == "__main__":
    main()
