"""Policies that fly the ego jet, and a small registry so commands can pick one by name.

A policy maps the 37-float state (jetx.trainer.flight.state) to an action: 4 demands in [-1, 1] (pitch, roll,
yaw, thrust; mapping in jetx.trainer.flight.sim). It gets its random generator at construction, never a global
one, and `reset` is called once at the start of every episode.

`make_policy(name, task, rng)` builds a registered policy; `register_policy` adds one. 'oracle' (the PETS
agent planning on the oracle reward, jetx.trainer.pets.agent) is registered here with a lazy import, so
`jetx fly --policy oracle` needs no CLI change and plain 'random' flights never import torch.
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.state import ACTION_DIM


@runtime_checkable
class Policy(Protocol):
    """Anything that flies an episode: `reset` once per episode, then `act` once per 1 s step."""

    def reset(self) -> None:
        """Called once at the start of every episode."""
        ...

    def act(self, state: np.ndarray) -> np.ndarray:
        """[37] state -> [4] action in [-1, 1]."""
        ...


class RandomPolicy:
    """Uniformly random demands, independent per step and per channel (held for the 1 s step).

    This is the exploration policy of the paper's dynamics pretraining (uniform-random transitions).
    """

    name = "random"

    def __init__(self, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise JetxError(f"RandomPolicy needs a numpy.random.Generator, got {type(rng).__name__}")
        self.rng = rng

    def reset(self) -> None:
        """Nothing to reset: steps are independent."""

    def act(self, state: np.ndarray) -> np.ndarray:
        """A fresh uniform action in [-1, 1]^4 (the state is ignored)."""
        return self.rng.uniform(-1.0, 1.0, ACTION_DIM)


# name -> factory(task, rng) -> Policy
PolicyFactory = Callable[[str, np.random.Generator], Policy]


def _pets_oracle(task: str, rng: np.random.Generator) -> Policy:
    """PETS planning on the task's oracle reward (jetx.trainer.pets.agent; imported on demand: torch)."""
    from jetx.trainer.pets.agent import make_policy as make_pets_policy

    return make_pets_policy("oracle", task, rng)


_POLICIES: dict[str, PolicyFactory] = {"random": lambda task, rng: RandomPolicy(rng), "oracle": _pets_oracle}


def register_policy(name: str, factory: PolicyFactory) -> None:
    """Make `make_policy(name, task, rng)` call `factory(task, rng)` (replacing any earlier entry)."""
    _POLICIES[name] = factory


def policy_names() -> list[str]:
    """Names `make_policy` accepts, sorted."""
    return sorted(_POLICIES)


def make_policy(name: str, task: str, rng: np.random.Generator) -> Policy:
    """The registered policy `name` for `task`, drawing its randomness from `rng`; JetxError if unknown."""
    factory = _POLICIES.get(name)
    if factory is None:
        raise JetxError(f"unknown policy {name!r}; policies are: {', '.join(policy_names())}")
    return factory(task, rng)


def policy_rng(seed: int) -> np.random.Generator:
    """The policy's generator for episode seed `seed`: an independent stream from the initial conditions'.

    fly_episode draws initial conditions from ``default_rng(seed)`` (SeedSequence(seed)); the policy
    uses SeedSequence(seed, spawn_key=(1,)), a different stream, so changing the policy never changes
    where an episode starts.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
