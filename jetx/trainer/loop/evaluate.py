"""`jetx eval`: the oracle regret ratio of a trained run's final reward model (paper Table 1).

ORR = (median oracle-agent return - median model-agent return) / (median oracle-agent return - median
random-agent return), all returns measured by the task's oracle (section "Quantitative Performance").

The three agents fly the same `rollouts` initial conditions (rollout k starts from
``jetx.trainer.loop.orr_reference.ROLLOUT_SEED_BASE + k``; common random numbers make the comparison fairer than
independent draws) with the run's planner settings. The model agent plans on the final update's reward
model. The oracle and random agents' rollouts are deterministic functions of k and the planner settings,
and the run's reference data (made when the run started) already holds rollouts 0 .. R-1 of both; those
are reused when ``rollouts`` <= R unless ``fresh`` asks to fly them again (same numbers, minus the wait).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from jetx.errors import JetxError
from jetx.limits import MAX_ROLLOUTS
from jetx.trainer.loop import metrics as M
from jetx.trainer.loop.store import RunStore, store_path

Progress = Callable[[str, int, int], None]

# Features whose per-step series every evaluation rollout of the model agent keeps in the result (paper
# Figure 5: trajectories of the final agents coloured by their regret; jetx.sweep draws it).
SERIES_FEATURES: dict[str, tuple[str, ...]] = {
    "follow": ("up_error", "dist"),
    "chase": ("alt", "dist"),
    "land": ("alt", "pitch_error", "abs_roll"),
}


def load_model(store: RunStore, update: int | None = None) -> Any:
    """The reward model of an update (default the last) of a training run."""
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.learners import learner_for

    cfg = load_config(store)
    return learner_for(cfg.model).load_model(store, update, cfg)


def evaluate_run(run: str | Path, rollouts: int = 100, fresh: bool = False,
                 progress: Progress | None = None, save: bool = True) -> dict[str, Any]:
    """Fly the final model's agent (and, if needed, the oracle and random agents); return the ORR.

    Args:
        run: the run folder.
        rollouts: episodes per agent.
        fresh: fly the oracle and random agents even when the run's reference data has their rollouts.
        progress: called as (agent, done, total).
        save: also record the result in the run store (artifact ``eval/<rollouts>``) when no training
            process holds the run.

    Returns:
        {'orr', 'median_return_model', 'median_return_oracle', 'median_return_random', 'rollouts',
         'returns_model' and 'predicted_returns_model' (per rollout), 'series_model' (per rollout, the
         per-step values of each of 'series_features', rounded to 1e-3), ...}.
    """
    from jetx.trainer.loop.lock import run_lock
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.orr_reference import ReferenceData, dynamics_sha256

    if not 1 <= rollouts <= MAX_ROLLOUTS:
        raise JetxError(f"--rollouts must be in 1..{MAX_ROLLOUTS}, got {rollouts}")
    t0 = time.perf_counter()
    with RunStore.open(run, readonly=True) as store:
        cfg = load_config(store)
        if store.n_updates == 0:
            raise JetxError(f"{store.path.parent}: the run has no reward model yet (train it first)")
        model = load_model(store)
        n_updates, episodes_done = store.n_updates, len(store.online_episodes())
        trained_sha = store.get_meta("dynamics_sha256")
        stored = store.artifact("reference")
        ref = ReferenceData.from_bytes(stored[0], f"{store.path} reference data") if stored else None

    from jetx.trainer.flight.features import FEATURE_NAMES

    cols = [FEATURE_NAMES.index(f) for f in SERIES_FEATURES[cfg.task]]
    dyn_sha = dynamics_sha256(cfg.task, cfg.dynamics)
    ret_model, series, predicted = _fly(cfg, "model", rollouts, progress, model, cols)
    sources = {}
    ret = {}
    for agent in ("oracle", "random"):
        stored_returns = None if fresh else _reference_returns(ref, agent, rollouts, cfg, dyn_sha)
        ret[agent] = _fly(cfg, agent, rollouts, progress)[0] if stored_returns is None else stored_returns
        sources[agent] = "flown" if stored_returns is None else "reference data"
    med = {"model": float(np.median(ret_model)), "oracle": float(np.median(ret["oracle"])),
           "random": float(np.median(ret["random"]))}
    result = {
        "orr": M.oracle_regret_ratio(med["model"], med["oracle"], med["random"]),
        "median_return_model": med["model"],
        "median_return_oracle": med["oracle"],
        "median_return_random": med["random"],
        "rollouts": int(rollouts),
        "run": str(store_path(run).parent),
        "task": cfg.task,
        "model": cfg.model,
        "seed": cfg.seed,
        "update": n_updates,
        "episodes_done": episodes_done,
        "oracle_random_source": sources,
        "dynamics_sha256": dyn_sha,
        "dynamics_changed_since_training": dyn_sha != trained_sha if trained_sha is not None else None,
        "returns_model": ret_model.tolist(),
        "predicted_returns_model": predicted,
        "series_features": list(SERIES_FEATURES[cfg.task]),
        "series_model": series,
        "eval_s": time.perf_counter() - t0,
    }
    if save and not run_lock(store_path(run).parent).held():
        try:
            with RunStore.open(run, readonly=False) as w:
                w.put_artifact(f"eval/{rollouts}", json.dumps(result).encode(), {"created": time.time()})
        except Exception:  # an unwritable run folder must not lose the printed result
            pass
    return result


def _fly(cfg: Any, agent: str, rollouts: int, progress: Progress | None, model: Any = None,
         cols: list[int] | None = None) -> tuple[np.ndarray, list[list[list[float]]], list[float]]:
    """Rollouts 0 .. rollouts-1 of `agent` ('model' plans on `model`): (oracle returns, and for the model
    agent the per-step series of feature columns `cols` and the model's predicted returns)."""
    from jetx.trainer.loop.orr_reference import fly_rollout

    out, series, predicted = [], [], []
    for k in range(rollouts):
        tr = fly_rollout(cfg.task, agent, k, cfg.planner, reward_model=model, dynamics=cfg.dynamics)
        out.append(tr.oracle_return)
        if agent == "model":
            series.append([np.round(tr.features[:, c], 3).tolist() for c in cols or []])
            predicted.append(float(np.sum(np.asarray(model.predict(tr.features), dtype=np.float64))))
        if progress is not None:
            progress(agent, k + 1, rollouts)
    return np.array(out), series, predicted


def _reference_returns(ref: Any, agent: str, rollouts: int, cfg: Any, dyn_sha: str) -> np.ndarray | None:
    """The run's stored returns of the oracle or random `agent`, if they stand in for flying: enough of
    them, made the same way, down to the dynamics weights file; else None."""
    if ref is None:
        return None
    have = ref.oracle_returns if agent == "oracle" else ref.random_returns
    usable = (have.shape[0] >= rollouts and ref.settings.planner == cfg.planner
              and ref.settings.dynamics == cfg.dynamics and ref.info.get("dynamics_sha256") == dyn_sha)
    return have[:rollouts] if usable else None


def stored_evaluation(store: RunStore, rollouts: int | None = None) -> dict[str, Any] | None:
    """The latest saved `jetx eval` result of a run (the one with most rollouts if not given)."""
    names = [n for n in store.artifact_names() if n.startswith("eval/")]
    if rollouts is not None:
        names = [n for n in names if n == f"eval/{rollouts}"]
    if not names:
        return None
    best = max(names, key=lambda n: int(n.split("/", 1)[1]) if n.split("/", 1)[1].isdigit() else -1)
    data = store.artifact(best)
    return None if data is None else json.loads(data[0].decode())
