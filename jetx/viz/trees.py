"""Reward-tree diagrams with Graphviz, and the feature-restricted subtree of the paper's Figure 7d.

`tree_graph` turns a `RewardTree` into a `graphviz.Digraph`: internal nodes show their rule
(`alt < 50`, the left branch is "yes"), leaves show their number, reward and the timestep and
trajectory counts of their provenance, filled on the diverging reward scale of `jetx.viz.colors`, with a
legend. `feature_subtree` keeps, from the root down, only splits on chosen features and collapses every
other subtree into one summary leaf with its time-weighted reward. `tree_bytes` renders svg, pdf, png
or dot (`jetx tree` writes them); `render_tree` writes the file an output's extension names.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import graphviz
import numpy as np

from jetx import escape
from jetx.errors import JetxError
from jetx.fs import check_output_path, write_bytes_atomic
from jetx.trainer.reward.tree import LeafProvenance, LinearLeaves, RewardTree
from jetx.viz.colors import (RewardScale, leaf_clip_text, leaf_reward_text, leaves_text, reward_text,
                             threshold_labels)

FORMATS = ("svg", "pdf", "png", "dot")
DOT_INSTALL_HINT = (
    "Graphviz's 'dot' program is not installed; install it with 'apt-get install graphviz' "
    "(Debian/Ubuntu), 'brew install graphviz' (macOS) or 'conda install -c conda-forge graphviz'"
)


# -- the feature-restricted subtree -----------------------------------------------------------------


@dataclass
class Subtree:
    """A tree cut down to splits on some features (paper Figure 7d).

    Attributes:
        tree: the cut tree as an ordinary `RewardTree` (its leaves numbered 1..L' afresh, depth first),
            with the merged provenance of every summary leaf.
        features: the features its splits may use.
        source_leaves: subtree leaf number -> the original tree's leaf numbers it covers.
        collapsed: subtree leaf numbers that summarise a collapsed subtree (rather than being a leaf of
            the original tree).
        weighted: subtree leaf number -> whether its reward is time-weighted (False when the original
            leaves had no timestep counts, so their plain mean was used).
        source_nodes: subtree node id -> the original tree's node id.
    """

    tree: RewardTree
    features: list[str]
    source_leaves: dict[int, list[int]]
    collapsed: set[int]
    weighted: dict[int, bool]
    source_nodes: dict[int, int] = field(default_factory=dict)


def _merge_provenance(provs: Sequence[LeafProvenance]) -> LeafProvenance:
    """Union of several leaves' provenance: a trajectory's timesteps add up, its g is shared."""
    steps: dict[int, int] = {}
    gs: dict[int, float] = {}
    for p in provs:
        for t, n, g in zip(np.asarray(p.traj).tolist(), np.asarray(p.n_steps).tolist(), np.asarray(p.g).tolist()):
            steps[int(t)] = steps.get(int(t), 0) + int(n)
            gs[int(t)] = float(g)
    ids = sorted(steps)
    return LeafProvenance(
        traj=np.asarray(ids, dtype=np.int64),
        n_steps=np.asarray([steps[i] for i in ids], dtype=np.int64),
        g=np.asarray([gs[i] for i in ids], dtype=np.float64),
    )


def subtree_leaves(tree: RewardTree, node: int) -> list[int]:
    """Leaf numbers of the original tree under node id `node`, left to right."""
    out: list[int] = []
    stack = [int(node)]
    while stack:
        n = stack.pop()
        if tree.feature[n] < 0:
            out.append(int(tree.leaf_id[n]))
        else:
            stack.append(int(tree.right[n]))
            stack.append(int(tree.left[n]))
    return out


def collapsed_reward(tree: RewardTree, node: int) -> tuple[float, bool]:
    """Time-weighted mean reward of the leaves under `node`, and whether timestep weights existed.

    With the paper's leaf reward (mean of g_i / T_i over the leaf's timesteps) this equals the reward
    the merged leaf would get. Without provenance counts it falls back to the node's stored value.
    """
    leaves = subtree_leaves(tree, node)
    weights = np.array([tree.provenance[l].total_steps if l in tree.provenance else 0 for l in leaves], float)
    if weights.sum() <= 0:
        return float(tree.value[node]), False
    rewards = np.array([tree.leaf_reward(l) for l in leaves])
    return float(np.dot(weights, rewards) / weights.sum()), True


def feature_subtree(tree: RewardTree, features: Sequence[str]) -> Subtree:
    """The subtree that, starting at the root, splits only on `features` (paper Figure 7d).

    Walk down from the root following only nodes that split on one of `features`; every node that
    splits on another feature becomes a summary leaf holding its time-weighted reward and the merged
    provenance of the leaves beneath it. JetxError for feature names the tree does not know.
    """
    unknown = [f for f in features if f not in tree.feature_names]
    if unknown:
        raise JetxError(
            f"--features: unknown feature{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
            f"valid: {', '.join(tree.feature_names)}"
        )
    keep = {tree.feature_names.index(f) for f in features}
    feat, thr, left, right, value, origin = [], [], [], [], [], []
    node_prov: dict[int, LeafProvenance] = {}
    node_weighted: dict[int, bool] = {}
    node_sources: dict[int, list[int]] = {}
    node_collapsed: set[int] = set()

    def add(orig: int) -> int:
        new = len(feat)
        feat.append(-1)
        thr.append(np.nan)
        left.append(-1)
        right.append(-1)
        value.append(float(tree.value[orig]))
        origin.append(orig)
        f = int(tree.feature[orig])
        if f >= 0 and f in keep:
            feat[new] = f
            thr[new] = float(tree.threshold[orig])
            left[new] = add(int(tree.left[orig]))
            right[new] = add(int(tree.right[orig]))
            return new
        leaves = subtree_leaves(tree, orig)
        node_sources[new] = leaves
        if f >= 0:  # a split on another feature: collapse everything beneath it
            value[new], node_weighted[new] = collapsed_reward(tree, orig)
            node_collapsed.add(new)
            provs = [tree.provenance[l] for l in leaves if l in tree.provenance]
            if provs:
                node_prov[new] = _merge_provenance(provs)
        else:
            node_weighted[new] = True
            if int(tree.leaf_id[orig]) in tree.provenance:
                node_prov[new] = tree.provenance[int(tree.leaf_id[orig])]
        return new

    add(0)
    # leaves kept as they are keep their linear reward; collapsed ones are constant
    lin = LinearLeaves.constant(len(feat), tree.linear.feature.shape[1])
    for new, orig in enumerate(origin):
        if feat[new] < 0 and new not in node_collapsed:
            for name in ("feature", "slope", "centre", "low", "high"):
                getattr(lin, name)[new] = getattr(tree.linear, name)[orig]
    cut = RewardTree(tree.feature_names, feat, thr, left, right, value, linear=lin)
    # Leaf numbers exist only once the cut tree is built; translate the per-node records to them.
    cut.provenance = {int(cut.leaf_id[n]): p for n, p in node_prov.items()}
    return Subtree(
        tree=cut,
        features=list(features),
        source_leaves={int(cut.leaf_id[n]): v for n, v in node_sources.items()},
        collapsed={int(cut.leaf_id[n]) for n in node_collapsed},
        weighted={int(cut.leaf_id[n]): w for n, w in node_weighted.items()},
        source_nodes=dict(enumerate(origin)),
    )


# -- the Graphviz diagram ---------------------------------------------------------------------------


def _leaf_range_text(leaves: Sequence[int]) -> str:
    """'leaves 3-9' for a contiguous run, else 'leaves 3, 5, 8'."""
    ls = sorted(leaves)
    if len(ls) == 1:
        return f"tree leaf {ls[0]}"
    if ls == list(range(ls[0], ls[-1] + 1)):
        return f"tree leaves {ls[0]}-{ls[-1]}"
    return "tree leaves " + ", ".join(map(str, ls))


def _counts_text(prov: LeafProvenance | None) -> str | None:
    if prov is None:
        return None
    n_traj = len(prov.traj)
    return f"{prov.total_steps} steps, {n_traj} traj"


def tree_graph(
    tree: RewardTree | Subtree,
    title: str | None = None,
    scale: RewardScale | None = None,
    graph_id: str = "tree",
    original: RewardTree | None = None,
    legend: bool = True,
) -> graphviz.Digraph:
    """A Graphviz diagram of a reward tree (or of a `Subtree`).

    Args:
        tree: the tree, or a `Subtree` from `feature_subtree` (summary leaves are drawn dashed and name
            the original leaves they cover).
        title: a caption above the diagram.
        scale: the reward colour scale; default spans every reward the leaves can give (for a subtree,
            the original tree's leaves, so colours match the full diagram).
        graph_id: prefix of every SVG element id, so several diagrams can share one HTML page.
        original: for a Subtree, the full tree (only used to default the colour scale).
        legend: draw the colour legend.

    Every label is an HTML table with one row per line: Graphviz then reserves each line's full height,
    so underscores in feature names are not clipped in PNG output as they are with <BR/>-separated lines.
    """
    sub = tree if isinstance(tree, Subtree) else None
    t = sub.tree if sub is not None else tree
    if scale is None:
        scale = RewardScale.of_tree(original if original is not None else t)
    g = graphviz.Digraph(name=graph_id)
    g.attr("graph", id=graph_id, rankdir="TB", nodesep="0.25", ranksep="0.35", fontname="Helvetica",
           bgcolor="white", pad="0.2")
    g.attr("node", fontname="Helvetica", fontsize="11", margin="0.08,0.04")
    g.attr("edge", fontname="Helvetica", fontsize="9", color="#555555", arrowsize="0.6")
    if title:
        g.attr("graph", label=_dot_string(title), labelloc="t", fontsize="14")
    thr_text = _threshold_texts(t)
    for node in t.preorder():
        nid = f"{graph_id}_n{node}"
        if t.feature[node] >= 0:
            name = t.feature_names[t.feature[node]]
            g.node(nid, label=_rows_label([escape.html_text(f"{name} < {thr_text[node]}")]), shape="box",
                   style="rounded", color="#333333", id=nid)
            for child, yes in ((int(t.left[node]), True), (int(t.right[node]), False)):
                g.edge(nid, f"{graph_id}_n{child}", label="yes" if yes else "no", id=f"{graph_id}_e{node}_{child}")
        else:
            _leaf_node(g, nid, t, sub, int(t.leaf_id[node]), scale)
    if legend:
        g.node(f"{graph_id}_legend", label=_legend_label(scale), shape="plain", id=f"{graph_id}_legend")
        with g.subgraph() as s:  # the legend sits on the root's rank, beside it
            s.attr(rank="same")
            s.node(f"{graph_id}_legend")
            s.node(f"{graph_id}_n0")
    return g


def _dot_string(text: str) -> graphviz.quoting.NoHtml:
    """A plain (never HTML-like) DOT string attribute showing `text` literally: escaped for DOT, and
    marked so that graphviz quotes it even when it looks like `<...>`."""
    return graphviz.nohtml(escape.dot(text))


def _threshold_texts(t: RewardTree) -> dict[int, str]:
    """Node id -> its threshold, rounded per feature so that distinct thresholds always print distinctly."""
    out: dict[int, str] = {}
    internal = np.flatnonzero(t.feature >= 0)
    for f in np.unique(t.feature[internal]):
        nodes = internal[t.feature[internal] == f]
        for node, text in zip(nodes, threshold_labels(t.threshold[nodes].tolist())):
            out[int(node)] = text
    return out


def _rows_label(lines: Sequence[str], ink: str | None = None) -> str:
    """An HTML-like label of already escaped lines, one table row each (optionally in colour `ink`)."""
    cell = (lambda ln: f'<FONT COLOR="{ink}">{ln}</FONT>') if ink else (lambda ln: ln)
    rows = "".join(f"<TR><TD>{cell(ln)}</TD></TR>" for ln in lines)
    return f'<<TABLE BORDER="0" CELLBORDER="0" CELLSPACING="0" CELLPADDING="1">{rows}</TABLE>>'


def _leaf_node(g: graphviz.Digraph, nid: str, t: RewardTree, sub: Subtree | None, leaf: int,
               scale: RewardScale) -> None:
    """Draw leaf `leaf` of `t`: its reward (formula and clip ranges for a linear leaf), counts, colour."""
    val = float(t.leaf_reward(leaf))
    lines = ["<B>leaf %d</B>" % leaf]
    collapsed = sub is not None and leaf in sub.collapsed
    if collapsed:
        lines.append(f"r = {reward_text(val)}" + (" (time-weighted)" if sub.weighted.get(leaf) else " (mean)"))
        srcs = sub.source_leaves[leaf]
        lines.append(escape.html_text(f"{len(srcs)} leaves merged: {_leaf_range_text(srcs)}"))
    else:
        lines.append(escape.html_text(f"r = {leaf_reward_text(t, leaf)}"))
        clip = leaf_clip_text(t, leaf)
        if clip:
            lines.append(escape.html_text(f"({clip})"))
        if sub is not None:
            lines.append(escape.html_text(_leaf_range_text(sub.source_leaves[leaf])))
    counts = _counts_text(t.provenance.get(leaf))
    if counts:
        lines.append(counts)
    fill = scale.hex(val)
    tooltip = (f"leaf {leaf}: reward {val:.6g}" if not t.is_linear(leaf) else
               f"leaf {leaf}: reward {t.leaf_formula(leaf, 6)} ({leaf_clip_text(t, leaf)}), mean {val:.6g}")
    g.node(nid, label=_rows_label(lines, scale.text_colour(val)), shape="box",
           style="filled,dashed" if collapsed else "filled,rounded", fillcolor=fill,
           color="#222222" if collapsed else fill, penwidth="1.4" if collapsed else "1", id=nid,
           tooltip=_dot_string(tooltip))


def _legend_label(scale: RewardScale, n: int = 9) -> str:
    """An HTML-like Graphviz label: a row of colour swatches from low to high reward, with the low,
    centre (white) and high values under it."""
    values = np.linspace(scale.low, scale.high, n)
    cells = "".join(f'<TD BGCOLOR="{scale.hex(v)}" WIDTH="16" HEIGHT="12"></TD>' for v in values)
    lo, mid, hi = (escape.html_text(reward_text(v)) for v in (scale.low, scale.centre, scale.high))
    side = (n - 1) // 2
    return (
        '<<TABLE BORDER="0" CELLBORDER="0" CELLSPACING="0" CELLPADDING="1">'
        f'<TR><TD COLSPAN="{n}"><FONT POINT-SIZE="10">leaf reward</FONT></TD></TR>'
        f"<TR>{cells}</TR>"
        f'<TR><TD COLSPAN="{side}" ALIGN="LEFT"><FONT POINT-SIZE="9">{lo}</FONT></TD>'
        f'<TD><FONT POINT-SIZE="9">{mid}</FONT></TD>'
        f'<TD COLSPAN="{n - side - 1}" ALIGN="RIGHT"><FONT POINT-SIZE="9">{hi}</FONT></TD></TR>'
        "</TABLE>>"
    )


# -- rendering --------------------------------------------------------------------------------------


def output_format(out: str | Path) -> str:
    """The diagram format named by an output path's extension; JetxError for anything else."""
    ext = Path(out).suffix.lower().lstrip(".")
    if ext == "gv":
        ext = "dot"
    if ext not in FORMATS:
        shown = f"'.{ext}'" if ext else "no extension"
        valid = ", ".join("." + f for f in FORMATS)
        raise JetxError(f"{out}: unknown diagram format ({shown}); use one of: {valid}")
    return ext


def require_dot() -> None:
    """JetxError with install instructions when Graphviz's `dot` binary is not on PATH."""
    if shutil.which("dot") is None:
        raise JetxError(DOT_INSTALL_HINT)


def pipe(graph: graphviz.Digraph, fmt: str) -> bytes:
    """Render `graph` with `dot` to `fmt` bytes; JetxError when dot is missing or fails."""
    require_dot()
    try:
        return graph.pipe(format=fmt, quiet=True)  # dot's messages go into the error below, not to stderr
    except graphviz.ExecutableNotFound:
        raise JetxError(DOT_INSTALL_HINT) from None
    except graphviz.CalledProcessError as exc:
        err = (exc.stderr or b"").decode(errors="replace").strip().splitlines()
        # dot's 'Error:' line says what failed (e.g. a label over its 16384-character limit)
        line = next((ln for ln in err if ln.startswith("Error:")), err[-1] if err else str(exc))
        raise JetxError(f"dot failed to render the tree: {line}") from None


def svg_text(graph: graphviz.Digraph) -> str:
    """The diagram as an SVG document string without the XML prolog (ready to inline in HTML)."""
    text = pipe(graph, "svg").decode("utf-8")
    start = text.find("<svg")
    return text[start:] if start >= 0 else text


def diagram(
    source: str | Path | RewardTree,
    update: int | None = None,
    features: Sequence[str] | str | None = None,
    graph_id: str = "tree",
) -> graphviz.Digraph:
    """The diagram of a tree JSON, a run's tree (update `update`) or a RewardTree, optionally cut to
    the subtree on `features`."""
    from jetx.viz.report_data import load_tree, parse_features

    if isinstance(source, RewardTree):
        tree, where = source, None
    else:
        tree, where = load_tree(source, update)
    names = parse_features(features, tree.feature_names)
    if names:
        sub = feature_subtree(tree, names)
        title = f"subtree on {', '.join(names)}: {sub.tree.n_leaves} of {leaves_text(tree.n_leaves)}"
        if where:
            title += f" ({where})"
        return tree_graph(sub, title=title, original=tree, graph_id=graph_id)
    title = f"reward tree, {leaves_text(tree.n_leaves)}" + (f" ({where})" if where else "")
    return tree_graph(tree, title=title, graph_id=graph_id)


def tree_bytes(
    source: str | Path | RewardTree,
    fmt: str,
    update: int | None = None,
    features: Sequence[str] | str | None = None,
) -> bytes:
    """The diagram of a tree (as `diagram`) in `fmt` (one of FORMATS): the file's content, to write.

    JetxError for an unknown format, unknown features, missing runs or updates and a missing `dot`.
    """
    if fmt not in FORMATS:
        raise JetxError(f"unknown diagram format {fmt!r}; use one of: {', '.join(FORMATS)}")
    graph = diagram(source, update=update, features=features)
    return graph.source.encode("utf-8") if fmt == "dot" else pipe(graph, fmt)


def render_tree(
    source: str | Path | RewardTree,
    out: str | Path | None = None,
    update: int | None = None,
    features: Sequence[str] | str | None = None,
) -> str | Path:
    """Draw a reward tree to `out` (svg, pdf, png or dot by extension), for Python callers.

    Without `out`, returns the dot source text instead of writing a file. With `out`, writes
    `tree_bytes(...)` atomically (`jetx.fs`: a failed write leaves any previous file as it was) and
    returns the path. Bad output paths, unknown formats, unknown features, missing runs or updates and a
    missing `dot` raise JetxError before anything is written.
    """
    if out is None:
        return diagram(source, update=update, features=features).source
    fmt = output_format(out)
    check_output_path(out)
    return write_bytes_atomic(out, tree_bytes(source, fmt, update=update, features=features))


def leaf_names_in_svg(svg: str) -> list[str]:
    """Every 'leaf N' text in an SVG diagram (for checks that each leaf is named)."""
    import re

    return re.findall(r">leaf (\d+)<", svg)


__all__ = [
    "DOT_INSTALL_HINT", "FORMATS", "Subtree", "collapsed_reward", "diagram", "feature_subtree",
    "leaf_names_in_svg", "output_format", "render_tree", "subtree_leaves", "svg_text", "tree_bytes", "tree_graph",
]
