"""The interface every source of preference labels satisfies: the simulated oracle and people alike.

An annotator looks at two flown trajectories and answers p = P(a preferred to b) in [0, 1]: 1.0 means a
is better, 0.0 that b is, 0.5 that they are equally good. Randomness (tie-breaks, simulated mistakes)
comes from the generator passed in, never a global one, so a run is reproducible from its seed.

People answer in batches and in their own time: a `BatchAnnotator` (`jetx.label.human.HumanAnnotator`)
gets all of an episode's pairs at once, may wait for them, and says who answered each (several experts
can share one run) with how long they looked and how sure they were. The online loop asks every
annotator through `ask`, which takes either kind, and never builds a person's annotator itself: whoever
starts the loop passes a `PeopleFactory` (the CLI passes `HumanAnnotator`).

Annotator names (`check_annotator`) are part of the interface: 'human' means any person, names starting
with 'oracle' are the simulated oracles', anything else is one person.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.trajectory import Trajectory

NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
ANY_HUMAN = "human"  # TrainConfig.annotator value: any labelling session may answer the loop


def check_annotator(name: str) -> str:
    """`name` if it is a valid annotator name; JetxError otherwise.

    Letters, digits, '-' and '_' only (1-64 characters), so a name is safe in a URL, a file name and a
    report. 'human' and names starting with 'oracle' are reserved: 'human' is the loop's "any person"
    setting, and the simulated oracles record themselves as 'oracle-<task>'.
    """
    if not isinstance(name, str) or NAME_RE.fullmatch(name) is None:
        raise JetxError(f"annotator name {name!r} is not valid: use 1-64 letters, digits, '-' or '_'")
    if name.lower() == ANY_HUMAN or name.lower().startswith("oracle"):
        raise JetxError(f"annotator name {name!r} is reserved (human, oracle...); pick a person's name")
    return name


@runtime_checkable
class Annotator(Protocol):
    """Anything that labels a pair of trajectories (see the module docstring)."""

    name: str

    def compare(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> float:
        """p = P(a preferred to b), in [0, 1]; 0.5 is a tie."""
        ...


@dataclass(frozen=True)
class Label:
    """One answer: p = P(a preferred to b), who gave it, and the human extras (None for oracles)."""

    p: float
    annotator: str
    time_spent_s: float | None = None
    confidence: float | None = None


@runtime_checkable
class BatchAnnotator(Protocol):
    """An annotator that answers all new pairs of an episode together (people; see the module docstring)."""

    name: str

    def compare_many(self, episode: int, new_id: int, new: Trajectory,
                     partners: Sequence[tuple[int, Trajectory]], rng: np.random.Generator) -> list[Label]:
        """Labels of (new_id, partner id) for every partner, in the order given."""
        ...


def ask(annotator: Annotator | BatchAnnotator, episode: int, new_id: int, new: Trajectory,
        partners: Sequence[tuple[int, Trajectory]], rng: np.random.Generator) -> list[Label]:
    """Labels of the new trajectory against each partner, from either kind of annotator."""
    if not partners:
        return []
    if isinstance(annotator, BatchAnnotator):
        labels = list(annotator.compare_many(episode, new_id, new, partners, rng))
        if len(labels) != len(partners):
            raise ValueError(f"{annotator.name} gave {len(labels)} labels for {len(partners)} pairs")
        return labels
    return [Label(float(annotator.compare(new, traj, rng)), annotator.name) for _, traj in partners]


# (run store opened for writing, 'human' or a person's name) -> the annotator that asks people
PeopleFactory = Callable[[Any, str], BatchAnnotator]
