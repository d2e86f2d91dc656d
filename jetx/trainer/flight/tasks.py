"""The paper's three set-piece tasks on JSBSim's F-16: initial conditions, reference jet, termination.

Paper section "Aircraft Handling Environment, Tasks and Oracles". The ego jet (EJ) is the JSBSim F-16 of
jetx.trainer.flight.sim; the reference jet (RJ) is part of the environment and is simulated here. Lengths below
are metres; the oracle unit LENGTH_UNIT_M (15 m) sets the scale (Chase separation 20 u = 300 m, safe
altitude 50 u = 750 m, Land lateral limit 10 u = 150 m). All initial conditions are drawn from the
`numpy.random.Generator` passed in, in a fixed order, so one seed gives one trajectory.

Follow (20 steps)
    EJ: trimmed straight and level at height U(2500, 4000) m, true airspeed U(200, 250) m/s, heading
    U(0, 2 pi), at the local origin. RJ: straight, level, constant velocity, heading exactly opposite to
    EJ's initial velocity, speed U(0.85, 1.0) x EJ's, height EJ's + U(-150, 150) m, starting U(1000, 3000)
    m ahead along EJ's track and U(1000, 2000) m to a random side. That lateral offset is about one F-16
    U-turn diameter at 5-7 g (2 V^2 / (g sqrt(n^2 - 1)) = 1.5-2.2 km at 230 m/s), so the task is a hard
    turn towards RJ's side that rolls out on RJ's path; the along-track offset varies whether EJ ends up
    ahead of or behind RJ.
Chase (20 steps)
    RJ: an erratic path from random, smoothed control inputs, flown by a kinematic point-mass model
    (`chase_reference`): bank angle, load factor and speed-rate inputs are uniform random per 1 s step,
    low-pass filtered (time constant 2.5 s). The bank follows 3x its filtered input, clipped to +-75 deg
    (<= 90 deg/s): a weave of hard turns that reverses every few seconds (median 4 reversals and 35 deg
    of heading change per episode, 10% above 70 deg). The load factor is the level-turn value
    cos(gamma)/cos(bank) plus up to +-1.5 g of random pull or push (clipped to 0.3..6 g; peaks ~4 g),
    speed stays in 170-280 m/s, flight path within +-30 deg; coordinated flight (no sideslip; attitude
    = velocity direction banked about it, zero angle of attack). A kinematic RJ is fast (no second FDM)
    and can be guaranteed to stay above the floor: its descent is limited to
    sink rate <= (height - floor) / 6 s, so it levels off exponentially and never goes below the Chase
    safe altitude (50 u = 750 m). RJ starts trimmed-level at height U(1500, 3000) m, speed U(200, 240) m/s,
    a random heading. EJ starts U(250, 400) m behind it (17-27 u, around the oracle's 20 u), offset
    U(-40, 40) m sideways and vertically, same heading, airspeed RJ's + U(-10, 10) m/s, trimmed level.
Land (25 steps)
    RJ: the ideal touchdown pose at the local origin on the runway centre line, runway along +y (north),
    height 0, wings level, nose up `LAND_RJ_PITCH_DEG` (5 deg: the attitude of the F-16 on a 3 deg glide
    at approach speed, alpha ~8 deg), not moving. EJ: gear down, heading along the runway, U(1400, 1900)
    m short of RJ (y < 0), lateral offset U(-150, 150) m (up to the oracle's 10 u limit), height
    U(50, 180) m, true airspeed U(88, 103) m/s (170-200 kts); trimmed for a steady descent straight at the
    touchdown point (flight path -atan(height / distance), at most 6 deg steep, which the F-16 can trim
    at idle-ish thrust), then perturbed: flight path U(-3, 3) deg (attitude and velocity rotated
    together) and bank U(-20, 20) deg. Glide paths of 1.5-7 deg from 1.4-1.9 km, 13-22 s away at
    constant speed: the jet must correct its bank, line up and manage its descent, but a landing is
    always within reach. The episode ends when EJ passes RJ along the runway axis (y >= 0) or after 25
    steps. Touching down on the gear (anywhere) is a landing, not a crash: the jet rolls on; the oracle
    charges the ground-contact bracket.

Termination (StepResult.end_reason, also Trajectory.end_reason)
    'time_limit' (truncated) after max_steps; 'passed_touchdown' (Land, terminated); and, from the
    simulator, 'ground_contact', 'hard_landing', 'overspeed', 'departed', 'diverged' (terminated; see
    jetx.trainer.flight.sim). A step that ends in ground contact is shorter than 1 s (the FDM stops at the frame
    of contact); RJ's state is then taken at the same time (to 0.1 s). A task's success termination is a
    function of (state, next_state) in SUCCESS_TERMINATIONS (Land: `passed_touchdown`), batched on numpy
    or torch, so the PETS planner ends imagined rollouts with the same definition the simulator uses.

Failures are absorbing (`fly_episode`)
    Every oracle reward is a penalty, so an episode cut short by a crash would collect fewer penalties
    than one flown to the limit, and the annotator would prefer crashing. `fly_episode` therefore pads a
    trajectory that ends in a failure (FAILURE_REASONS) to max_steps by repeating its final transition:
    the wreck stays where it came to rest and keeps paying the last step's reward, as an absorbing state
    of an MDP would. info['flown_steps'] keeps the number of steps actually flown. Successful early ends
    ('passed_touchdown') are not padded.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Optional

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.arrays import Array
from jetx.trainer.flight.task_names import check_task
from jetx.trainer.flight.oracles import CHASE_SAFE_ALT
from jetx.trainer.flight.policies import Policy
from jetx.trainer.flight.sim import (
    FRAMES_PER_STEP,
    EgoJet,
    InitialCondition,
    check_action,
)
from jetx.trainer.flight.reference_jet import RJ_SUBSTEPS, chase_reference, static_reference, straight_reference
from jetx.trainer.flight.trajectory import Trajectory
from jetx.trainer.flight.units import LENGTH_UNIT_M

__all__ = ["MAX_STEPS", "TaskEpisode", "StepResult", "fly_episode", "FAILURE_REASONS", "check_seed", "TASK_SETUPS",
           "SUCCESS_TERMINATIONS", "success_termination", "passed_touchdown", "runway_progress"]

MAX_STEPS: dict[str, int] = {"follow": 20, "chase": 20, "land": 25}
END_REASONS: tuple[str, ...] = (
    "time_limit", "passed_touchdown", "ground_contact", "hard_landing", "overspeed", "departed", "diverged",
)

# End reasons that are failures: the trajectory is padded to max_steps (see module docstring).
FAILURE_REASONS: frozenset[str] = frozenset(
    {"ground_contact", "hard_landing", "overspeed", "departed", "diverged"}
)

# Changing any UPPER_CASE constant below (or in .reference_jet and .sim) changes the simulated tasks and so
# makes the shipped dynamics ensembles stale: their fingerprint hashes these constants
# (jetx.trainer.pets.fingerprint.sim_fingerprint) and load_dynamics then asks for `jetx pretrain`.
_DEG = math.pi / 180.0

# --- Follow ---------------------------------------------------------------------------------------
FOLLOW_HEIGHT_M = (2500.0, 4000.0)
FOLLOW_SPEED_MPS = (200.0, 250.0)
FOLLOW_RJ_SPEED_RATIO = (0.85, 1.0)
FOLLOW_RJ_DHEIGHT_M = (-150.0, 150.0)
FOLLOW_RJ_AHEAD_M = (1000.0, 3000.0)
FOLLOW_RJ_LATERAL_M = (1000.0, 2000.0)

# --- Chase ----------------------------------------------------------------------------------------
CHASE_FLOOR_M = CHASE_SAFE_ALT * LENGTH_UNIT_M  # RJ never goes below the oracle's safe altitude
CHASE_HEIGHT_M = (1500.0, 3000.0)
CHASE_SPEED_MPS = (200.0, 240.0)
CHASE_BEHIND_M = (250.0, 400.0)
CHASE_OFFSET_M = 40.0
CHASE_DSPEED_MPS = 10.0

# --- Land -----------------------------------------------------------------------------------------
LAND_RJ_PITCH_DEG = 5.0
LAND_DISTANCE_M = (1400.0, 1900.0)
LAND_LATERAL_M = (-150.0, 150.0)
LAND_HEIGHT_M = (50.0, 180.0)
LAND_SPEED_MPS = (88.0, 103.0)
LAND_MAX_TRIM_GLIDE = 6.0 * _DEG
LAND_GAMMA_OFFSET = 3.0 * _DEG
LAND_ROLL = 20.0 * _DEG


def check_seed(seed: object) -> int:
    """`seed` if it is an int in [0, 2**32), else JetxError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise JetxError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    if not 0 <= int(seed) < 2**32:
        raise JetxError(f"seed must be in [0, 2**32) (0 to 4294967295), got {int(seed)}")
    return int(seed)


# ----------------------------------------------------------------------------------------------------
# Initial conditions per task


@dataclass
class TaskSetup:
    """A task's drawn start: EJ's initial condition, RJ's table and the drawn values worth logging."""

    ic: InitialCondition
    rj: np.ndarray  # [n_steps * RJ_SUBSTEPS + 1, 18]
    details: dict[str, float] = field(default_factory=dict)


def _setup_follow(rng: np.random.Generator) -> TaskSetup:
    n = MAX_STEPS["follow"]
    h = rng.uniform(*FOLLOW_HEIGHT_M)
    v = rng.uniform(*FOLLOW_SPEED_MPS)
    psi = rng.uniform(0.0, 2.0 * math.pi)
    v_rj = v * rng.uniform(*FOLLOW_RJ_SPEED_RATIO)
    dh = rng.uniform(*FOLLOW_RJ_DHEIGHT_M)
    ahead = rng.uniform(*FOLLOW_RJ_AHEAD_M)
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    lateral = side * rng.uniform(*FOLLOW_RJ_LATERAL_M)
    fwd = np.array([math.sin(psi), math.cos(psi), 0.0])
    right = np.array([math.cos(psi), -math.sin(psi), 0.0])
    pos0 = ahead * fwd + lateral * right + np.array([0.0, 0.0, h + dh])
    ic = InitialCondition(x=0.0, y=0.0, height=h, airspeed=v, heading=psi)
    rj = straight_reference(pos0, (psi + math.pi) % (2.0 * math.pi), v_rj, n)
    return TaskSetup(ic, rj, {"rj_speed": v_rj, "rj_ahead_m": ahead, "rj_lateral_m": lateral, "rj_dheight_m": dh})


def _setup_chase(rng: np.random.Generator) -> TaskSetup:
    n = MAX_STEPS["chase"]
    h_rj = rng.uniform(*CHASE_HEIGHT_M)
    v_rj = rng.uniform(*CHASE_SPEED_MPS)
    psi = rng.uniform(0.0, 2.0 * math.pi)
    behind = rng.uniform(*CHASE_BEHIND_M)
    lateral = rng.uniform(-CHASE_OFFSET_M, CHASE_OFFSET_M)
    dh = rng.uniform(-CHASE_OFFSET_M, CHASE_OFFSET_M)
    v = v_rj + rng.uniform(-CHASE_DSPEED_MPS, CHASE_DSPEED_MPS)
    # EJ at the origin; RJ `behind` metres ahead of it along the common heading.
    fwd = (math.sin(psi), math.cos(psi))
    right = (math.cos(psi), -math.sin(psi))
    pos0 = (behind * fwd[0] + lateral * right[0], behind * fwd[1] + lateral * right[1], h_rj)
    ic = InitialCondition(x=0.0, y=0.0, height=h_rj - dh, airspeed=v, heading=psi)
    rj = chase_reference(rng, pos0, psi, v_rj, n, CHASE_FLOOR_M)
    return TaskSetup(ic, rj, {"rj_speed": v_rj, "rj_height_m": h_rj, "behind_m": behind, "lateral_m": lateral})


def _setup_land(rng: np.random.Generator) -> TaskSetup:
    n = MAX_STEPS["land"]
    dist = rng.uniform(*LAND_DISTANCE_M)
    x0 = rng.uniform(*LAND_LATERAL_M)
    h = rng.uniform(*LAND_HEIGHT_M)
    v = rng.uniform(*LAND_SPEED_MPS)
    gamma_offset = rng.uniform(-LAND_GAMMA_OFFSET, LAND_GAMMA_OFFSET)
    roll = rng.uniform(-LAND_ROLL, LAND_ROLL)
    gamma = -min(math.atan2(h, dist), LAND_MAX_TRIM_GLIDE)
    ic = InitialCondition(
        x=x0, y=-dist, height=h, airspeed=v, heading=0.0, gamma=gamma, gear_down=True,
        gamma_offset=gamma_offset, roll=roll,
    )
    rj = static_reference((0.0, 0.0, 0.0), 0.0, LAND_RJ_PITCH_DEG * _DEG, n)
    return TaskSetup(ic, rj, {"glide_path_deg": math.degrees(math.atan2(h, dist))})


TASK_SETUPS = {"follow": _setup_follow, "chase": _setup_chase, "land": _setup_land}

# (heights m, airspeeds m/s, flight paths rad, gear down) that each task's EJ starts are trimmed over.
TRIM_RANGES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float], bool]] = {
    "follow": (FOLLOW_HEIGHT_M, FOLLOW_SPEED_MPS, (0.0, 0.0), False),
    "chase": (
        (CHASE_HEIGHT_M[0] - CHASE_OFFSET_M, CHASE_HEIGHT_M[1] + CHASE_OFFSET_M),
        (CHASE_SPEED_MPS[0] - CHASE_DSPEED_MPS, CHASE_SPEED_MPS[1] + CHASE_DSPEED_MPS),
        (0.0, 0.0),
        False,
    ),
    "land": (
        LAND_HEIGHT_M,
        LAND_SPEED_MPS,
        (-LAND_MAX_TRIM_GLIDE, -math.atan2(LAND_HEIGHT_M[0], LAND_DISTANCE_M[1])),
        True,
    ),
}


def prefill_trim_table(task: str) -> int:
    """Trim all grid nodes `task`'s starts can need (jetx.trainer.flight.sim.prefill_trim_table); node count."""
    from jetx.trainer.flight.sim import prefill_trim_table as prefill

    return prefill(*TRIM_RANGES[check_task(task)])


# ----------------------------------------------------------------------------------------------------
# Success terminations: functions of (state, next_state), numpy or batched torch


def runway_progress(state: Array) -> Array:
    """How far EJ is past RJ along the runway axis: [..., 37] -> [...], numpy or torch as given.

    (EJ - RJ) horizontal position dotted with RJ's forward axis' horizontal part: metres times the
    cosine of RJ's pitch (5 deg on Land), so its sign is exact and its size within 0.4% of metres.
    """
    return (state[..., 0] - state[..., 19]) * state[..., 31] + (state[..., 1] - state[..., 20]) * state[..., 32]


def passed_touchdown(state: Array, next_state: Array) -> Array:
    """Land's success termination: the transition ends past the touchdown point along the runway axis.

    [..., 37] x 2 -> bool [...] (numpy or torch as given). Only `next_state` decides (the episode
    ends at the first step whose state has `runway_progress` >= 0); `state` is part of the signature
    every termination shares.
    """
    return runway_progress(next_state) >= 0.0


# task -> its success termination (None: the task has none; Follow and Chase end only at the time
# limit). The simulator (`TaskEpisode.step`) and the planner's imagined rollouts
# (jetx.trainer.pets.planner.ModelObjective) both use these. Failures (ground contact, overspeed,
# departure, ...) are JSBSim events, not functions of the state, and stay absorbing (`fly_episode`).
SUCCESS_TERMINATIONS: dict[str, Optional[Callable[[Array, Array], Array]]] = {
    "follow": None,
    "chase": None,
    "land": passed_touchdown,
}


def success_termination(task: str) -> Optional[Callable[[Array, Array], Array]]:
    """The success termination of `task` as a function of (state, next_state), or None if it has none."""
    return SUCCESS_TERMINATIONS[check_task(task)]


# ----------------------------------------------------------------------------------------------------
# Episodes


@dataclass
class StepResult:
    """One decision step of a TaskEpisode.

    Attributes:
        state: [37] state after the step.
        terminated: the episode ended by an event (landing pass, crash, departure, ...).
        truncated: the episode reached its step limit.
        end_reason: None while the episode runs, else one of END_REASONS.
        info: 'frames' (FDM frames run; < 120 only at ground contact), 'on_ground' (gear on the ground).
    """

    state: np.ndarray
    terminated: bool
    truncated: bool
    end_reason: Optional[str]
    info: dict[str, Any]


class TaskEpisode:
    """One episode of a task: EJ on JSBSim, RJ per task, termination rules (module docstring).

    Args:
        task: 'follow', 'chase' or 'land'.
        rng: the only source of the initial conditions (and of Chase's RJ inputs).
        jet: the EgoJet to fly (a new one if None); `EgoJet.reset` re-initialises its JSBSim FDM
            exactly, so passing a used one in keeps the loaded model, never any state of an earlier
            flight (the episode is bit for bit the one a new jet would fly).
        initial_condition: start EJ here instead of the task's random start (scripted scenarios and
            tests); RJ and the rest of the task are still drawn from `rng` as usual.
    """

    def __init__(
        self,
        task: str,
        rng: np.random.Generator,
        jet: Optional[EgoJet] = None,
        initial_condition: Optional[InitialCondition] = None,
    ) -> None:
        self.task = check_task(task)
        if not isinstance(rng, np.random.Generator):
            raise JetxError(f"TaskEpisode needs a numpy.random.Generator, got {type(rng).__name__}")
        self.max_steps = MAX_STEPS[task]
        setup = TASK_SETUPS[task](rng)
        if initial_condition is not None:
            setup.ic = initial_condition
            setup.details = {}  # they described the random start that was replaced
        self.jet = jet if jet is not None else EgoJet()
        ej = self.jet.reset(setup.ic)
        self._rj = setup.rj
        self.t = 0
        self.state = np.concatenate([ej, self._rj[0]])
        self.done = False
        self.end_reason: Optional[str] = None
        self.info: dict[str, Any] = {
            "initial_conditions": {**{f.name: getattr(setup.ic, f.name) for f in fields(setup.ic)}, **setup.details},
            "trim_ok": self.jet.trim_ok,
        }

    @property
    def rj_table(self) -> np.ndarray:
        """RJ states every 0.1 s over the whole episode, [max_steps * 10 + 1, 18] (read-only view)."""
        v = self._rj.view()
        v.flags.writeable = False
        return v

    def step(self, action: object) -> StepResult:
        """Fly one 1 s step with `action` ([4] in [-1, 1]); JetxError for a bad action or a finished episode."""
        if self.done:
            raise JetxError(f"the {self.task} episode has ended ({self.end_reason}); start a new one")
        res = self.jet.step_checked(check_action(action))
        # RJ at the same time as EJ (a step cut short by ground contact ends early).
        sub = self.t * RJ_SUBSTEPS + int(round(res.frames / FRAMES_PER_STEP * RJ_SUBSTEPS))
        self.t += 1
        state = np.concatenate([res.state, self._rj[sub]])
        reason = res.event
        success = SUCCESS_TERMINATIONS[self.task]
        if reason is None and success is not None and success(self.state, state):
            reason = success.__name__  # the end reason is the termination's name ('passed_touchdown')
        terminated = reason is not None
        truncated = not terminated and self.t >= self.max_steps
        if truncated:
            reason = "time_limit"
        self.state = state
        if terminated or truncated:
            self.done = True
            self.end_reason = reason
        return StepResult(
            state=state, terminated=terminated, truncated=truncated, end_reason=reason,
            info={"frames": res.frames, "on_ground": res.on_ground},
        )


def fly_episode(task: str, policy: Policy, seed: int) -> Trajectory:
    """Fly one episode of `task` with `policy` from the initial conditions of `seed`.

    The initial conditions come from ``numpy.random.default_rng(seed)``; the policy brings its own
    generator (see jetx.trainer.flight.policies.policy_rng). Features and oracle rewards are filled in.

    Raises:
        JetxError: unknown task, seed outside [0, 2**32), or the policy returned a bad action.
    """
    task = check_task(task)
    seed = check_seed(seed)
    rng = np.random.default_rng(seed)
    jet = _borrow_jet()
    try:
        return _fly(TaskEpisode(task, rng, jet=jet), task, policy, seed)
    finally:
        _return_jet(jet)


# Loaded F-16s kept for `fly_episode`, per thread: re-initialising one is exact (jetx.trainer.flight.sim.EgoJet)
# and ~20x cheaper than loading a new FDM. A jet is lent for one episode at a time, so nested or
# concurrent episodes each get their own.
_JETS = threading.local()
_MAX_SPARE_JETS = 2


def _borrow_jet() -> EgoJet:
    spare = getattr(_JETS, "spare", None)
    return spare.pop() if spare else EgoJet()


def _return_jet(jet: EgoJet) -> None:
    spare = getattr(_JETS, "spare", None)
    if spare is None:
        spare = _JETS.spare = []
    if len(spare) < _MAX_SPARE_JETS:
        spare.append(jet)


def _fly(ep: TaskEpisode, task: str, policy: Policy, seed: int) -> Trajectory:
    """`fly_episode` on a started episode."""
    from jetx.trainer.flight.features import features
    from jetx.trainer.flight.oracles import reward

    policy.reset()
    states = [ep.state]
    actions: list[np.ndarray] = []
    frames: list[int] = []
    while not ep.done:
        a = check_action(policy.act(ep.state.copy()))
        res = ep.step(a)  # checks again (cheap); kept so TaskEpisode.step stays safe on its own
        actions.append(a)
        states.append(res.state)
        frames.append(res.info["frames"])
    S = np.stack(states)
    A = np.stack(actions)
    F = np.asarray(features(S[:-1], S[1:]), dtype=np.float64)
    R = np.asarray(reward(task, F), dtype=np.float64)
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(F))):  # the simulator guarantees it; check anyway
        raise RuntimeError(f"non-finite state or feature in a {task} episode (seed {seed}): a jetx bug")
    info = dict(ep.info)
    info["policy"] = getattr(policy, "name", type(policy).__name__)
    info["frames"] = frames
    info["flown_steps"] = int(A.shape[0])
    pad = ep.max_steps - A.shape[0] if ep.end_reason in FAILURE_REASONS else 0
    if pad > 0:  # absorbing failure: the final transition repeats until the time limit
        S = np.concatenate([S, np.repeat(S[-1:], pad, axis=0)])
        A = np.concatenate([A, np.zeros((pad, A.shape[1]))])
        F = np.concatenate([F, np.repeat(F[-1:], pad, axis=0)])
        R = np.concatenate([R, np.repeat(R[-1:], pad)])
    return Trajectory(
        task=task, states=S, actions=A, features=F, oracle_rewards=R, seed=seed, end_reason=ep.end_reason or "",
        info=info,
    )

