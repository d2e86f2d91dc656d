"""`jetx sweep`: run every run of a sweep spec, in parallel, resumably, locally or on a Ray cluster.

The output folder ``OUT`` is laid out as `jetx.sweep.folder` describes: the manifest, the shared cache,
one ordinary run folder per run (run.sqlite: `jetx runs`, `jetx report`, `jetx explain` all work on it)
and each finished run's results file (`jetx.sweep.results`), written as it finishes (``results`` puts
them elsewhere, e.g. a docs/results/ folder to commit as the study goes), with a copy of the manifest.

Phases:

1. **prepare**: one job per distinct reference-data setting (normally one per task) makes or finds the
   task's reference data and calibrates beta for each target error rate on its evaluation dataset;
2. **runs**: one job per unfinished run: `train` (or `resume` for a killed run) then `evaluate_run`,
   part-done runs first, then longest first, equally long ones seed by seed. A run is finished when its
   store says so and holds the sweep's evaluation.

Re-running the same command skips finished runs and resumes the others from their last committed
episode (the loop's resume is exact, so a killed-and-resumed run ends with the same numbers as an
uninterrupted one); a run whose folder is missing but whose results file records it finished by this
very commit with these settings is skipped too (`jetx.sweep.results.finished_result`). Backends
(`jetx.sweep.pools`): a local pool of processes (default; one forked process per job, at most
``workers`` at once, each pinned to one thread) or Ray (``ray`` = local, auto or an address; one Ray
task with ``num_cpus=1`` per job). Both call `jetx.sweep.worker.execute_job`.

`run_sweep` prints nothing: it reports what happens to a `SweepProgress` and returns a `SweepSummary`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from jetx.errors import JetxError
from jetx.sweep.folder import (LOG_FILE, MANIFEST, MANIFEST_FORMAT, MANIFEST_VERSION, RESULT_FILE, check_output,
                               check_same_settings, read_manifest, run_state)
from jetx.sweep.jobs import Job, JobResult, PrepareJob, PrepareOutcome, RunJob
from jetx.sweep.pools import JobPool, LocalPool, RayPool, available_cores
from jetx.sweep.spec import RunPlan, SweepSpec, load_spec
from jetx.sweep.worker import THREAD_ENV, write_json
from jetx.trainer.loop.lock import sweep_lock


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
    results: dict[str, JobResult] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def finished(self) -> int:
        """Runs finished now (skipped plus newly finished)."""
        return len(self.skipped) + len([n for n in self.executed if n not in self.failed])


@dataclass(frozen=True)
class RunsPlanned:
    """The runs phase as planned: what a progress view starts from.

    Work units are episodes plus evaluation rollouts; `units_done` counts those done before this process
    started (finished runs whole, part-done runs' committed episodes).
    """

    name: str
    total: int
    skipped: int
    from_results: int
    to_run: int
    units_total: int
    units_done: int
    backend: str
    slots: int
    commit: str


class SweepProgress:
    """Receives a sweep's events as they happen; this base ignores them all (a quiet sweep).

    A progress view (`jetx.commands.sweeps.SweepView`) overrides the events it shows.
    """

    def preparing(self, keys: list[str]) -> None:
        """Reference data and calibration are to be made for these reference settings."""

    def prepared(self, result: JobResult) -> None:
        """One reference setting is ready (`result` is finished, its outcome a `PrepareOutcome`)."""

    def runs_planned(self, plan: RunsPlanned) -> None:
        """The runs phase starts."""

    def run_started(self, job: RunJob) -> None:
        """A run job was handed to the backend."""

    def run_ended(self, job: RunJob, result: JobResult) -> None:
        """A run job ended (failed also when its results file could not be written)."""

    def tick(self) -> None:
        """Called about twice a second while runs are in flight."""

    def runs_ended(self) -> None:
        """The runs phase ended, or was interrupted."""


@dataclass(frozen=True)
class _Folders:
    out: Path
    runs: Path
    cache: Path
    results: Path


def _paths(kind: str, name: str, folder: Path) -> dict[str, str]:
    """A job's result and log paths: the run folder's own files, or the cache's files of one setting."""
    if kind == "run":
        return {"result_path": str(folder / RESULT_FILE), "log_path": str(folder / LOG_FILE)}
    return {"result_path": str(folder / f"prepare-{name}.json"), "log_path": str(folder / f"prepare-{name}.log")}


def _reference_key(cfg: Any) -> str:
    from jetx.trainer.loop.online import reference_settings

    return f"{cfg.task}-{reference_settings(cfg).key()}"


def _prepare_jobs(plans: list[RunPlan], cache: Path, env: dict[str, str]) -> list[PrepareJob]:
    """One job per distinct reference setting, with the (error rate, gamma, epsilon) targets it calibrates."""
    configs: dict[str, dict[str, Any]] = {}
    targets: dict[str, list[tuple[float, float, float]]] = {}
    for plan in plans:
        cfg = plan.config(beta=1.0)
        key = _reference_key(cfg)
        configs.setdefault(key, cfg.to_dict())
        have = targets.setdefault(key, [])
        target = (float(plan.error_rate or 0), cfg.gamma, cfg.epsilon)
        if plan.needs_calibration and target not in have:
            have.append(target)
    return [PrepareJob(name=key, **_paths("prepare", key, cache), env=env, config=configs[key],
                       cache_dir=str(cache), targets=tuple(targets[key])) for key in configs]


def _prepared(job: PrepareJob) -> PrepareOutcome | None:
    """A previous prepare result that covers this job's targets (and whose data is in the cache)."""
    try:
        result = JobResult.from_dict(json.loads(Path(job.result_path).read_text()), job.result_path)
    except (OSError, json.JSONDecodeError, JetxError):
        return None
    outcome = result.outcome
    if not isinstance(outcome, PrepareOutcome) or not outcome.covers(job.targets):
        return None
    if not any(Path(job.cache_dir).glob(f"reference_{outcome.task}_*.npz")):
        return None
    return outcome


def _execute(pool: JobPool, jobs: Iterable[Job], on_start: Callable[[Any], None],
             on_done: Callable[[Any, JobResult], None], tick: Callable[[], None] | None = None) -> None:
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
            if tick is not None:
                tick()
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
              results: str | Path | None = None, progress: SweepProgress | None = None) -> SweepSummary:
    """Run (or continue) the sweep of `spec_path` into `out`.

    Args:
        spec_path: the TOML sweep spec.
        out: the output folder (new, empty, or holding this same sweep).
        workers: jobs at once (local default: the usable cores; Ray default: the cluster's CPUs).
        ray: None for the local process pool, else 'local' (a private Ray instance on this machine),
            'auto' (the Ray cluster this machine belongs to) or a head address HOST:PORT / ray://HOST:PORT.
        results: folder of the runs' results files (default OUT/results).
        progress: receives the sweep's events (default: none, a quiet sweep).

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
    folders = _Folders(out, out / "runs", out / "cache",
                       Path(results).absolute() if results is not None else out / "results")
    if folders.results.exists() and not folders.results.is_dir():
        raise JetxError(f"--results {folders.results}: exists and is not a folder")
    # connect first: a bad --ray address leaves no trace in the output folder
    pool: JobPool = RayPool(ray, workers) if ray else LocalPool(workers or available_cores())
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        pool.close()
        raise JetxError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    try:
        with sweep_lock(out):
            return _locked_sweep(spec, spec_path, plans, folders, pool, ray, progress or SweepProgress(), t_start)
    finally:
        pool.close()


def _locked_sweep(spec: SweepSpec, spec_path: str | Path, plans: list[RunPlan], folders: _Folders,
                  pool: JobPool, ray: str | None, progress: SweepProgress, t_start: float) -> SweepSummary:
    from jetx.trainer.loop.orr_reference import cache_dir as user_cache_dir

    manifest: dict[str, Any] = {
        "format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "name": spec.name,
        "spec_file": str(Path(spec_path).resolve()), "spec": spec.to_dict(), "created": time.time(),
        "runs": [{"name": p.name, "task": p.task, "model": p.model, "seed": p.seed, "point": p.point,
                  "error_rate": p.error_rate, "beta": None} for p in plans],
    }
    old = read_manifest(folders.out)
    if old is not None:
        manifest["created"] = old.get("created", manifest["created"])
    write_json(folders.out / MANIFEST, manifest)

    summary = SweepSummary(folders.out, spec.name, pool.name if not ray else f"ray ({ray})", pool.slots,
                           len(plans), results_dir=folders.results)
    _sweep(spec, plans, folders, pool, manifest, summary, progress,
           {"JETX_CACHE_DIR": str(user_cache_dir()), **THREAD_ENV})
    summary.wall_s = time.time() - t_start
    return summary


def _record_result(run_dir: Path, results_dir: Path, eval_rollouts: int) -> None:
    """Write a finished run's results file (`jetx.sweep.results`)."""
    from jetx.sweep.results import read_run, write_result

    write_result(results_dir, read_run(run_dir, eval_rollouts, result_file=RESULT_FILE))


def _prepare_references(pool: JobPool, plans: list[RunPlan], cache: Path, env: dict[str, str],
                        progress: SweepProgress) -> dict[str, PrepareOutcome]:
    """Phase 1: every reference setting's data and calibrated betas, by key (made only where missing)."""
    prepared: dict[str, PrepareOutcome] = {}
    todo = []
    for job in _prepare_jobs(plans, cache, env):
        have = _prepared(job)
        if have is not None:
            prepared[job.key] = have
        else:
            todo.append(job)
    if not todo:
        return prepared
    progress.preparing([j.key for j in todo])

    def prep_done(job: PrepareJob, result: JobResult) -> None:
        if not isinstance(result.outcome, PrepareOutcome):
            raise JetxError(f"preparing {job.key} failed: {result.error}")
        prepared[job.key] = result.outcome
        progress.prepared(result)

    _execute(pool, todo, lambda job: None, prep_done)
    return prepared


def _plan_runs(spec: SweepSpec, plans: list[RunPlan], folders: _Folders, manifest: dict[str, Any],
               prepared: dict[str, PrepareOutcome], summary: SweepSummary, commit: str) -> tuple[list[RunJob], int, int]:
    """Phase 2's jobs, in start order, and the sweep's work units (all, done already).

    Records each run's calibrated beta in `manifest` and the runs finished already in `summary`; a run
    finished before results files existed gets its file now.
    """
    from jetx.sweep.results import finished_result, result_path

    betas = {(key, b.error_rate, b.gamma, b.epsilon): float(b.beta)
             for key, outcome in prepared.items() for b in outcome.betas}
    env = {"JETX_CACHE_DIR": str(folders.cache.resolve()), **THREAD_ENV}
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
        run_dir = folders.runs / plan.name
        check_same_settings(run_dir, cfg.to_dict(), plan.name)
        state, done = run_state(run_dir, spec.eval_rollouts)
        units = cfg.episodes + spec.eval_rollouts
        units_total += units
        if state == "finished":
            summary.skipped.append(plan.name)
            units_done += units
            if not result_path(folders.results, plan.name).is_file():  # finished before results files
                _record_result(run_dir, folders.results, spec.eval_rollouts)
            continue
        if state == "new" and finished_result(folders.results, plan.name, cfg.to_dict(), spec.eval_rollouts,
                                              commit) is not None:
            summary.skipped.append(plan.name)
            summary.from_results.append(plan.name)
            units_done += units
            continue
        units_done += done
        meta = {"sweep": spec.name, "run": plan.name, "point": plan.point, "error_rate": plan.error_rate,
                "beta": cfg.beta, "spec_file": manifest["spec_file"]}
        jobs.append(RunJob(name=plan.name, **_paths("run", plan.name, run_dir), env=env, run_dir=str(run_dir),
                           config=cfg.to_dict(), eval_rollouts=spec.eval_rollouts, sweep_meta=meta,
                           episodes=cfg.episodes, done_before=done, seed_rank=seed_rank[plan.seed]))
    # runs left part-done by a stopped sweep first (their work is sunk and they are the nearest to a
    # result); then longest first, so the last runs to start are short and the workers finish together;
    # among equally long runs, seed by seed, so a study stopped part-way leaves every cell with about as
    # many repeats
    jobs.sort(key=lambda j: (j.done_before == 0, -(j.episodes - j.done_before), j.seed_rank))
    return jobs, units_total, units_done


def _sweep(spec: SweepSpec, plans: list[RunPlan], folders: _Folders, pool: JobPool, manifest: dict[str, Any],
           summary: SweepSummary, progress: SweepProgress, prepare_env: dict[str, str]) -> None:
    from jetx.versions import source_commit

    commit = source_commit()
    prepared = _prepare_references(pool, plans, folders.cache, prepare_env, progress)
    jobs, units_total, units_done = _plan_runs(spec, plans, folders, manifest, prepared, summary, commit)
    write_json(folders.out / MANIFEST, manifest)
    write_json(folders.results / MANIFEST, manifest)  # the study's base point and plan, beside its results
    progress.runs_planned(RunsPlanned(spec.name, len(plans), len(summary.skipped), len(summary.from_results),
                                      len(jobs), units_total, units_done, summary.backend, pool.slots, commit))

    def started(job: RunJob) -> None:
        summary.executed.append(job.name)
        if job.done_before > 0 or Path(job.run_dir, "run.sqlite").exists():
            summary.resumed.append(job.name)
        progress.run_started(job)

    def ended(job: RunJob, result: JobResult) -> None:
        if result.finished:
            try:
                _record_result(Path(job.run_dir), folders.results, spec.eval_rollouts)
            except (JetxError, OSError) as exc:
                result = dataclasses.replace(result, status="failed", error=f"results file: {exc}")
        summary.results[job.name] = result
        if not result.finished:
            summary.failed[job.name] = str(result.error)
        progress.run_ended(job, result)

    try:
        _execute(pool, jobs, started, ended, progress.tick)
    finally:
        progress.runs_ended()
