"""Plain-text export of a reward tree: indented rules, one line per node (reads `RewardTree` only)."""

from __future__ import annotations

from jetx.trainer.reward.tree import RewardTree, format_threshold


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
        text = f"{'|   ' * depth}leaf {leaf}: reward {tree.value[node]:+.{reward_digits}f}"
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
