"""Engine thrust of a recorded F-16 from its throttle position: JSBSim's F100-PW-229 tables, approximately.

A recording carries no thrust, only (sometimes) the throttle handle: Tacview's ``Throttle`` property,
0 = idle, 1 = military power, above 1 afterburner (up to 2), the scale of JSBSim's
``fcs/throttle-pos-norm`` for the F-16. The thrust jetx's simulator would give at that handle position is
read from the same engine file the simulator flies (``engine/F100-PW-229.xml`` of the installed JSBSim):

    idle = milthrust * IdleThrust(M, h),  mil = milthrust * MilThrust(M, h),  aug = maxthrust * AugThrust(M, h)
    thrust = idle + (mil - idle) * throttle               for throttle in [0, 1]
           = mil + (aug - mil) * (throttle - 1)           for throttle in (1, 2]

with Mach M from the speed and the ISA speed of sound at the altitude h, and h standing in for density
altitude (ISA day). This is approximate, and stated so wherever it is used: JSBSim's turbine model
spools N1/N2 with a lag of a second or more (so thrust trails a throttle change), its thrust is not
linear in the handle between the table points, and a different aircraft type's recording is given the
F-16's engine. Without a Throttle property the thrust features are NaN (unknown), never guessed.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from jetx.errors import JetxError

LBF_N = 4.4482216152605
FT_M = 0.3048
ENGINE_FILE = "engine/F100-PW-229.xml"


@functools.lru_cache(maxsize=1)
def _engine() -> tuple[float, float, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """(milthrust lbf, maxthrust lbf, {table name: (mach rows, altitude ft columns, values)})."""
    import jsbsim

    path = Path(jsbsim.get_default_root_dir()) / ENGINE_FILE
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise JetxError(f"{path}: cannot read the F-16 engine model ({exc})") from None
    tables = {}
    for fn in root.iter("function"):
        rows = [line.split() for line in fn.find("table/tableData").text.strip().splitlines()]
        alts = np.array([float(v) for v in rows[0]])
        data = np.array([[float(v) for v in r] for r in rows[1:]])
        tables[fn.get("name")] = (data[:, 0], alts, data[:, 1:])
    return float(root.findtext("milthrust")), float(root.findtext("maxthrust")), tables


def _lookup(table: tuple[np.ndarray, np.ndarray, np.ndarray], mach: np.ndarray, alt_ft: np.ndarray) -> np.ndarray:
    """Bilinear table lookup, clamped at the edges (JSBSim's behaviour)."""
    machs, alts, values = table
    m = np.clip(mach, machs[0], machs[-1])
    a = np.clip(alt_ft, alts[0], alts[-1])
    i = np.clip(np.searchsorted(machs, m, side="right") - 1, 0, len(machs) - 2)
    j = np.clip(np.searchsorted(alts, a, side="right") - 1, 0, len(alts) - 2)
    fm = (m - machs[i]) / (machs[i + 1] - machs[i])
    fa = (a - alts[j]) / (alts[j + 1] - alts[j])
    v00, v01 = values[i, j], values[i, j + 1]
    v10, v11 = values[i + 1, j], values[i + 1, j + 1]
    return (v00 * (1 - fm) + v10 * fm) * (1 - fa) + (v01 * (1 - fm) + v11 * fm) * fa


def speed_of_sound(alt_m: np.ndarray) -> np.ndarray:
    """ISA speed of sound, m/s (troposphere lapse to 11 km, constant above)."""
    temp = 288.15 - 0.0065 * np.clip(alt_m, -1000.0, 11000.0)
    return np.sqrt(1.4 * 287.053 * temp)


def thrust_n(throttle: np.ndarray, speed_mps: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """Approximate F100 thrust (N) at handle position `throttle` (0 idle .. 1 mil .. 2 full afterburner),
    true airspeed `speed_mps` and altitude `alt_m` above MSL (module docstring). NaN throttle -> NaN."""
    mil_lbf, max_lbf, tables = _engine()
    thr = np.clip(np.asarray(throttle, dtype=np.float64), 0.0, 2.0)
    mach = np.asarray(speed_mps, dtype=np.float64) / speed_of_sound(np.asarray(alt_m, dtype=np.float64))
    alt_ft = np.asarray(alt_m, dtype=np.float64) / FT_M
    idle = mil_lbf * _lookup(tables["IdleThrust"], mach, alt_ft)
    mil = mil_lbf * _lookup(tables["MilThrust"], mach, alt_ft)
    aug = max_lbf * _lookup(tables["AugThrust"], mach, alt_ft)
    lbf = np.where(thr <= 1.0, idle + (mil - idle) * thr, mil + (aug - mil) * (thr - 1.0))
    return lbf * LBF_N

