"""The one registry of policies by name: what `jetx fly --policy` (`fly_policy`), the online loop and evaluation fly.

* ``random``: uniform actions (`jetx.trainer.flight.policies.RandomPolicy`), the denominator of the
  oracle regret ratio;
* ``oracle``: PETS on the task's true oracle reward (`jetx.trainer.reward.models.OracleReward`);
* ``learnt``: PETS on a given reward model (a reward tree, the NN baseline, ...).

Both PETS policies end imagined rollouts at the task's success termination (Land: passing the touchdown
point; `jetx.trainer.flight.tasks.success_termination`), as the authors' planner did.

The PETS agent (and so torch) is imported only when a PETS policy is asked for, so plain random flights
never import torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.policies import Policy, RandomPolicy
from jetx.trainer.flight.task_names import check_task
from jetx.trainer.flight.trajectory import Trajectory

POLICIES: tuple[str, ...] = ("random", "oracle", "learnt")


def make_policy(
    name: str,
    task: str,
    rng: np.random.Generator,
    reward_model: Any = None,
    config: Any = None,
    dynamics: Any = None,
) -> Policy:
    """Build the policy ``name`` (one of POLICIES) for ``task``.

    Args:
        name: 'random', 'oracle' or 'learnt'.
        task: 'follow', 'chase' or 'land'.
        rng: the policy's random generator (never a global one).
        reward_model: required for 'learnt'; ignored otherwise.
        config: `jetx.trainer.pets.planner.PlannerConfig` of the PETS policies (default: the paper's).
        dynamics: `DynamicsEnsemble` to plan with (default: the pretrained one of ``task``).

    Raises:
        JetxError: unknown policy or task, 'learnt' without a reward model, missing or stale dynamics.
    """
    check_task(task)
    if name == "random":
        return RandomPolicy(rng)
    if name not in POLICIES:
        raise JetxError(f"unknown policy {name!r}; policies are: {', '.join(POLICIES)}")
    if name == "learnt" and reward_model is None:
        raise JetxError("policy 'learnt' needs a reward model (a reward tree or NN)")
    from jetx.trainer.flight.tasks import success_termination
    from jetx.trainer.pets.agent import PetsAgent, pretrained_dynamics
    from jetx.trainer.reward.models import OracleReward

    model = OracleReward(task) if name == "oracle" else reward_model
    dyn = dynamics if dynamics is not None else pretrained_dynamics(task)
    return PetsAgent(dyn, model, rng, config, name=name, termination=success_termination(task))


def fly_policy(task: str, name: str = "random", seed: int = 0) -> Trajectory:
    """Fly one episode of `task` with the policy ``name`` (random or oracle) from the initial conditions of `seed`.

    The policy's own randomness comes from `policy_rng(seed)`, so the whole episode is a function of
    (task, policy, seed); the trajectory's ``info['policy']`` names the policy.
    """
    from jetx.trainer.flight.policies import policy_rng
    from jetx.trainer.flight.tasks import check_seed, fly_episode

    task = check_task(task)
    seed = check_seed(seed)
    traj = fly_episode(task, make_policy(name, task, policy_rng(seed)), seed)
    traj.info["policy"] = name
    return traj
