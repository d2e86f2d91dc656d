"""Where the reference jet (RJ) is, every 1 / RJ_SUBSTEPS s: Land's parked touchdown pose, Follow's
straight-and-level RJ and Chase's erratic, kinematic RJ (one definition each, used by the tasks and, through
them, by everything that flies).

An RJ table is [n_steps * RJ_SUBSTEPS + 1, 18]: position, velocity, acceleration, body rates p, q, r,
forward and up axes (the RJ half of the state, jetx.trainer.flight.state), SI units in the task's ENU frame.

Changing any UPPER_CASE constant here (or in jetx.trainer.flight.tasks and .sim) changes the simulated
tasks, so the shipped dynamics ensembles become stale: their fingerprint hashes these constants
(`jetx.trainer.pets.fingerprint.sim_fingerprint`) and `load_dynamics` then asks for `jetx pretrain`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from jetx.errors import JetxError
from jetx.trainer.flight.sim import EJ_DIM, STEP_S, axes_from_euler
from jetx.trainer.flight.state import STATE_DIM
from jetx.trainer.flight.units import G

RJ_DIM = 18
assert EJ_DIM + RJ_DIM == STATE_DIM
RJ_SUBSTEPS = 10  # reference-jet integration steps per 1 s decision step (dt = 0.1 s)
_DEG = math.pi / 180.0

RJ_INPUT_TAU_S = 2.5
RJ_MAX_BANK = 75.0 * _DEG
RJ_BANK_GAIN = 3.0  # the filtered bank input (typically +-0.3) times this, clipped to +-1, scales the bank
RJ_BANK_TAU_S = 0.7
RJ_MAX_ROLL_RATE = 90.0 * _DEG
RJ_LOAD_SPAN_G = 1.5
RJ_LOAD_RANGE_G = (0.3, 6.0)
RJ_MAX_GAMMA = 30.0 * _DEG
RJ_SPEED_RANGE_MPS = (170.0, 280.0)
RJ_MAX_SPEED_RATE = 4.0  # m/s^2
RJ_FLOOR_TAU_S = 6.0



def _rj_row(pos, vel, acc, angvel, fwd, up) -> list[float]:  # noqa: ANN001 - 3-sequences
    """One RJ state row [18] from its six 3-vectors."""
    return [*pos, *vel, *acc, *angvel, *fwd, *up]


def static_reference(pos: tuple[float, float, float], heading: float, pitch: float, n_steps: int) -> np.ndarray:
    """A motionless RJ pose (Land's touchdown point), [n_steps * RJ_SUBSTEPS + 1, 18]."""
    fwd, up = axes_from_euler(0.0, pitch, heading)
    row = _rj_row(pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), fwd, up)
    return np.tile(np.array(row, dtype=np.float64), (n_steps * RJ_SUBSTEPS + 1, 1))


def straight_reference(pos0: np.ndarray, heading: float, speed: float, n_steps: int) -> np.ndarray:
    """RJ flying straight and level at constant velocity (Follow), [n_steps * RJ_SUBSTEPS + 1, 18]."""
    fwd, up = axes_from_euler(0.0, 0.0, heading)
    vel = speed * np.array(fwd)
    t = np.arange(n_steps * RJ_SUBSTEPS + 1) * (STEP_S / RJ_SUBSTEPS)
    out = np.zeros((t.size, RJ_DIM))
    out[:, 0:3] = np.asarray(pos0, dtype=np.float64) + t[:, None] * vel
    out[:, 3:6] = vel
    out[:, 12:15] = fwd
    out[:, 15:18] = up
    return out


def chase_reference(
    rng: np.random.Generator,
    pos0: tuple[float, float, float],
    heading: float,
    speed: float,
    n_steps: int,
    floor_m: float,
) -> np.ndarray:
    """Chase's erratic RJ: a kinematic point mass flown by random, smoothed commands (jetx.trainer.flight.tasks).

    Draws n_steps x 3 uniform numbers from `rng` (bank, load factor, speed-rate commands, one set per
    1 s step). Integrated at RJ_SUBSTEPS per second (semi-implicit Euler); the descent limit
    sink <= (height - floor) / RJ_FLOOR_TAU_S shrinks the height above the floor by at most a factor
    (1 - dt / tau) per sub-step, so RJ never goes below `floor_m` when it starts above it.

    Returns:
        [n_steps * RJ_SUBSTEPS + 1, 18] RJ states every 0.1 s: position, velocity, acceleration (exact
        for the sub-step's rates), body rates p, q, r (from the Euler-angle rates), forward and up axes.
    """
    if pos0[2] <= floor_m:
        raise JetxError(f"chase reference must start above its floor {floor_m:.0f} m, got {pos0[2]:.0f} m")
    u = rng.uniform(-1.0, 1.0, (n_steps, 3))
    r = chase_path(u, pos0, heading, speed, floor_m)
    V, psi, gam, phi, vdot, psidot, gamdot, phidot = (r[:, i] for i in range(3, 11))
    cg, sg, cp, sp, cf, sf = np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi), np.cos(phi), np.sin(phi)
    out = np.empty((r.shape[0], RJ_DIM))
    out[:, 0:3] = r[:, 0:3]
    out[:, 3:6] = V[:, None] * np.stack([cg * sp, cg * cp, sg], axis=1)
    # d/dt (V fwd(psi, gam)) = Vdot fwd + V (psidot dfwd/dpsi + gamdot dfwd/dgam)
    out[:, 6] = vdot * cg * sp + V * (psidot * cg * cp - gamdot * sg * sp)
    out[:, 7] = vdot * cg * cp + V * (-psidot * cg * sp - gamdot * sg * cp)
    out[:, 8] = vdot * sg + V * gamdot * cg
    # Body rates from the Euler-angle rates (theta = gamma: zero angle of attack and sideslip).
    out[:, 9] = phidot - psidot * sg
    out[:, 10] = gamdot * cf + psidot * cg * sf
    out[:, 11] = -gamdot * sf + psidot * cg * cf
    # Axes as in jetx.trainer.flight.sim.axes_from_euler(phi, gam, psi).
    out[:, 12:15] = np.stack([cg * sp, cg * cp, sg], axis=1)
    out[:, 15:18] = np.stack([sf * cp - cf * sg * sp, -(cf * sg * cp + sf * sp), cf * cg], axis=1)
    return out


# Per sub-step: filtered inputs -> bank (rate limited), load factor (level-turn value plus the input,
# clamped), flight-path and heading rates, speed (rate and range limited) and the descent limit
# sink <= (height - floor) / RJ_FLOOR_TAU_S; the start is steady level flight (all rates 0). Clamps are
# written as the comparisons min/max make, so the interpreted and the compiled kernel agree exactly.
@njit(cache=True)
def _chase_path_kernel(u, x, y, z, V, psi, floor_m, dt, k_in, substeps, bank_gain, max_bank, bank_tau,
                       max_roll_rate, load_span, nmin, nmax, speed_rate, vmin, vmax, floor_tau, max_gamma, g):  # noqa: ANN001, ANN202
    rec = np.empty((u.shape[0] * substeps + 1, 11))
    gam = phi = c0 = c1 = c2 = 0.0
    rec[0, 0], rec[0, 1], rec[0, 2], rec[0, 3], rec[0, 4], rec[0, 5], rec[0, 6] = x, y, z, V, psi, gam, phi
    rec[0, 7] = rec[0, 8] = rec[0, 9] = rec[0, 10] = 0.0
    two_pi = 2.0 * math.pi
    i = 1
    for k in range(u.shape[0]):
        u0, u1, u2 = u[k, 0], u[k, 1], u[k, 2]
        for _ in range(substeps):
            c0 += (u0 - c0) * k_in
            c1 += (u1 - c1) * k_in
            c2 += (u2 - c2) * k_in
            b = bank_gain * c0  # min(max(b, -1), 1): max keeps b unless -1 > b, min keeps it unless 1 < it
            if -1.0 > b:
                b = -1.0
            if 1.0 < b:
                b = 1.0
            phi_cmd = b * max_bank
            phidot = (phi_cmd - phi) / bank_tau
            if -max_roll_rate > phidot:
                phidot = -max_roll_rate
            if max_roll_rate < phidot:
                phidot = max_roll_rate
            cgam = math.cos(gam)
            n = cgam / math.cos(phi) + load_span * c1
            if nmin > n:
                n = nmin
            if nmax < n:
                n = nmax
            gamdot = g * (n * math.cos(phi) - cgam) / V
            psidot = g * n * math.sin(phi) / (V * cgam)
            V_new = V + speed_rate * c2 * dt
            if vmin > V_new:
                V_new = vmin
            if vmax < V_new:
                V_new = vmax
            gam_new = gam + gamdot * dt
            sink_frac = (z - floor_m) / (V_new * floor_tau)
            if not sink_frac > 0.0:  # max(0.0, s) is 0.0 unless s > 0.0
                sink_frac = 0.0
            if not sink_frac < 1.0:  # min(1.0, s) is 1.0 unless s < 1.0
                sink_frac = 1.0
            gam_floor = -math.asin(sink_frac)
            if gam_floor > gam_new:  # max(gam_new, gam_floor, -max_gamma), then min(., max_gamma)
                gam_new = gam_floor
            if -max_gamma > gam_new:
                gam_new = -max_gamma
            if max_gamma < gam_new:
                gam_new = max_gamma
            vdot = (V_new - V) / dt
            gamdot = (gam_new - gam) / dt
            V, gam = V_new, gam_new
            phi += phidot * dt
            psi = (psi + psidot * dt) % two_pi
            cgam = math.cos(gam)
            x += V * cgam * math.sin(psi) * dt
            y += V * cgam * math.cos(psi) * dt
            z += V * math.sin(gam) * dt
            rec[i, 0], rec[i, 1], rec[i, 2], rec[i, 3], rec[i, 4], rec[i, 5] = x, y, z, V, psi, gam
            rec[i, 6], rec[i, 7], rec[i, 8], rec[i, 9], rec[i, 10] = phi, vdot, psidot, gamdot, phidot
            i += 1
    return rec


def chase_path(u: np.ndarray, pos0, heading: float, speed: float, floor_m: float) -> np.ndarray:  # noqa: ANN001
    """The integration loop of `chase_reference`: [n * RJ_SUBSTEPS + 1, 11] rows of x, y, z, V, psi,
    gamma, phi and the sub-step's effective rates Vdot, psidot, gammadot, phidot, for inputs u [n, 3].

    Compiled with numba (~30x faster than the interpreter: the loop is most of a Chase reset), without
    fast-math, so the compiled code and `_chase_path_kernel.py_func` (the same source interpreted) agree
    bit for bit (tests/trainer/flight/test_tasks.py).
    """
    dt = STEP_S / RJ_SUBSTEPS
    return _chase_path_kernel(
        np.ascontiguousarray(u, dtype=np.float64), float(pos0[0]), float(pos0[1]), float(pos0[2]), float(speed),
        float(heading), float(floor_m), dt, dt / RJ_INPUT_TAU_S, RJ_SUBSTEPS, RJ_BANK_GAIN, RJ_MAX_BANK,
        RJ_BANK_TAU_S, RJ_MAX_ROLL_RATE, RJ_LOAD_SPAN_G, RJ_LOAD_RANGE_G[0], RJ_LOAD_RANGE_G[1],
        RJ_MAX_SPEED_RATE, RJ_SPEED_RANGE_MPS[0], RJ_SPEED_RANGE_MPS[1], RJ_FLOOR_TAU_S, RJ_MAX_GAMMA, G,
    )
