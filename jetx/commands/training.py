"""The training commands: `jetx train`, `jetx eval` and `jetx runs`.

They choose the run folder, start or resume the loop (`jetx.trainer.loop.online`, which reports each
episode through a callback), evaluate a run (`jetx.trainer.loop.evaluate`), draw the rich progress bars
and print the summaries.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from jetx.errors import JetxError
from jetx.escape import terminal
from jetx.trainer.loop.config import DEMO, TrainConfig, read_config_file, with_overrides
from jetx.trainer.loop.online import TrainResult, resume, train


def _console(stderr: bool = False) -> Any:
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


class TrainProgress:
    """A rich progress bar: episode i/N, preferences, leaves, 0-1 loss, oracle return and ORR."""

    def __init__(self, cfg: TrainConfig, start: int) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        # episode count first and a short bar, so an 80-column terminal still shows every number
        self.progress = Progress(
            TextColumn("[bold]{task.description}"), MofNCompleteColumn(), BarColumn(bar_width=10),
            TextColumn("{task.fields[stats]}"), TimeElapsedColumn(),
            console=_console(stderr=True), transient=False,
        )
        self.ref_task: Any = None
        self.task = self.progress.add_task(f"{cfg.task} {cfg.model}", total=cfg.episodes,
                                           completed=start, stats="", visible=False)

    def __enter__(self) -> "TrainProgress":
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def reference(self, phase: str, done: int, total: int) -> None:
        """Progress of building the task's reference data (first run of a task only)."""
        if self.ref_task is None:
            self.ref_task = self.progress.add_task("reference data", total=total, stats="")
        self.progress.update(self.ref_task, completed=done, stats=phase)

    def episode(self, row: dict[str, Any], cfg: TrainConfig) -> None:
        """After each committed episode."""
        leaves = row.get("n_leaves")
        loss = row.get("loss_01")
        orr = row.get("orr")
        stats = (f"prefs {row['n_prefs']} leaves {'-' if leaves is None else leaves} "
                 f"loss {'-' if loss is None else f'{loss:.3f}'} return {row['oracle_return']:.0f} "
                 f"ORR {'-' if orr is None else f'{orr:.2f}'}")
        self.progress.update(self.task, completed=row["episode"], stats=stats, visible=True)


def demo_run_dir(root: str | Path = "runs") -> Path:
    """A fresh ``runs/demo-YYYYmmdd-HHMMSS[-n]`` folder name."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(root) / f"demo-{stamp}"
    n = 1
    while path.exists():
        n += 1
        path = Path(root) / f"demo-{stamp}-{n}"
    return path


def train_command(run: str | None, resume_dir: str | None, overrides: dict[str, Any], quiet: bool,
                  config_file: str | None = None) -> TrainResult:
    """`jetx train`: resume, demo (no options at all) or a new run with the paper's defaults.

    Runs labelled by people get their answers from `jetx label` sessions (`jetx.label.human.HumanAnnotator`,
    the `people` of `jetx.trainer.loop.online.train`).
    """
    from jetx.label.human import HumanAnnotator

    if config_file is not None:
        overrides = {**read_config_file(config_file), **{k: v for k, v in overrides.items() if v is not None}}
    if overrides.get("dynamics") is not None:  # absolute, so a resume from another folder finds it
        overrides = {**overrides, "dynamics": str(Path(overrides["dynamics"]).resolve())}
    if resume_dir is not None:
        if run is not None and Path(run) != Path(resume_dir):
            raise JetxError(f"--run {run} contradicts --resume {resume_dir}; give only --resume")
        from jetx.trainer.loop.config import load_config
        from jetx.trainer.loop.store import RunStore

        with RunStore.open(resume_dir, readonly=True) as store:
            cfg = load_config(store)
            start = len(store.online_episodes())
        return _with_display(lambda prog, ref: resume(resume_dir, overrides, prog, ref, HumanAnnotator), cfg, start,
                             quiet, Path(resume_dir))
    given = {k: v for k, v in overrides.items() if v is not None}
    if not given and run is None:
        cfg, run_dir = DEMO, demo_run_dir()
        if not quiet:
            sys.stdout.write(f"demo: {cfg.episodes} episodes of {cfg.task} with jetx's reward tree ({cfg.model}) and "
                             f"{cfg.prefs} preferences, into {run_dir}\n(the paper's run: jetx train --task "
                             f"{cfg.task} --model tree --run runs/{cfg.task}-tree-0)\n")
    else:
        cfg = with_overrides(TrainConfig(), overrides)
        name = f"{cfg.task}-{cfg.model}-{cfg.seed}" + ("" if cfg.query == "random" else f"-{cfg.query}")
        run_dir = Path(run) if run is not None else Path("runs") / name
    return _with_display(lambda prog, ref: train(cfg, run_dir, prog, ref, HumanAnnotator), cfg, 0, quiet, run_dir)


def _with_display(fn: Any, cfg: TrainConfig, start: int, quiet: bool, run_dir: Path) -> TrainResult:
    if quiet:
        return fn(None, None)
    try:
        with TrainProgress(cfg, start) as bar:
            result = fn(bar.episode, bar.reference)
    except KeyboardInterrupt:
        _console(stderr=True).print(f"interrupted; continue with: jetx train --resume {terminal(str(run_dir))}",
                                    markup=False)
        raise SystemExit(130)
    last = result.last_metrics or {}
    msg = (f"{result.status}: {result.run_dir} ({cfg.task}, {cfg.model}, {result.episodes_done} episodes, "
           f"{last.get('n_prefs', 0)} preferences")
    if result.timings.get("run_s") is not None:
        msg += f", {result.timings['run_s']:.0f} s"
    msg += f"); next: jetx eval {result.run_dir}"
    sys.stdout.write(terminal(msg) + "\n")
    return result


def eval_command(run: str, rollouts: int, as_json: bool, fresh: bool) -> dict[str, Any]:
    """`jetx eval`: print the ORR and the three medians (or one JSON object)."""
    from jetx.trainer.loop.evaluate import evaluate_run

    if as_json:
        result = evaluate_run(run, rollouts=rollouts, fresh=fresh)
        keys = ("orr", "median_return_model", "median_return_oracle", "median_return_random", "rollouts")
        out = {k: result[k] for k in keys}
        out.update({k: result[k] for k in ("run", "task", "model", "seed", "update", "oracle_random_source")})
        sys.stdout.write(json.dumps(out) + "\n")
        return result
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    # The bar starts with the first rollout, so input refused before that is the only line printed.
    bars: list[Progress] = []
    tasks: dict[str, Any] = {}

    def tick(agent: str, done: int, total: int) -> None:
        if not bars:
            bars.append(Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TimeElapsedColumn(), console=_console(stderr=True), transient=True))
            bars[0].start()
        if agent not in tasks:
            tasks[agent] = bars[0].add_task(f"{agent} agent", total=total)
        bars[0].update(tasks[agent], completed=done)

    try:
        result = evaluate_run(run, rollouts=rollouts, fresh=fresh, progress=tick)
    finally:
        if bars:
            bars[0].stop()
    orr = result["orr"]
    sys.stdout.write(
        f"{terminal(str(result['run']))}: {result['task']}, {result['model']} (seed {result['seed']}), update "
        f"{result['update']}, {rollouts} rollouts per agent\n"
        f"  median oracle return: model {result['median_return_model']:.2f}, oracle "
        f"{result['median_return_oracle']:.2f}, random {result['median_return_random']:.2f}\n"
        f"  ORR = (oracle - model) / (oracle - random) = {'undefined' if orr is None else f'{orr:.3f}'}\n")
    return result


def runs_command(folder: str, as_json: bool) -> None:
    """`jetx runs`: a table (or JSON lines) of the runs under `folder`."""
    from jetx.trainer.loop.runs import list_runs, runs_table

    rows = list_runs(folder)
    if as_json:
        for r in rows:
            sys.stdout.write(json.dumps(r.to_dict()) + "\n")
        return
    if not rows:
        sys.stdout.write(f"no runs under {terminal(folder)}\n")
        return
    sys.stdout.write(terminal(runs_table(rows), newlines=True) + "\n")  # run names are folder names: any bytes
