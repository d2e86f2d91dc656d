"""Cross-entropy-method (CEM) planning over action sequences, the decision-time search of PETS.

Paper section "Model-based RL Algorithm" (eq. pets_action_sequence_eval): in state s, search for the H
actions maximising the predicted return sum_h gamma^h R(phi(s_h, a_h, s_{h+1})) through the learnt dynamics,
execute the first action, re-plan next step. `PlannerConfig` holds the paper's settings (and, where the paper
is silent, what the authors' published code did; docs/pets.md lists each such choice).

One CEM iteration: sample ``candidates`` sequences [N, H, 4] from independent Gaussians truncated to the
action bounds [-1, 1] (exact inverse-CDF sampling), score them, take the ``elites`` best and move the
sampling mean and std a fraction ``update_rate`` towards the elites' (weighted) mean and std.

Propagation of candidates through the ensemble (``PlannerConfig.propagation``):

* ``"ts1"`` (default, as the authors): in each CEM iteration one ensemble member, drawn uniformly at random,
  predicts the whole horizon for all candidates, so candidates are ranked on the same model within an
  iteration and the 10 iterations sample the ensemble. Averaged over iterations the search sees the ensemble
  average; the cost is one member's forward pass (20 rows) per horizon step.
* ``"all"``: every candidate is propagated through every member (each member keeps its own trajectory, one
  particle per member, TS-infinity with E particles) and the candidate's return is the mean over members.
  A lower-variance ranking, ~3x the planning time on 2 CPU cores (benchmarks/bench_planner.py).

Probabilistic members propagate their mean unless ``sample_dynamics`` is set (then each step adds Gaussian
noise from the member's predicted variance).

Predicted termination (``ModelObjective(termination_fn=...)``, as the authors' model rollout): when the
task's success termination (`jetx.trainer.flight.tasks.SUCCESS_TERMINATIONS`; Land: passing the touchdown
point along the runway) flags an imagined transition, that step's reward still counts and every later
imagined step of that candidate scores zero, so states past the end of the episode are never scored.
Failures are not terminations in planning: a flown failure is absorbing (its last transition repeats
to the step limit), so the imagined steps after a predicted failure keep their rewards.

Non-finite predictions (a diverging model, NaN/inf states, rewards or returns) give the candidate a return
of -inf: it is never an elite. An iteration whose candidates are all non-finite leaves the sampling
distribution unchanged; if the final iteration has no finite candidate the planner returns the first action
of its warm-start mean (always finite, inside the bounds) and counts it in ``PlanInfo.fallback``. The
returned action is never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import torch
from torch import Tensor

from jetx.trainer.pets.dynamics import DynamicsEnsemble
from jetx.trainer.pets.fused_rollout import FusedRollout
from jetx.trainer.pets.planner_config import PlannerConfig

# Objective: action sequences [N, H, A] and the CEM iteration index -> returns [N].
Objective = Callable[[Tensor, int], Tensor]


@dataclass
class PlanInfo:
    """Diagnostics of one decision.

    Attributes:
        best_return: predicted return of the chosen candidate (final iteration), -inf if none was finite.
        mean_returns: mean finite candidate return per iteration (NaN where none was finite).
        n_nonfinite: candidates with a non-finite return, over all iterations.
        fallback: True when no final candidate was finite and the warm-start mean was executed.
        plan: the final sampling mean [H, A] (the planned action sequence).
    """

    best_return: float
    mean_returns: list[float]
    n_nonfinite: int
    fallback: bool
    plan: Tensor


class _Dynamics(Protocol):
    n_members: int

    def step(self, states: Tensor, actions: Tensor, member: int, generator: torch.Generator | None = None) -> Tensor: ...

    def step_all(self, states: Tensor, actions: Tensor, generator: torch.Generator | None = None) -> Tensor: ...


def _exp(x: float) -> float:
    """math.exp, inf instead of OverflowError (as torch.exp)."""
    return math.exp(x) if x < 709.0 else math.inf


_BOUNDS: dict[tuple, Tensor] = {}  # (low, high) as a tensor, per dtype, device and shape (`truncated_normal`)


def truncated_normal(mean: Tensor, std: Tensor, low: float, high: float, n: int, generator: torch.Generator) -> Tensor:
    """n samples of independent Gaussians N(mean, std^2) truncated to [low, high]: [*shape] -> [n, *shape].

    Exact inverse-CDF sampling: u ~ U(Phi(a), Phi(b)), x = mean + std * Phi^-1(u); no rejection loop.
    Both bounds' CDFs come from one ndtr call, and each step of the sample is one fused op (lerp,
    addcmul): the planner draws 10 times per decision.
    """
    std = std.clamp_min(1e-6)
    key = (low, high, mean.dtype, mean.device, mean.dim())
    bounds = _BOUNDS.get(key)
    if bounds is None:
        bounds = torch.tensor([low, high], dtype=mean.dtype, device=mean.device).view(2, *(1,) * mean.dim())
        _BOUNDS[key] = bounds
    cdf_lo, cdf_hi = torch.special.ndtr((bounds - mean) / std).unbind(0)
    u = torch.rand((n, *mean.shape), generator=generator, dtype=mean.dtype, device=mean.device)
    u = torch.lerp(cdf_lo, cdf_hi, u).clamp_(1e-7, 1.0 - 1e-7)  # Phi(a) + u (Phi(b) - Phi(a))
    return torch.addcmul(mean, std, torch.special.ndtri(u)).clamp_(low, high)


class CEMPlanner:
    """CEM over action sequences with a warm start from the previous decision's shifted plan.

    Args:
        config: the settings (defaults: the paper's).
        action_dim: A, actions per step (the sim's 4 demands).
        generator: torch random generator; seeding it makes planning reproducible.
    """

    def __init__(self, config: PlannerConfig | None = None, action_dim: int = 4, generator: torch.Generator | None = None) -> None:
        self.config = config or PlannerConfig()
        self.action_dim = action_dim
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        c = self.config
        mid = 0.5 * (c.action_low + c.action_high)
        self._mid = mid
        self._mean = torch.full((c.horizon, action_dim), mid)

    def reset(self) -> None:
        """Forget the warm start (start of an episode)."""
        self._mean = torch.full((self.config.horizon, self.action_dim), self._mid)

    @torch.inference_mode()
    def plan(self, objective: Objective) -> tuple[Tensor, PlanInfo]:
        """Run CEM on ``objective`` and return (first action [A], diagnostics); shifts the warm start.

        ``objective(actions [N, H, A], iteration) -> returns [N]`` (higher is better).
        """
        c = self.config
        start = self._mean.clone()
        mean = start.clone()
        std = torch.full_like(mean, c.init_std)
        mean_returns: list[float] = []
        n_nonfinite = 0
        best_elites: Tensor | None = None  # elites of the latest iteration with a finite candidate
        best_return = float("-inf")
        ninf = float("-inf")
        for it in range(c.iterations):
            seqs = truncated_normal(mean, std, c.action_low, c.action_high, c.candidates, self.generator)
            # NaN and +-inf returns -> -inf: never an elite (topk ranks -inf last)
            ret = objective(seqs, it).nan_to_num(nan=ninf, posinf=ninf, neginf=ninf)
            top, idx = torch.topk(ret, c.elites)
            finite_ret = [r for r in ret.tolist() if r != ninf]
            n_fin = len(finite_ret)
            n_nonfinite += c.candidates - n_fin
            if n_fin == 0:
                mean_returns.append(float("nan"))
                best_elites, best_return = None, ninf
                continue  # nothing to learn from: keep the sampling distribution
            mean_returns.append(math.fsum(finite_ret) / n_fin)
            tops = top.tolist()
            # weights exp(beta (R - R_best)); non-finite elites weigh 0 (also for beta = 0, where 0 * -inf is NaN)
            w = [_exp(c.elite_weight_beta * (t - tops[0])) if t != ninf else 0.0 for t in tops]
            total = math.fsum(w)
            w_t = torch.tensor([x / total for x in w], dtype=seqs.dtype, device=seqs.device)
            elites = seqs.index_select(0, idx)
            flat = elites.view(c.elites, -1)
            e_mean = w_t @ flat
            dev = flat - e_mean
            e_std = (w_t @ (dev * dev)).sqrt_().view_as(mean)
            mean = mean.lerp(e_mean.view_as(mean), c.update_rate)  # (1 - rate) mean + rate e_mean
            std = std.lerp(e_std, c.update_rate)
            best_elites, best_return = elites, tops[0]
        fallback = best_elites is None
        if fallback:
            action = start[0].clone()
        elif c.action_choice == "best":
            action = best_elites[0, 0].clone()  # type: ignore[index]
        else:
            action = mean[0].clone()
        # warm start of the next decision: this plan shifted by one step, the new last step at mid-range
        self._mean = torch.cat([mean[1:], torch.full((1, self.action_dim), self._mid)], dim=0)
        info = PlanInfo(best_return, mean_returns, n_nonfinite, fallback, mean)
        return action, info


class ModelObjective:
    """Predicted returns of action sequences from a state, through a dynamics ensemble and a reward model.

    ``reward_fn(states [..., H, 37], next_states [..., H, 37]) -> rewards [..., H]`` is the reward model
    applied to the features of each predicted transition (see `jetx.trainer.pets.agent`), called once per CEM
    iteration on all candidates' horizons at once (one features call and one reward-model call per
    iteration, not per step). ``trajectory_reward_fn(states [H + 1, ..., 37]) -> rewards [H, ...]``, if
    given, is used instead: the same rewards from the time-major predicted states (`PetsAgent`'s passes
    them through `jetx.trainer.flight.features.trajectory_features`, which computes each state's part once).

    With a `DynamicsEnsemble` the horizon is predicted by `jetx.trainer.pets.fused_rollout.FusedRollout`
    (the same states as `DynamicsEnsemble.rollout`, with preallocated buffers and one kernel per step's
    tail), or by its ``rollout`` when sampling the members' noise; with another model that has
    ``rollout(state, actions, member, generator)`` by that; otherwise by H calls of ``step`` /
    ``step_all``.

    ``termination_fn(states [H, ..., 37], next_states [H, ..., 37]) -> bool [H, ...]``, if given, is the
    task's success termination: the reward of every imagined step after the first flagged one is zero
    (the flagged step itself counts).
    """

    def __init__(
        self,
        dynamics: _Dynamics,
        reward_fn: Callable[[Tensor, Tensor], Tensor],
        config: PlannerConfig,
        generator: torch.Generator,
        trajectory_reward_fn: Callable[[Tensor], Tensor] | None = None,
        termination_fn: Callable[[Tensor, Tensor], Tensor] | None = None,
    ) -> None:
        self.dynamics = dynamics
        self.reward_fn = reward_fn
        self.trajectory_reward_fn = trajectory_reward_fn
        self.termination_fn = termination_fn
        self.config = config
        self.generator = generator
        self.state: Tensor | None = None
        self._start_finite = True
        self._fused = (
            FusedRollout(dynamics) if isinstance(dynamics, DynamicsEnsemble) and not config.sample_dynamics else None
        )
        self._discounts = (
            None if config.discount == 1.0 else config.discount ** torch.arange(config.horizon, dtype=torch.float32)
        )

    def set_state(self, state: Tensor) -> None:
        """The state [37] planning starts from."""
        self.state = state
        self._start_finite = bool(torch.isfinite(state).all())

    def _rollout_time_major(self, actions: Tensor, member: int | None) -> tuple[Tensor, Tensor | None]:
        """Predicted states [H + 1, N, 37] (one member) or [H + 1, E, N, 37] (member None: all), and
        where the fused path ran, bool [N] or [E, N]: a predicted state of that candidate is not finite
        (None: not checked yet). The fused path's states are a buffer reused by the next call."""
        assert self.state is not None, "set_state first"
        if self._fused is not None:
            traj, bad = self._fused(self.state, actions, member)
            return traj, torch.from_numpy(bad).view(traj.shape[1:-1])
        noise = self.generator if self.config.sample_dynamics else None
        fast = getattr(self.dynamics, "rollout", None)
        if fast is not None:
            return fast(self.state, actions, member, noise), None
        n, horizon = actions.shape[0], actions.shape[1]
        if member is None:
            e = self.dynamics.n_members
            s = self.state.expand(e, n, self.state.shape[-1])
            acts = actions.unsqueeze(0).expand(e, *actions.shape)
            states = [s]
            for h in range(horizon):
                s = self.dynamics.step_all(s, acts[:, :, h], noise)
                states.append(s)
            return torch.stack(states, dim=0), None
        s = self.state.expand(n, self.state.shape[-1])
        states = [s]
        for h in range(horizon):
            s = self.dynamics.step(s, actions[:, h], member, noise)
            states.append(s)
        return torch.stack(states, dim=0), None

    def rollout(self, actions: Tensor, member: int | None) -> Tensor:
        """Predicted states [N, H + 1, 37] (one member) or [E, N, H + 1, 37] (member None: all)."""
        return self._rollout_time_major(actions, member)[0].movedim(0, -2).clone()

    def __call__(self, actions: Tensor, iteration: int) -> Tensor:
        """Returns [N] of action sequences [N, H, A]; non-finite where a prediction diverged."""
        if self.config.propagation == "ts1":
            member = int(torch.randint(self.dynamics.n_members, (1,), generator=self.generator))
        else:
            member = None
        traj, bad = self._rollout_time_major(actions, member)  # [H + 1, (E,) N, 37]
        if self.trajectory_reward_fn is not None:
            r = self.trajectory_reward_fn(traj)  # [H, (E,) N]
        else:
            tm = traj.movedim(0, -2)
            r = self.reward_fn(tm[..., :-1, :], tm[..., 1:, :]).movedim(-1, 0)
        if self.termination_fn is not None:
            r = r.masked_fill(_after_termination(self.termination_fn(traj[:-1], traj[1:])), 0.0)
        if self._discounts is not None:
            r = r * self._discounts.view(-1, *(1,) * (r.dim() - 1))
        ret = r.sum(0)
        # a NaN state can still map to a finite reward (e.g. a tree sends NaN right): check the states too.
        if bad is not None:  # the fused rollout flagged them while predicting
            ret = ret.masked_fill_(bad, math.nan) if self._start_finite else ret.fill_(math.nan)
        else:
            # max |x| over each candidate's states is finite exactly when all of them are (amax
            # propagates NaN), and 0 * max is then +-0, else NaN (0 * inf = NaN): adding it marks them
            ret = ret + traj.abs().amax(dim=(0, -1)) * 0.0
        if member is None:
            ret = ret.mean(0)  # expectation over members; one diverged member makes the candidate NaN
        return ret


def _after_termination(term: Tensor) -> Tensor:
    """Imagined steps that come after a flagged one: bool [H, ...] -> bool [H, ...] (step 0 never)."""
    after = term.cumsum(0).gt(0).roll(1, 0)  # flagged at or before h, moved to h + 1
    after[0] = False
    return after
