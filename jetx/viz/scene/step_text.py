"""What the views print about one timestep: active leaf, its rule and reward formula, rewards, and the
nested-program line.

The nested program is `jetx.explain.story` (the paper's Figure 7c text); the viewer shows the line of the
segment the playback is in, with the `if` lines of its path above it, so the text always reads as a
complete program fragment even where the full story omits a shared prefix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jetx.explain.source import source_from_arrays
from jetx.explain.story import INDENT, Story, story
from jetx.explain.terms import formula_text
from jetx.viz.scene.run_view import RunView, TrajView


@dataclass(frozen=True)
class StepInfo:
    """Everything the GUI panel shows about transition `step` of a trajectory."""

    step: int
    leaf: int  # 0 when unknown
    predicted: float  # NaN when unknown
    oracle: float
    rule: str  # the leaf's simplified rule, '' when unknown, '(all)' for a one-leaf tree
    program: list[str]  # nested-program lines of the active segment: its `if` path, then the leaf line
    formula: str = ""  # the leaf's reward: '+0.500', or '2.1 - 0.03 x dist  (dist 20..80 u)'; '' when unknown


def fmt_reward(x: float) -> str:
    """'+0.84', or 'n/a' for a missing value."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:+.2f}"


class TrajText:
    """Per-step texts of one trajectory under the run's tree (built once when a trajectory is chosen)."""

    def __init__(self, run: RunView, traj: TrajView) -> None:
        self.run = run
        self.traj = traj
        self.story: Story | None = None
        if run.tree is not None and traj.length:
            source = source_from_arrays(
                run.tree, traj.features, np.full(traj.length, traj.id, dtype=np.int64),
                oracle=traj.oracle_rewards, task=run.task, origin=str(run.run_dir), update=run.update,
            )
            self.story = story(source, traj.id)
        self._seg_of_step = np.zeros(traj.length, dtype=np.int64)
        if self.story is not None:
            for k, seg in enumerate(self.story.segments):
                self._seg_of_step[seg.t_start : seg.t_end + 1] = k

    def rule(self, leaf: int) -> str:
        """The simplified rule of `leaf` as 'a >= 1 and b < 2' ('(all)' for the root-only tree)."""
        tree = self.run.tree
        if tree is None or leaf <= 0:
            return ""
        conds = tree.simplified_rule(leaf)
        return " and ".join(str(c) for c in conds) if conds else "(all)"

    def formula(self, leaf: int) -> str:
        """The reward of `leaf`: its constant, or a linear leaf's formula with clip ranges and units."""
        tree = self.run.tree
        return "" if tree is None or leaf <= 0 else formula_text(tree, leaf)

    def segment_program(self, seg_index: int) -> list[str]:
        """The `if` lines of a segment's path, indented, then its leaf line."""
        if self.story is None:
            return []
        seg = self.story.segments[seg_index]
        leaf_line = next(pl for pl in self.story.program() if pl.kind == "leaf" and pl.segment == seg_index)
        lines = [INDENT * j + f"if {c}:" for j, c in enumerate(seg.path)]
        return lines + [INDENT * len(seg.path) + leaf_line.text]

    def at(self, step: int) -> StepInfo:
        """The StepInfo of transition `step` (clamped into the trajectory)."""
        T = self.traj.length
        if T == 0:
            return StepInfo(0, 0, math.nan, math.nan, "", [])
        k = int(np.clip(step, 0, T - 1))
        leaf = int(self.traj.leaves[k])
        program = self.segment_program(int(self._seg_of_step[k])) if self.story is not None else []
        return StepInfo(k, leaf, float(self.traj.predicted[k]), float(self.traj.oracle_rewards[k]),
                        self.rule(leaf), program, self.formula(leaf))

    def program_with_marker(self, step: int) -> list[str]:
        """The whole story program, the active segment's leaf line marked with '>' (others with ' ')."""
        if self.story is None:
            return []
        active = int(self._seg_of_step[int(np.clip(step, 0, max(self.traj.length - 1, 0)))])
        out = []
        for pl in self.story.program():
            mark = ">" if pl.kind == "leaf" and pl.segment == active else " "
            out.append(f"{mark} {INDENT * pl.depth}{pl.text}")
        return out
