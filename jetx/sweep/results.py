"""Compact run results: one small JSON file per finished run, enough to rebuild a study's report alone.

A run folder (its SQLite store) holds everything a run computed, 10-120 MB. A results file holds what
the study's tables and figures read, a few tens of kB: the coordinates and full `TrainConfig`, the
final evaluation (ORR, the three medians, every rollout's return and predicted return and the per-step
series of `jetx.trainer.loop.evaluate.SERIES_FEATURES`), the final rank and reward correlation, leaves
and 0-1 loss, every episode's online metrics (paper Figure 4), timings, the git commit of the code
that made the run, and its final reward model (`FinalModel`: a tree whole, an NN by its size and the
digest of its weights), so that what is said of the model can be checked from the file alone. `jetx sweep` writes one per run as it finishes (``--results DIR``, default
``OUT/results``), so a folder of them can be committed as a study goes and an interruption loses only
the runs in flight; `jetx sweep-report DIR` builds the tables and figures from such a folder alone.

File format (``format`` = RESULT_FORMAT, ``version`` = RESULT_VERSION): `RunRecord.to_dict` plus the
format fields; a file written before `final_model` existed reads with it None. Reading a folder (`read_results`) skips, and names, any file that is not a complete
result (truncated, not JSON, another format, fields missing) and any result of another commit than
the folder's (the commit most of its files share, or the one asked for), so results of different code
are never mixed silently.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.sweep.jobs import JobResult

RESULT_FORMAT = "jetx.run-result"
RESULT_VERSION = 1
NOT_FACTORS = ("task", "model", "seed", "torch_threads", "dynamics", "annotator")
# metric names of the learning-curve panels (jetx.viz.report_data.METRICS keys) -> the loop's metric keys
_METRIC_KEYS = {"reward_corr": "eval_pearson", "rank_corr": "eval_kendall"}


@dataclass(frozen=True)
class FinalModel:
    """The reward model a run ended with (its last update), as its results file records it.

    Attributes:
        kind: 'tree' or 'nn'.
        update: the update's number in the run store (1-based).
        tree: of a tree, its JSON object (`jetx.trainer.reward.tree.RewardTree.from_dict` reads it).
        parameters: of an NN, its number of weights and biases.
        layer_sizes: of an NN, the width of each layer from its input features to its one output.
        sha256: of an NN, the SHA-256 hex digest of its weights blob as stored in the run store
            (``updates.model_blob`` of run.sqlite).
    """

    kind: str
    update: int
    tree: dict[str, Any] | None = None
    parameters: int | None = None
    layer_sizes: tuple[int, ...] | None = None
    sha256: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The results-file form: the fields that apply to its kind."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FinalModel":
        """Inverse of `to_dict` (KeyError, TypeError or ValueError if `d` is not one)."""
        sizes = d.get("layer_sizes")
        return cls(kind=str(d["kind"]), update=int(d["update"]), tree=d.get("tree"), parameters=d.get("parameters"),
                   layer_sizes=None if sizes is None else tuple(int(n) for n in sizes), sha256=d.get("sha256"))


def final_model(store: Any) -> FinalModel | None:
    """The last update's reward model of an open `RunStore`, or None (no update yet, or the oracle)."""
    if store.n_updates == 0:
        return None
    up = store.update()
    if up.model_json is not None:
        return FinalModel("tree", up.number, tree=json.loads(up.model_json))
    if up.model_blob is None:
        return None
    import hashlib

    import torch

    from jetx.trainer.reward.nn import NNRewardModel

    net = NNRewardModel.from_bytes(up.model_blob, source=f"{store.path} update {up.number}").net
    linear = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    return FinalModel("nn", up.number, parameters=sum(p.numel() for p in net.parameters()),
                      layer_sizes=(linear[0].in_features, *(m.out_features for m in linear)),
                      sha256=hashlib.sha256(up.model_blob).hexdigest())


@dataclass
class RunRecord:
    """One run as the reports see it; from a run folder (`read_run`) or a results file (`from_dict`).

    Attributes:
        name, path: the run's name and where it was read from (run folder or results file).
        task, model, seed: the grid coordinates.
        settings: the TrainConfig settings that can vary in a study, plus 'error_rate'.
        status: 'finished' or the store's status; episodes_done, episodes: progress and N_max.
        orr, eval_rollouts: the final evaluation's oracle regret ratio and rollouts.
        rank_corr, reward_corr, n_leaves, loss_01: the last episode's metrics.
        wall_s, cpu_s, max_rss_mb: the sweep job's cost (None outside a sweep).
        error: the sweep job's error, when it failed.
        commit: git commit of the code that made the run ('unknown' if not recorded).
        config: the full TrainConfig.
        metrics: every episode's online metrics as columns {'episode': [...], key: [...]} (None where an
            episode did not record a key).
        evaluation: the final `jetx eval` result (medians, per-rollout returns, predicted returns and
            feature series), or None.
        final_model: the reward model the run ended with, or None (no update, the oracle, or a results
            file written before it was recorded).
    """

    name: str
    path: str
    task: str
    model: str
    seed: int
    settings: dict[str, Any]
    status: str
    episodes_done: int
    episodes: int
    orr: float | None = None
    eval_rollouts: int | None = None
    rank_corr: float | None = None
    reward_corr: float | None = None
    n_leaves: int | None = None
    loss_01: float | None = None
    wall_s: float | None = None
    cpu_s: float | None = None
    max_rss_mb: float | None = None
    error: str | None = None
    commit: str = "unknown"
    config: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, list[Any]] = field(default_factory=dict)
    evaluation: dict[str, Any] | None = None
    final_model: FinalModel | None = None

    @property
    def complete(self) -> bool:
        """Finished training and evaluated."""
        return self.status == "finished" and self.orr is not None

    @property
    def group(self) -> str:
        """Label that runs of the same kind share in learning curves: task and model."""
        return f"{self.task} {self.model}"

    def metric_series(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(episodes, values) of one online metric where it is a finite number (learning curves)."""
        col = self.metrics.get(_METRIC_KEYS.get(key, key)) or []
        eps = self.metrics.get("episode") or []
        pairs = [(int(e), float(v)) for e, v in zip(eps, col)
                 if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
        return (np.array([e for e, _ in pairs], dtype=np.int64), np.array([v for _, v in pairs], dtype=np.float64))

    def to_dict(self) -> dict[str, Any]:
        """The results-file form (JSON-able), with format, version and the file name's run name."""
        d = asdict(self)
        d.pop("path")
        d["final_model"] = None if self.final_model is None else self.final_model.to_dict()
        return {"format": RESULT_FORMAT, "version": RESULT_VERSION, **d}

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: str) -> "RunRecord":
        """Inverse of `to_dict`; JetxError naming `path` if `d` is not a complete result."""
        if not isinstance(d, dict) or d.get("format") != RESULT_FORMAT:
            raise JetxError(f"{path}: not a jetx run result")
        if int(d.get("version", 0)) > RESULT_VERSION:
            raise JetxError(f"{path}: run result version {d['version']} is newer than this jetx supports")
        names = [f.name for f in fields(cls) if f.name not in ("path", "final_model")]
        missing = [n for n in names if n not in d]
        if missing:
            raise JetxError(f"{path}: incomplete run result (missing {', '.join(missing[:4])})")
        model = d.get("final_model")
        try:
            final = None if model is None else FinalModel.from_dict(model)
        except (KeyError, ValueError, TypeError) as exc:
            raise JetxError(f"{path}: bad final_model ({type(exc).__name__}: {exc})") from None
        return cls(path=path, final_model=final, **{n: d[n] for n in names})


def _read_job_result(run_dir: Path, result_file: str) -> JobResult:
    """The sweep job's result beside a run's store, or, where there is none (a run made outside a sweep),
    one of status 'unknown' without numbers."""
    path = run_dir / result_file
    try:
        return JobResult.from_dict(json.loads(path.read_text()), str(path))
    except (OSError, json.JSONDecodeError, JetxError):
        return JobResult("run", run_dir.name, "unknown")


def _columns(rows: list[dict[str, Any]]) -> dict[str, list[Any]]:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    return {k: [r.get(k) for r in rows] for k in keys}


def read_run(run_dir: Path, eval_rollouts: int | None = None, result_file: str = "sweep_result.json") -> RunRecord:
    """A `RunRecord` of one run folder (JetxError if it is not a readable training run).

    `result_file` is the sweep job's result next to the store (timings, memory, error), if any.
    """
    from jetx.trainer.loop.evaluate import stored_evaluation
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore

    with RunStore.open(run_dir, readonly=True) as store:
        cfg = load_config(store)
        done = len(store.online_episodes())
        status = "finished" if store.status == "finished" and done >= cfg.episodes else store.status
        ev = stored_evaluation(store, eval_rollouts)
        if ev is None and eval_rollouts is not None:
            ev = stored_evaluation(store)  # an evaluation at another size is better than none
        rows = store.metrics()
        sweep_meta = store.get_meta("sweep", {}) or {}
        commit = str((store.versions or {}).get("jetx_commit", "unknown"))
        model = final_model(store)
    last = rows[-1] if rows else {}
    settings = {k: v for k, v in cfg.to_dict().items() if k not in NOT_FACTORS}
    if sweep_meta.get("error_rate") is not None:
        settings["error_rate"] = sweep_meta["error_rate"]
    else:  # no target rate given: only a noiseless oracle has a known error rate
        settings["error_rate"] = 0.0 if cfg.beta == 0 and cfg.epsilon == 0 else None
    res = _read_job_result(run_dir, result_file)
    return RunRecord(
        name=run_dir.name, path=str(run_dir), task=cfg.task, model=cfg.model, seed=cfg.seed,
        settings=settings, status=status, episodes_done=done, episodes=cfg.episodes,
        orr=None if ev is None else ev.get("orr"), eval_rollouts=None if ev is None else ev.get("rollouts"),
        rank_corr=last.get("eval_kendall"), reward_corr=last.get("eval_pearson"), n_leaves=last.get("n_leaves"),
        loss_01=last.get("loss_01"), wall_s=res.wall_s, cpu_s=res.cpu_s,
        max_rss_mb=res.max_rss_mb, error=res.error if res.status == "failed" else None,
        commit=commit, config=cfg.to_dict(), metrics=_columns(rows), evaluation=ev, final_model=model,
    )


def result_path(folder: str | Path, name: str) -> Path:
    """Where the results file of run `name` lives in `folder`."""
    return Path(folder) / f"{name}.json"


def write_result(folder: str | Path, record: RunRecord) -> Path:
    """Write `record` as ``folder/NAME.json`` atomically (a reader never sees half a file)."""
    from jetx.sweep.worker import write_json

    path = result_path(folder, record.name)
    write_json(path, record.to_dict())
    return path


def finished_result(folder: str | Path, name: str, config: dict[str, Any], eval_rollouts: int,
                    commit: str) -> RunRecord | None:
    """The results file of run `name` in `folder` if it records that very run finished, else None.

    "That very run": a complete result of status 'finished' with an evaluation of `eval_rollouts`
    rollouts, made by `commit` with exactly `config`. A sweep then need not run it again even where its run
    folder is gone (a study continued on another machine from committed results files). An unclean
    `commit` ('unknown', '+dirty') never matches: such code cannot be known to be the same.
    """
    if commit == "unknown" or commit.endswith("+dirty"):
        return None
    path = result_path(folder, name)
    try:
        record = RunRecord.from_dict(json.loads(path.read_text(encoding="utf-8")), str(path))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, JetxError, TypeError):
        return None
    if (record.commit != commit or record.status != "finished" or record.eval_rollouts != eval_rollouts
            or record.orr is None or record.config != config):
        return None
    return record


def is_results_folder(folder: str | Path) -> bool:
    """Whether `folder` holds results files (and no run folders)."""
    folder = Path(folder)
    return folder.is_dir() and any(folder.glob("*.json")) and not any(folder.glob("*/run.sqlite")) \
        and not (folder / "runs").is_dir()


def read_results(folder: str | Path, commit: str | None = None) -> tuple[list[RunRecord], list[str], str | None]:
    """Every complete results file of `folder` of one commit: (records, skipped 'FILE: why', commit).

    The commit is `commit`, or the one most files share (ties: the alphabetically first file's).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise JetxError(f"{folder}: no such folder")
    records: list[RunRecord] = []
    skipped: list[str] = []
    for path in sorted(folder.glob("*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            skipped.append(f"{path.name}: unreadable or truncated ({type(exc).__name__})")
            continue
        if isinstance(data, dict) and data.get("format") != RESULT_FORMAT:
            continue  # another kind of JSON file (a manifest, a note): not a result, not reported
        try:
            records.append(RunRecord.from_dict(data, str(path)))
        except (JetxError, TypeError) as exc:
            skipped.append(f"{path.name}: {str(exc).split(': ', 1)[-1]}")
    if commit is None and records:
        counts = Counter(r.commit for r in records)
        top = max(counts.values())
        commit = next(r.commit for r in records if counts[r.commit] == top)
    keep = [r for r in records if r.commit == commit]
    skipped += [f"{Path(r.path).name}: made by commit {r.commit}, not {commit}" for r in records if r.commit != commit]
    return keep, skipped, commit
