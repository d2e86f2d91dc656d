"""The PETS agent: plan through a pretrained dynamics ensemble on any reward model.

* `dynamics`: the ensemble of MLPs predicting the 1 s change of the state and its weights files;
  `fingerprint`: the simulator fingerprint a weights file is checked against;
* `planner`: the CEM planner and its `PlannerConfig` (the paper's settings);
* `agent`: `PetsAgent`, a `Policy` that re-plans every step;
* `policies`: `make_policy`, the one registry of policies by name (random, oracle, learnt), and
  `fly_policy`, one episode flown by one of them;
* `pretrain`: collecting random transitions and training the ensemble (`jetx pretrain`'s work).

Planning imports the dynamics, never the reverse. Start reading at `policies.make_policy`. See docs/pets.md.
"""
