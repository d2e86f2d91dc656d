"""Reward models learnt from preferences, and the interface the planner scores with.

* `models`: the `RewardModel` interface (features [..., F] -> rewards [...], numpy or torch) with the
  oracle, tree and NN reward models behind it;
* `tree`: `RewardTree`, a fitted tree as flat arrays (like scikit-learn's `Tree`), its lookup, rules
  and versioned JSON;
* `fit`: induction from preferences (return estimation, growth, pruning); `kernels`: its compiled inner
  loops;
* `nn`: the NN baseline of the paper;
* `export`: the tree as indented text; `tabular`: trajectories and preferences as CSV / Parquet and the
  `jetx fit` / `jetx score` commands; `synth`: synthetic problems with a known reward.

Start reading at `tree.RewardTree`. See docs/reward-trees.md.
"""
