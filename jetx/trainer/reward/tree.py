"""The reward tree as data: flat node arrays, vectorised lookup, rules and a versioned JSON form.

Like scikit-learn's `Tree`, a fitted reward tree is a handful of parallel arrays indexed by node id
(node 0 is the root). Growing and pruning live in `jetx.trainer.reward.fit`, the torch lookup in
`jetx.trainer.reward.tree_torch`; text and diagram exporters,
explanations and viewers only read these arrays. Lookup (`apply`, `predict`) works on numpy arrays and on
torch tensors of any batch shape, with one vectorised step per tree level and no Python loop over rows,
because the PETS planner scores thousands of predicted transitions per decision.

**Leaf rewards** are constants (the paper's) or, in trees of jetx's own recipe, may be linear in a few
features of the leaf: ``reward = value + sum_j slope_j * (clip(x[f_j], low_j, high_j) - centre_j)``, printed
in one line as ``reward = 2.1 - 0.03 x dist`` (intercept ``value - sum_j slope_j * centre_j``). ``value`` is
then the leaf's mean training reward (so colour scales and orderings of leaves stay meaningful),
``centre_j`` the mean of the feature over the leaf's training timesteps and [low_j, high_j] its training
range in the leaf: the reward never extrapolates beyond what the leaf was fitted on.

JSON schema (`"schema": "jetx.reward_tree"`, `"version": 2`; version 1, without "linear", still loads)::

    {
      "schema": "jetx.reward_tree", "version": 2,
      "feature_names": [str, ...],               # F names; node features index into this list
      "nodes": {                                 # parallel lists, one entry per node, node 0 = root
        "feature":   [int, ...],                 # split feature index, -1 for leaves
        "threshold": [float, ...],               # rule x[feature] < threshold goes left (NaN for leaves)
        "left":      [int, ...], "right": [int, ...],   # child node ids, -1 for leaves
        "value":     [float, ...],               # reward; for an internal node, the reward of its merged leaf
        "leaf_id":   [int, ...]                  # leaf number 1..L (depth first, left first), 0 internal
      },
      "linear": {                                # only when some leaf is linear; per node, K slots each:
        "feature": [[int, ...], ...],            # slope features, -1 for unused slots (all of them for
        "slope": [[float, ...], ...],            #   constant leaves and internal nodes)
        "centre": [[...]], "low": [[...]], "high": [[...]]
      },
      "provenance": {                            # per leaf number (as a string key):
        "13": {"traj": [int, ...], "n_steps": [int, ...], "g": [float, ...]}
      },                                         # trajectories visiting the leaf, their timesteps in it, their g
      "fit_info": {...}                          # free-form JSON: g per trajectory, losses, history, timings
    }

Floats are written with Python's shortest round-trip repr, so `from_json(to_json())` is exact.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.fs import write_text_atomic
from jetx.jsonable import to_jsonable
from jetx.limits import check_feature_name
from jetx.trainer.reward.tree_torch import TorchLookup

SCHEMA = "jetx.reward_tree"
SCHEMA_VERSION = 2
MAX_JSON_CHARS = 200_000_000  # a 100-leaf tree with provenance of 10^5 trajectories is a few MB


@dataclass(frozen=True)
class Condition:
    """One test on a leaf's path: `feature op threshold`, with op '<' (went left) or '>=' (went right)."""

    feature: str
    op: str
    threshold: float

    def __str__(self) -> str:
        return f"{self.feature} {self.op} {format_threshold(self.threshold)}"

    def holds(self, value: float) -> bool:
        """Whether a feature value satisfies this condition."""
        return value < self.threshold if self.op == "<" else value >= self.threshold


@dataclass
class LeafProvenance:
    """Where a leaf's reward came from (paper eq. reward_prediction).

    Attributes:
        traj: ids of the training trajectories with at least one timestep in the leaf.
        n_steps: for each of them, its number of timesteps in the leaf.
        g: for each of them, its estimated return g (from the preference graph).
    """

    traj: np.ndarray
    n_steps: np.ndarray
    g: np.ndarray

    @property
    def total_steps(self) -> int:
        """Number of training timesteps in the leaf."""
        return int(np.sum(self.n_steps))


@dataclass
class LinearLeaves:
    """Per-node [n_nodes, K] arrays of linear leaves, K slots per node:
    ``reward = value + sum_j slope[:, j] * (clip(x[feature[:, j]], low[:, j], high[:, j]) - centre[:, j])``.

    Unused slots (all of them for constant leaves and internal nodes) have feature -1 and slope,
    centre, low, high 0.
    """

    feature: np.ndarray
    slope: np.ndarray
    centre: np.ndarray
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def constant(cls, n_nodes: int, slots: int = 1) -> "LinearLeaves":
        """No linear leaf among `n_nodes` nodes."""
        z = np.zeros((n_nodes, slots))
        return cls(np.full((n_nodes, slots), -1, dtype=np.int64), z, z.copy(), z.copy(), z.copy())


def format_threshold(value: float, digits: int = 4) -> str:
    """A threshold rounded for people: 4 significant digits, no trailing zeros ('43.3', '0.05')."""
    if not math.isfinite(value):
        return str(value)
    return f"{value:.{digits}g}"


class RewardTree:
    """An axis-aligned reward tree over named features.

    Args:
        feature_names: the F feature names, in column order of the inputs.
        feature, threshold, left, right, value: flat node arrays (see the module docstring).
        provenance: leaf number -> LeafProvenance, from the training data (may be empty).
        fit_info: JSON-serialisable details of the fit.

    Leaf numbers (`leaf_id`) are assigned depth first, left before right, from 1, so the same structure
    always gets the same numbers.
    """

    def __init__(
        self,
        feature_names: Sequence[str],
        feature: np.ndarray,
        threshold: np.ndarray,
        left: np.ndarray,
        right: np.ndarray,
        value: np.ndarray,
        provenance: dict[int, LeafProvenance] | None = None,
        fit_info: dict[str, Any] | None = None,
        linear: LinearLeaves | None = None,
    ) -> None:
        self.feature_names = list(feature_names)
        self.feature = np.asarray(feature, dtype=np.int64)
        self.threshold = np.asarray(threshold, dtype=np.float64)
        self.left = np.asarray(left, dtype=np.int64)
        self.right = np.asarray(right, dtype=np.int64)
        self.value = np.asarray(value, dtype=np.float64)
        self.provenance = dict(provenance or {})
        self.fit_info = dict(fit_info or {})
        n = self.feature.shape[0]
        lin = linear or LinearLeaves.constant(n)
        as2d = lambda arr, dt: np.asarray(arr, dtype=dt).reshape(n, -1) if np.size(arr) else np.zeros((n, 0), dt)
        self.linear = LinearLeaves(as2d(lin.feature, np.int64), *(as2d(getattr(lin, k), np.float64)
                                                                  for k in ("slope", "centre", "low", "high")))
        self._validate()
        self.parent = np.full(self.n_nodes, -1, dtype=np.int64)
        internal = np.flatnonzero(self.feature >= 0)
        self.parent[self.left[internal]] = internal
        self.parent[self.right[internal]] = internal
        self.leaf_id = self._number_leaves()
        self.depth = self._max_depth()
        self._torch: TorchLookup | None = None

    # -- construction helpers ------------------------------------------------------------------------

    @classmethod
    def single_leaf(cls, feature_names: Sequence[str], value: float = 0.0) -> "RewardTree":
        """A one-leaf tree giving every transition the same reward."""
        return cls(feature_names, [-1], [np.nan], [-1], [-1], [value])

    def _validate(self) -> None:
        n = self.feature.shape[0]
        arrays = (self.threshold, self.left, self.right, self.value)
        if n == 0 or any(a.shape != (n,) for a in arrays):
            raise JetxError("reward tree: node arrays must be non-empty and of equal length")
        is_leaf = self.feature < 0
        if np.any(self.feature >= len(self.feature_names)):
            raise JetxError("reward tree: a node splits on a feature index beyond feature_names")
        if np.any(is_leaf & ((self.left != -1) | (self.right != -1))):
            raise JetxError("reward tree: a leaf node has children")
        internal = ~is_leaf
        children = np.concatenate([self.left[internal], self.right[internal]])
        if np.any((children <= 0) | (children >= n)) or len(np.unique(children)) != len(children):
            raise JetxError("reward tree: child ids must be distinct nodes other than the root")
        if len(children) != n - 1:
            raise JetxError("reward tree: every node except the root must have exactly one parent")
        # Every node reachable from the root exactly once: no cycle, no detached part.
        seen = np.zeros(n, dtype=bool)
        stack = [0]
        while stack:
            node = stack.pop()
            if seen[node]:
                raise JetxError(f"reward tree: node {node} is reached twice (a cycle)")
            seen[node] = True
            if self.feature[node] >= 0:
                stack += [int(self.left[node]), int(self.right[node])]
        if not seen.all():
            raise JetxError(f"reward tree: node {int(np.flatnonzero(~seen)[0])} cannot be reached from the root")
        if np.any(~np.isfinite(self.threshold[internal])) or np.any(~np.isfinite(self.value)):
            raise JetxError("reward tree: thresholds of splits and all rewards must be finite")
        lin = self.linear
        if len({arr.shape for arr in (lin.feature, lin.slope, lin.centre, lin.low, lin.high)}) != 1:
            raise JetxError("reward tree: linear-leaf arrays must have one row per node, all as wide")
        sloped = lin.feature >= 0
        if np.any(sloped & ~is_leaf[:, None]) or np.any(lin.feature >= len(self.feature_names)):
            raise JetxError("reward tree: only leaves may be linear, in a feature of feature_names")
        if np.any(lin.slope[~sloped] != 0) or not all(np.all(np.isfinite(a)) for a in
                                                       (lin.slope, lin.centre, lin.low, lin.high)):
            raise JetxError("reward tree: slopes must be finite, and 0 for constant leaves")
        if np.any(lin.low[sloped] > lin.high[sloped]):
            raise JetxError("reward tree: a linear leaf's clip range has low > high")

    def _number_leaves(self) -> np.ndarray:
        leaf_id = np.zeros(self.n_nodes, dtype=np.int64)
        counter = 0
        stack = [0]
        while stack:
            node = stack.pop()
            if self.feature[node] < 0:
                counter += 1
                leaf_id[node] = counter
            else:
                stack.append(int(self.right[node]))
                stack.append(int(self.left[node]))  # popped first: left before right
        return leaf_id

    def _max_depth(self) -> int:
        depth = np.zeros(self.n_nodes, dtype=np.int64)
        for node in self.preorder():
            if self.feature[node] >= 0:
                depth[self.left[node]] = depth[node] + 1
                depth[self.right[node]] = depth[node] + 1
        return int(depth.max())

    # -- structure -----------------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        """Number of nodes, internal and leaf."""
        return int(self.feature.shape[0])

    @property
    def n_leaves(self) -> int:
        """Number of leaves L."""
        return int(np.sum(self.feature < 0))

    @property
    def n_terms(self) -> int:
        """Splits plus the slopes of linear leaves: the numbers a reader takes in beside the leaf levels."""
        return int(np.sum(self.feature >= 0) + np.sum(self.linear.feature >= 0))

    def is_leaf(self, node: int) -> bool:
        """Whether node id `node` is a leaf."""
        return bool(self.feature[node] < 0)

    def preorder(self) -> list[int]:
        """Node ids depth first, left before right (the order leaves are numbered in)."""
        order: list[int] = []
        stack = [0]
        while stack:
            node = stack.pop()
            order.append(node)
            if self.feature[node] >= 0:
                stack.append(int(self.right[node]))
                stack.append(int(self.left[node]))
        return order

    def leaves(self) -> list[int]:
        """Leaf numbers 1..L."""
        return list(range(1, self.n_leaves + 1))

    def leaf_node(self, leaf: int) -> int:
        """Node id of leaf number `leaf`; JetxError if there is no such leaf."""
        if not 1 <= int(leaf) <= self.n_leaves:
            raise JetxError(f"leaf {leaf} does not exist: valid leaves are 1..{self.n_leaves}")
        return int(np.flatnonzero(self.leaf_id == int(leaf))[0])

    def leaf_reward(self, leaf: int) -> float:
        """Reward of leaf number `leaf` (for a linear leaf: its mean training reward, `value`)."""
        return float(self.value[self.leaf_node(leaf)])

    @property
    def has_linear_leaves(self) -> bool:
        """Whether some leaf's reward is linear in a feature."""
        return bool(np.any(self.linear.feature >= 0))

    def is_linear(self, leaf: int) -> bool:
        """Whether leaf number `leaf` has a reward linear in some feature."""
        return bool(np.any(self.linear.feature[self.leaf_node(leaf)] >= 0))

    def _slots(self, node: int) -> list[int]:
        return np.flatnonzero(self.linear.feature[node] >= 0).tolist()

    def leaf_reward_range(self, leaf: int) -> tuple[float, float]:
        """(lowest, highest) reward leaf `leaf` can give (equal for a constant leaf)."""
        node = self.leaf_node(leaf)
        lin = self.linear
        lo = hi = float(self.value[node])
        for j in self._slots(node):
            ends = [float(lin.slope[node, j] * (x - lin.centre[node, j])) for x in (lin.low[node, j], lin.high[node, j])]
            lo, hi = lo + min(ends), hi + max(ends)
        return lo, hi

    def leaf_formula(self, leaf: int, digits: int = 3) -> str:
        """The reward of leaf `leaf` in one line: '+2.100' (constant, `digits` decimals) or
        '2.1 - 0.03 x dist + 0.5 x alt' (linear, `digits` significant digits; features clipped as `leaf_clips`)."""
        node = self.leaf_node(leaf)
        lin = self.linear
        slots = self._slots(node)
        if not slots:
            return f"{self.value[node]:+.{digits}f}"
        intercept = float(self.value[node] - sum(lin.slope[node, j] * lin.centre[node, j] for j in slots))
        text = f"{intercept:.{digits}g}"
        for j in slots:
            slope = float(lin.slope[node, j])
            text += f" {'-' if slope < 0 else '+'} {abs(slope):.{digits}g} x {self.feature_names[lin.feature[node, j]]}"
        return text

    def leaf_clips(self, leaf: int) -> list[tuple[str, float, float]]:
        """(feature name, low, high) of each linear term of a leaf: the ranges its features are clipped to."""
        node = self.leaf_node(leaf)
        lin = self.linear
        return [(self.feature_names[lin.feature[node, j]], float(lin.low[node, j]), float(lin.high[node, j]))
                for j in self._slots(node)]

    def path(self, node: int) -> list[int]:
        """Node ids from the root down to `node`, inclusive."""
        out = [int(node)]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        return out[::-1]

    def node_rule(self, node: int) -> list[Condition]:
        """The conditions on the path from the root to node id `node`, in order."""
        conds: list[Condition] = []
        nodes = self.path(node)
        for parent, child in zip(nodes[:-1], nodes[1:]):
            name = self.feature_names[self.feature[parent]]
            op = "<" if self.left[parent] == child else ">="
            conds.append(Condition(name, op, float(self.threshold[parent])))
        return conds

    def rule(self, leaf: int) -> list[Condition]:
        """The path of leaf number `leaf` as a conjunction of conditions, root first."""
        return self.node_rule(self.leaf_node(leaf))

    def bounds(self, leaf: int) -> dict[str, tuple[float, float]]:
        """The leaf's hyperrectangle: feature -> (low, high) with low <= x < high (only constrained ones)."""
        out: dict[str, tuple[float, float]] = {}
        for cond in self.rule(leaf):
            lo, hi = out.get(cond.feature, (-math.inf, math.inf))
            if cond.op == "<":
                hi = min(hi, cond.threshold)
            else:
                lo = max(lo, cond.threshold)
            out[cond.feature] = (lo, hi)
        return out

    def simplified_rule(self, leaf: int) -> list[Condition]:
        """The leaf's rule with repeated features merged into their tightest bounds."""
        conds: list[Condition] = []
        for name, (lo, hi) in self.bounds(leaf).items():
            if math.isfinite(lo):
                conds.append(Condition(name, ">=", lo))
            if math.isfinite(hi):
                conds.append(Condition(name, "<", hi))
        return conds

    def used_features(self) -> list[str]:
        """Names of the features that at least one split uses, in first-use (preorder) order."""
        seen: list[str] = []
        for node in self.preorder():
            if self.feature[node] >= 0:
                name = self.feature_names[self.feature[node]]
                if name not in seen:
                    seen.append(name)
        return seen

    def input_features(self) -> list[str]:
        """Names of the features the rewards depend on: those a split uses, then those a linear leaf has a
        non-zero slope on (first-use order). A value of any other feature column is never read."""
        seen = self.used_features()
        lin = self.linear
        for node in self.preorder():
            for j in np.flatnonzero((lin.feature[node] >= 0) & (lin.slope[node] != 0)):
                name = self.feature_names[int(lin.feature[node, j])]
                if name not in seen:
                    seen.append(name)
        return seen

    # -- lookup --------------------------------------------------------------------------------------

    def _check_width(self, X: Any) -> None:
        if X.shape[-1] != len(self.feature_names):
            raise JetxError(
                f"reward tree expects {len(self.feature_names)} features per row, got {X.shape[-1]}"
            )

    def _nodes_numpy(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X)
        self._check_width(X)
        flat = X.reshape(-1, X.shape[-1])
        rows = np.arange(flat.shape[0])
        node = np.zeros(flat.shape[0], dtype=np.int64)
        feat_safe = np.where(self.feature >= 0, self.feature, 0)
        for _ in range(self.depth):
            f = feat_safe[node]
            go_left = flat[rows, f] < self.threshold[node]
            nxt = np.where(go_left, self.left[node], self.right[node])
            node = np.where(self.feature[node] >= 0, nxt, node)
        return node.reshape(X.shape[:-1])

    def _linear_numpy(self, X: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        """The slope terms of rows X [..., F] in leaf nodes `nodes` [...] (0 in constant leaves)."""
        lin = self.linear
        flat = np.asarray(X).reshape(-1, X.shape[-1])
        nd = nodes.reshape(-1)
        x = np.take_along_axis(flat, np.maximum(lin.feature[nd], 0), axis=1)  # [n, K]
        s = lin.slope[nd]
        with np.errstate(invalid="ignore"):
            term = s * (np.clip(x, lin.low[nd], lin.high[nd]) - lin.centre[nd])
        return np.where(s != 0, term, 0.0).sum(axis=1).reshape(nodes.shape)

    @property
    def torch_lookup(self) -> TorchLookup:
        """The tree's torch lookup (tensors cached per device and dtype)."""
        if self._torch is None:
            self._torch = TorchLookup(self)
        return self._torch

    def apply_nodes(self, X: Any) -> Any:
        """Node id of the leaf each row falls in: [..., F] -> [...] (numpy or torch, like X)."""
        if _is_torch(X):
            self._check_width(X)
            return self.torch_lookup.nodes(X)
        return self._nodes_numpy(X)

    def apply(self, X: Any) -> Any:
        """Leaf number (1..L) of each row: [..., F] -> [...] (numpy or torch, like X)."""
        nodes = self.apply_nodes(X)
        if _is_torch(X):
            return self.torch_lookup.arrays(X.device, X.dtype)[6][nodes]
        return self.leaf_id[nodes]

    def predict(self, X: Any) -> Any:
        """Reward of each row: [..., F] -> [...] (numpy float64, or torch in X's dtype and device)."""
        if _is_torch(X):
            self._check_width(X)
            return self.torch_lookup.predict(X)
        nodes = self.apply_nodes(X)
        out = self.value[nodes]
        if self.has_linear_leaves:
            out = out + self._linear_numpy(np.asarray(X, dtype=np.float64), nodes)
        return out

    def returns(self, X: np.ndarray, traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted return (sum of rewards) of each trajectory: (sorted unique ids, returns)."""
        traj = np.asarray(traj)
        ids, inverse = np.unique(traj, return_inverse=True)
        rewards = self.predict(np.asarray(X, dtype=np.float64))
        return ids, np.bincount(inverse, weights=rewards, minlength=len(ids))

    # -- serialisation -------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of the module docstring's schema."""
        out = {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "feature_names": list(self.feature_names),
            "nodes": {
                "feature": self.feature.tolist(),
                "threshold": [None if not math.isfinite(t) else t for t in self.threshold.tolist()],
                "left": self.left.tolist(),
                "right": self.right.tolist(),
                "value": self.value.tolist(),
                "leaf_id": self.leaf_id.tolist(),
            },
            "provenance": {
                str(leaf): {
                    "traj": np.asarray(p.traj).astype(np.int64).tolist(),
                    "n_steps": np.asarray(p.n_steps).astype(np.int64).tolist(),
                    "g": np.asarray(p.g, dtype=np.float64).tolist(),
                }
                for leaf, p in sorted(self.provenance.items())
            },
            "fit_info": to_jsonable(self.fit_info),
        }
        if self.has_linear_leaves:
            lin = self.linear
            out["linear"] = {"feature": lin.feature.tolist(), "slope": lin.slope.tolist(),
                             "centre": lin.centre.tolist(), "low": lin.low.tolist(), "high": lin.high.tolist()}
        return out

    def to_json(self, indent: int | None = None) -> str:
        """Serialise to the versioned JSON schema."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "reward tree") -> "RewardTree":
        """Inverse of `to_dict`; JetxError naming `source` when the content is not a jetx reward tree."""
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            raise JetxError(f"{source}: not a jetx reward tree (missing schema '{SCHEMA}')")
        version = data.get("version")
        if type(version) is not int or version < 1:
            raise JetxError(f"{source}: reward tree schema version {version!r} is not a version number "
                            f"(this jetx reads version 1..{SCHEMA_VERSION})")
        if version > SCHEMA_VERSION:
            raise JetxError(
                f"{source}: reward tree schema version {version} is newer than this jetx "
                f"understands ({SCHEMA_VERSION}); upgrade jetx"
            )
        nodes = data.get("nodes")
        names = data.get("feature_names")
        if not isinstance(nodes, dict):
            raise JetxError(f"{source}: malformed reward tree JSON ('nodes' is not an object)")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
            raise JetxError(f"{source}: malformed reward tree JSON ('feature_names' is not a list of distinct strings)")
        for name in names:
            check_feature_name(name, source)
        columns = {}
        for key, kind in (("feature", "int"), ("threshold", "number or null"), ("left", "int"), ("right", "int"),
                          ("value", "number")):
            col = nodes.get(key)
            ok = isinstance(col, list) and all(_is_kind(v, kind) for v in col)
            if not ok:
                raise JetxError(f"{source}: malformed reward tree JSON (nodes.{key} is not a list of {kind}s)")
            columns[key] = col
        if "leaf_id" in nodes and not (isinstance(nodes["leaf_id"], list)
                                       and all(_is_kind(v, "int") for v in nodes["leaf_id"])):
            raise JetxError(f"{source}: malformed reward tree JSON (nodes.leaf_id is not a list of ints)")
        provenance_in = data.get("provenance", {})
        fit_info = data.get("fit_info", {})
        if not isinstance(provenance_in, dict) or not isinstance(fit_info, dict):
            raise JetxError(f"{source}: malformed reward tree JSON ('provenance' and 'fit_info' must be objects)")
        try:
            threshold = [np.nan if t is None else float(t) for t in columns["threshold"]]
            provenance = {}
            for leaf, p in provenance_in.items():
                prov = LeafProvenance(traj=np.asarray(p["traj"], dtype=np.int64),
                                      n_steps=np.asarray(p["n_steps"], dtype=np.int64),
                                      g=np.asarray(p["g"], dtype=np.float64))
                if not (prov.traj.ndim == prov.n_steps.ndim == prov.g.ndim == 1
                        and len(prov.traj) == len(prov.n_steps) == len(prov.g)):
                    raise ValueError(f"provenance of leaf {leaf} has lists of different lengths")
                provenance[int(leaf)] = prov
            lin = data.get("linear")
            linear = None if lin is None else LinearLeaves(
                np.asarray(lin["feature"], dtype=np.int64), *(np.asarray(lin[k], dtype=np.float64)
                                                              for k in ("slope", "centre", "low", "high")))
            tree = cls(names, columns["feature"], threshold, columns["left"], columns["right"], columns["value"],
                       provenance=provenance, fit_info=fit_info, linear=linear)
        except JetxError as exc:
            raise JetxError(f"{source}: {exc}") from None
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise JetxError(f"{source}: malformed reward tree JSON ({exc.__class__.__name__}: {exc})") from None
        if "leaf_id" in nodes and list(nodes["leaf_id"]) != tree.leaf_id.tolist():
            raise JetxError(f"{source}: leaf numbering does not match the tree structure")
        if any(not 1 <= leaf <= tree.n_leaves for leaf in tree.provenance):
            raise JetxError(f"{source}: provenance names a leaf the tree does not have (valid: 1..{tree.n_leaves})")
        return tree

    @classmethod
    def from_json(cls, text: str, source: str = "reward tree") -> "RewardTree":
        """Parse the versioned JSON schema."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise JetxError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        except RecursionError:
            raise JetxError(f"{source}: not a jetx reward tree (JSON nested too deeply)") from None
        return cls.from_dict(data, source=source)

    @classmethod
    def load(cls, path: str) -> "RewardTree":
        """Read a tree JSON file; JetxError if it is missing or not a reward tree."""
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read(MAX_JSON_CHARS + 1)
        except OSError as exc:
            raise JetxError(f"{path}: cannot read reward tree ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise JetxError(f"{path}: not a jetx reward tree (not UTF-8 text)") from None
        if len(text) > MAX_JSON_CHARS:
            raise JetxError(f"{path}: not a jetx reward tree (over {MAX_JSON_CHARS // 1_000_000} MB of JSON)")
        return cls.from_json(text, source=str(path))

    def save(self, path: str) -> None:
        """Write the tree as indented JSON, atomically (`jetx.fs.write_text_atomic`: a failed write
        leaves any previous file as it was); JetxError if it cannot be written."""
        write_text_atomic(path, self.to_json(indent=1))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RewardTree):
            return NotImplemented
        return self.to_json() == other.to_json()

    def __repr__(self) -> str:
        return f"RewardTree(n_leaves={self.n_leaves}, features={len(self.feature_names)})"


def _is_kind(value: Any, kind: str) -> bool:
    """Whether a JSON value is an 'int' (not a bool), a 'number' or a 'number or null'."""
    if kind == "int":
        return type(value) is int
    if value is None:
        return kind == "number or null"
    return type(value) in (int, float)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")
