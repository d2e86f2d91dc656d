"""The HTML report of `jetx sweep-report`: Table 1, Figure 4 curves and Figure 6 panels of a sweep.

One self-contained file (plotly.js embedded once, no network), with:

1. overview: the sweep, its runs by state, the base point;
2. Table 1: median and minimum ORR per task and model, jetx beside the paper;
3. Figure 4: the learning curves of the base-point runs per task (median and interquartile range over
   repeats), drawn by `jetx.viz.plots.learning_curves`, the same figure `jetx report` shows;
4. Figure 6: per varied setting, ORR and final rank correlation against the setting's values (median and
   IQR per task and model; the base value in bold) and, in the last column, the NN-minus-tree
   difference of the medians averaged over tasks (below zero: the NN is better on ORR; on rank
   correlation above zero is better for the NN);
5. every run with its numbers.
"""

from __future__ import annotations

import html
import time
from pathlib import Path

import plotly.graph_objects as go
import plotly.io as pio
from plotly.colors import qualitative
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from jetx.errors import JetxError
from jetx.sweep.aggregate import (
    FACTOR_LABELS,
    MODEL_LABELS,
    GapPoint,
    SensitivityPoint,
    SweepData,
    _f,
    _same,
    _values,
    sensitivity,
    status_counts,
    table1,
)
from jetx.sweep.spec import format_value
from jetx.viz.report import REPORT_CSS

# Figure 4 comes from jetx.viz.plots.learning_curves, which colours groups by plotly's D3 palette in the
# order the runs are given; Figure 6 uses the same palette in the same (model) order, so colours agree.
_PALETTE = qualitative.D3
_CONFIG = {"displaylogo": False, "responsive": True}



def _fig_html(fig: go.Figure, div_id: str) -> str:
    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=_CONFIG)


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}"><h2>{html.escape(title)}</h2>\n{body}\n</section>'


def _table(head: list[str], rows: list[list[str]], row_classes: list[str] | None = None, left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(head))
    body = []
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        tds = "".join(f'<td class="{"l" if i < left else ""}">{html.escape(c)}</td>' for i, c in enumerate(row))
        body.append(f"<tr{cls}>{tds}</tr>")
    return f'<table class="data"><tr>{th}</tr>{"".join(body)}</table>'


def _overview(data: SweepData) -> str:
    c = status_counts(data)
    planned = f" of {c['planned']} planned" if c.get("planned") else ""
    parts = [f"<p>{len(data.runs)} runs found{planned}: {c['complete']} finished and evaluated, "
             f"{c['not_evaluated']} finished without evaluation, {c['unfinished']} unfinished, "
             f"{c['failed']} failed. Tasks: {', '.join(data.tasks())}; models: {', '.join(data.models())}.</p>"]
    if data.description:
        parts.append(f'<p class="caption">{html.escape(data.description)}</p>')
    if data.varied:
        base = ", ".join(f"{f} = {format_value(data.base.get(f))}" for f in data.varied)
        parts.append(f'<p class="caption">Varied settings: {", ".join(data.varied)}; base point: {base}.</p>')
    if data.skipped_dirs:
        parts.append('<p class="note">Left out (not training runs): ' +
                     html.escape("; ".join(data.skipped_dirs[:5])) + "</p>")
    if c["complete"] < len(data.runs):
        parts.append('<p class="note">Unfinished, unevaluated and failed runs are left out of every '
                     "statistic; re-run the same <code>jetx sweep</code> command to complete them.</p>")
    return "\n".join(parts)


def _table1_html(data: SweepData) -> str:
    rows = table1(data)
    if not rows:
        return '<p class="note">No finished runs at the base point.</p>'
    head = ["", *[f"{r.task.capitalize()} {MODEL_LABELS.get(r.model, r.model)}" for r in rows]]
    body = [["median ORR, jetx", *[_f(r.orr.median) for r in rows]],
            ["median ORR, paper", *[_f(r.paper_median) for r in rows]],
            ["min ORR, jetx", *[_f(r.orr.minimum) for r in rows]],
            ["min ORR, paper", *[_f(r.paper_min) for r in rows]],
            ["repeats, jetx (paper 10)", *[str(r.orr.n) for r in rows]],
            ["median rank corr., jetx", *[_f(r.rank_corr.median) for r in rows]]]
    cap = ("Oracle regret ratio of each run's final reward model: (median oracle-agent return - median "
           "model-agent return) / (oracle - random), over <code>jetx eval</code> rollouts; lower is better, "
           "below 0 beats planning on the true reward. Median and minimum over repeats (seeds).")
    return f'<p class="caption">{cap}</p>' + _table(head, body, ["", "paper", "", "paper", "", ""])


def _curves(data: SweepData, window: int) -> str:
    from jetx.viz.plots import learning_curves

    out = []
    for task in data.tasks():
        order = {m: i for i, m in enumerate(data.models())}
        chosen = sorted((r for r in data.runs if r.task == task and data.at_base(r) and r.episodes_done > 0),
                        key=lambda r: (order[r.model], r.seed))
        runs = [Path(r.path) for r in chosen]
        if not runs:
            continue
        try:
            fig = learning_curves(runs, window=window)
        except JetxError as exc:
            out.append(f'<p class="note">{html.escape(task)}: {html.escape(str(exc))}</p>')
            continue
        fig.update_layout(title=dict(text=f"{task.capitalize()}: learning curves ({len(runs)} runs; median "
                                          f"and IQR over repeats, window {window})"))
        out.append(_fig_html(fig, f"curves-{task}"))
    if not out:
        return '<p class="note">No runs with episodes at the base point.</p>'
    cap = ("Figure 4 a-e: online ORR of each episode's trajectory, leaves, 0-1 loss on the run's own "
           "preferences, and the reward (Pearson) and rank (Kendall tau) correlation with the oracle on "
           "the task's evaluation dataset, after every update.")
    return f'<p class="caption">{cap}</p>' + "\n".join(out)


def sensitivity_figure(data: SweepData, factor: str, points: list[SensitivityPoint],
                       gaps: list[GapPoint]) -> go.Figure:
    """Figure 6 for one setting: ORR (top) and rank correlation (bottom) per task, and the NN-tree gap."""
    tasks = data.tasks()
    values = _values(data, factor)
    labels = [(f"<b>{format_value(v)}</b>" if _same(v, data.base.get(factor)) else format_value(v)) for v in values]
    titles = [t.capitalize() for t in tasks] + ["NN - tree (mean over tasks)"]
    fig = make_subplots(rows=2, cols=len(tasks) + 1, subplot_titles=titles, shared_xaxes=True,
                        horizontal_spacing=0.05, vertical_spacing=0.1)
    models = [m for m in data.models() if any(p.model == m for p in points if p.factor == factor)]
    for row, metric in ((1, "orr"), (2, "rank_corr")):
        for col, task in enumerate(tasks, start=1):
            for k, model in enumerate(models):
                xs, ys, lo, hi = [], [], [], []
                for i, v in enumerate(values):
                    p = next((q for q in points if q.factor == factor and q.task == task and q.model == model
                              and _same(q.value, v)), None)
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
                    x=xs, y=ys, mode="lines+markers", name=MODEL_LABELS.get(model, model), legendgroup=model,
                    showlegend=(row == 1 and col == 1), line=dict(color=colour, width=2),
                    error_y=dict(type="data", symmetric=False, array=hi, arrayminus=lo, thickness=1.2, width=3),
                    hovertemplate=f"{task} {model}<br>%{{y:.3f}}<extra></extra>"), row=row, col=col)
        gap_x, gap_y = [], []
        for i, v in enumerate(values):
            g = next((q for q in gaps if q.factor == factor and _same(q.value, v)), None)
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
                         row=2, col=col, title_text=factor)
        fig.update_xaxes(tickvals=list(range(len(values))), ticktext=labels, range=[-0.5, len(values) - 0.5],
                         row=1, col=col)
    fig.update_yaxes(title_text="ORR (lower is better)", row=1, col=1)
    fig.update_yaxes(title_text="rank correlation", row=2, col=1)
    fig.update_layout(title=dict(text=f"Sensitivity to {FACTOR_LABELS.get(factor, factor)}", x=0.01),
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
    figs = [_fig_html(sensitivity_figure(data, f, points, gaps), f"sens-{f}") for f in data.varied]
    return f'<p class="caption">{cap}</p>' + "\n".join(figs)


def _runs_table(data: SweepData) -> str:
    head = ["run", "task", "model", "seed", *data.varied, "status", "episodes", "ORR", "rank corr.", "leaves",
            "wall s", "peak MB"]
    rows = []
    for r in sorted(data.runs, key=lambda r: r.name):
        rows.append([r.name, r.task, r.model, str(r.seed), *[format_value(r.settings.get(f)) for f in data.varied],
                     "failed" if r.error else r.status, f"{r.episodes_done}/{r.episodes}", _f(r.orr),
                     _f(r.rank_corr), "-" if r.n_leaves is None else str(r.n_leaves),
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
        _section("sensitivity", "Figure 6: sensitivity", _sensitivity(data)),
        _section("runs", "Runs", _runs_table(data)),
    ])
    stamp = time.strftime("%Y-%m-%d %H:%M")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>jetx sweep {html.escape(data.name)}</title>"
            f"<style>{REPORT_CSS}</style><script type='text/javascript'>{get_plotlyjs()}</script></head><body>"
            f"<header><h1>jetx sweep: {html.escape(data.name)}</h1><p>{html.escape(str(data.folder))}, "
            f"{stamp}</p></header><main>{body}</main></body></html>")
    try:
        out.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise JetxError(f"{out}: cannot write ({exc.strerror})") from None
    return out

