"""Run a long sweep from a fixed commit, committing each finished run's results file as it lands.

A study of many CPU-hours outlives a working session and maybe the machine. This script keeps it safe
from both and from the work going on beside it:

* the sweep runs in its own `git worktree` of the study's fixed commit (``--commit``), so later edits to
  this checkout cannot change the code under the study;
* results files already committed here (``--results``, e.g. docs/results/table1) are copied into the
  worktree first, so `jetx sweep` skips the runs they record (same commit, same settings) even when the
  run folders are gone (a new machine);
* every ``--every`` seconds, new or changed results files are copied back here and committed (only that
  folder: `git commit -- FOLDER`), so a stop loses only the runs in flight;
* the spec is this checkout's (``--spec``, copied into the worktree at each start), the code the
  commit's: a study can be narrowed while it runs (a model taken out of `models`) and continues the
  same way on a new machine; the runs it keeps are the same runs, with the same settings.

    python scripts/run_study.py --spec sweeps/table1.toml --commit 1a2b3c4 --results docs/results/table1
    python scripts/run_study.py ... --workers 1          # leave a core free
    python scripts/run_study.py ... --no-commit          # copy back, but leave committing to you
    python scripts/run_study.py ... --models tree        # the spec's tree runs first, the rest later

``--models`` only orders the work: the runs it leaves out are still the study's and run at a later
start without it (the results folder keeps the whole spec's manifest; the narrowed one stays in the
worktree). Use it to finish the cheap columns another study compares against before the costly ones.

The worktree defaults to ../jetx-study-<spec name>-<commit> beside this checkout, the run folders to
runs/sweeps/<spec name> inside it (not committed). The sweep's own output goes to
<worktree>/runs/sweeps/<name>.log. Ctrl-C stops the sweep (its runs stay resumable) after
a last copy and commit.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fail(message: str) -> None:
    """Exit with a one-line error (code 2: bad input)."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def git(*args: str, cwd: Path = ROOT, check: bool = True) -> str:
    """Run git in `cwd` and return its stdout (stripped)."""
    out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    if check and out.returncode != 0:
        fail(f"git {' '.join(args)}: {out.stderr.strip() or out.stdout.strip()}")
    return out.stdout.strip()


def ensure_worktree(path: Path, commit: str) -> None:
    """A detached worktree of `commit` at `path` (made if missing; refused if it holds another commit)."""
    if path.exists():
        head = git("rev-parse", "HEAD", cwd=path)
        if head != commit:
            fail(f"{path} is a worktree of {head[:12]}, not the study's commit {commit[:12]}")
        if git("status", "--porcelain", "--untracked-files=no", "--", "jetx", cwd=path):
            fail(f"{path} has uncommitted changes under jetx/: its runs would be made by unknown code")
        return
    git("worktree", "add", "--detach", str(path), commit)


def sync(src: Path, dst: Path, skip: tuple[str, ...] = ()) -> list[str]:
    """Copy the JSON files of `src` that are new or differ into `dst` (but not those named in `skip`);
    their names."""
    dst.mkdir(parents=True, exist_ok=True)
    changed = []
    for f in sorted(src.glob("*.json")):
        if f.name in skip:
            continue
        g = dst / f.name
        if not g.exists() or not filecmp.cmp(f, g, shallow=False):
            tmp = g.with_suffix(".json.tmp")
            shutil.copyfile(f, tmp)
            tmp.replace(g)
            changed.append(f.name)
    return changed


def narrow_models(spec_file: Path, models: list[str]) -> None:
    """Rewrite the `models` list of the sweep spec at `spec_file` to `models`, a subset of its own."""
    text = spec_file.read_text()
    have = tomllib.loads(text).get("sweep", {}).get("models", [])
    unknown = [m for m in models if m not in have]
    if unknown:
        fail(f"--models: {', '.join(unknown)} not in the spec's models ({', '.join(have)})")
    line = "models = [" + ", ".join(f'"{m}"' for m in models) + "]"
    new, n = re.subn(r"^models\s*=\s*\[[^\]]*\]", line, text, count=1, flags=re.MULTILINE)
    if n != 1 or tomllib.loads(new)["sweep"]["models"] != models:
        fail(f"--models: could not rewrite the models list of {spec_file}")
    spec_file.write_text(new)


def commit_results(folder: Path, changed: list[str]) -> None:
    """Commit `folder` alone in this checkout (nothing else that is staged or modified)."""
    rel = folder.relative_to(ROOT)
    git("add", "--", str(rel))
    if not git("status", "--porcelain", "--", str(rel)):
        return
    n = len(list(folder.glob("*.json")))
    for attempt in range(3):  # another git command may hold the index lock for a moment
        out = subprocess.run(["git", "commit", "-q", "-m", f"{rel}: {n} files ({len(changed)} new or updated)",
                              "--", str(rel)], cwd=ROOT, capture_output=True, text=True)
        if out.returncode == 0:
            return
        time.sleep(5.0 * (attempt + 1))
    print(f"warning: could not commit {rel}: {out.stderr.strip()}", file=sys.stderr, flush=True)


def _default_sigint() -> None:
    """In the sweep's process: Ctrl-C raises KeyboardInterrupt again. A study started in the background
    (`nohup ... &` from a script) inherits SIGINT ignored, and the sweep would never hear the stop."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", required=True, help="sweep spec, relative to the repository root")
    ap.add_argument("--commit", required=True, help="the study's fixed commit (any name git knows)")
    ap.add_argument("--results", required=True, help="results folder, relative to the repository root")
    ap.add_argument("--worktree", default=None, help="where the study's worktree lives")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--every", type=float, default=300.0, help="seconds between copies back")
    ap.add_argument("--no-commit", action="store_true")
    ap.add_argument("--models", default=None,
                    help="comma-separated: run only these of the spec's models at this start")
    args = ap.parse_args()
    if not (ROOT / args.spec).is_file():
        fail(f"no sweep spec {args.spec}")
    if args.workers < 1 or args.every <= 0:
        fail("--workers and --every must be positive")
    commit = git("rev-parse", "--verify", f"{args.commit}^{{commit}}")
    name = Path(args.spec).stem
    wt = Path(args.worktree) if args.worktree else ROOT.parent / f"jetx-study-{name}-{commit[:8]}"
    ensure_worktree(wt.resolve(), commit)
    spec_there = wt / args.spec
    spec_there.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(ROOT / args.spec, spec_there)  # outside jetx/: the worktree's code stays the commit's
    skip: tuple[str, ...] = ()
    if args.models:
        narrow_models(spec_there, [m.strip() for m in args.models.split(",") if m.strip()])
        skip = ("sweep.json",)  # the narrowed plan's manifest is not the study's
    here, there = ROOT / args.results, wt / args.results
    copied = sync(here, there) if here.is_dir() else []
    print(f"study {name} at {commit[:12]} in {wt}; {len(copied)} committed results files copied in", flush=True)
    out = wt / "runs" / "sweeps" / name
    out.parent.mkdir(parents=True, exist_ok=True)
    log_path = out.parent / f"{name}.log"  # beside the sweep folder: `jetx sweep` wants that folder its own
    log = open(log_path, "a")
    env = {**os.environ, "PYTHONPATH": str(wt)}  # the worktree's jetx, not this checkout's
    proc = subprocess.Popen([sys.executable, "-m", "jetx.cli", "sweep", args.spec, "--out", str(out),
                             "--results", args.results, "--workers", str(args.workers)],
                            cwd=wt, env=env, stdout=log, stderr=subprocess.STDOUT,
                            preexec_fn=_default_sigint)
    stop = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stop
        stop = True
        proc.send_signal(signal.SIGINT)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    while True:
        done = proc.poll() is not None
        deadline = time.time() + args.every
        while not done and not stop and time.time() < deadline:
            time.sleep(1.0)
            done = proc.poll() is not None
        changed = sync(there, here, skip) if there.is_dir() else []
        if changed:
            print(f"{time.strftime('%H:%M:%S')} {len(changed)} results files back: {', '.join(changed[:6])}"
                  + (" ..." if len(changed) > 6 else ""), flush=True)
            if not args.no_commit:
                commit_results(here, changed)
        if done or stop:
            break
    rc = proc.wait()
    print(f"sweep exited with {rc}; log: {log_path}", flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())
