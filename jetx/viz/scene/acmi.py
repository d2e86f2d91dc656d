"""`jetx replay --out X.acmi`: Tacview ACMI 2.2 text flight recordings of trajectories, and a reader.

Coordinate conversion (local ENU metres -> geodetic), documented in docs/viewer.md:

* The state frame is flat: x east, y north, z height above ground, origin set by the task (for Land the
  touchdown point). It is placed at a reference point (`Reference`: latitude, longitude, ground altitude;
  default 54.0 N, 3.0 E, 0 m: open sea in the southern North Sea, so the flat frame's ground matches
  Tacview's sea-level terrain and a Land approach never meets real terrain).
* Local flat-earth mapping on the WGS84 ellipsoid at the reference latitude phi0:
  lat = lat0 + y / (M + h0), lon = lon0 + x / ((N + h0) cos phi0) (radians), alt = h0 + z, with M and N the
  meridian and prime-vertical radii of curvature. Over the few km of an episode this is exact to well under
  a metre, and it keeps z as height above the (flat) ground, which is what the tasks and oracles use.
* Tacview adds `ReferenceLongitude` / `ReferenceLatitude` (header) to the longitude and latitude written in
  each `T=`, so `T` holds offsets from the reference, in degrees with 7 decimals (about 1 cm).
* Attitude from the state's forward and up axes (`geometry.euler_deg`): Yaw = heading clockwise from true
  north, Pitch = nose above the horizon, Roll = positive right wing down (Tacview's convention: positive
  when rolling right), all degrees. The local ENU axes are used as the local north/east/up everywhere
  (meridian convergence over a few km is below 0.1 degree).
* The native flat coordinates are written too (`T=Lon|Lat|Alt|Roll|Pitch|Yaw|U|V|Heading` with U = x east,
  V = y north in metres, Heading = Yaw), which Tacview uses for flat-world replays.

Each trajectory gets two objects, EJ (blue) and RJ (red), with hexadecimal ids 0x100 * k + 1 and + 2 for the
k-th trajectory; all trajectories start at time 0 (`ReferenceTime`), so several replay side by side.
Samples are written at `rate_hz` (default 10 Hz), interpolated like the web viewer (Hermite positions,
slerped attitude); whole seconds are the recorded states exactly. EJ also carries custom properties
`Leaf`, `PredictedReward`, `OracleReward` per 1 s step (shown in Tacview's raw telemetry), and each change
of leaf is a `0,Event=Message|<id>|...` line with the active rule and the leaf's reward (a linear leaf's
formula with its clip ranges).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from jetx import __version__
from jetx.errors import JetxError
from jetx.viz.scene.geometry import euler_deg, quat_to_matrix
from jetx.viz.scene.run_view import RunView, TrajView
from jetx.viz.scene.step_text import TrajText

# WGS84
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
REFERENCE_TIME = "2024-01-01T12:00:00Z"  # arbitrary, fixed: a replay does not depend on when it was made
RATE_HZ = 10.0
LATLON_DECIMALS = 7


@dataclass(frozen=True)
class Reference:
    """Where the local frame's origin sits on the Earth: degrees, degrees, metres above sea level."""

    lat: float = 54.0
    lon: float = 3.0
    alt: float = 0.0

    def __post_init__(self) -> None:
        if not (-89.0 <= self.lat <= 89.0) or not (-180.0 <= self.lon <= 180.0):
            raise JetxError(f"reference point ({self.lat}, {self.lon}) is outside latitude -89..89, longitude -180..180")

    def radii(self) -> tuple[float, float]:
        """(meridian radius M, prime-vertical radius N) of curvature at the reference latitude, metres."""
        s = math.sin(math.radians(self.lat))
        w = math.sqrt(1.0 - _E2 * s * s)
        return _A * (1.0 - _E2) / w**3, _A / w


def enu_to_geodetic(xyz: np.ndarray, ref: Reference) -> np.ndarray:
    """Local ENU metres [..., 3] -> (lat deg, lon deg, alt m) [..., 3] by the flat-earth mapping above."""
    xyz = np.asarray(xyz, dtype=np.float64)
    M, N = ref.radii()
    lat = ref.lat + np.degrees(xyz[..., 1] / (M + ref.alt))
    lon = ref.lon + np.degrees(xyz[..., 0] / ((N + ref.alt) * math.cos(math.radians(ref.lat))))
    return np.stack([lat, lon, ref.alt + xyz[..., 2]], axis=-1)


def geodetic_to_enu(lla: np.ndarray, ref: Reference) -> np.ndarray:
    """Inverse of `enu_to_geodetic`."""
    lla = np.asarray(lla, dtype=np.float64)
    M, N = ref.radii()
    y = np.radians(lla[..., 0] - ref.lat) * (M + ref.alt)
    x = np.radians(lla[..., 1] - ref.lon) * (N + ref.alt) * math.cos(math.radians(ref.lat))
    return np.stack([x, y, lla[..., 2] - ref.alt], axis=-1)


def _num(x: float, decimals: int) -> str:
    text = f"{x:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _object_ids(k: int) -> tuple[str, str]:
    return f"{0x100 * (k + 1) + 1:x}", f"{0x100 * (k + 1) + 2:x}"


def acmi_text(run: RunView, trajs: Sequence[TrajView], ref: Reference = Reference(), rate_hz: float = RATE_HZ) -> str:
    """The ACMI 2.2 text of `trajs` (see the module docstring)."""
    if rate_hz <= 0:
        raise JetxError(f"sample rate must be positive, got {rate_hz}")
    lines = [
        "FileType=text/acmi/tacview",
        "FileVersion=2.2",
        f"0,ReferenceTime={REFERENCE_TIME}",
        f"0,ReferenceLongitude={_num(ref.lon, 7)}",
        f"0,ReferenceLatitude={_num(ref.lat, 7)}",
        f"0,DataSource=jetx {__version__}",
        f"0,Title=jetx {run.task} run {run.run_dir.name}: trajectories {', '.join(str(t.id) for t in trajs)}",
        "0,Comments=Local ENU frame (x east, y north, z up, m) placed at the reference point with a flat-earth "
        f"mapping; reference ground altitude {_num(ref.alt, 2)} m; leaves from {run.leaf_source}",
    ]
    # Collect all samples per time frame, so the file's '#t' frames are in order across trajectories.
    frames: dict[int, list[str]] = {}
    step = 1.0 / rate_hz
    for k, traj in enumerate(trajs):
        ids = _object_ids(k)
        text = TrajText(run, traj)
        n = int(math.floor(traj.length * rate_hz + 1e-9))
        # Every whole second (the recorded states) plus the interpolated samples in between.
        times = np.unique(np.round(np.r_[np.arange(n + 1) / rate_hz, np.arange(traj.length + 1)], 9))
        prev_leaf = None
        for jet, oid in zip(("ej", "rj"), ids):
            track = traj.ej if jet == "ej" else traj.rj
            pos = track.position(times)
            R = quat_to_matrix(track.quaternion(times))
            ang = euler_deg(R[..., :, 0], R[..., :, 2])
            lla = enu_to_geodetic(pos, ref)
            for i, t in enumerate(times):
                lat, lon, alt = lla[i]
                roll, pitch, yaw = ang[i]
                T = "|".join([
                    _num(lon - ref.lon, LATLON_DECIMALS), _num(lat - ref.lat, LATLON_DECIMALS), _num(alt, 2),
                    _num(roll, 2), _num(pitch, 2), _num(yaw, 2), _num(pos[i, 0], 2), _num(pos[i, 1], 2),
                    _num(yaw, 2),
                ])
                props = [f"{oid},T={T}"]
                if i == 0:
                    who = "EJ" if jet == "ej" else "RJ"
                    props += ["Name=F-16C", "Type=Air+FixedWing", f"Pilot={who} {traj.id}",
                              f"CallSign={who} {traj.id}", f"Color={'Blue' if jet == 'ej' else 'Red'}",
                              f"Coalition={'Allies' if jet == 'ej' else 'Enemies'}"]
                vel = np.linalg.norm(track.vel[min(int(math.floor(t + 1e-9)), traj.length)])
                props.append(f"TAS={_num(float(vel), 1)}")
                whole = abs(t - round(t)) < 1e-9 and round(t) < traj.length
                if jet == "ej" and whole and traj.length:
                    s = int(round(t))
                    info = text.at(s)
                    props += [f"Leaf={info.leaf}", f"PredictedReward={_num(info.predicted, 4)}"
                              if math.isfinite(info.predicted) else "PredictedReward=", f"OracleReward={_num(info.oracle, 4)}"]
                    if info.leaf != prev_leaf:
                        prev_leaf = info.leaf
                        rule = _escape(info.rule or "(no tree)")
                        reward = _escape(f"; reward {info.formula}") if info.formula else ""
                        frames.setdefault(int(round(t * 1000)), []).append(
                            f"0,Event=Message|{oid}|leaf {info.leaf}: {rule}{reward}")
                frames.setdefault(int(round(t * 1000)), []).append(",".join(props))
        # Remove the objects after their trajectory ends, so a shorter trajectory does not hang in the air.
        end_ms = int(round(traj.length * 1000)) + int(round(step * 1000))
        frames.setdefault(end_ms, []).extend([f"-{ids[0]}", f"-{ids[1]}"])
    for ms in sorted(frames):
        lines.append(f"#{_num(ms / 1000.0, 3)}")
        lines += frames[ms]
    return "\n".join(lines) + "\n"


def write_acmi(run: RunView, traj_ids: Sequence[int], out: str | Path, ref: Reference = Reference(),
               rate_hz: float = RATE_HZ) -> Path:
    """Write trajectories `traj_ids` of `run` as an ACMI text file; returns the path."""
    trajs = [run.traj(i) for i in traj_ids]
    if not trajs:
        raise JetxError("replay needs at least one --traj")
    path = Path(out)
    try:
        path.write_text(acmi_text(run, trajs, ref, rate_hz), encoding="utf-8")
    except OSError as exc:
        raise JetxError(f"{path}: cannot write ({exc.strerror})") from None
    return path


@dataclass
class AcmiObject:
    """One object read back from an ACMI file: properties and its samples."""

    id: str
    props: dict[str, str] = field(default_factory=dict)
    times: list[float] = field(default_factory=list)
    transforms: list[list[float]] = field(default_factory=list)  # absolute lon, lat, alt, roll, pitch, yaw, u, v, hdg
    extra: list[dict[str, str]] = field(default_factory=list)  # per-sample properties other than T


@dataclass
class Acmi:
    """An ACMI text file parsed: global properties, objects by id, events."""

    header: dict[str, str]
    globals: dict[str, str]
    objects: dict[str, AcmiObject]
    events: list[tuple[float, str]]


def read_acmi(path_or_text: str | Path) -> Acmi:
    """Parse the subset of ACMI 2.x text jetx writes (and common files): header, '#t' frames, object lines
    with properties (empty `T` components keep their last value), '-id' removals and global events.

    Longitudes and latitudes in the returned transforms are absolute (the reference added back).
    """
    text = Path(path_or_text).read_text(encoding="utf-8") if isinstance(path_or_text, Path) else str(path_or_text)
    lines = text.splitlines()
    header: dict[str, str] = {}
    glob: dict[str, str] = {}
    objects: dict[str, AcmiObject] = {}
    events: list[tuple[float, str]] = []
    t = 0.0
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("//"):
            continue
        if lineno <= 2 and "=" in line and not line[0].isdigit():
            key, _, val = line.partition("=")
            header[key] = val
            continue
        if line.startswith("#"):
            t = float(line[1:])
            continue
        if line.startswith("-"):
            continue
        oid, _, rest = line.partition(",")
        props = dict(p.partition("=")[::2] for p in _split_props(rest))
        if oid == "0":
            if "Event" in props:
                events.append((t, props["Event"]))
            glob.update({k: v for k, v in props.items() if k != "Event"})
            continue
        obj = objects.setdefault(oid, AcmiObject(oid))
        if "T" in props:
            parts = props.pop("T").split("|")
            last = obj.transforms[-1] if obj.transforms else [math.nan] * 9
            vals = [float(p) if p != "" else last[i] for i, p in enumerate(parts)]
            vals += last[len(vals):]
            obj.times.append(t)
            obj.transforms.append(vals)
            obj.extra.append({k: v for k, v in props.items()})
        obj.props.update(props)
    ref_lon = float(glob.get("ReferenceLongitude", 0.0))
    ref_lat = float(glob.get("ReferenceLatitude", 0.0))
    for obj in objects.values():
        for tr in obj.transforms:
            tr[0] += ref_lon
            tr[1] += ref_lat
    if header.get("FileType") != "text/acmi/tacview":
        raise JetxError("not an ACMI text file (first line must be FileType=text/acmi/tacview)")
    return Acmi(header, glob, objects, events)


def _escape(text: str) -> str:
    """ACMI property text: commas and backslashes escaped with a backslash, no line breaks."""
    return text.replace("\\", "\\\\").replace(",", "\\,").replace("\n", " ")


def _split_props(text: str) -> list[str]:
    """Split on commas not escaped with a backslash (ACMI's escaping rule)."""
    out, cur, esc = [], [], False
    for ch in text:
        if esc:
            cur.append(ch)
            esc = False
        elif ch == "\\":
            esc = True
        elif ch == ",":
            out.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur))
    return [p for p in out if p]
