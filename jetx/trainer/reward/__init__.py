"""Reward models learnt from preferences, and the interface the planner scores with.

* `models`: the `RewardModel` interface (features [..., F] -> rewards [...], numpy or torch) with the
  oracle, tree and NN reward models behind it;
* `tree`: `RewardTree`, a fitted tree as flat arrays (like scikit-learn's `Tree`), its lookup, rules
  and versioned JSON; `tree_torch`: its torch lookup (the planner's path);
* `recipes`: the fit recipes as data (`PaperRecipe`, `JetxRecipe`) and their one registry, `recipe_for`;
* `fit`: `fit_reward_tree(X, traj, prefs, recipe)`, made of `fit_data` (inputs), `builder` (the splitter,
  pruning, the finished tree), `criteria` (split and pruning rules), `paper_fit` and `jetx_fit` (one
  module per recipe); `kernels`: compiled inner loops;
* `nn`: the NN baseline of the paper;
* `export`: the tree as indented text; `tabular`: trajectories and preferences as CSV / Parquet, fitted and
  scored (`jetx fit`, `jetx score`); `synth`: synthetic problems with a known reward.

Start reading at `tree.RewardTree`, then `recipes`. See docs/reward-trees.md.
"""
