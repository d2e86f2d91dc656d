"""Which pairs to ask next: pair-selection strategies behind one interface.

The online loop (`jetx train --query NAME`), labelling sessions (`jetx label --query NAME`) and
`jetx query` (logged flights, no simulator) all ask a `PairStrategy` for the next `n` pairs out of a set
of candidate pairs, given what has been answered so far (`QueryData`) and a random generator passed in.
Every strategy returns distinct candidate pairs that nobody has answered (in either order), as
`Query(a, b, score, reason)` in the order they should be asked, and is a pure function of its inputs and
the generator's state (same seed, same pairs).

Strategies (`STRATEGIES`), what each looks at and what one call costs (M candidate pairs, K answered
preferences, N trajectories, n pairs asked for):

* ``random`` (the paper's protocol): pairs drawn uniformly without replacement from the candidates
  (``rng.choice(M, n, replace=False)``, the same draw the online loop has always made). Looks at nothing;
  O(n).
* ``disagreement``: fits `MEMBERS` reward trees to bootstrap resamples of the answered preferences
  (K drawn with replacement; each member's fit seeded from `rng`) and asks the pairs whose predicted
  order the members split over most evenly; among equal splits, the smallest mean return difference in
  units of its spread over members. Looks at the preferences and the trees' predicted returns of every
  trajectory (including ones nobody compared). Costs `MEMBERS` tree fits plus O(M x MEMBERS): 2.2 s of
  CPU for 10 pairs at the paper's scale, 200 trajectories and 1000 preferences (docs/results.md).
* ``structure``: looks at the current tree, its leaves and thresholds, and at the preference graph.
  First, pairs that join two components of the graph (a trajectory in no preference counts as a component
  of its own): without a preference between two components their return estimates have no common scale.
  Then the pairs the tree can tell apart least: its Bradley-Terry probability that a is preferred (its
  predicted returns, with the temperature that best explains the answers so far, at least 0.05 times the
  spread of their return differences) nearest 1/2, i.e. the
  largest answer variance w = p (1 - p); an answer either way then moves the tree (a leaf reward, a
  threshold, or a split it lacks). Among pairs equally uncertain to within `TIE_BREAK` of w, the one whose
  answer says most about the leaf rewards and threshold positions that few answers have pinned down: each
  trajectory is described by its timesteps in every leaf and in a band on either side of every threshold
  (the `BAND` share of the split node's timesteps nearest the threshold on that side), and a pair with
  count difference z scores z^T A^-1 z, A = lambda I + sum over answered preferences of w_k z_k z_k^T (high
  for a pair contrasting a fragile leaf or a loose threshold). The score is w + TIE_BREAK v / (1 + v),
  v = z^T A^-1 z. Pairs are picked one at a time, updating the components and A (Sherman-Morrison) after each, so a
  batch does not ask the same thing twice. Costs one tree fit when the caller has no current tree (the
  online loop and labelling sessions pass theirs), plus O(M C + C^3 + n M C) for C leaves and bands
  (C <= 3 x leaves): 0.9 s of CPU for 10 pairs at the paper's scale, fit included.

* ``mixed``: ``structure`` for each pair with probability 1/2, uniform random pairs for the others (one
  binomial draw per call). Active strategies ask about flights the tree scores alike and seldom set a good
  flight against a poor one; the random half keeps those coarse comparisons. Costs ``structure``'s call
  when it asks any pair, O(n) otherwise.

Until some preference is strict (none answered yet, or ties only) no tree can be fitted, and the two
model-based strategies ask `coverage` pairs instead: pairs of trajectories no preference has compared,
at random, so the first round touches as many trajectories as possible.

The two model-based strategies also avoid putting one trajectory in many pairs of a batch: a
trajectory appears at most ceil(2 n / N) + 1 times while other candidates remain (N = trajectories
among the candidates), so with candidates that all share one trajectory (the online loop's new flight
against earlier ones) this is just the ranking.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.reward.bradley_terry import component_labels, fit_temperature
from jetx.trainer.reward.recipes import TreeRecipe, recipe_for

MEMBERS = 5  # bootstrap trees of `disagreement`
BAND = 0.1  # `structure`: share of a split node's timesteps, on each side, that make a threshold band
RIDGE = 1.0  # `structure`: lambda of A = lambda I + ..., in squared timestep counts
TIE_BREAK = 0.01  # `structure`: weight of the leaf-and-threshold information beside the answer variance
TEMPERATURE_RANGE = (0.05, 10.0)  # `structure`: beta's range, in units of the answered return differences' spread


@dataclass
class QueryData:
    """What a strategy may look at: trajectories, the answered preferences and the current tree.

    Attributes:
        X: [n_steps, F] features of every trajectory that may be asked about, trajectories concatenated
            (rows of one trajectory contiguous), as in docs/architecture.md.
        traj: [n_steps] trajectory id of each row.
        a, b, p: the answered preferences, p = P(a preferred to b) (may be empty).
        feature_names: the F names.
        fit: the recipe of any tree a strategy fits (`jetx.trainer.reward.recipes`; default jetx's).
        tree: the current reward tree fitted on (a, b, p), if the caller has one (`structure` then uses
            it instead of fitting its own); None otherwise.
    """

    X: np.ndarray
    traj: np.ndarray
    a: np.ndarray
    b: np.ndarray
    p: np.ndarray
    feature_names: Sequence[str]
    fit: TreeRecipe = field(default_factory=recipe_for)
    tree: Any = None

    def __post_init__(self) -> None:
        self.X = np.asarray(self.X, dtype=np.float64)
        self.traj = np.asarray(self.traj, dtype=np.int64)
        self.a = np.asarray(self.a, dtype=np.int64).reshape(-1)
        self.b = np.asarray(self.b, dtype=np.int64).reshape(-1)
        self.p = np.asarray(self.p, dtype=np.float64).reshape(-1)
        if not self.a.shape == self.b.shape == self.p.shape:
            raise JetxError("answered preferences a, b, p must have equal lengths")

    @property
    def ids(self) -> np.ndarray:
        """Sorted ids of the trajectories in X."""
        return np.unique(self.traj)

    @property
    def n_strict(self) -> int:
        """Answered preferences that are not ties (p != 0.5): what a tree fit learns an order from."""
        return int(np.sum(self.p != 0.5))

    def answered(self) -> set[tuple[int, int]]:
        """Unordered answered pairs (`pair_key`)."""
        return {pair_key(x, y) for x, y in zip(self.a.tolist(), self.b.tolist())}


@dataclass(frozen=True)
class Query:
    """One pair to ask: trajectories `a` and `b`, the strategy's score (higher = asked sooner) and why."""

    a: int
    b: int
    score: float
    reason: str


class PairStrategy(Protocol):
    """What every pair-selection strategy provides."""

    name: str
    summary: str  # one line: what it looks at and its cost per query

    def select(self, data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator) -> list[Query]:
        """Up to n of `candidates` ([M, 2] int, distinct and unanswered), best first."""
        ...


# --------------------------------------------------------------------------------------------------
# candidates and selection
# --------------------------------------------------------------------------------------------------


def pair_key(a: int, b: int) -> tuple[int, int]:
    """The unordered identity of a pair of trajectories: (smaller id, larger id)."""
    a, b = int(a), int(b)
    return (a, b) if a < b else (b, a)


def candidate_pairs(ids: Sequence[int], answered: set[tuple[int, int]] = frozenset()) -> np.ndarray:
    """Every unordered pair (i, j), i < j, of `ids` not in `answered`, in lexicographic order: [M, 2]."""
    ids_arr = np.unique(np.asarray(ids, dtype=np.int64))
    ii, jj = np.triu_indices(len(ids_arr), k=1)
    pairs = np.stack([ids_arr[ii], ids_arr[jj]], axis=1).reshape(-1, 2)
    if answered and len(pairs):
        pairs = pairs[~np.isin(_pair_codes(pairs), _pair_codes(np.array(sorted(answered), dtype=np.int64)))]
    return pairs


def _pair_codes(pairs: np.ndarray) -> np.ndarray:
    """One integer per unordered pair of non-negative ids (a bijection on pairs of ids below 2**31)."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    hi = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    return (hi << 31) | lo


def partner_candidates(new_id: int, earlier: int) -> np.ndarray:
    """The online loop's candidates: (new_id, j) for j = 0 .. earlier - 1, in that order: [earlier, 2]."""
    j = np.arange(int(earlier), dtype=np.int64)
    return np.stack([np.full_like(j, int(new_id)), j], axis=1)


def get_strategy(name: str) -> PairStrategy:
    """The strategy called `name`; JetxError listing the strategies for an unknown one."""
    if name not in _REGISTRY:
        raise JetxError(f"unknown query strategy {name!r}; strategies are: {', '.join(STRATEGIES)}")
    return _REGISTRY[name]


def check_strategy(name: str) -> str:
    """`name` if it is a strategy (JetxError otherwise)."""
    get_strategy(name)
    return name


def select_pairs(strategy: str | PairStrategy, data: QueryData, n: int, rng: np.random.Generator,
                 candidates: np.ndarray | None = None) -> list[Query]:
    """The next `n` pairs to ask (fewer when fewer candidates remain), best first.

    Args:
        strategy: a name from STRATEGIES, or a strategy object.
        data: trajectories, answered preferences and the current tree.
        n: how many pairs; must be >= 1 (n = 0 returns [] without touching `rng`).
        rng: the only source of randomness.
        candidates: [M, 2] pairs to choose from (default: every unanswered pair of trajectories in
            data.X). Pairs answered in either order, self-pairs and repeats are dropped, order kept.
    """
    strat = get_strategy(strategy) if isinstance(strategy, str) else strategy
    if int(n) != n or n < 0:
        raise JetxError(f"the number of pairs must be a positive integer, got {n}")
    if n == 0:
        return []
    answered = data.answered()
    if candidates is None:
        cand = candidate_pairs(data.ids, answered)
    else:
        cand = _clean_candidates(np.asarray(candidates, dtype=np.int64).reshape(-1, 2), answered)
    if len(cand) == 0:
        return []
    return strat.select(data, cand, min(int(n), len(cand)), rng)


def _clean_candidates(cand: np.ndarray, answered: set[tuple[int, int]]) -> np.ndarray:
    """`cand` without self-pairs, pairs in `answered` (either order) and repeats (first kept), in order."""
    codes = _pair_codes(cand)
    keep = cand[:, 0] != cand[:, 1]
    if answered:
        keep &= ~np.isin(codes, _pair_codes(np.array(sorted(answered), dtype=np.int64)))
    _, first = np.unique(codes, return_index=True)
    once = np.zeros(len(cand), dtype=bool)
    once[first] = True
    return cand[keep & once]


def _pick_spread(order: np.ndarray, cand: np.ndarray, n: int) -> np.ndarray:
    """The first n of `order` (indices into cand), letting one trajectory appear at most
    ceil(2 n / N) + 1 times while other candidates remain; the rest filled in order."""
    n_traj = len(np.unique(cand))
    cap = math.ceil(2 * n / max(n_traj, 1)) + 1
    uses: dict[int, int] = {}
    chosen: list[int] = []
    skipped: list[int] = []
    for k in order.tolist():
        if len(chosen) == n:
            break
        x, y = int(cand[k, 0]), int(cand[k, 1])
        if uses.get(x, 0) >= cap or uses.get(y, 0) >= cap:
            skipped.append(k)
            continue
        chosen.append(k)
        uses[x] = uses.get(x, 0) + 1
        uses[y] = uses.get(y, 0) + 1
    chosen += skipped[: n - len(chosen)]
    return np.asarray(chosen, dtype=np.int64)


# --------------------------------------------------------------------------------------------------
# random and coverage
# --------------------------------------------------------------------------------------------------


class RandomPairs:
    """Uniform pairs without replacement: the paper's protocol."""

    name = "random"
    summary = "uniform without replacement over the candidates; looks at nothing; O(n)"

    def select(self, data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator) -> list[Query]:
        idx = rng.choice(len(candidates), size=n, replace=False)
        return [Query(int(candidates[k, 0]), int(candidates[k, 1]), 0.0, "drawn uniformly at random")
                for k in idx]


def coverage_pairs(data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator,
                   why: str) -> list[Query]:
    """Pairs that involve as many trajectories in no answered preference as possible, at random.

    Score: the number of the pair's trajectories that no preference has compared yet (2, 1, 0); ties in
    random order. `why` opens each reason (what the caller lacks).
    """
    seen = set(data.a.tolist()) | set(data.b.tolist())
    fresh = np.array([(int(x) not in seen) + (int(y) not in seen) for x, y in candidates], dtype=np.float64)
    perm = rng.permutation(len(candidates))
    order = perm[np.argsort(-fresh[perm], kind="stable")]
    out: list[Query] = []
    used: set[int] = set()
    pool = list(order.tolist())
    while len(out) < n and pool:
        # prefer pairs of trajectories not yet used in this batch either
        best = next((k for k in pool if int(candidates[k, 0]) not in used and int(candidates[k, 1]) not in used
                     and fresh[k] == fresh[pool[0]]), pool[0])
        pool.remove(best)
        x, y = int(candidates[best, 0]), int(candidates[best, 1])
        used.update((x, y))
        k_new = int(fresh[best])
        what = {2: "two trajectories no preference has compared", 1: "a trajectory no preference has compared",
                0: "trajectories already compared"}[k_new]
        out.append(Query(x, y, float(k_new), f"{why}: {what}"))
    return out


# --------------------------------------------------------------------------------------------------
# disagreement over bootstrap trees
# --------------------------------------------------------------------------------------------------


def fit_tree(data: QueryData, a: np.ndarray, b: np.ndarray, p: np.ndarray, rng: np.random.Generator) -> Any:
    """A reward tree on the given preferences with the data.fit recipe (fit notes silenced)."""
    from jetx.trainer.reward.fit import PreferencePairs, TreeFitWarning, fit_reward_tree

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TreeFitWarning)
        return fit_reward_tree(data.X, data.traj, PreferencePairs(a, b, p), data.fit,
                               feature_names=list(data.feature_names), rng=rng)


def _returns_lookup(tree: Any, data: QueryData) -> tuple[np.ndarray, np.ndarray]:
    """(sorted ids, predicted return of each) of every trajectory in data.X."""
    return tree.returns(data.X, data.traj)


def _pair_values(ids: np.ndarray, values: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos_a = np.searchsorted(ids, cand[:, 0])
    pos_b = np.searchsorted(ids, cand[:, 1])
    return values[..., pos_a], values[..., pos_b]


class BootstrapDisagreement:
    """Pairs over which trees fitted to bootstrap resamples of the preferences disagree most."""

    name = "disagreement"
    summary = (f"{MEMBERS} trees on bootstrap resamples of the answers; pairs whose predicted order they split "
               f"over most evenly; {MEMBERS} tree fits + O(M) per query")

    def __init__(self, members: int = MEMBERS) -> None:
        self.members = int(members)

    def select(self, data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator) -> list[Query]:
        strict = np.flatnonzero(data.p != 0.5)
        if len(strict) == 0:
            return coverage_pairs(data, candidates, n, rng, "no strict preference to fit trees to yet")
        K = len(data.a)
        diffs = []
        for _ in range(self.members):
            idx = rng.integers(0, K, K)
            if not np.any(data.p[idx] != 0.5):  # a resample of ties only: keep one strict answer
                idx[0] = strict[rng.integers(0, len(strict))]
            seed = np.random.default_rng(rng.integers(0, 2**63))
            tree = fit_tree(data, data.a[idx], data.b[idx], data.p[idx], seed)
            ids, rets = _returns_lookup(tree, data)
            ga, gb = _pair_values(ids, rets, candidates)
            diffs.append(ga - gb)
        D = np.stack(diffs)  # [members, M]
        scale = np.max(np.abs(D), axis=1, keepdims=True)
        tol = 1e-9 * np.where(scale > 0, scale, 1.0)
        pref_a = (D > tol).sum(0)
        pref_b = (D < -tol).sum(0)
        split = np.minimum(pref_a, pref_b) + 0.5 * (self.members - pref_a - pref_b)  # ties count half
        disagreement = split / (self.members / 2.0)  # 1 = evenly split, 0 = unanimous
        mean, std = D.mean(0), D.std(0)
        margin = np.abs(mean) / np.where(std > 0, std, 1.0) + np.where(std > 0, 0.0, 1e6 * (np.abs(mean) > 0))
        perm = rng.permutation(len(candidates))
        order = perm[np.lexsort((margin[perm], -disagreement[perm]))]
        chosen = _pick_spread(order, candidates, n)
        out = []
        for k in chosen:
            x, y = int(candidates[k, 0]), int(candidates[k, 1])
            ties = self.members - pref_a[k] - pref_b[k]
            why = (f"{pref_a[k]} of {self.members} bootstrap trees prefer {x}, {pref_b[k]} prefer {y}"
                   + (f", {ties} score them equal" if ties else "")
                   + f"; mean return difference {mean[k]:+.3g} (spread {std[k]:.3g})")
            out.append(Query(x, y, float(disagreement[k]), why))
        return out


# --------------------------------------------------------------------------------------------------
# structure: leaves, threshold bands and graph components
# --------------------------------------------------------------------------------------------------


@dataclass
class Columns:
    """The `structure` strategy's description of trajectories: timestep counts per column.

    Attributes:
        Z: [N, C] counts, row = trajectory (in `ids` order), column = a leaf or a threshold band.
        ids: the N trajectory ids.
        labels: C short descriptions ('leaf 3', 'just below dist < 20.3', ...).
    """

    Z: np.ndarray
    ids: np.ndarray
    labels: list[str]


def tree_columns(tree: Any, X: np.ndarray, traj: np.ndarray, band: float = BAND) -> Columns:
    """Per-trajectory timestep counts in every leaf and in the two bands around every split threshold.

    The band below a split (node v: feature f < t) holds the ceil(band x n_below) timesteps reaching v
    with x_f < t nearest to t (and any as near as the farthest of them), the band above likewise on
    x_f >= t; all timesteps in X count, whether the tree was fitted on them or not.
    """
    from jetx.trainer.reward.tree import format_threshold

    ids, row_of = np.unique(traj, return_inverse=True)
    N = len(ids)
    leaf_nodes = tree.apply_nodes(X)
    leaf_number = tree.leaf_id[leaf_nodes]
    cols: list[np.ndarray] = []
    labels: list[str] = []
    for leaf in range(1, tree.n_leaves + 1):
        cols.append(np.bincount(row_of[leaf_number == leaf], minlength=N).astype(np.float64))
        labels.append(f"leaf {leaf}")
    internal = np.flatnonzero(tree.feature >= 0)
    if len(internal):
        # reach[leaf node, internal node]: whether the leaf lies below that node
        below = {int(v): set() for v in internal}
        for node in np.flatnonzero(tree.feature < 0):
            for anc in tree.path(int(node))[:-1]:
                below[anc].add(int(node))
        for v in internal:
            rows = np.flatnonzero(np.isin(leaf_nodes, list(below[int(v)])))
            f, t = int(tree.feature[v]), float(tree.threshold[v])
            x = X[rows, f]
            name = tree.feature_names[f]
            for side, mask in (("just below", x < t), ("just above", x >= t)):
                r = rows[mask]
                if len(r) == 0:
                    cols.append(np.zeros(N))
                else:
                    k = max(1, math.ceil(band * len(r)))
                    dist = np.abs(X[r, f] - t)
                    near = r[dist <= np.partition(dist, k - 1)[k - 1]]  # ties at the cut all count
                    cols.append(np.bincount(row_of[near], minlength=N).astype(np.float64))
                labels.append(f"{side} {name} < {format_threshold(t)}")
    Z = np.stack(cols, axis=1) if cols else np.zeros((N, 0))
    return Columns(Z, ids, labels)


def _answer_temperature(dG: np.ndarray, p: np.ndarray) -> float:
    """The Bradley-Terry temperature that best explains answers p given the tree's return differences dG.

    The maximum-likelihood beta (`jetx.trainer.reward.bradley_terry.fit_temperature`) on `TEMPERATURE_RANGE`
    times the spread of dG (its std; else max |dG|; else 1): the floor keeps a tree that orders every answer
    as given (likelihood maximal as beta -> 0) from calling every other pair certain. The floor also where
    the answers do not fix beta (every dG = 0).
    """
    s = float(np.std(dG)) or float(np.max(np.abs(dG))) or 1.0
    lo, hi = s * TEMPERATURE_RANGE[0], s * TEMPERATURE_RANGE[1]
    beta = fit_temperature(dG, p, lo, hi).beta
    return lo if beta is None else beta


class StructurePairs:
    """Pairs joining graph components, then those the tree tells apart least, then fragile leaves and loose
    thresholds (see the module docstring)."""

    name = "structure"
    summary = ("the preference graph's components, then the pairs the current tree can tell apart least, then its "
               "least-contrasted leaves and thresholds; one tree fit (if none given) + O(M C + C^3 + n M C)")

    def select(self, data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator) -> list[Query]:
        if data.n_strict == 0:
            return coverage_pairs(data, candidates, n, rng, "no strict preference to fit a tree to yet")
        tree = data.tree
        if tree is None:
            tree = fit_tree(data, data.a, data.b, data.p, np.random.default_rng(rng.integers(0, 2**63)))
        cols = tree_columns(tree, data.X, data.traj)
        Z, ids = cols.Z, cols.ids
        ret_ids, rets = _returns_lookup(tree, data)
        G = rets[np.searchsorted(ret_ids, ids)]
        # answered preferences (between trajectories in X): their weights under the tree's Bradley-Terry model
        known = np.isin(data.a, ids) & np.isin(data.b, ids)
        ra, rb = np.searchsorted(ids, data.a[known]), np.searchsorted(ids, data.b[known])
        dG_ans = G[ra] - G[rb]
        beta = _answer_temperature(dG_ans, data.p[known]) if len(ra) else 1.0
        Za = Z[ra] - Z[rb]
        A = RIDGE * np.eye(Z.shape[1]) + (Za * _bernoulli_var(dG_ans / beta)[:, None]).T @ Za
        ca, cb = np.searchsorted(ids, candidates[:, 0]), np.searchsorted(ids, candidates[:, 1])
        Zc = Z[ca] - Z[cb]  # [M, C]
        logit = (G[ca] - G[cb]) / beta
        w = _bernoulli_var(logit)  # answer variance: 1/4 when the tree cannot tell the pair apart
        V = Zc @ np.linalg.inv(A)  # row m: A^-1 z_m (A is symmetric)
        var = np.einsum("mc,mc->m", V, Zc)
        label = component_labels(len(ids), ra, rb)
        perm = rng.permutation(len(candidates))
        avail = np.ones(len(candidates), dtype=bool)
        uses = np.zeros(len(ids), dtype=np.int64)
        cap = math.ceil(2 * n / max(len(np.unique(candidates)), 1)) + 1
        out: list[Query] = []
        for _ in range(n):
            bridge = label[ca] != label[cb]
            ok = avail & (uses[ca] < cap) & (uses[cb] < cap)
            idx = perm[(ok if ok.any() else avail)[perm]]
            v = np.maximum(var[idx], 0.0)
            score = w[idx] + TIE_BREAK * v / (1.0 + v)
            k = int(idx[np.lexsort((-score, ~bridge[idx]))[0]])
            x, y = int(candidates[k, 0]), int(candidates[k, 1])
            sizes = np.bincount(label)
            why = self._reason(x, y, bool(bridge[k]), int(sizes[label[ca[k]]]), int(sizes[label[cb[k]]]),
                               Zc[k], V[k], cols.labels, float(var[k]), float(logit[k]))
            v_k = max(float(var[k]), 0.0)
            out.append(Query(x, y, float(bridge[k]) + float(w[k]) + TIE_BREAK * v_k / (1.0 + v_k), why))
            avail[k] = False
            uses[ca[k]] += 1
            uses[cb[k]] += 1
            # the answer to pair k joins its two components and adds w_k z_k z_k^T to A
            label[label == label[cb[k]]] = label[ca[k]]
            if w[k] > 0 and var[k] > 0:
                u = V[k].copy()
                denom = 1.0 / w[k] + var[k]
                proj = Zc @ u  # z_m^T A^-1 z_k for every candidate m
                var = var - proj**2 / denom
                V = V - np.outer(proj, u) / denom
        return out

    @staticmethod
    def _reason(x: int, y: int, bridge: bool, size_x: int, size_y: int, z: np.ndarray, v: np.ndarray,
                labels: list[str], var: float, logit: float) -> str:
        def comp(t: int, s: int) -> str:
            return f"{t} (in no preference yet)" if s == 1 else f"{t} (in a component of {s})"

        parts = []
        if bridge:
            parts.append(f"joins two components of the preference graph, {comp(x, size_x)} and {comp(y, size_y)}")
        parts.append(f"the tree gives P({x} preferred) {1.0 / (1.0 + math.exp(-_clip(logit))):.2f}")
        share = z * v
        if len(share) and var > 0:
            j = int(np.argmax(share))
            parts.append(f"contrasts {labels[j]} ({z[j]:+.0f} timesteps, {share[j] / var:.0%} of what the answers "
                         "leave open about the pair)")
        return "; ".join(parts)


def _clip(x: float) -> float:
    return max(-50.0, min(50.0, x))


def _bernoulli_var(z: np.ndarray) -> np.ndarray:
    """p (1 - p) of p = sigmoid(z), computed stably."""
    z = np.clip(z, -50.0, 50.0)
    e = np.exp(-np.abs(z))
    return e / (1.0 + e) ** 2


# --------------------------------------------------------------------------------------------------
# mixed: an active strategy for some pairs, random for the rest
# --------------------------------------------------------------------------------------------------


class MixedPairs:
    """`structure` for each pair with probability 1 - `random_share`, uniform random pairs for the rest.

    Active strategies ask about flights the tree scores alike, so on their own they seldom set a good flight
    against a poor one (in the online study, pairs 1.7-8x closer in oracle return than random ones, and a
    third fewer with one of the run's worst flights); the random share keeps those coarse comparisons,
    which anchor the reward's scale where the planner needs it most.
    """

    name = "mixed"
    summary = ("structure for half the pairs (a binomial draw), uniform random pairs for the rest; "
               "structure's cost when it asks any pair, O(n) otherwise")

    def __init__(self, active: PairStrategy | None = None, random_share: float = 0.5) -> None:
        if not 0.0 <= random_share <= 1.0:
            raise ValueError(f"random_share must be in [0, 1], got {random_share}")
        self.active = active if active is not None else StructurePairs()
        self.random_share = random_share

    def select(self, data: QueryData, candidates: np.ndarray, n: int, rng: np.random.Generator) -> list[Query]:
        # one binomial draw per call, so the online loop's one or two pairs per episode still mix over a run
        n_random = int(rng.binomial(n, self.random_share))
        chosen = self.active.select(data, candidates, n - n_random, rng) if n > n_random else []
        if n_random == 0:
            return chosen
        taken = np.array([(q.a, q.b) for q in chosen], dtype=np.int64).reshape(-1, 2)
        rest = candidates[~np.isin(_pair_codes(candidates), _pair_codes(taken))]
        drawn = RandomPairs().select(data, rest, min(n_random, len(rest)), rng)
        return chosen + [Query(q.a, q.b, q.score, f"drawn uniformly at random (the random share of "
                                                  f"{self.name})") for q in drawn]


_REGISTRY: dict[str, PairStrategy] = {s.name: s for s in (RandomPairs(), BootstrapDisagreement(), StructurePairs(),
                                                           MixedPairs())}
STRATEGIES: tuple[str, ...] = tuple(_REGISTRY)
