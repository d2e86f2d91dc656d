"""The NN baseline's input scaling, measured offline: raw features against standardised-on-all-data-so-far.

Usage: python benchmarks/nn_inputs.py [--task chase] [--seeds 3] [--train 50] [--modes raw,running]

Data: the shipped reference data's evaluation trajectories of the task (jetx/assets/reference_TASK.npz,
read as it is, not validated by replaying rollouts) (oracle agents with graded
action noise, `jetx.trainer.loop.orr_reference`), split per seed into `--train` trajectories that
arrive one per "episode" in a random order and the rest held out. As in the online loop, each new
trajectory is compared with 5 uniformly drawn earlier ones (no pair twice) by the task's ideal oracle,
and the NN (the paper's: 3 x 256, Adam 3e-4, 100 minibatches of 32 per update, output normalisation)
is updated after every episode on all preferences so far. Measured after the last update, on the
held-out trajectories: the share of all their pairs (oracle ties left out) whose preferred side the
model predicts, and Kendall's tau between predicted and oracle returns; the same at the half-way update;
the largest |standardised input| on held-out data ('running'); and the raw output's per-step std (what
the output normalisation divides by). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import kendalltau

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.flight.features import FEATURE_NAMES  # noqa: E402
from jetx.trainer.loop.config import TrainConfig  # noqa: E402
from jetx.trainer.loop.orr_reference import ReferenceData, asset_path  # noqa: E402
from jetx.trainer.reward.nn import NNConfig, NNRewardModel  # noqa: E402


def held_out_scores(model: NNRewardModel, X: np.ndarray, traj: np.ndarray, ids: np.ndarray,
                    true: dict[int, float]) -> tuple[float, float]:
    """(pairwise accuracy over all held-out pairs without oracle ties, Kendall tau) of predicted returns."""
    r = np.asarray(model.predict(X), dtype=np.float64)
    pred = np.array([r[traj == i].sum() for i in ids])
    g = np.array([true[int(i)] for i in ids])
    i, j = np.triu_indices(ids.shape[0], k=1)
    keep = g[i] != g[j]
    acc = float(np.mean(np.sign(pred[i] - pred[j])[keep] == np.sign(g[i] - g[j])[keep]))
    return acc, float(kendalltau(pred, g).statistic)


def one_run(ref, mode: str, seed: int, n_train: int, sign: str) -> dict:
    rng = np.random.default_rng(seed)
    all_ids = np.unique(ref.eval_traj)
    true = {int(i): float(ref.eval_oracle_rewards[ref.eval_traj == i].sum()) for i in all_ids}
    order = rng.permutation(all_ids)
    train, test = order[:n_train], np.sort(order[n_train:])
    test_rows = np.isin(ref.eval_traj, test)
    Xt, tt = ref.eval_X[test_rows], ref.eval_traj[test_rows]
    model = NNRewardModel(FEATURE_NAMES, seed=seed, config=NNConfig(input_scaling=mode), output_sign=sign)
    a, b, p = [], [], []
    half = None
    c0 = time.process_time()
    for e in range(1, n_train + 1):
        new = int(train[e - 1])
        k = min(5, e - 1)
        for j in rng.choice(train[: e - 1], size=k, replace=False) if k else []:
            a.append(new)
            b.append(int(j))
            p.append(1.0 if true[new] > true[int(j)] else 0.0 if true[new] < true[int(j)] else 0.5)
        if not a:
            continue
        rows = np.isin(ref.eval_traj, train[:e])
        # rows in the arrival order of their trajectories (contiguous blocks, as the loop's data)
        blocks = [np.flatnonzero(ref.eval_traj == t) for t in train[:e]]
        idx = np.concatenate(blocks)
        assert idx.shape[0] == rows.sum()
        info = model.update(ref.eval_X[idx], ref.eval_traj[idx], np.array(a), np.array(b), np.array(p), rng)
        if e == n_train // 2:
            half = held_out_scores(model, Xt, tt, test, true)
    acc, tau = held_out_scores(model, Xt, tt, test, true)
    z = ((torch.from_numpy(Xt.astype(np.float32)) - model.mean) / model.std).abs().max().item() \
        if mode != "raw" else None
    return {"mode": mode, "seed": seed, "accuracy": acc, "kendall": tau, "accuracy_half": half[0],
            "kendall_half": half[1], "max_abs_z_held_out": z, "raw_output_std": info["out_scale"],
            "prefs": len(a), "cpu_s": time.process_time() - c0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="chase", choices=("follow", "chase", "land"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--train", type=int, default=50)
    ap.add_argument("--modes", default="raw,running")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = TrainConfig(task=args.task)
    ref = ReferenceData.from_bytes(asset_path(args.task).read_bytes(), str(asset_path(args.task)))
    origin = str(asset_path(args.task))
    load0 = os.getloadavg()[0]
    runs = []
    for mode in args.modes.split(","):
        for seed in range(args.seeds):
            r = one_run(ref, mode, seed, args.train, cfg.tree_return_sign)
            runs.append(r)
            print(f"{mode:8s} seed {seed}: held-out pairwise accuracy {r['accuracy']:.3f} (half-way "
                  f"{r['accuracy_half']:.3f}), Kendall tau {r['kendall']:.3f} (half-way {r['kendall_half']:.3f}), "
                  f"raw output std {r['raw_output_std']:.3g}, {r['cpu_s']:.0f} s CPU", flush=True)
    summary = {}
    for mode in args.modes.split(","):
        rs = [r for r in runs if r["mode"] == mode]
        summary[mode] = {k: float(np.median([r[k] for r in rs])) for k in
                         ("accuracy", "kendall", "accuracy_half", "kendall_half", "raw_output_std")}
    print(json.dumps({"task": args.task, "train": args.train, "seeds": args.seeds, "reference": origin,
                      "median": summary, "runs": runs,
                      "load_avg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]}))


if __name__ == "__main__":
    main()
