"""An ACMI exporter independent of jetx's own (jetx.viz.scene.acmi), written the way simulators' exporters are.

It plays the part of a DCS World / BMS exporter recording a flight that jetx flew: the jets' paths between
the flight's 1 s states are quintic Hermite curves (position, velocity and acceleration match the
recorded state at every whole second, so the path is as smooth as a flown one and its acceleration at a
step is the simulator's), attitudes follow a cubic rotation spline through the recorded ones, and frames come at irregular times (8-12 Hz with jitter,
a dropped frame now and then, frame times rounded to 0.01 s). Lines are written as exporters write them:
integer ReferenceLongitude / ReferenceLatitude, ``T=`` offsets with 7 decimals, altitude 2 decimals, angles
1 decimal, U/V native coordinates, delta-encoded (a field that did not change after rounding is left
empty), ``Throttle`` written when it changes, objects removed with ``-ID`` at the end, other traffic
(a tanker and a missile) in between, and the geodetic conversion done by pymap3d's ENU -> geodetic at a
reference point, not by jetx's flat-earth mapping.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from jetx.trainer.flight.trajectory import Trajectory

REF_LAT, REF_LON = 42.0, 41.0  # the Caucasus map's reference of DCS World


def _quintic(p0, v0, a0, p1, v1, a1, s):  # noqa: ANN001 - arrays; s in [0, 1] over a 1 s step
    h00 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
    h10 = s - 6 * s**3 + 8 * s**4 - 3 * s**5
    h20 = 0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5
    h01 = 10 * s**3 - 15 * s**4 + 6 * s**5
    h11 = -4 * s**3 + 7 * s**4 - 3 * s**5
    h21 = 0.5 * s**3 - s**4 + 0.5 * s**5
    return h00 * p0 + h10 * v0 + h20 * a0 + h01 * p1 + h11 * v1 + h21 * a1


def path(states: np.ndarray, jet: int, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions [n, 3] and (roll, pitch, yaw) degrees [n, 3] of jet 0 (EJ) or 1 (RJ) at `times` (s)."""
    from scipy.spatial.transform import Rotation, RotationSpline

    o = 0 if jet == 0 else 19
    P, V, A = states[:, o:o + 3], states[:, o + 3:o + 6], states[:, o + 6:o + 9]
    F, U = states[:, o + 12:o + 15], states[:, o + 15:o + 18]
    k = np.clip(np.floor(times).astype(int), 0, len(states) - 2)
    s = (times - k)[:, None]
    pos = _quintic(P[k], V[k], A[k], P[k + 1], V[k + 1], A[k + 1], s)
    R = Rotation.from_matrix(np.stack([np.cross(F, U), F, U], axis=-1))  # columns right, fwd, up: det +1
    att = RotationSpline(np.arange(len(states)), R)(np.clip(times, 0, len(states) - 1)).as_matrix()
    r, f, u = att[..., 0], att[..., 1], att[..., 2]
    yaw = np.degrees(np.arctan2(f[:, 0], f[:, 1])) % 360.0
    pitch = np.degrees(np.arctan2(f[:, 2], np.hypot(f[:, 0], f[:, 1])))
    roll = np.degrees(np.arctan2(-r[:, 2], u[:, 2]))
    return pos, np.column_stack([roll, pitch, yaw])


def frame_times(length: float, rng: np.random.Generator) -> np.ndarray:
    """Irregular frame times over [0, length]: 8-12 Hz, jittered, some dropped, rounded to 0.01 s."""
    t, out = 0.0, [0.0]
    while t < length:
        t += rng.uniform(1 / 12, 1 / 8) * (2 if rng.uniform() < 0.05 else 1)
        out.append(min(round(t, 2), length))
    return np.unique(np.array(out))


def _fmt(x: float, d: int) -> str:
    text = f"{x:.{d}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def export(flights: Sequence[Trajectory], rng: np.random.Generator, origin: tuple[float, float] = (42.3, 41.6),
           throttle: bool = True, gap_s: float = 30.0, noise_m: float = 0.0, same_pilots: bool = False) -> str:
    """ACMI text of flights one after another (each `gap_s` after the last ended), each jet a new object
    with Pilot 'Viper1-<k>' / 'Lead1-<k>' (CallSign 'Viper <k>' / 'Lead <k>'), or, with `same_pilots`,
    Pilot 'Viper1' / 'Lead1' in every flight (one pilot's successive sorties); `noise_m` adds Gaussian
    position noise of that many metres to every sample (a receiver's)."""
    import pymap3d

    lines = ["FileType=text/acmi/tacview", "FileVersion=2.2", "0,ReferenceTime=2024-05-01T09:00:00Z",
             f"0,ReferenceLongitude={REF_LON:g}", f"0,ReferenceLatitude={REF_LAT:g}",
             "0,DataSource=DCS 2.9.3,DataRecorder=Tacview 1.9.3", "0,Title=Sortie\\, with an escaped comma"]
    frames: dict[float, list[str]] = {}
    start = 0.0
    for k, tr in enumerate(flights):
        length = float(tr.length)
        times = frame_times(length, rng)
        ids = (f"{0x100 + 2 * k + 2:x}", f"{0x100 + 2 * k + 3:x}")
        for jet, oid in enumerate(ids):
            pos, rpy = path(tr.states, jet, times)
            if noise_m:
                pos = pos + rng.normal(0.0, noise_m, pos.shape)
            lat, lon, alt = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], origin[0], origin[1], 0.0)
            last: list[str] = []
            last_thr = None
            for i, t in enumerate(times):
                fields = [_fmt(lon[i] - REF_LON, 7), _fmt(lat[i] - REF_LAT, 7), _fmt(pos[i, 2], 2),
                          _fmt(rpy[i, 0], 1), _fmt(rpy[i, 1], 1), _fmt(rpy[i, 2], 1),
                          _fmt(pos[i, 0] + 1e5, 2), _fmt(pos[i, 1] - 2e5, 2), _fmt(rpy[i, 2], 1)]
                shown = [f if not last or f != last[j] else "" for j, f in enumerate(fields)]
                last = fields
                props = [f"{oid},T={'|'.join(shown)}"]
                if i == 0:
                    who = ("Viper", "Lead")[jet]
                    pilot = f"{who}1" if same_pilots else f"{who}1-{k}"
                    props += ["Type=Air+FixedWing", "Name=F-16C_50", f"Pilot={pilot}", f"CallSign={who} {k}",
                              "Group=Enfield", "Color=Blue", "Coalition=Enemies"]
                if jet == 0 and throttle:
                    step = min(int(math.floor(t)), tr.length - 1)
                    thr = _fmt(float(tr.actions[step, 3]) + 1.0, 2)
                    if thr != last_thr:
                        props.append(f"Throttle={thr}")
                        last_thr = thr
                frames.setdefault(round(start + float(t), 2), []).append(",".join(props))
            frames.setdefault(round(start + length + 0.5, 2), []).append(f"-{oid}")
        # other traffic that must be ignored: a tanker over the whole flight, a missile for a while
        for t in np.arange(0.0, length, 0.5):
            frames.setdefault(round(start + t, 2), []).append(
                f"2f01,T={_fmt(0.5 + t * 1e-5, 7)}|0.5|7000|0|0|90" + (",Type=Air+FixedWing,Name=KC-135" if t == 0 else ""))
        frames.setdefault(round(start + 3.0, 2), []).append("3f02,T=0.3|0.3|5000,Type=Weapon+Missile,Name=AIM-120C")
        frames.setdefault(round(start + 6.0, 2), []).append("-3f02")
        start += length + gap_s
    for t in sorted(frames):
        lines.append(f"#{_fmt(t, 2)}")
        lines += frames[t]
    return "\n".join(lines) + "\n"
