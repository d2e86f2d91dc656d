"""Why is one leaf worth more than another: the preferences that separate them (paper Figure 7d).

Leaf rewards come from g (eq. reward_prediction) and g from the preferences, so the proximal reason
for leaf A scoring below leaf B is the set of preferences between a trajectory that visits A but not B and
one that visits B but not A. This module filters the preference graph for exactly those, counts which
side won, and picks out the salient ones:

* trajectories occurring in several of them (one trajectory's answers carry much of the difference);
* preferences won by a trajectory whose g is below the median g of the training trajectories: a
  generally poor flight that is nonetheless preferred to the other side, which isolates the leaf as the
  reason (the paper's xi^43 > xi^21).

Visits are training visits (the leaf provenance), and every preference counts on its own (a pair
answered by two annotators counts twice). A preference with p = 0.5 is a tie.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.explain.render import markdown_table, signed, text_table
from jetx.explain.source import ExplainSource
from jetx.explain.terms import formula_text
from jetx.trainer.reward.tree import Condition

MAX_ROWS = 20  # preferences listed in text/Markdown (JSON lists all)
MAX_SALIENT = 5


@dataclass
class ComparedPreference:
    """One preference between the two groups, oriented winner -> loser."""

    id: int
    winner: int
    loser: int
    winner_leaf: int | None  # the leaf whose side won (None for a tie)
    p: float  # P(winner preferred to loser), >= 0.5
    annotator: str
    time: float | None
    winner_g: float | None
    loser_g: float | None
    low_g_winner: bool  # winner's g below the median g of the training trajectories

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class RepeatedTrajectory:
    """A trajectory that occurs in several of the compared preferences."""

    traj: int
    leaf: int  # the side it is on
    g: float | None
    beat: list[int]
    lost_to: list[int]
    tied: list[int]

    @property
    def n_prefs(self) -> int:
        return len(self.beat) + len(self.lost_to) + len(self.tied)

    def to_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "n_prefs": self.n_prefs}


@dataclass
class LeafComparison:
    """The preferences between the trajectories of two leaves (see the module docstring)."""

    leaf_a: int
    leaf_b: int
    reward_a: float
    reward_b: float
    rule_a: list[Condition]
    rule_b: list[Condition]
    only_a: list[int]
    only_b: list[int]
    n_both: int
    preferences: list[ComparedPreference]
    g_median: float | None
    header: str
    notes: list[str] = field(default_factory=list)
    formula_a: str | None = None  # a linear leaf's reward with its slopes' clip ranges and units
    formula_b: str | None = None

    @property
    def won_a(self) -> int:
        """Preferences won by the side visiting leaf_a only."""
        return sum(1 for r in self.preferences if r.winner_leaf == self.leaf_a)

    @property
    def won_b(self) -> int:
        """Preferences won by the side visiting leaf_b only."""
        return sum(1 for r in self.preferences if r.winner_leaf == self.leaf_b)

    @property
    def ties(self) -> int:
        return sum(1 for r in self.preferences if r.winner_leaf is None)

    @property
    def repeated(self) -> list[RepeatedTrajectory]:
        """Trajectories in two or more of the preferences, most frequent first."""
        side = {i: self.leaf_a for i in self.only_a} | {i: self.leaf_b for i in self.only_b}
        beat: dict[int, list[int]] = defaultdict(list)
        lost: dict[int, list[int]] = defaultdict(list)
        tied: dict[int, list[int]] = defaultdict(list)
        g: dict[int, float | None] = {}
        for r in self.preferences:
            g[r.winner], g[r.loser] = r.winner_g, r.loser_g
            if r.winner_leaf is None:
                tied[r.winner].append(r.loser)
                tied[r.loser].append(r.winner)
            else:
                beat[r.winner].append(r.loser)
                lost[r.loser].append(r.winner)
        out = [
            RepeatedTrajectory(i, side[i], g[i], sorted(beat[i]), sorted(lost[i]), sorted(tied[i]))
            for i in g
        ]
        out = [r for r in out if r.n_prefs >= 2]
        out.sort(key=lambda r: (-r.n_prefs, r.traj))
        return out

    @property
    def low_g_wins(self) -> list[ComparedPreference]:
        """Preferences won by a below-median-g trajectory, lowest winner g first."""
        rows = [r for r in self.preferences if r.low_g_winner and r.winner_leaf is not None]
        return sorted(rows, key=lambda r: (r.winner_g if r.winner_g is not None else 0.0, r.id))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form with every preference."""
        return {
            "kind": "leaf_comparison",
            "source": self.header,
            "leaves": [self.leaf_a, self.leaf_b],
            "rewards": [self.reward_a, self.reward_b],
            "rules": [[str(c) for c in self.rule_a], [str(c) for c in self.rule_b]],
            "formulas": [self.formula_a, self.formula_b],
            "only_a": self.only_a,
            "only_b": self.only_b,
            "n_both": self.n_both,
            "n_preferences": len(self.preferences),
            "won": {str(self.leaf_a): self.won_a, str(self.leaf_b): self.won_b, "tie": self.ties},
            "g_median": self.g_median,
            "preferences": [r.to_dict() for r in self.preferences],
            "repeated": [r.to_dict() for r in self.repeated],
            "low_g_wins": [r.id for r in self.low_g_wins],
            "notes": self.notes,
        }

    # -- text ------------------------------------------------------------------------------------------

    def _summary_lines(self) -> list[str]:
        a, b = self.leaf_a, self.leaf_b
        with_formula = lambda rule, formula: _conj(rule) + (f"; reward = {formula}" if formula else "")
        lines = [
            f"leaf {a}: {with_formula(self.rule_a, self.formula_a)}",
            f"leaf {b}: {with_formula(self.rule_b, self.formula_b)}",
            f"training trajectories visiting leaf {a} but not leaf {b}: {_ids(self.only_a)}; "
            f"leaf {b} but not leaf {a}: {_ids(self.only_b)}; both: {self.n_both}",
        ]
        n = len(self.preferences)
        if n == 0:
            lines.append("no preference compares a trajectory of one group with one of the other")
            return lines
        lines.append(
            f"{n} preference{'s' * (n != 1)} compare the two groups: the leaf {a} side won {self.won_a}, "
            f"the leaf {b} side won {self.won_b}, ties {self.ties}"
        )
        high, low = (a, b) if self.reward_a > self.reward_b else (b, a)
        won_high = self.won_a if high == a else self.won_b
        won_low = self.won_b if high == a else self.won_a
        if self.reward_a == self.reward_b:
            pass
        elif won_high > won_low:
            lines.append(f"so the trajectories of leaf {high} were preferred, which is why it scores higher")
        elif won_high < won_low:
            lines.append(
                f"the leaf {low} side won more often although leaf {low} scores lower: the difference comes "
                "from the other leaves those trajectories visit"
            )
        return lines

    def _pref_rows(self) -> list[list[str]]:
        return [
            [str(r.id), f"{r.winner} (leaf {r.winner_leaf})" if r.winner_leaf else f"{r.winner} (tie)",
             str(r.loser), f"{r.p:.2f}", signed(r.winner_g), signed(r.loser_g),
             "low-g winner" if r.low_g_winner and r.winner_leaf else "", r.annotator]
            for r in self.preferences[:MAX_ROWS]
        ]

    _PREF_HEADER = ["pref", "winner", "loser", "p", "g winner", "g loser", "salient", "annotator"]

    def _salient_lines(self) -> list[str]:
        lines = []
        for r in self.repeated[:MAX_SALIENT]:
            parts = []
            if r.beat:
                parts.append(f"preferred to {_counted(r.beat)}")
            if r.lost_to:
                parts.append(f"less preferred than {_counted(r.lost_to)}")
            if r.tied:
                parts.append(f"tied with {_counted(r.tied)}")
            lines.append(f"in {r.n_prefs} of them: {r.traj} (leaf {r.leaf} side, g {signed(r.g)}) {'; '.join(parts)}")
        for r in self.low_g_wins[:MAX_SALIENT]:
            lines.append(
                f"low-g winner: {r.winner} (g {signed(r.winner_g)}, below the median {signed(self.g_median)}) "
                f"preferred to {r.loser} (g {signed(r.loser_g)}), p {r.p:.2f}"
            )
        return lines

    def to_text(self) -> str:
        """Plain text for a terminal."""
        lines = [
            f"why does leaf {self.leaf_a} score {self._score(self.reward_a, self.formula_a)} and leaf {self.leaf_b} "
            f"{self._score(self.reward_b, self.formula_b)}?   [{self.header}]"
        ]
        lines += [f"  {s}" for s in self._summary_lines()]
        if self.preferences:
            lines.append("  preferences (winner preferred to loser):")
            lines += text_table(self._PREF_HEADER, self._pref_rows(), indent="    ")
            if len(self.preferences) > MAX_ROWS:
                lines.append(f"    ... {len(self.preferences) - MAX_ROWS} more (--json lists all)")
        salient = self._salient_lines()
        if salient:
            lines.append("  salient:")
            lines += [f"    {s}" for s in salient]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    @staticmethod
    def _score(reward: float, formula: str | None) -> str:
        return signed(reward) + (" on average" if formula else "")

    def to_markdown(self) -> str:
        """Markdown for reports."""
        lines = [
            f"### Leaf {self.leaf_a} ({self._score(self.reward_a, self.formula_a)}) vs leaf {self.leaf_b} "
            f"({self._score(self.reward_b, self.formula_b)})",
            "", f"*{self.header}*", "",
        ]
        lines += [f"- {s}" for s in self._summary_lines()] + [""]
        if self.preferences:
            lines += markdown_table(self._PREF_HEADER, self._pref_rows()) + [""]
            if len(self.preferences) > MAX_ROWS:
                lines += [f"... {len(self.preferences) - MAX_ROWS} more", ""]
        salient = self._salient_lines()
        if salient:
            lines += ["**Salient:**", ""] + [f"- {s}" for s in salient] + [""]
        lines += [f"> note: {n}" for n in self.notes]
        return "\n".join(lines).rstrip() + "\n"


def _conj(conds: list[Condition]) -> str:
    return " and ".join(str(c) for c in conds) if conds else "(every timestep)"


def _counted(ids: list[int], limit: int = 8) -> str:
    """'10, 12 x2' for [10, 12, 12] (an opponent met twice, e.g. answered by two annotators or both ways)."""
    counts: dict[int, int] = {}
    for i in ids:
        counts[i] = counts.get(i, 0) + 1
    items = [f"{i} x{n}" if n > 1 else str(i) for i, n in sorted(counts.items())]
    more = f", ... {len(items) - limit} more" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def _ids(ids: list[int], limit: int = 12) -> str:
    if not ids:
        return "0"
    shown = ", ".join(str(i) for i in ids[:limit])
    more = f", ... {len(ids) - limit} more" if len(ids) > limit else ""
    return f"{len(ids)} ({shown}{more})"


def compare_leaves(source: ExplainSource, leaf_a: int, leaf_b: int) -> LeafComparison:
    """The preferences between trajectories visiting `leaf_a` but not `leaf_b` and vice versa."""
    leaf_a, leaf_b = source.check_leaf(leaf_a), source.check_leaf(leaf_b)
    if leaf_a == leaf_b:
        from jetx.errors import JetxError

        raise JetxError(f"--compare needs two different leaves, got {leaf_a} twice")
    tree = source.tree
    va, vb = set(source.visits[leaf_a]), set(source.visits[leaf_b])
    only_a, only_b = va - vb, vb - va
    train_g = [source.g[i] for i in source.train_ids.tolist() if i in source.g]
    g_median = float(np.median(train_g)) if train_g else None
    prefs = source.prefs
    rows: list[ComparedPreference] = []
    for k in range(len(prefs)):
        a, b, p = int(prefs.a[k]), int(prefs.b[k]), float(prefs.p[k])
        if not ((a in only_a and b in only_b) or (a in only_b and b in only_a)):
            continue
        winner, loser, pw = (a, b, p) if p >= 0.5 else (b, a, 1.0 - p)
        winner_leaf = None if p == 0.5 else (leaf_a if winner in only_a else leaf_b)
        wg, lg = source.g.get(winner), source.g.get(loser)
        t = float(prefs.created[k])
        rows.append(ComparedPreference(
            id=int(prefs.id[k]), winner=winner, loser=loser, winner_leaf=winner_leaf, p=pw,
            annotator=prefs.annotator[k], time=t if np.isfinite(t) else None, winner_g=wg, loser_g=lg,
            low_g_winner=wg is not None and g_median is not None and wg < g_median,
        ))
    return LeafComparison(
        leaf_a=leaf_a, leaf_b=leaf_b, reward_a=tree.leaf_reward(leaf_a), reward_b=tree.leaf_reward(leaf_b),
        rule_a=tree.simplified_rule(leaf_a), rule_b=tree.simplified_rule(leaf_b),
        only_a=sorted(only_a), only_b=sorted(only_b), n_both=len(va & vb), preferences=rows,
        g_median=g_median, header=source.header(), notes=list(source.notes),
        formula_a=formula_text(tree, leaf_a) if tree.is_linear(leaf_a) else None,
        formula_b=formula_text(tree, leaf_b) if tree.is_linear(leaf_b) else None,
    )
