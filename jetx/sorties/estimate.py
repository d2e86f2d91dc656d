"""Recorded samples -> jetx's 1 s decision steps: positions, velocities, accelerations, attitude, body rates.

Recordings sample a jet at irregular times (exporters write a frame when the simulator has one, 5-60 Hz,
with jitter, dropped frames and repeated times) and give position and attitude only. The state jetx's
features read also needs velocity and acceleration (``speed``, ``g_force``, ``closing_speed`` ...) and the
simulator's body rates. They are estimated at each step time tau by a stated method:

* **Position, velocity, acceleration: local cubic regression.** The samples within +-`window_s` (default
  0.5 s) of tau are fitted with a cubic polynomial in (t - tau) by least squares, tricube-weighted
  (w = (1 - |d / W|^3)^3, W = 1.05 x the farthest sample used, so every sample counts a little); the
  value, first and second derivatives at tau are the position, velocity and acceleration. Where fewer
  than `MIN_SAMPLES` (5) samples fall in the window (sparse recordings, the ends of a span) the nearest 5
  samples are used instead, and the degree drops to (distinct times - 1) when fewer than 4 distinct
  times exist. On exact data this reproduces a smooth path to the rounding of the recording; on noisy
  data it is a low-pass filter of about the window's width: the acceleration (so ``g_force``) is the
  most sensitive, position noise of sigma metres giving an acceleration noise of the order of
  sigma / window_s^2; a wider window (``--window``) smooths more and resolves abrupt manoeuvres less
  sharply (on exact 10 Hz data, 0.5 s follows JSBSim's step-to-step acceleration changes well; 1 s
  already blurs them).
* **Attitude**: the forward and up axes interpolated between the two samples around tau by a cubic
  (Catmull-Rom) curve through them and their neighbours, then re-orthonormalised (exact at sample
  times). Recorded Euler angles are rounded (0.1 deg by DCS), and near a vertical nose the roll they
  give is ill-conditioned, so ``abs_roll`` and ``roll_error`` there are the least exact features.
  A recording without attitude (3- or 5-field ``T``) gets the axes of coordinated flight at zero angle
  of attack: forward along the velocity, up along the part of the specific force (acceleration + g)
  perpendicular to it.
* **Body rates** (p, q, r, rad/s; no feature reads them, the state has them): the relative rotation of the
  attitude between tau - 0.2 s and tau + 0.2 s (clamped to the span), as a rotation vector in body axes
  divided by the time between.
"""

from __future__ import annotations

import numpy as np

from jetx.trainer.flight.units import G

WINDOW_S = 0.5
MIN_SAMPLES = 5
RATE_HALF_S = 0.2
_DEGREE = 3


def kinematics(times: np.ndarray, pos: np.ndarray, at: np.ndarray, window_s: float = WINDOW_S
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration [m, 3] at times `at` [m] from samples (times [n], pos [n, 3])
    by tricube-weighted local cubic regression (module docstring)."""
    n = len(times)
    p = np.empty((len(at), 3))
    v = np.empty((len(at), 3))
    a = np.empty((len(at), 3))
    lo_all = np.searchsorted(times, at - window_s, side="left")
    hi_all = np.searchsorted(times, at + window_s, side="right")
    for k, tau in enumerate(at):
        lo, hi = int(lo_all[k]), int(hi_all[k])
        if hi - lo < MIN_SAMPLES:
            m = min(MIN_SAMPLES, n)
            c = int(np.clip(np.searchsorted(times, tau), 0, n))
            lo, hi = max(0, c - m), min(n, max(0, c - m) + 2 * m)
            idx = lo + np.argsort(np.abs(times[lo:hi] - tau), kind="stable")[:m]
            idx.sort()
        else:
            idx = np.arange(lo, hi)
        d = times[idx] - tau
        distinct = len(np.unique(d))
        deg = min(_DEGREE, distinct - 1)
        if deg <= 0:
            p[k], v[k], a[k] = pos[idx].mean(axis=0), 0.0, 0.0
            continue
        span = 1.05 * max(float(np.abs(d).max()), 1e-9)
        w = np.sqrt((1.0 - np.abs(d / span) ** 3) ** 3)
        V = np.vander(d / span, deg + 1, increasing=True)
        coef = np.linalg.lstsq(V * w[:, None], pos[idx] * w[:, None], rcond=None)[0]
        p[k] = coef[0]
        v[k] = coef[1] / span
        a[k] = 2.0 * coef[2] / span**2 if deg >= 2 else 0.0
    return p, v, a


def _orthonormal(f: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    u = u - (u * f).sum(-1, keepdims=True) * f
    return f, u / np.linalg.norm(u, axis=-1, keepdims=True)


def _catmull_rom(x: np.ndarray, times: np.ndarray, i: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cubic (Catmull-Rom, non-uniform tangents) interpolation of x [n, 3] between samples i and i + 1."""
    n = len(times)
    im, ip = np.clip(i - 1, 0, n - 1), np.clip(i + 2, 0, n - 1)
    j = i + 1

    def slope(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        dt = times[b] - times[a]
        return (x[b] - x[a]) / np.where(dt > 0, dt, np.inf)[:, None]

    h = (times[j] - times[i])[:, None]
    m0, m1 = slope(im, j) * h, slope(i, ip) * h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * x[i] + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * x[j]
            + (s3 - s2) * m1)


def interpolate_axes(times: np.ndarray, fwd: np.ndarray, up: np.ndarray, at: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Forward and up axes at times `at`, cubic between the samples around each (Catmull-Rom through
    the neighbours), re-orthonormalised; clamped to the first / last sample outside their time range."""
    n = len(times)
    if n == 1:
        return _orthonormal(np.repeat(fwd, len(at), 0), np.repeat(up, len(at), 0))
    j = np.clip(np.searchsorted(times, at, side="right"), 1, n - 1)
    i = j - 1
    dt = times[j] - times[i]
    s = np.clip(np.where(dt > 0, (at - times[i]) / np.where(dt > 0, dt, 1.0), 0.0), 0.0, 1.0)[:, None]
    return _orthonormal(_catmull_rom(fwd, times, i, s), _catmull_rom(up, times, i, s))


def axes_from_motion(vel: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinated-flight axes at zero angle of attack: forward along the velocity, up along the specific
    force's part perpendicular to it (wings level up when that part vanishes)."""
    f = vel / np.maximum(np.linalg.norm(vel, axis=-1, keepdims=True), 1e-9)
    sf = acc + np.array([0.0, 0.0, G])
    perp = sf - (sf * f).sum(-1, keepdims=True) * f
    level = np.array([0.0, 0.0, 1.0]) - f[..., 2:3] * f
    weak = np.linalg.norm(perp, axis=-1, keepdims=True) < 1e-6
    return _orthonormal(f, np.where(weak, level, perp))


def body_rates(t0: np.ndarray, f0: np.ndarray, u0: np.ndarray, t1: np.ndarray, f1: np.ndarray, u1: np.ndarray
               ) -> np.ndarray:
    """Body rates (p, q, r) rad/s [m, 3] turning the attitude (f0, u0) at t0 into (f1, u1) at t1 (body axes:
    x forward, y right, z down)."""
    from scipy.spatial.transform import Rotation

    def matrix(f: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.stack([f, np.cross(f, u), -u], axis=-1)  # columns: body x, y, z in the local frame

    R0, R1 = matrix(f0, u0), matrix(f1, u1)
    rel = np.einsum("kji,kjl->kil", R0, R1)  # R0^T R1: the rotation in body axes
    dt = np.maximum(t1 - t0, 1e-9)[:, None]
    return Rotation.from_matrix(rel).as_rotvec() / dt
