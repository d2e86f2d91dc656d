"""How several experts' preferences on one run compare, the analysis behind `jetx experts` and the report's
experts section (paper, "Conclusions and Future Work": learn one reward tree per expert, then use the trees
to find biases, inconsistencies and trade-offs). It only reads the run store and fits trees in memory;
`compare_experts` returns an `ExpertsReport`, `format_report` its plain text.

Every answer is read as a verdict on an unordered pair {i, j} (i < j): **i** (p > 0.5 for i over j),
**j** (p < 0.5) or **same** (p = 0.5). For each expert (every annotator name in the store, the oracle
included, or the ones asked for):

* **agreement** with each other expert, over the pairs both answered: the share with the same verdict
  (``agreement``), and the share with the same direction among pairs both answered strictly
  (``strict_agreement``). An expert who answered a pair twice counts with their first answer.
* **tree agreement**: each expert's own reward tree, fitted on their answers alone with the paper's recipe
  (0-1 split, alpha 2.5e-3, at most 100 leaves, seed 0; the task's return sign), the recipe of `jetx
  train`'s default tree model (`jetx fit` defaults to jetx's recipe instead), and the share of every
  expert's strict answers whose direction each tree predicts (equal predicted returns count as wrong, as
  in the 0-1 loss). The diagonal is each tree's fit to its own expert.
* **consistency**: self-contradictions on *repeated* pairs (the same pair answered more than once, in
  either order, with different verdicts; the labelling app never asks twice, imported data may) and on
  *triangles*: among the expert's strict answers, every three trajectories answered pairwise
  i > j > k > i form an intransitive cycle; reported as cyclic triangles / strictly answered triangles.
* **temperature**: the maximum-likelihood Bradley-Terry beta of the expert's answers given their own
  tree's predicted returns G, P(a preferred to b) = 1 / (1 + exp((G_b - G_a) / beta)) (paper eq.
  bradley-terry), with ties as p = 0.5 soft labels (`jetx.trainer.reward.bradley_terry.fit_temperature`,
  searched over 1e-4 to 1e4 times the spread of the tree's returns). beta is in the tree's return units;
  ``beta_rel`` divides it by the standard deviation of the tree's returns over the run's trajectories, so
  experts compare. beta -> 0 (answers that the tree orders perfectly) is reported as 0, a maximum at the
  top of the range as infinity.
* **where the trees differ**: for each pair of experts with trees, the leaves (of either tree, with at
  least 2 % of the run's timesteps) where the two trees' per-timestep rewards differ most, both trees'
  rewards standardised over the run's timesteps (preferences fix a reward only up to scale and shift).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.loop.query import pair_key
from jetx.trainer.loop.store import RunStore
from jetx.trainer.reward.bradley_terry import fit_temperature

MIN_LEAF_SHARE = 0.02  # leaves with fewer timesteps than this share are too thin to call a difference
TOP_RULES = 3
TEMPERATURE_RANGE = (1e-4, 1e4)  # beta's search range, in units of the std of the tree's returns


def verdict(a: int, b: int, p: float) -> tuple[tuple[int, int], int]:
    """(unordered pair, verdict): +1 the smaller id is better, -1 the larger, 0 the same."""
    key = pair_key(a, b)
    q = p if int(a) == key[0] else 1.0 - p
    return key, (1 if q > 0.5 else -1 if q < 0.5 else 0)


def verdicts(a: Sequence[int], b: Sequence[int], p: Sequence[float]) -> dict[tuple[int, int], list[int]]:
    """Every answered pair's verdicts, in order of arrival (several if the pair was answered again)."""
    out: dict[tuple[int, int], list[int]] = {}
    for ai, bi, pi in zip(a, b, p):
        key, v = verdict(int(ai), int(bi), float(pi))
        out.setdefault(key, []).append(v)
    return out


@dataclass
class Agreement:
    """Two experts on the pairs both answered."""

    n_common: int
    n_same: int
    n_strict: int  # pairs both answered strictly
    n_strict_same: int

    @property
    def rate(self) -> float | None:
        return self.n_same / self.n_common if self.n_common else None

    @property
    def strict_rate(self) -> float | None:
        return self.n_strict_same / self.n_strict if self.n_strict else None


def agreement(vi: dict[tuple[int, int], list[int]], vj: dict[tuple[int, int], list[int]]) -> Agreement:
    """Agreement of two experts' verdicts (first answer per pair)."""
    common = sorted(set(vi) & set(vj))
    same = sum(vi[k][0] == vj[k][0] for k in common)
    strict = [k for k in common if vi[k][0] != 0 and vj[k][0] != 0]
    return Agreement(len(common), int(same), len(strict), int(sum(vi[k][0] == vj[k][0] for k in strict)))


@dataclass
class Consistency:
    """One expert's self-contradictions."""

    n_repeated: int  # pairs answered more than once
    n_repeat_contradictions: int  # ... whose verdicts differ
    n_triangles: int  # trajectory triples with all three pairs answered strictly
    n_cyclic: int  # ... that form a cycle

    @property
    def cyclic_rate(self) -> float | None:
        return self.n_cyclic / self.n_triangles if self.n_triangles else None


def consistency(v: dict[tuple[int, int], list[int]]) -> Consistency:
    """Repeated-pair contradictions and intransitive triangles of one expert's verdicts."""
    repeated = [k for k, vs in v.items() if len(vs) > 1]
    contra = sum(len(set(v[k])) > 1 for k in repeated)
    better: dict[tuple[int, int], bool] = {}  # (x, y) -> x preferred to y, strict first answers only
    adj: dict[int, set[int]] = {}
    for (i, j), vs in v.items():
        if vs[0] == 0:
            continue
        better[(i, j)] = vs[0] > 0
        better[(j, i)] = vs[0] < 0
        adj.setdefault(i, set()).add(j)
        adj.setdefault(j, set()).add(i)
    n_tri = n_cyc = 0
    for (i, j) in [k for k in better if k[0] < k[1]]:
        for k in adj[i] & adj[j]:
            if k <= j:
                continue  # each triangle once: i < j < k
            n_tri += 1
            # a cycle is i>j>k>i or its reverse: all three "first beats next" tests agree
            if better[(i, j)] == better[(j, k)] == better[(k, i)]:
                n_cyc += 1
    return Consistency(len(repeated), int(contra), n_tri, n_cyc)


def tree_agreement(returns: dict[int, float], v: dict[tuple[int, int], list[int]]) -> tuple[int, int]:
    """(strict answers, answers whose direction the predicted returns give) for one expert and one tree."""
    n = ok = 0
    for (i, j), vs in v.items():
        if vs[0] == 0 or i not in returns or j not in returns:
            continue
        n += 1
        d = returns[i] - returns[j]
        ok += (d > 0 and vs[0] > 0) or (d < 0 and vs[0] < 0)
    return n, int(ok)


@dataclass
class Temperature:
    """Bradley-Terry temperature of an expert's answers against their own tree."""

    beta: float | None  # tree return units; 0 for answers the tree orders perfectly; None: not defined
    beta_rel: float | None  # beta / std of the tree's returns over the run
    n: int
    note: str = ""


def expert_temperature(d: np.ndarray, p: np.ndarray, scale: float) -> Temperature:
    """The maximum-likelihood beta of labels p given the tree's return differences d = G_a - G_b, on
    `TEMPERATURE_RANGE` times `scale` (the std of the tree's returns; 1 when not positive)."""
    d = np.asarray(d, dtype=np.float64)
    n = int(len(d))
    if n == 0:
        return Temperature(None, None, 0, "no answers on trajectories the tree scores")
    scale = float(scale) if scale > 0 else 1.0
    fit = fit_temperature(d, p, scale * TEMPERATURE_RANGE[0], scale * TEMPERATURE_RANGE[1])
    if fit.beta is None:
        return Temperature(None, None, n, "the tree gives every answered pair equal returns")
    if fit.limit == "zero":
        return Temperature(0.0, 0.0, n, "every answer agrees with the tree: deterministic (beta -> 0)")
    if fit.limit == "infinity":
        return Temperature(math.inf, math.inf, n, "answers unrelated to the tree's returns (beta -> infinity)")
    return Temperature(fit.beta, fit.beta / scale, n)


@dataclass
class RuleDifference:
    """A leaf where two experts' trees disagree."""

    tree_of: str  # whose tree the leaf (rule) belongs to
    rule: str
    share: float  # share of the run's timesteps in the leaf
    reward_of: dict[str, float]  # standardised mean reward there under each expert's tree

    @property
    def gap(self) -> float:
        vals = list(self.reward_of.values())
        return float(vals[0] - vals[1])


@dataclass
class ExpertsReport:
    """Everything `jetx experts` prints (see the module docstring)."""

    run: str
    experts: list[str]
    n_answers: dict[str, int]
    n_strict: dict[str, int]
    agreement: dict[str, dict[str, Agreement]]
    tree_leaves: dict[str, int | None]
    tree_agreement: dict[str, dict[str, tuple[int, int]]]  # labels of -> tree of -> (n, agree)
    consistency: dict[str, Consistency]
    temperature: dict[str, Temperature]
    differences: dict[str, list[RuleDifference]]  # "alice vs bob" -> rules
    notes: list[str] = field(default_factory=list)
    trees: dict[str, Any] = field(default_factory=dict, repr=False)  # each expert's RewardTree

    def to_dict(self) -> dict[str, Any]:
        """Plain form (rates included; `jetx.jsonable.to_jsonable` makes it JSON)."""
        return {
            "run": self.run, "experts": self.experts, "n_answers": self.n_answers, "n_strict": self.n_strict,
            "agreement": {i: {j: {**asdict(a), "rate": a.rate, "strict_rate": a.strict_rate}
                              for j, a in row.items()} for i, row in self.agreement.items()},
            "tree_leaves": self.tree_leaves,
            "tree_agreement": {i: {j: {"n": n, "agree": k, "rate": (k / n if n else None)}
                                   for j, (n, k) in row.items()} for i, row in self.tree_agreement.items()},
            "consistency": {e: {**asdict(c), "cyclic_rate": c.cyclic_rate} for e, c in self.consistency.items()},
            "temperature": {e: asdict(t) for e, t in self.temperature.items()},
            "differences": {k: [{**asdict(r), "gap": r.gap} for r in rs] for k, rs in self.differences.items()},
            "notes": self.notes,
        }


def fit_expert_tree(X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray,
                    task: str | None) -> tuple[Any, list[str]]:
    """One expert's tree by the paper's recipe (`jetx train --model tree`) with the task's return sign;
    (tree, fit warnings)."""
    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree
    from jetx.trainer.reward.recipes import recipe_for, task_return_sign

    names = list(FEATURE_NAMES) if X.shape[1] == len(FEATURE_NAMES) else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TreeFitWarning)
        recipe = recipe_for("tree", return_sign=task_return_sign(task))
        tree = fit_reward_tree(X, traj, PreferencePairs(a, b, p), recipe, feature_names=names, rng=0)
    return tree, [str(w.message) for w in caught if issubclass(w.category, TreeFitWarning)]


def percent(rate: float | None) -> str:
    """A rate in [0, 1] as '42%'; '-' when it is undefined."""
    return "-" if rate is None else f"{100.0 * rate:.0f}%"


def compare_experts(run: str | Path, experts: Sequence[str] | None = None) -> ExpertsReport:
    """Compare the annotators of a run (all of them, or `experts`); JetxError for an unknown run or name."""
    with RunStore.open(run, readonly=True) as store:
        prefs = store.preferences()
        X, traj = store.features()
        task = store.config.get("task")
        run_dir = store.path.parent
    present = list(dict.fromkeys(prefs.annotator))
    if not present:
        raise JetxError(f"{run_dir}: the run has no preferences to compare")
    if experts:
        missing = [e for e in experts if e not in present]
        if missing:
            raise JetxError(f"{run_dir}: no answers by {', '.join(map(repr, missing))}; annotators here: "
                            f"{', '.join(present)}")
        names = list(dict.fromkeys(experts))
    else:
        names = present
    who = np.asarray(prefs.annotator, dtype=object)
    by: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    ver: dict[str, dict[tuple[int, int], list[int]]] = {}
    for e in names:
        m = who == e
        by[e] = (prefs.a[m], prefs.b[m], prefs.p[m])
        ver[e] = verdicts(*by[e])
    notes: list[str] = []
    trees: dict[str, Any] = {}
    rets: dict[str, dict[int, float]] = {}
    scale: dict[str, float] = {}
    for e in names:
        a, b, p = by[e]
        if not np.any(p != 0.5):
            notes.append(f"{e}: no strict answers, so no tree")
            continue
        tree, warns = fit_expert_tree(X, traj, a, b, p, task)
        notes += [f"{e}'s tree: {w}" for w in warns]
        trees[e] = tree
        ids, g = tree.returns(X, traj)
        rets[e] = {int(i): float(v) for i, v in zip(ids, g)}
        scale[e] = float(np.std(g)) if len(g) else 0.0

    agree = {i: {j: agreement(ver[i], ver[j]) for j in names if j != i} for i in names}
    tree_agree = {i: {j: tree_agreement(rets[j], ver[i]) for j in trees} for i in names}
    temps: dict[str, Temperature] = {}
    for e in names:
        if e not in trees:
            temps[e] = Temperature(None, None, 0, "no tree")
            continue
        a, b, p = by[e]
        r = rets[e]
        keep = np.array([int(x) in r and int(y) in r for x, y in zip(a, b)], dtype=bool)
        d = np.array([r[int(x)] - r[int(y)] for x, y in zip(a[keep], b[keep])])
        temps[e] = expert_temperature(d, p[keep], scale[e])
    diffs: dict[str, list[RuleDifference]] = {}
    tree_names = [e for e in names if e in trees]
    for k, i in enumerate(tree_names):
        for j in tree_names[k + 1:]:
            diffs[f"{i} vs {j}"] = rule_differences(trees[i], trees[j], i, j, X)
    return ExpertsReport(
        run=str(run_dir), experts=names, n_answers={e: int(len(by[e][0])) for e in names},
        n_strict={e: int(np.sum(by[e][2] != 0.5)) for e in names}, agreement=agree,
        tree_leaves={e: (int(trees[e].n_leaves) if e in trees else None) for e in names},
        tree_agreement=tree_agree, consistency={e: consistency(ver[e]) for e in names}, temperature=temps,
        differences=diffs, notes=notes, trees=trees)


def _z(x: np.ndarray) -> np.ndarray:
    s = float(np.std(x))
    return (x - float(np.mean(x))) / s if s > 0 else np.zeros_like(x)


def rule_differences(ti: Any, tj: Any, ni: str, nj: str, X: np.ndarray, top: int = TOP_RULES) -> list[RuleDifference]:
    """The leaves of either tree where the two trees' standardised rewards differ most."""
    if X.shape[0] == 0:
        return []
    zi, zj = _z(np.asarray(ti.predict(X), dtype=np.float64)), _z(np.asarray(tj.predict(X), dtype=np.float64))
    out: list[RuleDifference] = []
    for tree, owner in ((ti, ni), (tj, nj)):
        if tree.n_leaves < 2:
            continue
        leaves = np.asarray(tree.apply(X))
        for leaf in range(1, tree.n_leaves + 1):
            m = leaves == leaf
            share = float(m.mean())
            if share < MIN_LEAF_SHARE:
                continue
            rule = " and ".join(str(c) for c in tree.simplified_rule(leaf)) or "(all)"
            out.append(RuleDifference(owner, rule, share, {ni: float(zi[m].mean()), nj: float(zj[m].mean())}))
    out.sort(key=lambda r: -abs(r.gap))
    seen: set[str] = set()
    unique = []
    for r in out:  # the same region can be a leaf of both trees
        if r.rule not in seen:
            seen.add(r.rule)
            unique.append(r)
    return unique[:top]


# -- output ------------------------------------------------------------------------------------------


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [fmt.format(*header), fmt.format(*["-" * w for w in widths])] + [fmt.format(*r) for r in rows]


def format_report(rep: ExpertsReport) -> str:
    """The plain-text report `jetx experts` prints."""
    e = rep.experts
    lines = [f"{rep.run}: {len(e)} expert{'s' if len(e) != 1 else ''}"]
    lines += _table(["expert", "answers", "strict", "tree leaves"],
                    [[x, str(rep.n_answers[x]), str(rep.n_strict[x]), str(rep.tree_leaves[x] or "-")] for x in e])
    if len(e) > 1:
        lines += ["", "agreement on pairs both answered (same verdict; same direction when both strict):"]
        rows = []
        for k, i in enumerate(e):
            for j in e[k + 1:]:
                a = rep.agreement[i][j]
                rows.append([f"{i} / {j}", str(a.n_common), percent(a.rate), str(a.n_strict), percent(a.strict_rate)])
        lines += _table(["experts", "common", "agree", "both strict", "agree"], rows)
    trees = [x for x in e if rep.tree_leaves[x] is not None]
    if trees:
        lines += ["", "each expert's strict answers predicted by each tree (rows: answers, columns: tree of):"]
        rows = []
        for i in e:
            cells = []
            for j in trees:
                n, k = rep.tree_agreement[i][j]
                cells.append(f"{percent(k / n if n else None)} of {n}")
            rows.append([i] + cells)
        lines += _table(["answers"] + trees, rows)
    lines += ["", "consistency and temperature:"]
    rows = []
    for x in e:
        c, t = rep.consistency[x], rep.temperature[x]
        beta = "-" if t.beta is None else ("inf" if math.isinf(t.beta) else f"{t.beta:.3g}")
        rel = "-" if t.beta_rel is None else ("inf" if math.isinf(t.beta_rel) else f"{t.beta_rel:.3g}")
        rows.append([x, f"{c.n_repeat_contradictions} of {c.n_repeated}", f"{c.n_cyclic} of {c.n_triangles}",
                     beta, rel, t.note])
    lines += _table(["expert", "repeats contradicted", "cyclic triangles", "beta", "beta/std(G)", ""], rows)
    for key, rules in rep.differences.items():
        if not rules:
            continue
        lines += ["", f"where the trees differ most ({key}; rewards in standard units over the run's timesteps):"]
        for r in rules:
            vals = ", ".join(f"{n} {v:+.2f}" for n, v in r.reward_of.items())
            lines.append(f"  [{r.tree_of}'s leaf, {100 * r.share:.0f}% of timesteps] {r.rule}: {vals}")
    if rep.notes:
        lines += [""] + [f"note: {n}" for n in rep.notes]
    return "\n".join(lines)
