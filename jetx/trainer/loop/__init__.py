"""The online preference-learning loop (`jetx train`) and everything it keeps on disk.

* `config`: `TrainConfig`, every hyperparameter with the paper's values; `online`: the loop itself;
* `query`: who picks the pairs to ask (random, the paper's, or an active strategy);
* `annotators`: the interface every labeller satisfies (oracle or people) and annotator names;
* `store`: `RunStore`, one run's SQLite file; `lock`: one process per run or sweep folder;
* `metrics`: the paper's metrics (ORR, rank correlation, 0-1 loss); `orr_reference`: the oracle and
  random agents' reference returns and the evaluation set the metrics need;
* `evaluate`: `jetx eval`; `runs`: `jetx runs`.

Start reading at `online.train`. See docs/training.md.
"""
