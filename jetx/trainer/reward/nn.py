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

Input normalisation (the paper is silent): features come in very different units (lengths in oracle units
of tens to hundreds, angles in radians, thrust in kN), so inputs are standardised per feature,
``(x - mean) / std``. The mean and std are measured once, on all features of the trajectories available at
the first update that has preferences, and then frozen (stored with the weights), so the function the
network computes never shifts under it between updates; features that were constant then get std 1.
Before that first training update the network is untrained and sees raw features (the first episode's
agent plans on this arbitrary reward, which makes its flight an exploratory one, as with a one-leaf tree).

Determinism: the initial weights come from ``seed`` alone (forked torch RNG, global state untouched); the
minibatches come from the numpy generator passed to `update`. With the same thread count the same inputs
give bit-identical weights, which is what lets a resumed online run end exactly like an uninterrupted one.

(De)serialisation: `to_bytes` / `from_bytes` use ``torch.save`` of plain tensors and numbers (loaded with
``weights_only=True``, never arbitrary pickles); ``optimizer=False`` leaves the Adam moments out (about a
third of the size: ~0.56 MB of float32 weights), which is how the run store keeps every update.
"""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from jetx.errors import JetxError
from jetx.trainer.arrays import Array, is_torch

FORMAT = "jetx.nn_reward"
FORMAT_VERSION = 1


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
    """

    hidden: int = 256
    layers: int = 3
    negative_slope: float = 0.01
    lr: float = 3e-4
    minibatches: int = 100
    batch_size: int = 32

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "minibatches", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise JetxError(f"NN reward model: {name} must be >= 1 (got {getattr(self, name)})")
        if not self.lr > 0:
            raise JetxError(f"NN reward model: lr must be > 0 (got {self.lr})")


class NNRewardModel:
    """An MLP reward over transition features, learnt from preferences by Bradley-Terry NLL.

    Satisfies `jetx.trainer.reward.models.RewardModel`: `feature_names` and `predict` ([..., F] ->
    [...], numpy in -> numpy out, torch in -> torch out, batched).

    Args:
        feature_names: the F feature names, in input column order.
        seed: seed of the initial weights.
        config: hyperparameters (defaults: the paper's).
    """

    def __init__(self, feature_names: Sequence[str], seed: int = 0, config: NNConfig | None = None) -> None:
        self.feature_names = list(feature_names)
        self.config = config or NNConfig()
        self.seed = int(seed)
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
        self.normalised = False  # becomes True (and mean/std frozen) at the first training update
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        self.n_updates = 0  # training updates done (updates without preferences do not count)
        self.n_steps = 0  # gradient steps done

    # -- prediction ----------------------------------------------------------------------------------

    def _forward(self, x: Tensor) -> Tensor:
        """Rewards [...] of float32 features [..., F]."""
        return self.net((x - self.mean) / self.std).squeeze(-1)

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
        """One update: M Adam steps on minibatches of B preferences (no-op without preferences).

        Args:
            X, traj: features [n, F] and trajectory ids [n] of all trajectories (the architecture contract).
            a, b, p: preferences; p = P(a preferred to b) in [0, 1].
            rng: source of the minibatch draws.

        Returns:
            {'loss_nll_first', 'loss_nll_last': mean minibatch NLL of the first and last step (nats),
             'steps': gradient steps taken}.
        """
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        p = np.asarray(p, dtype=np.float64)
        n_prefs = a.shape[0]
        if n_prefs == 0:
            return {"loss_nll_first": None, "loss_nll_last": None, "steps": 0}
        X = np.asarray(X, dtype=np.float32)
        traj = np.asarray(traj, dtype=np.int64)
        if X.ndim != 2 or X.shape[1] != len(self.feature_names) or traj.shape != (X.shape[0],):
            raise JetxError(f"NN reward model: X must be [n, {len(self.feature_names)}] with traj [n]")
        if not self.normalised:
            self._freeze_normalisation(X)
        # Trajectories as a padded [n_traj, T_max, F] block with a mask, so a minibatch is one gather.
        ids, starts, lengths = _segments(traj)
        pos = {int(t): k for k, t in enumerate(ids)}
        try:
            ia = np.array([pos[int(t)] for t in a], dtype=np.int64)
            ib = np.array([pos[int(t)] for t in b], dtype=np.int64)
        except KeyError as exc:
            raise JetxError(f"NN reward model: a preference names trajectory {exc.args[0]}, which has no features")
        t_max = int(lengths.max())
        padded = np.zeros((ids.shape[0], t_max, X.shape[1]), dtype=np.float32)
        mask = np.zeros((ids.shape[0], t_max), dtype=np.float32)
        for k, (s, n) in enumerate(zip(starts, lengths)):
            padded[k, :n] = X[s:s + n]
            mask[k, :n] = 1.0
        padded_t, mask_t = torch.from_numpy(padded), torch.from_numpy(mask)
        ia_t, ib_t, p_t = torch.from_numpy(ia), torch.from_numpy(ib), torch.from_numpy(p.astype(np.float32))
        bs = min(self.config.batch_size, n_prefs)
        losses = []
        self.net.train()
        for _ in range(self.config.minibatches):
            idx = torch.from_numpy(rng.choice(n_prefs, size=bs, replace=False))
            # Only the trajectories this minibatch touches go through the network.
            used, inv = torch.unique(torch.cat([ia_t[idx], ib_t[idx]]), return_inverse=True)
            r = self._forward(padded_t[used]) * mask_t[used]
            g = r.sum(-1)
            logits = g[inv[:bs]] - g[inv[bs:]]
            loss = nn.functional.binary_cross_entropy_with_logits(logits, p_t[idx])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            losses.append(float(loss.detach()))
        self.net.eval()
        self.n_updates += 1
        self.n_steps += self.config.minibatches
        return {"loss_nll_first": losses[0], "loss_nll_last": losses[-1], "steps": self.config.minibatches}

    def _freeze_normalisation(self, X: np.ndarray) -> None:
        mean = X.mean(axis=0, dtype=np.float64)
        std = X.std(axis=0, dtype=np.float64)
        std = np.where(std > 1e-6 * (1.0 + np.abs(mean)), std, 1.0)  # constant features: leave the scale
        self.mean = torch.from_numpy(mean.astype(np.float32))
        self.std = torch.from_numpy(std.astype(np.float32))
        self.normalised = True

    # -- (de)serialisation ---------------------------------------------------------------------------

    def to_bytes(self, optimizer: bool = True) -> bytes:
        """The model as bytes (``torch.save`` of tensors and numbers); ``optimizer`` keeps Adam's moments."""
        payload: dict[str, Any] = {
            "format": FORMAT, "version": FORMAT_VERSION, "feature_names": list(self.feature_names),
            "config": asdict(self.config), "seed": self.seed, "normalised": self.normalised,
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
        model = cls(payload["feature_names"], seed=payload["seed"], config=NNConfig(**payload["config"]))
        model.net.load_state_dict(payload["state_dict"])
        model.net.eval()
        model.mean, model.std = payload["mean"], payload["std"]
        model.normalised = bool(payload["normalised"])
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
