"""`jetx report`: one self-contained HTML file about one or several runs.

The file embeds plotly's JavaScript once and every figure's data, and inlines the Graphviz diagrams as
SVG, so it opens offline in any browser and can be mailed around. Sections, in order:

1. overview: the runs, their state and sizes;
2. learning curves (paper Figure 4 a-e), several runs pooled into medians and interquartile bands;
3. the reward tree diagram, and the subtree on the chosen features (Figure 7a, 7d);
4. predicted against oracle reward of every timestep, by leaf (Figure 7b);
5. trajectories as feature time series coloured by oracle regret (Figure 5);
6. the 2D partition on the chosen features with the trajectories over it (Figure 7d);
7. the nested-program story of chosen trajectories (Figure 7c), from `jetx.explain`;
8. experts, only when the first run has answers from two or more annotators (`jetx.viz.experts`);
9. configuration and versions.

Sections 3, 4, 6 and 7 are about one run's tree: the first run given that has one (its update
`update`, default the last).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
from plotly.offline import get_plotlyjs

from jetx import escape
from jetx.errors import JetxError
from jetx.fs import check_output_path, write_text_atomic
from jetx.trainer.reward.tree import RewardTree
from jetx.viz.colors import RewardScale, format_number, leaves_text, reward_text
from jetx.viz.report_data import RunData, load_report_data, parse_features
from jetx.viz.plots import (
    learning_curves,
    partition_plot,
    reward_scatter,
    reward_timeline,
    trajectory_plot,
)
from jetx.viz.trees import feature_subtree, require_dot, svg_text, tree_graph

SECTIONS = (
    ("overview", "Overview"),
    ("learning", "Learning curves"),
    ("tree", "Reward tree"),
    ("rewards", "Predicted vs oracle reward"),
    ("trajectories", "Trajectories"),
    ("partition", "Partition"),
    ("explanations", "Explanations"),
    ("config", "Configuration and versions"),
)

_PLOT_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "png"}}

REPORT_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0; color: #1d1d1f;
       background: #fafafa; }
header { background: #14213d; color: #fff; padding: 14px 28px; }
header h1 { margin: 0; font-size: 22px; font-weight: 600; }
header p { margin: 4px 0 0; opacity: 0.8; font-size: 13px; }
nav { position: sticky; top: 0; z-index: 10; background: #fff; border-bottom: 1px solid #ddd;
      padding: 6px 28px; font-size: 13px; }
nav a { margin-right: 16px; color: #14213d; text-decoration: none; }
nav a:hover { text-decoration: underline; }
main { max-width: 1320px; margin: 0 auto; padding: 8px 28px 40px; }
section { background: #fff; border: 1px solid #e3e3e3; border-radius: 6px; margin: 18px 0; padding: 8px 18px 16px; }
section h2 { font-size: 18px; margin: 10px 0 6px; }
section h3 { font-size: 15px; margin: 14px 0 4px; }
p.caption { color: #555; font-size: 13px; margin: 2px 0 8px; max-width: 980px; }
p.note { color: #8a5a00; background: #fff7e6; border-left: 3px solid #f0b429; padding: 6px 10px; font-size: 13px; }
.diagram { overflow-x: auto; border: 1px solid #eee; padding: 6px; text-align: center; }
.diagram svg { height: auto; }  /* natural size; big trees scroll sideways */
table.kv { border-collapse: collapse; font-size: 13px; margin: 6px 0 12px; }
table.kv td, table.kv th { border-bottom: 1px solid #eee; padding: 3px 12px 3px 0; text-align: left;
                           vertical-align: top; }
table.kv th { color: #555; font-weight: 600; }
pre.program { background: #f6f8fa; border: 1px solid #e1e4e8; border-radius: 4px; padding: 10px 12px;
              font-size: 12.5px; line-height: 1.5; overflow-x: auto; }
pre.program span.leafline { padding: 0 4px; border-radius: 3px; }
code { font-size: 12.5px; }
.columns { display: flex; flex-wrap: wrap; gap: 8px 48px; align-items: flex-start; }
details summary { cursor: pointer; margin: 8px 0; font-weight: 600; }
.story { margin-bottom: 22px; }
table.data { border-collapse: collapse; font-size: 13px; margin: 6px 0 12px; }
table.data td, table.data th { border: 1px solid #e6e6e6; padding: 3px 8px; text-align: right; }
table.data th { background: #f4f5f7; font-weight: 600; }
table.data td.l, table.data th.l { text-align: left; }
tr.paper td { color: #666; font-style: italic; }
"""


def _figure_html(fig: go.Figure, div_id: str) -> str:
    """A figure as a <div> plus the script that draws it (plotly.js itself is embedded once)."""
    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=_PLOT_CONFIG)


def _kv_table(rows: Sequence[tuple[str, Any]]) -> str:
    cells = []
    for key, value in rows:
        if isinstance(value, (dict, list)):
            text = json.dumps(value, sort_keys=True)
        elif isinstance(value, float):
            text = format_number(value, 4)
        else:
            text = str(value)
        cells.append(f"<tr><th>{escape.html_text(str(key))}</th><td><code>{escape.html_text(text)}</code></td></tr>")
    return '<table class="kv">' + "".join(cells) + "</table>"


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}"><h2>{escape.html_text(title)}</h2>\n{body}\n</section>'


def _note(text: str) -> str:
    return f'<p class="note">{escape.html_text(text)}</p>'


def _caption(markup: str) -> str:
    """A caption paragraph of `markup` (HTML: names in it already escaped)."""
    return f'<p class="caption">{markup}</p>'


def _code(name: str) -> str:
    """A name from the store (a feature, a run) as inline code."""
    return f"<code>{escape.html_text(name)}</code>"


def default_partition_features(data: RunData) -> list[str]:
    """The two features a partition plot shows by default: the tree's first two split features, topped
    up with the task oracle's features."""
    names = data.require_tree().used_features()[:2]
    try:
        from jetx.trainer.flight.oracles import ORACLE_FEATURES

        extra = ORACLE_FEATURES.get(data.task or "", [])
    except ImportError:  # oracles unavailable: fill from the feature list
        extra = []
    for name in list(extra) + list(data.feature_names):
        if len(names) >= 2:
            break
        if name in data.feature_names and name not in names:
            names.append(name)
    return names


# -- the story section ------------------------------------------------------------------------------


def _story_html(run: RunData, traj_id: int, tree: RewardTree, explain_source: Any) -> str:
    """One trajectory's nested program (from jetx.explain), its leaf lines tinted by reward."""
    from jetx.explain.story import story

    st = story(explain_source, traj_id).to_dict()
    scale = RewardScale.of_tree(tree)
    lines = []
    for pl in st["program"]:
        text = escape.html_text("  " * int(pl["depth"]) + pl["text"])
        if pl["kind"] == "leaf" and pl.get("segment") is not None:
            reward = st["segments"][pl["segment"]]["reward"]
            text = (f'{escape.html_text("  " * int(pl["depth"]))}<span class="leafline" style="background:'
                    f'{scale.css(reward, 0.35)}">{escape.html_text(pl["text"])}</span>')
        lines.append(text)
    ret = f"return {reward_text(st['predicted_return'])}"
    if st.get("oracle_return") is not None:
        ret += f" (oracle {reward_text(st['oracle_return'])})"
    lines.append(escape.html_text(ret))
    head = (f"trajectory {st['traj']}, {st['length']} steps: predicted return "
            f"{reward_text(st['predicted_return'])}")
    if st.get("oracle_return") is not None:
        head += f", oracle return {reward_text(st['oracle_return'])}"
    if st.get("g") is not None:
        head += f", return estimate g {reward_text(st['g'])}"
    notes = "".join(_note(n) for n in st.get("notes", []))
    fig = _figure_html(reward_timeline(run, traj_id), f"story-plot-{traj_id}")
    visited = ", ".join(map(str, st["leaves_visited"]))
    return (f'<div class="story" id="story-{traj_id}"><h3>Trajectory {traj_id}</h3>'
            f'{_caption(escape.html_text(head) + " &middot; leaves visited: " + visited)}'
            f'{fig}<pre class="program">' + "\n".join(lines) + f"</pre>{notes}</div>")


# -- the report -------------------------------------------------------------------------------------


def check_report_output(out: str | Path) -> Path:
    """`out` as a report file: an .html (.htm) name in an existing folder; JetxError otherwise."""
    if Path(out).suffix.lower() not in (".html", ".htm"):
        raise JetxError(f"{out}: a report is an HTML file; give a name ending in .html")
    return check_output_path(out)


def build_report(runs: str | Path | Sequence[str | Path], out: str | Path, **options: Any) -> Path:
    """Write `report_html(runs, **options)` to `out`, for Python callers; returns the path written.

    `out` is checked first (`check_report_output`) and written atomically (`jetx.fs`: a failed write
    leaves any previous file as it was); `options` are `report_html`'s keyword arguments.
    """
    check_report_output(out)
    return write_text_atomic(out, report_html(runs, **options))


def report_html(
    runs: str | Path | Sequence[str | Path],
    traj: Sequence[int] = (),
    features: str | Sequence[str] | None = None,
    series: str | Sequence[str] | None = None,
    update: int | None = None,
    window: int = 1,
    title: str | None = None,
) -> str:
    """The HTML report of `runs` (`jetx report` writes it): one self-contained page.

    Args:
        runs: one run folder or several (several are overlaid in the learning curves).
        traj: trajectory ids to explain (default: the one with the highest predicted return).
        features: the two features of the partition plot and subtree diagram (default: the tree's first
            two split features).
        series: features of the trajectory time series (default: the task oracle's).
        update: which update's tree the tree sections show (default the last).
        window: sliding window (episodes) of the learning-curve statistics.
        title: the page title.

    Every input problem (a run that is missing or has no updates yet, an update out of range, unknown
    features or trajectories) raises JetxError.
    """
    paths = [runs] if isinstance(runs, (str, Path)) else list(runs)
    if not paths:
        raise JetxError("no runs given")
    require_dot()
    datas = [load_report_data(p, update=update if i == 0 else None) for i, p in enumerate(paths)]
    detail = next((d for d in datas if d.tree is not None), None)

    parts: dict[str, str] = {"overview": _overview(datas, detail), "learning": _learning_section(datas, window)}
    if detail is None:
        for sid in ("tree", "rewards", "partition", "explanations"):
            parts[sid] = _note("None of the runs has a reward tree (NN runs have no rules to draw or explain).")
    else:
        parts.update(_tree_parts(detail, features, [int(t) for t in traj]))
    trajectories_run = detail if detail is not None else datas[0]
    parts["trajectories"] = (
        _caption("Feature time series of every stored trajectory, coloured blue (no regret) to red (as bad "
                 "as a random agent) by oracle regret, as in the paper's Figure 5; the trajectory with the "
                 "highest predicted return is dashed black, explained ones solid black.")
        + _figure_html(trajectory_plot(trajectories_run, features=series,
                                       highlight=[] if detail is None else [int(t) for t in traj]),
                       "plot-trajectories")
    )
    parts["config"] = _config_section(datas, detail)
    sections = SECTIONS
    experts = _experts_section(datas[0])
    if experts is not None:  # optional: a run labelled by several experts (jetx label)
        parts["experts"] = experts
        sections = SECTIONS[:-1] + (("experts", "Experts"),) + SECTIONS[-1:]
    heading = title or ("jetx report: " + ", ".join(d.name for d in datas[:4]) + (" ..." if len(datas) > 4 else ""))
    return _page(heading, sections, parts)


def _page(heading: str, sections: Sequence[tuple[str, str]], parts: dict[str, str]) -> str:
    """The whole HTML document: header, navigation and the sections in order."""
    nav = "".join(f'<a href="#{sid}">{escape.html_text(t)}</a>' for sid, t in sections)
    body = "\n".join(_section(sid, t, parts[sid]) for sid, t in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{escape.html_text(heading)}</title>"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<style>{REPORT_CSS}</style>"
        # plotly.js, embedded once for all figures: the file needs no network
        f"<script type=\"text/javascript\">{get_plotlyjs()}</script></head><body>"
        f"<header><h1>{escape.html_text(heading)}</h1><p>generated {time.strftime('%Y-%m-%d %H:%M')} by jetx "
        f"{escape.html_text(_jetx_version())}</p></header><nav>{nav}</nav><main>{body}</main></body></html>\n"
    )


def _learning_section(datas: list[RunData], window: int) -> str:
    return (
        _caption("Online metrics after every episode, as in the paper's Figure 4: (a) oracle regret ratio "
                 "of the online trajectory (lower is better), (b) leaves of the tree, (c) 0-1 loss on the "
                 "preference graph, (d) Pearson correlation of per-step rewards and (e) Kendall tau of "
                 "trajectory returns with the oracle's on the evaluation data.")
        + ("" if any(d.metrics for d in datas) else
           _note("No run recorded per-episode metrics (runs made by jetx train record them after every episode)."))
        + _figure_html(learning_curves(datas, window=window), "plot-learning")
    )


def _rewards_caption(tree: RewardTree) -> str:
    """What the predicted-vs-oracle plot shows, for the kind of leaves this tree has."""
    text = ("Every stored timestep: the oracle's reward against the tree's, each point coloured by the "
            "reward the tree gives that step (the colour scale of the diagram). ")
    if tree.n_leaves == 1 and not tree.has_linear_leaves:
        return text + "The tree is a single constant leaf: every step gets the same reward, one horizontal line."
    if tree.has_linear_leaves:
        text += ("A constant leaf predicts one value, so its timesteps lie on a horizontal line; a linear leaf's "
                 "reward changes with its slope features within its clip ranges, so its timesteps spread up and "
                 "down. ")
    else:
        text += "A leaf predicts one value, so its timesteps lie on a horizontal line. "
    return text + ("A leaf whose points spread widely along the oracle axis rewards alike steps the oracle tells "
                   "apart: a candidate for a further split.")


def _tree_parts(detail: RunData, features: str | Sequence[str] | None, traj_ids: list[int]) -> dict[str, str]:
    """The sections about the detail run's tree: diagram, predicted vs oracle, partition, explanations."""
    tree = detail.require_tree()
    names = (parse_features(features, tree.feature_names) if features is not None
             else default_partition_features(detail))
    if len(names) != 2:
        raise JetxError(f"--features: the report's partition plot needs exactly two features, got {len(names)}")
    for t in traj_ids:
        detail.rows_of(t)  # JetxError listing the valid ids
    linear = " (a linear leaf by its mean reward; hover for its formula)" if tree.has_linear_leaves else ""
    return {
        "tree": _tree_section(detail, names),
        "rewards": _caption(_rewards_caption(tree)) + _figure_html(reward_scatter(detail), "plot-rewards"),
        "partition": (
            _caption(f"The subtree on {_code(names[0])} and {_code(names[1])} as regions of the "
                     f"plane, coloured by reward on the tree's scale{linear} and numbered as in the subtree "
                     "diagram; regions that split further on other features show their time-weighted reward. "
                     "Grey: every stored trajectory; dashed: the highest predicted return.")
            + _figure_html(partition_plot(detail, names, highlight=traj_ids), "plot-partition")
        ),
        "explanations": _explanations(detail, traj_ids),
    }


def _experts_section(run: RunData) -> str | None:
    """The experts comparison of a run with several annotators (None for a single annotator)."""
    from jetx.viz.experts import experts_html

    return experts_html(run.path)


def _jetx_version() -> str:
    from jetx import __version__

    return __version__


def _overview(datas: list[RunData], detail: RunData | None) -> str:
    rows = []
    for d in datas:
        last = d.metrics[-1] if d.metrics else {}
        orr = last.get("orr")
        rows.append(
            "<tr>" + "".join(f"<td>{escape.html_text(str(c))}</td>" for c in (
                d.name, d.group, d.status, d.traj_ids.size, d.n_preferences, d.n_updates,
                d.tree.n_leaves if d.tree is not None else "-",
                format_number(orr, 3) if isinstance(orr, (int, float)) else "-",
            )) + "</tr>"
        )
    head = "".join(f"<th>{h}</th>" for h in ("run", "task / model", "status", "trajectories", "preferences",
                                              "updates", "leaves (shown update)", "last online ORR"))
    text = f'<table class="kv"><tr>{head}</tr>{"".join(rows)}</table>'
    if detail is not None:
        up = detail.update
        text += _caption(
            f"Tree sections show <b>{escape.html_text(detail.name)}</b>, update {up.number} of {detail.n_updates}"
            + (f" (episode {up.episode})" if up.episode is not None else "")
            + (f"; learning curves pool all {len(datas)} runs." if len(datas) > 1 else ".")
        )
    return text


def _tree_section(detail: RunData, names: list[str]) -> str:
    tree = detail.require_tree()
    scale = RewardScale.of_tree(tree)
    title = f"{detail.name}, update {detail.update.number}: {leaves_text(tree.n_leaves)}"
    full = svg_text(tree_graph(tree, title=title,
                               scale=scale, graph_id="fulltree"))
    sub = feature_subtree(tree, names)
    part = svg_text(tree_graph(sub, title=f"subtree on {', '.join(names)}: {leaves_text(sub.tree.n_leaves)}",
                               scale=scale, graph_id="subtree"))
    return (
        _caption("Internal nodes hold a rule (left branch: the rule holds). Leaves show their number, reward (a "
                 "linear leaf: its formula, with the ranges its features are clipped to) and the timesteps and "
                 "trajectories of the training data in them, filled red (low) to blue (high) by their (mean) "
                 "reward.")
        + f'<div class="diagram" id="diagram-full">{full}</div>'
        + _caption(f"Paper Figure 7d: from the root, only the splits on {_code(names[0])} and "
                   f"{_code(names[1])} are kept; dashed leaves summarise subtrees that split on other "
                   "features, with their time-weighted reward.")
        + f'<div class="diagram" id="diagram-subtree">{part}</div>'
    )


def _explanations(detail: RunData, traj_ids: list[int]) -> str:
    tree = detail.require_tree()
    from jetx.explain.source import load_run_source

    note = ""
    if not traj_ids:
        best = int(detail.traj_ids[int(np.argmax(detail.predicted_returns()))])
        traj_ids = [best]
        note = _caption(f"No trajectories chosen (<code>--traj</code>): showing trajectory {best}, the highest "
                        "predicted return.")
    source = load_run_source(detail.path, detail.update.number)
    caption = _caption("Read top to bottom: which rules of the tree are active at each timestep (consecutive "
                       "timesteps in one leaf merged), the leaf's reward per step and in total, and the oracle's "
                       "reward beside it (paper Figure 7c). The plot shows the same trajectory's predicted reward "
                       "per timestep, labelled by leaf, with the oracle reward rescaled onto it in teal.")
    return note + caption + "".join(_story_html(detail, t, tree, source) for t in traj_ids)


def _config_section(datas: list[RunData], detail: RunData | None) -> str:
    from jetx.versions import versions

    out = []
    for i, d in enumerate(datas):
        rows: list[tuple[str, Any]] = [("folder", str(d.path)), ("status", d.status)]
        rows += sorted(d.config.items())
        if d.update is not None:
            up = d.update
            rows += [(f"update {up.number}: {k}", v) for k, v in (
                ("model", up.model_kind), ("episode", up.episode), ("leaves", up.n_leaves),
                ("0-1 loss", up.loss_01), ("NLL loss", up.loss_nll), ("fit seconds", up.fit_s)) if v is not None]
        # configuration and the versions the run recorded side by side; later runs fold away
        block = (f'<div class="columns"><div><h3>{escape.html_text(d.name)}: configuration</h3>{_kv_table(rows)}</div>'
                 f"<div><h3>versions recorded with the run</h3>{_kv_table(sorted(d.versions.items()))}</div>")
        if i == 0:
            block += f"<div><h3>versions making this report</h3>{_kv_table(sorted(versions().items()))}</div>"
        block += "</div>"
        out.append(block if i == 0 else f"<details><summary>{escape.html_text(d.name)}</summary>{block}</details>")
    return "".join(out)


__all__ = ["SECTIONS", "build_report", "check_report_output", "default_partition_features", "report_html"]
