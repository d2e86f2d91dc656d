"""The 37-float state vector shared by the simulator, the dynamics model and the features.

Frame: a local, right-handed, Earth-fixed frame with x east, y north, z up (ENU); the origin is set by
each task (for Land: the touchdown point on the runway centre line, runway along +y). SI units
throughout: m, m/s, m/s^2, rad/s, N.

    index  name              meaning
    0:3    ej_pos            ego jet (EJ) centre-of-gravity position, m; z is height above ground
    3:6    ej_vel            EJ velocity in the local frame, m/s
    6:9    ej_acc            EJ kinematic acceleration dv/dt in the local frame, m/s^2 (no gravity
                             removed: level flight reads 0; specific force = acc + (0, 0, 9.81))
    9:12   ej_angvel         EJ body angular rates (p roll, q pitch, r yaw), rad/s
    12:15  ej_fwd            EJ forward (nose) axis, unit vector in the local frame
    15:18  ej_up             EJ up axis (minus the body z axis), unit vector in the local frame
    18     ej_thrust         EJ engine thrust, N
    19:22  rj_pos            reference jet (RJ) position, m
    22:25  rj_vel            RJ velocity, m/s
    25:28  rj_acc            RJ acceleration, m/s^2
    28:31  rj_angvel         RJ body angular rates, rad/s
    31:34  rj_fwd            RJ forward axis, unit vector
    34:37  rj_up             RJ up axis, unit vector
"""

from __future__ import annotations

STATE_DIM = 37
ACTION_DIM = 4
ACTION_NAMES = ("pitch", "roll", "yaw", "thrust")

_PARTS = ("pos", "vel", "acc", "angvel", "fwd", "up")  # each jet's block: 6 vectors of 3, in this order
EJ_START, RJ_START = 0, 19


def _jet_slices(start: int) -> tuple[slice, ...]:
    """The slices of the 6 vectors of the jet whose block begins at `start` (`_PARTS` order)."""
    return tuple(slice(start + 3 * k, start + 3 * k + 3) for k in range(len(_PARTS)))


EJ_POS, EJ_VEL, EJ_ACC, EJ_ANGVEL, EJ_FWD, EJ_UP = _jet_slices(EJ_START)
EJ_THRUST = 18
RJ_POS, RJ_VEL, RJ_ACC, RJ_ANGVEL, RJ_FWD, RJ_UP = _jet_slices(RJ_START)


def _groups(jet: str, start: int) -> dict[str, list[int]]:
    pos, vel, acc, angvel, fwd, up = (list(range(s.start, s.stop)) for s in _jet_slices(start))
    return {f"{jet}_position": pos, f"{jet}_velocity": vel, f"{jet}_acceleration": acc,
            f"{jet}_angular_velocity": angvel, f"{jet}_attitude": fwd + up}


# Named groups, used for per-group error reports of the dynamics model.
STATE_GROUPS: dict[str, list[int]] = {**_groups("ej", EJ_START), "ej_thrust": [EJ_THRUST], **_groups("rj", RJ_START)}


def state_names() -> list[str]:
    """Column names of the 37 state values, e.g. for CSV output ('ej_pos_x', ..., 'rj_up_z')."""
    names: list[str] = []
    for prefix in ("ej", "rj"):
        for part in _PARTS:
            axes = ("p", "q", "r") if part == "angvel" else ("x", "y", "z")
            names += [f"{prefix}_{part}_{a}" for a in axes]
        if prefix == "ej":
            names.append("ej_thrust")
    return names


assert len(state_names()) == STATE_DIM
