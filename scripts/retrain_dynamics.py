"""Retrain the three dynamics ensembles to the paper's budget in chunks that survive interruptions.

The paper trains each member on 1e5 minibatches of 256. On a 2-core machine without a GPU that is hours
per task, more than one working session, so this script trains for at most ``--minutes`` per call and
continues from its own last checkpoint the next time (``jetx pretrain --init``), until every task's
ensemble has seen ``--steps`` minibatches. Checkpoints live in ``--dir`` (default studies/dynamics/,
committed, about 1 MB each); the transitions cache is rebuilt deterministically (seed 0) when missing.
When a task is done, copy its file to jetx/assets/dynamics_<task>.pt (``--install``).

    python scripts/retrain_dynamics.py --minutes 100            # train what is left, in order
    python scripts/retrain_dynamics.py --tasks chase --minutes 100   # a second call beside it, on another core
    python scripts/retrain_dynamics.py --status                 # steps done per task
    python scripts/retrain_dynamics.py --install                # copy finished ensembles to jetx/assets

Continuing resets Adam's moment estimates at each chunk boundary (the weights and the input / output
normalisation carry over); docs/pets.md records the chunks of the shipped files.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("land", "follow", "chase")


def steps_done(path: Path) -> int:
    """Minibatches behind the best checkpoint in `path` (0 when there is none)."""
    if not path.exists():
        return 0
    import torch

    meta = torch.load(path, map_location="cpu", weights_only=True).get("meta", {})
    return int(meta.get("total_steps", meta.get("best_step", 0)))


@contextlib.contextmanager
def task_lock(folder: Path, task: str):
    """Yield True while this process holds `task`'s training lock, False when another call holds it.

    Two calls may run at once (one per core, on different tasks); without the lock the second one, going
    through the tasks in order, would start a task the first is training and overwrite its checkpoint.
    """
    with open(folder / f".dynamics_{task}.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--steps", type=int, default=100_000, help="minibatches per member in all (paper: 1e5)")
    ap.add_argument("--minutes", type=float, default=60.0, help="training time budget of this call")
    ap.add_argument("--dir", default=str(ROOT / "studies" / "dynamics"))
    ap.add_argument("--cache", default="/tmp/jetx-dynamics-data", help="folder of the transitions caches")
    ap.add_argument("--activation", default="silu")
    ap.add_argument("--status", action="store_true")
    ap.add_argument("--install", action="store_true")
    args = ap.parse_args()
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    status = {t: steps_done(folder / f"dynamics_{t}.pt") for t in tasks}
    if args.status or args.install:
        for t in tasks:
            if args.install and status[t] >= args.steps:
                shutil.copyfile(folder / f"dynamics_{t}.pt", ROOT / "jetx" / "assets" / f"dynamics_{t}.pt")
        print(json.dumps({"steps_done": status, "target": args.steps}))
        return
    deadline = time.time() + 60.0 * args.minutes
    for t in tasks:
        left = args.steps - status[t]
        minutes = (deadline - time.time()) / 60.0
        if left <= 0:
            continue
        if minutes < 2.0:
            break
        out = folder / f"dynamics_{t}.pt"
        with task_lock(folder, t) as mine:
            if not mine:
                print(f"{t}: being trained by another call; skipped", flush=True)
                continue
            status[t] = steps_done(out)  # read again under the lock: the other call may have finished it
            left = args.steps - status[t]
            if left <= 0:
                continue
            cmd = [sys.executable, "-m", "jetx.cli", "pretrain", "--task", t, "--activation", args.activation,
                   "--steps", str(left), "--patience", "0", "--threads", "1", "--max-minutes", f"{minutes:.1f}",
                   "--data", str(Path(args.cache) / f"data_{t}.npz"), "--out", str(out)]
            if out.exists():
                cmd += ["--init", str(out)]
            print(" ".join(cmd), flush=True)
            subprocess.run(cmd, cwd=ROOT, check=True)
            status[t] = steps_done(out)
    print(json.dumps({"steps_done": status, "target": args.steps}))


if __name__ == "__main__":
    main()
