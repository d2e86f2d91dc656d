"""Plain-text export of a reward tree: indented rules, one line per node and, under a linear leaf, one line
per slope in its feature's unit (reads `RewardTree` only)."""

from __future__ import annotations

from jetx import escape
from jetx.trainer.reward.slopes import slope_terms
from jetx.trainer.reward.tree import RewardTree, format_threshold


def leaf_text(tree: RewardTree, leaf: int, digits: int = 3) -> str:
    """A leaf's reward in one line: '+2.100', or for a linear leaf '= 2.1 - 0.03 x dist' (the features
    clipped as `slope_lines` says)."""
    formula = tree.leaf_formula(leaf, digits)
    return f"= {formula}" if tree.is_linear(leaf) else formula


def slope_lines(tree: RewardTree, leaf: int, digits: int = 3) -> list[str]:
    """One line per slope of a linear leaf, in the feature's unit with its clip range
    ('dist: -0.03 per u, clipped to 20..80 u'); [] for a constant leaf."""
    return [term.unit_text(digits) for term in slope_terms(tree, leaf)]


def export_text(tree: RewardTree, reward_digits: int = 3, show_counts: bool = True) -> str:
    """The tree as indented rules, e.g.::

        alt < 50
        |   leaf 1: reward -9.41  (30 steps, 4 trajectories)
        alt >= 50
        |   leaf 2: reward = 6.5 - 0.1 x dist
        |       dist: -0.1 per u, clipped to 43.3..80 u

    Args:
        tree: the tree to print.
        reward_digits: decimals of constant leaf rewards, significant digits of a linear leaf's numbers.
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
        lines.extend(f"{'|   ' * depth}    {line}" for line in slope_lines(tree, leaf, reward_digits))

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
    # one printable line per node, whatever a feature name holds (newlines, escape sequences)
    return "\n".join(escape.terminal(line) for line in lines)
