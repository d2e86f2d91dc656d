"""`jetx replay`: write chosen trajectories as a Rerun recording (.rrd) or a Tacview file (.acmi).

The output format follows the file name: `.rrd` -> `jetx.viz.scene.rerun_export`, `.acmi` (or `.txt.acmi`)
-> `jetx.viz.scene.acmi`; `--spawn` opens a Rerun viewer instead of (or as well as) writing an .rrd.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from jetx.errors import JetxError
from jetx.viz.scene.acmi import RATE_HZ as ACMI_RATE_HZ
from jetx.viz.scene.acmi import Reference, write_acmi
from jetx.viz.scene.rerun_export import RATE_HZ as RRD_RATE_HZ
from jetx.viz.scene.rerun_export import write_rrd
from jetx.viz.scene.run_view import load_run_view

MIN_RATE_HZ, MAX_RATE_HZ = 0.01, 1000.0  # pose samples per second; a 25 s flight has 1 to 25 000 poses per jet
REF_ALT_RANGE_M = (-1000.0, 10_000.0)  # Tacview reference ground altitude: below the Dead Sea to above any airfield

FORMATS = {".rrd": "rerun", ".acmi": "tacview"}


def output_format(out: str | Path) -> str:
    """'rerun' or 'tacview' from the file name; JetxError for anything else."""
    suffix = Path(out).suffix.lower()
    if suffix not in FORMATS:
        raise JetxError(f"{out}: unknown replay format {suffix or '(no suffix)'}; use .rrd (Rerun) or .acmi (Tacview)")
    return FORMATS[suffix]


def replay(run: str | Path, traj_ids: Sequence[int], out: str | Path | None = None, spawn: bool = False,
           update: int | None = None, ref: Reference | None = None, rate_hz: float | None = None) -> Path | None:
    """Write trajectories `traj_ids` of a run to `out` (.rrd or .acmi) and/or spawn a Rerun viewer.

    Args:
        run: the run folder.
        traj_ids: trajectory ids (one or more).
        out: output file; its suffix picks the format.
        spawn: open the Rerun viewer (with an .rrd `out`, also write the file).
        update: reward-tree update whose leaves and rewards to show (default the last).
        ref: Tacview reference point (default `Reference()`); only for .acmi.
        rate_hz: pose samples per second (default 10).

    Returns:
        The written file, or None when only spawning.

    Raises:
        JetxError: missing run, update or trajectory; no destination; unknown format; unwritable file.
    """
    if not traj_ids:
        raise JetxError("replay needs at least one --traj")
    if rate_hz is not None and not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise JetxError(f"--rate must be a number of pose samples per second in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g}, "
                        f"got {rate_hz}")
    lo, hi = REF_ALT_RANGE_M
    if ref is not None and not (math.isfinite(ref.alt) and lo <= ref.alt <= hi):
        raise JetxError(f"--ref-alt must be a ground altitude in {lo:g}..{hi:g} m, got {ref.alt}")
    if out is None and not spawn:
        raise JetxError("replay needs --out FILE.rrd|FILE.acmi, --spawn, or both")
    fmt = None if out is None else output_format(out)
    if fmt == "tacview" and spawn:
        raise JetxError("--spawn opens Rerun, which reads .rrd recordings: use --out FILE.rrd with --spawn")
    if ref is not None and fmt != "tacview":
        raise JetxError("--ref-lat/--ref-lon/--ref-alt only apply to Tacview (.acmi) output")
    if out is not None and not Path(out).parent.exists():
        raise JetxError(f"{out}: folder {Path(out).parent} does not exist")
    view = load_run_view(run, update=update, traj_ids=list(dict.fromkeys(int(i) for i in traj_ids)))
    ids = [t.id for t in view.trajectories]
    if fmt == "tacview":
        return write_acmi(view, ids, out, ref or Reference(), ACMI_RATE_HZ if rate_hz is None else rate_hz)  # type: ignore[arg-type]
    return write_rrd(view, ids, out, spawn=spawn, rate_hz=RRD_RATE_HZ if rate_hz is None else rate_hz)
