"""The paper's oracle rewards (Follow, Chase, Land) and the B-Pref style simulated preference teacher.

Rewards, exactly as printed in the paper's section "Aircraft Handling Environment, Tasks and Oracles"
(``[.]`` is an Iverson bracket, 1 when the condition holds):

    R_follow = -(dist + 0.05 closing_speed + 10 up_error)
    R_chase  = -(|dist - 20| + 10 los_error + 5 abs_roll + 100 [alt < 50])
    R_land   = -(0.05 abs_lr_offset + 0.05 alt + hdg_error + abs_roll + 0.5 pitch_error
                 + 0.25 (yaw_rate + roll_rate + pitch_rate) + 0.1 g_force + 0.025 thrust
                 + 0.05 delta_thrust + [delta_dist_hor > 0] + 2 [delta_alt > 0]
                 + [abs_lr_offset > 10] + 10 [alt < 0.6])

``delta_alt`` is not one of the 30 features; it is read as ``delta_alt_error``, which equals it in Land
because RJ (the touchdown pose) never moves. Features and their units: `jetx.trainer.flight.features`.

Length unit: LENGTH_UNIT_M = 15 m
---------------------------------
The paper's constants are in its simulator's length unit, in which a jet moved about 14 units per 1 s
step. JSBSim's F-16 at 450 kts (231 m/s) covers 231 m per step, so one paper unit is 15-17 m for this
jet; 15 m is also one F-16 fuselage length (15.03 m), so distances read as "jet lengths". With it:

* Chase separation 20 -> 300 m (about 1,000 ft, a typical fighting-wing / trail distance);
* Chase safe altitude 50 -> 750 m (about 2,500 ft, a plausible hard deck for aggressive flying);
* Land ground contact [alt < 0.6] -> CG below 9 m, about one wingspan (9.1 m). The F-16's CG sits about
  1.7 m above the runway on its gear (f16.xml: gear contact z = -72 in, CG z = -5 in), so this bracket
  fires slightly before actual wheel contact, i.e. it penalises being on or just above the ground
  before passing the touchdown point, as intended;
* Land lateral limit [abs_lr_offset > 10] -> 150 m off the centre line, three runway widths (45 m):
  clearly off the approach corridor;
* speeds: 450 kts = 15.4 u/s against the paper's ~14, so closing_speed (0.05 weight in Follow) and the
  Land altitude terms keep the relative sizes the paper tuned.

Thrust unit: kN
---------------
The F-16's F100-PW-229 gives about 79 kN at military power and 129 kN with full afterburner (JSBSim:
17,800 / 29,000 lbf); approach thrust is some 20-40 kN. With thrust in kN, 0.025 thrust is 0.5-1.0 per
step on approach, 2 at military and 3.2 in full afterburner, and 0.05 delta_thrust is 1 for a 20 kN
throttle change: the same order as the other Land terms (0.05 alt is 1-2 per step from 300-600 m,
hdg/roll/pitch errors a fraction of a radian, brackets 1-10). In newtons the thrust terms would be
~1000 per step and swamp everything; as a 0-1 throttle fraction they would vanish.

Preference teacher (B-Pref's simulated teacher, Lee et al. 2021)
------------------------------------------------------------------
`PreferenceOracle` labels a pair of trajectories from their oracle returns:

1. myopia: each return is the discounted sum  sum_t gamma^(T-1-t) r_t  (the latest step weighs 1);
2. rationality: beta = 0 picks the higher discounted return (exact ties uniformly at random);
   beta > 0 samples from the Bradley-Terry model with *temperature* beta, as the paper writes it:
   P(a > b) = 1 / (1 + exp((G_b - G_a) / beta)) (B-Pref's beta is the inverse, a rationality);
3. mistakes: the label is flipped with probability epsilon;
4. optional 'equal' labels: if |G_a - G_b| < equal_threshold on the *undiscounted* returns (as in
   B-Pref), the answer is 0.5 regardless of 2-3.

B-Pref's "skip" threshold is not implemented (the paper's experiments never skip).
"""

from __future__ import annotations

import math

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.task_names import TASKS, check_task
from jetx.trainer.arrays import Array, as_float, cast
from jetx.trainer.flight.features import FEATURE_INDEX, N_FEATURES
from jetx.trainer.flight.trajectory import Trajectory
from jetx.trainer.flight.units import LENGTH_UNIT_M, THRUST_UNIT_N


# Constants of the oracles, in oracle units (see the module docstring for their metric meaning).
CHASE_SEPARATION = 20.0
CHASE_SAFE_ALT = 50.0
LAND_GROUND_CONTACT_ALT = 0.6
LAND_MAX_LR_OFFSET = 10.0

# Features each oracle reads (what the explanation tools show beside a learnt tree).
ORACLE_FEATURES: dict[str, list[str]] = {
    "follow": ["dist", "closing_speed", "up_error"],
    "chase": ["dist", "los_error", "abs_roll", "alt"],
    "land": [
        "abs_lr_offset", "alt", "hdg_error", "abs_roll", "pitch_error", "yaw_rate", "roll_rate",
        "pitch_rate", "g_force", "thrust", "delta_thrust", "delta_dist_hor", "delta_alt_error",
    ],
}


def _reward_follow(x: Array) -> Array:
    f = FEATURE_INDEX
    return -(x[..., f["dist"]] + 0.05 * x[..., f["closing_speed"]] + 10.0 * x[..., f["up_error"]])


def _reward_chase(x: Array) -> Array:
    f = FEATURE_INDEX
    alt = x[..., f["alt"]]
    return -(
        abs(x[..., f["dist"]] - CHASE_SEPARATION)
        + 10.0 * x[..., f["los_error"]]
        + 5.0 * x[..., f["abs_roll"]]
        + 100.0 * cast(alt < CHASE_SAFE_ALT, alt)
    )


def _reward_land(x: Array) -> Array:
    f = FEATURE_INDEX
    lr, alt = x[..., f["abs_lr_offset"]], x[..., f["alt"]]
    continuous = (
        0.05 * lr
        + 0.05 * alt
        + x[..., f["hdg_error"]]
        + x[..., f["abs_roll"]]
        + 0.5 * x[..., f["pitch_error"]]
        + 0.25 * (x[..., f["yaw_rate"]] + x[..., f["roll_rate"]] + x[..., f["pitch_rate"]])
        + 0.1 * x[..., f["g_force"]]
        + 0.025 * x[..., f["thrust"]]
        + 0.05 * x[..., f["delta_thrust"]]
    )
    brackets = (
        cast(x[..., f["delta_dist_hor"]] > 0, alt)
        + 2.0 * cast(x[..., f["delta_alt_error"]] > 0, alt)
        + cast(lr > LAND_MAX_LR_OFFSET, alt)
        + 10.0 * cast(alt < LAND_GROUND_CONTACT_ALT, alt)
    )
    return -(continuous + brackets)


_REWARDS = {"follow": _reward_follow, "chase": _reward_chase, "land": _reward_land}


def reward(task: str, feats: Array) -> Array:
    """The task oracle's reward of each transition.

    Args:
        task: 'follow', 'chase' or 'land'.
        feats: [..., 30] features in FEATURE_NAMES order and units (numpy or torch).

    Returns:
        [...] rewards (higher is better; all three oracles are <= 0 up to Follow's closing term), the
        same kind, dtype and device as `feats`; torch stays in torch and is differentiable almost
        everywhere (the brackets have zero gradient).
    """
    fn = _REWARDS[check_task(task)]
    x = as_float(feats)
    if x.shape[-1:] != (N_FEATURES,):
        raise JetxError(f"oracle reward needs {N_FEATURES} features on the last axis, got shape {tuple(x.shape)}")
    return fn(x)


# ----------------------------------------------------------------------------------------------------
# Preference teacher


def discounted_return(rewards: np.ndarray, gamma: float) -> float:
    """sum_t gamma^(T-1-t) r_t over a [T] reward sequence: the last step weighs 1, earlier ones less."""
    r = np.asarray(rewards, dtype=np.float64)
    if gamma == 1.0:
        return float(r.sum())
    weights = np.power(float(gamma), np.arange(r.shape[0] - 1, -1, -1, dtype=np.float64))
    return float(weights @ r)


def preference_probability(ret_a: Array, ret_b: Array, beta: float) -> np.ndarray:
    """P(a preferred to b) for returns `ret_a`, `ret_b` (broadcast), before mistakes and 'equal' labels.

    beta > 0: Bradley-Terry with temperature beta, 1 / (1 + exp((ret_b - ret_a) / beta)).
    beta = 0: 1 where ret_a > ret_b, 0 where ret_a < ret_b, 0.5 on exact ties (the random tie-break).
    """
    if beta < 0 or not math.isfinite(beta):
        raise JetxError(f"preference temperature beta must be finite and >= 0, got {beta}")
    diff = np.asarray(ret_a, dtype=np.float64) - np.asarray(ret_b, dtype=np.float64)
    if beta == 0:
        return 0.5 * (1.0 + np.sign(diff))
    return 0.5 * (1.0 + np.tanh(diff / (2.0 * beta)))  # = sigmoid(diff / beta), overflow-free


def expected_error_rate(ret_a: Array, ret_b: Array, beta: float, epsilon: float = 0.0) -> float:
    """Expected share of labels that prefer the lower-return trajectory, over pairs of unequal return.

    With q = min(p, 1 - p) the Bradley-Terry chance of picking the worse one, a mistake flip with
    probability epsilon makes it q (1 - epsilon) + (1 - q) epsilon. Returns nan if all pairs tie.
    """
    diff = np.asarray(ret_a, dtype=np.float64) - np.asarray(ret_b, dtype=np.float64)
    diff = np.abs(diff[diff != 0])
    if diff.size == 0:
        return float("nan")
    q = 1.0 - preference_probability(diff, 0.0, beta)
    return float(np.mean(q * (1.0 - epsilon) + (1.0 - q) * epsilon))


def calibrate_beta(ret_a: Array, ret_b: Array, target_error: float, epsilon: float = 0.0) -> float:
    """The temperature beta whose expected error rate on these return pairs is `target_error`.

    The error rate grows monotonically from epsilon (beta = 0) towards 0.5 (beta -> inf), so a
    bisection on log(beta) finds it (to a relative precision of 1e-9). Raises JetxError if the target
    is outside (epsilon, 0.5) or every pair ties.
    """
    diff = np.abs(np.asarray(ret_a, dtype=np.float64) - np.asarray(ret_b, dtype=np.float64))
    diff = diff[diff != 0]
    if diff.size == 0:
        raise JetxError("cannot calibrate beta: every pair of returns is tied")
    if not epsilon < target_error < 0.5:
        raise JetxError(f"target error rate must lie in ({epsilon:g}, 0.5), got {target_error}")
    centre = math.log(float(np.median(diff)))
    lo, hi = centre - 40.0, centre + 40.0  # beta from e^-40 to e^40 times the typical gap
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        if expected_error_rate(diff, 0.0, math.exp(mid), epsilon) < target_error:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


class PreferenceOracle:
    """A simulated teacher comparing two trajectories of one task by its oracle reward (B-Pref).

    Satisfies `jetx.trainer.loop.annotators.Annotator`.

    Args:
        task: 'follow', 'chase' or 'land'; trajectories of another task are refused.
        beta: Bradley-Terry temperature in return units (0: deterministic, higher return wins).
        gamma: myopic discount in (0, 1]; step t of T weighs gamma^(T-1-t).
        epsilon: probability of flipping the label (a mistake), in [0, 1].
        equal_threshold: if given, |undiscounted return difference| below it gives 0.5 ('equal').
    """

    def __init__(self, task: str, beta: float = 0.0, gamma: float = 1.0, epsilon: float = 0.0,
                 equal_threshold: float | None = None) -> None:
        self.task = check_task(task)
        if not (math.isfinite(beta) and beta >= 0):
            raise JetxError(f"oracle beta must be finite and >= 0, got {beta}")
        if not 0.0 < gamma <= 1.0:
            raise JetxError(f"oracle gamma must lie in (0, 1], got {gamma}")
        if not 0.0 <= epsilon <= 1.0:
            raise JetxError(f"oracle epsilon must lie in [0, 1], got {epsilon}")
        if equal_threshold is not None and not (math.isfinite(equal_threshold) and equal_threshold >= 0):
            raise JetxError(f"oracle equal_threshold must be finite and >= 0, got {equal_threshold}")
        self.beta, self.gamma, self.epsilon = float(beta), float(gamma), float(epsilon)
        self.equal_threshold = None if equal_threshold is None else float(equal_threshold)
        params = []
        if self.beta:
            params.append(f"beta={self.beta:g}")
        if self.gamma != 1.0:
            params.append(f"gamma={self.gamma:g}")
        if self.epsilon:
            params.append(f"epsilon={self.epsilon:g}")
        if self.equal_threshold is not None:
            params.append(f"equal={self.equal_threshold:g}")
        self.name = f"oracle-{self.task}" + (f"({','.join(params)})" if params else "")

    def rewards(self, traj: Trajectory) -> np.ndarray:
        """[T] oracle rewards of a trajectory, recomputed from its features."""
        if traj.task != self.task:
            raise JetxError(f"the {self.task} oracle cannot judge a {traj.task!r} trajectory")
        feats = np.asarray(traj.features, dtype=np.float64)
        if feats.ndim != 2 or feats.shape[1] != N_FEATURES:
            raise JetxError(f"trajectory features must be [T, {N_FEATURES}], got shape {feats.shape}")
        return reward(self.task, feats)

    def compare(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> float:
        """p = P(a preferred to b) as one sampled label: 1.0 (a), 0.0 (b) or 0.5 ('equal')."""
        ra, rb = self.rewards(a), self.rewards(b)
        if self.equal_threshold is not None and abs(float(ra.sum()) - float(rb.sum())) < self.equal_threshold:
            return 0.5
        ga, gb = discounted_return(ra, self.gamma), discounted_return(rb, self.gamma)
        if self.beta == 0.0:
            label = 1.0 if ga > gb else 0.0 if ga < gb else float(rng.random() < 0.5)
        else:
            label = float(rng.random() < float(preference_probability(ga, gb, self.beta)))
        if self.epsilon > 0.0 and rng.random() < self.epsilon:
            label = 1.0 - label
        return label

    def __repr__(self) -> str:
        return self.name


__all__ = [
    "CHASE_SAFE_ALT", "CHASE_SEPARATION", "LAND_GROUND_CONTACT_ALT", "LAND_MAX_LR_OFFSET", "LENGTH_UNIT_M",
    "ORACLE_FEATURES", "TASKS", "THRUST_UNIT_N", "PreferenceOracle", "calibrate_beta", "check_task",
    "discounted_return", "expected_error_rate", "preference_probability", "reward",
]
