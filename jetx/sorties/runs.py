"""Imported sorties as a run folder, so the run tools take them: `jetx view`, `replay` (Rerun, Tacview coloured
by leaf and step reward), `report`, `label` (instructors compare real flights in the browser), `explain RUN`.

The run holds one trajectory per imported episode, in import order (ids 0, 1, ... as in the features
table): the states (so the 3D views have positions and attitudes), the 30 features, the task oracle's
rewards of those features (NaN where a feature it reads is NaN: Land's thrust terms without a Throttle)
and NaN actions (a recording has no stick inputs). ``info`` keeps the source, the jets and the recording
time. With a tree the run gets one update holding it (re-expressed over the 30 features, the run's columns), so viewers colour steps by its leaves and rewards;
without one they show the oracle only. The run's config says ``"source": "import"`` and has no agent or
training settings: `jetx train --resume` refuses it (it is not a training run).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from jetx.sorties.episodes import Sortie
from jetx.sorties.grading import grade, tree_columns
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.oracles import reward
from jetx.trainer.flight.state import ACTION_DIM
from jetx.trainer.flight.trajectory import Trajectory
from jetx.trainer.loop.store import RunStore


def over_all_features(tree: Any) -> Any:
    """The same tree over the 30 features in `FEATURE_NAMES` order (the run's feature columns), whatever
    subset and order it was fitted on; without provenance, which counts the tree's training trajectories,
    not the run's."""
    from jetx.trainer.reward.tree import LinearLeaves, RewardTree

    cols = np.asarray(tree_columns(tree), dtype=np.int64)

    def remap(f: np.ndarray) -> np.ndarray:
        return np.where(f >= 0, cols[np.clip(f, 0, None)], -1) if cols.size else f

    lin = tree.linear
    return RewardTree(FEATURE_NAMES, remap(tree.feature), tree.threshold, tree.left, tree.right, tree.value,
                      fit_info={**tree.fit_info, "note": "re-expressed over the 30 features by jetx import"},
                      linear=LinearLeaves(remap(lin.feature), lin.slope, lin.centre, lin.low, lin.high))


def write_sortie_run(run_dir: str | Path, task: str, found: Sequence[Sortie], tree: Optional[Any] = None) -> Path:
    """Create run folder `run_dir` holding `found` (module docstring); JetxError if a run is already there."""
    if tree is not None:
        for k, s in enumerate(found):
            grade(tree, s, k)  # refuses a tree that uses a feature these sorties lack, naming it
        tree = over_all_features(tree)
    config = {"task": task, "source": "import", "model": "tree" if tree is not None else "none",
              "episodes": len(found), "note": "recorded sorties imported by jetx import"}
    with RunStore.create(run_dir, config) as store:
        for k, s in enumerate(found):
            with np.errstate(invalid="ignore"):
                oracle = np.asarray(reward(task, s.features), dtype=np.float64)
            traj = Trajectory(task, s.states, np.full((s.steps, ACTION_DIM), np.nan), s.features, oracle,
                              seed=None, end_reason=s.end_reason,
                              info={"policy": "recorded", "source": s.source, "ego": s.ego,
                                    "reference": s.reference, "start_s": s.start_s, "thrust_known": s.thrust_known})
            leaves = None if tree is None else tree.apply(np.nan_to_num(s.features))
            store.add_trajectory(traj, episode=k, leaf_ids=leaves)
        if tree is not None:
            store.add_update(len(found) - 1, "tree", tree=tree, info={"note": "the tree jetx import was given"})
        store.set_status("finished")
    return Path(run_dir)
