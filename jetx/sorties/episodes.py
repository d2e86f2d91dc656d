"""Recorded sorties -> jetx episodes: the ego and reference jets chosen, episodes split, states and features.

* **Selectors** (`--ego`, `--reference`) match an object's id, ``Name``, ``Pilot`` or ``CallSign``,
  case-insensitively (any value the property took). Several objects may match if they never exist at the
  same time (a pilot's successive sorties, a respawn under a new id); no match, or two matches alive at
  once, is an error listing the candidates. For Land the reference is a runway, ``runway:LAT,LON,ALT_M,HEADING_DEG``: the touchdown
  point on the centre line (degrees, metres above MSL) and the runway's true heading; it becomes Land's
  reference jet, parked there wings level with the nose `LAND_RJ_PITCH_DEG` up, as in the task.
* **Episodes**: one per contiguous span in which both jets exist (from the later first sample to the
  earlier last one; an object's removal ``-ID`` or a gap of more than `MAX_GAP_S` between its samples
  ends its span). Steps are every 1 s from the span's start; `max_steps` cuts a long span into
  consecutive episodes of that many steps. Land episodes end at the step that passes the touchdown
  point (the task's own success termination, `passed_touchdown`), and one begins at each run of steps
  short of it. Spans shorter than one step are skipped.
* **Frame** (jetx.sorties.geodesy): Land in the runway frame; Follow and Chase about the ego jet's
  position at the episode's start, at altitude 0 (MSL).
* **States and features**: the 37-float state of every step (jetx.sorties.estimate for the method) and the
  30 features of each transition, computed by `jetx.trainer.flight.features.trajectory_features`, the
  code every flown episode uses. Thrust (state 18, features ``thrust``, ``delta_thrust``) comes from the
  ego's ``Throttle`` through jetx.sorties.engine; without one it is NaN, and so are those two features.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from jetx.errors import JetxError
from jetx.limits import MAX_SORTIE_STEPS
from jetx.sorties.acmi import ObjectTrack, Recording, Samples, decode_spans, throttle_at
from jetx.sorties.engine import thrust_n
from jetx.sorties.estimate import (
    RATE_HALF_S,
    WINDOW_S,
    axes_from_motion,
    body_rates,
    interpolate_axes,
    kinematics,
)
from jetx.sorties.geodesy import LocalFrame
from jetx.trainer.flight.features import trajectory_features
from jetx.trainer.flight.reference_jet import static_reference
from jetx.trainer.flight.state import STATE_DIM
from jetx.trainer.flight.task_names import check_task
from jetx.trainer.flight.tasks import LAND_RJ_PITCH_DEG, passed_touchdown

MAX_GAP_S = 10.0
_EPS = 1e-9


@dataclass(frozen=True)
class Runway:
    """Land's touchdown point (deg, deg, m above MSL) and the runway's true heading (deg)."""

    lat: float
    lon: float
    alt: float
    heading_deg: float

    def frame(self) -> LocalFrame:
        return LocalFrame(self.lat, self.lon, self.alt, self.heading_deg)


Reference = Union[str, Runway]


def parse_reference(text: str, task: str) -> Reference:
    """A `--reference` value: an object selector, or for Land ``runway:LAT,LON,ALT_M,HEADING_DEG``."""
    text = str(text).strip()
    if not text.lower().startswith("runway:"):
        if task == "land":
            raise JetxError("Land measures against a runway: --reference runway:LAT,LON,ALT_M,HEADING_DEG")
        return text
    if task != "land":
        raise JetxError(f"--reference runway:... is for the Land task; {task} needs the reference jet's selector")
    parts = text[len("runway:"):].split(",")
    try:
        lat, lon, alt, hdg = (float(p) for p in parts)
    except ValueError:
        raise JetxError(f"--reference {text!r}: expected runway:LAT,LON,ALT_M,HEADING_DEG (four numbers)") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt, hdg)) or abs(lat) > 90 or abs(lon) > 180:
        raise JetxError(f"--reference {text!r}: latitude must be in -90..90, longitude in -180..180, all finite")
    return Runway(lat, lon, alt, hdg % 360.0)


def matches(obj: ObjectTrack, selector: str) -> bool:
    """Whether `selector` names the object: its id (as hex, leading zeros ignored), Name, Pilot or CallSign."""
    want = selector.strip().casefold()
    try:
        if int(want, 16) == int(obj.id, 16):
            return True
    except ValueError:
        pass
    return any(want == v.casefold() for vals in obj.names.values() for v in vals)


def select(objects: list[ObjectTrack], selector: str, role: str, source: str) -> list[ObjectTrack]:
    """The objects `selector` names, in order of appearance: several only if they never exist at the same
    time (one pilot's successive sorties, a respawn under a new id); JetxError listing the candidates if
    none match, or if two that match overlap in time."""
    found = sorted((o for o in objects if o.times and matches(o, selector)), key=lambda o: o.times[0])
    for a, b in zip(found, found[1:]):
        if b.times[0] <= a.times[-1]:
            raise JetxError(f"{source}: --{role} {selector!r} is ambiguous: it matches "
                            f"{', '.join(o.label() for o in found[:10])}")
    if found:
        return found
    candidates = [o.label() for o in objects if o.times and "Air" in o.props.get("Type", "Air")]
    shown = ", ".join(candidates[:20]) + (f" and {len(candidates) - 20} more" if len(candidates) > 20 else "")
    raise JetxError(f"{source}: no object matches --{role} {selector!r}; aircraft in the recording: "
                    f"{shown or '(none)'}")


@dataclass
class Sortie:
    """One imported episode.

    Attributes:
        source: the recording it came from.
        ego, reference: the objects' labels (the runway for Land).
        start_s: recording time of the first state, s after ReferenceTime.
        states: [T + 1, 37] states every 1 s (jetx.trainer.flight.state, in `frame`).
        features: [T, 30] features of the transitions.
        frame: the local frame the states are in.
        thrust_known: whether thrust came from a Throttle property (else NaN).
        end_reason: 'passed_touchdown' (Land), 'removed' (an object left), 'max_steps' or 'end'.
    """

    source: str
    ego: str
    reference: str
    start_s: float
    states: np.ndarray
    features: np.ndarray
    frame: LocalFrame
    thrust_known: bool
    end_reason: str

    @property
    def steps(self) -> int:
        return int(self.features.shape[0])


def _split_gaps(spans: list[Samples]) -> list[Samples]:
    out = []
    for s in spans:
        cuts = np.flatnonzero(np.diff(s.times) > MAX_GAP_S) + 1
        bounds = [0, *cuts.tolist(), len(s.times)]
        for k in range(len(bounds) - 1):
            a, b = bounds[k], bounds[k + 1]
            last = k == len(bounds) - 2
            out.append(Samples(s.times[a:b], s.lla[a:b], s.rpy[a:b], s.removed_at if last else None))
    return out


def _jet_states(obj: ObjectTrack, span: Samples, frame: LocalFrame, at: np.ndarray, window_s: float,
                with_thrust: bool) -> tuple[np.ndarray, bool]:
    """The jet's part of the state at times `at`: [m, 19] with thrust (ego) or [m, 18]; thrust known?"""
    pos = frame.positions(span.lla)
    p, v, a = kinematics(span.times, pos, at, window_s)
    lo, hi = span.times[0], span.times[-1]
    t0, t1 = np.clip(at - RATE_HALF_S, lo, hi), np.clip(at + RATE_HALF_S, lo, hi)
    has_attitude = not np.isnan(span.rpy).any()
    if has_attitude:
        fwd_s, up_s = frame.axes(span.lla, span.rpy)
        f, u = interpolate_axes(span.times, fwd_s, up_s, at)
        f0, u0 = interpolate_axes(span.times, fwd_s, up_s, t0)
        f1, u1 = interpolate_axes(span.times, fwd_s, up_s, t1)
    else:
        f, u = axes_from_motion(v, a)
        _, v0, a0 = kinematics(span.times, pos, t0, window_s)
        _, v1, a1 = kinematics(span.times, pos, t1, window_s)
        (f0, u0), (f1, u1) = axes_from_motion(v0, a0), axes_from_motion(v1, a1)
    rates = body_rates(t0, f0, u0, t1, f1, u1)
    parts = [p, v, a, rates, f, u]
    known = False
    if with_thrust:
        thr = throttle_at(obj, at)
        known = thr is not None and not np.isnan(thr).any()
        alt_msl = p[:, 2] + frame.alt
        thrust = thrust_n(thr, np.linalg.norm(v, axis=1), alt_msl) if known else np.full(len(at), np.nan)
        parts.append(thrust[:, None])
    return np.concatenate(parts, axis=1), known


def _windows(n_states: int, max_steps: Optional[int]) -> list[tuple[int, int]]:
    """[start, stop) state index ranges of consecutive episodes of at most max_steps steps."""
    if max_steps is None or n_states - 1 <= max_steps:
        return [(0, n_states)]
    out = []
    for a in range(0, n_states - 1, max_steps):
        out.append((a, min(a + max_steps + 1, n_states)))
    return out


def _land_runs(states: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of states short of the touchdown point, each with the state that passes it."""
    past = np.asarray(passed_touchdown(states, states), dtype=bool)
    out, k, n = [], 0, len(states)
    while k < n:
        if past[k]:
            k += 1
            continue
        j = k
        while j < n and not past[j]:
            j += 1
        out.append((k, min(j + 1, n)))
        k = j + 1
    return out


def _overlaps(ego: list[Samples], ref: Optional[list[Samples]]) -> list[tuple[Samples, Optional[Samples], float, float]]:
    """(ego span, reference span or None, start s, end s) of every time both exist."""
    out = []
    for e in ego:
        if ref is None:
            out.append((e, None, float(e.times[0]), float(e.times[-1])))
            continue
        for r in ref:
            a, b = max(e.times[0], r.times[0]), min(e.times[-1], r.times[-1])
            if b - a >= 1.0 - _EPS:
                out.append((e, r, float(a), float(b)))
    return out


def sorties(rec: Recording, task: str, ego: str, reference: Reference, window_s: float = WINDOW_S,
            max_steps: Optional[int] = None) -> list[Sortie]:
    """Every episode of `task` flown by `ego` against `reference` in the recording (module docstring).

    Raises:
        JetxError: unknown task, a selector matching none or several objects, a malformed sample
            (naming the file and line), or an episode longer than MAX_SORTIE_STEPS.
    """
    task = check_task(task)
    objects = list(rec.objects.values())
    egos = select(objects, ego, "ego", rec.source)
    refs = [None] if isinstance(reference, Runway) else select(objects, reference, "reference", rec.source)
    out: list[Sortie] = []
    for e in egos:
        for r in refs:
            if r is e:
                raise JetxError(f"{rec.source}: --ego and --reference both select {e.label()}")
            out += sorties_of(rec, task, e, r, reference, window_s, max_steps)
    return sorted(out, key=lambda s: s.start_s)


def sorties_of(rec: Recording, task: str, ego_obj: ObjectTrack, ref_obj: Optional[ObjectTrack],
               reference: Reference, window_s: float = WINDOW_S, max_steps: Optional[int] = None) -> list[Sortie]:
    """`sorties` with the objects already chosen (the live client's entry point)."""
    ego_spans = _split_gaps(decode_spans(rec, ego_obj))
    ref_spans = None if ref_obj is None else _split_gaps(decode_spans(rec, ref_obj))
    out: list[Sortie] = []
    for e, r, a, b in _overlaps(ego_spans, ref_spans):
        n_states = int(math.floor(b - a + _EPS)) + 1
        if n_states - 1 > MAX_SORTIE_STEPS:
            raise JetxError(f"{rec.source}: an episode of {n_states - 1} steps from t={a:g} s is over the limit of "
                            f"{MAX_SORTIE_STEPS}; cut it with --max-steps")
        at = a + np.arange(n_states, dtype=np.float64)
        if isinstance(reference, Runway):
            frame = reference.frame()
        else:
            lat0, lon0 = e.lla[int(np.searchsorted(e.times, a)), :2]
            frame = LocalFrame(float(lat0), float(lon0), 0.0)
        ej, known = _jet_states(ego_obj, e, frame, at, window_s, with_thrust=True)
        if r is None:
            rj = np.tile(static_reference((0.0, 0.0, 0.0), 0.0, math.radians(LAND_RJ_PITCH_DEG), 0)[0], (n_states, 1))
            ref_label = f"runway {reference.lat:g},{reference.lon:g} hdg {reference.heading_deg:g}"
        else:
            rj, _ = _jet_states(ref_obj, r, frame, at, window_s, with_thrust=False)
            ref_label = ref_obj.label()
        states = np.concatenate([ej, rj], axis=1)
        assert states.shape[1] == STATE_DIM
        removed = e.removed_at is not None or (r is not None and r.removed_at is not None)
        runs = _land_runs(states) if task == "land" else [(0, n_states)]
        for ra, rb in runs:
            for wa, wb in _windows(rb - ra, max_steps):
                s = states[ra + wa:ra + wb]
                if len(s) < 2:
                    continue
                passed = task == "land" and bool(passed_touchdown(s[-1], s[-1]))
                last = ra + wb == n_states
                reason = "passed_touchdown" if passed else ("removed" if removed and last else
                                                            "max_steps" if not last else "end")
                out.append(Sortie(rec.source, ego_obj.label(), ref_label, float(at[ra + wa]), s,
                                  np.asarray(trajectory_features(s), dtype=np.float64), frame, known, reason))
    return out
