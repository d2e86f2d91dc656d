"""Write the tiny example data of docs/reward-trees.md: examples/tiny_trajectories.csv and
examples/tiny_preferences.csv.

Twelve short flights (ids 101..112, 6-9 one-second steps) with three features and a textual `task`
column (ignored by `jetx fit`), and 40 preferences from an oracle whose hidden reward is
-100 [alt < 50] - |dist - 20| (higher true return wins; equal returns are ties, p = 0.5).

    python examples/make_tiny_example.py
    jetx fit --trajectories examples/tiny_trajectories.csv --preferences examples/tiny_preferences.csv \
        --out tiny_tree.json --sign negative
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jetx.trainer.reward.tabular import write_rows
from jetx.trainer.reward.synth import true_reward


def main(out_dir: Path = Path(__file__).parent, seed: int = 4) -> None:
    rng = np.random.default_rng(seed)
    ids = np.arange(101, 113)
    lengths = rng.integers(6, 10, len(ids))
    rows: dict[str, list] = {"traj": [], "t": [], "task": [], "alt": [], "dist": [], "speed": []}
    for tid, T in zip(ids, lengths):
        alt = rng.uniform(20, 120) + np.cumsum(rng.normal(0, 12, T))
        dist = rng.uniform(5, 45) + np.cumsum(rng.normal(0, 4, T))
        speed = rng.uniform(150, 250) + np.cumsum(rng.normal(0, 5, T))
        rows["traj"] += [int(tid)] * T
        rows["t"] += list(range(T))
        rows["task"] += ["chase"] * T
        rows["alt"] += np.round(alt, 1).tolist()
        rows["dist"] += np.round(dist, 1).tolist()
        rows["speed"] += np.round(speed, 1).tolist()
    traj = np.asarray(rows["traj"])
    r = true_reward(np.asarray(rows["alt"]), np.asarray(rows["dist"]))
    ret = {int(i): float(r[traj == i].sum()) for i in ids}
    pairs: set[tuple[int, int]] = set()
    a: list[int] = []
    b: list[int] = []
    while len(a) < 40:
        i, j = (int(v) for v in rng.choice(ids, 2, replace=False))
        if (min(i, j), max(i, j)) not in pairs:
            pairs.add((min(i, j), max(i, j)))
            a.append(i)
            b.append(j)
    p = [1.0 if ret[i] > ret[j] else 0.0 if ret[i] < ret[j] else 0.5 for i, j in zip(a, b)]
    write_rows({k: np.asarray(v) for k, v in rows.items()}, out_dir / "tiny_trajectories.csv")
    write_rows({"a": np.asarray(a), "b": np.asarray(b), "p": np.asarray(p),
                "annotator": np.asarray(["oracle"] * len(a))}, out_dir / "tiny_preferences.csv")


if __name__ == "__main__":
    main()
