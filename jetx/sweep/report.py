"""`jetx sweep-report`: the tables, the HTML report and the PNG figures of a study.

From a sweep folder, any folder of run folders, or a folder of results files alone
(`jetx.sweep.aggregate.load_sweep`). Writes, next to the runs:

* ``table1.md`` / ``table1.csv`` (and ``sensitivity.md`` / ``.csv`` when a setting varies),
  `jetx.sweep.aggregate`;
* ``report.html``: one self-contained file (plotly.js embedded once, no network) with the overview,
  Table 1, Figure 4 (learning curves per task, median and IQR over repeats, of the base-point runs per
  model or, in a grid study, of every cell; `jetx.viz.plots.learning_curves`), Figure 5 (the evaluation
  rollouts of each task and model's best repeat by ORR, coloured by each rollout's regret), Figure 6 (per
  varied setting, ORR and final rank correlation against its values and the NN-minus-tree gap) and every
  run with its numbers;
* with ``img``: Figures 4 and 5 as PNG images per task (``NAME-fig4-TASK.png``, ``NAME-fig5-TASK.png``,
  `jetx.viz.png`), for Markdown documents.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

import plotly.graph_objects as go
import plotly.io as pio
from plotly.colors import qualitative
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from jetx import escape
from jetx.errors import JetxError
from jetx.fs import safe_filename, write_text_atomic
from jetx.sweep.aggregate import (
    FACTOR_LABELS,
    MODEL_LABELS,
    PAPER_REPEATS,
    GapPoint,
    SensitivityPoint,
    SweepData,
    factor_values,
    load_sweep,
    paper_number,
    sensitivity,
    status_counts,
    table1,
    table1_markdown,
    values_order,
    write_tables,
)
from jetx.sweep.results import RunRecord
from jetx.sweep.spec import format_value, same_value
from jetx.viz.report import REPORT_CSS

# Figure 4 comes from jetx.viz.plots.learning_curves, which colours groups by plotly's D3 palette in the
# order the runs are given; Figure 6 uses the same palette in the same (model) order, so colours agree.
_PALETTE = qualitative.D3
_CONFIG = {"displaylogo": False, "responsive": True}



def _fig_html(fig: go.Figure, div_id: str) -> str:
    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=_CONFIG)


def _div_id(prefix: str, name: str, index: int) -> str:
    """A figure's element id: `prefix-name` for a plain name, else `prefix-index` (plotly writes the id
    unescaped into an attribute and a script, so a task or setting name never goes there as it is)."""
    return f"{prefix}-{name}" if re.fullmatch(r"[A-Za-z0-9_.-]+", name) else f"{prefix}-{index}"


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}"><h2>{escape.html_text(title)}</h2>\n{body}\n</section>'


def _table(head: list[str], rows: list[list[str]], row_classes: list[str] | None = None, left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{escape.html_text(h)}</th>' for i, h in enumerate(head))
    body = []
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        tds = "".join(f'<td class="{"l" if i < left else ""}">{escape.html_text(c)}</td>' for i, c in enumerate(row))
        body.append(f"<tr{cls}>{tds}</tr>")
    return f'<table class="data"><tr>{th}</tr>{"".join(body)}</table>'


def _overview(data: SweepData) -> str:
    c = status_counts(data)
    planned = f" of {c['planned']} planned" if c.get("planned") else ""
    parts = [f"<p>{len(data.runs)} runs found{planned}: {c['complete']} finished and evaluated, "
             f"{c['not_evaluated']} finished without evaluation, {c['unfinished']} unfinished, "
             f"{c['failed']} failed. Tasks: {escape.html_text(', '.join(data.tasks()))}; models: "
             f"{escape.html_text(', '.join(data.models()))}.</p>"]
    if data.description:
        parts.append(f'<p class="caption">{escape.html_text(data.description)}</p>')
    if data.varied:
        base = ", ".join(f"{f} = {format_value(data.base.get(f))}" for f in data.varied)
        parts.append(f'<p class="caption">Varied settings: {escape.html_text(", ".join(data.varied))}; base point: '
                     f'{escape.html_text(base)}.</p>')
    if data.commit is not None:
        parts.append(f'<p class="caption">Results files of commit {escape.html_text(data.commit)}.</p>')
    if data.skipped_dirs:
        parts.append('<p class="note">Left out: ' + escape.html_text("; ".join(data.skipped_dirs[:8])) +
                     (f" and {len(data.skipped_dirs) - 8} more" if len(data.skipped_dirs) > 8 else "") + "</p>")
    if c["complete"] < len(data.runs):
        parts.append('<p class="note">Unfinished, unevaluated and failed runs are left out of every '
                     "statistic; re-run the same <code>jetx sweep</code> command to complete them.</p>")
    return "\n".join(parts)


def _table1_html(data: SweepData) -> str:
    rows = table1(data)
    if not rows:
        return '<p class="note">No finished runs at the base point.</p>'
    head = ["", *[f"{r.task.capitalize()} {MODEL_LABELS.get(r.model, r.model)}" for r in rows]]
    body = [["median ORR, jetx", *[paper_number(r.orr.median) for r in rows]],
            ["median ORR, paper", *[paper_number(r.paper_median) for r in rows]],
            ["IQR of ORR, jetx", *[f"{paper_number(r.orr.q1)} to {paper_number(r.orr.q3)}" for r in rows]],
            ["min ORR, jetx", *[paper_number(r.orr.minimum) for r in rows]],
            ["min ORR, paper", *[paper_number(r.paper_min) for r in rows]],
            [f"repeats, jetx (paper {PAPER_REPEATS})", *[str(r.orr.n) for r in rows]],
            ["median rank corr., jetx", *[paper_number(r.rank_corr.median) for r in rows]],
            ["evaluation noise of one run's ORR (bootstrap SE)", *[paper_number(r.eval_se) for r in rows]],
            ["every repeat (lowest first)",
             *[" ".join(paper_number(v) for v in sorted(v for _, v in r.values)) for r in rows]]]
    cap = ("Oracle regret ratio of each run's final reward model: (median oracle-agent return - median "
           "model-agent return) / (oracle - random), over <code>jetx eval</code> rollouts; lower is better, "
           "below 0 beats planning on the true reward. Median, interquartile range and minimum over repeats "
           "(seeds), and every repeat's value. Evaluation noise: the median over repeats of one run's bootstrap "
           "standard error of its ORR from its evaluation rollouts, the part of a cell's spread that more "
           "rollouts would remove.")
    return f'<p class="caption">{cap}</p>' + _table(head, body, ["", "paper", "", "", "paper", "", "", "", ""])


def _base_runs(data: SweepData, task: str) -> list[RunRecord]:
    order = {m: i for i, m in enumerate(data.models())}
    return sorted((r for r in data.runs if r.task == task and data.at_base(r) and r.episodes_done > 0),
                  key=lambda r: (order[r.model], r.seed))


@dataclass(frozen=True)
class _CellRun:
    """A run relabelled with its grid cell, so that learning curves pool the repeats of one cell."""

    run: RunRecord
    group: str

    @property
    def name(self) -> str:
        return self.run.name

    def metric_series(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        return self.run.metric_series(key)


def _cell_runs(data: SweepData, task: str) -> list[_CellRun]:
    """The task's runs with episodes, each labelled by model and its varied settings, in the grid's order."""
    order = {m: i for i, m in enumerate(data.models())}

    def key(r: RunRecord) -> tuple:
        return (order[r.model], values_order(r.settings.get(f) for f in data.varied), r.seed)

    runs = sorted((r for r in data.runs if r.task == task and r.episodes_done > 0), key=key)
    return [_CellRun(r, MODEL_LABELS.get(r.model, r.model) + ", " + ", ".join(
        f"{f} {format_value(r.settings.get(f))}" for f in data.varied)) for r in runs]


def curves_figure(data: SweepData, task: str, window: int) -> go.Figure | None:
    """Figure 4 of one task: learning curves, median and IQR over repeats, per model; in a study that
    varies settings, of every cell (every value of a single varied setting, every combination of several)."""
    from jetx.viz.plots import learning_curves

    runs: list[Any]
    if data.varied:
        runs = [c for c in _cell_runs(data, task) if c.run.metrics.get("episode")]
    else:
        runs = [r for r in _base_runs(data, task) if r.metrics.get("episode")]
    if not runs:
        return None
    fig = learning_curves(runs, window=window)
    what = ""
    if data.varied:
        what = "per grid cell; " if data.is_grid else f"per value of {escape.plotly(data.varied[0])}; "
    shown = escape.plotly(task.capitalize())
    fig.update_layout(title=dict(text=f"{shown}: learning curves ({len(runs)} runs; {what}median "
                                      f"and IQR over repeats, window {window})"))
    return fig


def _figures(data: SweepData, figure: Callable[[str], go.Figure | None], div: str, empty: str,
             caption: str) -> str:
    """Each task's figure under `caption` (div ids ``DIV-TASK``); a task whose figure cannot be drawn says
    why, one without one is left out, and `empty` stands where no task has one."""
    out = []
    for k, task in enumerate(data.tasks()):
        try:
            fig = figure(task)
        except JetxError as exc:
            out.append(f'<p class="note">{escape.html_text(task)}: {escape.html_text(str(exc))}</p>')
            continue
        if fig is not None:
            out.append(_fig_html(fig, _div_id(div, task, k)))
    if not out:
        return f'<p class="note">{empty}</p>'
    return f'<p class="caption">{caption}</p>' + "\n".join(out)


def _curves(data: SweepData, window: int) -> str:
    cap = ("Figure 4 a-e: online ORR of each episode's trajectory, leaves, 0-1 loss on the run's own "
           "preferences, and the reward (Pearson) and rank (Kendall tau) correlation with the oracle on "
           "the task's evaluation dataset, after every update.")
    return _figures(data, lambda task: curves_figure(data, task, window), "curves",
                    "No runs with episodes at the base point.", cap)


def _rollout_regret(ev: dict[str, Any]) -> np.ndarray:
    """Each evaluation rollout's oracle regret ratio (the ORR formula on its own return)."""
    ret = np.asarray(ev.get("returns_model") or [], dtype=np.float64)
    o, r = ev.get("median_return_oracle"), ev.get("median_return_random")
    if o is None or r is None or o == r:
        return np.full(ret.shape, np.nan)
    return (o - ret) / (o - r)


def trajectory_figure(data: SweepData, task: str) -> go.Figure | None:
    """Figure 5 of one task: per model (columns), the evaluation rollouts of its best repeat by ORR,
    one row per recorded feature against time, each rollout coloured by its own regret ratio (blue
    low, red high, clipped to [0, 1]); dashed black: the rollout with the highest predicted return."""
    from plotly.colors import sample_colorscale

    from jetx.viz.colors import REGRET_COLORSCALE

    best: list[RunRecord] = []
    for model in data.models():
        group = [r for r in data.runs if r.task == task and r.model == model and data.at_base(r) and r.complete
                 and (r.evaluation or {}).get("series_model")]
        if group:
            best.append(min(group, key=lambda r: (r.orr, r.seed)))
    if not best:
        return None
    feats = list(best[0].evaluation["series_features"])  # type: ignore[index]
    titles = [f"{escape.plotly(MODEL_LABELS.get(r.model, r.model))} (seed {r.seed}, ORR {paper_number(r.orr)})"
              for r in best]
    fig = make_subplots(rows=len(feats), cols=len(best), shared_xaxes=True, column_titles=titles,
                        horizontal_spacing=0.04, vertical_spacing=0.05)
    n_bins = 11
    colours = sample_colorscale(REGRET_COLORSCALE, list((np.arange(n_bins) + 0.5) / n_bins))
    for col, run in enumerate(best, start=1):
        ev = run.evaluation or {}
        series = ev["series_model"]
        regret = _rollout_regret(ev)
        bins = np.minimum((np.clip(np.nan_to_num(regret, nan=1.0), 0, 1) * n_bins).astype(int), n_bins - 1)
        pred = np.asarray(ev.get("predicted_returns_model") or [], dtype=np.float64)
        top = int(np.argmax(pred)) if pred.size == len(series) and pred.size else None
        for row, name in enumerate(feats, start=1):
            for b in range(n_bins):
                members = np.flatnonzero(bins == b)
                if not members.size:
                    continue
                xs, ys = [], []
                for k in members:
                    y = series[k][row - 1]
                    xs += list(range(len(y))) + [None]
                    ys += list(y) + [None]
                fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", line=dict(color=colours[b], width=1),
                                         opacity=0.7, showlegend=False, hoverinfo="skip"), row=row, col=col)
            if top is not None:
                y = series[top][row - 1]
                fig.add_trace(go.Scatter(x=list(range(len(y))), y=y, mode="lines", name="highest predicted return",
                                         line=dict(color="black", width=2, dash="dash"), legendgroup="best",
                                         showlegend=row == 1 and col == 1), row=row, col=col)
            if col == 1:
                fig.update_yaxes(title_text=escape.plotly(name), row=row, col=col)
        fig.update_xaxes(title_text="timestep", row=len(feats), col=col)
    fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", showlegend=False, hoverinfo="skip",
                             marker=dict(colorscale=REGRET_COLORSCALE, cmin=0, cmax=1, color=[0.5],
                                         colorbar=dict(title=dict(text="rollout<br>ORR", side="right"),
                                                       thickness=12, len=0.6))), row=1, col=1)
    n = len(best[0].evaluation["series_model"])  # type: ignore[index]
    shown = escape.plotly(task.capitalize())
    fig.update_layout(title=dict(text=f"{shown}: {n} evaluation rollouts of each model's best repeat "
                                      "by ORR, coloured by each rollout's ORR", x=0.01),
                      height=200 * len(feats) + 140, template="plotly_white", margin=dict(l=70, r=30, t=90, b=50),
                      legend=dict(orientation="h", y=-0.12, x=0.0))
    return fig


def _trajectories(data: SweepData) -> str:
    cap = ("Figure 5: the final agents' evaluation rollouts (the same initial conditions for every model), "
           "coloured by each rollout's oracle regret ratio; dashed black: the rollout whose return the "
           "model predicts highest. The oracle and random agents' rollouts are not part of a run's result.")
    return _figures(data, lambda task: trajectory_figure(data, task), "traj",
                    "No evaluation recorded rollout series (runs evaluated before they were kept).", cap)


def sensitivity_figure(data: SweepData, factor: str, points: list[SensitivityPoint],
                       gaps: list[GapPoint]) -> go.Figure:
    """Figure 6 for one setting: ORR (top) and rank correlation (bottom) per task, and the NN-tree gap."""
    tasks = data.tasks()
    values = factor_values(data, factor)
    labels = [(f"<b>{escape.plotly(format_value(v))}</b>" if same_value(v, data.base.get(factor))
               else escape.plotly(format_value(v))) for v in values]
    titles = [escape.plotly(t.capitalize()) for t in tasks] + ["NN - tree (mean over tasks)"]
    fig = make_subplots(rows=2, cols=len(tasks) + 1, subplot_titles=titles, shared_xaxes=True,
                        horizontal_spacing=0.05, vertical_spacing=0.1)
    models = [m for m in data.models() if any(p.model == m for p in points if p.factor == factor)]
    for row, metric in ((1, "orr"), (2, "rank_corr")):
        for col, task in enumerate(tasks, start=1):
            for k, model in enumerate(models):
                xs, ys, lo, hi = [], [], [], []
                for i, v in enumerate(values):
                    p = next((q for q in points if q.factor == factor and q.task == task and q.model == model
                              and same_value(q.value, v)), None)
                    s = None if p is None else getattr(p, metric)
                    if s is None or s.median is None:
                        continue
                    xs.append(i + 0.08 * (k - (len(models) - 1) / 2))  # side by side, not on top
                    ys.append(s.median)
                    lo.append(s.median - (s.q1 if s.q1 is not None else s.median))
                    hi.append((s.q3 if s.q3 is not None else s.median) - s.median)
                if not xs:
                    continue
                colour = _PALETTE[data.models().index(model) % len(_PALETTE)]
                fig.add_trace(go.Scatter(
                    x=xs, y=ys, mode="lines+markers", name=escape.plotly(MODEL_LABELS.get(model, model)),
                    legendgroup=escape.plotly(model),
                    showlegend=(row == 1 and col == 1), line=dict(color=colour, width=2),
                    error_y=dict(type="data", symmetric=False, array=hi, arrayminus=lo, thickness=1.2, width=3),
                    hovertemplate=f"{escape.plotly(f'{task} {model}')}<br>%{{y:.3f}}<extra></extra>"), row=row, col=col)
        gap_x, gap_y = [], []
        for i, v in enumerate(values):
            g = next((q for q in gaps if q.factor == factor and same_value(q.value, v)), None)
            val = None if g is None else (g.orr_gap if metric == "orr" else g.rank_corr_gap)
            if val is not None:
                gap_x.append(i)
                gap_y.append(val)
        gcol = len(tasks) + 1
        if gap_x:
            fig.add_trace(go.Scatter(x=gap_x, y=gap_y, mode="lines+markers", name="NN - tree", legendgroup="gap",
                                     showlegend=(row == 1), line=dict(color="#444444", width=2, dash="dot"),
                                     hovertemplate="NN - tree: %{y:.3f}<extra></extra>"), row=row, col=gcol)
        fig.add_hline(y=0.0, line=dict(color="#aaaaaa", width=1), row=row, col=gcol)
    for col in range(1, len(tasks) + 2):
        fig.update_xaxes(tickvals=list(range(len(values))), ticktext=labels, range=[-0.5, len(values) - 0.5],
                         row=2, col=col, title_text=escape.plotly(factor))
        fig.update_xaxes(tickvals=list(range(len(values))), ticktext=labels, range=[-0.5, len(values) - 0.5],
                         row=1, col=col)
    fig.update_yaxes(title_text="ORR (lower is better)", row=1, col=1)
    fig.update_yaxes(title_text="rank correlation", row=2, col=1)
    fig.update_layout(title=dict(text=f"Sensitivity to {escape.plotly(FACTOR_LABELS.get(factor, factor))}", x=0.01),
                      height=520, template="plotly_white", margin=dict(l=60, r=20, t=80, b=60),
                      legend=dict(orientation="h", y=-0.18, x=0.0))
    return fig


def _sensitivity(data: SweepData) -> str:
    if not data.varied:
        return '<p class="caption">Nothing varies across these runs (a Table 1 sweep).</p>'
    points, gaps = sensitivity(data)
    cap = ("Figure 6: median and interquartile range over repeats of the final ORR and rank correlation "
           "against each varied setting, every other setting at base (bold label). Right: NN median minus "
           "tree median, averaged over the tasks that have both.")
    figs = [_fig_html(sensitivity_figure(data, f, points, gaps), _div_id("sens", f, k))
            for k, f in enumerate(data.varied)]
    return f'<p class="caption">{cap}</p>' + "\n".join(figs)


def _runs_table(data: SweepData) -> str:
    head = ["run", "task", "model", "seed", *data.varied, "status", "episodes", "ORR", "rank corr.", "leaves",
            "wall s", "peak MB"]
    rows = []
    for r in sorted(data.runs, key=lambda r: r.name):
        rows.append([r.name, r.task, r.model, str(r.seed), *[format_value(r.settings.get(f)) for f in data.varied],
                     "failed" if r.error else r.status, f"{r.episodes_done}/{r.episodes}", paper_number(r.orr),
                     paper_number(r.rank_corr), "-" if r.n_leaves is None else str(r.n_leaves),
                     "-" if r.wall_s is None else f"{r.wall_s:.0f}",
                     "-" if r.max_rss_mb is None else f"{r.max_rss_mb:.0f}"])
    return _table(head, rows, left=3 + len(data.varied))


def default_window(data: SweepData) -> int:
    """Sliding window of the learning curves: about a twentieth of a run (10 at 200 episodes)."""
    episodes = max((r.episodes for r in data.runs), default=1)
    return max(1, episodes // 20)


def build_sweep_report(data: SweepData, out: str | Path, window: int | None = None) -> Path:
    """Write the report to `out` (.html) and return its path."""
    out = Path(out)
    if window is not None and window < 1:
        raise JetxError(f"--window must be at least 1, got {window}")
    win = window or default_window(data)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise JetxError(f"{out.parent}: cannot create folder ({exc.strerror})") from None
    body = "\n".join([
        _section("overview", "Overview", _overview(data)),
        _section("table1", "Table 1: oracle regret ratio", _table1_html(data)),
        _section("curves", "Figure 4: learning curves", _curves(data, win)),
        _section("trajectories", "Figure 5: trajectories", _trajectories(data)),
        _section("sensitivity", "Figure 6: sensitivity", _sensitivity(data)),
        _section("runs", "Runs", _runs_table(data)),
    ])
    stamp = time.strftime("%Y-%m-%d %H:%M")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>jetx sweep {escape.html_text(data.name)}</title>"
            f"<style>{REPORT_CSS}</style><script type='text/javascript'>{get_plotlyjs()}</script></head><body>"
            f"<header><h1>jetx sweep: {escape.html_text(data.name)}</h1><p>{escape.html_text(str(data.folder))}, "
            f"{stamp}</p></header><main>{body}</main></body></html>")
    return write_text_atomic(out, page)


def write_figures(data: SweepData, folder: str | Path, window: int | None = None) -> dict[str, Path]:
    """Figures 4 and 5 of every task as PNG files in `folder` (``NAME-fig4-TASK.png``, ``NAME-fig5-TASK.png``)."""
    from jetx.viz.png import write_png

    folder = Path(folder)
    win = window or default_window(data)
    paths: dict[str, Path] = {}
    name = safe_filename(data.name)  # a sweep's name is a folder name: only a sanitised one makes file names
    for task in data.tasks():
        fig = curves_figure(data, task, win)
        if fig is not None:
            paths[f"fig4_{task}"] = write_png(fig, folder / f"{name}-fig4-{task}.png", width=1600, height=380)
        fig = trajectory_figure(data, task)
        if fig is not None:
            paths[f"fig5_{task}"] = write_png(fig, folder / f"{name}-fig5-{task}.png", width=1400)
    return paths


@dataclass(frozen=True)
class SweepReport:
    """What `sweep_report` wrote and found.

    Attributes:
        paths: every written file by role ('table1_md', 'table1_csv', ..., 'html', 'fig4_TASK', 'fig5_TASK').
        table1: Table 1 as Markdown.
        counts: the runs' status counts (`jetx.sweep.aggregate.status_counts`).
        varied: the settings that vary across the runs.
        skipped: what was left out and why, one line each.
        commit: the commit of the results reported.
    """

    paths: dict[str, Path]
    table1: str
    counts: dict[str, int]
    varied: list[str]
    skipped: list[str]
    commit: str | None


def sweep_report(folder: str | Path, out: str | Path | None = None, window: int | None = None,
                 img: str | Path | None = None, commit: str | None = None) -> SweepReport:
    """`jetx sweep-report`: tables next to the runs, the HTML report at `out` (default FOLDER/report.html)
    and, with `img`, the PNG figures there. `commit` picks the commit of a results folder (default: the
    one most files share)."""
    html_path = Path(out) if out is not None else Path(folder) / "report.html"
    if html_path.suffix.lower() not in (".html", ".htm"):
        raise JetxError(f"--out {html_path}: the report is HTML; give a .html file")
    data = load_sweep(folder, commit=commit)
    paths = write_tables(data, Path(folder))
    paths["html"] = build_sweep_report(data, html_path, window=window)
    if img is not None:
        paths.update(write_figures(data, img, window))
    return SweepReport(paths, table1_markdown(table1(data)), status_counts(data), data.varied, data.skipped_dirs,
                       data.commit)
