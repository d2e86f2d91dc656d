"""Split and loss criteria of reward-tree induction, one module each (scikit-learn's `Criterion` model).

`base` holds the interfaces the builder (`jetx.trainer.reward.builder`) drives and the 0-1 rule every
criterion and metric shares; `zero_one` the 0-1 split search and 0-1 pruning loss (the paper's),
`variance` the CART split search (the authors' earlier method), `cross_entropy` the Bradley-Terry
pruning loss of the authors' variance baseline.
"""
