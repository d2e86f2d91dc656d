"""Table 1's comparisons recomputed from the committed results files, with every source of noise.

Reads `docs/results/table1/*.json` and `docs/results/table1-jetx/*.json` (one file per run: its 100
evaluation returns and the ORR of its final model) and the shared oracle/random reference rollouts in
`jetx/assets/reference_<task>.npz`, and prints one JSON object:

* `cells`: per task and model, the median ORR over the ten repeats;
* `tests`: one-sided Mann-Whitney U tests with EXACT p values (ten against ten, no ties in the data),
  the two-sided p, and a two-level bootstrap of the difference of medians (resampling repeats, then each
  repeat's 100 evaluation rollouts; the reference medians held fixed), as a 95% interval;
* `reference_noise`: per task, the bootstrap standard error of each cell's median ORR that comes from
  the shared 100-rollout oracle and random medians alone. It moves every number of a task together,
  so it cancels between jetx's own cells but not against the paper's numbers.

Run: `python studies/table1_stats.py > docs/results/table1-stats.json` (about a minute on one core).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("follow", "chase", "land")
MODELS = ("nn", "tree", "tree-var", "tree-jetx")
PAIRS = (("tree-jetx", "nn"), ("tree-jetx", "tree"), ("nn", "tree"), ("tree", "tree-var"), ("nn", "tree-var"))
N_BOOT = 4000


def load_runs(task: str, model: str) -> list[dict]:
    folder = ROOT / "docs" / "results" / ("table1-jetx" if model == "tree-jetx" else "table1")
    runs = [json.loads(p.read_text()) for p in sorted(folder.glob(f"{task}-{model}-s*.json"))]
    return [r for r in runs if r.get("status") == "finished" and r.get("model") == model]


def orr(model_median: np.ndarray, oracle: np.ndarray | float, random: np.ndarray | float) -> np.ndarray:
    return (oracle - model_median) / (oracle - random)


def reference(task: str) -> tuple[np.ndarray, np.ndarray]:
    ref = np.load(ROOT / "jetx" / "assets" / f"reference_{task}.npz")
    return ref["oracle_returns"].astype(float), ref["random_returns"].astype(float)


def two_level_bootstrap(x_runs: list[np.ndarray], y_runs: list[np.ndarray], oracle: float, random: float,
                        rng: np.random.Generator) -> list[float]:
    """95% interval of median ORR(x) - median ORR(y), resampling repeats and then rollouts."""
    def medians(runs: list[np.ndarray]) -> np.ndarray:
        R = np.stack(runs)                                        # [repeats, rollouts]
        pick = rng.integers(0, len(runs), (N_BOOT, len(runs)))
        roll = rng.integers(0, R.shape[1], (N_BOOT, len(runs), R.shape[1]))
        per_run = np.median(R[pick[..., None], roll], axis=2)    # [boot, repeats]
        return np.median(orr(per_run, oracle, random), axis=1)
    d = medians(x_runs) - medians(y_runs)
    return [float(np.quantile(d, 0.025)), float(np.quantile(d, 0.975))]


def main() -> dict:
    rng = np.random.default_rng(0)
    out: dict = {"cells": {}, "tests": {}, "reference_noise": {}}
    for task in TASKS:
        oracle_r, random_r = reference(task)
        m_oracle, m_random = float(np.median(oracle_r)), float(np.median(random_r))
        returns = {m: [np.asarray(r["evaluation"]["returns_model"], float) for r in load_runs(task, m)]
                   for m in MODELS}
        orrs = {m: np.array([float(orr(np.median(x), m_oracle, m_random)) for x in returns[m]]) for m in MODELS}
        out["cells"][task] = {m: {"n": int(len(v)), "median_orr": float(np.median(v))} for m, v in orrs.items()}
        # The reference medians' own sampling noise, shared by every cell of the task.
        bo = np.median(oracle_r[rng.integers(0, 100, (N_BOOT, 100))], axis=1)
        br = np.median(random_r[rng.integers(0, 100, (N_BOOT, 100))], axis=1)
        out["reference_noise"][task] = {
            m: float(np.std(np.median(orr(np.array([np.median(x) for x in returns[m]])[None, :],
                                          bo[:, None], br[:, None]), axis=1), ddof=1))
            for m in MODELS}
        for x, y in PAIRS:
            less = stats.mannwhitneyu(orrs[x], orrs[y], alternative="less", method="exact")
            both = stats.mannwhitneyu(orrs[x], orrs[y], alternative="two-sided", method="exact")
            out["tests"][f"{task}: {x} < {y}"] = {
                "median_difference": float(np.median(orrs[x]) - np.median(orrs[y])),
                "p_one_sided_exact": float(less.pvalue), "p_two_sided_exact": float(both.pvalue),
                "bootstrap_95": two_level_bootstrap(returns[x], returns[y], m_oracle, m_random, rng)}
    return out


if __name__ == "__main__":
    json.dump(main(), sys.stdout, indent=1)
    sys.stdout.write("\n")
