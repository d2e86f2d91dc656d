"""The PETS agent: plan through a pretrained dynamics ensemble on any reward model.

* `dynamics`: the ensemble of MLPs predicting the 1 s change of the state, its weights files and their
  simulator fingerprint;
* `planner`: the CEM planner and its `PlannerConfig` (the paper's settings);
* `agent`: `PetsAgent`, a `Policy` that re-plans every step;
* `policies`: `make_policy`, the one registry of policies by name (random, oracle, learnt);
* `pretrain`: `jetx pretrain`, collecting random transitions and training the ensemble.

Planning imports the dynamics, never the reverse. Start reading at `policies.make_policy`. See docs/pets.md.
"""
