"""The reward-model interface shared by the oracle, the reward trees and the NN baseline.

Every reward model maps transition features ``[..., F]`` (F = len(feature_names), in that order) to
rewards ``[...]``: numpy in -> numpy out, torch in -> torch out, batched with no Python loop over rows and
no numpy round trip, because the PETS planner scores thousands of predicted transitions per decision.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

from jetx.trainer.arrays import Array
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.oracles import ORACLE_FEATURES, reward
from jetx.trainer.flight.task_names import check_task


@runtime_checkable
class RewardModel(Protocol):
    """A reward function over named transition features."""

    feature_names: Sequence[str]

    def predict(self, feats: Array) -> Array:
        """[..., F] features -> [...] rewards, same array kind as the input."""
        ...


class OracleReward:
    """The task's ground-truth oracle reward (jetx.trainer.flight.oracles.reward) as a RewardModel.

    Args:
        task: 'follow', 'chase' or 'land'.

    Attributes:
        feature_names: all 30 FEATURE_NAMES (the input layout it expects).
        used_features: the subset the oracle formula actually reads.
    """

    def __init__(self, task: str) -> None:
        self.task = check_task(task)
        self.used_features: list[str] = list(ORACLE_FEATURES[task])
        self.name = f"oracle-{task}"
        self.feature_names: Sequence[str] = FEATURE_NAMES

    def predict(self, feats: Array) -> Array:
        """[..., 30] features -> [...] oracle rewards (numpy or torch, as given)."""
        return reward(self.task, feats)

    def __repr__(self) -> str:
        return f"OracleReward({self.task!r})"

