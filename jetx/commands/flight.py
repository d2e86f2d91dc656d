"""The flight commands: `jetx fly` (one episode, a per-step table, optional CSV) and `jetx demo`.

The episode is flown by `jetx.trainer.pets.policies.fly_policy`; these functions print it with rich and
write the CSV.

CSV layout (`write_csv`): one row per time step t = 0..T (T = episode length in 1 s steps). Columns:
``step``, the 37 state values under `jetx.trainer.flight.state.state_names()` (the state *at* step t, i.e.
after the t-th action), ``action_pitch``, ``action_roll``, ``action_yaw``, ``action_thrust`` (the action
flown during step t, which led to that state), the 30 features of transition t (FEATURE_NAMES; features
are read from the state after the step, so they line up with the row's state) and ``oracle_reward``.
Row 0 is the initial state, with the action, feature and reward cells empty.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Optional

import numpy as np

from jetx.escape import terminal
from jetx.fs import check_output_path, write_text_atomic
from jetx.trainer.flight.state import ACTION_NAMES, state_names
from jetx.trainer.flight.trajectory import Trajectory
from jetx.trainer.pets.policies import fly_policy

# Per-task features shown in the `jetx fly` table (beside altitude, speed, g and thrust).
_TABLE_FEATURES: dict[str, tuple[str, ...]] = {
    "follow": ("dist", "closing_speed", "up_error", "hdg_error"),
    "chase": ("dist", "los_error", "abs_roll"),
    "land": ("dist_hor", "abs_lr_offset", "hdg_error", "pitch_error", "abs_roll"),
}
_LABELS = {"closing_speed": "closing", "up_error": "up err", "hdg_error": "hdg err", "los_error": "LOS err",
           "abs_roll": "|roll|", "pitch_error": "pitch err", "abs_lr_offset": "|lr off|", "dist_hor": "dist hor"}
_ANGLE_FEATURES = {"up_error", "hdg_error", "los_error", "abs_roll", "pitch_error", "roll_error", "fwd_error"}


def csv_columns() -> list[str]:
    """The CSV header: step, 37 state names, 4 actions, 30 features, oracle_reward."""
    from jetx.trainer.flight.features import FEATURE_NAMES

    return ["step", *state_names(), *(f"action_{n}" for n in ACTION_NAMES), *FEATURE_NAMES, "oracle_reward"]


def write_csv(traj: Trajectory, path: Path) -> None:
    """Write `traj` as CSV (module docstring), atomically (`jetx.fs`: a failed write leaves any previous
    file as it was); JetxError if the file cannot be written."""
    cols = csv_columns()
    n_empty = len(cols) - 1 - traj.states.shape[1]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")  # csv's own line ends, as the file always had
    w.writerow(cols)
    w.writerow([0, *(repr(float(v)) for v in traj.states[0]), *([""] * n_empty)])
    for t in range(traj.length):
        w.writerow([
            t + 1,
            *(repr(float(v)) for v in traj.states[t + 1]),
            *(repr(float(v)) for v in traj.actions[t]),
            *(repr(float(v)) for v in traj.features[t]),
            repr(float(traj.oracle_rewards[t])),
        ])
    write_text_atomic(path, buf.getvalue())


def fly_command(task: str, policy_name: str, seed: int, csv_path: Optional[Path]) -> Trajectory:
    """`jetx fly`: fly, print the per-step table, the return and the end reason, optionally write CSV."""
    from rich.console import Console
    from rich.table import Table

    from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_UNITS
    from jetx.trainer.flight.units import LENGTH_UNIT_M

    if csv_path is not None:
        check_output_path(csv_path)  # before the flight: a bad --csv fails at once
    traj = fly_policy(task, policy_name, seed)
    if csv_path is not None:
        write_csv(traj, csv_path)
    shown = _TABLE_FEATURES[traj.task]
    table = Table(title=f"{traj.task}, policy {policy_name}, seed {seed}", title_justify="left")
    for head in ("t s", "alt m", "speed m/s", "g"):
        table.add_column(head, justify="right")
    for name in shown:
        unit = "deg" if name in _ANGLE_FEATURES else FEATURE_UNITS[name]
        table.add_column(f"{_LABELS.get(name, name)} {unit}", justify="right")
    table.add_column("thrust kN", justify="right")
    table.add_column("reward", justify="right")
    fi = FEATURE_INDEX
    for t in range(traj.length):
        s, f = traj.states[t + 1], traj.features[t]
        cells = [f"{t + 1}", f"{s[2]:.0f}", f"{np.linalg.norm(s[3:6]):.0f}", f"{f[fi['g_force']]:.1f}"]
        for name in shown:
            v = f[fi[name]]
            cells.append(f"{math.degrees(v):.1f}" if name in _ANGLE_FEATURES else f"{v:.1f}")
        cells += [f"{f[fi['thrust']]:.0f}", f"{traj.oracle_rewards[t]:.2f}"]
        table.add_row(*cells)
    console = Console()
    console.print(table)
    console.print(
        f"return {traj.oracle_return:.2f} over {traj.length} steps; end: {traj.end_reason} "
        f"(lengths in u = {LENGTH_UNIT_M:g} m)"
    )
    if csv_path is not None:
        console.print(f"wrote {terminal(os.fsdecode(csv_path))} ({traj.length + 1} rows, {len(csv_columns())} columns)",
                      markup=False)
    return traj


def demo_command(seed: int = 0) -> list[Trajectory]:
    """`jetx demo`: one random-policy episode of each task, one summary line each."""
    from jetx.trainer.flight.task_names import TASKS

    out = []
    for task in TASKS:
        traj = fly_policy(task, "random", seed)
        out.append(traj)
        print(
            f"{task:<7} steps {traj.length:>2}  return {traj.oracle_return:>10.2f}  "
            f"end {traj.end_reason:<16} min altitude {traj.states[:, 2].min():>6.0f} m",
            flush=True,
        )
    return out
