"""What a sweep worker does with one job: prepare a task's reference data, or train and evaluate one run.

A job is a frozen `jetx.sweep.jobs` value, so the same function serves the local process pool (one forked
process per job) and Ray (Ray's worker processes, reused across jobs). Every job runs pinned to one thread (torch,
OpenMP, MKL, OpenBLAS): parallelism comes from running one job per core, never from threads inside a
job, which would oversubscribe the cores and also change float results (the loop's bit-for-bit resume
relies on a fixed thread count).

Job kinds:

* ``prepare``: make (or find) the reference data of one `ReferenceSettings` (ORR medians and the
  evaluation dataset), copy it into the sweep's own cache folder, and calibrate the oracle temperature
  beta for each requested target error rate on that evaluation dataset;
* ``run``: `jetx.trainer.loop.online.train` (or `resume`, when a killed run's store exists) followed by
  `jetx.trainer.loop.evaluate.evaluate_run`, recording the sweep coordinates in the run store's ``sweep`` meta.

Every job writes its `JobResult` as JSON next to its output (``result_path``) and appends its output to
``log_path``; a failed job's result carries the one-line error.
"""

from __future__ import annotations

import json
import os
import resource
import socket
import sys
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from jetx.fs import sqlite_readonly_uri, write_bytes_atomic, write_text_atomic
from jetx.sweep.jobs import CalibratedBeta, Job, JobResult, PrepareJob, PrepareOutcome, RunJob, RunOutcome

THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                     "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS")}


# -- calibration ---------------------------------------------------------------------------------------


def eval_returns(ref: Any, gamma: float = 1.0) -> np.ndarray:
    """Oracle return of every evaluation-dataset trajectory, discounted as a myopic oracle sees it."""
    from jetx.trainer.flight.oracles import discounted_return

    traj = np.asarray(ref.eval_traj)
    rewards = np.asarray(ref.eval_oracle_rewards, dtype=np.float64)
    ids = np.unique(traj)
    # rows of one trajectory are contiguous and in time order (the trajectory-data contract)
    return np.array([discounted_return(rewards[traj == i], gamma) for i in ids])


def calibrate_error_rate(ref: Any, error_rate: float, gamma: float = 1.0, epsilon: float = 0.0) -> float:
    """The beta at which the oracle mislabels `error_rate` of all pairs of evaluation trajectories.

    The paper set beta "to give a desired error rate on the coverage datasets": every pair of the
    task's evaluation trajectories (oracle agents with graded action noise) counts once, with returns
    discounted by the oracle's gamma, which is what that oracle compares.
    """
    from jetx.trainer.flight.oracles import calibrate_beta

    rets = eval_returns(ref, gamma)
    i, j = np.triu_indices(rets.shape[0], k=1)
    return float(calibrate_beta(rets[i], rets[j], float(error_rate), float(epsilon)))


# -- process set-up --------------------------------------------------------------------------------------


def pin_threads() -> None:
    """One thread everywhere (environment for libraries not loaded yet, torch's own setters)."""
    os.environ.update(THREAD_ENV)
    import torch

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set, or inter-op work already started in this process
        pass


def _exit_with(pid: int | None) -> None:
    """End this process as soon as process `pid` (the sweep) ends, so a killed sweep leaves no orphans.

    The pool's processes are children of the fork server, not of the sweep, and the fork server lives on
    while they do, so the parent-death signal cannot be used; a daemon thread waits on a pidfd of the
    sweep process instead (Linux >= 5.3; elsewhere it polls the pid every second).
    """
    if not pid:
        return
    import select
    import threading

    def watch() -> None:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            os._exit(1)
        except (AttributeError, OSError):
            fd = None
        if fd is not None:
            select.select([fd], [], [])  # readable once the process has ended
        else:
            while True:
                time.sleep(1.0)
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
        os._exit(1)  # like SIGKILL: the run store keeps every committed episode

    threading.Thread(target=watch, name="jetx-sweep-watchdog", daemon=True).start()


@contextmanager
def _output_to(log_path: str | None) -> Iterator[None]:
    """Send file descriptors 1 and 2 (C libraries' output too) to the job's log, then restore them.

    Restoring matters under Ray, whose worker processes run many jobs and log to their own files.
    """
    if not log_path:
        yield
        return
    Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])


def _reset_peak_memory() -> None:
    """Reset this process's peak-RSS mark (Linux clear_refs 5), so a reused worker reports per job."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _memory() -> dict[str, float | None]:
    """Peak resident set since the job started (MB) and the proportional set size now (MB: shared pages,
    such as the libraries a fork server loaded once, split between the processes using them)."""
    # ru_maxrss: KiB on Linux, bytes on macOS; never reset, so VmHWM (resettable) is preferred below
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2.0**20 if sys.platform == "darwin" else 1024.0)
    pss = None
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                peak = float(line.split()[1]) / 1024.0
        for line in Path("/proc/self/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                pss = float(line.split()[1]) / 1024.0
                break
    except OSError:
        pass
    return {"max_rss_mb": round(peak, 1), "pss_mb": None if pss is None else round(pss, 1)}


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (a reader never sees half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(data, sort_keys=True, indent=1))


# -- the jobs ---------------------------------------------------------------------------------------


def _prepare(job: PrepareJob) -> PrepareOutcome:
    from jetx.trainer.loop.config import TrainConfig
    from jetx.trainer.loop.online import reference_settings
    from jetx.trainer.loop.orr_reference import cache_path, load_reference

    cfg = TrainConfig.from_dict(job.config, source=f"sweep job {job.name}")
    settings = reference_settings(cfg)
    t0 = time.perf_counter()
    ref, origin = load_reference(settings)  # the user's cache first: a second sweep reuses the data
    dest = Path(job.cache_dir) / cache_path(settings).name
    if not dest.is_file():
        dest.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(dest, ref.to_bytes())
    betas = tuple(CalibratedBeta(error_rate, gamma, epsilon, calibrate_error_rate(ref, error_rate, gamma, epsilon))
                  for error_rate, gamma, epsilon in job.targets)
    return PrepareOutcome(job.key, cfg.task, origin, time.perf_counter() - t0, ref.median_oracle, ref.median_random,
                          int(np.unique(ref.eval_traj).shape[0]), betas)


def _usable_store(run_dir: Path) -> bool:
    """Whether a run folder's store can be resumed; an unreadable or empty one is removed instead.

    A process killed while creating its store can leave an SQLite file without the run's tables; such a
    file holds nothing worth keeping (no episode was committed), so the run starts afresh.
    """
    from jetx.errors import JetxError
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore, store_path

    path = store_path(run_dir)
    if not path.exists():
        return False
    try:
        with RunStore.open(path, readonly=True) as store:
            load_config(store)
            return True
    except JetxError:
        pass
    except Exception:  # sqlite3.DatabaseError on a torn file
        pass
    try:
        import sqlite3

        conn = sqlite3.connect(sqlite_readonly_uri(path), uri=True)
        n = conn.execute("SELECT COUNT(*) FROM trajectories").fetchone()[0]
        conn.close()
    except Exception:
        n = 0
    if n:
        raise JetxError(f"{run_dir}: run store holds {n} trajectories but cannot be resumed; move it away")
    for suffix in ("", "-wal", "-shm"):
        p = Path(str(path) + suffix)
        if p.exists():
            p.unlink()
    return False


def _run(job: RunJob) -> RunOutcome:
    from jetx.errors import JetxError
    from jetx.trainer.loop.evaluate import evaluate_run, stored_evaluation
    from jetx.trainer.loop.config import TrainConfig
    from jetx.trainer.loop.online import resume, train
    from jetx.trainer.loop.store import RunStore

    run_dir = Path(job.run_dir)
    cfg = TrainConfig.from_dict(job.config, source=f"sweep job {job.name}")
    t0 = time.perf_counter()
    if _usable_store(run_dir):
        res = resume(run_dir)
        if res.config.to_dict() != cfg.to_dict():
            raise JetxError(f"{run_dir}: holds a run with other settings than the sweep's")
    else:
        res = train(cfg, run_dir)
    t_train = time.perf_counter() - t0
    with RunStore.open(run_dir, readonly=False) as store:
        store.set_meta("sweep", job.sweep_meta)
    t1 = time.perf_counter()
    ev = evaluate_run(run_dir, rollouts=job.eval_rollouts, save=True)
    t_eval = time.perf_counter() - t1
    with RunStore.open(run_dir, readonly=True) as store:
        saved = stored_evaluation(store, job.eval_rollouts)
        last = store.last_metrics() or {}
    if saved is None:
        raise JetxError(f"{run_dir}: the evaluation result could not be saved in the run store")
    return RunOutcome(ev["orr"], res.episodes_done, res.resumed_from, t_train, t_eval, res.timings,
                      last.get("eval_kendall"), last.get("eval_pearson"), last.get("n_leaves"))


def execute_job(job: Job) -> JobResult:
    """Run one job in this process and return its result (never raises: failures are results)."""
    from jetx.errors import JetxError

    os.environ.update(job.env)
    pin_threads()
    _reset_peak_memory()
    t0, c0 = time.perf_counter(), time.process_time()
    started = time.time()
    outcome: PrepareOutcome | RunOutcome | None = None
    error = None
    try:
        outcome = _prepare(job) if isinstance(job, PrepareJob) else _run(job)
    except JetxError as exc:
        error = str(exc)
    except BaseException as exc:  # a crash must become a failed result, not a hung sweep
        traceback.print_exc()
        msg = str(exc).splitlines()[0] if str(exc) else ""
        error = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {msg}".rstrip(": ")
    # cpu_s / wall_s stays at or below 1 for a single-threaded job (below when the core is contended)
    result = JobResult(job.kind, job.name, "failed" if outcome is None else "finished", error, outcome,
                       pid=os.getpid(), host=socket.gethostname(), started=started,
                       wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, **_memory())
    if job.result_path:
        write_json(job.result_path, result.to_dict())
    return result


def process_main(job: Job, watch_pid: int | None = None) -> None:
    """Entry point of a local pool process: one job, output to its log, exit code 1 on failure.

    `watch_pid`: the sweep's process, whose end ends this one too.
    """
    _exit_with(watch_pid)
    with _output_to(job.log_path):
        result = execute_job(job)
    os._exit(0 if result.finished else 1)


def ray_main(job: Job) -> JobResult:
    """Entry point of a Ray task (in a Ray worker process that may serve several jobs in turn)."""
    with _output_to(job.log_path):
        return execute_job(job)


def preload() -> None:
    """Import the heavy libraries once in the fork server, so each forked job starts in milliseconds."""
    import importlib

    os.environ.update(THREAD_ENV)
    for name in ("torch", "scipy.stats", "jetx.trainer.loop.online", "jetx.trainer.loop.evaluate", "jetx.trainer.loop.orr_reference",
                 "jetx.trainer.flight.tasks", "jetx.trainer.pets.agent", "jetx.trainer.loop.metrics", "jetx.trainer.reward.fit",
                 "jetx.trainer.reward.nn", "jetx.trainer.reward.models"):
        try:
            importlib.import_module(name)
        except Exception:  # a module another part of jetx renamed: its job imports it (and reports) itself
            pass
    import torch

    # the first optimizer pulls in torch's compile machinery (seconds of imports); no threads are started
    torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1e-3)

