"""A trajectory's story as a nested program (paper Figure 7c).

Read top to bottom, the program says which rules of the tree are active at each timestep and what
reward that earns. Consecutive timesteps in the same leaf are merged into one line with their range;
the rules on the path to each leaf are printed as nested ``if`` lines, and a rule shared with the line
above (a common path prefix) is not repeated, so the text reads like a program whose control flow the
flight walks through::

    trajectory 191 (chase, 20 steps): predicted return +8.90, oracle return -353.20
    if alt >= 50:
      if dist >= 73:
        t=0-3  leaf 5  reward +0.40 x 4 = +1.60  (oracle -280.00)
      if dist < 73:
        t=4-15  leaf 4  reward +1.10 x 12 = +13.20  (oracle -33.20)
    if alt < 50:
      t=16-19  leaf 1  reward -1.50 x 4 = -6.00  (oracle -40.00)
    return +8.90 (oracle -353.20)

Each path condition is printed as the tree tests it (so a feature may appear twice on one path, e.g.
``dist < 73`` then ``dist >= 43.3``); the segment's simplified rule is in the JSON and Markdown forms.
`story()` returns a `Story` whose `.program()` lines are what an HTML report renders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.explain.render import markdown_table, oracle_note, signed, step_range
from jetx.explain.source import ExplainSource
from jetx.explain.terms import formula_text
from jetx.trainer.reward.tree import Condition

INDENT = "  "


@dataclass
class Segment:
    """A maximal run of consecutive timesteps in one leaf."""

    t_start: int
    t_end: int  # inclusive
    leaf: int
    path_nodes: list[int]  # node ids root -> leaf
    path: list[Condition]  # the tests on that path, as the tree makes them
    rule: list[Condition]  # the same, simplified (one bound per feature side)
    reward: float  # per step (for a linear leaf: the mean over the segment's steps)
    oracle_total: float | None
    formula: str | None = None  # a linear leaf's reward, e.g. '= 2.1 - 0.03 x dist  (dist 20..80 u)'
    step_total: float | None = None  # a linear leaf's summed rewards over the segment

    @property
    def steps(self) -> int:
        return self.t_end - self.t_start + 1

    @property
    def total(self) -> float:
        return self.step_total if self.step_total is not None else self.reward * self.steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_start": self.t_start, "t_end": self.t_end, "steps": self.steps, "leaf": self.leaf,
            "path": [str(c) for c in self.path], "rule": [str(c) for c in self.rule],
            "reward": self.reward, "total": self.total, "oracle_total": self.oracle_total,
            "formula": self.formula,
        }


@dataclass
class ProgramLine:
    """One line of the nested program: an `if` on a path, or a leaf line closing a segment."""

    depth: int
    kind: str  # 'if' or 'leaf'
    text: str  # without indentation
    segment: int | None = None  # index into Story.segments for leaf lines


@dataclass
class Story:
    """The story of one trajectory under a tree (see the module docstring)."""

    traj: int
    task: str | None
    length: int
    segments: list[Segment]
    g: float | None
    in_training: bool
    header: str
    notes: list[str] = field(default_factory=list)

    @property
    def predicted_return(self) -> float:
        return float(sum(s.total for s in self.segments))

    @property
    def oracle_return(self) -> float | None:
        if any(s.oracle_total is None for s in self.segments):
            return None
        return float(sum(s.oracle_total for s in self.segments))  # type: ignore[misc]

    @property
    def leaves_visited(self) -> list[int]:
        """Distinct leaves in order of first visit."""
        return list(dict.fromkeys(s.leaf for s in self.segments))

    def program(self) -> list[ProgramLine]:
        """The nested-program lines, shared path prefixes with the line above omitted."""
        out: list[ProgramLine] = []
        prev: list[int] = []
        for k, seg in enumerate(self.segments):
            # condition j is the test leading into path node j + 1; it is shared with the segment above
            # when that node is on both paths (a tree node has one path, so all earlier ones are too)
            shared = 0
            while shared < len(seg.path) and shared + 1 < len(prev) and prev[shared + 1] == seg.path_nodes[shared + 1]:
                shared += 1
            for j in range(shared, len(seg.path)):
                out.append(ProgramLine(j, "if", f"if {seg.path[j]}:"))
            out.append(ProgramLine(len(seg.path), "leaf", self._leaf_text(seg), k))
            prev = seg.path_nodes
        return out

    def _leaf_text(self, seg: Segment) -> str:
        text = f"{step_range(seg.t_start, seg.t_end)}  leaf {seg.leaf}  reward "
        if seg.formula is not None:
            text += f"{seg.formula}: mean {signed(seg.reward)} x {seg.steps}"
        else:
            text += f"{signed(seg.reward)} x {seg.steps}"
        return text + f" = {signed(seg.total)}" + oracle_note(seg.oracle_total, "  ")

    def _title(self) -> str:
        bits = [self.task] if self.task else []
        bits.append(f"{self.length} steps")
        text = f"trajectory {self.traj} ({', '.join(bits)}): predicted return {signed(self.predicted_return)}"
        if self.oracle_return is not None:
            text += f", oracle return {signed(self.oracle_return)}"
        if self.g is not None:
            text += f", g {signed(self.g)}"
        return text

    def _return_line(self) -> str:
        return f"return {signed(self.predicted_return)}" + oracle_note(self.oracle_return)

    def _extremes_line(self) -> str | None:
        if len(set(s.reward for s in self.segments)) < 2:
            return None
        best = max(self.segments, key=lambda s: (s.reward, -s.t_start))
        worst = min(self.segments, key=lambda s: (s.reward, s.t_start))
        return (
            f"highest reward {signed(best.reward)} at {step_range(best.t_start, best.t_end)} (leaf {best.leaf}), "
            f"lowest {signed(worst.reward)} at {step_range(worst.t_start, worst.t_end)} (leaf {worst.leaf})"
        )

    def _caveats(self) -> list[str]:
        notes = [] if self.in_training else ["this trajectory is not in the tree's training data"]
        return notes + list(self.notes)

    def to_text(self) -> str:
        """The nested program as plain text."""
        lines = [self._title(), f"[{self.header}]"]
        lines += [INDENT * pl.depth + pl.text for pl in self.program()]
        lines.append(self._return_line())
        ext = self._extremes_line()
        if ext:
            lines.append(ext)
        lines += [f"note: {n}" for n in self._caveats()]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """A heading, the program in a code block, and a table of the segments."""
        lines = [f"### Trajectory {self.traj}", "", self._title()[0].upper() + self._title()[1:], "",
                 f"*{self.header}*", "", "```text"]
        lines += [INDENT * pl.depth + pl.text for pl in self.program()]
        lines += [self._return_line(), "```", ""]
        with_oracle = self.oracle_return is not None
        header = ["steps", "leaf", "rule", "reward/step", "total"] + (["oracle"] if with_oracle else [])
        rows = [
            [step_range(s.t_start, s.t_end), str(s.leaf), " and ".join(str(c) for c in s.rule) or "(all)",
             signed(s.reward) + (f" (mean of {s.formula[2:]})" if s.formula else ""), signed(s.total)]
            + ([signed(s.oracle_total)] if with_oracle else [])
            for s in self.segments
        ]
        lines += markdown_table(header, rows) + [""]
        ext = self._extremes_line()
        if ext:
            lines += [ext[0].upper() + ext[1:] + ".", ""]
        lines += [f"> note: {n}" for n in self._caveats()]
        return "\n".join(lines).rstrip() + "\n"

    def to_dict(self) -> dict[str, Any]:
        """The same content, structured; `program` holds the text lines with their depth."""
        return {
            "kind": "story",
            "source": self.header,
            "traj": self.traj,
            "task": self.task,
            "length": self.length,
            "g": self.g,
            "in_training": self.in_training,
            "predicted_return": self.predicted_return,
            "oracle_return": self.oracle_return,
            "leaves_visited": self.leaves_visited,
            "segments": [s.to_dict() for s in self.segments],
            "program": [
                {"depth": pl.depth, "kind": pl.kind, "text": pl.text, "segment": pl.segment}
                for pl in self.program()
            ],
            "notes": self._caveats(),
        }


def segments_of(leaves: np.ndarray, t: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Merge consecutive equal leaves: [(first row, last row, t_start, t_end)] (row indices inclusive).

    A gap in `t` (missing timesteps in a trajectories file) also ends a segment, so a range never claims
    timesteps that are not in the data.
    """
    n = len(leaves)
    if n == 0:
        return []
    cut = np.flatnonzero((leaves[1:] != leaves[:-1]) | (np.diff(t) != 1)) + 1
    starts = np.r_[0, cut]
    ends = np.r_[cut - 1, n - 1]
    return [(int(s), int(e), int(t[s]), int(t[e])) for s, e in zip(starts, ends)]


def story(source: ExplainSource, traj_id: int) -> Story:
    """The story of trajectory `traj_id` (JetxError listing the valid ids when it does not exist)."""
    rows = source.rows(traj_id)
    tree = source.tree
    leaves = source.leaves[rows]
    nodes = np.asarray(tree.apply_nodes(source.X[rows]))
    t = source.t[rows]
    segs: list[Segment] = []
    for r0, r1, t0, t1 in segments_of(leaves, t):
        node = int(nodes[r0])
        leaf = int(leaves[r0])
        oracle = None if source.oracle is None else float(np.sum(source.oracle[rows[r0 : r1 + 1]]))
        formula = step_total = None
        reward = float(tree.value[node])
        if tree.is_linear(leaf):
            formula = "= " + formula_text(tree, leaf)
            step_total = float(np.sum(tree.predict(source.X[rows[r0 : r1 + 1]])))
            reward = step_total / (r1 - r0 + 1)
        segs.append(Segment(
            t_start=t0, t_end=t1, leaf=leaf, path_nodes=tree.path(node), path=tree.node_rule(node),
            rule=tree.simplified_rule(leaf), reward=reward, oracle_total=oracle, formula=formula,
            step_total=step_total,
        ))
    return Story(
        traj=int(traj_id), task=source.task, length=len(rows), segments=segs, g=source.g.get(int(traj_id)),
        in_training=bool(np.isin(int(traj_id), source.train_ids)), header=source.header(),
        notes=list(source.notes),
    )
