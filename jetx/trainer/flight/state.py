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

EJ_POS = slice(0, 3)
EJ_VEL = slice(3, 6)
EJ_ACC = slice(6, 9)
EJ_ANGVEL = slice(9, 12)
EJ_FWD = slice(12, 15)
EJ_UP = slice(15, 18)
EJ_THRUST = 18
RJ_POS = slice(19, 22)
RJ_VEL = slice(22, 25)
RJ_ACC = slice(25, 28)
RJ_ANGVEL = slice(28, 31)
RJ_FWD = slice(31, 34)
RJ_UP = slice(34, 37)

# Named groups, used for per-group error reports of the dynamics model.
STATE_GROUPS: dict[str, list[int]] = {
    "ej_position": list(range(0, 3)),
    "ej_velocity": list(range(3, 6)),
    "ej_acceleration": list(range(6, 9)),
    "ej_angular_velocity": list(range(9, 12)),
    "ej_attitude": list(range(12, 18)),
    "ej_thrust": [18],
    "rj_position": list(range(19, 22)),
    "rj_velocity": list(range(22, 25)),
    "rj_acceleration": list(range(25, 28)),
    "rj_angular_velocity": list(range(28, 31)),
    "rj_attitude": list(range(31, 37)),
}


def state_names() -> list[str]:
    """Column names of the 37 state values, e.g. for CSV output ('ej_pos_x', ..., 'rj_up_z')."""
    names: list[str] = []
    for prefix in ("ej", "rj"):
        for part in ("pos", "vel", "acc", "angvel", "fwd", "up"):
            axes = ("p", "q", "r") if part == "angvel" else ("x", "y", "z")
            names += [f"{prefix}_{part}_{a}" for a in axes]
        if prefix == "ej":
            names.append("ej_thrust")
    return names


assert len(state_names()) == STATE_DIM
