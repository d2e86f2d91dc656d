"""One flown episode, as every stage after the simulator sees it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Trajectory:
    """A flown episode of T decision steps (1 s each).

    Attributes:
        task: 'follow', 'chase' or 'land'.
        states: [T + 1, 37] states (see jetx.trainer.flight.state), states[0] is the initial state.
        actions: [T, 4] actions in [-1, 1] (pitch, roll, yaw, thrust demands).
        features: [T, 30] features of each transition (states[t], states[t + 1]), in FEATURE_NAMES order.
        oracle_rewards: [T] the task oracle's reward of each transition.
        seed: the seed its initial conditions came from, if any.
        end_reason: why the episode ended ('time_limit', 'passed_touchdown', 'ground_contact', ...).
        info: anything else worth keeping (policy name, termination details), JSON-serialisable.
    """

    task: str
    states: np.ndarray
    actions: np.ndarray
    features: np.ndarray
    oracle_rewards: np.ndarray
    seed: int | None = None
    end_reason: str = "time_limit"
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """Number of transitions T."""
        return int(self.actions.shape[0])

    @property
    def oracle_return(self) -> float:
        """Undiscounted sum of oracle rewards."""
        return float(np.sum(self.oracle_rewards))
