"""Where a sweep's jobs run: a local pool of processes or a Ray cluster, behind one `JobPool` interface.

Both run `jetx.sweep.worker.execute_job` on each job and hand back its `JobResult`; the runner feeds
them within their `slots` and never needs to know which one it has.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Protocol

from jetx.errors import JetxError
from jetx.sweep.jobs import Job, JobResult


def available_cores() -> int:
    """Cores this process may use (CPU affinity, so containers and taskset are respected)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class JobPool(Protocol):
    """Runs jobs, at most `slots` at once; `name` says which backend it is ('local', 'ray')."""

    name: str
    slots: int

    def running(self) -> list[Job]:
        """Jobs in flight."""
        ...

    def submit(self, job: Job) -> None:
        """Start (or queue) a job now; the caller keeps within `slots`."""
        ...

    def collect(self, timeout: float) -> list[tuple[Job, JobResult]]:
        """Jobs that ended, with their results (waits up to `timeout` seconds for one)."""
        ...

    def stop(self, grace_s: float = 10.0) -> None:
        """End every job in flight (their run stores stay resumable)."""
        ...

    def close(self) -> None:
        """Release the backend."""
        ...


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
        self._running: dict[str, tuple[Any, Job]] = {}

    def running(self) -> list[Job]:
        """Jobs in flight."""
        return [job for _, job in self._running.values()]

    def submit(self, job: Job) -> None:
        """Start a job now (the caller keeps within `slots`)."""
        from jetx.sweep.worker import process_main

        Path(job.result_path).unlink(missing_ok=True)
        proc = self._ctx.Process(target=process_main, args=(job, os.getpid()), name=f"jetx-sweep-{job.name}",
                                 daemon=False)
        with _main_module_hidden():
            proc.start()
        self._running[job.name] = (proc, job)

    def collect(self, timeout: float) -> list[tuple[Job, JobResult]]:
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


def _read_result(job: Job, fallback: str) -> JobResult:
    """The result the job wrote, else a failed one saying `fallback` and where the job's log is."""
    try:
        result = JobResult.from_dict(json.loads(Path(job.result_path).read_text()), job.result_path)
        if result.name == job.name:
            return result
    except (OSError, json.JSONDecodeError, JetxError):
        pass
    return JobResult.failure(job, f"{fallback}; see {job.log_path}")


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
        self._running: dict[Any, Job] = {}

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

    def running(self) -> list[Job]:
        """Jobs in flight."""
        return list(self._running.values())

    def submit(self, job: Job) -> None:
        """Queue a job on the cluster."""
        Path(job.result_path).unlink(missing_ok=True)
        self._running[self._remote.remote(job)] = job

    def collect(self, timeout: float) -> list[tuple[Job, JobResult]]:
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
