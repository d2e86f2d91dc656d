"""Plotly figures of runs and reward trees, after the paper's Figures 4, 5 and 7.

Each function takes a `RunData` (or a run folder, loaded with `jetx.viz.load_report_data`) and returns a
`plotly.graph_objects.Figure`, so they work the same in a notebook (`fig.show()`), in a script
(`fig.write_html(...)`) and inside `jetx report`:

* `learning_curves(runs)`: Figure 4 a-e, the online metrics over episodes; several runs of one kind
  are drawn as the median with an interquartile band;
* `reward_scatter(run)`: Figure 7b, predicted against oracle reward of every timestep, by leaf;
* `trajectory_plot(run)`: Figure 5, feature time series coloured by oracle regret, the trajectory with
  the highest predicted return dashed;
* `partition_plot(run, ("dist", "alt"))`: Figure 7d, the subtree on two features as rectangles with the
  trajectories drawn over them;
* `reward_timeline(run, 191)`: Figure 7c (left), one trajectory's predicted reward per timestep with its
  leaves, and the rescaled oracle reward.

Plain SVG traces are used throughout (never WebGL): reports must render in any browser, including
headless ones without a GPU.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Protocol, Sequence

import numpy as np
import plotly.graph_objects as go
from plotly.colors import qualitative, sample_colorscale
from plotly.subplots import make_subplots

from jetx.errors import JetxError
from jetx.viz.colors import (REGRET_COLORSCALE, RewardScale, format_number, leaf_clip_text, leaf_reward_text,
                              reward_text)
from jetx.viz.report_data import METRICS, RunData, load_report_data, parse_features
from jetx.viz.trees import feature_subtree

RunLike = RunData | str | Path
_GROUP_COLOURS = qualitative.D3


def _as_run(run: RunLike) -> RunData:
    return run if isinstance(run, RunData) else load_report_data(run)


def _rgba(colour: str, alpha: float) -> str:
    """A plotly '#rrggbb' or 'rgb(...)' colour with transparency `alpha`."""
    if colour.startswith("#"):
        r, g, b = (int(colour[i : i + 2], 16) for i in (1, 3, 5))
    else:
        r, g, b = (int(float(v)) for v in colour[colour.index("(") + 1 : colour.index(")")].split(",")[:3])
    return f"rgba({r}, {g}, {b}, {alpha:g})"


def _nan_joined(segments: Sequence[tuple[np.ndarray, ...]]) -> list[np.ndarray]:
    """Concatenate per-trajectory arrays with a NaN row between them, so one trace draws many lines.

    One trace per colour bin instead of one per trajectory keeps a 200-trajectory report fast.
    """
    if not segments:
        return []
    cols = len(segments[0])
    out: list[list[np.ndarray]] = [[] for _ in range(cols)]
    for seg in segments:
        for i, arr in enumerate(seg):
            out[i].append(np.asarray(arr, dtype=np.float64))
            out[i].append(np.array([np.nan]))
    return [np.concatenate(parts[:-1]) for parts in out]


# -- Figure 4: learning curves ----------------------------------------------------------------------


def _pooled_quantiles(
    series: list[tuple[np.ndarray, np.ndarray]], window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sliding-window median and quartiles across runs (the paper's Figure 4 statistic).

    At each episode e the values of every run at episodes within the centred window around e are
    pooled; window 1 uses episode e alone.
    """
    episodes = np.unique(np.concatenate([e for e, _ in series])) if series else np.zeros(0, np.int64)
    half_lo, half_hi = (window - 1) // 2, window // 2
    med, q1, q3 = [], [], []
    for e in episodes:
        pool = np.concatenate([v[(ep >= e - half_lo) & (ep <= e + half_hi)] for ep, v in series])
        q = np.percentile(pool, [25, 50, 75]) if pool.size else [np.nan] * 3
        q1.append(q[0])
        med.append(q[1])
        q3.append(q[2])
    return episodes, np.asarray(med), np.asarray(q1), np.asarray(q3)


class MetricSeries(Protocol):
    """What `learning_curves` reads of a run: `RunData`, or a study's compact record
    (jetx.sweep.results.RunRecord)."""

    name: str

    @property
    def group(self) -> str: ...

    def metric_series(self, key: str) -> tuple[np.ndarray, np.ndarray]: ...


def learning_curves(runs: RunLike | MetricSeries | Sequence[RunLike | MetricSeries], window: int = 1) -> go.Figure:
    """Figure 4 a-e: online oracle regret ratio, leaves, 0-1 loss, reward and rank correlation.

    Args:
        runs: one run or several (run folders, `RunData`, or anything with `name`, `group` and
            `metric_series`). Runs sharing task and model (their `group`) are pooled: a single run
            is drawn as its line, several as the median with an interquartile band.
        window: width in episodes of the sliding window the median and quartiles pool over (the paper
            uses sliding windows; 1 = per episode).

    A metric no run recorded (e.g. leaves for an NN run) leaves its panel empty with a note.
    """
    if window < 1:
        raise JetxError(f"--window must be at least 1, got {window}")
    one = isinstance(runs, (RunData, str, Path)) or hasattr(runs, "metric_series")
    items = [runs] if one else list(runs)  # type: ignore[arg-type]
    if not items:
        raise JetxError("no runs given")
    datas = [r if hasattr(r, "metric_series") else _as_run(r) for r in items]
    groups: dict[str, list[MetricSeries]] = {}
    for d in datas:
        groups.setdefault(d.group, []).append(d)
    fig = make_subplots(rows=1, cols=len(METRICS), subplot_titles=[title for _, _, title in METRICS],
                        horizontal_spacing=0.05)
    for col, (key, _, title) in enumerate(METRICS, start=1):
        any_data = False
        for gi, (label, members) in enumerate(groups.items()):
            colour = _GROUP_COLOURS[gi % len(_GROUP_COLOURS)]
            series = [d.metric_series(key) for d in members]
            series = [(e, v) for e, v in series if e.size]
            if not series:
                continue
            any_data = True
            name = label if len(members) == 1 and len(groups) > 1 else f"{label} ({len(members)} runs)"
            if len(members) == 1 and len(groups) == 1:
                name = members[0].name
            eps, med, q1, q3 = _pooled_quantiles(series, window)
            first = col == 1 or not any(
                tr.legendgroup == label and tr.showlegend for tr in fig.data
            )
            if len(series) > 1:
                fig.add_trace(go.Scatter(x=eps, y=q3, mode="lines", line=dict(width=0), legendgroup=label,
                                         showlegend=False, hoverinfo="skip"), row=1, col=col)
                fig.add_trace(go.Scatter(x=eps, y=q1, mode="lines", line=dict(width=0), fill="tonexty",
                                         fillcolor=_rgba(colour, 0.2), legendgroup=label,
                                         name=f"{label} IQR", showlegend=False, hoverinfo="skip"),
                              row=1, col=col)
            fig.add_trace(
                go.Scatter(x=eps, y=med, mode="lines", line=dict(color=colour, width=2), name=name,
                           legendgroup=label, showlegend=first,
                           hovertemplate=f"episode %{{x}}<br>{title}: %{{y:.4g}}<extra>{label}</extra>"),
                row=1, col=col,
            )
        if not any_data:
            # plotly leaves a subplot without traces undrawn (and misplaces its annotations): give it an
            # empty trace, hide its ticks and say why it is blank
            fig.add_trace(go.Scatter(x=[None], y=[None], showlegend=False, hoverinfo="skip"), row=1, col=col)
            fig.update_xaxes(showticklabels=False, showgrid=False, zeroline=False, row=1, col=col)
            fig.update_yaxes(showticklabels=False, showgrid=False, zeroline=False, row=1, col=col)
            fig.add_annotation(text="not recorded", xref=f"x{col if col > 1 else ''} domain",
                               yref=f"y{col if col > 1 else ''} domain", x=0.5, y=0.5, showarrow=False,
                               font=dict(color="#888888"))
        fig.update_xaxes(title_text="episode", row=1, col=col)
    stat = "median and interquartile range across runs" if any(len(m) > 1 for m in groups.values()) else ""
    if window > 1:
        stat = (stat + ", " if stat else "") + f"sliding window of {window} episodes"
    fig.update_layout(
        title=dict(text="Learning curves" + (f" ({stat})" if stat else ""), x=0.01),
        height=340, margin=dict(l=50, r=20, t=80, b=50), template="plotly_white",
        legend=dict(orientation="h", y=-0.25, x=0.0),
    )
    fig.update_annotations(font_size=12)
    return fig


# -- Figure 7b: predicted against oracle reward ------------------------------------------------------


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    # ptp, not std: the std of a constant float array can come out as rounding noise above zero
    if a.size < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def reward_scatter(run: RunLike) -> go.Figure:
    """Figure 7b: the tree's predicted reward against the oracle reward of every stored timestep.

    Every point is coloured by its own predicted reward on the tree's scale (`RewardScale.of_tree`, the
    colours of the diagram). A constant leaf predicts one value, so its timesteps lie on a horizontal line;
    a linear leaf's reward moves with its slope features, so its timesteps spread up and down. One legend
    entry per leaf toggles its points; the leaf's number is printed beside its rightmost point. The
    title gives the Pearson correlation.
    """
    data = _as_run(run)
    tree = data.require_tree()
    if data.X.shape[0] == 0:
        raise JetxError(f"{data.path}: the run has no trajectories to plot")
    pred, leaves = tree.predict(data.X), tree.apply(data.X)
    steps = np.concatenate([np.arange(n) for n in data.lengths]) if data.lengths.size else np.zeros(0)
    scale = RewardScale.of_tree(tree, pred)
    constant = bool(np.ptp(pred) == 0)  # nothing to colour by: neutral grey, not the scale's white centre
    fig = go.Figure()
    for leaf in np.unique(leaves):
        m = leaves == leaf
        colour = "rgba(120, 120, 120, 0.8)" if constant else [scale.css(v) for v in pred[m]]
        fig.add_trace(go.Scatter(
            x=data.oracle[m], y=pred[m], mode="markers", name=f"leaf {leaf} ({int(m.sum())})",
            marker=dict(color=colour, size=6, opacity=0.8, line=dict(width=0.6, color="rgba(40, 40, 40, 0.7)")),
            customdata=np.stack([data.traj[m], steps[m]], axis=1),
            hovertemplate=(f"leaf {leaf}<br>trajectory %{{customdata[0]}}, t = %{{customdata[1]}}"
                           "<br>oracle %{x:.4g}<br>predicted %{y:.4g}<extra></extra>"),
        ))
        right = int(np.argmax(data.oracle[m]))
        fig.add_annotation(x=float(data.oracle[m][right]), y=float(pred[m][right]), text=str(leaf), xanchor="left",
                           xshift=6, showarrow=False, font=dict(size=11, color="#222222"))
    if not constant:
        fig.add_trace(_colour_bar_trace(scale, "predicted reward"))
    r = _pearson(data.oracle, pred)
    corr = f"correlation = {r:.3f}" if math.isfinite(r) else "correlation undefined: constant prediction"
    fig.update_layout(
        title=dict(text=f"Predicted vs oracle reward by leaf ({data.name}, update {data.update.number}; "
                        f"{corr})", x=0.01),
        xaxis_title="oracle reward per step", yaxis_title="predicted reward per step", template="plotly_white",
        height=460, margin=dict(l=60, r=20, t=60, b=50),
        legend=dict(title="leaf (timesteps)", x=1.12 if not constant else 1.02),
    )
    return fig


def _colour_bar_trace(scale: RewardScale, title: str) -> go.Scatter:
    """An invisible trace that only shows the colour bar of `scale`, with round ticks."""
    return go.Scatter(
        x=[None], y=[None], mode="markers", showlegend=False, hoverinfo="skip",
        marker=dict(colorscale=scale.plotly_colorscale(), cmin=scale.low, cmax=scale.high, color=[scale.centre],
                    colorbar=scale.colorbar(title)),
    )


# -- Figure 5: trajectories coloured by regret ------------------------------------------------------


def trajectory_regret(run: RunLike) -> tuple[np.ndarray, str]:
    """Oracle regret of every trajectory (aligned with `traj_ids`) and what it is.

    The online loop records each episode's oracle regret ratio (ORR) as metric 'orr'. ORR is an affine
    function of a trajectory's oracle return (fixed oracle-agent and random-agent references), so the
    map fitted on the episodes that have one gives the ORR of every other stored trajectory too.
    Without two such episodes, regret relative to the run's own best and worst returns (0 = best,
    1 = worst) is used instead, and the label says so.
    """
    data = _as_run(run)
    returns = data.oracle_returns()
    orr_by_episode = dict(zip(*[a.tolist() for a in data.metric_series("orr")]))
    known = np.array([data.episodes[i] in orr_by_episode for i in range(data.traj_ids.size)], dtype=bool)
    if known.sum() >= 2 and np.ptp(returns[known]) > 0:
        y = np.array([orr_by_episode[int(e)] for e in data.episodes[known]])
        slope, intercept = np.polyfit(returns[known], y, 1)
        regret = slope * returns + intercept
        regret[known] = y  # recorded values win over the fit
        return regret, "oracle regret ratio"
    span = np.ptp(returns) if returns.size else 0.0
    if span == 0:
        return np.zeros_like(returns), "relative regret (within run)"
    return (returns.max() - returns) / span, "relative regret (within run)"


def default_series_features(data: RunData, n: int = 4) -> list[str]:
    """The features Figure 5 shows by default: the task oracle's, else the ones the tree splits on."""
    names: list[str] = []
    try:
        from jetx.trainer.flight.oracles import ORACLE_FEATURES

        names = [f for f in ORACLE_FEATURES.get(data.task or "", []) if f in data.feature_names]
    except ImportError:  # oracles not importable: fall back to the tree's own features
        names = []
    if not names and data.tree is not None:
        names = data.tree.used_features()
    if not names:
        names = list(data.feature_names)
    return names[:n]


def trajectory_plot(
    run: RunLike,
    features: Sequence[str] | str | None = None,
    highlight: Iterable[int] = (),
    n_bins: int = 11,
) -> go.Figure:
    """Figure 5: feature time series of every trajectory, coloured by oracle regret.

    Args:
        run: the run.
        features: features to plot, one panel each (default `default_series_features`).
        highlight: trajectory ids drawn in black on top (e.g. the ones a report explains).
        n_bins: number of colour steps (trajectories are grouped into one trace per step).

    Blue is low regret, red high (clipped to [0, 1]). The trajectory with the highest predicted return
    under the run's tree is dashed black, as in the paper.
    """
    data = _as_run(run)
    names = parse_features(features, data.feature_names) if features is not None else default_series_features(data)
    regret, regret_label = trajectory_regret(data)
    best = None
    if data.tree is not None and data.traj_ids.size:
        best = int(data.traj_ids[int(np.argmax(data.predicted_returns()))])
    highlight = [int(h) for h in highlight]
    for h in highlight:
        data.rows_of(h)
    fig = make_subplots(rows=len(names), cols=1, shared_xaxes=True, vertical_spacing=0.03)
    clipped = np.clip(regret, 0.0, 1.0)
    bins = np.minimum((clipped * n_bins).astype(int), n_bins - 1)
    bin_colours = sample_colorscale(REGRET_COLORSCALE, list((np.arange(n_bins) + 0.5) / n_bins))
    rows_by_traj = {int(t): np.flatnonzero(data.traj == t) for t in data.traj_ids}
    for r, name in enumerate(names, start=1):
        f = data.feature_names.index(name)
        fig.update_yaxes(title_text=name, row=r, col=1)
        for b in range(n_bins):
            members = np.flatnonzero(bins == b)
            if members.size == 0:
                continue
            segs = []
            for i in members:
                rows = rows_by_traj[int(data.traj_ids[i])]
                segs.append((np.arange(rows.size), data.X[rows, f],
                             np.full(rows.size, data.traj_ids[i]), np.full(rows.size, regret[i])))
            x, y, tid, reg = _nan_joined(segs)
            fig.add_trace(go.Scatter(
                x=x, y=y, mode="lines", line=dict(color=bin_colours[b], width=1.2), opacity=0.75,
                showlegend=False, customdata=np.stack([tid, reg], axis=1),
                hovertemplate=(f"trajectory %{{customdata[0]}}<br>t = %{{x}}<br>{name} = %{{y:.4g}}"
                               f"<br>{regret_label} %{{customdata[1]:.3f}}<extra></extra>"),
            ), row=r, col=1)
        specials = [(h, dict(color="black", width=2.2), f"trajectory {h}") for h in highlight]
        if best is not None:
            specials.append((best, dict(color="black", width=2.4, dash="dash"), f"best predicted ({best})"))
        for tid, line, label in specials:
            rows = rows_by_traj[tid]
            fig.add_trace(go.Scatter(
                x=np.arange(rows.size), y=data.X[rows, f], mode="lines", line=line, name=label,
                legendgroup=label, showlegend=r == 1,
                hovertemplate=f"{label}<br>t = %{{x}}<br>{name} = %{{y:.4g}}<extra></extra>",
            ), row=r, col=1)
    # An invisible marker carries the regret colour bar (line traces cannot show one).
    fig.add_trace(go.Scatter(
        x=[None], y=[None], mode="markers", showlegend=False, hoverinfo="skip",
        marker=dict(colorscale=REGRET_COLORSCALE, cmin=0, cmax=1, color=[0.5],
                    colorbar=dict(title=dict(text=regret_label.replace(" ", "<br>", 1), side="right"),
                                  thickness=12, len=0.6)),
    ), row=1, col=1)
    fig.update_xaxes(title_text="timestep", row=len(names), col=1)
    fig.update_layout(
        title=dict(text=f"Trajectories coloured by {regret_label} ({data.name}, {data.traj_ids.size} "
                        "trajectories; dashed: highest predicted return)", x=0.01),
        height=max(320, 180 * len(names) + 110), template="plotly_white",
        margin=dict(l=70, r=20, t=90, b=50),
        legend=dict(orientation="h", y=1.0, yanchor="bottom", x=1.0, xanchor="right"),
    )
    return fig


# -- Figure 7d: the 2D partition --------------------------------------------------------------------


def partition_plot(
    run: RunLike, features: Sequence[str] | str, highlight: Iterable[int] = (), max_trajectories: int = 500,
) -> go.Figure:
    """Figure 7d: the subtree on two features drawn as rectangles, with the trajectories over them.

    The subtree is `feature_subtree(tree, features)`: from the root, only splits on the two features are
    followed; any other subtree becomes one region with its time-weighted reward. Each region is filled
    by the reward colour scale of the full tree (a linear leaf by its mean reward) and labelled with its
    subtree leaf number; hovering shows its rule and reward formula, the original leaves it covers and
    its timestep counts. Trajectories (all, up to `max_trajectories`) are grey lines; `highlight` ones
    black; the best predicted one dashed.
    """
    data = _as_run(run)
    tree = data.require_tree()
    names = parse_features(features, tree.feature_names)
    if names is None or len(names) != 2:
        got = 0 if names is None else len(names)
        raise JetxError(f"--features: the partition plot needs exactly two features (e.g. dist,alt), got {got}")
    fx, fy = (tree.feature_names.index(n) for n in names)
    sub = feature_subtree(tree, names)
    scale = RewardScale.of_tree(tree)

    # The axes cover the data and every threshold, with a margin; open-ended regions stop there.
    def extent(f: int) -> tuple[float, float]:
        vals = [data.X[:, f]] if data.X.shape[0] else []
        thr = sub.tree.threshold[sub.tree.feature == f]
        allv = np.concatenate(vals + [thr]) if (vals or thr.size) else np.array([0.0, 1.0])
        lo, hi = float(np.nanmin(allv)), float(np.nanmax(allv))
        pad = 0.05 * (hi - lo) if hi > lo else 1.0
        return lo - pad, hi + pad

    (x0, x1), (y0, y1) = extent(fx), extent(fy)
    fig = go.Figure()
    _partition_regions(fig, sub, names, scale, (x0, x1, y0, y1))
    _partition_trajectories(fig, data, names, highlight, max_trajectories)
    fig.add_trace(_colour_bar_trace(scale, "reward"))
    fig.update_layout(
        title=dict(text=f"Partition on {names[0]} and {names[1]}: {sub.tree.n_leaves} "
                        f"region{'s' if sub.tree.n_leaves != 1 else ''} of the {tree.n_leaves}-leaf tree "
                        f"({data.name})", x=0.01),
        xaxis=dict(title=names[0], range=[x0, x1], showgrid=False, zeroline=False),
        yaxis=dict(title=names[1], range=[y0, y1], showgrid=False, zeroline=False),
        template="plotly_white", height=560, margin=dict(l=60, r=20, t=60, b=50),
        legend=dict(orientation="h", y=1.0, yanchor="bottom", x=0.5),
    )
    return fig


def _partition_regions(fig: go.Figure, sub: Any, names: Sequence[str], scale: RewardScale,
                       box: tuple[float, float, float, float]) -> None:
    """One filled rectangle per subtree leaf inside the plotted `box` (x0, x1, y0, y1), numbered."""
    x0, x1, y0, y1 = box
    for leaf in sub.tree.leaves():
        b = sub.tree.bounds(leaf)
        lx, hx = b.get(names[0], (-math.inf, math.inf))
        ly, hy = b.get(names[1], (-math.inf, math.inf))
        lx, hx, ly, hy = max(lx, x0), min(hx, x1), max(ly, y0), min(hy, y1)
        if lx >= hx or ly >= hy:
            continue  # entirely outside the plotted range
        val = sub.tree.leaf_reward(leaf)
        prov = sub.tree.provenance.get(leaf)
        rule = " and ".join(str(c) for c in sub.tree.simplified_rule(leaf)) or "everything"
        srcs = sub.source_leaves[leaf]
        kind = (f"summary of tree leaves {', '.join(map(str, srcs))}" if leaf in sub.collapsed
                else f"tree leaf {srcs[0]}")
        counts = f"<br>{prov.total_steps} steps, {len(prov.traj)} trajectories" if prov is not None else ""
        clip = leaf_clip_text(sub.tree, leaf)
        reward = leaf_reward_text(sub.tree, leaf) + (f" ({clip}), mean {reward_text(val)}" if clip else "")
        fig.add_trace(go.Scatter(
            x=[lx, hx, hx, lx, lx], y=[ly, ly, hy, hy, ly], mode="lines", fill="toself",
            fillcolor=scale.css(val, 0.55), line=dict(color="rgba(60, 60, 60, 0.9)", width=1),
            hoveron="fills", name=f"leaf {leaf}", showlegend=False,
            text=f"leaf {leaf} ({kind})<br>{rule}<br>reward {reward}{counts}", hoverinfo="text",
        ))
        fig.add_annotation(x=(lx + hx) / 2, y=(ly + hy) / 2, text=f"<b>{leaf}</b>", showarrow=False,
                           font=dict(size=14, color="#111111"), bgcolor="rgba(255, 255, 255, 0.75)",
                           borderpad=3)


def _partition_trajectories(fig: go.Figure, data: RunData, names: Sequence[str], highlight: Iterable[int],
                            max_trajectories: int) -> None:
    """The trajectories over the partition: one grey trace for all, then the highlighted and best ones."""
    fx, fy = (data.require_tree().feature_names.index(n) for n in names)
    best = int(data.traj_ids[int(np.argmax(data.predicted_returns()))]) if data.traj_ids.size else None
    segs = []
    for tid in data.traj_ids[:max_trajectories]:
        rows = np.flatnonzero(data.traj == tid)
        segs.append((data.X[rows, fx], data.X[rows, fy], np.full(rows.size, tid), np.arange(rows.size)))
    if segs:
        x, y, tid, t = _nan_joined(segs)
        fig.add_trace(go.Scatter(
            x=x, y=y, mode="lines+markers", line=dict(color="rgba(40, 40, 40, 0.35)", width=1),
            marker=dict(size=3, color="rgba(40, 40, 40, 0.5)"), name="trajectories",
            customdata=np.stack([tid, t], axis=1),
            hovertemplate=(f"trajectory %{{customdata[0]}}, t = %{{customdata[1]}}<br>{names[0]} = %{{x:.4g}}"
                           f"<br>{names[1]} = %{{y:.4g}}<extra></extra>"),
        ))
    specials = [(int(h), dict(color="black", width=2.2), f"trajectory {int(h)}") for h in highlight]
    if best is not None:
        specials.append((best, dict(color="black", width=2.2, dash="dash"), f"best predicted ({best})"))
    for tid, line, label in specials:
        rows = data.rows_of(tid)
        fig.add_trace(go.Scatter(x=data.X[rows, fx], y=data.X[rows, fy], mode="lines+markers", line=line,
                                 marker=dict(size=4, color="black"), name=label,
                                 hovertemplate=f"{label}<br>{names[0]} = %{{x:.4g}}<br>{names[1]} = %{{y:.4g}}"
                                               "<extra></extra>"))


# -- Figure 7c: one trajectory's reward over time ---------------------------------------------------


def reward_timeline(run: RunLike, traj_id: int) -> go.Figure:
    """Figure 7c (left): a trajectory's predicted reward per timestep, labelled by leaf, with its oracle
    reward rescaled onto the predicted scale in teal.

    The rescaling is the least-squares affine map from oracle to predicted reward over all the run's
    timesteps, the same for every trajectory, so shapes can be compared across trajectories.
    """
    data = _as_run(run)
    tree = data.require_tree()
    rows = data.rows_of(traj_id)
    pred_all = tree.predict(data.X)
    pred, leaves = pred_all[rows], tree.apply(data.X[rows])
    t = np.arange(rows.size)
    if np.ptp(data.oracle) > 0:
        slope, intercept = np.polyfit(data.oracle, pred_all, 1)
    else:
        slope, intercept = 0.0, float(pred_all.mean())
    oracle_scaled = slope * data.oracle[rows] + intercept
    fig = go.Figure()
    fig.add_trace(go.Scatter(
        x=t, y=oracle_scaled, mode="lines", name="oracle (rescaled)", line=dict(color="teal", width=2, dash="dot"),
        customdata=data.oracle[rows], hovertemplate="t = %{x}<br>oracle %{customdata:.4g}<extra></extra>",
    ))
    fig.add_trace(go.Scatter(
        x=t, y=pred, mode="lines+markers+text", name="predicted", line=dict(color="#222222", width=2, shape="hv"),
        marker=dict(size=7, color="#222222"), text=[str(l) for l in leaves], textposition="top center",
        textfont=dict(size=9), customdata=leaves,
        hovertemplate="t = %{x}<br>leaf %{customdata}<br>predicted %{y:.4g}<extra></extra>",
    ))
    ret = float(pred.sum())
    fig.update_layout(
        title=dict(text=f"Trajectory {traj_id}: predicted reward by timestep (labels: leaf), return "
                        f"{format_number(ret)}; oracle return {format_number(float(data.oracle[rows].sum()))}",
                   x=0.01),
        xaxis_title="timestep", yaxis_title="reward", template="plotly_white", height=330,
        margin=dict(l=60, r=20, t=60, b=45), legend=dict(orientation="h", y=1.0, yanchor="bottom", x=0.6),
    )
    return fig


__all__ = [
    "default_series_features", "learning_curves", "partition_plot", "reward_scatter", "reward_timeline",
    "trajectory_plot", "trajectory_regret",
]
