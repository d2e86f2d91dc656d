"""`PlannerConfig`: the CEM planner's settings, the one home of their paper defaults.

Kept apart from the planner itself (`jetx.trainer.pets.planner`, which needs torch) so that settings code,
such as `jetx.trainer.loop.config.TrainConfig`, can read the defaults without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PlannerConfig:
    """CEM settings; defaults are the paper's ("Model-based RL Algorithm") and the authors' code.

    Attributes:
        horizon: H, planning horizon in 1 s decision steps (paper: 10).
        discount: gamma per step (paper: 1, no discounting).
        iterations: CEM iterations per decision (paper: 10).
        candidates: action sequences sampled per iteration (paper: 20).
        elites: best candidates the distribution moves towards (paper: 5).
        update_rate: fraction of the move towards the elites' mean and std (paper: 0.5; authors' code:
            mean and std each smoothed 0.5 * old + 0.5 * elites').
        init_std: sampling std at the start of every decision, in action units (authors' code: the half
            range of the actions, 1.0; reset every step).
        elite_weight_beta: elites are weighted exp(beta * (R - R_best)) (authors' code: 0.5; 0 gives equal
            weights).
        action_choice: ``"best"`` executes the first action of the final iteration's best candidate
            (authors' code), ``"mean"`` the first action of the final sampling mean.
        propagation: ``"ts1"`` or ``"all"``, see `jetx.trainer.pets.planner`'s docstring.
        sample_dynamics: sample probabilistic members' noise while planning (default: mean prediction).
        action_low, action_high: action bounds (the sim's normalised demands).
    """

    horizon: int = 10
    discount: float = 1.0
    iterations: int = 10
    candidates: int = 20
    elites: int = 5
    update_rate: float = 0.5
    init_std: float = 1.0
    elite_weight_beta: float = 0.5
    action_choice: str = "best"
    propagation: str = "ts1"
    sample_dynamics: bool = False
    action_low: float = -1.0
    action_high: float = 1.0

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.iterations < 1 or self.candidates < 1:
            raise ValueError("horizon, iterations and candidates must be >= 1")
        if not 1 <= self.elites <= self.candidates:
            raise ValueError(f"elites must be in [1, candidates={self.candidates}], got {self.elites}")
        if not 0.0 < self.update_rate <= 1.0:
            raise ValueError(f"update_rate must be in (0, 1], got {self.update_rate}")
        if self.action_choice not in ("best", "mean"):
            raise ValueError(f"action_choice must be 'best' or 'mean', got {self.action_choice!r}")
        if self.propagation not in ("ts1", "all"):
            raise ValueError(f"propagation must be 'ts1' or 'all', got {self.propagation!r}")
        if not self.action_low < self.action_high:
            raise ValueError("action_low must be below action_high")
