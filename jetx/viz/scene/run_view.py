"""A run loaded for the 3D views: every trajectory with its leaves, predicted and oracle rewards.

The views never write to a run: `load_run_view` opens the store read-only, copies what it needs into memory
and closes it again, so a viewer left open neither locks the SQLite file nor sees it change under it.

Leaves and predicted rewards come from one reward-tree update (the last by default) applied to the stored
features, so the colours of all trajectories refer to the same tree. (The per-step leaf ids stored with a
trajectory are those of the model that flew it, which differs from episode to episode; they are used only
when the run has no tree, for example an NN run.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.explain.render import id_ranges
from jetx.trainer.reward.tree import RewardTree
from jetx.trainer.loop.store import RunStore
from jetx.viz.scene.geometry import JetTrack

RETURN_KINDS = ("oracle", "predicted")  # whose rewards a return sums: the oracle's or the reward tree's


def check_return_kind(kind: str) -> str:
    """`kind` if it is one of `RETURN_KINDS`; JetxError otherwise."""
    if kind not in RETURN_KINDS:
        raise JetxError(f"unknown return kind {kind!r}: use 'oracle' or 'predicted'")
    return kind


@dataclass(eq=False)  # identity: the arrays make field-wise equality meaningless
class TrajView:
    """One trajectory as the views show it.

    Attributes:
        id: trajectory id in the run.
        episode: online episode that flew it (None for imported trajectories).
        task: 'follow', 'chase' or 'land'.
        states: [T + 1, 37] states.
        features: [T, F] features of the transitions.
        oracle_rewards: [T] oracle reward per transition.
        leaves: [T] leaf number per transition (0 where unknown).
        predicted: [T] predicted reward per transition (NaN where unknown).
        end_reason: why the episode ended.
    """

    id: int
    episode: int | None
    task: str
    states: np.ndarray
    features: np.ndarray
    oracle_rewards: np.ndarray
    leaves: np.ndarray
    predicted: np.ndarray
    end_reason: str

    @property
    def length(self) -> int:
        """Number of transitions T; the trajectory lasts T seconds."""
        return int(self.features.shape[0])

    @property
    def oracle_return(self) -> float:
        """Sum of oracle rewards."""
        return self.return_of("oracle")

    def return_of(self, kind: str) -> float:
        """Sum of the rewards of `kind` (`RETURN_KINDS`): the oracle's, or the tree's (NaN without a tree)."""
        return float(np.sum(self.oracle_rewards if check_return_kind(kind) == "oracle" else self.predicted))

    @property
    def order(self) -> int:
        """Episode number, or the id for trajectories without one (the episode filter's axis)."""
        return self.id if self.episode is None else int(self.episode)

    @cached_property
    def ej(self) -> JetTrack:
        """EJ's interpolated track."""
        return JetTrack(self.states, "ej")

    @cached_property
    def rj(self) -> JetTrack:
        """RJ's interpolated track."""
        return JetTrack(self.states, "rj")

    def step_at(self, t: float) -> int:
        """Index of the transition active at time t seconds (the last one at t = T)."""
        return int(np.clip(np.floor(t), 0, max(self.length - 1, 0)))

    def visits(self, leaf: int) -> bool:
        """Whether any timestep falls in leaf number `leaf`."""
        return bool(np.any(self.leaves == int(leaf)))


@dataclass
class RunView:
    """A whole run in memory: trajectories in id order plus the reward tree that labels them.

    Attributes:
        run_dir: the run folder.
        task: the run's task.
        config: the run's stored configuration.
        trajectories: every trajectory, in id order.
        tree: the reward tree of `update`, or None for runs without a tree.
        update: the update number the tree comes from (None without a tree).
        leaf_source: where leaves come from: 'update N', 'stored leaf ids' or 'none'.
    """

    run_dir: Path
    task: str
    config: dict[str, Any]
    trajectories: list[TrajView]
    tree: RewardTree | None
    update: int | None
    leaf_source: str
    _by_id: dict[int, TrajView] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._by_id = {t.id: t for t in self.trajectories}

    @property
    def ids(self) -> list[int]:
        """Trajectory ids in id order."""
        return [t.id for t in self.trajectories]

    @property
    def n_leaves(self) -> int:
        """Number of leaves of the tree (0 without a tree)."""
        if self.tree is not None:
            return self.tree.n_leaves
        known = [int(t.leaves.max()) for t in self.trajectories if t.length]
        return max(known, default=0)

    def traj(self, traj_id: int) -> TrajView:
        """The trajectory with id `traj_id`; JetxError listing the valid ids if there is none."""
        try:
            return self._by_id[int(traj_id)]
        except KeyError:
            raise JetxError(
                f"trajectory {traj_id} does not exist in {self.run_dir} (valid: {id_ranges(self.ids)})"
            ) from None

    def check_leaf(self, leaf: int) -> int:
        """`leaf` if the run's tree has it; JetxError naming the valid range otherwise."""
        n = self.n_leaves
        if n == 0:
            raise JetxError(f"{self.run_dir}: the run has no reward tree, so there are no leaves to filter on")
        if not 1 <= int(leaf) <= n:
            raise JetxError(f"leaf {leaf} does not exist: valid leaves are 1..{n} ({self.leaf_source})")
        return int(leaf)

    def returns(self, kind: str = "oracle") -> np.ndarray:
        """Per-trajectory returns in id order; kind 'oracle' or 'predicted'."""
        check_return_kind(kind)
        return np.array([t.return_of(kind) for t in self.trajectories])

    def select(self, leaf: int | None = None, return_range: tuple[float, float] | None = None,
               episode_range: tuple[int, int] | None = None, return_kind: str = "oracle") -> list[TrajView]:
        """The trajectories passing every given filter, in id order.

        Args:
            leaf: keep only trajectories with at least one timestep in this leaf.
            return_range: keep returns (of `return_kind`) within [lo, hi].
            episode_range: keep episodes (ids where there is no episode) within [lo, hi].
            return_kind: 'oracle' or 'predicted'.
        """
        if leaf is not None:
            self.check_leaf(leaf)
        rets = self.returns(return_kind)
        out = []
        for t, r in zip(self.trajectories, rets):
            if leaf is not None and not t.visits(leaf):
                continue
            if return_range is not None and not (return_range[0] <= r <= return_range[1]):
                continue
            if episode_range is not None and not (episode_range[0] <= t.order <= episode_range[1]):
                continue
            out.append(t)
        return out


def load_run_view(run: str | Path, update: int | None = None, traj_ids: Sequence[int] | None = None) -> RunView:
    """Load a run read-only into memory.

    Args:
        run: the run folder (or its run.sqlite).
        update: the reward-tree update whose leaves and rewards to show (default: the last).
        traj_ids: load only these trajectories (JetxError naming the valid ids if one is missing);
            default all.

    Raises:
        JetxError: missing run, update or trajectory, or a tree whose features do not match the run's.
    """
    with RunStore.open(run, readonly=True) as store:
        up, tree = store.tree_for(update)
        number = up.number if tree is not None else None
        all_ids = store.trajectory_ids()
        ids = all_ids if traj_ids is None else [int(i) for i in traj_ids]
        trajs = []
        for i in ids:
            raw = store.trajectory(i)  # JetxError naming the valid range for a missing id
            trajs.append(raw)
        config = store.config
    views: list[TrajView] = []
    any_stored = False
    for raw in trajs:
        T = raw.length
        feats = np.asarray(raw.features, dtype=np.float64).reshape(T, -1)
        stored = raw.info.get("leaf_ids")
        if tree is not None:
            leaves = np.asarray(tree.apply(feats), dtype=np.int64) if T else np.zeros(0, np.int64)
            predicted = np.asarray(tree.predict(feats), dtype=np.float64) if T else np.zeros(0)
        elif stored is not None and len(stored) == T:
            leaves, predicted = np.asarray(stored, dtype=np.int64), np.full(T, np.nan)
            any_stored = True
        else:
            leaves, predicted = np.zeros(T, dtype=np.int64), np.full(T, np.nan)
        oracle = raw.oracle_rewards
        oracle = np.full(T, np.nan) if oracle is None else np.asarray(oracle, dtype=np.float64)
        views.append(TrajView(
            id=int(raw.info["id"]), episode=raw.info.get("episode"), task=raw.task,
            states=np.asarray(raw.states, dtype=np.float64), features=feats, oracle_rewards=oracle,
            leaves=leaves, predicted=predicted, end_reason=raw.end_reason,
        ))
    task = str(config.get("task") or (views[0].task if views else "unknown"))
    source = f"update {number}" if tree is not None else ("stored leaf ids" if any_stored else "none")
    return RunView(Path(run), task, config, views, tree, number, source)
