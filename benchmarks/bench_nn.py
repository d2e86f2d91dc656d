"""Speed of the NN reward baseline's update against torch's own matmul throughput, on the CPU.

Usage: python benchmarks/bench_nn.py [--trajectories 200] [--prefs 1000] [--task chase] [--updates 3]
                                     [--threads 1] [--crash-share 0.2]

One update is the paper's: 100 Adam steps on minibatches of 32 preferences through a 3 x 256 leaky-ReLU
MLP on the 30 features (jetx.trainer.reward.nn). The data has the shape of a run's last update: 200
trajectories of the task's length (Land: 14-25 steps, the early touchdowns; a share `--crash-share` of
them an absorbing failure padded to the step limit) and 1000 preferences over them.

Two figures, measured in the same run with the same thread count:

* **achieved**: the matmul arithmetic the update does (forward, and backward to the weights and to the
  hidden activations, on the transitions it sends through the network, counted from the rows the
  update reports) divided by the update's process CPU time;
* **yardstick**: the same matmuls (`torch.addmm` / `torch.mm` on the shapes of one minibatch of the
  update's mean size, forward and backward, 100 times) divided by their CPU time: what torch's matmul
  kernels alone achieve here.

The ratio achieved / yardstick is the share of the update's time spent in useful matmul arithmetic.
`--reference` also times the previous padded implementation (every trajectory of a minibatch padded to
the longest, masked) on the same data, counting its padded rows, for a before/after in one run.
The update also avoids arithmetic: absorbing-failure padding goes through the network once per
trajectory (weighted), so its rows per update are reported beside the rows a plain implementation
would evaluate. Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.flight.features import FEATURE_NAMES  # noqa: E402
from jetx.trainer.flight.tasks import MAX_STEPS  # noqa: E402
from jetx.trainer.reward.nn import NNConfig, NNRewardModel  # noqa: E402


def make_data(task: str, n_traj: int, n_prefs: int, crash_share: float, rng: np.random.Generator):
    """Features [n, 30] (mixed scales, as the real ones), trajectory ids, preferences a, b, p."""
    T = MAX_STEPS[task]
    scales = np.exp(rng.uniform(np.log(0.05), np.log(300.0), len(FEATURE_NAMES)))
    X, traj = [], []
    for i in range(n_traj):
        n = int(rng.integers(14, T + 1)) if task == "land" else T
        if rng.random() < crash_share:  # absorbing failure: flown for k steps, padded to the limit
            k = int(rng.integers(3, T))
            x = rng.normal(size=(k, len(FEATURE_NAMES))) * scales
            x = np.concatenate([x, np.repeat(x[-1:], T - k, axis=0)])
        else:
            x = rng.normal(size=(n, len(FEATURE_NAMES))) * scales
        X.append(x)
        traj.append(np.full(x.shape[0], i))
    pairs = set()
    while len(pairs) < n_prefs:
        i, j = (int(v) for v in rng.integers(0, n_traj, 2))
        if i != j and (j, i) not in pairs:
            pairs.add((i, j))
    a, b = (np.array(v) for v in zip(*sorted(pairs)))
    p = rng.integers(0, 2, a.shape[0]).astype(np.float64)
    return np.concatenate(X).astype(np.float32), np.concatenate(traj), a, b, p


def matmul_flops_per_row(cfg: NNConfig, n_in: int) -> dict[str, int]:
    """Multiply-add FLOPs (2 per multiply-add) per transition: forward, backward to weights, to inputs."""
    dims = [n_in] + [cfg.hidden] * cfg.layers + [1]
    layers = list(zip(dims[:-1], dims[1:]))
    fwd = sum(2 * i * o for i, o in layers)
    grad_w = fwd
    grad_x = sum(2 * i * o for i, o in layers[1:])  # the first layer's input (the features) needs none
    return {"forward": fwd, "grad_weights": grad_w, "grad_inputs": grad_x, "total": fwd + grad_w + grad_x}


def yardstick(cfg: NNConfig, n_in: int, rows: int, steps: int) -> tuple[float, float]:
    """CPU seconds and FLOPs of the update's matmuls alone on one minibatch of `rows` rows, `steps` times."""
    dims = [n_in] + [cfg.hidden] * cfg.layers + [1]
    g = torch.Generator().manual_seed(0)
    xs = [torch.randn(rows, d, generator=g) for d in dims[:-1]]
    ws = [torch.randn(i, o, generator=g) * 0.05 for i, o in zip(dims[:-1], dims[1:])]
    bs = [torch.randn(o, generator=g) for o in dims[1:]]
    gs = [torch.randn(rows, o, generator=g) for o in dims[1:]]

    def once() -> None:
        for k, (x, w, b, gy) in enumerate(zip(xs, ws, bs, gs)):
            torch.addmm(b, x, w)  # forward
            torch.mm(x.t(), gy)  # gradient of the weights
            if k > 0:
                torch.mm(gy, w.t())  # gradient of the layer's input

    for _ in range(5):
        once()
    c0 = time.process_time()
    for _ in range(steps):
        once()
    cpu = time.process_time() - c0
    return cpu, float(matmul_flops_per_row(cfg, n_in)["total"] * rows * steps)


def padded_update(model: NNRewardModel, X, traj, a, b, p, rng) -> int:
    """The previous implementation's 100 steps (padded trajectories, masked), for the before figure;
    returns the padded rows it sent through the network."""
    ids, inv_t = np.unique(traj, return_inverse=True)
    lengths = np.bincount(inv_t)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    pos = {int(t): k for k, t in enumerate(ids)}
    ia = torch.tensor([pos[int(t)] for t in a])
    ib = torch.tensor([pos[int(t)] for t in b])
    padded = np.zeros((ids.shape[0], lengths.max(), X.shape[1]), dtype=np.float32)
    mask = np.zeros((ids.shape[0], lengths.max()), dtype=np.float32)
    for k, (s, n) in enumerate(zip(starts, lengths)):
        padded[k, :n] = X[s:s + n]
        mask[k, :n] = 1.0
    padded_t, mask_t, p_t = torch.from_numpy(padded), torch.from_numpy(mask), torch.from_numpy(p.astype(np.float32))
    bs, rows = min(model.config.batch_size, a.shape[0]), 0
    for _ in range(model.config.minibatches):
        idx = torch.from_numpy(rng.choice(a.shape[0], size=bs, replace=False))
        used, inv = torch.unique(torch.cat([ia[idx], ib[idx]]), return_inverse=True)
        r = model.net(padded_t[used]).squeeze(-1) * mask_t[used]
        g = r.sum(-1)
        loss = nn.functional.binary_cross_entropy_with_logits(g[inv[:bs]] - g[inv[bs:]], p_t[idx])
        model.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        model.optimizer.step()
        rows += int(used.shape[0]) * padded.shape[1]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="chase", choices=("follow", "chase", "land"))
    ap.add_argument("--trajectories", type=int, default=200)
    ap.add_argument("--prefs", type=int, default=1000)
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--crash-share", type=float, default=0.2)
    ap.add_argument("--reference", action="store_true", help="also time the previous padded implementation")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    X, traj, a, b, p = make_data(args.task, args.trajectories, args.prefs, args.crash_share, rng)
    cfg = NNConfig(input_scaling="running")
    per_row = matmul_flops_per_row(cfg, X.shape[1])

    model = NNRewardModel(FEATURE_NAMES, seed=0, config=cfg)
    model.update(X, traj, a, b, p, np.random.default_rng(1))  # warm-up
    load_before = os.getloadavg()[0]
    cpu, wall, rows, plain_rows = 0.0, 0.0, 0, 0
    for u in range(args.updates):
        c0, t0 = time.process_time(), time.perf_counter()
        info = model.update(X, traj, a, b, p, np.random.default_rng(2 + u))
        cpu += time.process_time() - c0
        wall += time.perf_counter() - t0
        rows += info["rows"]
        plain_rows += info["rows_with_repeats"]
    achieved = per_row["total"] * rows / cpu
    mean_rows = max(1, rows // (args.updates * cfg.minibatches))
    y_cpu, y_flops = yardstick(cfg, X.shape[1], mean_rows, cfg.minibatches * args.updates)
    y_rate = y_flops / y_cpu
    out = {
        "task": args.task, "threads": args.threads, "trajectories": args.trajectories, "prefs": args.prefs,
        "updates_timed": args.updates, "minibatches": cfg.minibatches, "batch_size": cfg.batch_size,
        "hidden": cfg.hidden, "layers": cfg.layers, "crash_share": args.crash_share,
        "cpu_s_per_update": round(cpu / args.updates, 4), "wall_s_per_update": round(wall / args.updates, 4),
        "rows_per_update": rows // args.updates, "rows_per_update_without_dedupe": plain_rows // args.updates,
        "mean_rows_per_minibatch": mean_rows, "matmul_flops_per_row": per_row["total"],
        "achieved_gflops": round(achieved / 1e9, 2), "yardstick_matmul_gflops": round(y_rate / 1e9, 2),
        "achieved_over_yardstick": round(achieved / y_rate, 3),
    }
    if args.reference:
        ref = NNRewardModel(FEATURE_NAMES, seed=0, config=cfg)
        ref.update(X, traj, a, b, p, np.random.default_rng(1))
        ref.optimizer = torch.optim.Adam(ref.net.parameters(), lr=cfg.lr)
        Xs = ((torch.from_numpy(X) - ref.mean) / ref.std).numpy()
        c0 = time.process_time()
        ref_rows = sum(padded_update(ref, Xs, traj, a, b, p, np.random.default_rng(2 + u)) for u in range(args.updates))
        ref_cpu = time.process_time() - c0
        out.update(reference_cpu_s_per_update=round(ref_cpu / args.updates, 4),
                   reference_rows_per_update=ref_rows // args.updates,
                   reference_gflops=round(per_row["total"] * ref_rows / ref_cpu / 1e9, 2),
                   speedup_cpu=round(ref_cpu / cpu, 2))
    out.update(load_avg_1min=[round(load_before, 2), round(os.getloadavg()[0], 2)], cpus=os.cpu_count(),
               cpu=platform.processor() or platform.machine(), torch=torch.__version__)
    print(f"NN update ({args.task}, {args.trajectories} trajectories, {args.prefs} preferences): "
          f"{out['cpu_s_per_update']:.3f} s CPU, {out['rows_per_update']} rows "
          f"({out['rows_per_update_without_dedupe']} without deduplication), "
          f"{out['achieved_gflops']} GFLOP/s of matmuls; torch's matmuls alone {out['yardstick_matmul_gflops']} "
          f"GFLOP/s ({100 * out['achieved_over_yardstick']:.0f}%)")
    if args.reference:
        print(f"previous padded implementation: {out['reference_cpu_s_per_update']:.3f} s CPU per update "
              f"({out['reference_rows_per_update']} padded rows, {out['reference_gflops']} GFLOP/s): "
              f"{out['speedup_cpu']}x")
    print(f"1-min load average {out['load_avg_1min'][0]} before, {out['load_avg_1min'][1]} after "
          f"({os.cpu_count()} CPUs)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
