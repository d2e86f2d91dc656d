"""Explanations of reward trees: trace every leaf reward back to trajectories and preferences.

Modules, one job each:

* `source`: `ExplainSource`, a tree with the data and preferences behind it (`load_run_source`, `load_files`,
  `load_source`);
* `graph`: the preference graph as a networkx DiGraph;
* `leaf`: `leaf_trace`, how eq. reward_prediction produced a leaf's reward;
* `compare`: `compare_leaves`, the preferences that make one leaf worth more than another;
* `story`: `story`, a trajectory as a nested program (paper Figure 7c);
* `counterfactual`: `explain_step`, the smallest change that would have earned a timestep more reward;
* `summary`: `tree_summary`, rules, feature usage and the oracle's features;
* `experts`: `compare_experts`, how a run's annotators agree, contradict themselves and differ in their trees;
* `terms`: a leaf's reward term by term (constant or linear), with units and clip ranges;
* `verify`: exact reward ranges over regions of feature space (`jetx verify`);
* `command`: `explanation` / `render`, what `jetx explain` (`jetx.commands.explain`) calls.

Every report has `to_text()`, `to_markdown()` and `to_dict()`.
"""

from jetx.explain.command import explanation, render
from jetx.explain.compare import LeafComparison, compare_leaves
from jetx.explain.counterfactual import StepExplanation, explain_step
from jetx.explain.graph import preference_graph
from jetx.explain.leaf import LeafTrace, leaf_trace
from jetx.explain.source import ExplainSource, load_files, load_run_source, load_source, source_from_arrays
from jetx.explain.story import Story, story
from jetx.explain.summary import TreeSummary, tree_summary

__all__ = [
    "ExplainSource", "LeafComparison", "LeafTrace", "StepExplanation", "Story", "TreeSummary",
    "compare_leaves", "explain_step", "explanation", "leaf_trace", "load_files",
    "load_run_source", "load_source", "preference_graph", "render", "source_from_arrays", "story", "tree_summary",
]
