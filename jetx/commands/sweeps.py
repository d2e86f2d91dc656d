"""`jetx sweep` and `jetx sweep-report`: the progress view, the messages and the closing summary.

The work is `jetx.sweep.runner.run_sweep` and `jetx.sweep.report.sweep_report`, which print nothing; the
sweep reports its events to the `SweepView` here.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from jetx.escape import terminal
from jetx.sweep.folder import LOG_FILE, episodes_done
from jetx.sweep.jobs import JobResult, PrepareOutcome, RunJob, RunOutcome
from jetx.sweep.runner import RunsPlanned, SweepProgress, SweepSummary, run_sweep
from jetx.sweep.spec import load_spec


class SweepView(SweepProgress):
    """The rich progress view: runs done / running / failed / skipped, episodes, elapsed, ETA.

    The ETA divides the episodes still to fly by the episode rate this process has achieved so far
    (in-flight runs' progress is read from their stores), so it accounts for the parallelism in use.
    With `show` off it keeps count without drawing or printing anything.
    """

    def __init__(self, show: bool = True) -> None:
        self.name, self.total, self.skipped = "", 0, 0
        self.units_total = self.units_start = self.units_closed = 0  # closed: of runs no longer in flight
        self.inflight: dict[str, tuple[Path, int, int]] = {}  # name -> (run dir, episodes at start, episodes)
        self.done = self.failed = 0
        self.backend, self.slots = "", 0
        self.t0 = time.time()
        self._last_poll = 0.0
        self._live: Any = None
        self._console: Any = None
        if show:
            from rich.console import Console

            self._console = Console(stderr=True, highlight=False)

    def message(self, text: str) -> None:
        """A line above the live view (or on its own when there is no terminal)."""
        if self._console is not None:
            self._console.print(text)

    # the sweep's events

    def preparing(self, keys: list[str]) -> None:
        self.message(f"preparing reference data and calibration: {', '.join(keys)}")

    def prepared(self, result: JobResult) -> None:
        outcome = result.outcome
        if isinstance(outcome, PrepareOutcome):
            self.message(f"  {outcome.key}: reference data from {outcome.origin}, {outcome.reference_s:.0f} s")

    def runs_planned(self, plan: RunsPlanned) -> None:
        self.name, self.total, self.skipped = plan.name, plan.total, plan.skipped
        self.units_total, self.units_start, self.units_closed = plan.units_total, plan.units_done, plan.units_done
        self.backend, self.slots = plan.backend, plan.slots
        self.t0 = time.time()
        if plan.to_run and plan.skipped:
            known = (f" ({plan.from_results} known from results files of commit {plan.commit[:12]} alone)"
                     if plan.from_results else "")
            self.message(f"{plan.skipped} of {plan.total} runs already finished{known}; running the "
                         f"other {plan.to_run}")
        if self._console is not None and self._console.is_terminal:
            from rich.live import Live

            self._live = Live(self._render(), console=self._console, refresh_per_second=2, transient=False)
            self._live.start()

    def run_started(self, job: RunJob) -> None:
        self.inflight[job.name] = (Path(job.run_dir), job.done_before, job.done_before)
        self.tick()

    def run_ended(self, job: RunJob, result: JobResult) -> None:
        _, start, _ = self.inflight.pop(job.name, (None, 0, 0))
        if result.finished:
            self.done += 1
            self.units_closed += job.units - start
        else:
            self.failed += 1
        if self._live is None and self._console is not None:
            if result.finished:
                orr = result.outcome.orr if isinstance(result.outcome, RunOutcome) else None
                self._console.print(f"  done {job.name}: ORR {'-' if orr is None else f'{orr:.3f}'}, "
                                    f"{result.wall_s or 0:.0f} s  [{self._counts()}]")
            else:
                self._console.print(f"  FAILED {job.name}: {result.error}  [{self._counts()}]")
        self.tick()

    def tick(self) -> None:
        """Re-read in-flight progress (at most every 2 s) and redraw."""
        self._poll()
        if self._live is not None:
            self._live.update(self._render())

    def runs_ended(self) -> None:
        if self._live is not None:
            self._poll(force=True)
            self._live.update(self._render())
            self._live.stop()
            self._live = None

    # the numbers

    def _poll(self, force: bool = False) -> None:
        now = time.time()
        if not force and now - self._last_poll < 2.0:
            return
        self._last_poll = now
        for name, (run_dir, start, _) in list(self.inflight.items()):
            self.inflight[name] = (run_dir, start, max(start, episodes_done(run_dir)))

    def units_done(self) -> int:
        """Work units (episodes) done, counting in-flight runs' committed episodes."""
        return self.units_closed + sum(e - s for _, s, e in self.inflight.values())

    def eta_s(self) -> float | None:
        """Seconds left at the rate achieved so far, or None before any progress."""
        elapsed = time.time() - self.t0
        gained = self.units_done() - self.units_start
        if gained <= 0 or elapsed <= 0:
            return None
        return max(0.0, (self.units_total - self.units_done()) * elapsed / gained)

    def _counts(self) -> str:
        return (f"{self.skipped + self.done}/{self.total} done, {len(self.inflight)} running, "
                f"{self.failed} failed")

    def _render(self) -> Any:
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        elapsed = time.time() - self.t0
        eta = self.eta_s()
        head = Table.grid(padding=(0, 2))
        head.add_row(
            Text(f"sweep {self.name}", style="bold"),
            ProgressBar(total=max(1, self.total), completed=self.skipped + self.done, width=30),
            Text(f"runs {self.skipped + self.done}/{self.total} done ({self.skipped} skipped)  "
                 f"running {len(self.inflight)}  failed {self.failed}"),
        )
        head.add_row(
            Text(f"{self.backend}, {self.slots} workers", style="dim"), Text(""),
            Text(f"episodes (incl. eval) {self.units_done()}/{self.units_total}  elapsed {_hms(elapsed)}  "
                 f"ETA {'-' if eta is None else _hms(eta)}"),
        )
        rows = Table(show_header=True, header_style="dim", box=None, padding=(0, 2))
        rows.add_column("running")
        rows.add_column("episodes", justify="right")
        for name, (_, _, e) in list(self.inflight.items())[:16]:
            rows.add_row(name, str(e))
        return Group(head, rows) if self.inflight else head


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def format_summary(summary: SweepSummary) -> str:
    """The closing line(s) of `jetx sweep`."""
    n_new = len(summary.executed) - len(summary.failed)
    lines = [f"sweep {summary.name}: {summary.finished}/{summary.total} runs finished "
             f"({len(summary.skipped)} already"
             + (f", {len(summary.from_results)} of them known from results files alone" if summary.from_results else "")
             + f", {n_new} now, {len(summary.resumed)} of them resumed), "
             f"{len(summary.failed)} failed; {summary.wall_s:.0f} s with {summary.workers} {summary.backend} workers"]
    for name, err in list(summary.failed.items())[:5]:
        lines.append(f"  failed {name}: {err}")
    if summary.failed:
        lines.append(f"  re-run the same command to retry the failed runs; logs: {summary.out}/runs/NAME/{LOG_FILE}")
    else:
        # runs known from results files alone have no run folder: only the results folder has them all
        lines.append(f"next: jetx sweep-report {summary.results_dir if summary.from_results else summary.out}")
    return "\n".join(lines)


def _list_runs(spec: Path) -> None:
    s = load_spec(spec)
    plans = s.plans()
    for p in plans:
        extra = f" error_rate={p.error_rate:g}" if p.needs_calibration else ""
        typer.echo(f"{p.name}{extra}")
    typer.echo(f"{len(plans)} runs ({len(s.tasks)} tasks x {len(s.models)} models x {len(s.seeds)} seeds x "
               f"{len(plans) // max(1, len(s.tasks) * len(s.models) * len(s.seeds))} settings)")


def sweep_command(spec: Path, out: Path | None, workers: int | None, ray: str | None, quiet: bool,
                  dry_run: bool, results: Path | None = None) -> int:
    """`jetx sweep`: run the sweep (or list its runs with --dry-run); returns the exit code."""
    if dry_run:
        _list_runs(spec)
        return 0
    if out is None:
        out = Path("runs") / "sweeps" / load_spec(spec).name
    try:
        summary = run_sweep(spec, out, workers=workers, ray=ray, results=results,
                            progress=None if quiet else SweepView())
    except KeyboardInterrupt:
        typer.echo(terminal(f"interrupted; continue with the same command (jetx sweep {spec} --out {out})"), err=True)
        return 130
    typer.echo(terminal(format_summary(summary), newlines=True), err=quiet)
    return 1 if summary.failed else 0


def sweep_report_command(folder: Path, out: Path | None, window: int | None, img: Path | None,
                         commit: str | None) -> None:
    """`jetx sweep-report`: write the tables, the HTML report (and PNG figures), print Table 1 and the files."""
    from jetx.sweep.report import sweep_report

    report = sweep_report(folder, out, window, img, commit)
    for line in report.skipped:  # folder names: any bytes
        typer.echo(terminal(f"left out: {line}"), err=True)
    typer.echo(terminal(report.table1, newlines=True))
    for path in report.paths.values():
        typer.echo(terminal(f"wrote {path}"))
