"""What every explanation reads: one reward tree with the data and preferences it was fitted on.

`ExplainSource` bundles a `RewardTree` with the trajectory-data contract of docs/architecture.md
(`X`, `traj`, preferences `a`, `b`, `p`), the return estimate g of each trajectory, optional per-step
oracle rewards and the task. It is loaded either from a run store (`load_run_source`, one reward-model update
of a `jetx train` run) or from `jetx fit` inputs plus the tree JSON it wrote (`load_files`); `load_source`
picks by looking at the target. Explanations only read it.

Which data belong to a tree: the tree's leaf provenance names the trajectories it was fitted on
(`train_ids`); leaf traces, comparisons and the summary count training timesteps only, while trajectory
stories and counterfactuals work on any trajectory in `X` (a tree scores flights it never saw). For a run
update, the preferences are those given up to that update's episode.

Where g comes from, in order: `fit_info["return_estimation"]` (written by `jetx.trainer.reward.fit`), the
leaf provenance (the same g, for every trajectory visiting some leaf), or a fresh return estimation with
`jetx.trainer.reward.fit.estimate_returns` on the preferences (same seed and sign as the fit when
`fit_info` records them). `g_origin` and `notes` say which was used.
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
from jetx.trainer.loop.store import Preferences, RunStore

G_ORIGINS = ("fit_info", "provenance", "recomputed", "given", "none")  # "given": passed to source_from_arrays


def empty_preferences() -> Preferences:
    """A preference table with no rows."""
    z = np.zeros(0, dtype=np.int64)
    return Preferences(z, z, z, np.zeros(0), [], z, np.zeros(0))


def make_preferences(
    a: Sequence[int], b: Sequence[int], p: Sequence[float], annotator: Sequence[str] | str = "unknown",
    created: Sequence[float] | None = None,
) -> Preferences:
    """Preferences from plain arrays (ids 1.. in the given order, as a run store numbers them; episode
    unknown; time NaN if not given)."""
    a_ = np.asarray(a, dtype=np.int64)
    n = a_.shape[0]
    names = [annotator] * n if isinstance(annotator, str) else [str(x) for x in annotator]
    return Preferences(
        id=np.arange(1, n + 1, dtype=np.int64), a=a_, b=np.asarray(b, dtype=np.int64),
        p=np.asarray(p, dtype=np.float64), annotator=names, episode=np.full(n, -1, dtype=np.int64),
        created=np.full(n, np.nan) if created is None else np.asarray(created, dtype=np.float64),
    )


@dataclass
class ExplainSource:
    """A reward tree and the data behind it.

    Attributes:
        tree: the reward tree explained.
        X: [n, F] features in `tree.feature_names` order, trajectories concatenated (None: tree only).
        traj: [n] trajectory id of each row (rows of one trajectory contiguous, in time order).
        t: [n] the timestep number of each row as shown to the user (0.. within a run's trajectory, the
            `t` column of a trajectories file).
        prefs: the preferences (a, b, p, annotator, created time) the tree was fitted on.
        g: trajectory id -> return estimate g.
        g_origin: one of G_ORIGINS.
        oracle: [n] oracle reward of each row, or None when unknown.
        task: 'follow', 'chase', 'land' when known.
        origin: where it was loaded from, for headers and error messages.
        update: the run's update number explained (None for a tree JSON).
        n_updates: how many updates the run has.
        notes: caveats to show with any explanation (where g came from, missing data...).
    """

    tree: RewardTree
    X: np.ndarray | None
    traj: np.ndarray
    t: np.ndarray
    prefs: Preferences
    g: dict[int, float]
    g_origin: str
    oracle: np.ndarray | None = None
    task: str | None = None
    origin: str = "reward tree"
    update: int | None = None
    n_updates: int | None = None
    notes: list[str] = field(default_factory=list)
    train_hint: np.ndarray | None = None  # training ids when neither provenance nor preferences say

    # -- data access -----------------------------------------------------------------------------------

    @property
    def has_data(self) -> bool:
        """Whether per-step features are available (needed for stories and counterfactuals)."""
        return self.X is not None and self.X.shape[0] > 0

    def require_data(self, what: str) -> None:
        """JetxError when `what` needs per-step features that this source lacks."""
        if not self.has_data:
            raise JetxError(f"{what} needs the trajectories' features: pass --trajectories T.csv with {self.origin}")

    @cached_property
    def data_ids(self) -> np.ndarray:
        """Sorted ids of the trajectories with features in X."""
        return np.unique(self.traj) if self.has_data else np.zeros(0, dtype=np.int64)

    @cached_property
    def train_ids(self) -> np.ndarray:
        """Sorted ids of the trajectories the tree was fitted on (provenance, else preferences, else data)."""
        prov = [np.asarray(p.traj, dtype=np.int64) for p in self.tree.provenance.values()]
        if prov:
            return np.unique(np.concatenate(prov))
        in_prefs = np.unique(np.concatenate([self.prefs.a, self.prefs.b])) if len(self.prefs) else None
        if in_prefs is None and self.train_hint is not None:
            return np.unique(np.asarray(self.train_hint, dtype=np.int64))
        if in_prefs is not None and self.has_data:
            return np.intersect1d(in_prefs, self.data_ids)
        if in_prefs is not None:
            return in_prefs
        return self.data_ids

    @cached_property
    def _row_index(self) -> dict[int, np.ndarray]:
        if not self.has_data:
            return {}
        order = np.argsort(self.traj, kind="stable")
        ids, starts = np.unique(self.traj[order], return_index=True)
        bounds = list(starts) + [len(order)]
        return {int(i): order[bounds[k] : bounds[k + 1]] for k, i in enumerate(ids)}

    def rows(self, traj_id: int) -> np.ndarray:
        """Row indices of one trajectory in time order; JetxError listing the valid ids."""
        self.require_data(f"trajectory {traj_id}")
        rows = self._row_index.get(int(traj_id))
        if rows is None:
            raise JetxError(
                f"trajectory {traj_id} does not exist in {self.origin}: valid trajectories are "
                f"{id_ranges(self.data_ids)}"
            )
        return rows

    def row_at(self, traj_id: int, t: int) -> int:
        """Row index of timestep `t` of a trajectory; JetxError listing its valid timesteps."""
        rows = self.rows(traj_id)
        hit = np.flatnonzero(self.t[rows] == int(t))
        if len(hit) == 0:
            raise JetxError(
                f"timestep {t} does not exist in trajectory {traj_id}: valid timesteps are "
                f"{id_ranges(self.t[rows])}"
            )
        return int(rows[hit[0]])

    def length(self, traj_id: int) -> int:
        """T_i, the trajectory's number of timesteps (from the data, else from the leaf provenance)."""
        rows = self._row_index.get(int(traj_id))
        if rows is not None:
            return int(len(rows))
        return int(self._provenance_lengths.get(int(traj_id), 0))

    @cached_property
    def _provenance_lengths(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for p in self.tree.provenance.values():
            for i, n in zip(np.asarray(p.traj).tolist(), np.asarray(p.n_steps).tolist()):
                out[int(i)] = out.get(int(i), 0) + int(n)
        return out

    @cached_property
    def leaves(self) -> np.ndarray:
        """[n] leaf number of every row of X under the tree."""
        self.require_data("leaf lookup")
        return np.asarray(self.tree.apply(self.X), dtype=np.int64)

    @cached_property
    def rewards(self) -> np.ndarray:
        """[n] predicted reward of every row of X."""
        self.require_data("reward prediction")
        return np.asarray(self.tree.predict(self.X), dtype=np.float64)

    @cached_property
    def visits(self) -> dict[int, dict[int, int]]:
        """Training visits: leaf number -> {trajectory id: its timesteps in the leaf} (every leaf present).

        From the leaf provenance when the tree has it (exactly what the fit used), else by applying the
        tree to the training trajectories' rows.
        """
        out: dict[int, dict[int, int]] = {leaf: {} for leaf in self.tree.leaves()}
        if self.tree.provenance:
            for leaf, p in self.tree.provenance.items():
                out[int(leaf)] = {
                    int(i): int(n) for i, n in zip(np.asarray(p.traj).tolist(), np.asarray(p.n_steps).tolist())
                }
            return out
        if not self.has_data:
            return out
        mask = np.isin(self.traj, self.train_ids)
        pairs, counts = np.unique(np.stack([self.leaves[mask], self.traj[mask]]), axis=1, return_counts=True)
        for (leaf, tid), n in zip(pairs.T.tolist(), counts.tolist()):
            out[int(leaf)][int(tid)] = int(n)
        return out

    def check_leaf(self, leaf: int) -> int:
        """The leaf number if it exists; JetxError listing the valid range."""
        if not 1 <= int(leaf) <= self.tree.n_leaves:
            raise JetxError(f"leaf {leaf} does not exist in {self.origin}: valid leaves are 1..{self.tree.n_leaves}")
        return int(leaf)

    def header(self) -> str:
        """One line naming what is explained: 'runs/chase-0, update 3 of 5 (task chase)'."""
        text = self.origin
        if self.update is not None:
            text += f", update {self.update} of {self.n_updates}"
        if self.task:
            text += f" (task {self.task})"
        return text


# -- g -----------------------------------------------------------------------------------------------


def g_from_fit_info(fit_info: dict[str, Any]) -> dict[int, float] | None:
    """g per trajectory as written by `jetx.trainer.reward.fit` (`return_estimation.traj` and `.g`)."""
    est = fit_info.get("return_estimation")
    if isinstance(est, dict):
        ids, g = est.get("traj"), est.get("g")
        if isinstance(ids, list) and isinstance(g, list) and len(ids) == len(g) and ids:
            return {int(i): float(v) for i, v in zip(ids, g) if v is not None}
    return None


def g_from_provenance(tree: RewardTree) -> dict[int, float] | None:
    """g of every trajectory named in the leaf provenance (each visits at least one leaf)."""
    out: dict[int, float] = {}
    for p in tree.provenance.values():
        for i, v in zip(np.asarray(p.traj).tolist(), np.asarray(p.g).tolist()):
            out[int(i)] = float(v)
    return out or None


def recompute_g(
    tree: RewardTree, prefs: Preferences, lengths: dict[int, int]
) -> dict[int, float] | None:
    """Run the fitting module's return estimation on the preferences (None when impossible).

    Uses the seed and sign recorded in fit_info when present (the fit is deterministic given them), so a
    tree fitted by `jetx.trainer.reward.fit` gets back the g it was fitted with.
    """
    if len(prefs) == 0:
        return None
    from jetx.trainer.reward.fit import estimate_returns

    ids = np.unique(np.concatenate([prefs.a, prefs.b]))
    if any(int(i) not in lengths or lengths[int(i)] == 0 for i in ids):
        return None
    est = tree.fit_info.get("return_estimation") if isinstance(tree.fit_info, dict) else None
    sign = est.get("sign", "positive") if isinstance(est, dict) else "positive"
    seed = tree.fit_info.get("seed")
    rng = np.random.default_rng(0 if seed is None else int(seed))
    g, _ = estimate_returns(
        len(ids), np.searchsorted(ids, prefs.a), np.searchsorted(ids, prefs.b), prefs.p,
        np.array([lengths[int(i)] for i in ids], dtype=np.float64), rng, return_sign=sign,
    )
    return {int(i): float(v) for i, v in zip(ids.tolist(), g.tolist())}


def _resolve_g(tree: RewardTree, prefs: Preferences, lengths: dict[int, int]) -> tuple[dict[int, float], str, list[str]]:
    g = g_from_fit_info(tree.fit_info)
    if g is not None:
        return g, "fit_info", []
    g = g_from_provenance(tree)
    if g is not None:
        return g, "provenance", ["g is not in the tree's fit_info; taken from the leaf provenance"]
    g = recompute_g(tree, prefs, lengths)
    if g is not None:
        note = ("g is neither in the tree's fit_info nor in its provenance; recomputed by return estimation "
                "(jetx.trainer.reward.fit.estimate_returns) on the preferences")
        if tree.fit_info.get("seed") is None:
            note += " from seed 0 (the fit's seed is not recorded, so g may differ slightly from the fit's)"
        return g, "recomputed", [note]
    return {}, "none", ["g is unknown (no fit_info, provenance or preferences): leaf rewards cannot be traced"]


# -- building a source -------------------------------------------------------------------------------


def _time_index(traj: np.ndarray) -> np.ndarray:
    """0, 1, ... within each contiguous run of one trajectory id."""
    n = len(traj)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.r_[True, traj[1:] != traj[:-1]]
    start_pos = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
    return np.arange(n) - start_pos


def source_from_arrays(
    tree: RewardTree,
    X: np.ndarray | None,
    traj: np.ndarray | None,
    prefs: Preferences | None = None,
    *,
    t: np.ndarray | None = None,
    oracle: np.ndarray | None = None,
    task: str | None = None,
    origin: str = "reward tree",
    update: int | None = None,
    n_updates: int | None = None,
    g: dict[int, float] | None = None,
    train_hint: np.ndarray | None = None,
) -> ExplainSource:
    """Assemble and check an ExplainSource from in-memory arrays (the loaders and tests use this).

    Rows are put in (trajectory, t) order when `t` is given. g is resolved as the module docstring says
    unless given explicitly.
    """
    prefs = prefs if prefs is not None else empty_preferences()
    if X is not None:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(tree.feature_names):
            raise JetxError(
                f"{origin}: features have shape {X.shape}, the tree expects {len(tree.feature_names)} columns"
            )
        traj = np.asarray(traj, dtype=np.int64)
        if traj.shape != (X.shape[0],):
            raise JetxError(f"{origin}: {traj.shape[0]} trajectory ids for {X.shape[0]} feature rows")
        if t is None:
            t = _time_index(traj)
        else:
            t = np.asarray(t, dtype=np.int64)
            order = np.lexsort((t, traj))
            X, traj, t = X[order], traj[order], t[order]
            oracle = None if oracle is None else np.asarray(oracle, dtype=np.float64)[order]
    else:
        traj = np.zeros(0, dtype=np.int64)
        t = np.zeros(0, dtype=np.int64)
    if oracle is not None:
        oracle = np.asarray(oracle, dtype=np.float64)
        if oracle.shape != traj.shape or not np.all(np.isfinite(oracle)):
            oracle = None  # unusable oracle rewards are treated as unknown rather than shown wrong
    src = ExplainSource(
        tree=tree, X=X, traj=traj, t=t, prefs=prefs, g={}, g_origin="none", oracle=oracle, task=task,
        origin=origin, update=update, n_updates=n_updates, train_hint=train_hint,
    )
    if g is not None:
        src.g, src.g_origin = dict(g), "given"
    else:
        lengths = {int(i): src.length(int(i)) for i in np.union1d(src.data_ids, src.train_ids)}
        src.g, src.g_origin, notes = _resolve_g(tree, prefs, lengths)
        if src.g_origin == "none" and len(prefs) == 0 and not tree.provenance:
            notes = ["there were no preferences yet: this tree was not learnt from anything"]
        src.notes.extend(notes)
    return src


def load_run_source(run: str | Path, update: int | None = None) -> ExplainSource:
    """One update of a `jetx train` run (default the last), with all its trajectories.

    Raises:
        JetxError: no such run, no updates yet, update out of range (listing 1..N), or an update whose
        model is not a reward tree (an NN run has no rules to explain).
    """
    with RunStore.open(run, readonly=True) as store:
        up, tree = store.tree_for(update, required=True)
        n = store.n_updates
        X, traj = store.features()
        oracle, _ = store.oracle_rewards()
        prefs = store.preferences()
        config = store.config
        if up.episode is not None and len(prefs):
            # the preferences the tree was fitted on: those given up to its episode (-1: episode unknown)
            prefs = prefs.select((prefs.episode <= up.episode) | (prefs.episode < 0))
        hint = None
        if not tree.provenance and len(prefs) == 0 and up.episode is not None:
            # a tree fitted before any preference: its data are the trajectories flown by then
            episodes = {i: store.trajectory(i).info.get("episode") for i in store.trajectory_ids()}
            hint = np.array([i for i, e in episodes.items() if e is None or e <= up.episode], dtype=np.int64)
    task = config.get("task") if isinstance(config, dict) else None
    if X.shape[0] == 0:
        X = None
    elif X.shape[1] != len(tree.feature_names):
        raise JetxError(
            f"{run}: stored features have {X.shape[1]} columns but update {up.number}'s tree has "
            f"{len(tree.feature_names)} features"
        )
    return source_from_arrays(
        tree, X, traj, prefs, oracle=oracle if X is not None else None, task=task, origin=str(run),
        update=up.number, n_updates=n, train_hint=hint,
    )


def load_files(
    tree_path: str | Path,
    trajectories: str | Path | None = None,
    preferences: str | Path | None = None,
    task: str | None = None,
) -> ExplainSource:
    """A tree JSON written by `jetx fit`, with the trajectories and preferences files it was fitted on.

    Files are read by `jetx.trainer.reward.tabular` (CSV or Parquet, its formats and one-line errors). The tree's
    feature names pick the feature columns, so other columns are ignored; a numeric `oracle_reward`
    column, or `task` when the columns are jetx's own 30 features, provides oracle rewards. Files not
    given are taken from the tree's `fit_info["inputs"]` (what `jetx fit` records) when they still exist,
    as given or next to the tree JSON. Without any files the tree's leaf provenance still supports the
    summary and leaf traces.
    """
    from jetx.trainer.reward import tabular

    tree = RewardTree.load(str(tree_path))
    notes: list[str] = []
    trajectories = trajectories or _recorded_input(tree, "trajectories", Path(tree_path), notes)
    preferences = preferences or _recorded_input(tree, "preferences", Path(tree_path), notes)
    X = traj = t = oracle = None
    if trajectories is not None:
        table = tabular.read_table(trajectories)
        names = list(tree.feature_names)
        with_oracle = ORACLE_COLUMN in table.column_names and ORACLE_COLUMN not in names
        data = tabular.tree_trajectories(table, str(trajectories), tree, str(tree_path),
                                         [ORACLE_COLUMN] if with_oracle else [])
        X, traj, t = data.X, data.traj, data.t
        if with_oracle:
            X, oracle = X[:, :-1], X[:, -1]
        if not np.issubdtype(np.asarray(t).dtype, np.integer):
            # fractional step numbers: show 0, 1, ... in file order within each trajectory instead
            t = None
            notes.append(f"{trajectories}: column 't' is not integer; timesteps are numbered 0.. per trajectory")
    prefs = None
    if preferences is not None:
        known = None if traj is None else np.unique(traj)
        table_p = tabular.load_preferences(preferences, known=known, known_source=str(trajectories or ""))
        inputs = tree.fit_info.get("inputs") if isinstance(tree.fit_info, dict) else None
        who = inputs.get("annotator") if isinstance(inputs, dict) else None
        keep = np.array([who is None or n == who for n in table_p.annotator], dtype=bool)
        if who is not None:  # `jetx fit --annotator`: the tree saw that expert's preferences only
            notes.append(f"preferences of annotator {who!r} only, as the tree was fitted")
        prefs = make_preferences(table_p.a[keep], table_p.b[keep], table_p.p[keep],
                                 [n or "-" for n, k in zip(table_p.annotator, keep) if k])
    if oracle is None and X is not None and task is not None:
        oracle = _oracle_from_task(task, tree.feature_names, X)
    src = source_from_arrays(tree, X, traj, prefs, t=t, oracle=oracle, task=task, origin=str(tree_path))
    src.notes[:0] = notes
    return src


ORACLE_COLUMN = "oracle_reward"  # optional per-step oracle reward column of a trajectories file


def _recorded_input(tree: RewardTree, kind: str, tree_path: Path, notes: list[str]) -> Path | None:
    """The `kind` file `jetx fit` recorded in fit_info, if it still exists (as given, or beside the tree)."""
    inputs = tree.fit_info.get("inputs") if isinstance(tree.fit_info, dict) else None
    name = inputs.get(kind) if isinstance(inputs, dict) else None
    if not isinstance(name, str) or not name:
        return None
    for candidate in (Path(name), tree_path.parent / name, tree_path.parent / Path(name).name):
        if candidate.is_file():
            notes.append(f"{kind} read from {candidate} (recorded by jetx fit; pass --{kind} to choose another)")
            return candidate
    return None


def _oracle_from_task(task: str, names: Sequence[str], X: np.ndarray) -> np.ndarray | None:
    """Per-step oracle rewards when the columns are jetx's own features (else None)."""
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.flight.oracles import reward

    if list(names) != list(FEATURE_NAMES):
        return None
    return np.asarray(reward(task, X), dtype=np.float64)


def load_source(
    target: str | Path,
    update: int | None = None,
    trajectories: str | Path | None = None,
    preferences: str | Path | None = None,
    task: str | None = None,
) -> ExplainSource:
    """A run folder (or its run.sqlite) or a tree JSON file, as `jetx explain TARGET` takes it."""
    if task is not None:
        from jetx.trainer.flight.task_names import check_task

        check_task(task)
    path = Path(target)
    is_run = path.is_dir() or path.suffix == ".sqlite"
    if is_run:
        if trajectories is not None or preferences is not None:
            raise JetxError(f"{target} is a run: --trajectories/--preferences only go with a tree JSON")
        source = load_run_source(path, update)
        if task is not None and source.task is not None and task != source.task:
            raise JetxError(f"{target} is a '{source.task}' run, not '{task}'")
        return source
    if update is not None:
        raise JetxError(f"{target} is a tree JSON, which has no updates: --update only goes with a run folder")
    if not path.exists():
        raise JetxError(f"{target}: no such run folder or tree JSON")
    return load_files(path, trajectories, preferences, task)

