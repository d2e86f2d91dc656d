"""Poses and paths of the two jets from the 37-float states: rotations, interpolation, Euler angles.

Every 3D view (viser viewer, Rerun recording, Tacview file) poses the jets the same way, so the maths
lives here once:

* a jet's attitude is the rotation whose columns are its body axes (forward, left, up) in the local ENU
  frame, built from the state's forward and up unit vectors (re-orthonormalised, because predicted or
  rounded states are slightly off);
* between two 1 s decision steps, positions follow the cubic Hermite curve through both positions with
  both velocities as tangents (the states carry velocity, so the path bends the way the jet flew rather
  than cutting corners), and attitudes follow the quaternion slerp;
* Tacview wants aerospace Euler angles: heading clockwise from north, pitch nose up, roll right wing
  down, the same definitions as `jetx.trainer.flight.features`.
"""

from __future__ import annotations

import numpy as np

from jetx.trainer.flight.state import EJ_FWD, EJ_POS, EJ_UP, EJ_VEL, RJ_FWD, RJ_POS, RJ_UP, RJ_VEL

DT_S = 1.0  # one decision step; states are 1 s apart

# The state slices of each jet, keyed by the short names used in entity paths and GUI labels.
JETS: dict[str, tuple[slice, slice, slice, slice]] = {
    "ej": (EJ_POS, EJ_VEL, EJ_FWD, EJ_UP),
    "rj": (RJ_POS, RJ_VEL, RJ_FWD, RJ_UP),
}


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def body_matrix(fwd: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] with columns (forward, left, up) of the body in the world frame.

    The up axis is made orthogonal to forward (Gram-Schmidt) so the result is a proper rotation even for
    slightly non-orthonormal inputs. A body-frame point p (x nose, y left wing, z up) sits at R @ p.
    """
    f = _unit(np.asarray(fwd, dtype=np.float64))
    u = np.asarray(up, dtype=np.float64)
    u = _unit(u - np.sum(u * f, axis=-1, keepdims=True) * f)
    left = np.cross(u, f)
    return np.stack([f, left, u], axis=-1)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] -> unit quaternions [..., 4] as (w, x, y, z), w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Shepperd's method: pick the largest of the four squared components for numerical stability.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2.0
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    r20, r02 = R[..., 2, 0], R[..., 0, 2]
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    opts = [
        np.stack([0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s], -1),
        np.stack([(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s], -1),
        np.stack([(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s], -1),
        np.stack([(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s], -1),
    ]
    for i, opt in enumerate(opts):
        q = np.where((k == i)[..., None], opt, q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions [..., 4] (w, x, y, z) -> rotation matrices [..., 3, 3]."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (w, x, y, z), the short way round.

    Broadcasts over leading axes; `u` in [0, 1] (0 gives q0, 1 gives q1 up to sign).
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # q and -q are the same rotation: take the shorter arc
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6  # almost identical: normalised lerp is exact enough and avoids 0/0
    safe = np.where(near, 1.0, sin_t)
    w0 = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(near, u, np.sin(u * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def hermite(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, u: np.ndarray | float,
            dt: float = DT_S) -> np.ndarray:
    """Cubic Hermite position between p0 (velocity v0) and p1 (velocity v1) at fraction u of the step."""
    u = np.asarray(u, dtype=np.float64)[..., None]
    u2, u3 = u * u, u * u * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    return h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1


class JetTrack:
    """One jet's recorded poses over a trajectory, with smooth interpolation between the 1 s steps.

    Args:
        states: [T + 1, 37] states of the trajectory.
        jet: 'ej' or 'rj'.
    """

    def __init__(self, states: np.ndarray, jet: str) -> None:
        pos_s, vel_s, fwd_s, up_s = JETS[jet]
        states = np.asarray(states, dtype=np.float64)
        self.pos = states[:, pos_s]
        self.vel = states[:, vel_s]
        self.fwd = states[:, fwd_s]
        self.up = states[:, up_s]
        self.quat = matrix_to_quat(body_matrix(self.fwd, self.up))
        # Hermite tangents need finite velocities; fall back to the chord where a state lacks one.
        chord = np.diff(self.pos, axis=0) / DT_S
        vel = self.vel.copy()
        bad = ~np.all(np.isfinite(vel), axis=1)
        if np.any(bad) and len(chord):
            fill = np.vstack([chord, chord[-1:]])
            vel[bad] = fill[bad]
        self._tangent = vel

    @property
    def n_steps(self) -> int:
        """Number of transitions T (the track spans 0..T seconds)."""
        return int(self.pos.shape[0] - 1)

    def _split(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t, dtype=np.float64) / DT_S, 0.0, float(self.n_steps))
        k = np.minimum(np.floor(t).astype(np.int64), max(self.n_steps - 1, 0))
        return k, t - k

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Position(s) [..., 3] in metres at time(s) t seconds (clamped to the track)."""
        if self.n_steps == 0:
            return np.broadcast_to(self.pos[0], np.shape(t) + (3,)).copy()
        k, u = self._split(t)
        return hermite(self.pos[k], self._tangent[k], self.pos[k + 1], self._tangent[k + 1], u)

    def quaternion(self, t: np.ndarray | float) -> np.ndarray:
        """Attitude(s) [..., 4] as (w, x, y, z) at time(s) t seconds, slerped between steps."""
        if self.n_steps == 0:
            return np.broadcast_to(self.quat[0], np.shape(t) + (4,)).copy()
        k, u = self._split(t)
        return slerp(self.quat[k], self.quat[k + 1], u)

    def dense_path(self, per_step: int) -> tuple[np.ndarray, np.ndarray]:
        """Path points sampled `per_step` times per step: (points [T*per_step + 1, 3], step of each point).

        The step index of point i is the transition it starts (the last point belongs to step T - 1), so a
        segment (i, i + 1) can be coloured by the leaf of transition step[i].
        """
        n = max(self.n_steps, 0)
        t = np.linspace(0.0, n * DT_S, n * per_step + 1)
        step = np.minimum(np.floor(t / DT_S + 1e-9).astype(np.int64), max(n - 1, 0))
        return self.position(t), step


def euler_deg(fwd: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Aerospace Euler angles [..., 3] = (roll, pitch, yaw) in degrees from forward and up axes (ENU).

    yaw: heading clockwise from north (+y) in [0, 360); pitch: nose above the horizon, [-90, 90];
    roll: right wing down positive, (-180, 180]. Same definitions as `jetx.trainer.flight.features`.
    """
    R = body_matrix(fwd, up)
    f, left, u = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    right = -left
    yaw = np.degrees(np.arctan2(f[..., 0], f[..., 1])) % 360.0
    pitch = np.degrees(np.arctan2(f[..., 2], np.hypot(f[..., 0], f[..., 1])))
    roll = np.degrees(np.arctan2(-right[..., 2], u[..., 2]))
    return np.stack([roll, pitch, yaw], axis=-1)


def axes_from_euler_deg(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `euler_deg`: (forward, up) unit axes in ENU from roll, pitch, yaw in degrees."""
    r, p, y = np.radians(roll), np.radians(pitch), np.radians(yaw)
    # Heading/pitch give the nose; the wings-level right axis is horizontal, then roll turns it about the nose.
    f = np.stack([np.sin(y) * np.cos(p), np.cos(y) * np.cos(p), np.sin(p)], -1)
    right0 = np.stack([np.cos(y), -np.sin(y), np.zeros_like(y)], -1)
    up0 = np.cross(right0, f)
    up = np.cos(r)[..., None] * up0 + np.sin(r)[..., None] * right0
    return f, up
