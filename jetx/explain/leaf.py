"""Leaf trace: how eq. reward_prediction produced one leaf's reward, trajectory by trajectory.

The paper's leaf reward is a time-weighted average of the return estimates of the trajectories visiting
the leaf::

    r_l = sum_i (n_i / N_l) * (g_i / T_i)

with n_i the timesteps of trajectory i in leaf l, N_l = sum_i n_i and T_i the trajectory's length. Each
term is that trajectory's *contribution*; the contributions sum to the leaf reward (a residual is
reported when the stored reward disagrees, e.g. a tree fitted some other way). Each trajectory's g comes
from the preference graph, so its won/lost record is shown beside it: leaf -> trajectories -> preferences.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.explain.graph import preference_graph, record
from jetx.explain.render import markdown_table, pct, signed, text_table
from jetx.explain.source import ExplainSource
from jetx.explain.terms import SlopeTerm, formula_text, slope_terms
from jetx.trainer.reward.tree import Condition

# A leaf is flagged fragile when its reward rests on one trajectory or on fewer timesteps than this:
# its reward is then one trajectory's g / T, however few preferences that g came from.
FRAGILE_MIN_STEPS = 5
# ... and flagged as dominated when one trajectory holds at least this share of its timesteps.
DOMINANT_SHARE = 0.8
MAX_ROWS = 20  # trajectories listed in the text form (the JSON lists all)


@dataclass
class TermUse:
    """One slope term of a linear leaf and what it added to the reward on the leaf's training timesteps."""

    term: SlopeTerm
    mean: float | None  # mean reward the term added (None without per-step data)
    low: float | None  # lowest and highest reward it added there
    high: float | None

    def row(self) -> list[str]:
        t = self.term
        ends = sorted(float(t.value(v)) for v in (t.low, t.high))
        return [t.feature, f"{t.slope:+.3g}" + (f" per {t.unit}" if t.unit else ""), t.clip_text().split(" ", 1)[1],
                f"{signed(ends[0])}..{signed(ends[1])}", signed(self.mean),
                "-" if self.low is None else f"{signed(self.low)}..{signed(self.high)}"]

    def to_dict(self) -> dict[str, Any]:
        return {**self.term.to_dict(), "mean_on_data": self.mean, "low_on_data": self.low, "high_on_data": self.high}


@dataclass
class LeafContribution:
    """One trajectory's part in a leaf reward."""

    traj: int
    n_steps: int
    share: float  # n_i / N_l
    g: float | None
    length: int  # T_i
    per_step: float | None  # g_i / T_i
    contribution: float | None  # share * per_step
    reward_without: float | None  # the leaf reward had this trajectory not visited it (None: leaf empty)
    wins: int
    losses: int
    ties: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class LeafTrace:
    """The decomposition of one leaf's reward (see the module docstring)."""

    leaf: int
    n_leaves: int
    reward: float
    rule: list[Condition]
    path: list[Condition]
    total_steps: int
    contributions: list[LeafContribution]
    contribution_sum: float | None
    fragile: list[str]
    header: str
    notes: list[str] = field(default_factory=list)
    fitted: str | None = None  # how the reward was fitted when not by eq. reward_prediction (jetx recipe)
    formula: str | None = None  # a linear leaf's reward, e.g. '2.1 - 0.03 x dist  (dist 20..80 u)'
    terms: list[TermUse] = field(default_factory=list)  # a linear leaf's slope terms, with their use
    reward_range: tuple[float, float] | None = None  # a linear leaf's lowest and highest reward

    @property
    def residual(self) -> float | None:
        """Stored leaf reward minus the sum of contributions (0 up to rounding for a paper-style fit)."""
        return None if self.contribution_sum is None else self.reward - self.contribution_sum

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form with every number at full precision."""
        plain = {key: getattr(self, key) for key in ("leaf", "n_leaves", "reward", "total_steps")}
        return {
            "kind": "leaf_trace", "source": self.header, **plain,
            "rule": [_cond(c) for c in self.rule], "path": [_cond(c) for c in self.path],
            "n_trajectories": len(self.contributions), "contributions": [c.to_dict() for c in self.contributions],
            "contribution_sum": self.contribution_sum, "residual": self.residual, "fragile": self.fragile,
            "notes": self.notes, "fitted": self.fitted, "formula": self.formula,
            "terms": [u.to_dict() for u in self.terms],
            "reward_range": None if self.reward_range is None else list(self.reward_range),
        }

    def _header(self) -> list[str]:
        if self.fitted is not None:  # no equation to decompose: the columns of eq. reward_prediction are empty
            return ["traj", "steps", "share", "g", "T", "won/lost"]
        return ["traj", "steps", "share", "g", "T", "g/T", "contribution", "without it", "won/lost"]

    def _rows(self, limit: int | None = None) -> list[list[str]]:
        rows = []
        for c in self.contributions[:limit]:
            eq = [] if self.fitted is not None else [signed(c.per_step), signed(c.contribution),
                                                     signed(c.reward_without)]
            rows.append([str(c.traj), str(c.n_steps), pct(c.share), signed(c.g), str(c.length), *eq,
                         f"{c.wins}/{c.losses}"])
        return rows

    def _more_line(self) -> list[str]:
        n = len(self.contributions) - MAX_ROWS
        return [f"  ... {n} more trajector{'y' if n == 1 else 'ies'} (--json lists all)"] if n > 0 else []

    def _reward_text(self) -> str:
        if self.formula is None:
            return signed(self.reward)
        lo, hi = self.reward_range or (self.reward, self.reward)
        return f"= {self.formula}; from {signed(lo)} to {signed(hi)}, mean {signed(self.reward)}"

    def _term_lines(self) -> list[str]:
        if not self.terms:
            return []
        lines = [f"slope terms (reward = {signed(self.reward)}, the leaf's mean, + the sum of these; "
                 "'on data': over the leaf's training timesteps):"]
        lines += text_table(["feature", "slope", "clipped to", "reward at low..high", "mean on data", "range on data"],
                            [u.row() for u in self.terms])
        return lines

    def _equation_line(self) -> str:
        n = len(self.contributions)
        if self.fitted is not None:
            return (f"{self.fitted}; the {n} trajector{'y' if n == 1 else 'ies'} visiting the leaf "
                    f"({self.total_steps} timestep{'s' * (self.total_steps != 1)}) and their g and records:")
        return (
            f"eq. reward_prediction: r = sum_i (n_i / N) * (g_i / T_i), N = {self.total_steps} "
            f"timestep{'s' * (self.total_steps != 1)} from {n} trajector{'y' if n == 1 else 'ies'}"
        )

    def _check_line(self) -> str:
        if not self.contributions:
            return "no training trajectory visits this leaf, so nothing to decompose"
        if self.fitted is not None:
            return "(the reward is not a time-weighted mean of g / T, so the contributions are not shown)"
        if self.contribution_sum is None:
            return "g unknown for some trajectories: the contributions cannot be summed"
        line = f"sum of contributions {signed(self.contribution_sum)} = leaf reward {signed(self.reward)}"
        if abs(self.residual or 0.0) > 1e-6 * max(1.0, abs(self.reward)):
            line += f" (residual {signed(self.residual, 4)}: the stored reward was not made by this equation)"
        return line

    def to_text(self) -> str:
        """Plain text for a terminal."""
        lines = [f"leaf {self.leaf} of {self.n_leaves}: reward {self._reward_text()}   [{self.header}]"]
        lines.append(f"rule: {_conj(self.rule)}")
        if [str(c) for c in self.path] != [str(c) for c in self.rule]:
            lines.append(f"path: {' -> '.join(str(c) for c in self.path)}")
        lines += self._term_lines()
        lines.append(self._equation_line())
        if self.contributions:
            lines += text_table(self._header(), self._rows(MAX_ROWS)) + self._more_line()
        lines.append("  " + self._check_line())
        lines += [f"fragile: {reason}" for reason in self.fragile]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """Markdown for reports."""
        lines = [f"### Leaf {self.leaf} of {self.n_leaves}: reward {self._reward_text()}", "",
                 f"*{self.header}*", "", f"Rule: `{_conj(self.rule)}`", ""]
        if [str(c) for c in self.path] != [str(c) for c in self.rule]:
            lines += [f"Path: `{' -> '.join(str(c) for c in self.path)}`", ""]
        if self.terms:
            terms = self._term_lines()
            lines += [terms[0][0].upper() + terms[0][1:], ""]
            lines += markdown_table(["feature", "slope", "clipped to", "reward at low..high", "mean on data",
                                     "range on data"], [u.row() for u in self.terms]) + [""]
        lines += [self._equation_line().replace("eq. reward_prediction", "Eq. `reward_prediction`"), ""]
        if self.contributions:
            lines += markdown_table(self._header(), self._rows()) + [""]
        lines.append(self._check_line())
        lines += ["", *[f"**Fragile:** {reason}" for reason in self.fragile]] if self.fragile else []
        lines += ["", *[f"> note: {n}" for n in self.notes]] if self.notes else []
        return "\n".join(lines).rstrip() + "\n"


def _cond(c: Condition) -> dict[str, Any]:
    return {"feature": c.feature, "op": c.op, "threshold": c.threshold, "text": str(c)}


def _conj(conds: list[Condition]) -> str:
    return " and ".join(str(c) for c in conds) if conds else "(every timestep: the tree is a single leaf)"


def leaf_trace(source: ExplainSource, leaf: int) -> LeafTrace:
    """Trace leaf number `leaf`'s reward back to its trajectories (JetxError for an unknown leaf)."""
    leaf = source.check_leaf(leaf)
    tree = source.tree
    visits = source.visits[leaf]
    N = sum(visits.values())
    G = preference_graph(source)
    raw: list[tuple[int, int, float | None, int, float | None]] = []
    for tid, n in visits.items():
        g = source.g.get(tid)
        T = source.length(tid)
        per_step = None if g is None or T == 0 else g / T
        raw.append((tid, n, g, T, per_step))
    fitted = fitted_rewards(tree)
    known = all(r[4] is not None for r in raw) and fitted is None
    S = sum(n * q for _, n, _, _, q in raw) if known else None  # sum of n_i * g_i / T_i
    contribs: list[LeafContribution] = []
    for tid, n, g, T, q in raw:
        without = None
        if S is not None and N - n > 0:
            without = (S - n * q) / (N - n)
        wins, losses, ties = record(G, tid)
        contribs.append(LeafContribution(
            traj=tid, n_steps=n, share=n / N if N else 0.0, g=g, length=T, per_step=q,
            contribution=None if q is None or fitted is not None else n / N * q, reward_without=without,
            wins=wins, losses=losses, ties=ties,
        ))
    # most influential first: the largest share of the reward, then the most timesteps, then the id
    contribs.sort(key=lambda c: (-abs(c.contribution or 0.0), -c.n_steps, c.traj))
    total = float(sum(c.contribution for c in contribs)) if known and contribs else None
    return LeafTrace(
        leaf=leaf, n_leaves=tree.n_leaves, reward=tree.leaf_reward(leaf), rule=tree.simplified_rule(leaf),
        path=tree.rule(leaf), total_steps=N, contributions=contribs,
        contribution_sum=total, fragile=fragility(visits, by_equation=fitted is None), header=source.header(),
        notes=list(source.notes), fitted=fitted, formula=formula_text(tree, leaf) if tree.is_linear(leaf) else None,
        terms=term_uses(source, leaf), reward_range=tree.leaf_reward_range(leaf) if tree.is_linear(leaf) else None,
    )


def term_uses(source: ExplainSource, leaf: int) -> list[TermUse]:
    """Each slope term of `leaf` with the reward it added over the leaf's training timesteps."""
    terms = slope_terms(source.tree, leaf)
    if not terms or not source.has_data:
        return [TermUse(t, None, None, None) for t in terms]
    rows = (source.leaves == leaf) & np.isin(source.traj, source.train_ids)
    out = []
    for t in terms:
        added = t.value(source.X[rows, t.index])
        out.append(TermUse(t, *((float(np.mean(added)), float(added.min()), float(added.max())) if added.size
                                else (None, None, None))))
    return out


def fitted_rewards(tree: Any) -> str | None:
    """How a tree's leaf rewards were made when not by eq. reward_prediction (None: by it)."""
    fi = tree.fit_info if isinstance(tree.fit_info, dict) else {}
    if fi.get("recipe") != "jetx":
        return None
    ridge = fi.get("settings", {}).get("ridge")
    return ("jetx recipe: all leaf rewards are fitted jointly to the preferences (Bradley-Terry on the "
            f"predicted returns{f', ridge {ridge:g}' if ridge is not None else ''})")


def fragility(visits: dict[int, int], by_equation: bool = True) -> list[str]:
    """Why a leaf's reward is fragile (empty list when it is not); `by_equation`: the reward was made by
    eq. reward_prediction (else fitted to the preferences, jetx recipe)."""
    N = sum(visits.values())
    reasons: list[str] = []
    if N == 0:
        return ["no training timesteps: its reward is not backed by any trajectory"]
    if len(visits) == 1:
        reasons.append(f"only 1 trajectory ({next(iter(visits))}): "
                       + ("the reward is that trajectory's g / T" if by_equation
                          else "the reward rests on that trajectory's preferences alone"))
    if N < FRAGILE_MIN_STEPS:
        reasons.append(f"only {N} timestep{'s' * (N != 1)}")
    if len(visits) > 1:
        tid, n = max(visits.items(), key=lambda kv: (kv[1], -kv[0]))
        if n / N >= DOMINANT_SHARE:
            reasons.append(f"trajectory {tid} holds {pct(n / N)} of its timesteps")
    return reasons
