"""Plain-text export of a reward tree: indented rules, one line per node (reads `RewardTree` only, and the
units of jetx's features)."""

from __future__ import annotations

from jetx.trainer.flight.features import feature_units
from jetx.trainer.reward.tree import RewardTree, format_threshold


def leaf_text(tree: RewardTree, leaf: int, digits: int = 3) -> str:
    """A leaf's reward in one line: '+2.100', or for a linear leaf
    '= 2.1 - 0.03 x dist  (dist in u, clipped to 20..80)': each slope is per unit of its feature, in the
    feature's own unit (jetx's feature set; other feature sets print no unit), and the feature is clipped
    to the range given (the leaf's training range) before it is multiplied."""
    clips = tree.leaf_clips(leaf)
    if not clips:
        return tree.leaf_formula(leaf, digits)
    units = feature_units(tree.feature_names)
    ranges = "; ".join(f"{name}{f' in {units[name]}' if name in units else ''}, clipped to "
                       f"{format_threshold(lo)}..{format_threshold(hi)}" for name, lo, hi in clips)
    return f"= {tree.leaf_formula(leaf, digits)}  ({ranges})"


def export_text(tree: RewardTree, reward_digits: int = 3, show_counts: bool = True) -> str:
    """The tree as indented rules, e.g.::

        alt < 50
        |   leaf 1: reward -9.41  (30 steps, 4 trajectories)
        alt >= 50
        |   dist < 43.3
        ...

    Args:
        tree: the tree to print.
        reward_digits: decimals of leaf rewards.
        show_counts: add the training timestep and trajectory counts of each leaf when known.
    """
    lines: list[str] = []

    def leaf_line(node: int, depth: int) -> None:
        leaf = int(tree.leaf_id[node])
        text = f"{'|   ' * depth}leaf {leaf}: reward {leaf_text(tree, leaf, reward_digits)}"
        prov = tree.provenance.get(leaf)
        if show_counts and prov is not None:
            text += f"  ({prov.total_steps} steps, {len(prov.traj)} trajectories)"
        lines.append(text)

    def walk(node: int, depth: int) -> None:
        if tree.feature[node] < 0:
            leaf_line(node, depth)
            return
        name = tree.feature_names[tree.feature[node]]
        thr = format_threshold(float(tree.threshold[node]))
        lines.append(f"{'|   ' * depth}{name} < {thr}")
        walk(int(tree.left[node]), depth + 1)
        lines.append(f"{'|   ' * depth}{name} >= {thr}")
        walk(int(tree.right[node]), depth + 1)

    walk(0, 0)
    return "\n".join(lines)
