"""The NN reward-model baseline of the paper (section "Experiments and Results", after PEBBLE).

Architecture and training follow the paper exactly where it speaks:

* an MLP of 3 hidden layers x 256 units with leaky ReLU activations and one linear output, mapping one
  transition's F features to its reward;
* updated after every episode by M = 100 Adam steps (lr 3e-4), each on a minibatch of B = 32 preferences
  drawn uniformly without replacement from the whole graph (all of them when fewer than 32);
* loss: Bradley-Terry negative log-likelihood on *summed* predicted rewards (trajectory returns),
  ``-(p log sigmoid(G_a - G_b) + (1 - p) log sigmoid(G_b - G_a))`` with the soft label ``p`` = P(a preferred
  to b), averaged over the minibatch (the Bradley-Terry temperature is absorbed into the reward scale);
* never reset: the same network and the same Adam moments carry over from update to update.

Inputs (``NNConfig.input_scaling``; the paper is silent, the authors fed raw features): ``"raw"`` feeds
the features as they are; ``"running"`` standardises each feature, ``(x - mean) / std``, with the mean
and std of all transitions available at that update, recomputed at every update; ``"frozen"`` measures
them once, at the first update that has preferences, and keeps them (jetx's earlier choice: on the
first two flights the std came out 1.2-2.6x too small, and later ``g_force`` reached |z| of 30-45).
Features that are constant get std 1. docs/training.md gives the measurement behind the default.

Output normalisation (``NNConfig.output_norm``, the authors' code): after every update the network's
per-transition outputs r over all transitions so far are shifted to a common sign and divided by their
standard deviation, ``(r - min r) / std r`` (``output_sign="positive"``) or ``(r - max r) / std r``
(``"negative"``, Land's, whose oracle rewards are all negative and whose episodes end early at
touchdown), and `predict` returns that. It keeps the planner's elite weights ``exp(0.5 dR)`` on the same
scale as a reward tree's (whose return estimates are normalised the same way); training continues on
the raw network. A positive rescale keeps every pairwise preference prediction; the common-sign shift
keeps those between trajectories of equal length (every Follow and Chase pair: failures are padded to
the step limit); between different lengths (Land's) it adds one amount per step, so it can change them:
afterwards every reward has the common sign, and under Land's negative one each extra step costs, as
with the oracle's all-negative rewards.

Training cost: each minibatch gathers the transitions of the trajectories it touches, once per
trajectory however many of its preferences name it, with no padding; the repeats of an absorbing
failure's last transition (`jetx.trainer.flight.tasks.fly_episode`) go through the network once, with
their count as a weight. The segment sums give the returns. Same function and gradients as summing
every row of both trajectories of every preference; the rows saved depend on the data (crashes,
Land's early touchdowns; benchmarks/bench_nn.py, docs/training.md).

Determinism: the initial weights come from ``seed`` alone (forked torch RNG, global state untouched); the
minibatches come from the numpy generator passed to `update`. With the same thread count the same inputs
give bit-identical weights, which is what lets a resumed online run end exactly like an uninterrupted one.

(De)serialisation: `to_bytes` / `from_bytes` use ``torch.save`` of plain tensors and numbers (loaded with
``weights_only=True``, never arbitrary pickles); ``optimizer=False`` leaves the Adam moments out (about a
third of the size: ~0.56 MB of float32 weights), which is how the run store keeps every update.
"""

from __future__ import annotations

import io
import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from jetx.errors import JetxError
from jetx.trainer.arrays import Array, is_torch

FORMAT = "jetx.nn_reward"
FORMAT_VERSION = 2  # 2: input_scaling, output normalisation; version-1 files load as 'frozen', unnormalised
INPUT_SCALINGS = ("raw", "running", "frozen")
OUTPUT_SIGNS = ("positive", "negative")


@dataclass(frozen=True)
class NNConfig:
    """Hyperparameters of the NN baseline (paper section "Experiments and Results", after PEBBLE).

    Attributes:
        hidden: units per hidden layer (paper: 256).
        layers: hidden layers (paper: 3).
        negative_slope: leaky ReLU slope for x < 0 (torch's default 0.01; the paper names no value).
        lr: Adam learning rate (paper: 3e-4).
        minibatches: gradient steps per update, M (paper: 100).
        batch_size: preferences per minibatch, B (paper: 32).
        input_scaling: 'raw', 'running' or 'frozen' (module docstring; the authors: raw; 'running'
            predicted held-out preferences better, docs/training.md).
        output_norm: shift and scale the outputs after every update (module docstring; the authors: on).
    """

    hidden: int = 256
    layers: int = 3
    negative_slope: float = 0.01
    lr: float = 3e-4
    minibatches: int = 100
    batch_size: int = 32
    input_scaling: str = "running"
    output_norm: bool = True

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "minibatches", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise JetxError(f"NN reward model: {name} must be >= 1 (got {getattr(self, name)})")
        if not self.lr > 0:
            raise JetxError(f"NN reward model: lr must be > 0 (got {self.lr})")
        if self.input_scaling not in INPUT_SCALINGS:
            raise JetxError(f"NN reward model: input_scaling must be one of {', '.join(INPUT_SCALINGS)}, "
                            f"got {self.input_scaling!r}")


class NNRewardModel:
    """An MLP reward over transition features, learnt from preferences by Bradley-Terry NLL.

    Satisfies `jetx.trainer.reward.models.RewardModel`: `feature_names` and `predict` ([..., F] ->
    [...], numpy in -> numpy out, torch in -> torch out, batched).

    Args:
        feature_names: the F feature names, in input column order.
        seed: seed of the initial weights.
        config: hyperparameters (defaults: the paper's).
        output_sign: 'positive' or 'negative', the common sign of the normalised outputs.

    Attributes:
        mean, std: input scaling [F] (0 and 1 for raw inputs).
        out_shift, out_scale: `predict` returns (raw output - out_shift) / out_scale (0 and 1 until the
            first update with preferences, or without output normalisation).
    """

    def __init__(self, feature_names: Sequence[str], seed: int = 0, config: NNConfig | None = None,
                 output_sign: str = "positive") -> None:
        self.feature_names = list(feature_names)
        self.config = config or NNConfig()
        self.seed = int(seed)
        if output_sign not in OUTPUT_SIGNS:
            raise JetxError(f"NN reward model: output_sign must be one of {', '.join(OUTPUT_SIGNS)}, "
                            f"got {output_sign!r}")
        self.output_sign = output_sign
        n_in = len(self.feature_names)
        if n_in == 0:
            raise JetxError("NN reward model needs at least one feature")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            mods: list[nn.Module] = []
            width = n_in
            for _ in range(self.config.layers):
                mods += [nn.Linear(width, self.config.hidden), nn.LeakyReLU(self.config.negative_slope)]
                width = self.config.hidden
            mods.append(nn.Linear(width, 1))
            self.net = nn.Sequential(*mods)
        self.mean = torch.zeros(n_in)
        self.std = torch.ones(n_in)
        self.normalised = False  # True once an update has set mean/std ('running', 'frozen')
        self.out_shift = 0.0
        self.out_scale = 1.0
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        self.n_updates = 0  # training updates done (updates without preferences do not count)
        self.n_steps = 0  # gradient steps done

    # -- prediction ----------------------------------------------------------------------------------

    def _scale_inputs(self, x: Tensor) -> Tensor:
        return x if self.config.input_scaling == "raw" else (x - self.mean) / self.std

    def _forward(self, x: Tensor) -> Tensor:
        """Normalised rewards [...] of float32 features [..., F] (what `predict` returns)."""
        r = self.net(self._scale_inputs(x)).squeeze(-1)
        if self.out_shift != 0.0 or self.out_scale != 1.0:
            r = (r - self.out_shift) / self.out_scale
        return r

    def raw_predict(self, feats: np.ndarray) -> np.ndarray:
        """The network's own outputs (before output normalisation), float64 [...] of features [..., F]."""
        x = torch.from_numpy(np.asarray(feats, dtype=np.float32))
        with torch.no_grad():
            return self.net(self._scale_inputs(x)).squeeze(-1).numpy().astype(np.float64)

    def predict(self, feats: Array) -> Array:
        """Per-transition rewards: [..., F] -> [...] (numpy -> float64 numpy, torch -> torch of its dtype)."""
        if is_torch(feats):
            if feats.shape[-1] != len(self.feature_names):
                raise JetxError(f"NN reward model expects {len(self.feature_names)} features, got {feats.shape[-1]}")
            x = feats.to(torch.float32)
            if feats.requires_grad:
                return self._forward(x).to(feats.dtype)
            with torch.no_grad():
                return self._forward(x).to(feats.dtype)
        arr = np.asarray(feats, dtype=np.float32)
        if arr.shape[-1] != len(self.feature_names):
            raise JetxError(f"NN reward model expects {len(self.feature_names)} features, got {arr.shape[-1]}")
        with torch.no_grad():
            return self._forward(torch.from_numpy(arr)).numpy().astype(np.float64)

    def returns(self, X: np.ndarray, traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-trajectory predicted returns: (sorted unique ids, summed rewards)."""
        ids, inv = np.unique(np.asarray(traj), return_inverse=True)
        r = self.predict(X)
        return ids, np.bincount(inv, weights=r, minlength=ids.shape[0])

    # -- training ------------------------------------------------------------------------------------

    def update(
        self, X: np.ndarray, traj: np.ndarray, a: np.ndarray, b: np.ndarray, p: np.ndarray,
        rng: np.random.Generator,
    ) -> dict[str, Any]:
        """One update: M Adam steps on minibatches of B preferences (no-op without preferences), then the
        output normalisation.

        Args:
            X, traj: features [n, F] and trajectory ids [n] of all trajectories (the architecture contract).
            a, b, p: preferences; p = P(a preferred to b) in [0, 1].
            rng: source of the minibatch draws.

        Returns:
            {'loss_nll_first', 'loss_nll_last': mean minibatch NLL of the first and last step (nats, on
             the raw outputs), 'steps': gradient steps taken, 'rows': transitions through the network
             over all steps, 'rows_with_repeats': the same counting every absorbing repeat,
             'rows_per_step_max': the largest minibatch, 'out_shift', 'out_scale'}.
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        p = np.asarray(p, dtype=np.float64)
        n_prefs = a.shape[0]
        if n_prefs == 0:
            return {"loss_nll_first": None, "loss_nll_last": None, "steps": 0, "rows": 0}
        X = np.ascontiguousarray(X, dtype=np.float32)
        traj = np.asarray(traj, dtype=np.int64)
        if X.ndim != 2 or X.shape[1] != len(self.feature_names) or traj.shape != (X.shape[0],):
            raise JetxError(f"NN reward model: X must be [n, {len(self.feature_names)}] with traj [n]")
        ids, starts, lengths = _segments(traj)
        pos = {int(t): k for k, t in enumerate(ids)}
        try:
            ia = np.array([pos[int(t)] for t in a], dtype=np.int64)
            ib = np.array([pos[int(t)] for t in b], dtype=np.int64)
        except KeyError as exc:
            raise JetxError(f"NN reward model: a preference names trajectory {exc.args[0]}, which has no features")
        scaling = self.config.input_scaling
        if scaling == "running" or (scaling == "frozen" and not self.normalised):
            self._set_input_scaling(X)
        X_t = self._scale_inputs(torch.from_numpy(X))
        kept, weight = _absorbing_tails(X, starts, lengths)
        weight_t = torch.from_numpy(weight)
        p_t = torch.from_numpy(p.astype(np.float32))
        bs = min(self.config.batch_size, n_prefs)
        losses, rows_total, rows_all, rows_max = [], 0, 0, 0
        self.net.train()
        for _ in range(self.config.minibatches):
            idx = rng.choice(n_prefs, size=bs, replace=False)
            # Each trajectory the minibatch touches goes through the network once, without padding.
            used, inv = np.unique(np.concatenate([ia[idx], ib[idx]]), return_inverse=True)
            rows, seg = _rows_of(starts[used], kept[used])
            rows_t, seg_t = torch.from_numpy(rows), torch.from_numpy(seg)
            r = self.net(X_t.index_select(0, rows_t)).squeeze(-1) * weight_t.index_select(0, rows_t)
            g = torch.zeros(used.shape[0], dtype=r.dtype).index_add(0, seg_t, r)
            inv_t = torch.from_numpy(inv)
            logits = g.index_select(0, inv_t[:bs]) - g.index_select(0, inv_t[bs:])
            loss = nn.functional.binary_cross_entropy_with_logits(logits, p_t[torch.from_numpy(idx)])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            losses.append(float(loss.detach()))
            rows_total += rows.shape[0]
            rows_all += int(lengths[used].sum())
            rows_max = max(rows_max, rows.shape[0])
        self.net.eval()
        self.n_updates += 1
        self.n_steps += self.config.minibatches
        if self.config.output_norm:
            with torch.no_grad():
                self._set_output_scaling(self.net(X_t).squeeze(-1))
        return {"loss_nll_first": losses[0], "loss_nll_last": losses[-1], "steps": self.config.minibatches,
                "rows": rows_total, "rows_with_repeats": rows_all, "rows_per_step_max": rows_max,
                "out_shift": self.out_shift,
                "out_scale": self.out_scale}

    def _set_input_scaling(self, X: np.ndarray) -> None:
        mean = X.mean(axis=0, dtype=np.float64)
        std = X.std(axis=0, dtype=np.float64)
        std = np.where(std > 1e-6 * (1.0 + np.abs(mean)), std, 1.0)  # constant features: leave the scale
        self.mean = torch.from_numpy(mean.astype(np.float32))
        self.std = torch.from_numpy(std.astype(np.float32))
        self.normalised = True

    def _set_output_scaling(self, r: Tensor) -> None:
        """Shift and scale of the raw outputs `r` [n] over all transitions (module docstring)."""
        r64 = r.double()
        shift = float(r64.min() if self.output_sign == "positive" else r64.max())
        scale = float(r64.std(correction=0))
        self.out_shift = shift
        self.out_scale = scale if math.isfinite(scale) and scale > 1e-12 else 1.0

    # -- (de)serialisation ---------------------------------------------------------------------------

    def to_bytes(self, optimizer: bool = True) -> bytes:
        """The model as bytes (``torch.save`` of tensors and numbers); ``optimizer`` keeps Adam's moments."""
        payload: dict[str, Any] = {
            "format": FORMAT, "version": FORMAT_VERSION, "feature_names": list(self.feature_names),
            "config": asdict(self.config), "seed": self.seed, "normalised": self.normalised,
            "output_sign": self.output_sign, "out_shift": self.out_shift, "out_scale": self.out_scale,
            "mean": self.mean.clone(), "std": self.std.clone(), "state_dict": self.net.state_dict(),
            "n_updates": self.n_updates, "n_steps": self.n_steps,
            "optimizer": self.optimizer.state_dict() if optimizer else None,
        }
        buf = io.BytesIO()
        torch.save(payload, buf)
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "NN reward model") -> "NNRewardModel":
        """Rebuild a model saved by `to_bytes`; JetxError naming `source` if the bytes are not one."""
        try:
            payload = torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
        except Exception as exc:  # torch raises many types for garbage input
            raise JetxError(f"{source}: not a saved NN reward model ({type(exc).__name__})")
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            raise JetxError(f"{source}: not a saved NN reward model")
        if int(payload.get("version", 0)) > FORMAT_VERSION:
            raise JetxError(
                f"{source}: NN reward model format version {payload['version']} is newer than this jetx "
                f"supports ({FORMAT_VERSION}); upgrade jetx"
            )
        config = dict(payload["config"])
        if int(payload.get("version", 1)) < 2:  # standardised once, outputs never rescaled
            config.update(input_scaling="frozen", output_norm=False)
        model = cls(payload["feature_names"], seed=payload["seed"], config=NNConfig(**config),
                    output_sign=payload.get("output_sign", "positive"))
        model.net.load_state_dict(payload["state_dict"])
        model.net.eval()
        model.mean, model.std = payload["mean"], payload["std"]
        model.normalised = bool(payload["normalised"])
        model.out_shift = float(payload.get("out_shift", 0.0))
        model.out_scale = float(payload.get("out_scale", 1.0))
        model.n_updates, model.n_steps = int(payload["n_updates"]), int(payload["n_steps"])
        if payload.get("optimizer") is not None:
            model.optimizer.load_state_dict(payload["optimizer"])
        return model


def _segments(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ids, start rows, lengths) of the contiguous trajectory blocks in `traj` (ids must not repeat)."""
    if traj.shape[0] == 0:
        raise JetxError("NN reward model: no features to train on")
    change = np.flatnonzero(np.diff(traj)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [traj.shape[0]]]))
    ids = traj[starts]
    if np.unique(ids).shape[0] != ids.shape[0]:
        raise JetxError("NN reward model: rows of one trajectory must be contiguous")
    return ids, starts, lengths


def _absorbing_tails(X: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows to evaluate per trajectory and a weight per row [n]: a trajectory whose last c rows are equal
    (an absorbing failure's padding) keeps its first length - c + 1 rows, the last of them weighing c."""
    kept = lengths.copy()
    weight = np.ones(X.shape[0], dtype=np.float32)
    last = X[starts + lengths - 1]
    for k, (s, n) in enumerate(zip(starts, lengths)):
        same = np.all(X[s:s + n] == last[k], axis=1)
        c = n - int(np.flatnonzero(~same)[-1]) - 1 if not same.all() else n
        if c > 1:
            kept[k] = n - c + 1
            weight[s + n - c] = c
    return kept, weight


def _rows_of(starts: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of blocks (start, count), concatenated, and each row's block number."""
    total = int(counts.sum())
    seg = np.repeat(np.arange(counts.shape[0]), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return starts[seg] + offsets, seg
