"""Time `features()` and the oracle reward on planner-sized batches, numpy and torch.

Usage: python benchmarks/bench_features.py [--threads N]

A PETS decision scores 20 candidates x 10 steps per CEM iteration and runs 10 iterations, i.e. 200
transitions per call, 2000 per decision. Prints one line per (rows, backend) with the best-of-5 median
time per call, and as the last line one JSON object {"features_ms": {...}, "reward_ms": {...}} keyed
"<backend>/<rows>".
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from jetx.trainer.flight.features import features
from jetx.trainer.flight.oracles import reward


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random states with unit attitude axes (values need not be physical for timing)."""
    s = rng.normal(size=(n, 37)) * 300.0
    for a in (12, 15, 31, 34):
        s[:, a:a + 3] /= np.linalg.norm(s[:, a:a + 3], axis=1, keepdims=True)
    return s


def time_call(fn, repeats: int = 5, number: int = 20) -> float:
    """Best over `repeats` of the median per-call time of `number` calls, in ms."""
    for _ in range(3):
        fn()
    best = float("inf")
    for _ in range(repeats):
        times = []
        for _ in range(number):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        best = min(best, statistics.median(times))
    return best * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    feats_ms: dict[str, float] = {}
    reward_ms: dict[str, float] = {}
    for n in (200, 2000, 20000):
        s0, s1 = random_states(rng, n), random_states(rng, n)
        inputs = {
            "numpy64": (s0, s1),
            "torch32": (torch.from_numpy(s0).float(), torch.from_numpy(s1).float()),
            "torch64": (torch.from_numpy(s0), torch.from_numpy(s1)),
        }
        for backend, (a, b) in inputs.items():
            key = f"{backend}/{n}"
            feats_ms[key] = time_call(lambda: features(a, b))
            x = features(a, b)
            reward_ms[key] = time_call(lambda: reward("land", x))
            print(f"{n:6d} rows  {backend:8s}  features {feats_ms[key]:8.3f} ms   land reward {reward_ms[key]:7.3f} ms")
    print(json.dumps({"features_ms": feats_ms, "reward_ms": reward_ms, "torch_threads": args.threads}))


if __name__ == "__main__":
    main()
