"""PETS agents: plan with CEM through the pretrained dynamics ensemble on a reward model.

``PetsAgent`` satisfies the `Policy` protocol of docs/architecture.md (``reset()``, ``act(state [37]) ->
action [4] in [-1, 1]``). Every decision runs `jetx.trainer.pets.planner.CEMPlanner` from the current state: the
candidates' predicted transitions (s_h, s_{h+1}) go through `jetx.trainer.flight.features.trajectory_features`
(the features of `features`, each state's part computed once) and the reward
model's ``predict`` on torch tensors, batched over candidates and horizon steps (paper eq.
pets_action_sequence_eval). The first action is executed, and the agent re-plans at the next step.

Policies by name are built by `jetx.trainer.pets.policies.make_policy`. They end imagined rollouts at the task's
success termination (Land: passing the touchdown point; `jetx.trainer.flight.tasks.success_termination`),
as the authors' planner did.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Callable

import numpy as np
import torch

from jetx.errors import JetxError
from jetx.trainer.pets.dynamics import DynamicsEnsemble, load_dynamics
from jetx.trainer.flight.features import FEATURE_NAMES, features, trajectory_features
from jetx.trainer.pets.planner import CEMPlanner, ModelObjective, PlanInfo, PlannerConfig
from jetx.trainer.flight.state import ACTION_DIM, STATE_DIM

class PetsAgent:
    """Model-predictive control with CEM through a dynamics ensemble on a reward model.

    Args:
        dynamics: the (pretrained, frozen) ensemble.
        reward_model: any `jetx.trainer.reward.models.RewardModel` reading the 30 FEATURE_NAMES features;
            its ``predict`` must accept torch tensors [..., 30] and return [...].
        rng: numpy generator; one draw from it seeds the planner's torch generator, so two agents built
            from equally seeded generators plan identically.
        config: planner settings (default: the paper's).
        name: the policy name recorded in trajectories.
        termination: the task's success termination (state, next_state) -> bool, batched on torch
            (`jetx.trainer.flight.tasks.success_termination`); every imagined step after a flagged one
            scores zero. None: imagined rollouts never end (Follow and Chase have no termination).
        threads: torch intra-op threads while planning, set process-wide with `torch.set_num_threads`
            when the agent acts (None: leave torch's setting alone). 1 is the default because the
            planner's matmuls are tiny (20 rows): on 2 cores one thread is as fast as two on an idle
            machine and 10-30x faster on a busy one, where OpenMP threads wait on each other
            (docs/pets.md, "Speed").

    Attributes:
        last_info: `PlanInfo` of the latest decision.
        n_fallbacks: decisions (since reset) where every candidate diverged and the warm-start action was used.
    """

    def __init__(
        self,
        dynamics: DynamicsEnsemble,
        reward_model: Any,
        rng: np.random.Generator,
        config: PlannerConfig | None = None,
        name: str = "pets",
        threads: int | None = 1,
        termination: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        names = list(getattr(reward_model, "feature_names", FEATURE_NAMES))
        if names != list(FEATURE_NAMES):
            raise JetxError(
                f"reward model {reward_model!r} reads features {names[:3]}...; the planner provides the 30 "
                "FEATURE_NAMES in order"
            )
        self.dynamics = dynamics
        self.reward_model = reward_model
        self.config = config or PlannerConfig()
        self.name = name
        self.threads = threads
        self.generator = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        self.planner = CEMPlanner(self.config, ACTION_DIM, self.generator)
        self.objective = ModelObjective(
            dynamics, self._reward, self.config, self.generator, trajectory_reward_fn=self._trajectory_reward,
            termination_fn=termination,
        )
        dynamics.eval()
        self.last_info: PlanInfo | None = None
        self.n_fallbacks = 0
        self._threads_set = False

    def _reward(self, states: torch.Tensor, next_states: torch.Tensor) -> torch.Tensor:
        """Reward model on the features of predicted transitions: [..., 37] x 2 -> [...]."""
        return self.reward_model.predict(features(states, next_states))

    def _trajectory_reward(self, states: torch.Tensor) -> torch.Tensor:
        """The same on time-major predicted states: [H + 1, ..., 37] -> rewards of the H transitions [H, ...]
        (the planner's path: `trajectory_features` computes each state's part once)."""
        return self.reward_model.predict(trajectory_features(states, 0))

    def _apply_threads(self) -> None:
        # once per episode, not per decision: torch.get/set_num_threads cost ~1 ms on a busy machine
        if self.threads is not None:
            torch.set_num_threads(self.threads)
        self._threads_set = True

    def reset(self) -> None:
        """Start of an episode: drop the warm start (and apply ``threads``)."""
        self.planner.reset()
        self.n_fallbacks = 0
        self._apply_threads()

    def act(self, state: np.ndarray) -> np.ndarray:
        """Plan from ``state`` [37] and return the first action [4] (float64, in [-1, 1], never NaN)."""
        x = np.asarray(state, dtype=np.float32)
        if x.shape != (STATE_DIM,):
            raise JetxError(f"PETS agent needs a state of {STATE_DIM} values, got shape {x.shape}")
        if not self._threads_set:
            self._apply_threads()
        self.objective.set_state(torch.from_numpy(x))
        action, info = self.planner.plan(self.objective)
        self.last_info = info
        self.n_fallbacks += int(info.fallback)
        out = action.double().numpy()
        # the planner's actions are finite by construction; this guards the contract, not a known path
        if not np.isfinite(out).all():
            out = np.zeros(ACTION_DIM)
        return np.clip(out, self.config.action_low, self.config.action_high)

    def __repr__(self) -> str:
        return f"PetsAgent({self.name!r}, reward={self.reward_model!r})"


@lru_cache(maxsize=8)
def _cached_dynamics(task: str) -> DynamicsEnsemble:
    # one load per task and process: every episode of a run plans on the same frozen model
    return load_dynamics(task)


def pretrained_dynamics(task: str) -> DynamicsEnsemble:
    """The shipped (or `jetx pretrain`-ed) ensemble of ``task``, loaded once per process."""
    return _cached_dynamics(task)


__all__ = ["PetsAgent", "pretrained_dynamics"]
