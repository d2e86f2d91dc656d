"""TrainConfig settings that make an online run cheap enough for a test: a tiny planner and reference data."""

CHEAP = dict(planner_iterations=2, planner_candidates=8, planner_elites=2, reference_rollouts=2,
             eval_trajectories=3)
