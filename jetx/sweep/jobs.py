"""A sweep's jobs and their results: what the runner hands a worker and what the worker hands back.

A job is a frozen value, pickled as it is to a forked process or a Ray task. Its result comes back the
same way and is also written as JSON next to the job's output (``result_path``): one flat object of
format RESULT_FORMAT holding the job's kind, name, status and error, where and how long it ran, and,
for a finished job, its outcome's fields (`JobResult.to_dict`). A later sweep process reads a prepare
job's file to skip work already done (`JobResult.from_dict`), and `jetx.sweep.results` reads a run
job's file for its cost.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, Union

from jetx.errors import JetxError

RESULT_FORMAT = "jetx.sweep-result"


@dataclass(frozen=True)
class PrepareJob:
    """Make (or find) one reference setting's data and calibrate beta for each target error rate.

    Attributes:
        name: the setting's key, ``TASK-KEY`` of `jetx.trainer.loop.online.reference_settings`.
        result_path, log_path: where the job writes its result (JSON) and appends its output.
        env: environment variables the job sets before it starts (cache folder, thread pins).
        config: `TrainConfig.to_dict` of one run of that setting.
        cache_dir: the sweep's cache folder, where the reference data is copied.
        targets: the (error rate, oracle gamma, oracle epsilon) triples to calibrate beta for.
    """

    name: str
    result_path: str
    log_path: str
    env: dict[str, str]
    config: dict[str, Any]
    cache_dir: str
    targets: tuple[tuple[float, float, float], ...] = ()
    kind: ClassVar[str] = "prepare"

    @property
    def key(self) -> str:
        """The reference setting's key (the job's name)."""
        return self.name


@dataclass(frozen=True)
class RunJob:
    """Train (or resume) one run, then evaluate it.

    Attributes:
        name: the run's name (`jetx.sweep.spec.RunPlan.name`).
        result_path, log_path, env: as `PrepareJob`'s.
        run_dir: the run folder.
        config: the run's `TrainConfig.to_dict`, beta calibrated.
        eval_rollouts: `jetx eval` rollouts of the final evaluation.
        sweep_meta: the sweep coordinates recorded in the run store's ``sweep`` meta.
        episodes: the run's episodes; done_before: episodes its store held when the sweep planned it.
        seed_rank: the rank of its seed among the sweep's seeds (the order runs start in).
    """

    name: str
    result_path: str
    log_path: str
    env: dict[str, str]
    run_dir: str
    config: dict[str, Any]
    eval_rollouts: int
    sweep_meta: dict[str, Any]
    episodes: int
    done_before: int
    seed_rank: int
    kind: ClassVar[str] = "run"

    @property
    def units(self) -> int:
        """Work units of the whole run (episodes plus evaluation rollouts), for progress and ETA."""
        return self.episodes + self.eval_rollouts


Job = Union[PrepareJob, RunJob]


@dataclass(frozen=True)
class CalibratedBeta:
    """The oracle temperature that gives `error_rate` on a task's evaluation pairs for (gamma, epsilon)."""

    error_rate: float
    gamma: float
    epsilon: float
    beta: float


@dataclass(frozen=True)
class PrepareOutcome:
    """What a finished prepare job made: where its reference data came from and the calibrated betas.

    `reference_s` is in seconds; `median_oracle` and `median_random` are the reference's median returns.
    """

    key: str
    task: str
    origin: str
    reference_s: float
    median_oracle: float
    median_random: float
    eval_trajectories: int
    betas: tuple[CalibratedBeta, ...]

    def covers(self, targets: tuple[tuple[float, float, float], ...]) -> bool:
        """Whether every (error rate, gamma, epsilon) target has a calibrated beta here."""
        have = {(b.error_rate, b.gamma, b.epsilon) for b in self.betas}
        return all(tuple(t) in have for t in targets)


@dataclass(frozen=True)
class RunOutcome:
    """What a finished run job reports: the final ORR, progress, timings (s) and last metrics."""

    orr: float
    episodes_done: int
    resumed_from: int
    train_s: float
    eval_s: float
    train_timings: dict[str, float]
    final_rank_corr: float | None
    final_reward_corr: float | None
    n_leaves: int | None


Outcome = Union[PrepareOutcome, RunOutcome]
_OUTCOMES: dict[str, type] = {"prepare": PrepareOutcome, "run": RunOutcome}


@dataclass(frozen=True)
class JobResult:
    """One job's result: status 'finished' (with its `outcome`) or 'failed' (with a one-line `error`).

    Attributes:
        kind, name: the job's.
        pid, host, started: the process that ran it and when it started (Unix time, s).
        wall_s, cpu_s: its wall and CPU time (s); max_rss_mb, pss_mb: its peak and proportional memory (MB).
        None where the job never ran (a crashed process, a lost Ray task).
    """

    kind: str
    name: str
    status: str
    error: str | None = None
    outcome: Outcome | None = None
    pid: int | None = None
    host: str | None = None
    started: float | None = None
    wall_s: float | None = None
    cpu_s: float | None = None
    max_rss_mb: float | None = None
    pss_mb: float | None = None

    @property
    def finished(self) -> bool:
        """Whether the job finished (and so has an outcome)."""
        return self.status == "finished"

    @classmethod
    def failure(cls, job: Job, error: str) -> "JobResult":
        """The result of a job that never wrote its own."""
        return cls(job.kind, job.name, "failed", error)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: one flat object, the outcome's fields beside the job's."""
        d: dict[str, Any] = {"format": RESULT_FORMAT}
        for f in fields(self):
            if f.name != "outcome":
                d[f.name] = getattr(self, f.name)
        if self.outcome is not None:
            d.update(asdict(self.outcome))
        return d

    @classmethod
    def from_dict(cls, d: Any, source: str) -> "JobResult":
        """Inverse of `to_dict`; JetxError naming `source` if `d` is not a sweep job's result."""
        if not isinstance(d, dict) or d.get("format") != RESULT_FORMAT or d.get("kind") not in _OUTCOMES:
            raise JetxError(f"{source}: not a jetx sweep job result")
        own = {f.name for f in fields(cls)} - {"outcome"}
        try:
            outcome = None
            if d.get("status") == "finished":
                kind = _OUTCOMES[d["kind"]]
                values = {f.name: d[f.name] for f in fields(kind)}
                if kind is PrepareOutcome:
                    values["betas"] = tuple(CalibratedBeta(**b) for b in values["betas"])
                outcome = kind(**values)
            return cls(outcome=outcome, **{k: d[k] for k in own if k in d})
        except (KeyError, TypeError) as exc:
            raise JetxError(f"{source}: incomplete sweep job result ({type(exc).__name__}: {exc})") from None
