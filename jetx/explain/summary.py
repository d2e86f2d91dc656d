"""Tree-level summary: the rules, which features they use and how much data each rule separates.

Shown beside the features the task's oracle uses (`jetx.trainer.flight.oracles.ORACLE_FEATURES`) when the task is
known, so agreement (features both use) and possible causal confusion (features only the tree uses, paper
section "Tree Structure Analysis" (a)) read at a glance. Timestep counts are training timesteps (the leaf
provenance): a split's count is the number reaching its node, divided into left | right.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jetx.explain.leaf import fitted_rewards, fragility
from jetx.explain.source import ExplainSource
from jetx.explain.terms import SlopeTerm, slope_terms
from jetx.trainer.reward.tree import format_threshold
from jetx.trainer.reward.export import export_text


@dataclass
class SplitUsage:
    """One internal node: its rule and the training timesteps it separates."""

    node: int
    depth: int
    feature: str
    threshold: float
    n_left: int
    n_right: int

    @property
    def n_steps(self) -> int:
        return self.n_left + self.n_right

    def rule(self) -> str:
        return f"{self.feature} < {format_threshold(self.threshold)}"

    def to_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "n_steps": self.n_steps, "rule": self.rule()}


@dataclass
class TreeSummary:
    """Everything `jetx explain RUN` prints without a target."""

    n_leaves: int
    depth: int
    rules_text: str
    splits: list[SplitUsage]
    feature_order: list[str]  # features used by the tree (split or slope), splits' first use first
    oracle_features: list[str] | None  # None when the task (or its oracle) is unknown
    task: str | None
    n_train_traj: int
    n_train_steps: int
    n_prefs: int
    g_origin: str
    loss_01: float | None
    fragile: dict[int, list[str]]
    correlation: float | None  # predicted vs oracle reward over training timesteps
    n_corr_steps: int
    header: str
    notes: list[str] = field(default_factory=list)
    slopes: dict[str, list[tuple[int, SlopeTerm]]] = field(default_factory=dict)  # feature -> (leaf, term)

    def usage(self) -> dict[str, dict[str, Any]]:
        """feature -> {splits, timesteps, slopes}: how often and on how much data the tree splits on it,
        and (only for features with slopes) the leaves whose reward has a slope on it, with the slope, its
        unit and clip range."""
        out: dict[str, dict[str, Any]] = {}
        for name in self.feature_order:
            mine = [s for s in self.splits if s.feature == name]
            out[name] = {"splits": len(mine), "timesteps": int(sum(s.n_steps for s in mine))}
            if name in self.slopes:
                out[name]["slopes"] = [{"leaf": leaf, **t.to_dict()} for leaf, t in self.slopes[name]]
        return out

    def _slope_line(self, name: str) -> str | None:
        terms = self.slopes.get(name, [])
        if not terms:
            return None
        lo, hi = min(t.low for _, t in terms), max(t.high for _, t in terms)
        unit = terms[0][1].unit
        per = f" per {unit}" if unit else ""
        slopes = ", ".join(f"{t.slope:+.3g}" for _, t in terms)
        return (f"slope in {'leaves' if len(terms) != 1 else 'leaf'} {', '.join(str(leaf) for leaf, _ in terms)}: "
                f"{slopes}{per}, clipped within {format_threshold(lo)}..{format_threshold(hi)}{' ' + unit if unit else ''}")

    def agreement(self) -> dict[str, list[str]] | None:
        """Features used by both, only by the oracle, only by the tree (None without an oracle)."""
        if self.oracle_features is None:
            return None
        tree = self.feature_order
        return {
            "both": [f for f in self.oracle_features if f in tree],
            "oracle_only": [f for f in self.oracle_features if f not in tree],
            "tree_only": [f for f in tree if f not in self.oracle_features],
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "tree_summary", "source": self.header, "task": self.task, "n_leaves": self.n_leaves,
            "depth": self.depth, "rules": self.rules_text.splitlines(), "splits": [s.to_dict() for s in self.splits],
            "feature_usage": self.usage(), "oracle_features": self.oracle_features, "agreement": self.agreement(),
            "n_train_trajectories": self.n_train_traj, "n_train_steps": self.n_train_steps,
            "n_preferences": self.n_prefs, "g_origin": self.g_origin, "loss_01": self.loss_01,
            "fragile": {str(k): v for k, v in self.fragile.items()}, "correlation": self.correlation,
            "n_correlation_steps": self.n_corr_steps, "notes": self.notes,
        }

    def _lines(self, md: bool) -> list[str]:
        code = (lambda s: f"`{s}`") if md else (lambda s: s)
        lines = []
        trained = (f"fitted on {self.n_train_traj} trajectories ({self.n_train_steps} timesteps) and "
                   f"{self.n_prefs} preferences; g from {self.g_origin}")
        if self.loss_01 is not None:
            trained += f"; 0-1 loss {self.loss_01:.3f}"
        lines.append(trained)
        lines.append("")
        lines.append("feature usage (training timesteps reaching each split: left | right):")
        usage = self.usage()
        for name in self.feature_order:
            u = usage[name]
            lines.append(f"  {code(name)}: {u['splits']} split{'s' * (u['splits'] != 1)}, {u['timesteps']} timesteps")
            for s in (s for s in self.splits if s.feature == name):
                lines.append(f"    {code(s.rule())}: {s.n_left} | {s.n_right}  (node {s.node}, depth {s.depth})")
            slope = self._slope_line(name)
            if slope:
                lines.append(f"    {slope}")
        if not self.feature_order:
            lines.append("  (none: the tree is a single constant leaf)")
        agree = self.agreement()
        lines.append("")
        if agree is None:
            why = "task unknown" if self.task is None else f"no oracle for task {self.task!r}"
            lines.append(f"oracle features: not shown ({why})")
        else:
            lines.append(f"oracle ({self.task}) uses: {', '.join(code(f) for f in self.oracle_features or [])}")
            lines.append(f"  used by both tree and oracle: {_names(agree['both'], code)}")
            lines.append(f"  oracle features the tree never uses (no split, no slope): {_names(agree['oracle_only'], code)}")
            lines.append(f"  tree features the oracle does not use (possible causal confusion): "
                         f"{_names(agree['tree_only'], code)}")
        if self.correlation is not None:
            lines.append(f"predicted vs oracle reward over {self.n_corr_steps} training timesteps: "
                         f"correlation {self.correlation:.3f}")
        lines.append("")
        if self.fragile:
            lines.append("fragile leaves:")
            lines += [f"  leaf {leaf}: {'; '.join(r)}" for leaf, r in sorted(self.fragile.items())]
        else:
            lines.append("fragile leaves: none")
        return lines

    def to_text(self) -> str:
        lines = [f"reward tree: {self.n_leaves} leaves, depth {self.depth}   [{self.header}]"]
        lines += ["rules:"] + ["  " + s for s in self.rules_text.splitlines()] + [""]
        lines += self._lines(md=False)
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines).rstrip()

    def to_markdown(self) -> str:
        lines = [f"### Reward tree: {self.n_leaves} leaves, depth {self.depth}", "", f"*{self.header}*", "",
                 "```text", self.rules_text, "```", ""]
        body = self._lines(md=True)
        # indented bullets: '  x' -> '  - x', top lines -> '- x' under their heading
        for line in body:
            if not line:
                lines.append("")
            elif line.startswith("    "):
                lines.append("    - " + line.strip())
            elif line.startswith("  "):
                lines.append("- " + line.strip())
            else:
                if lines and lines[-1].lstrip().startswith("- "):
                    lines.append("")  # end the list, or Markdown would continue its last item
                lines.append(line[0].upper() + line[1:])
        lines += ["", *[f"> note: {n}" for n in self.notes]]
        return "\n".join(lines).rstrip() + "\n"


def _names(names: list[str], code: Any) -> str:
    return ", ".join(code(n) for n in names) if names else "none"


def node_step_counts(source: ExplainSource) -> np.ndarray:
    """Training timesteps reaching each node (leaves from the provenance, summed upwards)."""
    tree = source.tree
    counts = np.zeros(tree.n_nodes, dtype=np.int64)
    visits = source.visits
    for node in range(tree.n_nodes):
        if tree.feature[node] < 0:
            counts[node] = sum(visits[int(tree.leaf_id[node])].values())
    for node in reversed(tree.preorder()):  # children before parents
        if tree.feature[node] >= 0:
            counts[node] = counts[tree.left[node]] + counts[tree.right[node]]
    return counts


def _oracle_features(task: str | None) -> list[str] | None:
    if task is None:
        return None
    from jetx.trainer.flight.oracles import ORACLE_FEATURES

    feats = ORACLE_FEATURES.get(task)
    return None if feats is None else list(feats)


def tree_summary(source: ExplainSource) -> TreeSummary:
    """Summarise the tree of a source."""
    tree = source.tree
    counts = node_step_counts(source)
    depth = np.zeros(tree.n_nodes, dtype=np.int64)
    splits: list[SplitUsage] = []
    for node in tree.preorder():
        if tree.feature[node] >= 0:
            depth[tree.left[node]] = depth[tree.right[node]] = depth[node] + 1
            splits.append(SplitUsage(
                node=int(node), depth=int(depth[node]), feature=tree.feature_names[tree.feature[node]],
                threshold=float(tree.threshold[node]), n_left=int(counts[tree.left[node]]),
                n_right=int(counts[tree.right[node]]),
            ))
    by_equation = fitted_rewards(tree) is None
    fragile = {leaf: r for leaf in tree.leaves() if (r := fragility(source.visits[leaf], by_equation))}
    corr, n_corr = None, 0
    if source.oracle is not None and source.has_data:
        mask = np.isin(source.traj, source.train_ids)
        pred, orc = source.rewards[mask], source.oracle[mask]
        n_corr = int(mask.sum())
        if n_corr > 1 and np.std(pred) > 0 and np.std(orc) > 0:
            corr = float(np.corrcoef(pred, orc)[0, 1])
    slopes: dict[str, list[tuple[int, SlopeTerm]]] = {}
    for leaf in tree.leaves():
        for term in slope_terms(tree, leaf):
            slopes.setdefault(term.feature, []).append((leaf, term))
    used = tree.used_features()
    loss = tree.fit_info.get("loss_01")
    return TreeSummary(
        n_leaves=tree.n_leaves, depth=tree.depth, rules_text=export_text(tree), splits=splits,
        feature_order=used + [f for f in slopes if f not in used], oracle_features=_oracle_features(source.task), task=source.task,
        n_train_traj=len(source.train_ids), n_train_steps=int(counts[0]), n_prefs=len(source.prefs),
        g_origin=source.g_origin, loss_01=float(loss) if isinstance(loss, (int, float)) else None,
        fragile=fragile, correlation=corr, n_corr_steps=n_corr if corr is not None else 0,
        header=source.header(), notes=list(source.notes), slopes=slopes,
    )
