"""What the diagrams and reports read: a reward tree from a tree JSON, or a whole run from its store.

`load_tree` accepts either source (for `jetx tree`); `load_report_data` reads everything a report needs from
one run folder (read only) into plain arrays, so the plot functions never touch SQLite and can be fed
hand-made data from a notebook as well.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.reward.tree import RewardTree
from jetx.trainer.loop.store import STORE_FILENAME, RunStore, Update, store_path

# Metrics of the paper's Figure 4 (a-e): canonical key, the names a run store's per-episode metrics may
# use for it (the online loop writes orr, n_leaves, loss_01, eval_pearson and eval_kendall), panel title.
METRICS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("orr", ("orr", "online_orr", "oracle_regret_ratio"), "oracle regret ratio (online)"),
    ("n_leaves", ("n_leaves", "leaves"), "leaves"),
    ("loss_01", ("loss_01", "loss01", "zero_one_loss"), "0-1 loss"),
    ("reward_corr", ("reward_corr", "eval_pearson", "reward_correlation"), "reward correlation"),
    ("rank_corr", ("rank_corr", "eval_kendall", "rank_correlation"), "rank correlation (Kendall tau)"),
)


def is_tree_json(path: str | Path) -> bool:
    """Whether `path` names a tree JSON file (by its extension) rather than a run."""
    return Path(path).suffix.lower() == ".json"


def load_tree(source: str | Path, update: int | None = None) -> tuple[RewardTree, str]:
    """The reward tree in a tree JSON (`jetx fit` output) or in a run (update `update`, default last).

    Returns the tree and a short description of where it came from, for titles.
    Raises JetxError when the source is missing, is neither, has no updates yet, or the update is out
    of range.
    """
    path = Path(source)
    if is_tree_json(path):
        if update is not None:
            raise JetxError(f"{path}: --update applies to runs only; a tree JSON holds a single tree")
        if not path.is_file():
            raise JetxError(f"{path}: no such tree JSON file")
        return RewardTree.load(str(path)), path.name
    _check_run_path(path)
    with RunStore.open(path, readonly=True) as store:
        up = store.update(update)
        tree = store.reward_tree(up.number)
        n = store.n_updates
    return tree, f"{_run_name(path)}, update {up.number} of {n}"


def _check_run_path(path: Path) -> None:
    if not path.exists():
        raise JetxError(f"{path}: no such run folder or tree JSON")
    if path.is_dir() and not (path / STORE_FILENAME).exists():
        raise JetxError(f"{path}: not a run folder (no {STORE_FILENAME}) and not a tree JSON")
    if path.is_file() and path.suffix != ".sqlite":
        raise JetxError(f"{path}: expected a run folder or a tree JSON (.json), got a {path.suffix or 'plain'} file")


def _run_name(path: Path) -> str:
    path = Path(path)
    return path.parent.name if path.suffix == ".sqlite" else path.name


@dataclass
class RunData:
    """One run as the plots read it (see `load_report_data`).

    Attributes:
        path: the run folder.
        name: its folder name (legend label).
        config, versions, status: as recorded in the store.
        metrics: per-episode metrics, in episode order, each with an 'episode' key.
        update: the update whose tree the tree plots show (None for runs without trees).
        n_updates: updates stored.
        tree: that update's reward tree (None for NN runs).
        X, traj, oracle: every stored timestep's features [n, F], trajectory id [n] and oracle reward [n].
        traj_ids: trajectory ids in episode order; episodes: the online episode of each (-1 if imported).
        lengths: timesteps of each trajectory, aligned with traj_ids.
        n_preferences: preferences stored.
    """

    path: Path
    name: str
    config: dict[str, Any]
    versions: dict[str, str]
    status: str
    metrics: list[dict[str, Any]]
    update: Update | None
    n_updates: int
    tree: RewardTree | None
    X: np.ndarray
    traj: np.ndarray
    oracle: np.ndarray
    traj_ids: np.ndarray
    episodes: np.ndarray
    lengths: np.ndarray
    n_preferences: int
    feature_names: list[str] = field(default_factory=list)

    @property
    def task(self) -> str | None:
        """The run's task from its config, when recorded."""
        task = self.config.get("task")
        return str(task) if task is not None else None

    @property
    def group(self) -> str:
        """Label that runs of the same kind share (for median/IQR overlays): task and model."""
        parts = [str(self.config[k]) for k in ("task", "model") if self.config.get(k) is not None]
        return " ".join(parts) if parts else "runs"

    def predicted(self) -> np.ndarray:
        """The tree's reward of every timestep [n]; JetxError when the run has no tree."""
        return self.require_tree().predict(self.X)

    def leaves(self) -> np.ndarray:
        """The leaf number of every timestep [n]; JetxError when the run has no tree."""
        return self.require_tree().apply(self.X)

    def require_tree(self) -> RewardTree:
        """The tree, or a JetxError saying the run's model is not a tree."""
        if self.tree is None:
            kind = self.update.model_kind if self.update is not None else "no"
            raise JetxError(f"{self.path}: the run has a '{kind}' reward model, not a reward tree")
        return self.tree

    def oracle_returns(self) -> np.ndarray:
        """Oracle return of each trajectory, aligned with traj_ids."""
        return _sum_by(self.traj, self.oracle, self.traj_ids)

    def predicted_returns(self) -> np.ndarray:
        """The tree's predicted return of each trajectory, aligned with traj_ids."""
        return _sum_by(self.traj, self.predicted(), self.traj_ids)

    def rows_of(self, traj_id: int) -> np.ndarray:
        """Row indices of one trajectory's timesteps; JetxError naming the valid ids if it is absent."""
        rows = np.flatnonzero(self.traj == int(traj_id))
        if rows.size == 0:
            valid = f"{self.traj_ids.min()}..{self.traj_ids.max()}" if self.traj_ids.size else "none"
            raise JetxError(f"trajectory {traj_id} does not exist in {self.path} (valid: {valid})")
        return rows

    def metric_series(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(episodes, values) of one Figure 4 metric (by its canonical key), skipping missing values."""
        aliases = next((a for k, a, _ in METRICS if k == key), (key,))
        eps, vals = [], []
        for row in self.metrics:
            for alias in aliases:
                v = row.get(alias)
                if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v):
                    eps.append(int(row["episode"]))
                    vals.append(float(v))
                    break
        return np.asarray(eps, dtype=np.int64), np.asarray(vals, dtype=np.float64)


def _sum_by(owner: np.ndarray, values: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Sum of `values` per id in `ids` (rows grouped by `owner`)."""
    if ids.size == 0:
        return np.zeros(0)
    pos = np.searchsorted(np.sort(ids), owner)
    order = np.argsort(ids)
    sums_sorted = np.bincount(pos, weights=values, minlength=ids.size)
    out = np.empty(ids.size)
    out[order] = sums_sorted
    return out


def load_report_data(run: str | Path, update: int | None = None, require_updates: bool = True) -> RunData:
    """Read one run folder (read only) for plotting.

    Args:
        run: the run folder (or its run.sqlite).
        update: the update whose tree to show (default the last).
        require_updates: raise JetxError when the run has no reward-model update yet (reports need one).
    """
    path = Path(run)
    if is_tree_json(path):
        raise JetxError(f"{path}: a report needs a run folder (trajectories and metrics), not a tree JSON")
    _check_run_path(path)
    with RunStore.open(path, readonly=True) as store:
        n_updates = store.n_updates
        if require_updates:
            store.update()  # JetxError when the run has no updates yet
        up, tree = store.tree_for(update)
        trajs = store.trajectories()
        n_feat = trajs[0].features.shape[1] if trajs else (len(tree.feature_names) if tree else 0)
        ids = np.array([t.info["id"] for t in trajs], dtype=np.int64)
        lengths = np.array([t.features.shape[0] for t in trajs], dtype=np.int64)
        data = RunData(
            path=store_path(path).parent,
            name=_run_name(path),
            config=store.config,
            versions=store.versions,
            status=store.status,
            metrics=store.metrics(),
            update=up,
            n_updates=n_updates,
            tree=tree,
            X=np.concatenate([t.features for t in trajs]).astype(np.float64) if trajs else np.zeros((0, n_feat)),
            traj=np.repeat(ids, lengths),
            oracle=np.concatenate([t.oracle_rewards for t in trajs]).astype(np.float64) if trajs else np.zeros(0),
            traj_ids=ids,
            episodes=np.array([-1 if t.info.get("episode") is None else t.info["episode"] for t in trajs],
                              dtype=np.int64),
            lengths=lengths,
            n_preferences=len(store.preferences()),
        )
    if tree is not None:
        data.feature_names = list(tree.feature_names)
        if data.X.shape[0] and data.X.shape[1] != len(tree.feature_names):
            raise JetxError(
                f"{path}: trajectories have {data.X.shape[1]} features but the tree expects "
                f"{len(tree.feature_names)}"
            )
    else:
        data.feature_names = _default_feature_names(data.X.shape[1])
    if data.X.shape[0] == 0:
        data.X = np.zeros((0, len(data.feature_names)))
    return data


def _default_feature_names(n: int) -> list[str]:
    try:
        from jetx.trainer.flight.features import FEATURE_NAMES
    except ImportError:  # features module not available: fall back to positional names
        FEATURE_NAMES = []
    names = list(FEATURE_NAMES)
    return names if len(names) == n else [f"f{i}" for i in range(n)]


def parse_features(text: str | Sequence[str] | None, valid: Sequence[str]) -> list[str] | None:
    """Split '--features dist,alt' and check every name; JetxError naming the unknown ones.

    Returns None for no selection. Names are kept in the given order, without repeats. A sequence is taken
    as the names themselves (not split again: a feature name may hold a comma).
    """
    if text is None:
        return None
    items = text.split(",") if isinstance(text, str) else [str(t) for t in text]
    names: list[str] = []
    for item in (s.strip() for s in items):
        if item and item not in names:
            names.append(item)
    if not names:
        raise JetxError("--features: no feature names given (e.g. --features dist,alt)")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise JetxError(
            f"--features: unknown feature{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
            f"valid: {', '.join(valid)}"
        )
    return names
