"""A synthetic run store for trying, testing and benchmarking the 3D viewers without training anything.

The trajectories are **not** flown by the JSBSim simulator: a point-mass model with coordinated turns
(bank -> turn rate g tan(phi) / v) steers EJ after the tasks' own reference jet
(`jetx.trainer.flight.reference_jet`) with a per-trajectory pilot quality, which gives
geometrically plausible states (positions, velocities, accelerations and body axes that agree with one
another) in the run store's real layout. Features and oracle rewards come from the real
`jetx.trainer.flight.features` and `jetx.trainer.flight.oracles`, and the reward tree is a small hand-built
`RewardTree` over real feature names whose leaf rewards are the mean oracle reward of their timesteps,
so every reader (viewer, Rerun, Tacview, explanations) sees what a real run would give it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jetx.errors import JetxError
from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES, features
from jetx.trainer.flight.reference_jet import RJ_SUBSTEPS, chase_reference, static_reference, straight_reference
from jetx.trainer.flight.oracles import reward as oracle_reward
from jetx.trainer.reward.tree import LeafProvenance, RewardTree
from jetx.trainer.flight.state import STATE_DIM
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory
from jetx.viz.scene.geometry import axes_from_euler_deg

G = 9.81
SUBSTEPS = 20  # integration steps per 1 s decision step

# Hand-built tree shapes per task: nested (feature, quantile of the run's data, left, right); None = leaf.
# Quantile thresholds keep every leaf populated whatever the random draws.
_TREE_SPECS: dict[str, Any] = {
    "chase": ("alt", 0.06, None,
              ("dist", 0.35, ("los_error", 0.5, None, None),
               ("dist", 0.7, ("closing_speed", 0.5, None, None), ("abs_roll", 0.5, None, None)))),
    "follow": ("dist", 0.4, ("up_error", 0.5, None, None),
               ("closing_speed", 0.5, ("dist", 0.75, None, None), None)),
    "land": ("alt", 0.3, ("abs_lr_offset", 0.5, None, None),
             ("hdg_error", 0.5, ("alt", 0.7, None, None), ("abs_roll", 0.5, None, None))),
}


def _attitude(psi: np.ndarray, gamma: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward/up axes from heading psi (rad, clockwise from north), flight path gamma and bank phi."""
    return axes_from_euler_deg(np.degrees(phi), np.degrees(gamma), np.degrees(psi))


class _Flyer:
    """A batch of point-mass jets flying coordinated turns; records a 37-float half-state each second."""

    def __init__(self, pos: np.ndarray, speed: np.ndarray, psi: np.ndarray, gamma: np.ndarray) -> None:
        self.pos = pos.astype(np.float64)
        self.v = speed.astype(np.float64)
        self.psi = psi.astype(np.float64)
        self.gamma = gamma.astype(np.float64)
        self.phi = np.zeros_like(self.v)
        self._prev_vel = self.velocity()
        self.acc = np.zeros_like(self.pos)
        self.rates = np.zeros_like(self.pos)

    def velocity(self) -> np.ndarray:
        c = np.cos(self.gamma)
        return self.v[:, None] * np.stack([np.sin(self.psi) * c, np.cos(self.psi) * c, np.sin(self.gamma)], -1)

    def step(self, phi_cmd: np.ndarray, gamma_cmd: np.ndarray, dv: np.ndarray) -> None:
        """Advance one decision step (1 s) towards the commanded bank and flight path angle."""
        h = 1.0 / SUBSTEPS
        phi0, gamma0, psi0 = self.phi.copy(), self.gamma.copy(), self.psi.copy()
        vel0 = self.velocity()
        for _ in range(SUBSTEPS):
            self.phi += np.clip(phi_cmd - self.phi, -1.5 * h, 1.5 * h)  # roll rate limit ~86 deg/s
            self.gamma += np.clip(gamma_cmd - self.gamma, -0.25 * h, 0.25 * h)
            self.v = np.clip(self.v + dv * h, 120.0, 320.0)
            self.psi += G * np.tan(self.phi) / self.v * h
            self.pos += self.velocity() * h
        self.acc = self.velocity() - vel0  # per 1 s: dv/dt
        # Body rates (p, q, r) approximated from the Euler-angle changes over the step.
        dpsi = (self.psi - psi0 + np.pi) % (2 * np.pi) - np.pi
        self.rates = np.stack([self.phi - phi0, self.gamma - gamma0, dpsi], -1)

    def half_state(self, thrust: np.ndarray) -> np.ndarray:
        """The EJ half of the state [n, 19] (jetx.trainer.flight.state)."""
        fwd, up = _attitude(self.psi, self.gamma, self.phi)
        return np.concatenate([self.pos, self.velocity(), self.acc, self.rates, fwd, up, thrust[:, None]], axis=-1)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _fly(task: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """States [n, T_max + 1, 37] and lengths [n] of n synthetic episodes of `task`."""
    t_max = 25 if task == "land" else 20
    quality = rng.uniform(0.0, 1.0, n)  # 1 = smooth, accurate pilot; 0 = sloppy
    noise = (1.0 - quality) * 0.6
    if task == "land":
        ej = _Flyer(
            np.stack([rng.uniform(-600, 600, n), rng.uniform(-4200, -2600, n), rng.uniform(200, 450, n)], -1),
            rng.uniform(120, 150, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.05, 0.02, n),
        )
        rj = np.stack([static_reference((0.0, 0.0, 0.0), 0.0, 0.05, t_max)[::RJ_SUBSTEPS]] * n)
    else:
        alt0 = rng.uniform(700, 2200, n)
        psi0 = rng.uniform(-np.pi, np.pi, n)
        ej = _Flyer(np.stack([np.zeros(n), np.zeros(n), alt0], -1), rng.uniform(200, 240, n), psi0, np.zeros(n))
        if task == "follow":  # RJ on a straight level path, opposite to EJ's initial heading, offset aside
            side = rng.choice([-1.0, 1.0], n) * rng.uniform(1500, 3000, n)
            start = np.stack([side * np.cos(psi0), -side * np.sin(psi0), alt0 + rng.uniform(-300, 300, n)], -1)
            rj = np.stack([straight_reference(start[i], psi0[i] + np.pi, 170.0, t_max)[::RJ_SUBSTEPS]
                           for i in range(n)])
        else:  # chase: RJ ahead, manoeuvring at random
            ahead = rng.uniform(400, 900, n)
            start = ej.pos + ahead[:, None] * np.stack([np.sin(psi0), np.cos(psi0), np.zeros(n)], -1)
            start[:, 2] += rng.uniform(-200, 100, n)
            rj = np.stack([chase_reference(rng, tuple(start[i]), psi0[i], 210.0, t_max, 0.0)[::RJ_SUBSTEPS]
                           for i in range(n)])
    thrust = rng.uniform(40e3, 70e3, n)
    states = np.zeros((n, t_max + 1, STATE_DIM))
    states[:, 0] = np.concatenate([ej.half_state(thrust), rj[:, 0]], -1)
    for t in range(t_max):
        d = rj[:, t, 0:3] - ej.pos
        bearing = np.arctan2(d[:, 0], d[:, 1])
        dist_h = np.hypot(d[:, 0], d[:, 1])
        if task == "land":  # line up with the runway (+y) while descending to the touchdown point
            target_psi = np.clip(-0.002 * ej.pos[:, 0], -0.6, 0.6)
            gamma_cmd = np.arctan2(-ej.pos[:, 2], np.maximum(dist_h, 200.0)) * (0.6 + 0.5 * quality)
            dv = -1.0 * np.ones(n)
        else:
            target_psi = bearing
            alt_goal = rj[:, t, 2]
            gamma_cmd = np.clip(0.002 * (alt_goal - ej.pos[:, 2]), -0.35, 0.35)
            dv = np.clip(0.02 * (dist_h - 300.0), -8.0, 8.0) if task == "chase" else np.zeros(n)
        err = _wrap(target_psi - ej.psi)
        phi_cmd = np.clip((0.8 + quality) * 1.4 * err + noise * rng.normal(0, 0.5, n), -1.2, 1.2)
        gamma_cmd = gamma_cmd + noise * rng.normal(0, 0.08, n)
        thrust = np.clip(thrust + rng.normal(0, 3e3, n) * (1 + 2 * noise), 20e3, 110e3)
        ej.step(phi_cmd, gamma_cmd, dv)
        states[:, t + 1] = np.concatenate([ej.half_state(thrust), rj[:, t + 1]], -1)
    lengths = np.full(n, t_max)
    if task == "land":  # episodes end when EJ passes RJ along the runway axis
        passed = states[:, 1:, 1] > 0.0
        first = np.where(passed.any(1), passed.argmax(1) + 1, t_max)
        lengths = np.maximum(first, 3)
    return states, lengths


def _build_tree(spec: Any, X: np.ndarray, names: tuple[str, ...]) -> RewardTree:
    """A RewardTree from a nested spec, with quantile thresholds over the rows that reach each node."""
    feature, threshold, left, right = [], [], [], []

    def add(node_spec: Any, rows: np.ndarray) -> int:
        idx = len(feature)
        feature.append(-1)
        threshold.append(np.nan)
        left.append(-1)
        right.append(-1)
        if node_spec is None:
            return idx
        name, q, lspec, rspec = node_spec
        col = X[rows, FEATURE_INDEX[name]] if rows.size else np.zeros(1)
        thr = float(f"{float(np.quantile(col, q)):.3g}")  # round like a person would read it
        feature[idx] = names.index(name)
        threshold[idx] = thr
        go_left = X[rows, FEATURE_INDEX[name]] < thr
        left[idx] = add(lspec, rows[go_left])
        right[idx] = add(rspec, rows[~go_left])
        return idx

    add(spec, np.arange(X.shape[0]))
    n = len(feature)
    return RewardTree(names, feature, threshold, left, right, np.zeros(n))


def _with_leaf_values(tree: RewardTree, X: np.ndarray, r: np.ndarray, traj: np.ndarray,
                      g: dict[int, float], fit_info: dict[str, Any]) -> RewardTree:
    """The same structure with each leaf rewarding the mean oracle reward of its timesteps (and provenance)."""
    nodes = tree.apply_nodes(X)
    value = np.zeros(tree.n_nodes)
    provenance: dict[int, LeafProvenance] = {}
    for node in range(tree.n_nodes):
        mask = nodes == node
        if tree.feature[node] < 0:
            value[node] = float(r[mask].mean()) if mask.any() else 0.0
            ids, counts = np.unique(traj[mask], return_counts=True)
            provenance[int(tree.leaf_id[node])] = LeafProvenance(
                ids, counts, np.array([g[int(i)] for i in ids], dtype=np.float64)
            )
    # Internal nodes: reward of their merged leaf = mean over every row below them.
    for node in tree.preorder()[::-1]:
        if tree.feature[node] >= 0:
            below = np.isin(nodes, _subtree(tree, node))
            value[node] = float(r[below].mean()) if below.any() else 0.0
    return RewardTree(tree.feature_names, tree.feature, tree.threshold, tree.left, tree.right, value,
                      provenance=provenance, fit_info=fit_info)


def _subtree(tree: RewardTree, node: int) -> list[int]:
    out, stack = [], [node]
    while stack:
        n = stack.pop()
        out.append(n)
        if tree.feature[n] >= 0:
            stack += [int(tree.left[n]), int(tree.right[n])]
    return out


def make_sample_run(run_dir: str | Path, task: str = "chase", n_trajectories: int = 200,
                    seed: int = 0) -> Path:
    """Write a synthetic run (see the module docstring) to `run_dir` and return the folder.

    It holds `n_trajectories` trajectories (ids 0.., episode = id) and two reward-tree updates: update 1 a
    single-leaf tree after the first episode, update 2 the hand-built tree after the last. Stored per-step
    leaf ids are those of update 2. JetxError if a run already exists there or `task` is unknown.
    """
    if task not in _TREE_SPECS:
        raise JetxError(f"unknown task {task!r}; tasks are: {', '.join(sorted(_TREE_SPECS))}")
    if n_trajectories < 1:
        raise JetxError(f"a sample run needs at least 1 trajectory, got {n_trajectories}")
    rng = np.random.default_rng(seed)
    states, lengths = _fly(task, n_trajectories, rng)
    trajs: list[Trajectory] = []
    for i in range(n_trajectories):
        s = states[i, : lengths[i] + 1]
        f = np.asarray(features(s[:-1], s[1:]))
        r = np.asarray(oracle_reward(task, f))
        end = "passed_touchdown" if task == "land" and lengths[i] < 25 else "time_limit"
        trajs.append(Trajectory(task=task, states=s, actions=np.zeros((lengths[i], 4)), features=f,
                                oracle_rewards=r, seed=seed * 100000 + i, end_reason=end,
                                info={"policy": "synthetic"}))
    X = np.concatenate([t.features for t in trajs])
    R = np.concatenate([t.oracle_rewards for t in trajs])
    owner = np.concatenate([np.full(t.length, i) for i, t in enumerate(trajs)])
    g = {i: t.oracle_return for i, t in enumerate(trajs)}
    shape = _build_tree(_TREE_SPECS[task], X, FEATURE_NAMES)
    tree = _with_leaf_values(shape, X, R, owner, g, {"synthetic": True})
    first = RewardTree.single_leaf(FEATURE_NAMES, float(trajs[0].oracle_rewards.mean()))
    config = {"task": task, "model": "tree", "seed": seed, "synthetic": True,
              "note": "jetx.viz.scene.sample_run: synthetic geometry, not flown by the simulator"}
    store = RunStore.create(run_dir, config)
    try:
        for i, t in enumerate(trajs):
            store.add_trajectory(t, episode=i, leaf_ids=tree.apply(t.features))
        store.add_update(1, "tree", tree=first, info={"synthetic": True})
        store.add_update(n_trajectories, "tree", tree=tree, info={"synthetic": True})
        store.set_status("finished")
    finally:
        store.close()
    return Path(run_dir)
