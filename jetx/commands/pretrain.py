"""The `jetx pretrain` command: check the options, pretrain the dynamics ensemble
(`jetx.trainer.pets.pretrain.pretrain`) with rich progress bars on stderr, print a summary of its errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from jetx.errors import JetxError


class PretrainDisplay:
    """`PretrainProgress` drawn as rich progress bars on stderr: collecting, then training.

    Where stderr is not a terminal (a log file), a line of losses is printed every 5 validation checks too.
    """

    def __init__(self, task: str, eval_every: int) -> None:
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        self.eval_every = eval_every
        self.console = Console(stderr=True)
        self.progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                                 console=self.console, transient=False)
        self.jobs: dict[str, Any] = {}
        self.task = task

    def __enter__(self) -> "PretrainDisplay":
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, phase: str, done: int, total: int, stats: dict[str, float]) -> None:
        if phase == "trained":
            best = f"best val mse {stats['best_val_mse']:.4f}"
            self.progress.update(self.jobs["training"], completed=done, info=best)
            self.progress.stop()  # the errors are measured and the file written after the bars
            return
        if phase not in self.jobs:
            title = f"collecting {self.task} transitions" if phase == "collecting" else "training dynamics ensemble"
            self.jobs[phase] = self.progress.add_task(title, total=total, info="")
        if phase == "collecting" or not stats:
            self.progress.update(self.jobs[phase], completed=done)
            return
        self.progress.update(self.jobs[phase], completed=done, info=f"val mse {stats['val_mse']:.4f}")
        if not self.console.is_terminal and done % (5 * self.eval_every) == 0:  # logs: a line now and then
            self.console.print(f"step {done}: train loss {stats['train_loss']:.4f}, val loss {stats['val_loss']:.4f}, "
                               f"val mse {stats['val_mse']:.4f}")


def pretrain_command(
    task: str,
    transitions: int = 100_000,
    steps: int = 100_000,
    batch: int = 256,
    out: str | Path | None = None,
    data: str | Path | None = None,
    deterministic: bool = False,
    patience: int = 10,
    seed: int = 0,
    max_minutes: float | None = None,
    threads: int | None = 1,
    init: str | Path | None = None,
    activation: str = "relu",
) -> str:
    """`jetx pretrain`: check the options, pretrain with progress bars, print (and return) a summary of the
    validation errors.

    ``activation`` names the hidden nonlinearity (`jetx.trainer.pets.dynamics.ACTIVATIONS`); see docs/pets.md
    for why 'silu' trains better than the authors' (and the shipped files') 'relu'.

    ``threads`` sets torch's intra-op threads (process-wide). The default 1 is deliberate: on this
    project's shared 2-core machines two OpenMP threads ran training 6-20x *slower* than one whenever
    other processes were busy (threads wait on each other); on an idle many-core machine pass more.
    """
    import torch

    from jetx.trainer.flight.task_names import check_task
    from jetx.trainer.pets.dynamics import ACTIVATIONS, DynamicsConfig, default_weights_path
    from jetx.trainer.pets.pretrain import PretrainConfig, pretrain

    task = check_task(task)
    if transitions < 1000:
        raise JetxError(f"--transitions must be at least 1000, got {transitions}")
    if steps < 1:
        raise JetxError(f"--steps must be at least 1, got {steps}")
    if not 1 <= batch <= transitions:
        raise JetxError(f"--batch must be in [1, transitions={transitions}], got {batch}")
    if patience < 0:
        raise JetxError(f"--patience must be >= 0, got {patience}")
    if max_minutes is not None and not max_minutes > 0:
        raise JetxError(f"--max-minutes must be > 0, got {max_minutes}")
    if data is not None and Path(data).suffix != ".npz":
        raise JetxError(f"--data must be a .npz file, got {data}")
    if activation not in ACTIVATIONS:
        raise JetxError(f"--activation must be one of {', '.join(ACTIVATIONS)}, got {activation!r}")
    if threads is not None:
        if threads < 1:
            raise JetxError(f"--threads must be >= 1, got {threads}")
        torch.set_num_threads(threads)
    cfg = PretrainConfig(transitions=transitions, steps=steps, batch=batch, patience=patience, seed=seed,
                         max_seconds=None if max_minutes is None else 60.0 * max_minutes)
    model_cfg = DynamicsConfig(probabilistic=not deterministic, activation=activation)
    with PretrainDisplay(task, cfg.eval_every) as display:
        model, meta = pretrain(task, out, cfg, model_cfg, data_path=data, init=init, progress=display)
    path = Path(out) if out is not None else default_weights_path(task)
    stop = f"{meta['steps_done']} steps" + (f" (stopped: {meta['stop_reason']})" if meta["stopped_early"] else "")
    lines = [
        f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB): {task}, {model.extra_repr()}, {stop}, "
        f"best step {meta['best_step']}" + (f" (+{meta['steps_before']} before)" if meta["steps_before"] else "")
        + f", {meta['train_seconds']:.0f} s training",
        f"validation one-step MSE (normalised) per member: {', '.join(f'{v:.4f}' for v in meta['val_mse'])}",
        "held-out random-policy RMSE (SI units), model / no-change baseline:",
    ]
    for k, res in meta["errors_random"].items():
        parts = [f"{g} {res['model'][g]:.3g}/{res['no_change'][g]:.3g}" for g in res["model"]]
        lines.append(f"  {k:>2}-step: " + ", ".join(parts))
    summary = "\n".join(lines)
    typer.echo(summary)
    return summary
