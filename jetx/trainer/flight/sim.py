"""The ego jet (EJ): JSBSim's F-16 flown by 4 normalised demands, one 1 s decision step at a time.

The flight dynamics model is the F-16 that ships inside the jsbsim wheel (``aircraft/f16``), run at
JSBSim's default 120 Hz (dt = 1/120 s). A decision step holds one action for 120 FDM frames.

Action mapping (an action is 4 floats in [-1, 1], see `ACTION_NAMES` in jetx.trainer.flight.state)
-----------------------------------------------------------------------------------------------
The F-16 model has a fly-by-wire flight control system (f16.xml, ``<flight_control>``), so the demands
go to the *pilot* inputs and the FCS turns them into surface deflections:

=========  =========================  =====================================================================
demand     JSBSim property            mapping and why
=========  =========================  =====================================================================
pitch  a   ``fcs/elevator-cmd-norm``  ``-a`` for a >= 0, ``-0.44 a`` for a < 0. JSBSim's elevator command is
                                      positive *nose down* (stick forward), so positive pitch demand (nose
                                      up) is a negative command. The FCS clips the stick to [-1, 0.44]
                                      (9 g up, 4 g down, "44% of 9 g"); scaling the push half by 0.44 maps
                                      the whole demand range onto the usable stick travel, so no part of
                                      [-1, 1] is a dead, saturated region for a planner or random policy.
                                      The trimmer's pitch trim (``fcs/pitch-trim-cmd-norm``, summed into
                                      the stick by the FCS) is kept, so a = 0 holds the trimmed state.
roll   a   ``fcs/aileron-cmd-norm``   ``a``: positive rolls right (p > 0). The FCS treats it as a roll-rate
                                      command (full stick: about 140 deg/s at 450 kts).
yaw    a   ``fcs/rudder-cmd-norm``    ``-a``: JSBSim's rudder command is positive *nose left* (the yaw
                                      damper in f16.xml drives cmd + k r -> 0), so positive yaw demand
                                      (nose right, r > 0) is a negative command. The yaw damper makes the
                                      rudder weak at speed, as on the real jet.
thrust a   ``fcs/throttle-cmd-norm``  ``(a + 1) / 2`` in [0, 1]. The F-16's throttle channel doubles it into
                                      ``fcs/throttle-pos-norm`` in [0, 2]; the F100 engine (augmethod 2)
                                      reads 0-1 as idle-military and 1-2 as afterburner. So -1 = idle,
                                      0 = military (max dry, about 79 kN static), +1 = full afterburner
                                      (about 129 kN static). The afterburner is reachable on purpose: a
                                      chase or a hard turn at 7-9 g bleeds more energy than dry thrust
                                      replaces. Thrust itself follows with the engine's spool lag, and at
                                      idle and high Mach the *net* thrust is negative (ram drag).
=========  =========================  =====================================================================

The demands are absolute (not increments) and are held constant for the whole step: the FCS, not a
Python loop, shapes the response within the second.

Initial conditions and trim
---------------------------
`EgoJet.reset` places the jet (local position, height, true airspeed, heading, flight-path angle, gear)
in steady wings-level flight on that flight path: angle of attack, pitch trim and throttle come from
JSBSim's own longitudinal trimmer (``do_trim(0)``), run at the nodes of a grid over (height, airspeed,
flight path) and interpolated multilinearly (`interpolated_trim`, nodes cached per process). The trim is
then set directly, with the FCS in trim mode so actuators start at their trimmed positions and the engine
spooled to steady state, exactly as the trimmer leaves them; set at a node this reproduces the trimmer's
flight to the centimetre, and between nodes it leaves ~0.02 m/s^2 of residual acceleration, while a reset
costs ~0.15 ms instead of the trimmer's ~4 ms. An optional flight-path offset and bank are applied in the
same initialisation (the trimmed throttle, pitch trim and angle of attack kept). Without trim the F-16
model does not hold level flight: its alpha feedback pitches the nose down until alpha is ~0.

Frame and state (the EJ part of jetx.trainer.flight.state, 19 floats)
--------------------------------------------------------------
Local ENU frame: x east, y north, z up, metres. JSBSim flies on the WGS84 ellipsoid with the frame's
origin at latitude 0, longitude 0, on the ground (terrain elevation 0, so height above ground = height
above sea level). Latitude/longitude are converted flat-earth with the local meridian and prime-vertical
radii at the origin, plus the jet's height: y = (M + h) lat, x = (N + h) cos(lat0) lon. Over an episode
(25 s, at most ~10 km of travel) this differs from a true tangent plane by well under a metre horizontally;
z is the height of the centre of gravity above the ground (not the tangent plane's z, which would drop by
d^2 / 2R, ~8 m at 10 km).

* position: CG, from ``position/lat-geod-rad``, ``position/long-gc-rad``, ``position/h-agl-ft``;
* velocity: ``velocities/v-east-fps``, ``v-north-fps``, ``-v-down-fps`` (relative to the ground; no wind);
* acceleration: instantaneous kinematic dv/dt in the local frame, from JSBSim's body-axis derivatives
  (``accelerations/udot-ft_sec2`` ... plus omega x v, rotated into ENU; agrees with a one-frame finite
  difference of the velocity to ~1%; gravity not removed, so steady level flight reads ~0);
* angular velocity: body rates ``velocities/p-rad_sec``, ``q-rad_sec``, ``r-rad_sec`` (roll, pitch, yaw
  about body x forward, y right, z down);
* forward and up axes: from the Euler angles phi, theta, psi (``attitude/*-rad``);
* thrust: ``propulsion/engine/thrust-lbs`` in N.

Speed and determinism
---------------------
The step is 120 ``fdm.run()`` calls in a tight loop with no Python work between frames, and the state is
read once at the end through cached property nodes. Only when the jet could reach the ground within the
step (height minus the worst-case 1 s descent below a margin) does the loop check for ground contact every
frame, so the frame when the jet touches is caught. An `EgoJet` loads its FDM once (~4 ms, about 4
decision steps; `jetx.trainer.flight.fdm`) and re-initialises it on later resets (~0.2 ms) after putting
back exactly the state through which a used FDM would start differently from a new one
(`jetx.trainer.flight.recondition` says which), so every episode is a pure function of its initial
conditions and actions, bit for bit, whatever flew before. benchmarks/bench_sim.py measures both costs.

Ends of flight (`EJStep.event`)
-------------------------------
``diverged`` (non-finite FDM output), ``ground_contact`` (any contact point on the ground, or CG below 1 m,
with the gear up; with the gear down: a non-gear structure point such as a wing tip, the intake or the
radome touching, or the gear touching faster than `HARD_LANDING_SINK_MPS` -> ``hard_landing``),
``overspeed`` (above `MAX_CAS_KTS` calibrated or `MAX_MACH`), ``departed`` (angle of attack or sideslip
outside the flyable envelope, or airspeed below `MIN_AIRSPEED_MPS` while airborne). A flight that hits the
ground stops at that frame (the step is shorter than 1 s); a diverged step returns the last finite state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.fdm import new_fdm, trimmer_messages_demoted
from jetx.trainer.flight.recondition import Reconditioner, reuse_supported
from jetx.trainer.flight.state import ACTION_DIM, ACTION_NAMES

# FDM timing.
FDM_DT_S = 1.0 / 120.0
FRAMES_PER_STEP = 120
STEP_S = FDM_DT_S * FRAMES_PER_STEP

EJ_DIM = 19  # the EJ part of the state: pos, vel, acc, angvel, fwd, up (3 each), thrust

FT = 0.3048  # m per ft
LBF = 4.4482216152605  # N per lbf

# Ends of flight (see the module docstring).
MAX_CAS_KTS = 800.0  # the F-16's limit airspeed is about 800 KCAS
MAX_MACH = 2.05
ALPHA_RANGE_RAD = (math.radians(-25.0), math.radians(45.0))  # the FCS limits alpha to ~25 deg
MAX_ABS_BETA_RAD = math.radians(25.0)
MIN_AIRSPEED_MPS = 40.0  # ~80 kts: far below the F-16's stall speed, the aero data no longer apply
HARD_LANDING_SINK_MPS = 5.0  # ~1000 ft/min at touchdown: several times a normal 1-2 m/s landing
MIN_CG_AGL_GEAR_UP_M = 1.0
# Worst-case descent within one step used to decide whether to watch for ground contact every frame:
# current sink rate for 1 s plus 0.5 * 100 m/s^2 (10 g) * 1 s^2, plus a margin for the airframe's size.
_GROUND_WATCH_MARGIN_M = 60.0
_CONTACT_CHECK_AGL_M = 12.0  # CG height below which contact points are read every frame

# WGS84 radii at the origin (latitude 0): meridian M = a (1 - e^2), prime vertical N = a.
_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)
_LAT0 = 0.0
_LON0 = 0.0
_R_MERIDIAN = _WGS84_A * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * math.sin(_LAT0) ** 2) ** 1.5
_R_PRIME = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * math.sin(_LAT0) ** 2)

# Contact points of f16.xml: units 0-2 are the gear (nose, left and right main), 3-9 airframe structure.
_N_GEAR = 3
_N_CONTACTS = 10

def check_action(action: object) -> np.ndarray:
    """`action` as a float64 array [4] in [-1, 1], else JetxError naming the problem.

    Values within 1e-6 of the bounds are clipped onto them (float32 round-off); anything further out, of
    the wrong shape or non-finite is an error rather than silently clipped: it is a bug in the caller.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise JetxError(f"action must be {ACTION_DIM} numbers ({', '.join(ACTION_NAMES)}), got {action!r}") from None
    if a.shape != (ACTION_DIM,):
        raise JetxError(f"action must have shape ({ACTION_DIM},) ({', '.join(ACTION_NAMES)}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise JetxError(f"action must be finite, got {a.tolist()}")
    if np.any(np.abs(a) > 1.0 + 1e-6):
        bad = [f"{n}={v:g}" for n, v in zip(ACTION_NAMES, a) if abs(v) > 1.0 + 1e-6]
        raise JetxError(f"action values must lie in [-1, 1], got {', '.join(bad)}")
    return np.clip(a, -1.0, 1.0)


def local_to_latlon(x: float, y: float, h: float = 0.0) -> tuple[float, float]:
    """Local ENU (x east, y north, m; height h m) -> (geodetic latitude, longitude) in rad."""
    return _LAT0 + y / (_R_MERIDIAN + h), _LON0 + x / ((_R_PRIME + h) * math.cos(_LAT0))


def latlon_to_local(lat: float, lon: float, h: float = 0.0) -> tuple[float, float]:
    """(geodetic latitude, longitude) in rad at height h m -> local (x east, y north) in m."""
    return (lon - _LON0) * (_R_PRIME + h) * math.cos(_LAT0), (lat - _LAT0) * (_R_MERIDIAN + h)


def axes_from_euler(phi: float, theta: float, psi: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Forward and up unit axes in ENU from roll phi, pitch theta, heading psi (rad, psi from north, cw)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    fwd = (cth * sps, cth * cps, sth)
    # Body z (down) in NED is (cph sth cps + sph sps, cph sth sps - sph cps, cph cth); up = -z, NED -> ENU.
    up = (-(cph * sth * sps - sph * cps), -(cph * sth * cps + sph * sps), cph * cth)
    return fwd, up


@dataclass(frozen=True)
class InitialCondition:
    """Where and how the ego jet starts.

    Attributes:
        x, y: local position (east, north), m.
        height: CG height above ground, m.
        airspeed: true airspeed, m/s.
        heading: psi, rad, clockwise from north (+y).
        gamma: flight-path angle the jet is trimmed for, rad (negative = descending).
        gear_down: gear extended (Land) or retracted.
        gamma_offset: added to the flight path after trimming, rad (rotates attitude and velocity
            together about the wing axis: a pitch perturbation without an angle-of-attack jump).
        roll: bank angle after trimming, rad (positive = right wing down).
    """

    x: float
    y: float
    height: float
    airspeed: float
    heading: float
    gamma: float = 0.0
    gear_down: bool = False
    gamma_offset: float = 0.0
    roll: float = 0.0


@dataclass
class EJStep:
    """Result of one EJ decision step.

    Attributes:
        state: [19] EJ state after the step (see the module docstring).
        event: None while flying, else why the flight ended ('diverged', 'ground_contact',
            'hard_landing', 'overspeed', 'departed').
        frames: FDM frames actually run (120 unless the jet touched the ground mid-step).
        on_ground: a gear leg is on the ground (a landing, with the gear down).
    """

    state: np.ndarray
    event: Optional[str]
    frames: int
    on_ground: bool


_READ = (
    "position/lat-geod-rad", "position/long-gc-rad", "position/h-agl-ft",
    "velocities/v-east-fps", "velocities/v-north-fps", "velocities/v-down-fps",
    "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "propulsion/engine/thrust-lbs",
    "velocities/vc-kts", "velocities/mach", "aero/alpha-rad", "aero/beta-rad", "velocities/vt-fps",
    "gear/wow",
)
# What _read_state reads, in its order: the first 13 of _READ, then body accelerations and velocities.
_STATE_READ = _READ[:13] + (
    "accelerations/udot-ft_sec2", "accelerations/vdot-ft_sec2", "accelerations/wdot-ft_sec2",
    "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
)


class EgoJet:
    """The JSBSim F-16 of one episode at a time: `reset` starts a flight, `step` flies 1 s of it.

    The first `reset` loads a JSBSim FDM (``FGFDMExec`` plus model load, ~4 ms); later resets re-use
    it after `_recondition` has put back, exactly, the three pieces of state through which a used
    FDM would otherwise start a flight differently from a freshly loaded one
    (`jetx.trainer.flight.recondition` says which and how).

    Everything else is reset by JSBSim's ``ResetToInitialConditions``. So an episode is a pure
    function of its initial conditions and actions, bit for bit, whatever the FDM flew before, as the
    seeded determinism and Gymnasium's checker require (tests/trainer/flight/test_sim.py flies random histories
    against fresh FDMs). `_recondition` checks that the CG and the flaps came out exactly 0; if not,
    and for other JSBSim versions, after a diverged flight or a trimmer run, a fresh FDM is loaded
    instead. Re-use makes a reset ~0.2 ms instead of ~4.5 ms. Only what EgoJet itself writes into
    the FDM is covered: code that sets other JSBSim properties (wind, atmosphere, failures) should
    `_load` a new FDM before the next flight.
    """

    def __init__(self) -> None:
        self.fdm = None
        self.state = np.zeros(EJ_DIM)
        self.gear_down = False
        self.trim_ok = False
        self.trim: dict[str, float] = {}
        self._reusable = False  # the FDM may be re-initialised by `_recondition` (else: load a new one)
        self._reconditioner: Optional[Reconditioner] = None

    def _load(self) -> None:
        """A fresh FDM with the F-16 loaded, and cached property nodes for fast reads and writes."""
        self.fdm = fdm = new_fdm(FDM_DT_S)
        pm = fdm.get_property_manager()

        def node(name: str):  # noqa: ANN202 - jsbsim's node type
            n = pm.get_node(name, False)
            if n is None:
                raise JetxError(f"JSBSim F-16 model has no property {name!r} (unsupported jsbsim version?)")
            return n

        self._read = [node(n) for n in _READ]
        self._state_nodes = [node(n) for n in _STATE_READ]
        self._vd = node("velocities/v-down-fps")
        self._h = node("position/h-agl-ft")
        self._elev = node("fcs/elevator-cmd-norm")
        self._ail = node("fcs/aileron-cmd-norm")
        self._rud = node("fcs/rudder-cmd-norm")
        self._thr = node("fcs/throttle-cmd-norm")
        # JSBSim names gear legs gear/unit[i] and structure contact points contact/unit[i].
        self._wow = [node(f"gear/unit[{i}]/WOW") for i in range(_N_GEAR)] + [
            node(f"contact/unit[{i}]/WOW") for i in range(_N_GEAR, _N_CONTACTS)
        ]
        self._reconditioner = Reconditioner.prepare(pm) if reuse_supported() else None
        self._reusable = self._reconditioner is not None

    def _recondition(self) -> bool:
        """Put the used FDM back into the state a freshly loaded one starts a flight from
        (`jetx.trainer.flight.recondition`); True when it did, False when a new FDM has to be loaded."""
        return self._reconditioner is not None and self._reconditioner.run(self.fdm)

    # ------------------------------------------------------------------------------------------------
    def reset(self, ic: InitialCondition) -> np.ndarray:
        """Start a new flight at `ic`, trimmed; returns the [19] EJ state (also `self.state`).

        The trim (angle of attack, pitch trim, throttle) for (height, airspeed, flight path, gear) is
        interpolated from `trim_point`s of JSBSim's own trimmer on a grid (`TRIM_GRID`), then set
        directly on the (new or reconditioned) FDM, with actuators and engine settled as the trimmer
        leaves them.
        A trimmer run costs ~4 ms (as much as 3-4 decision steps); the table costs it once per grid node
        per process, and the interpolated trim leaves a residual acceleration of ~0.02 m/s^2.
        """
        trim = interpolated_trim(ic.height, ic.airspeed, ic.gamma, ic.gear_down)
        if not (self.fdm is not None and self._reusable and self._recondition()):
            self._load()
        self.trim_ok = trim is not None
        alpha, pitch_trim, throttle = trim if trim is not None else (0.0, 0.0, 0.5)
        self.trim = {"alpha_rad": alpha, "pitch_trim_cmd": pitch_trim, "throttle_cmd": throttle}
        self._initialise(
            ic.x, ic.y, ic.height, ic.airspeed, ic.heading, ic.gamma + ic.gamma_offset, ic.roll, alpha,
            ic.gear_down, pitch_trim, throttle,
        )
        self.state = self._read_state()
        return self.state

    def _initialise(
        self, x: float, y: float, height: float, airspeed: float, heading: float, gamma: float, roll: float,
        alpha: float, gear_down: bool, pitch_trim: float, throttle: float,
    ) -> None:
        """Reset every JSBSim model and place the jet; actuators and engine settled on the given controls."""
        fdm = self.fdm
        lat, lon = local_to_latlon(x, y, height)
        fdm["ic/lat-geod-rad"] = lat
        fdm["ic/long-gc-rad"] = lon
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/h-agl-ft"] = height / FT
        # JSBSim's IC solver keeps some quantities fixed when another is set (setting alpha keeps the
        # velocity vector, setting an Euler angle keeps the body velocity, setting gamma keeps alpha and
        # the bank), so the result of each assignment depends on the ones before it. This order ends with
        # every one of them as given whatever the previous episode left, and the second pass makes that
        # independent of the starting IC (tests/trainer/flight/test_sim.py: a reused jet equals a fresh one bitwise).
        for _ in range(2):
            fdm["ic/vt-fps"] = airspeed / FT
            fdm["ic/alpha-rad"] = alpha
            fdm["ic/beta-rad"] = 0.0
            fdm["ic/psi-true-rad"] = heading
            fdm["ic/phi-rad"] = roll
            fdm["ic/gamma-rad"] = gamma
        gear = 1.0 if gear_down else 0.0
        fdm["gear/gear-cmd-norm"] = gear
        # Every model (FCS filters and PID states, actuators, engine, tanks, gear) back to its initial
        # state, so a reused EgoJet flies exactly as a fresh one.
        fdm.reset_to_initial_conditions(0)
        fdm["gear/gear-pos-norm"] = gear
        fdm["propulsion/set-running"] = -1
        for nd in (self._elev, self._ail, self._rud):
            nd.set_double_value(0.0)
        fdm["fcs/pitch-trim-cmd-norm"] = pitch_trim
        self._thr.set_double_value(throttle)
        self.gear_down = gear_down
        # What JSBSim's trimmer does after converging: with the FCS in trim mode, actuators jump to their
        # commands; the engine is spooled to steady state at the throttle.
        fdm.set_trim_status(True)
        fdm.run_ic()
        fdm.get_propulsion().get_steady_state()
        fdm.run_ic()
        fdm.set_trim_status(False)

    def trim_point(self, height: float, airspeed: float, gamma: float, gear_down: bool) -> Optional[tuple[float, float, float]]:
        """JSBSim's longitudinal trim for wings-level flight: (alpha rad, pitch trim cmd, throttle cmd).

        Steady flight at `height` m, true `airspeed` m/s on flight path `gamma` rad; None if the
        trimmer fails (e.g. a descent too steep for idle thrust). Leaves the jet in that trimmed state.
        Deterministic: call it on a freshly loaded jet (`trim_point` of the module does).
        """
        self._initialise(0.0, 0.0, height, airspeed, 0.0, gamma, 0.0, 0.0, gear_down, 0.0, 0.0)
        fdm = self.fdm
        self._reusable = False  # the trimmer leaves state behind that `_recondition` does not cover
        with trimmer_messages_demoted():  # a failed trim is reported by the None below
            try:
                fdm.do_trim(0)  # longitudinal: alpha, throttle and pitch trim for steady flight on gamma
            except RuntimeError:
                return None
        return fdm["aero/alpha-rad"], fdm["fcs/pitch-trim-cmd-norm"], fdm["fcs/throttle-cmd-norm"]

    # ------------------------------------------------------------------------------------------------
    def apply(self, action: np.ndarray) -> None:
        """Set the pilot inputs for the next step from a checked action [4] (see the mapping table)."""
        pitch, roll, yaw, thrust = (float(v) for v in action)
        self._elev.set_double_value(-pitch if pitch >= 0.0 else -0.44 * pitch)
        self._ail.set_double_value(roll)
        self._rud.set_double_value(-yaw)
        self._thr.set_double_value(0.5 * (thrust + 1.0))

    def step(self, action: object) -> EJStep:
        """Hold `action` (4 demands in [-1, 1]) for one 1 s step; JetxError for a bad action."""
        return self.step_checked(check_action(action))

    def step_checked(self, a: np.ndarray) -> EJStep:
        """`step` for an action already returned by `check_action` (skips the check)."""
        if self.fdm is None:
            raise JetxError("reset() the ego jet before stepping it")
        self.apply(a)
        prev = self.state
        run = self.fdm.run
        z, vz = float(prev[2]), float(prev[5])
        frames = FRAMES_PER_STEP
        touched: Optional[str] = None
        if z - max(0.0, -vz) * STEP_S - 0.5 * 100.0 * STEP_S**2 > _GROUND_WATCH_MARGIN_M:
            for _ in range(FRAMES_PER_STEP):
                run()
        else:
            frames, touched = self._run_watching_ground()
        state = self._read_state()
        event = touched
        on_ground = bool(self._read[18].get_double_value())
        if not np.all(np.isfinite(state)):
            # Keep the last finite state: no NaN may reach a feature.
            state = prev.copy()
            event = "diverged"
            self._reusable = False  # non-finite values may linger in state no reset touches
        elif event is None:
            event = self._envelope_event(on_ground)
        self.state = state
        return EJStep(state=state, event=event, frames=frames, on_ground=on_ground)

    # ------------------------------------------------------------------------------------------------
    def _contact(self) -> Optional[str]:
        """Ground-contact event at the current frame, if any."""
        wow = self._wow
        if self.gear_down:
            for i in range(_N_GEAR, _N_CONTACTS):
                if wow[i].get_double_value():
                    return "ground_contact"
            return None
        for i in range(_N_CONTACTS):
            if wow[i].get_double_value():
                return "ground_contact"
        if self._h.get_double_value() * FT < MIN_CG_AGL_GEAR_UP_M:
            return "ground_contact"
        return None

    def _run_watching_ground(self) -> tuple[int, Optional[str]]:
        """Run one step frame by frame, stopping at the first ground-contact event.

        Contact points are only read while the CG is within `_CONTACT_CHECK_AGL_M` of the ground (no
        part of the airframe is further than ~8 m from the CG), so a low pass costs one read per frame.
        """
        run = self.fdm.run
        wow = self._wow
        h = self._h
        vd = self._vd
        was_on_gear = any(wow[i].get_double_value() for i in range(_N_GEAR))
        near = h.get_double_value() * FT < _CONTACT_CHECK_AGL_M
        sink_fps = 0.0
        for frame in range(1, FRAMES_PER_STEP + 1):
            if near:
                sink_fps = vd.get_double_value()  # before the frame: the speed the gear meets the ground
            run()
            near = h.get_double_value() * FT < _CONTACT_CHECK_AGL_M
            if not near:
                continue
            event = self._contact()
            if event is None and self.gear_down and not was_on_gear:
                if any(wow[i].get_double_value() for i in range(_N_GEAR)):
                    was_on_gear = True
                    if sink_fps * FT > HARD_LANDING_SINK_MPS:
                        event = "hard_landing"
            if event is not None:
                return frame, event
        return FRAMES_PER_STEP, None

    def _envelope_event(self, on_ground: bool) -> Optional[str]:
        """'overspeed' or 'departed' if the jet has left the flight envelope, else None."""
        r = self._read
        vc_kts, mach = r[13].get_double_value(), r[14].get_double_value()
        alpha, beta, vt = r[15].get_double_value(), r[16].get_double_value(), r[17].get_double_value() * FT
        if vc_kts > MAX_CAS_KTS or mach > MAX_MACH:
            return "overspeed"
        if on_ground:
            return None  # rolling out after a landing: alpha/beta/speed limits are for flight
        if not (ALPHA_RANGE_RAD[0] <= alpha <= ALPHA_RANGE_RAD[1]) or abs(beta) > MAX_ABS_BETA_RAD:
            return "departed"
        if vt < MIN_AIRSPEED_MPS:
            return "departed"
        return None

    def _read_state(self) -> np.ndarray:
        """The [19] EJ state at the FDM's current frame."""
        (lat, lon, h_ft, ve, vn, vd, p, q, r, phi, theta, psi, thrust_lbf, udot, vdot, wdot, u, v, w) = (
            n.get_double_value() for n in self._state_nodes
        )
        h = h_ft * FT
        x, y = latlon_to_local(lat, lon, h)
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cps, sps = math.cos(psi), math.sin(psi)
        # Body axes in ENU (rows of the body->NED matrix, reordered east, north, up).
        fx, fy, fz = cth * sps, cth * cps, sth  # forward (body x)
        rx, ry, rz = sph * sth * sps + cph * cps, sph * sth * cps - cph * sps, -sph * cth  # right (body y)
        ux, uy, uz = sph * cps - cph * sth * sps, -(cph * sth * cps + sph * sps), cph * cth  # up (-body z)
        # Kinematic acceleration in body axes: d(v_body)/dt + omega x v_body (JSBSim's udot etc. are the
        # body-frame derivatives, p q r the body rates relative to the Earth), then rotated into ENU.
        ab_x = udot + q * w - r * v
        ab_y = vdot + r * u - p * w
        ab_z = wdot + p * v - q * u  # body z is down = -up
        acc_x = (ab_x * fx + ab_y * rx - ab_z * ux) * FT
        acc_y = (ab_x * fy + ab_y * ry - ab_z * uy) * FT
        acc_z = (ab_x * fz + ab_y * rz - ab_z * uz) * FT
        return np.array(
            [x, y, h, ve * FT, vn * FT, -vd * FT, acc_x, acc_y, acc_z, p, q, r, fx, fy, fz, ux, uy, uz,
             thrust_lbf * LBF],
            dtype=np.float64,
        )


# Trim table: grid spacing of (height m, airspeed m/s, flight path rad) per gear position. The trim
# variables are smooth in all three (alpha ~ 1 / (rho V^2)); at this spacing multilinear interpolation
# is within ~1e-4 rad of alpha and ~1e-3 of the throttle of a direct trim (tests/trainer/flight/test_sim.py).
TRIM_GRID: dict[bool, tuple[float, float, float]] = {
    False: (500.0, 10.0, math.radians(1.5)),  # gear up: cruise, 1-4 km, 180-260 m/s
    True: (50.0, 5.0, math.radians(1.5)),  # gear down: approach, 50-200 m, 85-105 m/s
}
_TRIM_CACHE: dict[tuple[bool, int, int, int], Optional[tuple[float, float, float]]] = {}


def trim_point(height: float, airspeed: float, gamma: float, gear_down: bool) -> Optional[tuple[float, float, float]]:
    """JSBSim's trim (alpha rad, pitch trim cmd, throttle cmd) for steady wings-level flight, or None.

    Runs the trimmer on a freshly loaded F-16, so the result depends on the arguments only.
    """
    jet = EgoJet()
    jet._load()
    return jet.trim_point(height, airspeed, gamma, gear_down)


def interpolated_trim(height: float, airspeed: float, gamma: float, gear_down: bool) -> Optional[tuple[float, float, float]]:
    """(alpha, pitch trim, throttle) interpolated from trimmer runs at the surrounding TRIM_GRID nodes.

    Nodes are trimmed on demand (`trim_point`, on a fresh FDM each) and cached for the process, so the
    result depends only on the arguments, never on which nodes were cached before. Nodes whose trim
    fails are left out (weights renormalised); None if all fail.
    """
    steps = TRIM_GRID[bool(gear_down)]
    axes = []
    for value, step in zip((height, airspeed, gamma), steps):
        i0 = math.floor(value / step)
        w = value / step - i0
        axes.append([(i0, 1.0 - w)] + ([(i0 + 1, w)] if w > 0.0 else []))
    total = 0.0
    acc = [0.0, 0.0, 0.0]
    for ih, wh in axes[0]:
        for iv, wv in axes[1]:
            for ig, wg in axes[2]:
                key = (bool(gear_down), ih, iv, ig)
                if key not in _TRIM_CACHE:
                    _TRIM_CACHE[key] = trim_point(ih * steps[0], iv * steps[1], ig * steps[2], bool(gear_down))
                node = _TRIM_CACHE[key]
                w = wh * wv * wg
                if node is None or w == 0.0:
                    continue
                total += w
                for k in range(3):
                    acc[k] += w * node[k]
    if total == 0.0:
        return None
    return acc[0] / total, acc[1] / total, acc[2] / total


def prefill_trim_table(
    heights: tuple[float, float], airspeeds: tuple[float, float], gammas: tuple[float, float], gear_down: bool
) -> int:
    """Trim every TRIM_GRID node that starts in these ranges can use; returns how many nodes that is.

    Optional: nodes are otherwise trimmed on first use (a few ms each). Long runs and benchmarks call it
    once so that no episode pays for trimming.
    """
    steps = TRIM_GRID[bool(gear_down)]
    spans = [range(math.floor(lo / st), math.ceil(hi / st) + 1) for (lo, hi), st in zip((heights, airspeeds, gammas), steps)]
    n = 0
    for ih in spans[0]:
        for iv in spans[1]:
            for ig in spans[2]:
                key = (bool(gear_down), ih, iv, ig)
                if key not in _TRIM_CACHE:
                    _TRIM_CACHE[key] = trim_point(ih * steps[0], iv * steps[1], ig * steps[2], bool(gear_down))
                n += 1
    return n
