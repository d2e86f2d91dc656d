"""`jetx runs`: find run folders and summarise their state (task, model, progress, status, last metrics).

Status of a run:

* ``finished``: all episodes committed;
* ``running``: a live `jetx train` process holds the run's lock;
* ``interrupted``: the store says it was running but no process holds it (killed; `jetx train --resume`);
* ``stopped``: interrupted with Ctrl-C;
* ``created``: made but no episode committed yet;
* ``error``: the file is not a readable jetx run store (the message says why).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from jetx.errors import JetxError
from jetx.trainer.loop.store import STORE_FILENAME, RunStore


@dataclass
class RunSummary:
    """One row of `jetx runs`."""

    path: str
    status: str
    task: str | None = None
    model: str | None = None
    seed: int | None = None
    episodes_done: int = 0
    episodes: int | None = None
    prefs_done: int = 0
    prefs: int | None = None
    last: dict[str, Any] | None = None
    eval_orr: float | None = None
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form."""
        return asdict(self)


def find_runs(folder: str | Path) -> list[Path]:
    """Run folders at or below `folder` (two levels deep), sorted by path."""
    folder = Path(folder)
    if not folder.exists():
        raise JetxError(f"{folder}: no such folder")
    if (folder / STORE_FILENAME).is_file():
        return [folder]
    if not folder.is_dir():
        raise JetxError(f"{folder}: not a folder")
    found = {p.parent for p in folder.glob(f"*/{STORE_FILENAME}")}
    found |= {p.parent for p in folder.glob(f"*/*/{STORE_FILENAME}")}
    return sorted(found)


def summarise(run_dir: Path) -> RunSummary:
    """The state of one run (never raises for a bad store: it becomes an 'error' row)."""
    from jetx.trainer.loop.evaluate import stored_evaluation
    from jetx.trainer.loop.lock import run_lock
    from jetx.trainer.loop.config import load_config

    try:
        with RunStore.open(run_dir, readonly=True) as store:
            cfg = load_config(store)
            done = len(store.online_episodes())
            status = store.status
            if done >= cfg.episodes and status == "finished":
                status = "finished"
            elif run_lock(run_dir).held():
                status = "running"
            elif status == "running":
                status = "interrupted"
            elif done == 0:
                status = "created"
            ev = stored_evaluation(store)
            return RunSummary(
                path=str(run_dir), status=status, task=cfg.task, model=cfg.model, seed=cfg.seed,
                episodes_done=done, episodes=cfg.episodes, prefs_done=store.n_preferences(), prefs=cfg.prefs,
                last=store.last_metrics(), eval_orr=None if ev is None else ev.get("orr"),
            )
    except JetxError as exc:
        return RunSummary(path=str(run_dir), status="error", error=str(exc))
    except Exception as exc:  # sqlite errors on damaged pages and the like: report, keep listing
        return RunSummary(path=str(run_dir), status="error", error=f"{type(exc).__name__}: {exc}")


def list_runs(folder: str | Path = "runs") -> list[RunSummary]:
    """Summaries of every run under `folder`."""
    return [summarise(p) for p in find_runs(folder)]


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec) if isinstance(x, (int, float)) else str(x)


def runs_table(rows: list[RunSummary]) -> str:
    """Run summaries as an aligned plain-text table (one line per run; greppable, any terminal width).

    Columns: run folder, task, model, seed, episodes done/total, preferences done/total, status, and the
    last episode's oracle return, online ORR, tree leaves, 0-1 loss on the graph and Kendall tau on the
    evaluation dataset, then the ORR of the latest `jetx eval` (``-`` where there is none).
    """
    head = ["run", "task", "model", "seed", "episodes", "prefs", "status", "return", "ORR", "leaves",
            "loss01", "tau", "evalORR"]
    lines = []
    for r in rows:
        if r.status == "error":
            lines.append([r.path, "-", "-", "-", "-", "-", f"error: {r.error}"])
            continue
        last = r.last or {}
        lines.append([
            r.path, r.task or "-", r.model or "-", str(r.seed), f"{r.episodes_done}/{r.episodes}",
            f"{r.prefs_done}/{r.prefs}", r.status, _fmt(last.get("oracle_return"), ".1f"), _fmt(last.get("orr")),
            _fmt(last.get("n_leaves"), "d"), _fmt(last.get("loss_01")), _fmt(last.get("eval_kendall")),
            _fmt(r.eval_orr),
        ])
    full = [ln for ln in lines if len(ln) == len(head)]
    widths = [max([len(head[i])] + [len(ln[i]) for ln in full]) for i in range(len(head))]
    right = {3, 4, 5, 7, 8, 9, 10, 11, 12}

    def fmt(cells: list[str]) -> str:
        out = []
        for i, c in enumerate(cells):
            last_cell = i == len(cells) - 1
            if last_cell and len(cells) < len(head):
                out.append(c)
            else:
                out.append(c.rjust(widths[i]) if i in right else c.ljust(widths[i]))
        return "  ".join(out).rstrip()

    return "\n".join([fmt(head)] + [fmt(ln) for ln in lines])


# -- comparing runs ----------------------------------------------------------------------------------

_VOLATILE_KEYS = {"timings", "created"}


def _canonical(obj: Any) -> Any:
    """`obj` without wall-clock values (keys 'timings', 'created' and any ending in '_s')."""
    if isinstance(obj, dict):
        return {k: _canonical(v) for k, v in sorted(obj.items())
                if k not in _VOLATILE_KEYS and not str(k).endswith("_s")}
    if isinstance(obj, list):
        return [_canonical(v) for v in obj]
    return obj


def content_digest(run: str | Path) -> dict[str, str]:
    """sha256 per table of everything a run computed, timings and timestamps left out.

    Two runs with the same settings and seed have equal digests exactly when they flew the same
    trajectories, collected the same preferences, fitted the same models and measured the same metrics;
    this is how resumed runs are checked against uninterrupted ones.
    """
    import hashlib
    import json

    from jetx.trainer.reward.nn import NNRewardModel

    out: dict[str, str] = {}
    with RunStore.open(run, readonly=True) as store:
        h = hashlib.sha256()
        for i in store.trajectory_ids():
            tr = store.trajectory(i)
            for arr in (tr.states, tr.actions, tr.features, tr.oracle_rewards):
                h.update(arr.tobytes())
            leaf = tr.info.get("leaf_ids")
            h.update(b"-" if leaf is None else leaf.tobytes())
            h.update(json.dumps([tr.task, tr.seed, tr.end_reason, tr.info.get("episode")]).encode())
        out["trajectories"] = h.hexdigest()
        prefs = store.preferences()
        h = hashlib.sha256()
        h.update(json.dumps([prefs.a.tolist(), prefs.b.tolist(), prefs.p.tolist(), prefs.annotator,
                             prefs.episode.tolist()]).encode())
        out["preferences"] = h.hexdigest()
        h = hashlib.sha256()
        for n in range(1, store.n_updates + 1):
            up = store.update(n)
            tree = None if up.model_json is None else _canonical(json.loads(up.model_json))
            weights = None
            if up.model_blob is not None:  # compare the numbers, not torch.save's container bytes
                m = NNRewardModel.from_bytes(up.model_blob)
                weights = hashlib.sha256(b"".join(t.numpy().tobytes() for t in m.net.state_dict().values())
                                         ).hexdigest()
            h.update(json.dumps([up.episode, up.model_kind, tree, weights, up.loss_01, up.loss_nll,
                                 _canonical(up.info)], sort_keys=True).encode())
        out["updates"] = h.hexdigest()
        h = hashlib.sha256()
        h.update(json.dumps([_canonical(m) for m in store.metrics()], sort_keys=True).encode())
        out["metrics"] = h.hexdigest()
    return out
