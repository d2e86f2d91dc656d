"""Pretraining of the dynamics ensemble on uniform-random transitions (`jetx pretrain`).

Paper section "Model-based RL Algorithm": collect 1e5 transitions with a uniform random policy, then update
each network on 1e5 independently sampled minibatches of 256 transitions. The authors' code used Adam with
learning rate 1e-3 (facts file, "PETS"); so does this module. Each member draws its own minibatch every
step (independent sampling is what makes the members of a bootstrap-free ensemble differ, together with
their independent initialisations).

Early stopping: every ``eval_every`` steps the one-step validation MSE (normalised units, on held-out
*episodes*, ``val_fraction`` of them) is measured per member; training stops when the ensemble-mean MSE has
not improved by a relative ``min_improvement`` for ``patience`` evaluations, after ``max_seconds`` of
training, or on Ctrl-C / SIGTERM; the weights of the best evaluation are kept in every case. The weights
file records why and where it stopped.

Prediction errors (`prediction_errors`): k-step open-loop rollouts of each member from every start step of
held-out episodes, driven by the recorded actions, compared with the recorded states; RMSE per state group
(`jetx.trainer.flight.state.STATE_GROUPS`, SI units), averaged over members, beside the RMSE of predicting "no
change" over the same k steps as a scale.
"""

from __future__ import annotations

import copy
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from jetx.errors import JetxError
from jetx.trainer.pets.dynamics import DynamicsConfig, DynamicsEnsemble, save_dynamics
from jetx.trainer.flight.state import ACTION_DIM, STATE_DIM, STATE_GROUPS


@dataclass(frozen=True)
class PretrainConfig:
    """Pretraining settings (defaults: the paper's budget and the authors' optimiser).

    Attributes:
        transitions: random-policy transitions to collect (paper: 1e5).
        steps: gradient steps per member (paper: 1e5), each on its own minibatch.
        batch: minibatch size (paper: 256).
        lr: Adam learning rate (authors' code: 1e-3).
        val_fraction: share of episodes held out for validation and error reports.
        eval_every: steps between validation checks.
        patience: validation checks without relative improvement >= min_improvement before stopping
            (0 disables early stopping).
        min_improvement: relative improvement of the validation loss that counts as progress.
        max_seconds: stop training after this long (wall clock), keeping the best weights; None: no limit.
        seed: seeds the data collection, the initialisation and the minibatches.
    """

    transitions: int = 100_000
    steps: int = 100_000
    batch: int = 256
    lr: float = 1e-3
    val_fraction: float = 0.1
    eval_every: int = 1000
    patience: int = 10
    min_improvement: float = 0.005
    max_seconds: float | None = None
    seed: int = 0


@dataclass
class Transitions:
    """Recorded episodes, as flat transitions plus per-episode bounds.

    Attributes:
        states, actions, next_states: [N, 37], [N, 4], [N, 37] float32.
        episode: [N] episode index of each transition (contiguous, in time order).
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def episodes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per episode: (states [T + 1, 37], actions [T, 4])."""
        out = []
        bounds = np.flatnonzero(np.diff(self.episode)) + 1
        for idx in np.split(np.arange(len(self)), bounds):
            if idx.size == 0:
                continue
            states = np.concatenate([self.states[idx], self.next_states[idx[-1:]]], axis=0)
            out.append((states, self.actions[idx]))
        return out

    def subset(self, mask: np.ndarray) -> "Transitions":
        """The transitions where mask is True."""
        return Transitions(self.states[mask], self.actions[mask], self.next_states[mask], self.episode[mask])

    def save(self, path: str | Path) -> None:
        """Write as a compressed .npz (creating its folder)."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, states=self.states, actions=self.actions, next_states=self.next_states,
                            episode=self.episode)

    @classmethod
    def load(cls, path: str | Path) -> "Transitions":
        """Read a file written by `save`."""
        try:
            with np.load(path) as z:
                return cls(z["states"], z["actions"], z["next_states"], z["episode"])
        except (OSError, KeyError, ValueError) as exc:
            raise JetxError(f"{path}: not a transitions file ({exc})") from exc

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[Any]) -> "Transitions":
        """From `jetx.trainer.flight.trajectory.Trajectory` records (states [T + 1, 37], actions [T, 4]).

        Only the steps actually flown count: `fly_episode` pads a crashed episode to its step limit by
        repeating the final state with zero actions (an absorbing failure, ``info['flown_steps']`` real
        steps), and those pseudo-transitions are no dynamics to learn from.
        """
        s, a, n, e = [], [], [], []
        for i, tr in enumerate(trajectories):
            flown = int(tr.info.get("flown_steps", tr.length))
            if flown == 0:
                continue
            st = np.asarray(tr.states[: flown + 1], dtype=np.float32)
            s.append(st[:-1])
            n.append(st[1:])
            a.append(np.asarray(tr.actions[:flown], dtype=np.float32))
            e.append(np.full(flown, i, dtype=np.int64))
        return cls(np.concatenate(s), np.concatenate(a), np.concatenate(n), np.concatenate(e))


def collect_random(task: str, n_transitions: int, seed: int, progress: Callable[[int], None] | None = None) -> Transitions:
    """Fly uniform-random episodes of ``task`` until ``n_transitions`` flown transitions are recorded.

    Episode i uses initial conditions from seed ``seed * 1_000_003 + i`` (distinct per pretraining seed)
    and a random policy on that seed's policy stream (`jetx.trainer.flight.policies.policy_rng`). Transitions with a non-finite value are dropped
    (the simulator should never produce one; counted in the episode loop only).
    """
    from jetx.trainer.flight.policies import policy_rng
    from jetx.trainer.flight.policies import RandomPolicy
    from jetx.trainer.flight.tasks import fly_episode

    trajs = []
    total, i = 0, 0
    while total < n_transitions:
        ep_seed = seed * 1_000_003 + i
        policy = RandomPolicy(policy_rng(ep_seed))
        tr = fly_episode(task, policy, seed=ep_seed)
        i += 1
        flown = int(tr.info.get("flown_steps", tr.length))  # without the absorbing-failure padding
        if flown == 0:
            continue
        if not (np.isfinite(tr.states).all() and np.isfinite(tr.actions).all()):
            continue
        trajs.append(tr)
        total += flown
        if progress is not None:
            progress(min(total, n_transitions))
    data = Transitions.from_trajectories(trajs)
    keep = np.arange(len(data)) < n_transitions
    return data.subset(keep)


def split_episodes(data: Transitions, val_fraction: float, seed: int) -> tuple[Transitions, Transitions]:
    """Random split by episode (so validation states are not neighbours of training states)."""
    episodes = np.unique(data.episode)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(val_fraction * len(episodes)))) if len(episodes) > 1 else 0
    val_eps = rng.choice(episodes, size=n_val, replace=False)
    is_val = np.isin(data.episode, val_eps)
    return data.subset(~is_val), data.subset(is_val)


@dataclass
class TrainResult:
    """What training did: the history of validation losses and where it stopped."""

    steps_done: int
    best_step: int
    stopped_early: bool
    val_loss: list[float]  # per member, at the best step (the training loss: NLL or MSE, normalised)
    val_mse: list[float]  # per member, one-step MSE in normalised output units, at the best step
    history: list[dict[str, Any]] = field(default_factory=list)  # {step, train_loss, val_loss, val_mse, seconds}
    seconds: float = 0.0
    stop_reason: str = "steps"  # 'steps' (ran them all), 'plateau', 'time_budget' or 'interrupted'


def _tensors(data: Transitions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return (torch.as_tensor(data.states, dtype=torch.float32), torch.as_tensor(data.actions, dtype=torch.float32),
            torch.as_tensor(data.next_states, dtype=torch.float32))


@torch.no_grad()
def _validate(model: DynamicsEnsemble, val: tuple[torch.Tensor, ...], max_rows: int = 20_000) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-member validation (loss, normalised one-step MSE) on the same rows for every member."""
    s, a, n = (t[:max_rows] for t in val)
    e = model.n_members
    S, A, N = (t.unsqueeze(0).expand(e, *t.shape) for t in (s, a, n))
    loss = model.loss(S, A, N)
    mean, _ = model.forward_normalised(model.normalise_input(S, A))
    mse = ((mean - model.normalise_delta(N - S)) ** 2).mean(dim=(1, 2))
    return loss, mse


def train_ensemble(
    model: DynamicsEnsemble,
    train: Transitions,
    val: Transitions,
    config: PretrainConfig,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    keep_normalisation: bool = False,
) -> TrainResult:
    """Fit every member on its own minibatches; early stop on a validation plateau (see module doc).

    Sets the model's normalisation from ``train`` first, unless ``keep_normalisation`` (continuing the
    training of a loaded model). ``progress(step, stats)`` is called every ``eval_every`` steps (and at
    the end).
    """
    if len(train) < config.batch:
        raise JetxError(f"only {len(train)} training transitions, fewer than one batch of {config.batch}")
    t0 = time.perf_counter()
    s, a, n = _tensors(train)
    vt = _tensors(val) if len(val) else _tensors(train)
    if not keep_normalisation:
        model.set_normalisation(s, a, n)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed + 1)
    e = model.n_members
    best = (float("inf"), 0, copy.deepcopy(model.state_dict()))
    history: list[dict[str, Any]] = []
    bad_checks = 0
    running = 0.0
    step = 0
    stop_reason = "steps"
    ref_score = float("inf")  # the score the patience counts from (last significant improvement)
    best_loss = best_mse = None
    try:
        for step in range(1, config.steps + 1):
            idx = torch.randint(len(train), (e, config.batch), generator=gen)
            loss = model.loss(s[idx], a[idx], n[idx]).sum()  # members share no parameters: sum = independent fits
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += float(loss.detach()) / e
            if step % config.eval_every == 0 or step == config.steps:
                model.eval()
                v_loss, v_mse = _validate(model, vt)
                model.train()
                stats = {"step": step, "train_loss": running / (step - (history[-1]["step"] if history else 0)),
                         "val_loss": float(v_loss.mean()), "val_mse": float(v_mse.mean()),
                         "seconds": time.perf_counter() - t0}
                running = 0.0
                history.append(stats)
                score = stats["val_mse"]  # the same quantity for both member types
                if score < best[0]:
                    best = (score, step, copy.deepcopy(model.state_dict()))
                    best_loss, best_mse = v_loss.tolist(), v_mse.tolist()
                if score < ref_score * (1 - config.min_improvement):
                    ref_score, bad_checks = score, 0
                else:
                    bad_checks += 1
                if progress is not None:
                    progress(step, stats)
                if config.patience and bad_checks >= config.patience:
                    stop_reason = "plateau"
                    break
                if config.max_seconds is not None and time.perf_counter() - t0 > config.max_seconds:
                    stop_reason = "time_budget"
                    break
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM: keep the best weights so far
        stop_reason = "interrupted"
    model.load_state_dict(best[2])
    model.eval()
    if best_loss is None:  # never evaluated (steps < eval_every, or interrupted early): evaluate now
        v_loss, v_mse = _validate(model, vt)
        best_loss, best_mse = v_loss.tolist(), v_mse.tolist()
    return TrainResult(step, best[1], stop_reason != "steps", best_loss, best_mse or [], history,
                       time.perf_counter() - t0, stop_reason)


@torch.no_grad()
def prediction_errors(model: DynamicsEnsemble, data: Transitions, horizons: Sequence[int] = (1, 10)) -> dict[str, Any]:
    """Open-loop k-step prediction RMSE per state group on the episodes of ``data`` (SI units).

    For every start step t of every episode with t + k <= T, each member rolls out k steps from the
    recorded state with the recorded actions. Returns {"k": {"model": {group: rmse}, "no_change": {group:
    rmse}, "n": windows}} with the model RMSE averaged over members (the error a TS1 planner sees).
    """
    model.eval()
    out: dict[str, Any] = {}
    eps = data.episodes()
    for k in horizons:
        starts, acts, targets = [], [], []
        for states, actions in eps:
            T = len(actions)
            for t in range(T - k + 1):
                starts.append(states[t])
                acts.append(actions[t : t + k])
                targets.append(states[t + k])
        if not starts:
            out[str(k)] = {"model": {}, "no_change": {}, "n": 0}
            continue
        s0 = torch.as_tensor(np.stack(starts), dtype=torch.float32)
        A = torch.as_tensor(np.stack(acts), dtype=torch.float32)  # [W, k, 4]
        tgt = torch.as_tensor(np.stack(targets), dtype=torch.float32)
        e = model.n_members
        s = s0.unsqueeze(0).expand(e, *s0.shape).contiguous()
        for h in range(k):
            s = model.step_all(s, A[:, h].unsqueeze(0).expand(e, *A[:, h].shape).contiguous())
        err2 = ((s - tgt) ** 2).double()  # [E, W, 37]
        base2 = ((s0 - tgt) ** 2).double()
        model_rmse = {g: float(err2[..., idx].mean(dim=(1, 2)).sqrt().mean()) for g, idx in STATE_GROUPS.items()}
        base_rmse = {g: float(base2[..., idx].mean().sqrt()) for g, idx in STATE_GROUPS.items()}
        finite = bool(torch.isfinite(s).all())
        out[str(k)] = {"model": model_rmse, "no_change": base_rmse, "n": len(starts), "finite": finite}
    return out


PretrainProgress = Callable[[str, int, int, dict[str, float]], None]
"""How `pretrain` reports progress: called as ``(phase, done, total, stats)``. Phases, in order:
``'collecting'`` (done of total random-policy transitions; first with done 0; skipped when the data is
given or read from a cache), ``'training'`` (done of total gradient steps; first with done 0 and empty
stats, then after every validation check with that check's stats: step, train_loss, val_loss, val_mse,
seconds) and ``'trained'`` (once, done = total, stats ``{'best_val_mse': ...}``); then the errors are
measured and the file written."""


def pretrain(
    task: str,
    out: str | Path | None = None,
    config: PretrainConfig | None = None,
    model_config: DynamicsConfig | None = None,
    data: Transitions | None = None,
    data_path: str | Path | None = None,
    dtype: torch.dtype = torch.float16,
    progress: PretrainProgress | None = None,
    init: str | Path | None = None,
) -> tuple[DynamicsEnsemble, dict[str, Any]]:
    """Collect random-policy transitions (unless ``data`` is given), train, evaluate and save.

    Args:
        task: 'follow', 'chase' or 'land'.
        out: weights file; default ``jetx/assets/dynamics_<task>.pt``.
        config, model_config: training and architecture settings (defaults: the paper's).
        data: transitions to train on instead of collecting new ones.
        data_path: a transitions cache (.npz): read when it exists (its first ``config.transitions``
            transitions), else the collected transitions are written there.
        dtype: storage dtype of the weights (float16 halves the file; measured to cost no accuracy).
        progress: told how collecting and training go (`PretrainProgress`); None: nothing is reported.
        init: a weights file of the same task to continue training from (its architecture and
            normalisation are kept; ``model_config`` is ignored; Adam restarts). The total step count is
            recorded.

    Returns:
        (trained model, the metadata written with it).
    """
    from jetx.trainer.pets.dynamics import default_weights_path
    from jetx.trainer.flight.task_names import check_task

    check_task(task)
    config = config or PretrainConfig()
    model_config = model_config or DynamicsConfig()
    out = Path(out) if out is not None else default_weights_path(task)
    torch.manual_seed(config.seed)
    t0 = time.perf_counter()
    previous = _sigterm_as_interrupt()
    try:
        return _pretrain(task, out, config, model_config, data, data_path, dtype, progress, t0, init)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _sigterm_as_interrupt() -> Any:
    """Make SIGTERM raise KeyboardInterrupt (so `kill` stops training and still saves); the old handler."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _pretrain(task: str, out: Path, config: PretrainConfig, model_config: DynamicsConfig, data: Transitions | None,
              data_path: str | Path | None, dtype: torch.dtype, progress: PretrainProgress | None, t0: float,
              init: str | Path | None = None) -> tuple[DynamicsEnsemble, dict[str, Any]]:
    from jetx.trainer.pets.dynamics import load_dynamics

    def tell(phase: str, done: int, total: int, stats: dict[str, float] | None = None) -> None:
        if progress is not None:
            progress(phase, done, total, stats or {})

    if data is None and data_path is not None and Path(data_path).exists():
        data = Transitions.load(data_path)
        if len(data) < config.transitions:
            raise JetxError(f"{data_path} holds {len(data)} transitions, fewer than the {config.transitions} asked for")
        data = data.subset(np.arange(len(data)) < config.transitions)
    if data is None:
        tell("collecting", 0, config.transitions)
        data = collect_random(task, config.transitions, config.seed,
                              lambda n: tell("collecting", n, config.transitions))
        if data_path is not None:
            data.save(data_path)
    collect_s = time.perf_counter() - t0
    train, val = split_episodes(data, config.val_fraction, config.seed)
    if init is not None:
        model = load_dynamics(task, init)
        # the saved weights are those of the best step of the earlier run(s)
        steps_before = int(model.meta.get("total_steps", model.meta.get("best_step", 0)))
        model_config = model.config
    else:
        model = DynamicsEnsemble(model_config, seed=config.seed)
        steps_before = 0
    tell("training", 0, config.steps)
    result = train_ensemble(model, train, val, config, lambda step, stats: tell("training", step, config.steps, stats),
                            keep_normalisation=init is not None)
    tell("trained", config.steps, config.steps, {"best_val_mse": min(result.val_mse)})
    errors = prediction_errors(model, val)
    meta = {
        "task": task,
        "data": str(data_path) if data_path is not None else None,
        "train_config": asdict(config),
        "n_train": len(train),
        "n_val": len(val),
        "collect_seconds": collect_s,
        "train_seconds": result.seconds,
        "steps_done": result.steps_done,
        "best_step": result.best_step,
        "init_from": str(init) if init is not None else None,
        "steps_before": steps_before,
        "total_steps": steps_before + result.best_step,
        "stopped_early": result.stopped_early,
        "stop_reason": result.stop_reason,
        "val_loss": result.val_loss,
        "val_mse": result.val_mse,
        "history": result.history,
        "errors_random": errors,
    }
    save_dynamics(model, out, task, meta, dtype=dtype)
    return model, meta


__all__ = ["PretrainConfig", "PretrainProgress", "Transitions", "collect_random", "split_episodes", "train_ensemble",
           "prediction_errors", "pretrain", "TrainResult", "ACTION_DIM", "STATE_DIM"]
