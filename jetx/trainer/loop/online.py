"""The online preference-learning loop behind `jetx train` (paper section "Online Learning Process").

CleanRL style: every hyperparameter sits in `TrainConfig` (`jetx.trainer.loop.config`), with the paper's
values and where they come from; `train` is one readable loop over episodes. Per episode i (1-based):

1. **Fly**: the PETS agent plans on the latest reward model (the oracle reward for ``model="oracle"``) and
   flies trajectory xi^i (trajectory id i - 1).
2. **Ask**: the annotator (the task's B-Pref-style oracle with beta, gamma, epsilon, or people in
   `jetx label` sessions with ``annotator="human"`` or a name: the loop then waits for their answers, see
   `jetx.label.human`) compares xi^i with k_i earlier trajectories, each at most once, so no pair ever
   repeats. Which ones is `TrainConfig.query`'s pair-selection strategy (`jetx.trainer.loop.query`):
   ``random`` (the paper's protocol, the default) draws them uniformly without replacement. The loop learns from its own pairs only (preferences with an
   episode); answers labelling sessions add to a run without one are kept for `jetx experts`.
   The paper spreads K_max = 1000 preferences over N_max = 200 episodes (K_batch = K_max / N_max = 5) and
   the first episode has nothing to compare with; jetx keeps the budget exact: after episode i the graph
   holds floor(K_max (i - 1) / (N_max - 1)) preferences whenever the i - 1 earlier trajectories allow that
   many new pairs, and an early shortfall (episode 2 can make one pair, episode 3 two, ...) is made up
   as soon as possible, by about episode 11 at the paper's budget. Every episode after the first gets
   about K_batch = 5, and the run ends with exactly K_max.
3. **Refit**: the model's learner (`jetx.trainer.loop.learners`) updates it: trees are regrown from a
   single leaf on the whole graph (section "Iterated Policy and Reward Learning": growing from the current
   tree locked in poor solutions); the NN takes 100 more Adam steps and is never reset. ``oracle`` runs
   learn nothing (their "update" records the oracle reward).
4. **Measure** (paper Figure 4): see `jetx.trainer.loop.metrics` and `_Loop._metrics`.
5. **Commit**: the trajectory, its preferences, the update and the metrics go into the run store in
   ONE transaction, so a killed process loses at most the episode in flight.

The first episode: before any preference exists the reward model is a one-leaf tree (the same reward
everywhere) or the untrained NN (an arbitrary smooth reward). PETS planning on a constant reward ranks
all candidates equally, so the executed actions are draws from the planner's initial sampling
distribution: an exploratory, random-looking flight, which is what the paper's loop implies (the agent
"uses its latest policy", and there is no policy to speak of yet). The same goes for episode 2 onwards
until preferences make the tree split.

Randomness: everything comes from ``numpy.random.SeedSequence(seed, spawn_key=(episode,))``, split into
independent streams for flying (initial conditions and the planner's torch generator), pair drawing,
annotator labels and fitting (the tree's return-estimation start, the NN's minibatches); the NN's
initial weights come from the run seed. Nothing carries over between episodes except the stored data and,
for the NN, its weights and Adam moments (kept in the store's ``nn_state`` artifact). That is why a
resumed run (`resume`) continues exactly where the killed one stopped and ends with the same result as an
uninterrupted run: same trajectories, preferences, trees and metrics, bit for bit, on the same machine
with the same library versions and thread count (`TrainConfig.torch_threads`, pinned for that reason).
Timings and wall-clock timestamps are the only values that differ.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from jetx.errors import JetxError
from jetx.jsonable import to_jsonable
from jetx.trainer.loop import metrics as M
from jetx.trainer.loop.annotators import PeopleFactory, ask
from jetx.trainer.loop.config import CONFIG_KEY, TrainConfig, check_overrides, load_config
from jetx.trainer.loop.learners import learner_for
from jetx.trainer.loop.lock import run_lock
from jetx.trainer.loop.store import RunStore, store_path
from jetx.trainer.flight.trajectory import Trajectory

# --------------------------------------------------------------------------------------------------
# Pieces of the loop
# --------------------------------------------------------------------------------------------------


def prefs_target(cfg: TrainConfig, episode: int) -> int:
    """Preferences the graph should hold after `episode` (1-based): floor(K_max (i - 1) / (N_max - 1))."""
    if cfg.episodes == 1:
        return 0
    return (cfg.prefs * (episode - 1)) // (cfg.episodes - 1)


def n_new_prefs(cfg: TrainConfig, episode: int, done: int) -> int:
    """Preferences to ask for in `episode` given `done` so far (at most one per earlier trajectory)."""
    return max(0, min(prefs_target(cfg, episode) - done, episode - 1))


@dataclass
class EpisodeStreams:
    """The independent random streams of one episode (see the module docstring)."""

    fly: np.random.Generator
    pairs: np.random.Generator
    labels: np.random.Generator
    fit: np.random.Generator
    ic_seed: int  # initial conditions of the episode's flight


def episode_streams(seed: int, episode: int) -> EpisodeStreams:
    """Streams of `episode`, a pure function of (run seed, episode): what makes resuming exact."""
    fly, pairs, labels, fit = (np.random.default_rng(s) for s in
                               np.random.SeedSequence(seed, spawn_key=(episode,)).spawn(4))
    return EpisodeStreams(fly, pairs, labels, fit, ic_seed=int(fly.integers(0, 2**32)))


def reference_settings(cfg: TrainConfig) -> Any:
    """The `ReferenceSettings` (ORR medians, evaluation dataset) of a run's configuration."""
    from jetx.trainer.loop.orr_reference import ReferenceSettings, file_sha256

    return ReferenceSettings(task=cfg.task, rollouts=cfg.reference_rollouts, eval_trajectories=cfg.eval_trajectories,
                             noise_max=cfg.eval_noise_max, planner=cfg.planner, dynamics=cfg.dynamics,
                             dynamics_sha=None if cfg.dynamics is None else file_sha256(cfg.dynamics))


def model_returns(model: Any, X: np.ndarray, traj: np.ndarray) -> dict[int, float]:
    """Predicted return of every trajectory: {id: return}."""
    if X.shape[0] == 0:
        return {}
    return M.returns_by_id(np.asarray(model.predict(X), dtype=np.float64), traj)


# --------------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------------


ProgressFn = Callable[[dict[str, Any], "TrainConfig"], None]


@dataclass
class TrainResult:
    """What `train` hands back: where the run lives and how it went."""

    run_dir: Path
    config: TrainConfig
    episodes_done: int
    resumed_from: int  # episodes already committed when this process started
    status: str
    last_metrics: dict[str, Any] | None
    timings: dict[str, float] = field(default_factory=dict)


class _Loop:
    """State of one training process over a run store (built by `train` / `resume`)."""

    def __init__(self, store: RunStore, cfg: TrainConfig, progress: ProgressFn | None,
                 reference_progress: Callable[[str, int, int], None] | None,
                 people: PeopleFactory | None) -> None:
        import torch

        from jetx.trainer.flight.oracles import PreferenceOracle

        self.store, self.cfg, self.progress = store, cfg, progress
        self.learner = learner_for(cfg.model)
        torch.set_num_threads(cfg.torch_threads)
        if cfg.annotator == "oracle":
            self.annotator: Any = PreferenceOracle(cfg.task, beta=cfg.beta, gamma=cfg.gamma, epsilon=cfg.epsilon)
        elif people is not None:
            self.annotator = people(store, cfg.annotator)
        else:
            raise JetxError(f"annotator {cfg.annotator!r} is a person: the loop needs a way to ask people "
                            "(`jetx train` connects `jetx label` sessions)")
        self.reference = self._reference(reference_progress)
        self.trajs: list[Trajectory] = store.trajectories()
        prefs = store.preferences()
        prefs = prefs.select(prefs.episode >= 1)  # the loop's own pairs (labelling sessions add others)
        self.a, self.b, self.p = list(prefs.a), list(prefs.b), list(prefs.p)
        self.model = self._current_model()
        self.timings = {"fly_s": 0.0, "label_s": 0.0, "fit_s": 0.0, "metrics_s": 0.0, "commit_s": 0.0}

    # -- set-up ------------------------------------------------------------------------------------

    def _reference(self, progress: Callable[[str, int, int], None] | None) -> Any:
        from jetx.trainer.loop.orr_reference import ReferenceData, load_reference

        stored = self.store.artifact("reference")
        if stored is not None:
            return ReferenceData.from_bytes(stored[0], source=f"{self.store.path} reference data")
        settings = reference_settings(self.cfg)
        ref, origin = load_reference(settings, progress)
        self.store.put_artifact("reference", ref.to_bytes(), {"origin": origin, "key": settings.key()})
        return ref

    def _current_model(self) -> Any:
        """The model the next episode flies with: the latest update's (or the initial one)."""
        if self.store.n_updates == 0:
            return self.learner.initial_model(self.cfg)
        return self.learner.resume_model(self.store, self.cfg)

    # -- one episode -------------------------------------------------------------------------------

    def episode(self, e: int) -> dict[str, Any]:
        """Run episode `e` (1-based) and commit it; returns its metrics."""
        from jetx.trainer.pets.policies import make_policy
        from jetx.trainer.loop.orr_reference import dynamics_for, planner_config
        from jetx.trainer.flight.tasks import fly_episode

        cfg = self.cfg
        rs = episode_streams(cfg.seed, e)
        traj_id = e - 1

        # 1. fly with the latest model
        t0 = time.perf_counter()
        policy = make_policy(self.learner.policy, cfg.task, rs.fly, reward_model=self.model,
                             config=planner_config(cfg.planner), dynamics=dynamics_for(cfg.task, cfg.dynamics))
        tr = fly_episode(cfg.task, policy, rs.ic_seed)
        tr.info["policy"] = f"pets-{cfg.model}"
        tree_now = self.learner.as_tree(self.model)
        leaf_ids = tree_now.apply(tr.features) if tree_now is not None else None
        t_fly = time.perf_counter() - t0

        # 2. compare with k earlier trajectories chosen by the query strategy (each partner once)
        t0 = time.perf_counter()
        trajs = self.trajs + [tr]
        X = np.concatenate([t.features for t in trajs])
        owner = np.concatenate([np.full(t.length, i, dtype=np.int64) for i, t in enumerate(trajs)])
        k = n_new_prefs(cfg, e, len(self.a))
        partners = self._partners(traj_id, k, X, owner, rs.pairs)
        labels = ask(self.annotator, e, traj_id, tr, [(int(j), self.trajs[int(j)]) for j in partners], rs.labels)
        new_p = [lab.p for lab in labels]
        t_label = time.perf_counter() - t0

        # 3. refit on the whole graph
        t0 = time.perf_counter()
        a = np.array(self.a + [traj_id] * k, dtype=np.int64)
        b = np.array(self.b + [int(j) for j in partners], dtype=np.int64)
        p = np.array(self.p + new_p, dtype=np.float64)
        model, fit_info = self.learner.refit(cfg, self.model, X, owner, a, b, p, rs.fit)
        t_fit = time.perf_counter() - t0

        # 4. metrics of the new model (paper Figure 4)
        t0 = time.perf_counter()
        row = self._metrics(e, tr, model, X, owner, a, b, p)
        t_metrics = time.perf_counter() - t0
        row.update(fly_s=t_fly, label_s=t_label, fit_s=t_fit, metrics_s=t_metrics)

        # 5. one transaction: nothing of this episode exists on disk until all of it does
        t0 = time.perf_counter()
        with self.store.transaction():
            self.store.add_trajectory(tr, episode=e, leaf_ids=leaf_ids, traj_id=traj_id)
            for j, lab in zip(partners, labels):
                self.store.add_preference(traj_id, int(j), lab.p, lab.annotator, episode=e,
                                          time_spent_s=lab.time_spent_s, confidence=lab.confidence)
            self.store.add_update(e, cfg.model, tree=self.learner.as_tree(model), model_blob=self.learner.blob(model),
                                  loss_01=row.get("loss_01"), loss_nll=row.get("loss_nll"), fit_s=t_fit,
                                  info=to_jsonable(fit_info))
            self.learner.save_state(self.store, model, e)
            self.store.put_metrics(e, row)
            self.store.set_meta("episodes_done", e)
        t_commit = time.perf_counter() - t0

        self.trajs.append(tr)
        self.a += [traj_id] * k
        self.b += [int(j) for j in partners]
        self.p += new_p
        self.model = model
        for key, val in (("fly_s", t_fly), ("label_s", t_label), ("fit_s", t_fit), ("metrics_s", t_metrics),
                         ("commit_s", t_commit)):
            self.timings[key] += val
        return row

    def _partners(self, traj_id: int, k: int, X: np.ndarray, owner: np.ndarray,
                  rng: np.random.Generator) -> np.ndarray:
        """The k earlier trajectories (ids < traj_id) the new one is compared with, in asking order.

        `random` draws ``rng.choice(traj_id, k, replace=False)``, the paper's protocol; active strategies
        see the loop's preferences so far and its current tree (a tree of their own for NN runs).
        """
        if k == 0:
            return np.zeros(0, dtype=np.int64)
        from jetx.trainer.flight.features import FEATURE_NAMES
        from jetx.trainer.loop.query import QueryData, partner_candidates, select_pairs

        cfg = self.cfg
        tree = self.learner.as_tree(self.model) if self.store.n_updates else None
        data = QueryData(X, owner, np.array(self.a, dtype=np.int64), np.array(self.b, dtype=np.int64),
                         np.array(self.p, dtype=np.float64), FEATURE_NAMES, cfg.tree_recipe, tree=tree)
        chosen = select_pairs(cfg.query, data, k, rng, candidates=partner_candidates(traj_id, traj_id))
        return np.array([q.b for q in chosen], dtype=np.int64)

    def _metrics(self, e: int, tr: Trajectory, model: Any, X: np.ndarray, owner: np.ndarray,
                 a: np.ndarray, b: np.ndarray, p: np.ndarray) -> dict[str, Any]:
        ref = self.reference
        tree = self.learner.as_tree(model)
        rets = model_returns(model, X, owner)
        pred_eval = np.asarray(model.predict(ref.eval_X), dtype=np.float64)
        fid = M.eval_fidelity(pred_eval, ref.eval_oracle_rewards, ref.eval_traj)
        return {
            "n_trajectories": e,
            "n_prefs": int(a.shape[0]),
            "oracle_return": tr.oracle_return,
            "orr": M.oracle_regret_ratio(tr.oracle_return, ref.median_oracle, ref.median_random),
            "length": tr.length,
            "end_reason": tr.end_reason,
            "n_leaves": int(tree.n_leaves) if tree is not None else None,
            "loss_01": M.loss_01(rets, a, b, p),
            "loss_nll": M.loss_nll(rets, a, b, p) if self.learner.fits_likelihood else None,
            **fid,
        }


def _run(store: RunStore, cfg: TrainConfig, run_dir: Path, progress: ProgressFn | None,
         reference_progress: Callable[[str, int, int], None] | None, people: PeopleFactory | None) -> TrainResult:
    t_start, wall_start = time.perf_counter(), time.time()
    done = _check_consistent(store, cfg)
    store.set_status("running")
    last = store.last_metrics()
    loop: _Loop | None = None
    t_setup = 0.0
    e = done

    # One entry per training process in meta.sessions, written when it starts and updated after every
    # episode, so a process that is killed is still listed (a later process marks it 'killed').
    sessions = [dict(x, status="killed") if isinstance(x, dict) and x.get("status") == "running" else x
                for x in store.get_meta("sessions", [])]
    if not isinstance(sessions, list):
        sessions = []
    me = len(sessions)
    sessions.append({"pid": os.getpid(), "start": wall_start, "from_episode": done, "to_episode": done,
                     "status": "running"})
    store.set_meta("sessions", sessions)

    def log_session(status: str) -> dict[str, float]:
        # the wall-time split of this process, so a run's total survives kills and resumes
        timings = dict(loop.timings if loop else {}, setup_s=t_setup, run_s=time.perf_counter() - t_start)
        sessions[me] = {"pid": os.getpid(), "start": wall_start, "from_episode": done, "to_episode": e,
                        "status": status, **timings}
        with store.transaction():
            store.set_meta("sessions", sessions)
            if status != "running":
                store._put_meta("status", status)
        return timings

    try:
        check_dynamics(store, cfg)
        loop = _Loop(store, cfg, progress, reference_progress, people)
        t_setup = time.perf_counter() - t_start
        for e in range(done + 1, cfg.episodes + 1):
            last = loop.episode(e)
            last["episode"] = e
            log_session("running")
            if progress is not None:
                progress(last, cfg)
    except BaseException:
        # Ctrl-C or an error: what is committed stays, and the run says it can be resumed. (A SIGKILL
        # cannot get here; `jetx runs` then reports 'interrupted' from the unheld lock.)
        try:
            e = len(store.online_episodes())
            log_session("stopped")
        except Exception:
            pass
        raise
    timings = log_session("finished")
    return TrainResult(run_dir, cfg, cfg.episodes, done, "finished", last, timings)


def check_dynamics(store: RunStore, cfg: TrainConfig) -> None:
    """Record the dynamics weights' hash at a run's start; refuse to continue on different weights.

    A run is only the run it claims to be if every episode planned with the same dynamics model, so a
    resumed run whose weights file changed (a re-run `jetx pretrain`, a new jetx release) is refused.
    """
    from jetx.trainer.loop.orr_reference import dynamics_sha256

    now = dynamics_sha256(cfg.task, cfg.dynamics)
    have = store.get_meta("dynamics_sha256")
    if have is None:
        store.set_meta("dynamics_sha256", now)
    elif now != have:
        raise JetxError(f"{store.path.parent}: its dynamics weights changed since the run started (sha256 "
                        f"{str(have)[:12]} then, {str(now)[:12]} now); restore them or start a new run")


def _check_consistent(store: RunStore, cfg: TrainConfig) -> int:
    """Episodes committed so far; JetxError if the tables disagree (a damaged or foreign store)."""
    episodes = store.online_episodes()
    done = len(episodes)
    where = store.path
    if episodes != list(range(1, done + 1)) or store.trajectory_ids() != list(range(done)):
        raise JetxError(f"{where}: trajectories are not episodes 1..{done} in order; not a jetx training run")
    if store.n_updates != done or store.n_metrics() != done:
        raise JetxError(f"{where}: {done} episodes but {store.n_updates} updates and {store.n_metrics()} "
                        "metrics rows; the run store is damaged")
    if done > cfg.episodes:
        raise JetxError(f"{where}: holds {done} episodes, more than the configured {cfg.episodes}")
    n_loop = int(np.sum(store.preferences().episode >= 1))  # labelling sessions may add episode-less ones
    if n_loop != _prefs_after(cfg, done):
        raise JetxError(f"{where}: {n_loop} preferences after {done} episodes, expected "
                        f"{_prefs_after(cfg, done)}; the run store is damaged")
    return done


def _prefs_after(cfg: TrainConfig, episodes: int) -> int:
    """Preferences the schedule has asked for after `episodes` episodes."""
    done = 0
    for e in range(1, episodes + 1):
        done += n_new_prefs(cfg, e, done)
    return done


def train(cfg: TrainConfig, run_dir: str | Path, progress: ProgressFn | None = None,
          reference_progress: Callable[[str, int, int], None] | None = None,
          people: PeopleFactory | None = None) -> TrainResult:
    """Start a new run in `run_dir` (JetxError if one exists there) and train it to the end.

    `people` builds the annotator when ``cfg.annotator`` names people ('human' or a person); the oracle
    needs none.
    """
    from jetx.versions import versions

    run_dir = Path(run_dir)
    if store_path(run_dir).exists():
        raise JetxError(f"{run_dir}: a run already exists there (continue it with --resume {run_dir})")
    for parent in [run_dir, *run_dir.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise JetxError(f"--run {run_dir}: {parent} is a file, not a folder")
            break
    new_dir = not run_dir.exists()
    lock = run_lock(run_dir)
    lock.acquire()
    created = False
    try:
        store = RunStore.create(run_dir, {CONFIG_KEY: cfg.to_dict(), "task": cfg.task, "model": cfg.model,
                                          "seed": cfg.seed, "kind": "online", "versions": versions()})
        created = True
        with store:
            return _run(store, cfg, run_dir, progress, reference_progress, people)
    except JetxError:
        # A refused start (wrong dynamics, say) leaves nothing behind: no run to resume or to block --run.
        if created:
            _remove_unstarted_run(run_dir)
        raise
    finally:
        lock.release()
        if created and new_dir and not store_path(run_dir).exists():
            lock.path.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                run_dir.rmdir()


def _remove_unstarted_run(run_dir: Path) -> None:
    """Delete the store of a run that never committed an episode (its files only, nothing else)."""
    path = store_path(run_dir)
    with RunStore.open(path, readonly=True) as store:
        if store.n_trajectories() or store.n_preferences():
            return
    for suffix in ("", "-wal", "-shm"):
        Path(f"{path}{suffix}").unlink(missing_ok=True)


def resume(run_dir: str | Path, overrides: dict[str, Any] | None = None, progress: ProgressFn | None = None,
           reference_progress: Callable[[str, int, int], None] | None = None,
           people: PeopleFactory | None = None) -> TrainResult:
    """Continue a killed or stopped run from its last committed episode.

    Args:
        run_dir: the run folder (or its run.sqlite).
        overrides: settings given on the command line (None = not given); any that differ from the
            run's stored settings is an error, since the result would no longer be the run's.
    """
    path = store_path(run_dir)
    run_dir = path.parent
    lock = run_lock(run_dir)
    store = RunStore.open(path, readonly=False)  # checks that it is a jetx run of a known schema
    with store:
        cfg = load_config(store)
        check_overrides(cfg, overrides or {})
        lock.acquire()
        try:
            if store.status == "finished" and _check_consistent(store, cfg) == cfg.episodes:
                return TrainResult(run_dir, cfg, cfg.episodes, cfg.episodes, "finished", store.last_metrics())
            return _run(store, cfg, run_dir, progress, reference_progress, people)
        finally:
            lock.release()
