"""The pipeline that learns reward trees from preferences, one sub-package per stage of the data flow

    sim -> features -> annotator -> preference store -> reward model -> planner -> sim

* `jetx.trainer.flight`: the JSBSim F-16, the three tasks and their reference jet, the 30 handling
  features, the oracles, Gymnasium environments. Start at `flight.tasks` (`fly_episode`).
* `jetx.trainer.reward`: reward models: the `RewardTree` data class, its induction from preferences,
  the NN baseline and the `RewardModel` interface. Start at `reward.tree`, then `reward.fit`.
* `jetx.trainer.pets`: the PETS agent: dynamics ensemble, CEM planner, the policy registry, pretraining.
  Start at `pets.policies` (`make_policy`), then `pets.agent`.
* `jetx.trainer.loop`: the online loop (`jetx train`) and what it keeps: annotators' interface, the run
  store, metrics, evaluation (ORR) and its reference data. Start at `loop.online`.

Each sub-package imports only those before it in that list (the loop imports the rest);
none imports `jetx.explain`, `jetx.viz`, `jetx.label`, `jetx.sweep` or `jetx.cli`. Nothing here prints
or imports rich, typer or click: functions return data and report progress through callbacks, and the
commands of `jetx.commands` do the printing.
"""
