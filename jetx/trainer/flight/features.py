"""The 30 handling features of a transition (state, next_state), for numpy arrays and torch tensors.

Definitions follow the paper's appendix table ("List of features used by oracles and reward learning
models"). Every feature except the ``delta_*`` and ``*_rate`` ones is read from ``next_state`` (s_{t+1});
``delta_X = X(next_state) - X(state)`` (signed), except ``delta_thrust``, which the paper's table defines as
the *absolute* change of thrust. One step is one second, so a change per step is a rate per second.

Units (the contract of docs/architecture.md): lengths in the oracle length unit ``LENGTH_UNIT_M`` metres
(`jetx.trainer.flight.oracles`; 15 m), speeds in those units per second, angles in radians, ``g_force`` in g,
thrust in kN. "d" below is the vector from EJ to RJ, f/u/r a jet's forward/up/right axes,
right = forward x up (forward north, up z  ->  right east).

    #   name               definition                                                       unit
    0   dist               |d|                                                              u
    1   closing_speed      dist(s') - dist(s): negative = closing                           u/s
    2   alt                EJ height above ground                                           u
    3   alt_error          EJ altitude - RJ altitude: negative = EJ lower                   u
    4   delta_alt_error    change of alt_error                                              u/s
    5   dist_hor           |d| in the horizontal plane                                      u
    6   delta_dist_hor     change of dist_hor: negative = closing                           u/s
    7   pitch_error        |pitch EJ - pitch RJ|, in [0, pi]                                rad
    8   delta_pitch_error  change of pitch_error                                            rad/s
    9   abs_roll           |roll EJ|, in [0, pi]                                            rad
    10  roll_error         |roll EJ - roll RJ| wrapped into [0, pi]                         rad
    11  delta_roll_error   change of roll_error                                             rad/s
    12  hdg_error          |heading EJ - heading RJ| wrapped into [0, pi]                   rad
    13  delta_hdg_error    change of hdg_error                                              rad/s
    14  fwd_error          angle between the forward axes of EJ and RJ                      rad
    15  delta_fwd_error    change of fwd_error                                              rad/s
    16  up_error           angle between the up axes                                        rad
    17  delta_up_error     change of up_error                                               rad/s
    18  right_error        angle between the right axes                                     rad
    19  delta_right_error  change of right_error                                            rad/s
    20  los_error          angle between EJ's forward axis and d (line of sight to RJ)      rad
    21  delta_los_error    change of los_error                                              rad/s
    22  abs_lr_offset      |d . RJ right axis|: left-right offset in RJ's frame             u
    23  speed              |EJ velocity| (no wind: airspeed = ground speed)                 u/s
    24  g_force            |EJ acc + (0, 0, 9.81)| / 9.81, includes gravity (level = 1)     g
    25  pitch_rate         |pitch EJ(s') - pitch EJ(s)|                                     rad/s
    26  roll_rate          |roll EJ(s') - roll EJ(s)| wrapped into [0, pi]                  rad/s
    27  yaw_rate           |heading EJ(s') - heading EJ(s)| wrapped into [0, pi]            rad/s
    28  thrust             EJ engine thrust                                                 kN
    29  delta_thrust       |thrust(s') - thrust(s)| (absolute, as the paper's table says)   kN/s

Attitude angles (the aerospace Euler angles, computed from the axes, not stored):

* pitch = atan2(f_z, |f_horizontal|), in [-pi/2, pi/2] (the forward axis' vertical component);
* roll = atan2(u . (f x z), u . ((f x z) x f)): the up axis' angle from the "wings level" up direction
  about the forward axis, positive right wing down, in (-pi, pi]; for orthonormal axes this is
  atan2(-r_z, u_z);
* heading = atan2(f_x, f_y): compass heading of the forward axis' horizontal projection, clockwise from
  north (+y), east = +pi/2.

Robustness (the planner feeds predicted, slightly non-orthonormal states; the simulator may hand over a
crashed jet): axes are normalised first; every angle between vectors is atan2(|a x b|, a . b), which
needs no clamping of a cosine and is exact near 0 and pi; norms carry a 1e-30 floor, so coincident jets
give dist 0, los_error pi/2 (no direction to RJ) and no NaN. With the nose vertical the heading of the
forward axis is undefined; within about 1e-6 rad of vertical the belly direction (-f_z times the up
axis' horizontal part) takes over, which is the heading the jet had on its way up or down (elsewhere its
share biases the heading by < 1e-10 rad). Roll is genuinely undefined there (gimbal lock) and comes out
as some finite angle.

Differences from the authors' code: heading and roll differences are wrapped into [0, pi] (theirs were
not, a known defect). ``delta_thrust`` follows the paper's table (absolute change), although the authors'
code notes describe every delta as signed; only the Land oracle reads it, as a penalty on throttle
changes either way.
"""

from __future__ import annotations

import math
import sys
from typing import Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.arrays import (
    Array,
    as_float,
    broadcast,
    components_first,
    is_torch,
    moveaxis,
    namespace,
    stack,
    stack_last,
)
from jetx.trainer.flight.state import (
    EJ_ACC,
    EJ_FWD,
    EJ_POS,
    EJ_THRUST,
    EJ_UP,
    EJ_VEL,
    RJ_FWD,
    RJ_POS,
    RJ_UP,
    STATE_DIM,
)
from jetx.trainer.flight.units import G, LENGTH_UNIT_M, THRUST_UNIT_N

FEATURE_NAMES: tuple[str, ...] = (
    "dist",
    "closing_speed",
    "alt",
    "alt_error",
    "delta_alt_error",
    "dist_hor",
    "delta_dist_hor",
    "pitch_error",
    "delta_pitch_error",
    "abs_roll",
    "roll_error",
    "delta_roll_error",
    "hdg_error",
    "delta_hdg_error",
    "fwd_error",
    "delta_fwd_error",
    "up_error",
    "delta_up_error",
    "right_error",
    "delta_right_error",
    "los_error",
    "delta_los_error",
    "abs_lr_offset",
    "speed",
    "g_force",
    "pitch_rate",
    "roll_rate",
    "yaw_rate",
    "thrust",
    "delta_thrust",
)
N_FEATURES = len(FEATURE_NAMES)
FEATURE_INDEX: dict[str, int] = {name: i for i, name in enumerate(FEATURE_NAMES)}

# Unit of each feature, for tables and plots ('u' = LENGTH_UNIT_M metres).
FEATURE_UNITS: dict[str, str] = {
    name: unit
    for name, unit in zip(
        FEATURE_NAMES,
        ["u", "u/s", "u", "u", "u/s", "u", "u/s", "rad", "rad/s", "rad", "rad", "rad/s", "rad", "rad/s",
         "rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "u", "u/s", "g", "rad/s",
         "rad/s", "rad/s", "kN", "kN/s"],
        strict=True,
    )
}


def feature_units(names: Sequence[str]) -> dict[str, str]:
    """Unit of each feature when `names` is jetx's own feature set (else {}: units unknown)."""
    return dict(FEATURE_UNITS) if list(names) == list(FEATURE_NAMES) else {}

_TWO_PI = 2.0 * math.pi
_TINY = 1e-30  # added under square roots: finite values and gradients at zero length (float32-safe)
_BELLY2 = 1e-12  # |f_horizontal|^2 below which the belly direction decides the heading (nose vertical)

# Quantities computed for both time steps whose change also is a feature, in this order.
_PAIRED = ("dist", "alt_error", "dist_hor", "pitch_error", "roll_error", "hdg_error", "fwd_error",
           "up_error", "right_error", "los_error")
# (index into a _PAIRED tuple, feature column) of each paired value and of its change, for `_features_one`.
_PAIRED_COLS = tuple((k, FEATURE_INDEX[name]) for k, name in enumerate(_PAIRED))
_DELTA_COLS = tuple(
    (k, FEATURE_INDEX["closing_speed" if name == "dist" else f"delta_{name}"]) for k, name in enumerate(_PAIRED)
)


def _norm0(v: Array) -> Array:
    """Euclidean norm over the *first* axis (components first), with a tiny floor: never 0, so
    neither a division by zero nor a NaN gradient at zero length."""
    return namespace(v).sqrt((v * v).sum(0) + _TINY)


def _cross0(a: Array, b: Array) -> Array:
    """Cross product of component-first vectors [3, ...]."""
    return stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], 0)


def _angle0(a: Array, b: Array) -> Array:
    """Angle in [0, pi] between component-first vectors [3, ...]; lengths need not be 1.

    atan2(|a x b|, a . b) needs no clamping of a cosine and keeps full precision near 0 and pi."""
    return namespace(a).arctan2(_norm0(_cross0(a, b)), (a * b).sum(0))


def _wrap_abs(x: Array) -> Array:
    """|x| wrapped onto a circle: the smallest absolute angle equivalent to x, in [0, pi]."""
    xp = namespace(x)
    r = xp.remainder(x, _TWO_PI)  # [0, 2 pi), sign-safe in both numpy and torch
    return xp.minimum(r, _TWO_PI - r)


def _attitude(f: Array, u: Array) -> tuple[Array, Array, Array]:
    """Pitch, roll and heading (rad) from component-first unit forward axes f and up axes u [3, ...]."""
    xp = namespace(f)
    fx, fy, fz = f[0], f[1], f[2]
    ux, uy, uz = u[0], u[1], u[2]
    hor2 = fx * fx + fy * fy
    pitch = xp.arctan2(fz, xp.sqrt(hor2 + _TINY))
    # u . (f x z) and u . ((f x z) x f) = u . (z - f f_z): both scale with cos(pitch), so atan2 needs no
    # normalisation, and only the part of u perpendicular to f counts (robust to non-orthogonal axes).
    roll = xp.arctan2(ux * fy - uy * fx, uz * hor2 - fz * (ux * fx + uy * fy))
    # Belly direction -f_z u_h: weight ~1 within ~1e-6 rad of vertical, < 1e-10 rad of bias elsewhere.
    belly = fz * (_BELLY2 / (hor2 + _BELLY2))
    heading = xp.arctan2(fx - belly * ux, fy - belly * uy)
    return pitch, roll, heading


_F64 = np.dtype(np.float64)


def _wrap_abs_one(x: float) -> float:
    """`_wrap_abs` of one float (Python's % on floats is numpy's remainder: sign of the divisor)."""
    r = x % _TWO_PI
    return min(r, _TWO_PI - r)


def _axes_one(s: list, i: int) -> tuple:
    """A jet's normalised forward and up axes and right axis f x u, from the state list `s`; `i` is the
    start of its forward axis (its up axis follows). The arithmetic of `features`, operation for operation."""
    fx, fy, fz, ux, uy, uz = s[i], s[i + 1], s[i + 2], s[i + 3], s[i + 4], s[i + 5]
    n = math.sqrt(fx * fx + fy * fy + fz * fz + _TINY)
    fx, fy, fz = fx / n, fy / n, fz / n
    n = math.sqrt(ux * ux + uy * uy + uz * uz + _TINY)
    ux, uy, uz = ux / n, uy / n, uz / n
    return (fx, fy, fz), (ux, uy, uz), (fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux)


def _attitude_args(f: tuple, u: tuple, ys: list, xs: list) -> None:
    """Append the (y, x) arguments of `_attitude`'s three arctan2 calls (pitch, roll, heading)."""
    fx, fy, fz = f
    ux, uy, uz = u
    hor2 = fx * fx + fy * fy
    belly = fz * (_BELLY2 / (hor2 + _BELLY2))
    ys += (fz, ux * fy - uy * fx, fx - belly * ux)
    xs += (math.sqrt(hor2 + _TINY), uz * hor2 - fz * (ux * fx + uy * fy), fy - belly * uy)


def _angle_args(a: tuple, b: tuple, ys: list, xs: list) -> None:
    """Append the (y, x) arguments of `_angle0`'s arctan2: |a x b| and a . b."""
    cx, cy, cz = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    ys.append(math.sqrt(cx * cx + cy * cy + cz * cz + _TINY))
    xs.append(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def _features_one(a: list, b: list) -> list:
    """`features` of one transition given as two lists of 37 floats.

    Every operation is the array code's, in the same order, on Python floats (IEEE doubles like numpy's),
    and the 20 arctangents go through numpy's own arctan2 in one call (its SIMD kernel is not libm's
    atan2 and differs from it in the last bit), so the result equals the array code's bit for bit;
    tests/trainer/flight/test_features.py checks it to rounding over many random and degenerate states. It exists
    because the ~100 numpy calls of the array code on 2-element arrays cost ~10x the arithmetic.
    """
    L = LENGTH_UNIT_M
    e, j = EJ_POS.start, RJ_POS.start
    ys: list = []
    xs: list = []
    per_state = []
    for s in (a, b):
        d = ((s[j] - s[e]) / L, (s[j + 1] - s[e + 1]) / L, (s[j + 2] - s[e + 2]) / L)
        f0, u0, r0 = _axes_one(s, EJ_FWD.start)
        f1, u1, r1 = _axes_one(s, RJ_FWD.start)
        _attitude_args(f0, u0, ys, xs)  # EJ pitch, roll, heading
        _attitude_args(f1, u1, ys, xs)  # RJ pitch, roll, heading
        _angle_args(f0, f1, ys, xs)  # fwd_error
        _angle_args(u0, u1, ys, xs)  # up_error
        _angle_args(r0, r1, ys, xs)  # right_error
        _angle_args(f0, d, ys, xs)  # los_error
        per_state.append((s, d, r1))
    at = np.arctan2(np.array(ys), np.array(xs)).tolist()
    paired = []
    for k, (s, d, _) in enumerate(per_state):
        p0, roll0, h0, p1, roll1, h1, fwd, up, right, los = at[10 * k:10 * k + 10]
        dx, dy, dz = d
        paired.append((
            math.sqrt(dx * dx + dy * dy + dz * dz + _TINY),
            (s[e + 2] - s[j + 2]) / L,
            math.sqrt(dx * dx + dy * dy + _TINY),
            abs(p0 - p1),
            _wrap_abs_one(roll0 - roll1),
            _wrap_abs_one(h0 - h1),
            fwd, up, right, los,
        ))
    pa, pb = paired
    pitch_a, roll_a, hdg_a = at[0:3]
    pitch_b, roll_b, hdg_b = at[10:13]
    _, d, (rx, ry, rz) = per_state[1]
    vx, vy, vz = b[EJ_VEL.start], b[EJ_VEL.start + 1], b[EJ_VEL.start + 2]
    ax, ay, az = b[EJ_ACC.start], b[EJ_ACC.start + 1], b[EJ_ACC.start + 2]
    t_a, t_b = a[EJ_THRUST] / THRUST_UNIT_N, b[EJ_THRUST] / THRUST_UNIT_N
    out = [0.0] * N_FEATURES
    for k, i in _PAIRED_COLS:
        out[i] = pb[k]
    for k, i in _DELTA_COLS:
        out[i] = pb[k] - pa[k]
    col = FEATURE_INDEX
    out[col["alt"]] = b[EJ_POS.start + 2] / L
    out[col["abs_roll"]] = abs(roll_b)
    out[col["abs_lr_offset"]] = abs(d[0] * rx + d[1] * ry + d[2] * rz) / math.sqrt(rx * rx + ry * ry + rz * rz + _TINY)
    out[col["speed"]] = math.sqrt(vx * vx + vy * vy + vz * vz + _TINY) / L
    out[col["g_force"]] = math.sqrt(ax * ax + ay * ay + (az + G) * (az + G) + _TINY) / G
    out[col["pitch_rate"]] = abs(pitch_b - pitch_a)
    out[col["roll_rate"]] = _wrap_abs_one(roll_b - roll_a)
    out[col["yaw_rate"]] = _wrap_abs_one(hdg_b - hdg_a)
    out[col["thrust"]] = t_b
    out[col["delta_thrust"]] = abs(t_b - t_a)
    return out


def features(state: Array, next_state: Array) -> Array:
    """The 30 features (FEATURE_NAMES order) of the transitions ``state -> next_state``.

    Args:
        state: [..., 37] states before the step (layout: jetx.trainer.flight.state, SI units).
        next_state: [..., 37] states after the step; broadcast against `state`.

    Returns:
        [..., 30] features in the units of the module table, the same kind as the input: numpy in,
        numpy out; a torch tensor in (either argument), a tensor out on its device and dtype,
        computed in torch throughout (differentiable, no numpy round trip).

    Raises:
        JetxError: if the last axis is not 37 long or the shapes do not broadcast.
    """
    like = next_state if is_torch(next_state) else state
    s0, s1 = as_float(state, like), as_float(next_state, like)
    if s0.shape[-1:] != (STATE_DIM,) or s1.shape[-1:] != (STATE_DIM,):
        raise JetxError(
            f"features need states of {STATE_DIM} values on the last axis, "
            f"got shapes {tuple(s0.shape)} and {tuple(s1.shape)}"
        )
    if type(s0) is np.ndarray and type(s1) is np.ndarray and s0.ndim == 1 and s1.ndim == 1 \
            and s0.dtype == _F64 and s1.dtype == _F64:
        # One float64 transition (the environments' per-step call): plain floats, no array overhead.
        return np.array(_features_one(s0.tolist(), s1.tolist()), dtype=np.float64)
    try:
        s0, s1 = broadcast(s0, s1)
    except (ValueError, RuntimeError) as exc:
        raise JetxError(f"state shapes {tuple(s0.shape)} and {tuple(s1.shape)} do not broadcast") from exc
    if is_torch(s0):
        return _features_torch(stack([s0, s1], 0))[0]
    return _features_array(s0, s1)


def _features_array(s0: Array, s1: Array) -> Array:
    """`features` of broadcast numpy states [..., 37] (any float dtype), all transitions at once."""
    xp = namespace(s0)
    # Component-first layout [37, 2 (time: state, next_state), ...]: every operation below serves both
    # time steps (and both jets where it can) at once, on contiguous blocks.
    C = components_first(stack([s0, s1], 0))
    d = (C[RJ_POS] - C[EJ_POS]) / LENGTH_UNIT_M  # EJ -> RJ, [3, 2t, ...]
    # Attitude axes [2 (fwd, up), 3 (x, y, z), 2 (jet: EJ, RJ), 2t, ...], normalised in one go.
    ax = stack([C[EJ_FWD.start:EJ_UP.stop], C[RJ_FWD.start:RJ_UP.stop]], 1)
    ax = ax.reshape((2, 3) + tuple(ax.shape[1:]))
    ax = ax / xp.sqrt((ax * ax).sum(1) + _TINY)[:, None]
    f, u = ax[0], ax[1]
    r = _cross0(f, u)  # right = forward x up
    pitch, roll, heading = _attitude(f, u)  # [2 jet, 2t, ...]

    # fwd, up, right and line-of-sight errors in one batched angle computation: [4, 2t, ...].
    angles = _angle0(stack([f[:, 0], u[:, 0], r[:, 0], f[:, 0]], 1), stack([f[:, 1], u[:, 1], r[:, 1], d], 1))
    # wrapped roll / heading errors (both times), then EJ's roll / heading change: [2, 2t, ...], [2, ...].
    wrapped = _wrap_abs(stack([roll[0] - roll[1], heading[0] - heading[1]], 0))
    ej_rates = _wrap_abs(stack([roll[0, 1] - roll[0, 0], heading[0, 1] - heading[0, 0]], 0))
    paired = stack(
        [
            _norm0(d),
            (C[EJ_POS.start + 2] - C[RJ_POS.start + 2]) / LENGTH_UNIT_M,
            xp.sqrt(d[0] * d[0] + d[1] * d[1] + _TINY),
            abs(pitch[0] - pitch[1]),
            wrapped[0],
            wrapped[1],
            angles[0],
            angles[1],
            angles[2],
            angles[3],
        ],
        0,
    )  # [10, 2t, ...] in _PAIRED order
    nxt = paired[:, 1]
    delta = nxt - paired[:, 0]

    c1 = C[:, 1]  # next_state, [37, ...]
    r_rj = r[:, 1, 1]
    lr_offset = abs((d[:, 1] * r_rj).sum(0)) / _norm0(r_rj)
    acc = c1[EJ_ACC]
    g_force = xp.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + (acc[2] + G) * (acc[2] + G) + _TINY) / G
    thrust = C[EJ_THRUST] / THRUST_UNIT_N  # [2t, ...]

    cols: dict[str, Array] = {}
    for i, name in enumerate(_PAIRED):
        cols[name] = nxt[i]
        cols["closing_speed" if name == "dist" else f"delta_{name}"] = delta[i]
    cols["alt"] = c1[EJ_POS.start + 2] / LENGTH_UNIT_M
    cols["abs_roll"] = abs(roll[0, 1])
    cols["abs_lr_offset"] = lr_offset
    cols["speed"] = _norm0(c1[EJ_VEL]) / LENGTH_UNIT_M
    cols["g_force"] = g_force
    cols["pitch_rate"] = abs(pitch[0, 1] - pitch[0, 0])
    cols["roll_rate"] = ej_rates[0]
    cols["yaw_rate"] = ej_rates[1]
    cols["thrust"] = thrust[1]
    cols["delta_thrust"] = abs(thrust[1] - thrust[0])
    return stack_last([cols[name] for name in FEATURE_NAMES])


def trajectory_features(states: Array, dim: int = -2) -> Array:
    """The features of every consecutive transition along axis ``dim`` of a sequence of states.

    Args:
        states: [..., T + 1, ..., 37] states (numpy or torch) with time along ``dim`` (not the last axis).
        dim: the time axis.

    Returns:
        [..., T, ..., 30]: along ``dim``, the features of ``states[t] -> states[t + 1]``; equal to
        ``features(states[:-1], states[1:])`` taken along ``dim`` (float rounding aside). The planner's
        path: in torch, every per-state quantity (attitude, angles, distances) is computed once per
        state instead of once as ``state`` and again as ``next_state``.

    Raises:
        JetxError: if the last axis is not 37 long, ``dim`` is the last axis or the sequence is shorter than 2.
    """
    x = as_float(states)
    if x.ndim < 2 or x.shape[-1] != STATE_DIM:
        raise JetxError(f"trajectory features need states [..., T + 1, ..., {STATE_DIM}], got shape {tuple(x.shape)}")
    axis = dim % x.ndim
    if axis == x.ndim - 1 or x.shape[axis] < 2:
        raise JetxError(f"trajectory features need a time axis of at least 2 states (not the last axis), "
                        f"got dim={dim} of shape {tuple(x.shape)}")
    if is_torch(x):
        return _features_torch(x.movedim(axis, 0)).movedim(0, axis)
    t = x.shape[axis]
    return features(np.take(x, range(t - 1), axis=axis), np.take(x, range(1, t), axis=axis))


# --- the torch path -------------------------------------------------------------------------------
# The same arithmetic as the array code of `features` (operation for operation where it matters for
# rounding), arranged for torch: per-state quantities once per state of a time axis, grouped so that
# one kernel serves many values, and views instead of per-component indexing (each torch op costs ~1 us
# of dispatch, more than its arithmetic on a planner batch). tests/trainer/flight/test_features.py checks it against
# the numpy code.

# State components the features read, gathered component-first in one copy (`_features_torch`):
# [0:12] attitude axes: EJ fwd, EJ up, RJ fwd, RJ up; [12:15] RJ position; [15:18] EJ position;
# [18] EJ thrust; [19:22] EJ velocity; [22:25] EJ acceleration.
_TORCH_COMPONENTS: tuple[int, ...] = (
    *range(EJ_FWD.start, EJ_UP.stop), *range(RJ_FWD.start, RJ_UP.stop), *range(RJ_POS.start, RJ_POS.stop),
    *range(EJ_POS.start, EJ_POS.stop), EJ_THRUST, *range(EJ_VEL.start, EJ_VEL.stop),
    *range(EJ_ACC.start, EJ_ACC.stop),
)
# Rows of the per-state block S in `_features_torch`.
_S_ROWS: tuple[str, ...] = (*_PAIRED, "pitch", "roll", "heading", "alt", "thrust", "abs_roll", "abs_lr_offset",
                            "speed", "g_force")
# Rows of the block that `_features_torch` gathers the output columns from: S of the next state, the
# signed changes of the paired values, |changes| of EJ's (pitch, roll, heading, alt, thrust), wrapped
# changes of its (roll, heading).
_OUT_ROWS: tuple[str, ...] = (
    *_S_ROWS,
    *("closing_speed" if name == "dist" else f"delta_{name}" for name in _PAIRED),
    "pitch_rate", "_abs_roll_change", "_abs_heading_change", "_abs_alt_change", "delta_thrust", "roll_rate",
    "yaw_rate",
)
_OUT_INDEX: tuple[int, ...] = tuple(_OUT_ROWS.index(name) for name in FEATURE_NAMES)
_torch_constants: dict[tuple, tuple] = {}


def _torch_consts(like: Array, ndim: int) -> tuple:
    """Index tensors and constants of `_features_torch` for `like`'s dtype and device (cached).

    The scalars are 0-dim tensors of the features' dtype: the same arithmetic as Python numbers (which
    torch converts to that dtype), without wrapping a number into a tensor at every operation.
    """
    key = (like.dtype, like.device, ndim)
    if key not in _torch_constants:
        torch = sys.modules["torch"]
        ones = (1,) * ndim

        def t(*v: float) -> Array:
            return torch.tensor(v[0] if len(v) == 1 else v, dtype=like.dtype, device=like.device)

        _torch_constants[key] = (
            torch.tensor(_TORCH_COMPONENTS, device=like.device),
            torch.tensor([1, 2, 0], device=like.device), torch.tensor([2, 0, 1], device=like.device),
            torch.tensor(_OUT_INDEX, device=like.device),
            t(_TINY), t(LENGTH_UNIT_M), t(_BELLY2), t(_TWO_PI),
            t(LENGTH_UNIT_M, THRUST_UNIT_N).view(2, *ones),  # units of (EJ height -> alt, thrust)
            # added to (velocity, acceleration): gravity on the vertical acceleration, for g_force
            t(0.0, 0.0, 0.0, 0.0, 0.0, G).view(2, 3, *ones),
            t(LENGTH_UNIT_M, G).view(2, *ones),  # units of their norms: speed, g_force
        )
    return _torch_constants[key]


def _wrap_abs_t(x: Array, two_pi: Array) -> Array:
    """`_wrap_abs` with 2 pi as a tensor."""
    r = x.remainder(two_pi)
    return (two_pi - r).minimum(r)


def _cross_t(a: Array, b: Array, dim: int, i120: Array, i201: Array) -> Array:
    """`_cross0` along axis ``dim``: the same products and differences, component by component (not
    torch.linalg.cross, whose fused multiply-adds leave a rounding residue, not 0, for parallel axes)."""
    a1, a2 = a.index_select(dim, i120), a.index_select(dim, i201)
    return a1 * b.index_select(dim, i201) - a2 * b.index_select(dim, i120)


def _features_torch(x: Array) -> Array:
    """`features` of the transitions x[t] -> x[t + 1] of torch states x [T + 1, ..., 37] -> [T, ..., 30]."""
    torch = sys.modules["torch"]
    consts = _torch_consts(x, x.ndim - 1)
    comp, i120, i201, out_index, tiny, L, belly2, two_pi, alt_thrust_unit, va_offset, va_unit = consts
    C = x.movedim(-1, 0).index_select(0, comp)  # [25, T + 1, ...], contiguous
    rest = C.shape[1:]
    # attitude axes [2 (jet: EJ, RJ), 2 (fwd, up), 3 (x, y, z), T + 1, ...], normalised
    ax = C[:12].view(2, 2, 3, *rest)
    ax = ax / ((ax * ax).sum(2, keepdim=True) + tiny).sqrt()
    f, u = ax.unbind(1)  # [2 jet, 3, T + 1, ...]
    r = _cross_t(f, u, 1, i120, i201)  # right = forward x up
    d = (C[12:15] - C[15:18]) / L  # EJ -> RJ [3, T + 1, ...]

    # pitch, roll, heading of both jets (`_attitude`, written out as there: a fused multiply-add or
    # -r_z for the roll's numerator would change the sign of a zero, and so the angle of a degenerate
    # axis pair, against the numpy code): one atan2 -> [3, 2 jet, T + 1, ...]
    fx, fy, fz = f.unbind(1)
    ux, uy, uz = u.unbind(1)
    hor2 = fx * fx + fy * fy
    belly = fz * (belly2 / (hor2 + belly2))
    att = torch.atan2(
        torch.stack([fz, ux * fy - uy * fx, fx - belly * ux]),
        torch.stack([(hor2 + tiny).sqrt(), uz * hor2 - fz * (ux * fx + uy * fy), fy - belly * uy]),
    )
    # fwd, up, right and line-of-sight errors (`_angle0`) of the pairs (EJ fwd, RJ fwd), (EJ up, RJ up),
    # (EJ right, RJ right), (EJ fwd, d): [4, T + 1, ...]
    ab = torch.cat([ax[0], r[:1], ax[0, :1], ax[1], r[1:], d[None]])  # [8 (a of the 4 pairs, then b), 3, ...]
    a, b = ab[:4], ab[4:]
    r_rj = r[1]
    va = C[19:25].view(2, 3, *rest) + va_offset  # velocity, acceleration + g
    # every remaining norm at once: |a x b| of the 4 pairs, |d|, |RJ right|, |velocity|, |acc + g|
    vec = torch.cat([_cross_t(a, b, 1, i120, i201), d[None], r_rj[None], va])  # [8, 3, ...]
    sq = vec * vec
    norm = (sq.sum(1) + tiny).sqrt()  # [8, T + 1, ...]
    angles = torch.atan2(norm[:4], (a * b).sum(1))
    dsq = sq[4]
    diff = att[:, 0] - att[:, 1]  # EJ - RJ: pitch, roll, heading
    S = torch.cat([
        torch.stack([
            norm[4],  # dist
            -d[2],  # alt_error: (EJ z - RJ z) / L
            (dsq[0] + dsq[1] + tiny).sqrt(),  # dist_hor
            diff[0].abs(),  # pitch_error
        ]),
        _wrap_abs_t(diff[1:], two_pi),  # roll_error, hdg_error
        angles,
        att[:, 0],  # EJ pitch, roll, heading
        C[17:19] / alt_thrust_unit,  # alt (EJ height), thrust
        torch.stack([
            att[1, 0].abs(),  # abs_roll
            (d * r_rj).sum(0).abs() / norm[5],  # abs_lr_offset
        ]),
        norm[6:] / va_unit,  # speed, g_force
    ])  # [19, T + 1, ...] in _S_ROWS order
    S1, S0 = S[:, 1:], S[:, :-1]
    D = S1 - S0
    out = torch.cat([S1, D[:10], D[10:15].abs(), _wrap_abs_t(D[11:13], two_pi)])  # _OUT_ROWS
    return out.movedim(0, -1).index_select(-1, out_index)


def attitude(state: Array) -> Array:
    """Euler angles of both jets, decoded from their axes exactly as the features do.

    Args:
        state: [..., 37] states (numpy or torch).

    Returns:
        [..., 2, 3]: jet (0: EJ, 1: RJ) x (pitch, roll, heading) in rad; pitch nose up positive in
        [-pi/2, pi/2], roll right wing down positive in [-pi, pi], heading clockwise from north (+y)
        in [-pi, pi], east = +pi/2. Viewers and exporters (Tacview, Rerun) use this for orientation.
    """
    x = as_float(state)
    if x.shape[-1:] != (STATE_DIM,):
        raise JetxError(f"attitude needs states of {STATE_DIM} values on the last axis, got {tuple(x.shape)}")
    xp = namespace(x)
    C = components_first(x)
    ax = stack([C[EJ_FWD.start:EJ_UP.stop], C[RJ_FWD.start:RJ_UP.stop]], 1)  # [6, 2 jet, ...]
    ax = ax.reshape((2, 3) + tuple(ax.shape[1:]))
    ax = ax / xp.sqrt((ax * ax).sum(1) + _TINY)[:, None]
    pitch, roll, heading = _attitude(ax[0], ax[1])  # [2 jet, ...]
    return moveaxis(stack([pitch, roll, heading], -1), 0, -2)


def feature_index(names: list[str] | tuple[str, ...]) -> list[int]:
    """Column indices of the named features; JetxError naming the first unknown one."""
    out = []
    for name in names:
        if name not in FEATURE_INDEX:
            raise JetxError(f"unknown feature {name!r}; features are: {', '.join(FEATURE_NAMES)}")
        out.append(FEATURE_INDEX[name])
    return out


__all__ = ["FEATURE_NAMES", "FEATURE_INDEX", "FEATURE_UNITS", "N_FEATURES", "attitude", "features", "feature_index",
           "trajectory_features"]
