"""Pictures of reward trees and runs: Graphviz tree diagrams, plotly figures and HTML reports.

From Python or a notebook::

    from jetx import viz
    run = viz.load_report_data("runs/chase-tree-0")  # read-only
    viz.learning_curves([run]).show()               # paper Figure 4 a-e
    viz.reward_scatter(run).show()                  # Figure 7b
    viz.trajectory_plot(run, ["alt", "dist"]).show()  # Figure 5
    viz.partition_plot(run, ["dist", "alt"]).show()   # Figure 7d
    viz.tree_graph(run.tree)                        # a graphviz.Digraph (renders inline in Jupyter)
    viz.render_tree("runs/chase-tree-0", "tree.svg", features="dist,alt")
    viz.build_report(["runs/chase-tree-0"], "report.html", traj=[191])  # or viz.report_html(...): the page

3D flights (`jetx.viz.scene`, docs/viewer.md)::

    view = viz.load_run_view("runs/chase-tree-0")   # trajectories with leaves, rewards (read-only)
    with viz.Viewer(view, port=8080) as v: ...       # web viewer (viz.serve blocks until Ctrl-C)
    viz.replay("runs/chase-tree-0", [191, 77], "replay.rrd")    # Rerun recording
    viz.replay("runs/chase-tree-0", [191], "sortie.acmi")       # Tacview flight file

Names are imported lazily so `import jetx.viz` stays cheap for the viewers that live here too.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "load_report_data": "jetx.viz.report_data",
    "load_tree": "jetx.viz.report_data",
    "RunData": "jetx.viz.report_data",
    "RewardScale": "jetx.viz.colors",
    "tree_graph": "jetx.viz.trees",
    "feature_subtree": "jetx.viz.trees",
    "Subtree": "jetx.viz.trees",
    "render_tree": "jetx.viz.trees",
    "tree_bytes": "jetx.viz.trees",
    "diagram": "jetx.viz.trees",
    "learning_curves": "jetx.viz.plots",
    "reward_scatter": "jetx.viz.plots",
    "trajectory_plot": "jetx.viz.plots",
    "trajectory_regret": "jetx.viz.plots",
    "partition_plot": "jetx.viz.plots",
    "reward_timeline": "jetx.viz.plots",
    "build_report": "jetx.viz.report",
    "report_html": "jetx.viz.report",
    # 3D viewers: web viewer, Rerun and Tacview replays
    "load_run_view": "jetx.viz.scene.run_view",
    "RunView": "jetx.viz.scene.run_view",
    "TrajView": "jetx.viz.scene.run_view",
    "Viewer": "jetx.viz.scene.viewer",
    "serve": "jetx.viz.scene.viewer",
    "replay": "jetx.viz.scene.replay",
    "write_rrd": "jetx.viz.scene.rerun_export",
    "write_acmi": "jetx.viz.scene.acmi",
    "read_acmi": "jetx.viz.scene.acmi",
    "Reference": "jetx.viz.scene.acmi",
    "make_sample_run": "jetx.viz.scene.sample_run",
    "jet_mesh": "jetx.viz.scene.mesh",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'jetx.viz' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
