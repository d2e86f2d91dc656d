"""Experiments at scale: sweep specs, a parallel (process pool or Ray) runner and the study reports.

* `jetx.sweep.spec`: the TOML sweep spec and its expansion into independent runs;
* `jetx.sweep.runner`: `jetx sweep`'s phases (prepare reference data, calibrate oracle noise, train + eval
  every run, resumably), reporting to a `SweepProgress`;
* `jetx.sweep.folder`: a sweep's output folder, its manifest and each run folder's state;
* `jetx.sweep.jobs`: the jobs and job results the runner and the workers exchange;
* `jetx.sweep.pools`: where jobs run, a local process pool or Ray, behind one `JobPool` interface;
* `jetx.sweep.worker`: what one worker process does with one job;
* `jetx.sweep.results`: one run's compact result and its file, final model included;
* `jetx.sweep.aggregate`: `jetx sweep-report` tables (Table 1, sensitivity) from the run stores;
* `jetx.sweep.report`: its HTML report (Figure 4 curves, Figure 6 panels).

The commands themselves (progress view, messages) are `jetx.commands.sweeps`.
"""
