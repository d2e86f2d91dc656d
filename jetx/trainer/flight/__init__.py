"""Flying: the JSBSim F-16 (the ego jet), the paper's three tasks, the reference jet, the handling
features and the oracles.

* `state`: the 37-float state layout (ENU frame, SI units), `units`: the oracle length unit (15 m);
* `sim`: `EgoJet`, four normalised demands -> one 1 s decision step of JSBSim; `fdm`: loading the F-16,
  JSBSim's messages sent to `logging`; `recondition`: re-using a used FDM exactly;
* `reference_jet`: where the reference jet is, every 0.1 s, for each task;
* `task_names`, `tasks`: Follow / Chase / Land initial conditions, termination, `fly_episode`;
* `policies`: the `Policy` interface and the random policy; `trajectory`: one flown episode;
* `features`: the paper's 30 features of a transition (numpy and torch); `oracles`: the paper's oracle
  rewards and the B-Pref simulated teacher;
* `envs`, `env_registry`: Gymnasium environments `jetx/Follow-v0`, `jetx/Chase-v0`, `jetx/Land-v0`.

Start reading at `tasks.fly_episode`. See docs/flight.md and docs/features.md.
"""
