"""Flights flown once per test session for the sortie tests (random policy, fixed seeds)."""

from __future__ import annotations

import pytest

from jetx.trainer.flight.policies import RandomPolicy, policy_rng
from jetx.trainer.flight.tasks import FAILURE_REASONS, fly_episode


def _fly(task: str, seeds: range) -> list:
    """Flights that were not cut short by a failure (a failure's padding is a wreck, not a flight)."""
    flights = [fly_episode(task, RandomPolicy(policy_rng(s)), s) for s in seeds]
    return [f for f in flights if f.end_reason not in FAILURE_REASONS]


@pytest.fixture(scope="session")
def chase_flights() -> list:
    return _fly("chase", range(100, 114))


@pytest.fixture(scope="session")
def land_flights() -> list:
    return _fly("land", range(200, 212))
