"""`TrainConfig`: every setting that determines a `jetx train` run, with the paper's values.

CleanRL style: one frozen dataclass whose fields cite the paper's sections; the online loop
(`jetx.trainer.loop.online`) reads it top to bottom. Also here: how a stored run's settings are read
back (`load_config`) and how command-line overrides are checked against them.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from jetx.errors import JetxError
from jetx.limits import MAX_EPISODES, MAX_PREFS, MAX_ROLLOUTS
from jetx.trainer.flight.task_names import check_task
from jetx.trainer.loop.annotators import ANY_HUMAN, check_annotator
from jetx.trainer.loop.learners import LEARNERS
from jetx.trainer.loop.store import RunStore
from jetx.trainer.pets.planner_config import PlannerConfig
from jetx.trainer.reward.recipes import DEFAULT_RECIPE, TreeRecipe, is_tree_model, recipe_for, task_return_sign

MODELS = tuple(LEARNERS)
QUERY_TREE_RECIPE = "tree"  # the trees that query strategies fit in NN and oracle runs: the paper's
CONFIG_KEY = "train"  # the run store's config holds {"train": asdict(TrainConfig), ...}


# --------------------------------------------------------------------------------------------------
# Hyperparameters
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a run. Defaults are the paper's (sections cited per field), except the
    model: jetx's readable recipe (docs/reward-trees.md, "A tree a pilot can read").

    Attributes:
        task: 'follow', 'chase' or 'land' (section "Aircraft Handling Environment, Tasks and Oracles").
        model: a learner of `jetx.trainer.loop.learners.LEARNERS`: 'tree-jetx' (jetx's own recipe, the
            default: Bradley-Terry growth with linear leaves, size by cross-validation), 'tree' (0-1 split
            criterion, the paper's proposal), 'tree-var' (the variance criterion of the authors' earlier
            method, pruned on the Bradley-Terry cross-entropy as their baseline ran), 'tree-var-01'
            (variance growth pruned on the 0-1 loss instead; the tree recipes are
            `jetx.trainer.reward.recipes.RECIPES`), 'nn' (the NN baseline) or 'oracle' (PETS plans on the
            true reward; nothing is learnt: the ORR = 0 reference).
        episodes: N_max, online episodes = trajectories (section "Quantitative Performance": 200).
        prefs: K_max, preference budget (same section: 1000); K_batch = prefs / episodes = 5 per episode.
        seed: the run seed; every random draw derives from it.
        beta: oracle Bradley-Terry temperature (section "Preference-based Reward Learning"; main
            experiments: 0, a deterministic oracle with ties broken uniformly at random).
        gamma: oracle myopic discount (section "Sensitivity Analysis"; main experiments: 1, none).
        epsilon: oracle mistake probability (B-Pref; main experiments: 0).
        alpha: tree size penalty per leaf in pruning (`PaperRecipe.alpha`); None: the recipe's default,
            2.5e-3 on the fractional 0-1 loss (section "Experiments and Results": the paper's alpha = 5e-3
            was on its code's [0, 2] loss scale) and 5e-3 on tree-var's cross-entropy (the authors'
            baseline). Not for tree-jetx, whose size is cross-validated.
        max_leaves: tree size limit L_max; None: the recipe's default (the paper's 100, jetx's 30).
        return_sign: common sign of the tree's normalised return estimates g and of the NN's normalised
            outputs; None: the task's default, `jetx.trainer.reward.recipes.task_return_sign`.
        nn_inputs: the NN's input scaling, `jetx.trainer.reward.nn.NNConfig.input_scaling`: 'running'
            (standardised on all data so far, at every update; measured better, docs/training.md), 'raw'
            (the authors') or 'frozen' (standardised on the first update's data).
        planner_horizon, planner_iterations, planner_candidates, planner_elites: PETS CEM settings, by
            default `PlannerConfig`'s (the paper's: H = 10, 10 iterations, 20 candidates, 5 elites). Tests
            and quick looks may lower them; the reference data and `jetx eval` then use the same settings.
        reference_rollouts: oracle- and random-agent episodes behind the ORR medians (100, as `jetx eval`).
        eval_trajectories: size of the fixed evaluation dataset (noisy oracle agent; the paper gives no
            size).
        eval_noise_max: largest action-noise std of the evaluation dataset (jetx's choice; see
            jetx.trainer.loop.orr_reference).
        torch_threads: torch intra-op threads. Pinned per run because float results (and so a resumed
            run's bit-for-bit equality) can depend on it; 1 is also fastest for the planner's small
            batches on a shared 2-core machine.
        dynamics: a dynamics weights file from `jetx pretrain --out` (None: the task's shipped one).
        annotator: who labels: 'oracle' (the task's simulated oracle with beta, gamma, epsilon), 'human'
            (people in `jetx label` sessions; the first answer to each pair counts) or one person's name
            (only their answers count: that expert's own tree). People are asked through
            `jetx.label.human.HumanAnnotator`, and the loop waits for their answers.
        query: how the new trajectory's k_i partners are chosen among the earlier trajectories, a strategy
            of `jetx.trainer.loop.query.STRATEGIES`: 'random' (uniformly without replacement, the paper's
            protocol; section "Online Learning Process"), or an active one ('disagreement',
            'structure') that looks at the preferences so far and the reward trees they give.
    """

    task: str = "chase"
    model: str = DEFAULT_RECIPE
    episodes: int = 200
    prefs: int = 1000
    seed: int = 0
    beta: float = 0.0
    gamma: float = 1.0
    epsilon: float = 0.0
    alpha: float | None = None
    max_leaves: int | None = None
    return_sign: str | None = None
    nn_inputs: str = "running"
    planner_horizon: int = PlannerConfig.horizon
    planner_iterations: int = PlannerConfig.iterations
    planner_candidates: int = PlannerConfig.candidates
    planner_elites: int = PlannerConfig.elites
    reference_rollouts: int = 100
    eval_trajectories: int = 100
    eval_noise_max: float = 1.0
    torch_threads: int = 1
    dynamics: str | None = None
    annotator: str = "oracle"
    query: str = "random"

    def __post_init__(self) -> None:
        check_task(self.task)
        if self.model not in MODELS:
            raise JetxError(f"unknown model {self.model!r}; models are: {', '.join(MODELS)}")
        if not isinstance(self.episodes, int) or not 1 <= self.episodes <= MAX_EPISODES:
            raise JetxError(f"--episodes must be an integer in 1..{MAX_EPISODES}, got {self.episodes}")
        if not isinstance(self.prefs, int) or not 0 <= self.prefs <= MAX_PREFS:
            raise JetxError(f"--prefs must be an integer in 0..{MAX_PREFS}, got {self.prefs}")
        max_pairs = self.episodes * (self.episodes - 1) // 2
        if self.prefs > max_pairs:
            raise JetxError(f"--prefs {self.prefs} is more than the {max_pairs} distinct pairs that "
                            f"{self.episodes} episodes allow")
        if not 0 <= self.seed < 2**32:
            raise JetxError(f"--seed must be in [0, 2**32), got {self.seed}")
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise JetxError(f"--beta must be a finite number >= 0, got {self.beta}")
        if not 0.0 < self.gamma <= 1.0:
            raise JetxError(f"--gamma must lie in (0, 1], got {self.gamma}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise JetxError(f"--epsilon must lie in [0, 1], got {self.epsilon}")
        if self.return_sign not in (None, "positive", "negative"):
            raise JetxError(f"return_sign must be 'positive', 'negative' or None, got {self.return_sign!r}")
        _ = self.tree_recipe  # alpha and max_leaves are checked by the model's recipe (JetxError)
        if self.nn_inputs not in ("raw", "running", "frozen"):
            raise JetxError(f"nn_inputs must be 'raw', 'running' or 'frozen', got {self.nn_inputs!r}")
        for name, top in (("planner_horizon", 1000), ("planner_iterations", 1000), ("planner_candidates", 1_000_000),
                          ("planner_elites", 1_000_000), ("reference_rollouts", MAX_ROLLOUTS),
                          ("torch_threads", 1024), ("eval_trajectories", MAX_ROLLOUTS)):
            value = getattr(self, name)
            if not isinstance(value, int) or not (2 if name == "eval_trajectories" else 1) <= value <= top:
                raise JetxError(f"{name} must be an integer in {2 if name == 'eval_trajectories' else 1}..{top}, "
                                f"got {value}")
        if self.planner_elites > self.planner_candidates:
            raise JetxError("planner_elites must not exceed planner_candidates")
        from jetx.trainer.loop.query import check_strategy

        check_strategy(self.query)
        if self.annotator not in ("oracle", ANY_HUMAN):
            check_annotator(self.annotator)  # a person's name: letters, digits, '-', '_'

    @property
    def k_batch(self) -> float:
        """Nominal preferences per episode, K_max / N_max (paper: 1000 / 200 = 5)."""
        return self.prefs / self.episodes

    @property
    def tree_return_sign(self) -> str:
        """The return sign the tree fit (and the NN's normalisation) uses (see `return_sign`)."""
        return self.return_sign or task_return_sign(self.task)

    @property
    def tree_recipe(self) -> TreeRecipe:
        """The recipe of the run's trees: its model's, or for NN and oracle runs (whose query strategies
        may fit trees) `QUERY_TREE_RECIPE`, with the run's alpha, max_leaves and return sign."""
        name = self.model if is_tree_model(self.model) else QUERY_TREE_RECIPE
        return recipe_for(name, alpha=self.alpha, max_leaves=self.max_leaves, return_sign=self.tree_return_sign)

    @property
    def planner(self) -> dict[str, Any]:
        """`PlannerConfig` fields of this run (the rest at their paper defaults)."""
        return {"horizon": self.planner_horizon, "iterations": self.planner_iterations,
                "candidates": self.planner_candidates, "elites": self.planner_elites}

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (what the run store keeps)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "run config") -> "TrainConfig":
        """Inverse of `to_dict`; JetxError for unknown or missing keys."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise JetxError(f"{source}: unknown training settings {unknown} (written by a newer jetx?)")
        try:
            return cls(**d)
        except TypeError as exc:
            raise JetxError(f"{source}: bad training settings ({exc})")


DEMO = TrainConfig(task="chase", model=DEFAULT_RECIPE, episodes=8, prefs=28, seed=0, reference_rollouts=20,
                   eval_trajectories=20)
"""`jetx train` with no options: a short demo of the whole loop on Chase (8 episodes, 28 preferences).
Its reference data is the first 20 of the shipped 100 rollouts, so a stale asset costs a short rebuild."""


def load_config(store: RunStore) -> TrainConfig:
    """The TrainConfig of a stored run; JetxError if the store is not a training run."""
    raw = store.config.get(CONFIG_KEY)
    if not isinstance(raw, dict):
        raise JetxError(f"{store.path}: not a `jetx train` run (no training settings)")
    return TrainConfig.from_dict(raw, source=str(store.path))


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A JSON object of `TrainConfig` fields (`jetx train --config`); JetxError naming the file for anything else."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise JetxError(f"{path}: cannot read ({exc.strerror})")
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise JetxError(f"{path}: not JSON ({exc})")
    if not isinstance(data, dict):
        raise JetxError(f"{path}: expected a JSON object of training settings")
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise JetxError(f"{path}: unknown settings {unknown}; known: {', '.join(sorted(known))}")
    return data


def check_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> None:
    """JetxError if any explicitly given setting differs from the resumed run's."""
    for key, val in overrides.items():
        if val is None:
            continue
        if not hasattr(cfg, key):
            raise JetxError(f"unknown training setting {key!r}")
        have = getattr(cfg, key)
        same = have == val or (isinstance(have, float) and isinstance(val, (int, float)) and float(val) == have)
        if not same:
            flag = "--" + key.replace("_", "-")
            raise JetxError(f"{flag} {val} contradicts the resumed run's {key} = {have}; drop the flag "
                            "or start a new run")


def with_overrides(base: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """`base` with the given (non-None) settings replaced (validated)."""
    try:
        return replace(base, **{k: v for k, v in overrides.items() if v is not None})
    except (TypeError, ValueError) as exc:  # e.g. a string where a number belongs, from a --config file
        raise JetxError(f"bad training settings: {exc}")
