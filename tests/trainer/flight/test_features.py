"""The 30 handling features on hand-built states, numpy/torch agreement, batching, wrapping, degenerate input.

States are written out explicitly in the ENU frame (x east, y north, z up). Positions are given in oracle
length units u and multiplied by L = LENGTH_UNIT_M, so the expected values below read in u.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from jetx.errors import JetxError
from jetx.trainer.flight import state as st
from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES, FEATURE_UNITS, attitude, features
from jetx.trainer.flight.oracles import LENGTH_UNIT_M as L

G = 9.81
S3 = math.sqrt(3.0)
NORTH, EAST, UP = (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)


def make_state(ej_pos=(0, 0, 0), ej_vel=(0, 0, 0), ej_acc=(0, 0, 0), ej_fwd=NORTH, ej_up=UP, thrust_kn=0.0,
               rj_pos=(0, 0, 0), rj_fwd=NORTH, rj_up=UP) -> np.ndarray:
    """A 37-float state; positions in u and velocities in u/s (scaled to m here), acc in m/s^2."""
    s = np.zeros(st.STATE_DIM)
    s[st.EJ_POS] = np.asarray(ej_pos, float) * L
    s[st.EJ_VEL] = np.asarray(ej_vel, float) * L
    s[st.EJ_ACC] = ej_acc
    s[st.EJ_FWD] = ej_fwd
    s[st.EJ_UP] = ej_up
    s[st.EJ_THRUST] = thrust_kn * 1000.0
    s[st.RJ_POS] = np.asarray(rj_pos, float) * L
    s[st.RJ_FWD] = rj_fwd
    s[st.RJ_UP] = rj_up
    return s


def feat(s0: np.ndarray, s1: np.ndarray) -> dict[str, float]:
    return dict(zip(FEATURE_NAMES, features(s0, s1).tolist()))


def heading_axes(psi: float, theta: float = 0.0, phi: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Forward and up axes for compass heading psi (clockwise from north), pitch theta (nose up) and
    roll phi (right wing down), built by rolling, pitching and yawing the north-level jet."""
    f = np.array([0.0, 1.0, 0.0])
    u = np.array([math.sin(phi), 0.0, math.cos(phi)])  # roll about the north axis: up tilts east

    def pitch(v):  # about the east axis, north towards up
        return np.array([v[0], v[1] * math.cos(theta) - v[2] * math.sin(theta),
                         v[1] * math.sin(theta) + v[2] * math.cos(theta)])

    def yaw(v):  # about the vertical, clockwise seen from above
        return np.array([v[0] * math.cos(psi) + v[1] * math.sin(psi),
                         -v[0] * math.sin(psi) + v[1] * math.cos(psi), v[2]])

    return yaw(pitch(f)), yaw(pitch(u))


# ------------------------------------------------------------------------------------------------
# The full scenario: every feature worked out by hand

# Before: EJ at altitude 100 heading north, wings level, 60 kN; RJ 24 u ahead and 7 u higher, level north.
S0 = make_state(ej_pos=(0, 0, 100), ej_fwd=NORTH, ej_up=UP, thrust_kn=60.0, rj_pos=(0, 24, 107))
# After: EJ at (0, 16, 112) flying (0, 12, 5) u/s, accelerating (3g, 0, 3g), 40 kN. Its attitude is
# heading east (pi/2), pitched up 30 deg, rolled right 60 deg:
#   forward = (cos30, 0, sin30) = (sqrt3/2, 0, 1/2)
#   up = cos60 (-1/2, 0, sqrt3/2) + sin60 (0, -1, 0) = (-1/4, -sqrt3/2, sqrt3/4)
#   right = forward x up = (sqrt3/4, -1/2, -3/4)
# RJ at (3, 20, 100), heading north level, rolled left 30 deg: up = (-1/2, 0, sqrt3/2),
#   right = (0, 1, 0) x up = (sqrt3/2, 0, 1/2).
S1 = make_state(
    ej_pos=(0, 16, 112), ej_vel=(0, 12, 5), ej_acc=(3 * G, 0, 3 * G),
    ej_fwd=(S3 / 2, 0, 0.5), ej_up=(-0.25, -S3 / 2, S3 / 4), thrust_kn=40.0,
    rj_pos=(3, 20, 100), rj_fwd=NORTH, rj_up=(-0.5, 0, S3 / 2),
)
# EJ -> RJ: before (0, 24, 7), |.| = 25, horizontal 24; after (3, 4, -12), |.| = 13, horizontal 5.
LOS1 = math.acos((3 * S3 / 2 - 6) / 13)  # forward (sqrt3/2, 0, 1/2) . (3, 4, -12) / 13
LOS0 = math.atan2(7, 24)  # forward north vs (0, 24, 7)
FULL_EXPECTED = {
    "dist": 13.0,
    "closing_speed": 13.0 - 25.0,
    "alt": 112.0,
    "alt_error": 112.0 - 100.0,
    "delta_alt_error": 12.0 - (-7.0),
    "dist_hor": 5.0,
    "delta_dist_hor": 5.0 - 24.0,
    "pitch_error": math.pi / 6,  # 30 deg vs 0
    "delta_pitch_error": math.pi / 6,
    "abs_roll": math.pi / 3,
    "roll_error": math.pi / 2,  # +60 vs -30
    "delta_roll_error": math.pi / 2,
    "hdg_error": math.pi / 2,  # east vs north
    "delta_hdg_error": math.pi / 2,
    "fwd_error": math.pi / 2,  # (sqrt3/2, 0, 1/2) . (0, 1, 0) = 0
    "delta_fwd_error": math.pi / 2,
    "up_error": math.pi / 3,  # up . up_RJ = 1/8 + 3/8 = 1/2
    "delta_up_error": math.pi / 3,
    "right_error": math.pi / 2,  # (sqrt3/4, -1/2, -3/4) . (sqrt3/2, 0, 1/2) = 3/8 - 3/8 = 0
    "delta_right_error": math.pi / 2,
    "los_error": LOS1,
    "delta_los_error": LOS1 - LOS0,
    "abs_lr_offset": 6 - 3 * S3 / 2,  # |(3, 4, -12) . (sqrt3/2, 0, 1/2)|
    "speed": 13.0,  # |(0, 12, 5)|
    "g_force": 5.0,  # |(3g, 0, 3g) + (0, 0, g)| / g = |(3, 0, 4)|
    "pitch_rate": math.pi / 6,
    "roll_rate": math.pi / 3,
    "yaw_rate": math.pi / 2,
    "thrust": 40.0,
    "delta_thrust": 20.0,  # |40 - 60|
}


def test_feature_names_are_the_thirty_of_the_paper_in_order():
    assert FEATURE_NAMES == (
        "dist", "closing_speed", "alt", "alt_error", "delta_alt_error", "dist_hor", "delta_dist_hor",
        "pitch_error", "delta_pitch_error", "abs_roll", "roll_error", "delta_roll_error", "hdg_error",
        "delta_hdg_error", "fwd_error", "delta_fwd_error", "up_error", "delta_up_error", "right_error",
        "delta_right_error", "los_error", "delta_los_error", "abs_lr_offset", "speed", "g_force",
        "pitch_rate", "roll_rate", "yaw_rate", "thrust", "delta_thrust",
    )
    assert set(FEATURE_UNITS) == set(FEATURE_NAMES)
    assert [FEATURE_INDEX[n] for n in FEATURE_NAMES] == list(range(30))


@pytest.mark.parametrize("name", FEATURE_NAMES)
def test_full_scenario_feature_by_hand(name):
    assert feat(S0, S1)[name] == pytest.approx(FULL_EXPECTED[name], abs=1e-9)


def test_full_scenario_reversed_step():
    """Stepping back from S1 to S0 swaps the signs of the deltas and reads the rest from S0."""
    f = feat(S1, S0)
    assert f["dist"] == pytest.approx(25.0)
    assert f["closing_speed"] == pytest.approx(12.0)
    assert f["alt_error"] == pytest.approx(-7.0)  # EJ lower: negative
    assert f["delta_alt_error"] == pytest.approx(-19.0)
    assert f["delta_dist_hor"] == pytest.approx(19.0)
    assert f["los_error"] == pytest.approx(LOS0)
    assert f["abs_lr_offset"] == pytest.approx(0.0, abs=1e-12)  # d = (0, 24, 7), RJ right = east
    assert f["speed"] == pytest.approx(0.0, abs=1e-9)
    assert f["g_force"] == pytest.approx(1.0)  # acc 0: level flight reads 1 g
    assert f["delta_thrust"] == pytest.approx(20.0)  # absolute change, both directions
    assert f["yaw_rate"] == pytest.approx(math.pi / 2)
    assert f["delta_up_error"] == pytest.approx(-math.pi / 3)


# ------------------------------------------------------------------------------------------------
# Targeted cases


def test_attitude_sign_conventions():
    """Signs the features cannot see (they use |.| and differences) but viewers and exporters need."""
    right30 = (0.5, 0, S3 / 2)  # heading north, up tilted east: right wing down
    s = make_state(ej_fwd=NORTH, ej_up=right30, rj_fwd=(S3 / 2, 0, 0.5), rj_up=(-0.5, 0, S3 / 2))
    (ej_pitch, ej_roll, ej_hdg), (rj_pitch, rj_roll, rj_hdg) = attitude(s)
    assert (ej_pitch, ej_roll, ej_hdg) == pytest.approx((0.0, math.pi / 6, 0.0), abs=1e-12)
    assert (rj_pitch, rj_roll, rj_hdg) == pytest.approx((math.pi / 6, 0.0, math.pi / 2), abs=1e-12)
    west = make_state(ej_fwd=(-1, 0, 0), ej_up=(0, 0, -1))  # heading west, inverted
    assert attitude(west)[0, 2] == pytest.approx(-math.pi / 2)
    assert abs(attitude(west)[0, 1]) == pytest.approx(math.pi)
    batch = attitude(torch.from_numpy(np.stack([s, west])).float())
    assert batch.shape == (2, 2, 3)
    np.testing.assert_allclose(batch[0].numpy(), attitude(s), atol=1e-6)


def test_right_axis_handedness_and_lateral_offset():
    # RJ heading north, up z: right = north x up = east, so the offset is the east component, 10.
    s = make_state(ej_pos=(0, 0, 50), rj_pos=(10, 4, 50), rj_fwd=NORTH)
    assert feat(s, s)["abs_lr_offset"] == pytest.approx(10.0)
    # RJ heading east: right = south; the offset is the north-south component, 4.
    s = make_state(ej_pos=(0, 0, 50), rj_pos=(10, 4, 50), rj_fwd=EAST)
    assert feat(s, s)["abs_lr_offset"] == pytest.approx(4.0)
    # Right axis of EJ: rolling right 90 deg points EJ's right axis down; RJ level: right_error 90 deg.
    s = make_state(ej_fwd=NORTH, ej_up=EAST, rj_fwd=NORTH, rj_up=UP, rj_pos=(0, 10, 0))
    f = feat(s, s)
    assert f["right_error"] == pytest.approx(math.pi / 2)
    assert f["abs_roll"] == pytest.approx(math.pi / 2)


def test_roll_sign_right_wing_down_is_positive():
    right30 = (0.5, 0, S3 / 2)  # up tilted east while heading north: right wing down
    left30 = (-0.5, 0, S3 / 2)
    same = make_state(ej_up=right30, rj_up=right30, rj_pos=(0, 5, 0))
    opposite = make_state(ej_up=right30, rj_up=left30, rj_pos=(0, 5, 0))
    assert feat(same, same)["roll_error"] == pytest.approx(0.0, abs=1e-12)
    assert feat(opposite, opposite)["roll_error"] == pytest.approx(math.pi / 3)
    assert feat(opposite, opposite)["abs_roll"] == pytest.approx(math.pi / 6)
    # Rolling from left 30 to right 30: 60 deg of roll, the up axes 60 deg apart.
    s0, s1 = make_state(ej_up=left30), make_state(ej_up=right30)
    assert feat(s0, s1)["roll_rate"] == pytest.approx(math.pi / 3)


def test_pitch_from_vertical_component_of_forward_axis():
    up20 = (math.cos(math.radians(20)), 0, math.sin(math.radians(20)))  # heading east, nose up 20
    down10 = (0, math.cos(math.radians(10)), -math.sin(math.radians(10)))  # heading north, nose down 10
    s0 = make_state(ej_fwd=EAST, ej_up=UP, rj_fwd=down10, rj_up=(0, math.sin(math.radians(10)),
                                                                   math.cos(math.radians(10))))
    s1 = make_state(ej_fwd=up20, ej_up=(-math.sin(math.radians(20)), 0, math.cos(math.radians(20))),
                    rj_fwd=down10, rj_up=(0, math.sin(math.radians(10)), math.cos(math.radians(10))))
    f = feat(s0, s1)
    assert f["pitch_error"] == pytest.approx(math.radians(30))
    assert f["delta_pitch_error"] == pytest.approx(math.radians(20))  # 30 - 10
    assert f["pitch_rate"] == pytest.approx(math.radians(20))
    assert f["hdg_error"] == pytest.approx(math.pi / 2)
    assert f["yaw_rate"] == pytest.approx(0.0, abs=1e-12)
    assert f["abs_roll"] == pytest.approx(0.0, abs=1e-12)


def test_heading_wraps_across_south():
    # EJ turns from heading 170 deg to -170 deg (190): 20 deg of yaw, not 340.
    # RJ holds -175 deg: the heading error goes from 15 deg (not 345) to 5 deg.
    def fwd(deg):
        return heading_axes(math.radians(deg))[0]

    s0 = make_state(ej_fwd=fwd(170), rj_fwd=fwd(-175), rj_pos=(0, -10, 0))
    s1 = make_state(ej_fwd=fwd(-170), rj_fwd=fwd(-175), rj_pos=(0, -10, 0))
    f = feat(s0, s1)
    assert f["yaw_rate"] == pytest.approx(math.radians(20))
    assert f["hdg_error"] == pytest.approx(math.radians(5))
    assert f["delta_hdg_error"] == pytest.approx(math.radians(5) - math.radians(15))
    assert f["fwd_error"] == pytest.approx(math.radians(5))


def test_roll_wraps_when_inverted():
    # Inverted, rolling through 180: from +175 to -175 deg is 10 deg of roll; RJ at +170.
    def up(deg):
        return (math.sin(math.radians(deg)), 0, math.cos(math.radians(deg)))

    s0 = make_state(ej_up=up(175), rj_up=up(170), rj_pos=(0, 8, 0))
    s1 = make_state(ej_up=up(-175), rj_up=up(170), rj_pos=(0, 8, 0))
    f = feat(s0, s1)
    assert f["roll_rate"] == pytest.approx(math.radians(10))
    assert f["abs_roll"] == pytest.approx(math.radians(175))
    assert f["roll_error"] == pytest.approx(math.radians(15))
    assert f["delta_roll_error"] == pytest.approx(math.radians(10))  # 15 - 5
    assert f["up_error"] == pytest.approx(math.radians(15))


@pytest.mark.parametrize(
    "acc, g",
    [((0, 0, 0), 1.0), ((0, 0, 2 * G), 3.0), ((0, 0, -G), 0.0), ((4 * G, 0, -G), 4.0), ((0, 3 * G, 3 * G), 5.0)],
)
def test_g_force_includes_gravity(acc, g):
    s = make_state(ej_acc=acc, rj_pos=(0, 5, 0))
    assert feat(s, s)["g_force"] == pytest.approx(g, abs=1e-7)


def test_los_error_and_units():
    # RJ 45 deg to the right of the nose in the horizontal plane, 10 u away at 3 u/s closing.
    s0 = make_state(rj_pos=(10 / math.sqrt(2) + 3 / math.sqrt(2), 10 / math.sqrt(2) + 3 / math.sqrt(2), 0))
    s1 = make_state(ej_vel=(0, 300 / L, 0), rj_pos=(10 / math.sqrt(2), 10 / math.sqrt(2), 0))
    f = feat(s0, s1)
    assert f["los_error"] == pytest.approx(math.pi / 4)
    assert f["dist"] == pytest.approx(10.0)
    assert f["closing_speed"] == pytest.approx(-3.0)
    assert f["speed"] == pytest.approx(300 / L)  # 300 m/s in u/s


def test_euler_angles_decoded_from_axes():
    """abs_roll, pitch_error and hdg_error against a level north RJ recover |roll|, |pitch|, |heading|
    of axes built from random Euler angles (yaw-pitch-roll order)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        psi, theta, phi = rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        f, u = heading_axes(psi, theta, phi)
        s = make_state(ej_fwd=f, ej_up=u, rj_pos=(0, 5, 0))
        out = feat(s, s)
        assert out["abs_roll"] == pytest.approx(abs(phi), abs=1e-9)
        assert out["pitch_error"] == pytest.approx(abs(theta), abs=1e-9)
        assert out["hdg_error"] == pytest.approx(abs(psi), abs=1e-9)
        # Rotating RJ the same way zeroes every attitude error.
        s2 = make_state(ej_fwd=f, ej_up=u, rj_fwd=f, rj_up=u, rj_pos=(0, 5, 0))
        out2 = feat(s2, s2)
        for name in ("roll_error", "pitch_error", "hdg_error", "fwd_error", "up_error", "right_error"):
            assert out2[name] == pytest.approx(0.0, abs=1e-6), name


def test_axes_need_not_be_unit_or_orthogonal():
    f, u = heading_axes(0.7, 0.3, -0.4)
    clean = make_state(ej_fwd=f, ej_up=u, rj_pos=(3, 9, -2), ej_vel=(1, 14, 0))
    messy = make_state(ej_fwd=2.5 * f, ej_up=0.8 * u + 0.1 * f, rj_pos=(3, 9, -2), ej_vel=(1, 14, 0))
    # Roll, pitch, heading and line of sight depend only on the normalised forward axis and the part of
    # up perpendicular to it; up_error / right_error do see the tilt, so they are left out.
    a, b = feat(clean, clean), feat(messy, messy)
    for name in ("abs_roll", "pitch_error", "hdg_error", "fwd_error", "los_error", "roll_error"):
        assert b[name] == pytest.approx(a[name], abs=1e-12), name


# ------------------------------------------------------------------------------------------------
# Degenerate input never gives NaN


def test_coincident_jets_are_finite():
    s = make_state(ej_pos=(5, 5, 60), rj_pos=(5, 5, 60))
    out = features(s, s)
    assert np.all(np.isfinite(out))
    f = dict(zip(FEATURE_NAMES, out))
    assert f["dist"] == pytest.approx(0.0, abs=1e-9)
    assert f["dist_hor"] == pytest.approx(0.0, abs=1e-9)
    assert f["abs_lr_offset"] == pytest.approx(0.0, abs=1e-9)
    assert 0.0 <= f["los_error"] <= math.pi


@pytest.mark.parametrize(
    "fwd, up, heading",
    [
        ((0, 0, 1), (0, -1, 0), 0.0),  # pulled up vertical from heading north: belly faces north
        ((0, 0, -1), (0, 1, 0), 0.0),  # pushed over vertical from heading north
        ((0, 0, 1), (-1, 0, 0), math.pi / 2),  # pulled up vertical from heading east
    ],
)
def test_vertical_nose_is_finite_with_the_heading_it_came_from(fwd, up, heading):
    s = make_state(ej_fwd=fwd, ej_up=up, rj_fwd=NORTH, rj_pos=(0, 10, 0))
    out = features(s, s)
    assert np.all(np.isfinite(out))
    f = dict(zip(FEATURE_NAMES, out))
    assert f["hdg_error"] == pytest.approx(heading, abs=1e-6)
    assert f["pitch_error"] == pytest.approx(math.pi / 2, abs=1e-6)
    t32 = features(torch.from_numpy(s).float(), torch.from_numpy(s).float())
    assert torch.isfinite(t32).all()
    assert t32[FEATURE_INDEX["hdg_error"]].item() == pytest.approx(heading, abs=1e-5)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_zero_and_extreme_states_are_finite(dtype):
    rng = np.random.default_rng(0)
    cases = np.stack([
        np.zeros(37),
        np.full(37, 1e6),
        np.full(37, -1e-20),
        rng.normal(size=37) * 1e5,
    ]).astype(dtype)
    for k in range(len(cases)):
        for j in range(len(cases)):
            assert np.all(np.isfinite(features(cases[k], cases[j])))
            assert torch.isfinite(features(torch.from_numpy(cases[k]), torch.from_numpy(cases[j]))).all()


# ------------------------------------------------------------------------------------------------
# numpy / torch, batching, gradients, errors


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Plausible states: jets within a few km, attitudes from random Euler angles (|pitch| < 80 deg)."""
    s = np.zeros((n, 37))
    s[:, st.EJ_POS] = rng.uniform([-5e3, -5e3, 0], [5e3, 5e3, 6e3], size=(n, 3))
    s[:, st.RJ_POS] = s[:, st.EJ_POS] + rng.uniform(-3e3, 3e3, size=(n, 3))
    s[:, st.EJ_VEL] = rng.normal(size=(n, 3)) * 150
    s[:, st.EJ_ACC] = rng.normal(size=(n, 3)) * 30
    s[:, st.EJ_ANGVEL] = rng.normal(size=(n, 3))
    s[:, st.EJ_THRUST] = rng.uniform(0, 1.3e5, size=n)
    s[:, st.RJ_VEL] = rng.normal(size=(n, 3)) * 150
    for fwd, up in ((st.EJ_FWD, st.EJ_UP), (st.RJ_FWD, st.RJ_UP)):
        for i in range(n):
            f, u = heading_axes(rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi))
            s[i, fwd], s[i, up] = f, u
    return s


@pytest.fixture(scope="module")
def pairs():
    rng = np.random.default_rng(42)
    return random_states(rng, 300), random_states(rng, 300)


def test_numpy_and_torch_float64_agree(pairs):
    s0, s1 = pairs
    out_np = features(s0, s1)
    out_t = features(torch.from_numpy(s0), torch.from_numpy(s1))
    assert isinstance(out_t, torch.Tensor) and out_t.dtype == torch.float64
    np.testing.assert_allclose(out_t.numpy(), out_np, rtol=1e-12, atol=1e-12)


def test_numpy_and_torch_float32_agree_with_float64(pairs):
    s0, s1 = pairs
    ref = features(s0, s1)
    out_np32 = features(s0.astype(np.float32), s1.astype(np.float32))
    out_t32 = features(torch.from_numpy(s0).float(), torch.from_numpy(s1).float())
    assert out_np32.dtype == np.float32 and out_t32.dtype == torch.float32
    np.testing.assert_allclose(out_np32, ref, rtol=1e-4, atol=2e-3)
    np.testing.assert_allclose(out_t32.numpy(), ref, rtol=1e-4, atol=2e-3)
    np.testing.assert_allclose(out_t32.numpy(), out_np32, rtol=1e-4, atol=2e-3)


def test_batched_equals_unbatched(pairs):
    s0, s1 = pairs
    batch = features(s0, s1)
    assert batch.shape == (300, 30)
    for i in range(0, 300, 37):
        np.testing.assert_allclose(batch[i], features(s0[i], s1[i]), rtol=0, atol=1e-12)
    # Extra leading axes, and one state broadcast against many next states (the planner's case).
    np.testing.assert_allclose(features(s0.reshape(3, 100, 37), s1.reshape(3, 100, 37)).reshape(300, 30),
                               batch, rtol=0, atol=1e-12)
    fan = features(s0[0], s1[:5])
    assert fan.shape == (5, 30)
    for j in range(5):
        np.testing.assert_allclose(fan[j], features(s0[0], s1[j]), rtol=0, atol=1e-12)


def test_torch_gradients_are_finite(pairs):
    s0, s1 = pairs
    a = torch.from_numpy(s0).requires_grad_()
    b = torch.from_numpy(s1).requires_grad_()
    out = features(a, b)
    out.sum().backward()
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()
    # d dist / d (RJ x position) is the x component of the unit EJ -> RJ vector over L.
    d = (s1[0, st.RJ_POS] - s1[0, st.EJ_POS])
    b2 = torch.from_numpy(s1[:1]).clone().requires_grad_()
    features(torch.from_numpy(s0[:1]), b2)[0, FEATURE_INDEX["dist"]].backward()
    assert b2.grad[0, st.RJ_POS.start].item() == pytest.approx(d[0] / np.linalg.norm(d) / L, rel=1e-9)


def test_mixed_numpy_and_torch_give_torch(pairs):
    s0, s1 = pairs
    out = features(s0[:4], torch.from_numpy(s1[:4]).float())
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32


@pytest.mark.parametrize("shape0, shape1", [((36,), (36,)), ((37,), (38,)), ((4, 37), (3, 37))])
def test_bad_shapes_raise_jetx_error(shape0, shape1):
    with pytest.raises(JetxError):
        features(np.zeros(shape0), np.zeros(shape1))


# ------------------------------------------------------------------------------------------------
# The single-transition fast path (plain floats) against the array code


def degenerate_states(rng: np.random.Generator) -> list[np.ndarray]:
    """States that stress the fast path: zero, huge, tiny, coincident jets, vertical and exactly
    backwards noses, non-unit / non-orthogonal axes, negative zeros, headings across +-pi."""
    out = [np.zeros(37), np.full(37, 1e6), np.full(37, -1e-20), np.full(37, 1e150), np.full(37, -0.0)]
    out.append(make_state(ej_pos=(5, 5, 60), rj_pos=(5, 5, 60)))  # coincident jets
    for fwd, up in (((0, 0, 1), (0, -1, 0)), ((0, 0, -1), (0, 1, 0)), ((0, 0, 1), (-1, 0, 0)),
                    ((1e-9, 0, 1), (0, -1, 0)), ((0, -1, 0), (0, 0, -1)), ((-1, -1e-17, 0), UP)):
        out.append(make_state(ej_fwd=fwd, ej_up=up, rj_pos=(0, 10, 0), rj_fwd=fwd, rj_up=UP))
    out.append(make_state(ej_fwd=(3, 4, 0), ej_up=(0.1, 0, 7), rj_fwd=(0, 0, 0), rj_up=(0, 0, 0)))
    for _ in range(20):
        s = rng.normal(size=37) * rng.choice([1e-6, 1.0, 1e4])
        out.append(s)
    return out


def test_single_transition_fast_path_equals_the_array_code(pairs, monkeypatch):
    import jetx.trainer.flight.features as feature_module

    calls = []
    fast = feature_module._features_one
    monkeypatch.setattr(feature_module, "_features_one", lambda a, b: calls.append(1) or fast(a, b))
    s0, s1 = pairs
    rng = np.random.default_rng(3)
    cases = [(s0[i], s1[i]) for i in range(len(s0))]
    cases += [(s0[i], s0[i]) for i in range(0, len(s0), 10)]  # no change: every delta exactly 0
    deg = degenerate_states(rng)
    cases += [(a, b) for a in deg for b in deg]
    cases += [(deg[i], s1[i]) for i in range(len(deg))] + [(s0[i], deg[i]) for i in range(len(deg))]
    for a, b in cases:
        one = features(a, b)  # 1-D float64: the fast path
        ref = features(a[None], b[None])[0]  # a batch of one: the array code
        assert one.shape == (30,) and one.dtype == np.float64
        np.testing.assert_allclose(one, ref, rtol=1e-12, atol=1e-12, equal_nan=False)
    assert len(calls) == len(cases)  # the fast path really ran for every 1-D pair


def test_single_transition_fast_path_is_only_for_float64_numpy(pairs, monkeypatch):
    import jetx.trainer.flight.features as feature_module

    def boom(a, b):
        raise AssertionError("fast path used")

    monkeypatch.setattr(feature_module, "_features_one", boom)
    s0, s1 = pairs
    assert features(s0[0].astype(np.float32), s1[0].astype(np.float32)).dtype == np.float32
    assert isinstance(features(torch.from_numpy(s0[0]), torch.from_numpy(s1[0])), torch.Tensor)
    assert isinstance(features(s0[0], torch.from_numpy(s1[0])), torch.Tensor)
    assert features(s0[:2], s1[:2]).shape == (2, 30)
    assert features(s0[0], s1[:3]).shape == (3, 30)  # broadcast fan-out stays on the array code


# ------------------------------------------------------------------------------------------------
# Features along a trajectory (the planner's path)


def test_trajectory_features_equal_the_pairwise_features(pairs):
    from jetx.trainer.flight.features import trajectory_features

    s0, _ = pairs
    traj = s0[:231].reshape(11, 21, 37)  # 11 time steps of 21 sequences
    ref = features(traj[:-1], traj[1:])
    np.testing.assert_allclose(trajectory_features(traj, 0), ref, rtol=0, atol=1e-12)
    t64 = torch.from_numpy(traj)
    out64 = trajectory_features(t64, 0)
    assert isinstance(out64, torch.Tensor) and out64.shape == (10, 21, 30) and out64.dtype == torch.float64
    np.testing.assert_allclose(out64.numpy(), ref, rtol=1e-12, atol=1e-12)
    t32 = t64.float()
    out32 = trajectory_features(t32, 0)
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32, features(t32[:-1], t32[1:]), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(out32.numpy(), ref, rtol=1e-4, atol=2e-3)
    # time on another axis: the same features, with that axis one shorter
    moved = trajectory_features(t64.transpose(0, 1), -2)
    assert moved.shape == (21, 10, 30)
    np.testing.assert_allclose(moved.transpose(0, 1).numpy(), ref, rtol=1e-12, atol=1e-12)
    with pytest.raises(JetxError):
        trajectory_features(t64, -1)
    with pytest.raises(JetxError):
        trajectory_features(t64[:1], 0)


def test_trajectory_features_of_degenerate_states_match_numpy():
    # zero, huge, tiny, vertical and parallel axes: the torch path keeps the numpy code's arithmetic
    # (no fused multiply-adds), so even ill-conditioned angles agree
    from jetx.trainer.flight.features import trajectory_features

    deg = np.stack(degenerate_states(np.random.default_rng(5)))
    traj = np.stack([deg, deg[::-1], np.roll(deg, 3, axis=0)])  # [3 time steps, n, 37]
    ref = trajectory_features(traj, 0)
    got = trajectory_features(torch.from_numpy(traj), 0).numpy()
    assert np.array_equal(np.isfinite(got), np.isfinite(ref))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
