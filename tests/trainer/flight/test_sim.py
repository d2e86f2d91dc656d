"""The JSBSim F-16 ego jet: action checks, action mapping signs, trim, frame conversions, ends of flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.flight import recondition, sim
from jetx.trainer.flight.sim import (
    FDM_DT_S,
    EgoJet,
    InitialCondition,
    check_action,
    interpolated_trim,
    latlon_to_local,
    local_to_latlon,
    trim_point,
)
from jetx.trainer.flight.state import EJ_ACC, EJ_FWD, EJ_POS, EJ_THRUST, EJ_UP, EJ_VEL

CRUISE = InitialCondition(x=0.0, y=0.0, height=3000.0, airspeed=230.0, heading=0.0)


def fly(ic: InitialCondition, actions) -> tuple[EgoJet, list]:
    jet = EgoJet()
    jet.reset(ic)
    return jet, [jet.step(a) for a in actions]


def trim_thrust(jet: EgoJet) -> float:
    """The thrust demand that reproduces the trimmed throttle."""
    return 2.0 * jet.trim["throttle_cmd"] - 1.0


# --- actions ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, words",
    [
        (np.zeros(3), "shape"),
        (np.zeros((1, 4)), "shape"),
        ([0.0, float("nan"), 0.0, 0.0], "finite"),
        ([0.0, 0.0, float("inf"), 0.0], "finite"),
        ([0.0, 1.5, 0.0, 0.0], "roll=1.5"),
        ("pull up", "4 numbers"),
    ],
)
def test_bad_actions_raise_one_line_jetx_error(bad, words):
    with pytest.raises(JetxError) as exc:
        check_action(bad)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_action_round_off_is_clipped_onto_the_bounds():
    a = check_action(np.array([1.0 + 5e-7, -1.0 - 5e-7, 0.0, 0.5], dtype=np.float64))
    assert a.tolist() == [1.0, -1.0, 0.0, 0.5]


def test_step_rejects_a_nan_action_before_touching_the_fdm():
    jet = EgoJet()
    before = jet.reset(CRUISE).copy()
    with pytest.raises(JetxError):
        jet.step([0.0, 0.0, float("nan"), 0.0])
    assert np.array_equal(jet.state, before)
    assert jet.fdm.get_sim_time() == 0.0


def test_mapping_onto_pilot_inputs():
    """Pitch up is a negative (nose-up) elevator command, push uses the FCS's 0.44 limit, yaw is mirrored."""

    class Node:
        value = None

        def set_double_value(self, v):
            self.value = v

    fake = type("Fake", (), {})()
    for n in ("_elev", "_ail", "_rud", "_thr"):
        setattr(fake, n, Node())
    EgoJet.apply(fake, np.array([1.0, 0.5, 0.25, -1.0]))
    assert (fake._elev.value, fake._ail.value, fake._rud.value, fake._thr.value) == (-1.0, 0.5, -0.25, 0.0)
    EgoJet.apply(fake, np.array([-1.0, -1.0, -1.0, 1.0]))
    assert (fake._elev.value, fake._ail.value, fake._rud.value, fake._thr.value) == (0.44, -1.0, 1.0, 1.0)
    EgoJet.apply(fake, np.array([-0.5, 0.0, 0.0, 0.0]))
    assert fake._elev.value == pytest.approx(0.22) and fake._thr.value == 0.5


# --- trimmed start and response signs ----------------------------------------------------------------


def test_trimmed_start_holds_level_flight_with_neutral_controls():
    jet = EgoJet()
    s0 = jet.reset(CRUISE).copy()
    assert jet.trim_ok
    assert np.linalg.norm(s0[EJ_ACC]) < 0.1  # steady flight: ~0 kinematic acceleration
    steps = [jet.step([0.0, 0.0, 0.0, trim_thrust(jet)]) for _ in range(5)]
    s = steps[-1].state
    assert all(st.event is None for st in steps)
    assert abs(s[2] - 3000.0) < 5.0  # held altitude within 5 m over 5 s
    assert abs(np.linalg.norm(s[EJ_VEL]) - 230.0) < 1.0
    assert abs(s[5]) < 1.0 and abs(s[0]) < 1.0  # no climb, no drift east while heading north


@pytest.mark.parametrize(
    "action, index, sign",
    [
        ([1.0, 0.0, 0.0, 0.0], 10, +1),  # pitch up: q > 0
        ([-1.0, 0.0, 0.0, 0.0], 10, -1),
        ([0.0, 1.0, 0.0, 0.0], 9, +1),  # roll right: p > 0
        ([0.0, -1.0, 0.0, 0.0], 9, -1),
        ([0.0, 0.0, 1.0, 0.0], 11, +1),  # yaw right: r > 0
        ([0.0, 0.0, -1.0, 0.0], 11, -1),
    ],
)
def test_demand_signs(action, index, sign):
    """Each demand turns the jet the documented way (body rates after 1/4 s, measured on JSBSim)."""
    jet = EgoJet()
    jet.reset(CRUISE)
    a = np.array(action, dtype=float)
    a[3] = trim_thrust(jet)
    jet.apply(check_action(a))
    for _ in range(30):
        jet.fdm.run()
    rate = jet._read_state()[index]
    assert sign * rate > 0.01 if index != 11 else sign * rate > 1e-3


def test_pitch_up_climbs_and_roll_right_turns_right():
    _, up = fly(CRUISE, [[1.0, 0.0, 0.0, 0.0]] * 2)
    assert up[-1].state[5] > 20.0  # climbing
    _, right = fly(CRUISE, [[0.3, 1.0, 0.0, 0.0], [0.6, -0.2, 0.0, 0.0], [0.6, 0.0, 0.0, 0.0]])
    fwd = right[-1].state[EJ_FWD]
    assert fwd[0] > 0.05  # heading north, banked right: the nose swings east (heading > 0)


def test_thrust_demand_spans_idle_to_afterburner():
    _, idle = fly(CRUISE, [[0, 0, 0, -1.0]] * 3)
    _, mil = fly(CRUISE, [[0, 0, 0, 0.0]] * 3)
    _, ab = fly(CRUISE, [[0, 0, 0, 1.0]] * 3)
    t_idle, t_mil, t_ab = (r[-1].state[EJ_THRUST] for r in (idle, mil, ab))
    assert t_idle < 10e3 < 40e3 < t_mil < t_ab
    assert t_ab > 1.5 * t_mil  # the afterburner adds at least half again


# --- frame and state ------------------------------------------------------------------------------


def test_latlon_round_trip_and_scale():
    lat, lon = local_to_latlon(1234.5, -6789.0, 3000.0)
    x, y = latlon_to_local(lat, lon, 3000.0)
    assert (x, y) == pytest.approx((1234.5, -6789.0), abs=1e-9)
    lat1, _ = local_to_latlon(0.0, 1000.0)
    assert lat1 == pytest.approx(1000.0 / 6_335_439.0, rel=1e-6)  # WGS84 meridian radius at the equator


def test_position_velocity_acceleration_are_consistent():
    """ENU position follows the ENU velocity, and the velocity follows the reported acceleration."""
    jet = EgoJet()
    jet.reset(InitialCondition(x=500.0, y=-200.0, height=2500.0, airspeed=220.0, heading=1.0))
    jet.step([0.6, 0.4, 0.0, 0.5])
    s0 = jet._read_state()
    jet.fdm.run()
    s1 = jet._read_state()
    dp = s1[EJ_POS] - s0[EJ_POS]
    assert dp == pytest.approx(0.5 * (s0[EJ_VEL] + s1[EJ_VEL]) * FDM_DT_S, abs=2e-3)
    dv = (s1[EJ_VEL] - s0[EJ_VEL]) / FDM_DT_S
    assert np.linalg.norm(dv - s1[EJ_ACC]) < 0.03 * np.linalg.norm(s1[EJ_ACC]) + 0.05


def test_axes_are_orthonormal_and_match_the_velocity():
    _, steps = fly(CRUISE, np.random.default_rng(1).uniform(-1, 1, (4, 4)))
    for r in steps:
        f, u = r.state[EJ_FWD], r.state[EJ_UP]
        assert np.linalg.norm(f) == pytest.approx(1.0) and np.linalg.norm(u) == pytest.approx(1.0)
        assert abs(f @ u) < 1e-12
        v = r.state[EJ_VEL] / np.linalg.norm(r.state[EJ_VEL])
        assert f @ v > math.cos(math.radians(30))  # nose within 30 deg of the flight path (alpha, beta)


def test_axes_from_euler_examples():
    fwd, up = sim.axes_from_euler(0.0, 0.0, math.pi / 2)  # level, heading east
    assert fwd == pytest.approx((1.0, 0.0, 0.0)) and up == pytest.approx((0.0, 0.0, 1.0))
    fwd, up = sim.axes_from_euler(math.radians(30), 0.0, 0.0)  # heading north, 30 deg right bank
    assert fwd == pytest.approx((0.0, 1.0, 0.0)) and up == pytest.approx((0.5, 0.0, math.sqrt(3) / 2))
    fwd, up = sim.axes_from_euler(0.0, math.radians(10), 0.0)  # nose up 10 deg
    assert fwd[2] == pytest.approx(math.sin(math.radians(10))) and up[1] < 0


def test_perturbed_start_has_requested_bank_and_flight_path():
    ic = InitialCondition(x=0, y=-1500, height=150, airspeed=95, heading=0.0, gamma=math.radians(-4),
                          gear_down=True, gamma_offset=math.radians(2), roll=math.radians(15))
    jet = EgoJet()
    s = jet.reset(ic)
    vel = s[EJ_VEL]
    assert math.degrees(math.asin(vel[2] / np.linalg.norm(vel))) == pytest.approx(-2.0, abs=0.05)
    assert jet.fdm["attitude/phi-deg"] == pytest.approx(15.0, abs=0.01)
    assert jet.fdm["gear/gear-pos-norm"] == 1.0
    assert s[EJ_POS] == pytest.approx([0.0, -1500.0, 150.0], abs=0.01)


# --- trim table -----------------------------------------------------------------------------------


@pytest.mark.parametrize("h, v, gamma, gear", [(2230.0, 217.0, 0.0, False), (123.0, 96.0, math.radians(-3.3), True)])
def test_interpolated_trim_is_close_to_a_direct_trim(h, v, gamma, gear):
    direct = trim_point(h, v, gamma, gear)
    interp = interpolated_trim(h, v, gamma, gear)
    assert direct is not None and interp is not None
    assert interp[0] == pytest.approx(direct[0], abs=1e-3)  # alpha, rad
    assert interp[1] == pytest.approx(direct[1], abs=5e-3)  # pitch trim command
    assert interp[2] == pytest.approx(direct[2], abs=5e-3)  # throttle command


def test_an_impossible_trim_reports_none():
    assert trim_point(100.0, 90.0, math.radians(-12), True) is None  # too steep even at idle


# --- determinism ----------------------------------------------------------------------------------


def test_reset_is_exact_whatever_flew_before():
    ic = InitialCondition(x=100.0, y=-300.0, height=2230.0, airspeed=217.0, heading=0.5, roll=0.2)
    acts = np.random.default_rng(0).uniform(-1, 1, (3, 4))
    fresh, a = fly(ic, acts)
    used = EgoJet()
    used.reset(InitialCondition(x=0, y=0, height=3500, airspeed=250, heading=2.0, roll=-0.4))
    for act in np.random.default_rng(1).uniform(-1, 1, (3, 4)):
        used.step(act)
    used.reset(ic)
    b = [used.step(act) for act in acts]
    assert all(np.array_equal(x.state, y.state) for x, y in zip(a, b))


def _random_start(rng: np.random.Generator) -> InitialCondition:
    """A random Follow/Chase-like cruise start or a Land-like gear-down approach."""
    if rng.uniform() < 0.5:
        return InitialCondition(
            x=rng.uniform(-500, 500), y=rng.uniform(-500, 500), height=rng.uniform(1500, 4000),
            airspeed=rng.uniform(190, 250), heading=rng.uniform(0, 2 * math.pi), roll=rng.uniform(-0.5, 0.5),
            gamma_offset=rng.uniform(-0.05, 0.05),
        )
    h, d = rng.uniform(50, 180), rng.uniform(1400, 1900)
    return InitialCondition(
        x=rng.uniform(-150, 150), y=-d, height=h, airspeed=rng.uniform(88, 103), heading=0.0,
        gamma=-min(math.atan2(h, d), math.radians(6)), gear_down=True, gamma_offset=rng.uniform(-0.05, 0.05),
        roll=rng.uniform(-0.35, 0.35),
    )


def _flight(jet: EgoJet, ic: InitialCondition, actions: np.ndarray) -> tuple[np.ndarray, object]:
    """([steps + 1, 19] states, end event) of a flight until its end or the last action."""
    out, event = [jet.reset(ic).copy()], None
    for a in actions:
        res = jet.step(a)
        out.append(res.state.copy())
        if res.event:
            event = res.event
            break
    return np.array(out), event


def test_a_reused_fdm_flies_bit_for_bit_like_a_new_one_whatever_it_flew_before():
    # One jet flies a random sequence of cruise and approach flights (gear up and down, landings,
    # crashes, hard landings); each flight must equal the same flight on a newly loaded FDM exactly,
    # and the jet must keep its FDM (re-use really happened).
    rng = np.random.default_rng(2024)
    jet = EgoJet()
    events, gears, first_fdm = set(), set(), None
    for k in range(24):
        ic = _random_start(rng)
        actions = rng.uniform(-1.0, 1.0, (int(rng.integers(2, 26)), 4))
        reused, event = _flight(jet, ic, actions)
        first_fdm = first_fdm or jet.fdm
        assert jet.fdm is first_fdm
        fresh, _ = _flight(EgoJet(), ic, actions)
        assert reused.shape == fresh.shape and np.array_equal(reused, fresh), f"flight {k} differs"
        gears.add(ic.gear_down)
        events.add(event)
    assert gears == {False, True}
    assert None in events and len(events) >= 2  # flights that ran out and flights that ended on the ground


def test_reconditioning_restores_what_a_reset_would_keep():
    jet = EgoJet()
    jet.reset(InitialCondition(x=0, y=0, height=150.0, airspeed=95.0, heading=0.0, gamma=-0.05, gear_down=True))
    new = EgoJet()
    new._load()
    loaded = {p: new.fdm[p] for p in ("gear/gear-pos-norm", "fcs/tef-control", "fcs/lef-control",
                                      "inertia/pointmass-weight-lbs", "inertia/pointmass-location-X-inches")}
    jet.reset(CRUISE)  # gear up, flaps and CG of a cruise
    for _ in range(3):
        jet.step([0.3, 0.2, 0.0, 1.0])
    assert jet.fdm["gear/gear-pos-norm"] != loaded["gear/gear-pos-norm"]
    assert jet._recondition()
    for p, v in loaded.items():
        assert jet.fdm[p] == v, p
    assert [jet.fdm[f"inertia/cg-{a}-in"] for a in "xyz"] == [0.0, 0.0, 0.0]


def test_fdm_is_replaced_after_a_trimmer_run_or_with_an_untested_jsbsim(monkeypatch):
    jet = EgoJet()
    jet.reset(CRUISE)
    fdm = jet.fdm
    jet.reset(CRUISE)
    assert jet.fdm is fdm  # re-used
    jet.trim_point(3000.0, 230.0, 0.0, False)
    jet.reset(CRUISE)
    assert jet.fdm is not fdm  # the trimmer's leftovers are not trusted
    monkeypatch.setattr(recondition, "_REUSE_SUPPORTED", False)  # e.g. an untested JSBSim version
    jet._load()
    fdm = jet.fdm
    jet.reset(CRUISE)
    assert jet.fdm is not fdm


# --- ends of flight -------------------------------------------------------------------------------


def test_diving_into_the_ground_ends_with_ground_contact_and_finite_state():
    jet = EgoJet()
    jet.reset(InitialCondition(x=0, y=0, height=150.0, airspeed=200.0, heading=0.0, gamma_offset=math.radians(-30)))
    for _ in range(5):
        r = jet.step([-1.0, 0.0, 0.0, 1.0])
        if r.event:
            break
    assert r.event == "ground_contact"
    assert r.frames < sim.FRAMES_PER_STEP  # stopped at the frame of contact
    assert np.all(np.isfinite(r.state)) and r.state[2] < 10.0


SHORT_FINAL = InitialCondition(x=0, y=-400, height=20.0, airspeed=90.0, heading=0.0, gamma=math.radians(-3),
                               gear_down=True)


def test_a_gear_down_landing_is_not_a_crash():
    # On a 3 deg glide at 20 m: neutral stick and reduced thrust put it on its wheels at ~4 m/s sink.
    jet = EgoJet()
    jet.reset(SHORT_FINAL)
    on_ground = False
    for _ in range(8):
        r = jet.step([0.0, 0.0, 0.0, -0.6])
        assert r.event is None, r.event
        on_ground |= r.on_ground
    assert on_ground and jet.state[2] < 3.0 and abs(jet.state[5]) < 0.5  # rolling on the runway


def test_touching_down_too_fast_is_a_hard_landing():
    jet = EgoJet()
    jet.reset(SHORT_FINAL)
    events = [jet.step([-0.1, 0.0, 0.0, -1.0]).event for _ in range(5)]
    assert "hard_landing" in events


def test_non_finite_fdm_output_ends_the_flight_with_the_last_finite_state():
    jet = EgoJet()
    s0 = jet.reset(CRUISE).copy()

    class NaNNode:
        def get_double_value(self):
            return float("nan")

    jet._state_nodes[4] = NaNNode()  # as if JSBSim's v-north had diverged
    r = jet.step([0.0, 0.0, 0.0, 0.0])
    assert r.event == "diverged"
    assert np.array_equal(r.state, s0) and np.all(np.isfinite(r.state))
    fdm = jet.fdm
    assert np.array_equal(jet.reset(CRUISE), s0)  # and the next flight starts on a newly loaded FDM
    assert jet.fdm is not fdm


def test_overspeed_ends_the_flight():
    jet = EgoJet()
    jet.reset(InitialCondition(x=0, y=0, height=1500.0, airspeed=395.0, heading=0.0, gamma_offset=math.radians(-20)))
    events = [jet.step([0.0, 0.0, 0.0, 1.0]).event for _ in range(8)]
    assert "overspeed" in events


def test_envelope_limits():
    jet = EgoJet()
    jet.reset(CRUISE)

    class Const:
        def __init__(self, v):
            self.v = v

        def get_double_value(self):
            return self.v

    def envelope(vc_kts=400.0, mach=0.7, alpha=0.05, beta=0.0, vt_fps=700.0, on_ground=False):
        for i, v in zip(range(13, 18), (vc_kts, mach, alpha, beta, vt_fps)):
            jet._read[i] = Const(v)
        return jet._envelope_event(on_ground)

    assert envelope() is None
    assert envelope(vc_kts=801.0) == "overspeed"
    assert envelope(mach=2.1) == "overspeed"
    assert envelope(alpha=math.radians(50)) == "departed"
    assert envelope(alpha=math.radians(-30)) == "departed"
    assert envelope(beta=math.radians(-30)) == "departed"
    assert envelope(vt_fps=100.0) == "departed"
    assert envelope(vt_fps=100.0, alpha=math.radians(50), on_ground=True) is None
