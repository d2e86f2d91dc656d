"""Imported sorties as tables: the features table every jetx reader takes, and the states sidecar.

* **Features table** (``--out FLIGHTS.csv|.parquet``): columns ``traj`` (0, 1, ... over all sources and
  episodes, in order), ``t`` (step 0 .. T-1) and the 30 features in `FEATURE_NAMES` order, nothing else,
  so `jetx fit`'s default selection (every numeric column besides traj and t) is exactly the features.
  Features the recording cannot give are NaN (``thrust``, ``delta_thrust`` without a Throttle).
* **States sidecar** (``FLIGHTS.states.csv|.parquet`` beside it): what a viewer needs to replay the
  sorties in 3D, and where they came from: ``traj``, ``t`` (state 0 .. T), ``time_s`` (recording time),
  the 37 state columns (`state_names`, in the local frame), the frame (``origin_lat``, ``origin_lon``,
  ``origin_alt_m``, ``frame_heading_deg``) and the textual ``source``, ``ego``, ``reference``,
  ``end_reason``. No reader of the features table looks at it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.sorties.episodes import Reference, Sortie, sorties
from jetx.sorties.estimate import WINDOW_S
from jetx.sorties.recording import read_recording
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.state import state_names

THRUST_FEATURES = ("thrust", "delta_thrust")


@dataclass
class ImportResult:
    """What `import_sorties` read: the sorties and the notes worth telling the user."""

    sorties: list[Sortie]
    notes: list[str] = field(default_factory=list)

    def features_table(self) -> dict[str, np.ndarray]:
        """The features table's columns (module docstring)."""
        return features_columns(self.sorties)

    def states_table(self) -> dict[str, np.ndarray]:
        """The states sidecar's columns (module docstring)."""
        cols: dict[str, list] = {"traj": [], "t": [], "time_s": []}
        names = state_names()
        S = np.concatenate([s.states for s in self.sorties]) if self.sorties else np.zeros((0, len(names)))
        for k, s in enumerate(self.sorties):
            n = len(s.states)
            cols["traj"] += [k] * n
            cols["t"] += list(range(n))
            cols["time_s"] += (s.start_s + np.arange(n)).tolist()
        out: dict[str, np.ndarray] = {k: np.asarray(v) for k, v in cols.items()}
        for i, name in enumerate(names):
            out[name] = S[:, i]
        for key, get in (("origin_lat", lambda s: s.frame.lat), ("origin_lon", lambda s: s.frame.lon),
                         ("origin_alt_m", lambda s: s.frame.alt), ("frame_heading_deg", lambda s: s.frame.heading_deg),
                         ("source", lambda s: s.source), ("ego", lambda s: s.ego),
                         ("reference", lambda s: s.reference), ("end_reason", lambda s: s.end_reason)):
            out[key] = np.asarray([get(s) for s in self.sorties for _ in range(len(s.states))])
        return out


def features_columns(found: Sequence[Sortie], first_traj: int = 0) -> dict[str, np.ndarray]:
    """traj, t and the 30 feature columns of `found`, trajectory ids from `first_traj`."""
    X = np.concatenate([s.features for s in found]) if found else np.zeros((0, len(FEATURE_NAMES)))
    out = {
        "traj": np.concatenate([np.full(s.steps, first_traj + k, dtype=np.int64) for k, s in enumerate(found)])
        if found else np.zeros(0, np.int64),
        "t": np.concatenate([np.arange(s.steps, dtype=np.int64) for s in found]) if found else np.zeros(0, np.int64),
    }
    for i, name in enumerate(FEATURE_NAMES):
        out[name] = X[:, i]
    return out


def import_sorties(sources: Sequence[str | Path], task: str, ego: str, reference: Reference,
                   window_s: float = WINDOW_S, max_steps: Optional[int] = None,
                   progress: Optional[Callable[[str, int], None]] = None) -> ImportResult:
    """Read every source and return all their episodes (jetx.sorties.episodes); `progress(source, n)` is
    called after each source with its episode count.

    Raises:
        JetxError: an unreadable or malformed source (naming it, and the line), a selector that matches
            none or several objects, or no episode at all.
    """
    if not sources:
        raise JetxError("import needs at least one recording")
    if not (0.1 <= window_s <= 10.0):
        raise JetxError(f"--window must be in 0.1..10 s, got {window_s:g}")
    found: list[Sortie] = []
    notes: list[str] = []
    for src in sources:
        rec = read_recording(src)
        got = sorties(rec, task, ego, reference, window_s, max_steps)
        if not got:
            notes.append(f"{src}: no span of at least 1 s in which both jets exist; no episode")
        found += got
        if progress is not None:
            progress(str(src), len(got))
    if not found:
        raise JetxError("no episode in " + ", ".join(str(s) for s in sources)
                        + ": the ego and reference never exist together for 1 s or more")
    unknown = sorted({s.source for s in found if not s.thrust_known})
    if unknown:
        notes.append(f"{', '.join(THRUST_FEATURES)}: NaN (no Throttle property for the ego jet) in "
                     f"{', '.join(unknown)}; jetx fit and query leave them out")
    return ImportResult(found, notes)


def states_path(out: str | Path) -> Path:
    """Where the states sidecar of features table `out` goes: FLIGHTS.states.csv beside FLIGHTS.csv."""
    out = Path(out)
    return out.with_name(f"{out.stem}.states{out.suffix}")
