"""The policy interface that flies the ego jet, and the uniform-random policy.

A policy maps the 37-float state (jetx.trainer.flight.state) to an action: 4 demands in [-1, 1] (pitch, roll,
yaw, thrust; mapping in jetx.trainer.flight.sim). It gets its random generator at construction, never a global
one, and `reset` is called once at the start of every episode.

Policies by name ('random', 'oracle', 'learnt') are built by `jetx.trainer.pets.policies.make_policy`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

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


def policy_rng(seed: int) -> np.random.Generator:
    """The policy's generator for episode seed `seed`: an independent stream from the initial conditions'.

    fly_episode draws initial conditions from ``default_rng(seed)`` (SeedSequence(seed)); the policy
    uses SeedSequence(seed, spawn_key=(1,)), a different stream, so changing the policy never changes
    where an episode starts.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
