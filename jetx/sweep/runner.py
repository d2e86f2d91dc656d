"""`jetx sweep`: run every run of a sweep spec, in parallel, resumably, locally or on a Ray cluster.

Layout of an output folder ``OUT``::

    OUT/sweep.json            manifest: the spec, every run's coordinates and calibrated beta
    OUT/sweep.lock            held while a `jetx sweep` process works on OUT
    OUT/cache/                the sweep's reference data (ORR medians, evaluation datasets) and the
                              calibration results, shared by all its runs
    OUT/runs/NAME/            one ordinary run folder per run (run.sqlite: `jetx runs`, `jetx report`,
                              `jetx explain` all work on it), plus sweep_result.json and sweep.log
    OUT/results/NAME.json     each finished run's compact result (`jetx.sweep.results`), written as it
                              finishes (``--results DIR`` puts them elsewhere, e.g. a docs/results/
                              folder to commit as the study goes), with a copy of the manifest

Phases:

1. **prepare**: one job per distinct reference-data setting (normally one per task) makes or finds the
   task's reference data and calibrates beta for each target error rate on its evaluation dataset;
2. **runs**: one job per unfinished run: `train` (or `resume` for a killed run) then `evaluate_run`,
   part-done runs first, then longest first, equally long ones seed by seed. A run is finished when its store says so and holds the sweep's evaluation.

Re-running the same command skips finished runs and resumes the others from their last committed
episode (the loop's resume is exact, so a killed-and-resumed run ends with the same numbers as an
uninterrupted one); a run whose folder is missing but whose results file records it finished by this
very commit with these settings is skipped too (`jetx.sweep.results.finished_result`). Backends: a local pool of processes (default; one forked process per job, at most
``workers`` at once, each pinned to one thread) or Ray (``--ray local|auto|ADDRESS``; one Ray task with
``num_cpus=1`` per job). Both call `jetx.sweep.worker.execute_job`.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import sys
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

from jetx.errors import JetxError
from jetx.sweep.spec import RunPlan, SweepSpec, load_spec
from jetx.sweep.worker import THREAD_ENV, write_json
from jetx.trainer.loop.lock import sweep_lock

MANIFEST = "sweep.json"
MANIFEST_FORMAT = "jetx.sweep"
MANIFEST_VERSION = 1
RESULT_FILE = "sweep_result.json"
LOG_FILE = "sweep.log"


def available_cores() -> int:
    """Cores this process may use (CPU affinity, so containers and taskset are respected)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


@dataclass
class SweepSummary:
    """What `run_sweep` hands back."""

    out: Path
    name: str
    backend: str
    workers: int
    total: int
    skipped: list[str] = field(default_factory=list)   # finished before this process started
    from_results: list[str] = field(default_factory=list)  # of those, known from a results file alone
    results_dir: Path | None = None  # where the results files are
    executed: list[str] = field(default_factory=list)  # run (started or resumed) by this process
    resumed: list[str] = field(default_factory=list)   # of those, continued from a killed run
    failed: dict[str, str] = field(default_factory=dict)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def finished(self) -> int:
        """Runs finished now (skipped plus newly finished)."""
        return len(self.skipped) + len([n for n in self.executed if n not in self.failed])


# -- the output folder -------------------------------------------------------------------------------


def read_manifest(out: Path) -> dict[str, Any] | None:
    """The manifest of a sweep folder, or None if there is none; JetxError if it is not one."""
    path = Path(out) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise JetxError(f"{path}: not a jetx sweep manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise JetxError(f"{path}: not a jetx sweep manifest")
    if int(data.get("version", 0)) > MANIFEST_VERSION:
        raise JetxError(f"{path}: sweep manifest version {data['version']} is newer than this jetx supports")
    return data


def check_output(out: Path, spec: SweepSpec) -> dict[str, Any] | None:
    """JetxError unless `out` is new, empty, or holds this same sweep (by name); its manifest if any."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise JetxError(f"{out}: exists and is not a folder")
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is not None:
        if manifest.get("name") != spec.name:
            raise JetxError(f"{out} holds another sweep ({manifest.get('name')!r}, from "
                            f"{manifest.get('spec_file')}); choose another --out")
        return manifest
    if out.is_dir() and any(out.iterdir()):
        raise JetxError(f"{out} is not empty and holds no jetx sweep; choose an empty or new --out folder")
    return None


# -- run state -----------------------------------------------------------------------------------------


def run_state(run_dir: Path, eval_rollouts: int) -> tuple[str, int]:
    """('finished' | 'partial' | 'new', episodes committed) of one run folder."""
    from jetx.trainer.loop.evaluate import stored_evaluation
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return "new", 0
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            cfg = load_config(store)
            done = len(store.online_episodes())
            finished = (store.status == "finished" and done == cfg.episodes
                        and stored_evaluation(store, eval_rollouts) is not None)
            return ("finished" if finished else "partial"), done
    except Exception:  # torn or foreign file: the worker decides (restart if empty, else error)
        return "partial", 0


def episodes_done(run_dir: Path) -> int:
    """Committed episodes of a run, read cheaply from its store (0 if unreadable right now)."""
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return 0
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            return int(store.get_meta("episodes_done", 0) or 0)
    except Exception:
        return 0


def _check_existing(run_dir: Path, want: dict[str, Any], name: str) -> None:
    """JetxError if a run folder already holds a run with other settings than planned."""
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            have = load_config(store).to_dict()
    except JetxError:
        return  # unreadable or empty: the worker restarts it or reports it
    for key in sorted(set(have) | set(want)):
        if have.get(key) != want.get(key):
            raise JetxError(f"{run_dir}: run {name} was made with {key} = {have.get(key)!r} but the spec now "
                            f"gives {want.get(key)!r}; restore the spec or use another --out")


# -- backends ----------------------------------------------------------------------------------------


class LocalPool:
    """At most `workers` jobs at once, each in its own process forked from a preloaded fork server.

    One process per job (not a long-lived pool) isolates runs: a crash fails one run only, memory is
    returned after every run, and each job's peak memory is its own. The fork server has torch, JSBSim
    and the loop imported already, so a job starts in milliseconds instead of seconds.
    """

    name = "local"

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(["jetx.sweep._preload"])
        self._running: dict[str, tuple[Any, dict[str, Any]]] = {}

    def running(self) -> list[dict[str, Any]]:
        """Jobs in flight."""
        return [job for _, job in self._running.values()]

    def submit(self, job: dict[str, Any]) -> None:
        """Start a job now (the caller keeps within `slots`)."""
        from jetx.sweep.worker import process_main

        Path(job["result_path"]).unlink(missing_ok=True)
        job = {**job, "watch_pid": os.getpid()}
        proc = self._ctx.Process(target=process_main, args=(job,), name=f"jetx-sweep-{job['name']}", daemon=False)
        with _main_module_hidden():
            proc.start()
        self._running[job["name"]] = (proc, job)

    def collect(self, timeout: float) -> list[tuple[dict[str, Any], dict[str, Any]]]:
        """Jobs that ended, with their results (waits up to `timeout` seconds for one)."""
        from multiprocessing.connection import wait

        if not self._running:
            time.sleep(timeout)
            return []
        wait([p.sentinel for p, _ in self._running.values()], timeout=timeout)
        done = []
        for name, (proc, job) in list(self._running.items()):
            if proc.exitcode is None:
                continue
            proc.join()
            del self._running[name]
            done.append((job, _read_result(job, f"worker process exited with code {proc.exitcode}")))
        return done

    def stop(self, grace_s: float = 10.0) -> None:
        """Let jobs interrupted with Ctrl-C finish writing, then end whatever is left."""
        deadline = time.time() + grace_s
        for proc, _ in self._running.values():
            proc.join(max(0.0, deadline - time.time()))
        for proc, _ in self._running.values():
            if proc.is_alive():
                proc.terminate()  # stores are crash-safe: the run resumes from its last episode
                proc.join(5.0)
        self._running.clear()

    def close(self) -> None:
        """Nothing to release (the fork server ends with this process)."""


@contextmanager
def _main_module_hidden() -> Iterator[None]:
    """Keep a started process from re-running the parent's ``__main__`` (as spawn-style starts do).

    The job's target lives in `jetx.sweep.worker`, so the child never needs the parent's main module;
    without this, a script calling `run_sweep` without an ``if __name__ == "__main__"`` guard would start
    a sweep in every child.
    """
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if main is not None and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            main.__dict__["__spec__"] = None
        yield
    finally:
        if main is not None:
            main.__dict__.pop("__spec__", None)
            main.__dict__.update(saved)


def _read_result(job: dict[str, Any], fallback: str) -> dict[str, Any]:
    try:
        result = json.loads(Path(job["result_path"]).read_text())
        if isinstance(result, dict) and result.get("name") == job["name"]:
            return result
    except (OSError, json.JSONDecodeError):
        pass
    return {"kind": job["kind"], "name": job["name"], "status": "failed",
            "error": f"{fallback}; see {job.get('log_path')}"}


def parse_ray_address(address: str) -> tuple[str, int]:
    """(host, port) of 'HOST:PORT' or 'ray://HOST:PORT' (Ray Client; default port 10001)."""
    rest = address
    default = 6379
    if "://" in address:
        scheme, rest = address.split("://", 1)
        if scheme != "ray":
            raise JetxError(f"--ray {address}: expected auto, local, HOST:PORT or ray://HOST:PORT")
        default = 10001
    host, _, port = rest.rstrip("/").rpartition(":")
    if not host:
        host, port = rest.rstrip("/"), str(default)
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise JetxError(f"--ray {address}: bad port {port!r}; expected HOST:PORT or ray://HOST:PORT")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """JetxError (one line) unless a TCP connection to the Ray address opens within `timeout_s`."""
    host, port = parse_ray_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except socket.gaierror:
        raise JetxError(f"--ray {address}: unknown host {host!r}") from None
    except (TimeoutError, socket.timeout):
        raise JetxError(f"--ray {address}: no answer from {host}:{port} within {timeout_s:g} s "
                        "(is the Ray head running and the port open?)") from None
    except OSError as exc:
        raise JetxError(f"--ray {address}: cannot reach a Ray cluster at {host}:{port} "
                        f"({exc.strerror or exc})") from None


@contextmanager
def _stderr_silenced() -> Iterator[None]:
    """Send file descriptor 2 to /dev/null for the duration (C extensions' logs included)."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


class RayPool:
    """Jobs as Ray tasks (num_cpus=1 each), at most `slots` in flight."""

    name = "ray"

    def __init__(self, address: str, workers: int | None) -> None:
        try:
            import ray
        except ImportError:
            raise JetxError("--ray needs Ray, which is not installed: pip install 'jetx[cluster]'") from None
        self.ray = ray
        quiet = dict(log_to_driver=False, configure_logging=True, logging_level="ERROR")
        try:
            with _stderr_silenced():  # Ray's C++ core logs every failed retry on fd 2
                self._init(address, workers, quiet)
        except JetxError:
            raise
        except (ConnectionError, RuntimeError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            hint = " (start one with `ray start --head`, or use --ray local)" if address == "auto" else ""
            raise JetxError(f"--ray {address}: cannot connect to a Ray cluster: {first}{hint}") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = max(1, min(workers, cpus) if workers else cpus)
        self.address = address
        from jetx.sweep.worker import ray_main

        # Ray reuses its worker processes across jobs (fresh ones per job cost seconds of imports each);
        # runs share nothing but read-only caches, and each job resets the peak-memory mark it reports.
        # One retry covers a lost node: the retried run resumes from its store.
        self._remote = ray.remote(num_cpus=1, max_retries=1)(ray_main)
        self._running: dict[Any, dict[str, Any]] = {}

    def _init(self, address: str, workers: int | None, quiet: dict[str, Any]) -> None:
        ray = self.ray
        if address == "local":
            # a private single-machine cluster, gone when the sweep ends
            ray.init(num_cpus=workers or available_cores(), include_dashboard=False, **quiet)
        elif address == "auto":
            ray.init(address="auto", **quiet)
        else:
            check_reachable(address)
            ray.init(address=address, **quiet)

    def running(self) -> list[dict[str, Any]]:
        """Jobs in flight."""
        return list(self._running.values())

    def submit(self, job: dict[str, Any]) -> None:
        """Queue a job on the cluster."""
        Path(job["result_path"]).unlink(missing_ok=True)
        self._running[self._remote.remote(job)] = job

    def collect(self, timeout: float) -> list[tuple[dict[str, Any], dict[str, Any]]]:
        """Jobs that ended, with their results (waits up to `timeout` seconds for one)."""
        if not self._running:
            time.sleep(timeout)
            return []
        ready, _ = self.ray.wait(list(self._running), num_returns=len(self._running), timeout=timeout)
        done = []
        for ref in ready:
            job = self._running.pop(ref)
            try:
                result = self.ray.get(ref)
            except Exception as exc:  # worker crash, node loss: a failed run, the sweep goes on
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                result = _read_result(job, f"Ray task failed: {type(exc).__name__} {first}".strip())
            done.append((job, result))
        return done

    def stop(self, grace_s: float = 10.0) -> None:
        """Cancel queued and running tasks (their stores stay resumable)."""
        for ref in list(self._running):
            try:
                self.ray.cancel(ref, force=True)
            except Exception:
                pass
        self._running.clear()

    def close(self) -> None:
        """Disconnect from (or shut down the private) Ray cluster."""
        self.ray.shutdown()


# -- progress view ------------------------------------------------------------------------------------


class SweepView:
    """The rich progress view: runs done / running / failed / skipped, episodes, elapsed, ETA.

    The ETA divides the episodes still to fly by the episode rate this process has achieved so far
    (in-flight runs' progress is read from their stores), so it accounts for the parallelism in use.
    """

    def __init__(self, name: str, total: int, skipped: int, units_total: int, units_done: int,
                 backend: str, slots: int, quiet: bool) -> None:
        self.name, self.total, self.skipped = name, total, skipped
        self.units_total, self.units_start = units_total, units_done
        self.units_closed = units_done  # units of runs no longer in flight
        self.inflight: dict[str, tuple[Path, int, int]] = {}  # name -> (run dir, episodes at start, episodes)
        self.done = self.failed = 0
        self.backend, self.slots, self.quiet = backend, slots, quiet
        self.t0 = time.time()
        self._last_poll = 0.0
        self._live: Any = None
        self._console: Any = None
        if not quiet:
            from rich.console import Console

            self._console = Console(stderr=True, highlight=False)

    # phase messages

    def message(self, text: str) -> None:
        """A line above the live view (or on its own when quiet is off and there is no terminal)."""
        if self._console is not None:
            self._console.print(text)

    def __enter__(self) -> "SweepView":
        if self._console is not None and self._console.is_terminal:
            from rich.live import Live

            self._live = Live(self._render(), console=self._console, refresh_per_second=2, transient=False)
            self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._poll(force=True)
            self._live.update(self._render())
            self._live.stop()

    def started(self, job: dict[str, Any], episodes: int, done: int) -> None:
        """A run job was handed to the backend."""
        self.inflight[job["name"]] = (Path(job["run_dir"]), done, done)
        self.refresh()

    def finished(self, job: dict[str, Any], result: dict[str, Any], units: int) -> None:
        """A run job ended (units: its episodes plus evaluation rollouts, counted as done if it finished)."""
        _, start, _ = self.inflight.pop(job["name"], (None, 0, 0))
        if result.get("status") == "finished":
            self.done += 1
            self.units_closed += units - start
        else:
            self.failed += 1
        if self._live is None and self._console is not None:
            if result.get("status") == "finished":
                orr = result.get("orr")
                self._console.print(f"  done {job['name']}: ORR {'-' if orr is None else f'{orr:.3f}'}, "
                                    f"{result.get('wall_s', 0):.0f} s  [{self._counts()}]")
            else:
                self._console.print(f"  FAILED {job['name']}: {result.get('error')}  [{self._counts()}]")
        self.refresh()

    def refresh(self) -> None:
        """Re-read in-flight progress (at most every 2 s) and redraw."""
        self._poll()
        if self._live is not None:
            self._live.update(self._render())

    def _poll(self, force: bool = False) -> None:
        now = time.time()
        if not force and now - self._last_poll < 2.0:
            return
        self._last_poll = now
        for name, (run_dir, start, _) in list(self.inflight.items()):
            self.inflight[name] = (run_dir, start, max(start, episodes_done(run_dir)))

    def units_done(self) -> int:
        """Work units (episodes) done, counting in-flight runs' committed episodes."""
        return self.units_closed + sum(e - s for _, s, e in self.inflight.values())

    def eta_s(self) -> float | None:
        """Seconds left at the rate achieved so far, or None before any progress."""
        elapsed = time.time() - self.t0
        gained = self.units_done() - self.units_start
        if gained <= 0 or elapsed <= 0:
            return None
        return max(0.0, (self.units_total - self.units_done()) * elapsed / gained)

    def _counts(self) -> str:
        return (f"{self.skipped + self.done}/{self.total} done, {len(self.inflight)} running, "
                f"{self.failed} failed")

    def _render(self) -> Any:
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        elapsed = time.time() - self.t0
        eta = self.eta_s()
        head = Table.grid(padding=(0, 2))
        head.add_row(
            Text(f"sweep {self.name}", style="bold"),
            ProgressBar(total=max(1, self.total), completed=self.skipped + self.done, width=30),
            Text(f"runs {self.skipped + self.done}/{self.total} done ({self.skipped} skipped)  "
                 f"running {len(self.inflight)}  failed {self.failed}"),
        )
        head.add_row(
            Text(f"{self.backend}, {self.slots} workers", style="dim"), Text(""),
            Text(f"episodes (incl. eval) {self.units_done()}/{self.units_total}  elapsed {_hms(elapsed)}  "
                 f"ETA {'-' if eta is None else _hms(eta)}"),
        )
        rows = Table(show_header=True, header_style="dim", box=None, padding=(0, 2))
        rows.add_column("running")
        rows.add_column("episodes", justify="right")
        for name, (_, _, e) in list(self.inflight.items())[:16]:
            rows.add_row(name, str(e))
        return Group(head, rows) if self.inflight else head


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


# -- the sweep ---------------------------------------------------------------------------------------


def _job_common(kind: str, name: str, folder: Path, env: dict[str, str]) -> dict[str, Any]:
    return {"kind": kind, "name": name, "result_path": str(folder / RESULT_FILE if kind == "run"
                                                           else folder / f"prepare-{name}.json"),
            "log_path": str(folder / LOG_FILE if kind == "run" else folder / f"prepare-{name}.log"),
            "env": env}


def _reference_key(cfg: Any) -> str:
    from jetx.trainer.loop.online import reference_settings

    return f"{cfg.task}-{reference_settings(cfg).key()}"


def _prepare_jobs(plans: list[RunPlan], cache: Path, env: dict[str, str]) -> list[dict[str, Any]]:
    """One job per distinct reference setting, with the (error rate, gamma, epsilon) targets it calibrates."""
    groups: dict[str, dict[str, Any]] = {}
    for plan in plans:
        cfg = plan.config(beta=1.0)
        key = _reference_key(cfg)
        job = groups.setdefault(key, {**_job_common("prepare", key, cache, env), "key": key,
                                      "config": cfg.to_dict(), "cache_dir": str(cache), "targets": []})
        if plan.needs_calibration:
            target = [float(plan.error_rate or 0), cfg.gamma, cfg.epsilon]
            if target not in job["targets"]:
                job["targets"].append(target)
    return list(groups.values())


def _prepared(job: dict[str, Any]) -> dict[str, Any] | None:
    """A previous prepare result that covers this job's targets (and whose data is in the cache)."""
    try:
        result = json.loads(Path(job["result_path"]).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if result.get("status") != "finished":
        return None
    have = {(b["error_rate"], b["gamma"], b["epsilon"]) for b in result.get("betas", [])}
    if not all(tuple(t) in have for t in job["targets"]):
        return None
    if not any(Path(job["cache_dir"]).glob(f"reference_{result.get('task')}_*.npz")):
        return None
    return result


def _execute(pool: Any, jobs: Iterable[dict[str, Any]], on_start: Any, on_done: Any,
             view: SweepView | None) -> None:
    """Feed jobs to the pool within its slots until all ended (Ctrl-C: stop the pool, re-raise)."""
    pending = deque(jobs)
    try:
        while pending or pool.running():
            while pending and len(pool.running()) < pool.slots:
                job = pending.popleft()
                pool.submit(job)
                on_start(job)
            for job, result in pool.collect(timeout=0.5):
                on_done(job, result)
            if view is not None:
                view.refresh()
    except KeyboardInterrupt:
        pool.stop()
        raise
    except BaseException:
        pool.stop(grace_s=0.0)
        raise


def _check_dynamics(spec: SweepSpec, plans: list[RunPlan]) -> None:
    for plan in plans:
        dyn = plan.settings.get("dynamics")
        if dyn is not None and not Path(dyn).is_file():
            raise JetxError(f"{spec.source}: run {plan.name}: dynamics file {dyn} does not exist")


def run_sweep(spec_path: str | Path, out: str | Path, workers: int | None = None, ray: str | None = None,
              quiet: bool = False, results: str | Path | None = None) -> SweepSummary:
    """Run (or continue) the sweep of `spec_path` into `out`.

    Args:
        spec_path: the TOML sweep spec.
        out: the output folder (new, empty, or holding this same sweep).
        workers: jobs at once (local default: the usable cores; Ray default: the cluster's CPUs).
        ray: None for the local process pool, else 'local' (a private Ray instance on this machine),
            'auto' (the Ray cluster this machine belongs to) or a head address HOST:PORT / ray://HOST:PORT.
        quiet: no progress view or messages.
        results: folder of the runs' results files (default OUT/results).

    Returns:
        A `SweepSummary`; runs that failed are listed there (the sweep carries on past them).
    """
    t_start = time.time()
    spec = load_spec(spec_path)
    plans = spec.plans()
    _check_dynamics(spec, plans)
    if workers is not None and workers < 1:
        raise JetxError(f"--workers must be >= 1, got {workers}")
    out = Path(out).absolute()  # workers (Ray's included) may run in another working directory
    check_output(out, spec)
    runs_dir, cache = out / "runs", out / "cache"
    results_dir = Path(results).absolute() if results is not None else out / "results"
    if results_dir.exists() and not results_dir.is_dir():
        raise JetxError(f"--results {results_dir}: exists and is not a folder")
    # connect first: a bad --ray address leaves no trace in the output folder
    pool: Any = RayPool(ray, workers) if ray else LocalPool(workers or available_cores())
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        pool.close()
        raise JetxError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    try:
        with sweep_lock(out):
            return _locked_sweep(spec, spec_path, plans, out, runs_dir, cache, pool, ray, quiet, t_start,
                                 results_dir)
    finally:
        pool.close()


def _locked_sweep(spec: SweepSpec, spec_path: str | Path, plans: list[RunPlan], out: Path, runs_dir: Path,
                  cache: Path, pool: Any, ray: str | None, quiet: bool, t_start: float,
                  results_dir: Path) -> SweepSummary:
    from jetx.trainer.loop.orr_reference import cache_dir as user_cache_dir

    manifest: dict[str, Any] = {
        "format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "name": spec.name,
        "spec_file": str(Path(spec_path).resolve()), "spec": spec.to_dict(), "created": time.time(),
        "runs": [{"name": p.name, "task": p.task, "model": p.model, "seed": p.seed, "point": p.point,
                  "error_rate": p.error_rate, "beta": None} for p in plans],
    }
    old = read_manifest(out)
    if old is not None:
        manifest["created"] = old.get("created", manifest["created"])
    write_json(out / MANIFEST, manifest)

    summary = SweepSummary(out, spec.name, pool.name if not ray else f"ray ({ray})", pool.slots, len(plans),
                           results_dir=results_dir)
    _sweep(spec, plans, out, runs_dir, cache, pool, manifest, summary, quiet,
           {"JETX_CACHE_DIR": str(user_cache_dir()), **THREAD_ENV}, results_dir)
    summary.wall_s = time.time() - t_start
    return summary


def _record_result(run_dir: Path, results_dir: Path, eval_rollouts: int) -> None:
    """Write a finished run's results file (`jetx.sweep.results`)."""
    from jetx.sweep.results import read_run, write_result

    write_result(results_dir, read_run(run_dir, eval_rollouts, result_file=RESULT_FILE))


def _sweep(spec: SweepSpec, plans: list[RunPlan], out: Path, runs_dir: Path, cache: Path, pool: Any,
           manifest: dict[str, Any], summary: SweepSummary, quiet: bool, prepare_env: dict[str, str],
           results_dir: Path) -> None:
    from jetx.sweep.results import finished_result, result_path
    from jetx.versions import source_commit

    commit = source_commit()
    console = None
    if not quiet:
        from rich.console import Console

        console = Console(stderr=True, highlight=False)

    # 1. reference data and calibration (skipped when a previous sweep process did it)
    prep_jobs = _prepare_jobs(plans, cache, prepare_env)
    prepared: dict[str, dict[str, Any]] = {}
    todo = []
    for job in prep_jobs:
        have = _prepared(job)
        if have is not None:
            prepared[job["key"]] = have
        else:
            todo.append(job)
    if todo:
        if console is not None:
            console.print(f"preparing reference data and calibration: {', '.join(j['key'] for j in todo)}")

        def prep_done(job: dict[str, Any], result: dict[str, Any]) -> None:
            if result.get("status") != "finished":
                raise JetxError(f"preparing {job['key']} failed: {result.get('error')}")
            prepared[job["key"]] = result
            if console is not None:
                console.print(f"  {job['key']}: reference data from {result.get('origin')}, "
                              f"{result.get('reference_s', 0):.0f} s")

        _execute(pool, todo, lambda job: None, prep_done, None)

    # 2. the runs, with calibrated beta
    betas: dict[tuple[str, float, float, float], float] = {}
    for key, result in prepared.items():
        for b in result.get("betas", []):
            betas[(key, b["error_rate"], b["gamma"], b["epsilon"])] = float(b["beta"])
    run_env = {"JETX_CACHE_DIR": str(cache.resolve()), **THREAD_ENV}
    jobs, units_total, units_done = [], 0, 0
    entries = {e["name"]: e for e in manifest["runs"]}
    seed_rank = {seed: k for k, seed in enumerate(sorted({p.seed for p in plans}))}
    for plan in plans:
        probe = plan.config(beta=1.0)
        beta = None
        if plan.needs_calibration:
            beta = betas[(_reference_key(probe), float(plan.error_rate or 0), probe.gamma, probe.epsilon)]
        cfg = plan.config(beta=beta)
        entries[plan.name]["beta"] = cfg.beta
        run_dir = runs_dir / plan.name
        _check_existing(run_dir, cfg.to_dict(), plan.name)
        state, done = run_state(run_dir, spec.eval_rollouts)
        units = cfg.episodes + spec.eval_rollouts
        units_total += units
        if state == "finished":
            summary.skipped.append(plan.name)
            units_done += units
            if not result_path(results_dir, plan.name).is_file():  # finished before results files
                _record_result(run_dir, results_dir, spec.eval_rollouts)
            continue
        if state == "new" and finished_result(results_dir, plan.name, cfg.to_dict(), spec.eval_rollouts,
                                              commit) is not None:
            summary.skipped.append(plan.name)
            summary.from_results.append(plan.name)
            units_done += units
            continue
        units_done += done
        meta = {"sweep": spec.name, "run": plan.name, "point": plan.point, "error_rate": plan.error_rate,
                "beta": cfg.beta, "spec_file": manifest["spec_file"]}
        jobs.append({**_job_common("run", plan.name, run_dir, run_env), "run_dir": str(run_dir),
                     "config": cfg.to_dict(), "eval_rollouts": spec.eval_rollouts, "sweep_meta": meta,
                     "units": units, "episodes": cfg.episodes, "done_before": done,
                     "seed_rank": seed_rank[plan.seed]})
    write_json(out / MANIFEST, manifest)
    write_json(results_dir / MANIFEST, manifest)  # the study's base point and plan, beside its results
    # runs left part-done by a stopped sweep first (their work is sunk and they are the nearest to a
    # result); then longest first, so the last runs to start are short and the workers finish together;
    # among equally long runs, seed by seed, so a study stopped part-way leaves every cell with about as
    # many repeats
    jobs.sort(key=lambda j: (j["done_before"] == 0, -(j["episodes"] - j["done_before"]), j["seed_rank"]))

    view = SweepView(spec.name, len(plans), len(summary.skipped), units_total, units_done, summary.backend,
                     pool.slots, quiet)
    if jobs and console is not None and summary.skipped:
        known = (f" ({len(summary.from_results)} known from results files of commit {commit[:12]} alone)"
                 if summary.from_results else "")
        console.print(f"{len(summary.skipped)} of {len(plans)} runs already finished{known}; running the "
                      f"other {len(jobs)}")

    def started(job: dict[str, Any]) -> None:
        summary.executed.append(job["name"])
        if job["done_before"] > 0 or Path(job["run_dir"], "run.sqlite").exists():
            summary.resumed.append(job["name"])
        view.started(job, job["episodes"], job["done_before"])

    def ended(job: dict[str, Any], result: dict[str, Any]) -> None:
        summary.results[job["name"]] = result
        if result.get("status") == "finished":
            try:
                _record_result(Path(job["run_dir"]), results_dir, spec.eval_rollouts)
            except (JetxError, OSError) as exc:
                result = {**result, "status": "failed", "error": f"results file: {exc}"}
        if result.get("status") != "finished":
            summary.failed[job["name"]] = str(result.get("error"))
        view.finished(job, result, job["units"])

    with view:
        _execute(pool, jobs, started, ended, view)


def format_summary(summary: SweepSummary) -> str:
    """The closing line(s) of `jetx sweep`."""
    n_new = len(summary.executed) - len(summary.failed)
    lines = [f"sweep {summary.name}: {summary.finished}/{summary.total} runs finished "
             f"({len(summary.skipped)} already"
             + (f", {len(summary.from_results)} of them known from results files alone" if summary.from_results else "")
             + f", {n_new} now, {len(summary.resumed)} of them resumed), "
             f"{len(summary.failed)} failed; {summary.wall_s:.0f} s with {summary.workers} {summary.backend} workers"]
    for name, err in list(summary.failed.items())[:5]:
        lines.append(f"  failed {name}: {err}")
    if summary.failed:
        lines.append(f"  re-run the same command to retry the failed runs; logs: {summary.out}/runs/NAME/{LOG_FILE}")
    else:
        # runs known from results files alone have no run folder: only the results folder has them all
        lines.append(f"next: jetx sweep-report {summary.results_dir if summary.from_results else summary.out}")
    return "\n".join(lines)


def sweep_command(spec: str | Path, out: str | Path | None, workers: int | None, ray: str | None,
                  quiet: bool, dry_run: bool, results: str | Path | None = None) -> int:
    """`jetx sweep`: run the sweep (or list its runs with --dry-run); returns the exit code."""
    if dry_run:
        s = load_spec(spec)
        plans = s.plans()
        for p in plans:
            extra = f" error_rate={p.error_rate:g}" if p.needs_calibration else ""
            print(f"{p.name}{extra}")
        print(f"{len(plans)} runs ({len(s.tasks)} tasks x {len(s.models)} models x {len(s.seeds)} seeds x "
              f"{len(plans) // max(1, len(s.tasks) * len(s.models) * len(s.seeds))} settings)")
        return 0
    if out is None:
        out = Path("runs") / "sweeps" / load_spec(spec).name
    try:
        summary = run_sweep(spec, out, workers=workers, ray=ray, quiet=quiet, results=results)
    except KeyboardInterrupt:
        print(f"interrupted; continue with the same command (jetx sweep {spec} --out {out})", file=sys.stderr)
        return 130
    print(format_summary(summary), file=sys.stderr if quiet else sys.stdout)
    return 1 if summary.failed else 0
