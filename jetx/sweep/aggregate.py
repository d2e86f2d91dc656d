"""`jetx sweep-report`'s numbers: the paper's Table 1 and sensitivity figures from a study's runs.

The runs come from a folder of run folders (read-only: the stores' settings, final `jetx eval` result
and per-episode metrics) or from a folder of results files alone (`jetx.sweep.results`); both give the
same `RunRecord`s, so the same tables. A sweep folder's manifest, when there is one, supplies the base
point of the study; without one the base point is `TrainConfig`'s defaults, the paper's main-experiment
settings.

* **Table 1**: per task and model at the base point, the median, interquartile range and minimum ORR
  over repeats (seeds) and every repeat's value, beside the paper's median and minimum.
* **Sensitivity** (Figure 6): for each setting that varies across the runs, with every other varied
  setting at its base value: median and interquartile range of ORR and of the final rank correlation per
  task, model and value, and the NN-minus-tree difference of the medians averaged over the tasks that
  have both.
* **Grid cells** (when two or more settings vary, e.g. a pair-selection strategy x a preference budget in
  a grid sweep): median, quartiles and minimum of ORR and the median rank correlation per task, model and
  combination of the varied settings, so cells that vary several settings at once are read too.

Medians and quartiles are numpy's (linear interpolation between order statistics), as in Figure 4.
This module only computes and formats; `jetx.sweep.report` draws the figures and writes the files.
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.fs import write_text_atomic
from jetx.sweep.results import NOT_FACTORS, RunRecord, is_results_folder, read_results, read_run
from jetx.sweep.spec import format_value, same_value

# Paper Table 1: (median, minimum) ORR over 10 repeats, per task and model.
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float]] = {
    ("follow", "nn"): (0.000, -0.010), ("follow", "tree"): (0.120, 0.057), ("follow", "tree-var"): (0.284, 0.158),
    ("chase", "nn"): (-0.030, -0.051), ("chase", "tree"): (0.040, -0.011), ("chase", "tree-var"): (0.126, 0.065),
    ("land", "nn"): (0.014, -0.030), ("land", "tree"): (0.050, 0.011), ("land", "tree-var"): (0.062, 0.010),
}
PAPER_REPEATS = 10
TASK_ORDER = ("follow", "chase", "land")
MODEL_ORDER = ("nn", "tree", "tree-var", "tree-var-01", "tree-jetx", "oracle")
MODEL_LABELS = {"nn": "NN", "tree": "Tree (0-1)", "tree-var": "Tree (var)", "tree-var-01": "Tree (var, 0-1 pruned)",
                "tree-jetx": "Tree (jetx recipe)", "oracle": "Oracle"}
# Settings in the order the reports show them (the paper's four studies first); others follow.
FACTOR_ORDER = ("prefs", "episodes", "error_rate", "gamma", "beta", "alpha", "epsilon", "max_leaves", "query")
FACTOR_LABELS = {"prefs": "preferences K_max", "episodes": "trajectories N_max",
                 "error_rate": "oracle error rate (calibrated beta)", "gamma": "oracle myopia gamma",
                 "beta": "oracle temperature beta", "alpha": "tree size penalty alpha",
                 "epsilon": "oracle mistake rate epsilon", "max_leaves": "tree size limit L_max",
                 "query": "pair-selection strategy"}


@dataclass
class Stats:
    """Order statistics of one group of repeats."""

    n: int
    median: float | None
    minimum: float | None
    q1: float | None
    q3: float | None
    maximum: float | None

    @classmethod
    def of(cls, values: Iterable[float | None]) -> "Stats":
        """Stats of the finite values (None for all when there is none)."""
        v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
        if v.size == 0:
            return cls(0, None, None, None, None, None)
        q1, med, q3 = np.percentile(v, [25, 50, 75])
        return cls(int(v.size), float(med), float(v.min()), float(q1), float(q3), float(v.max()))


@dataclass
class SweepData:
    """All runs of a folder plus what the manifest says about the study."""

    folder: Path
    name: str
    description: str
    runs: list[RunRecord]
    base: dict[str, Any]
    varied: list[str]
    manifest: dict[str, Any] | None = None
    planned: int | None = None
    skipped_dirs: list[str] = field(default_factory=list)
    commit: str | None = None  # the commit the runs share (results folder: the only one reported)

    def at_base(self, run: RunRecord, except_factor: str | None = None) -> bool:
        """Whether every varied setting (but `except_factor`) of `run` has its base value."""
        return all(same_value(run.settings.get(f), self.base.get(f)) for f in self.varied if f != except_factor)

    @property
    def is_grid(self) -> bool:
        """Whether the study crosses two or more settings (a grid), so every cell is a point of interest."""
        return len(self.varied) >= 2

    def tasks(self) -> list[str]:
        """Tasks present, in the paper's order."""
        present = {r.task for r in self.runs}
        return [t for t in TASK_ORDER if t in present] + sorted(present - set(TASK_ORDER))

    def models(self) -> list[str]:
        """Models present, in the paper's order."""
        present = {r.model for r in self.runs}
        return [m for m in MODEL_ORDER if m in present] + sorted(present - set(MODEL_ORDER))


def _defaults() -> dict[str, Any]:
    from dataclasses import fields

    from jetx.trainer.loop.config import TrainConfig

    d = TrainConfig()
    return {f.name: getattr(d, f.name) for f in fields(TrainConfig) if f.name not in NOT_FACTORS}


def _base_values(manifest: dict[str, Any] | None) -> dict[str, Any]:
    base = _defaults()
    base["error_rate"] = 0.0
    if manifest is not None:
        spec = manifest.get("spec", {})
        given = spec.get("base", {})
        base.update(given)
        if "error_rate" not in given and ("beta" in given or "beta" in spec.get("vary", {}) or
                                          given.get("epsilon", 0) or spec.get("vary", {}).get("epsilon")):
            base["error_rate"] = None  # the oracle's noise is set another way
    return base


def varied_factors(runs: Sequence[RunRecord]) -> list[str]:
    """Settings that take more than one value across `runs`, in report order."""
    if not runs:
        return []
    keys: list[str] = []
    for r in runs:
        keys += [k for k in r.settings if k not in keys]
    calibrated = any((r.settings.get("error_rate") or 0) > 0 for r in runs)
    out = []
    for k in keys:
        if k == "beta" and calibrated:
            continue  # beta follows error_rate (and differs per task at one rate)
        vals = {format_value(r.settings.get(k)) for r in runs}
        if len(vals) > 1:
            out.append(k)
    order = {k: i for i, k in enumerate(FACTOR_ORDER)}
    return sorted(out, key=lambda k: (order.get(k, len(order)), k))


def load_sweep(folder: str | Path, commit: str | None = None) -> SweepData:
    """Every run under `folder`: a sweep output folder, any folder of run folders, or a folder of
    results files (`jetx.sweep.results`; then only the files of one commit, `commit` or the one most
    of them share, and `skipped_dirs` names every file left out and why)."""
    from jetx.sweep.folder import read_manifest
    from jetx.trainer.loop.runs import find_runs

    folder = Path(folder)
    if not folder.is_dir():
        raise JetxError(f"{folder}: no such folder")
    if is_results_folder(folder):
        runs, skipped, commit = read_results(folder, commit)
        if not runs:
            why = f" ({'; '.join(skipped[:3])})" if skipped else ""
            raise JetxError(f"{folder}: no usable run results{why}")
        manifest = read_manifest(folder)  # a copied sweep.json, if the study kept one beside its results
    else:
        manifest = read_manifest(folder)
        eval_rollouts = None if manifest is None else manifest.get("spec", {}).get("eval_rollouts")
        runs, skipped = [], []
        for run_dir in find_runs(folder):
            try:
                runs.append(read_run(run_dir, eval_rollouts))
            except JetxError as exc:  # not a training run (e.g. a labelling session): leave it out, say so
                skipped.append(f"{run_dir}: {exc}")
        if not runs:
            raise JetxError(f"{folder}: no training runs found (expected run folders with run.sqlite, "
                            "or results files)")
        commits = Counter(r.commit for r in runs)
        commit = next(r.commit for r in runs if commits[r.commit] == max(commits.values()))
    name = manifest.get("name") if manifest else folder.name
    desc = manifest.get("spec", {}).get("description", "") if manifest else ""
    planned = len(manifest.get("runs", [])) if manifest else None
    return SweepData(folder, str(name), str(desc), runs, _base_values(manifest), varied_factors(runs),
                     manifest, planned, skipped, commit)


# -- Table 1 ------------------------------------------------------------------------------------------


@dataclass
class TableRow:
    """Table 1 cell group: one task and model."""

    task: str
    model: str
    orr: Stats
    rank_corr: Stats
    runs: int  # base-point runs found, finished or not
    paper_median: float | None
    paper_min: float | None
    values: list[tuple[int, float]] = field(default_factory=list)  # (seed, ORR) of every complete repeat
    eval_se: float | None = None  # median over repeats of `eval_noise` (bootstrap SE of one run's ORR)


EVAL_SE_RESAMPLES = 1000


def eval_noise(run: RunRecord, resamples: int = EVAL_SE_RESAMPLES) -> float | None:
    """Bootstrap standard error of one run's ORR from its finite number of evaluation rollouts.

    The model's rollout returns are resampled with replacement (`resamples` times, generator seeded 0 so
    the report is reproducible) and the ORR recomputed against the run's fixed oracle and random medians:
    the spread a re-evaluation with fresh rollouts would show. The reference medians are left fixed
    because every run of a task shares them, so their noise does not move one cell against another.
    None when the run has no per-rollout returns or a zero denominator.
    """
    ev = run.evaluation or {}
    returns = np.asarray(ev.get("returns_model") or [], dtype=np.float64)
    oracle, random = ev.get("median_return_oracle"), ev.get("median_return_random")
    if returns.size < 2 or oracle is None or random is None or oracle == random:
        return None
    rng = np.random.default_rng(0)
    medians = np.median(returns[rng.integers(0, returns.size, (resamples, returns.size))], axis=1)
    return float(np.std((oracle - medians) / (oracle - random)))


def table1(data: SweepData) -> list[TableRow]:
    """Median and minimum ORR (and rank correlation) per task and model at the base point."""
    rows = []
    for task in data.tasks():
        for model in data.models():
            group = [r for r in data.runs if r.task == task and r.model == model and data.at_base(r)]
            if not group:
                continue
            done = [r for r in group if r.complete]
            paper = PAPER_TABLE1.get((task, model), (None, None))
            rows.append(TableRow(task, model, Stats.of(r.orr for r in done), Stats.of(r.rank_corr for r in done),
                                 len(group), paper[0], paper[1],
                                 sorted((r.seed, float(r.orr)) for r in done if r.orr is not None),
                                 Stats.of(eval_noise(r) for r in done).median))
    return rows


def paper_number(x: float | None, digits: int = 3) -> str:
    """The paper's number style: .120, -.030; '-' for missing."""
    if x is None or not math.isfinite(x):
        return "-"
    s = f"{x:.{digits}f}"
    return s.replace("0.", ".", 1) if abs(x) < 1 else s


def table1_markdown(rows: list[TableRow]) -> str:
    """Table 1 in the paper's shape (columns task x model): median, IQR and minimum ORR of jetx beside
    the paper's median and minimum, repeats and median rank correlation; then every repeat's ORR."""
    if not rows:
        return "_no runs at the base point_\n"
    head = ["", *[f"{r.task.capitalize()} {MODEL_LABELS.get(r.model, r.model)}" for r in rows]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def line(label: str, cells: Iterable[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    line("median ORR, jetx", (paper_number(r.orr.median) for r in rows))
    line("median ORR, paper", (paper_number(r.paper_median) for r in rows))
    line("IQR of ORR, jetx", (f"{paper_number(r.orr.q1)} to {paper_number(r.orr.q3)}" if r.orr.n else "-" for r in rows))
    line("min ORR, jetx", (paper_number(r.orr.minimum) for r in rows))
    line("min ORR, paper", (paper_number(r.paper_min) for r in rows))
    line(f"repeats, jetx (paper {PAPER_REPEATS})",
         (f"{r.orr.n}" + (f" of {r.runs}" if r.runs != r.orr.n else "") for r in rows))
    line("median rank corr., jetx", (paper_number(r.rank_corr.median) for r in rows))
    line("evaluation noise of one run's ORR (bootstrap SE, median)", (paper_number(r.eval_se) for r in rows))
    lines += ["", "ORR of every repeat (seed: ORR), lowest first:", "", "| task, model | repeats |", "|---|---|"]
    for r in rows:
        vals = ", ".join(f"{seed}: {paper_number(v)}" for seed, v in sorted(r.values, key=lambda sv: sv[1]))
        lines.append(f"| {r.task.capitalize()} {MODEL_LABELS.get(r.model, r.model)} | {vals or '-'} |")
    return "\n".join(lines) + "\n"


def table1_csv(rows: list[TableRow]) -> str:
    """Table 1 in long form, one row per task and model."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "model", "repeats", "runs", "orr_median", "orr_min", "orr_q1", "orr_q3", "orr_max",
                "paper_orr_median", "paper_orr_min", "rank_corr_median", "orr_by_seed", "orr_eval_se_median"])
    for r in rows:
        w.writerow([r.task, r.model, r.orr.n, r.runs, *(_num(v) for v in (r.orr.median, r.orr.minimum, r.orr.q1,
                    r.orr.q3, r.orr.maximum, r.paper_median, r.paper_min, r.rank_corr.median)),
                    " ".join(f"{seed}:{v!r}" for seed, v in r.values), _num(r.eval_se)])
    return buf.getvalue()


def _num(x: float | None) -> str:
    return "" if x is None else repr(float(x))


# -- sensitivity ---------------------------------------------------------------------------------------


@dataclass
class SensitivityPoint:
    """One task, model and value of a varied setting."""

    factor: str
    value: Any
    is_base: bool
    task: str
    model: str
    orr: Stats
    rank_corr: Stats


@dataclass
class GapPoint:
    """NN minus tree median difference at one value of a setting, averaged over tasks."""

    factor: str
    value: Any
    is_base: bool
    orr_gap: float | None
    rank_corr_gap: float | None
    tasks: list[str]


def factor_values(data: SweepData, factor: str) -> list[Any]:
    """The values a varied setting takes among the complete runs (every other varied setting at base)."""
    vals: dict[str, Any] = {}
    for r in data.runs:
        # only complete runs: one in flight may not know its settings yet (a noisy run's target error
        # rate is recorded when it finishes), and would show up as a row of its own
        if r.complete and data.at_base(r, except_factor=factor):
            vals.setdefault(format_value(r.settings.get(factor)), r.settings.get(factor))
    return sorted(vals.values(), key=lambda v: (v is None, v if isinstance(v, (int, float)) else str(v)))


def sensitivity(data: SweepData) -> tuple[list[SensitivityPoint], list[GapPoint]]:
    """Figure 6's numbers for every varied setting."""
    points: list[SensitivityPoint] = []
    gaps: list[GapPoint] = []
    for factor in data.varied:
        for value in factor_values(data, factor):
            is_base = same_value(value, data.base.get(factor))
            meds: dict[tuple[str, str], tuple[float | None, float | None]] = {}
            for task in data.tasks():
                for model in data.models():
                    group = [r for r in data.runs if r.task == task and r.model == model and r.complete
                             and same_value(r.settings.get(factor), value) and data.at_base(r, except_factor=factor)]
                    if not group:
                        continue
                    p = SensitivityPoint(factor, value, is_base, task, model, Stats.of(r.orr for r in group),
                                         Stats.of(r.rank_corr for r in group))
                    points.append(p)
                    meds[(task, model)] = (p.orr.median, p.rank_corr.median)
            both = [t for t in data.tasks() if (t, "nn") in meds and (t, "tree") in meds]
            gaps.append(GapPoint(factor, value, is_base,
                                 _mean_diff([meds[(t, "nn")][0] for t in both], [meds[(t, "tree")][0] for t in both]),
                                 _mean_diff([meds[(t, "nn")][1] for t in both], [meds[(t, "tree")][1] for t in both]),
                                 both))
    return points, gaps


def _mean_diff(a: list[float | None], b: list[float | None]) -> float | None:
    d = [x - y for x, y in zip(a, b) if x is not None and y is not None]
    return float(np.mean(d)) if d else None


def sensitivity_csv(points: list[SensitivityPoint], gaps: list[GapPoint]) -> str:
    """Long form: one row per setting, value, task and model, then the NN-tree gaps (task 'mean')."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["factor", "value", "is_base", "task", "model", "repeats", "orr_median", "orr_q1", "orr_q3",
                "rank_corr_median", "rank_corr_q1", "rank_corr_q3"])
    for p in points:
        w.writerow([p.factor, format_value(p.value), int(p.is_base), p.task, p.model, p.orr.n,
                    *(_num(v) for v in (p.orr.median, p.orr.q1, p.orr.q3, p.rank_corr.median, p.rank_corr.q1,
                                         p.rank_corr.q3))])
    for g in gaps:
        w.writerow([g.factor, format_value(g.value), int(g.is_base), "mean:" + "+".join(g.tasks), "nn-tree",
                    len(g.tasks), _num(g.orr_gap), "", "", _num(g.rank_corr_gap), "", ""])
    return buf.getvalue()


def sensitivity_markdown(points: list[SensitivityPoint], gaps: list[GapPoint], data: SweepData) -> str:
    """One Markdown table per varied setting: median [IQR] of ORR and rank correlation."""
    if not data.varied:
        return ""
    out = []
    for factor in data.varied:
        pts = [p for p in points if p.factor == factor]
        cols = sorted({(p.task, p.model) for p in pts},
                      key=lambda tm: (_order(tm[0], TASK_ORDER), _order(tm[1], MODEL_ORDER)))
        values = factor_values(data, factor)
        out.append(f"### {FACTOR_LABELS.get(factor, factor)}\n")
        head = [factor, *[f"{t} {MODEL_LABELS.get(m, m)}" for t, m in cols], "NN - tree (mean over tasks)"]
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "---|" * len(head))
        for metric in ("orr", "rank_corr"):
            for v in values:
                cells = []
                for t, m in cols:
                    p = next((q for q in pts if q.task == t and q.model == m and same_value(q.value, v)), None)
                    s = None if p is None else getattr(p, metric)
                    cells.append("-" if s is None or s.median is None else
                                 f"{paper_number(s.median)} [{paper_number(s.q1)}, {paper_number(s.q3)}] n={s.n}")
                g = next((q for q in gaps if q.factor == factor and same_value(q.value, v)), None)
                gap = None if g is None else (g.orr_gap if metric == "orr" else g.rank_corr_gap)
                label = format_value(v) + (" (base)" if same_value(v, data.base.get(factor)) else "")
                name = "ORR" if metric == "orr" else "rank corr."
                out.append(f"| {name} at {label} | " + " | ".join(cells) + f" | {paper_number(gap)} |")
        out.append("")
    return "\n".join(out)


@dataclass
class GridCell:
    """Repeats of one task, model and combination of the varied settings."""

    task: str
    model: str
    point: dict[str, Any]
    orr: Stats
    rank_corr: Stats


def values_order(values: Iterable[Any]) -> tuple:
    """Sort key of a combination of setting values: numbers by value, then text, unset last."""
    return tuple((v is None, v if isinstance(v, (int, float)) else 0, str(v)) for v in values)


def grid_cells(data: SweepData) -> list[GridCell]:
    """Every (task, model, varied-settings combination) with finished, evaluated runs, in the paper's
    task and model order, then by the settings' values."""
    groups: dict[tuple[str, str, tuple[str, ...]], tuple[dict[str, Any], list[RunRecord]]] = {}
    for r in data.runs:
        if r.complete:
            point = {f: r.settings.get(f) for f in data.varied}
            key = (r.task, r.model, tuple(format_value(v) for v in point.values()))
            groups.setdefault(key, (point, []))[1].append(r)

    def sort_key(item: tuple) -> tuple:
        (task, model, _), (point, _) = item
        return (_order(task, TASK_ORDER), task, _order(model, MODEL_ORDER), model, values_order(point.values()))

    return [GridCell(task, model, point, Stats.of(r.orr for r in runs), Stats.of(r.rank_corr for r in runs))
            for (task, model, _), (point, runs) in sorted(groups.items(), key=sort_key)]


def grid_markdown(cells: list[GridCell], data: SweepData) -> str:
    """One row per grid cell: median [IQR] and minimum ORR, median rank correlation, repeats."""
    head = ["task", "model", *data.varied, "repeats", "median ORR [IQR]", "min ORR", "median rank corr."]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        vals = [format_value(v) for v in c.point.values()]
        lines.append("| " + " | ".join([c.task, MODEL_LABELS.get(c.model, c.model), *vals, str(c.orr.n),
                                        f"{paper_number(c.orr.median)} [{paper_number(c.orr.q1)}, {paper_number(c.orr.q3)}]",
                                        paper_number(c.orr.minimum), paper_number(c.rank_corr.median)]) + " |")
    return "\n".join(lines) + "\n"


def grid_csv(cells: list[GridCell], data: SweepData) -> str:
    """The grid cells as CSV (full precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "model", *data.varied, "repeats", "orr_median", "orr_q1", "orr_q3", "orr_min",
                "rank_corr_median"])
    for c in cells:
        w.writerow([c.task, c.model, *[format_value(v) for v in c.point.values()], c.orr.n, c.orr.median,
                    c.orr.q1, c.orr.q3, c.orr.minimum, c.rank_corr.median])
    return buf.getvalue()


def _order(x: str, order: Sequence[str]) -> int:
    return order.index(x) if x in order else len(order)


# -- the command ------------------------------------------------------------------------------------


def write_tables(data: SweepData, folder: Path) -> dict[str, Path]:
    """Write table1.md, table1.csv, (when something varies) sensitivity.md / .csv and (when two or more
    settings vary) grid.md / .csv into `folder`."""
    rows = table1(data)
    paths = {}
    header = (f"# {data.name}: oracle regret ratio (Table 1 shape)\n\n"
              f"Median, interquartile range and minimum over repeats of the final model's ORR (jetx eval), "
              f"at the base point{_base_text(data)}; the paper's median and minimum (10 repeats) beside "
              f"them; then every repeat's value.\n\n"
              + (f"Results files of commit {data.commit}.\n\n" if data.commit else "")
              + "".join(f"Left out: {s}\n\n" for s in data.skipped_dirs))
    paths["table1_md"] = folder / "table1.md"
    write_text_atomic(paths["table1_md"], header + table1_markdown(rows))
    paths["table1_csv"] = folder / "table1.csv"
    write_text_atomic(paths["table1_csv"], table1_csv(rows))
    if data.varied:
        points, gaps = sensitivity(data)
        paths["sensitivity_md"] = folder / "sensitivity.md"
        write_text_atomic(paths["sensitivity_md"], f"# {data.name}: sensitivity (Figure 6 numbers)\n\n"
                          "Median [IQR] over repeats, n = finished repeats.\n\n" + sensitivity_markdown(points, gaps, data))
        paths["sensitivity_csv"] = folder / "sensitivity.csv"
        write_text_atomic(paths["sensitivity_csv"], sensitivity_csv(points, gaps))
    if data.is_grid:
        cells = grid_cells(data)
        paths["grid_md"] = folder / "grid.md"
        write_text_atomic(paths["grid_md"], f"# {data.name}: every cell of the grid\n\nFinished, evaluated runs per "
                          "task, model and combination of the varied settings.\n\n" + grid_markdown(cells, data))
        paths["grid_csv"] = folder / "grid.csv"
        write_text_atomic(paths["grid_csv"], grid_csv(cells, data))
    return paths


def _base_text(data: SweepData) -> str:
    if not data.varied:
        return ""
    return " (" + ", ".join(f"{f} = {format_value(data.base.get(f))}" for f in data.varied) + ")"


def status_counts(data: SweepData) -> dict[str, int]:
    """Runs by state: finished and evaluated, finished without evaluation, unfinished, failed; planned."""
    c = {"complete": 0, "not_evaluated": 0, "unfinished": 0, "failed": 0}
    for r in data.runs:
        if r.complete:
            c["complete"] += 1
        elif r.error:
            c["failed"] += 1
        elif r.status == "finished":
            c["not_evaluated"] += 1
        else:
            c["unfinished"] += 1
    if data.planned is not None:
        c["planned"] = data.planned
    return c
