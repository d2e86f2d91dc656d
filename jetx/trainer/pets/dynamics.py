"""Learnt dynamics for the PETS agent: an ensemble of MLPs predicting the 1 s change of the state.

Paper section "Model-based RL Algorithm": five networks, four hidden layers of 200 units each, pretrained on
uniform-random transitions and frozen during reward learning. Each member maps (state [37], action [4]) to
the change of the state over one decision step, ``next_state - state`` [37], in the SI units of
`jetx.trainer.flight.state`.

Member types (``DynamicsConfig.probabilistic``):

* probabilistic (default, as the paper describes PETS): each member outputs a Gaussian, mean and
  log-variance per output, trained by Gaussian negative log-likelihood; the log-variance is softly bounded
  to [``min_logvar``, ``max_logvar``] (in normalised output units) so that the NLL cannot run away by
  shrinking the variance of almost-deterministic outputs;
* deterministic (what the authors' code used): one output per state value, trained by mean squared error.

Normalisation: inputs and outputs are standardised with fixed statistics (mean, std) of the training
set, stored in the module's buffers and so in the weights file. The horizontal positions of both jets
(x, y of EJ and RJ) are not inputs by default: no task's dynamics depend on where in the horizontal plane
the jets are (the ground is flat, the reference jet never reacts to the ego jet), and a model that cannot
see them cannot mis-generalise to positions the random-policy data never reached. Their *changes* are
still predicted (from velocity and attitude).

Implementation: all members live in batched tensors (weights [E, in, out]); `step_all` runs every member
on its own batch with one `torch.baddbmm` per layer, `step` runs one member (TS1 planning) with
`torch.addmm`. For inference the input and output normalisation are folded into the first and last
layer (`fold`). `rollout`, the planner's path, predicts a whole horizon: the first layer's action part
for all steps in one matmul up front, then per step ~12 tensor ops (the hidden layers' matmul and ReLU
fused, the state written into one preallocated buffer). After a step the predicted state is clamped
into the training states' range (plus 10% of it; horizontal positions unbounded) and the four attitude
axes are re-normalised to unit length, which keeps multi-step rollouts in the region the model knows and
on the unit sphere.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from jetx.errors import JetxError
from jetx.paths import ASSETS_DIR
from jetx.trainer.flight.state import ACTION_DIM, EJ_FWD, EJ_UP, RJ_FWD, RJ_UP, STATE_DIM
from jetx.trainer.pets.fingerprint import sim_fingerprint

# State indices that are not model inputs by default: horizontal position of EJ (0, 1) and RJ (19, 20).
HORIZONTAL_POSITION_INDICES: tuple[int, ...] = (0, 1, 19, 20)

# Margin of the predicted-state clamp, as a share of each value's range in the training data.
STATE_BOUND_MARGIN = 0.1

# Indices of the four attitude unit vectors (EJ fwd, EJ up, RJ fwd, RJ up), 3 each.
_UNIT_VECTOR_INDICES: tuple[int, ...] = tuple(
    i for sl in (EJ_FWD, EJ_UP, RJ_FWD, RJ_UP) for i in range(sl.start, sl.stop)
)


def _addmm_relu() -> Any:
    """``torch._addmm_activation`` (bias, x, w) -> relu(bias + x @ w) in one call: an internal op of torch
    (since 1.13) with the arithmetic of addmm then relu_, one dispatch less per layer in `rollout`. None
    where this torch lacks it or it does not behave so (checked once, on a tiny case)."""
    fn = getattr(torch, "_addmm_activation", None)
    if fn is None:
        return None
    try:
        b, x = torch.tensor([0.5, -2.0]), torch.tensor([[1.0, -1.0], [2.0, 0.5]])
        w = torch.tensor([[1.0, 2.0], [3.0, -1.0]])
        ok = torch.equal(fn(b, x, w), torch.relu(torch.addmm(b, x, w)))
    except Exception:  # a changed signature or a missing kernel: use addmm and relu_
        return None
    return fn if ok else None


_ADDMM_RELU: Any = _addmm_relu()

# Hidden-layer nonlinearities: (out-of-place for training, in-place for inference).
ACTIVATIONS: dict[str, tuple[Any, Any]] = {
    "relu": (torch.relu, torch.relu_),
    "leaky_relu": (lambda h: nn.functional.leaky_relu(h, 0.01), lambda h: nn.functional.leaky_relu_(h, 0.01)),
    "silu": (nn.functional.silu, lambda h: nn.functional.silu(h, inplace=True)),
}


@dataclass(frozen=True)
class DynamicsConfig:
    """Architecture of the ensemble (stored in the weights file; the paper's sizes are the defaults).

    Attributes:
        n_members: ensemble size E (paper: 5).
        hidden: units per hidden layer (paper: 200).
        n_hidden_layers: hidden layers (paper: 4).
        probabilistic: Gaussian members trained by NLL (True) or deterministic ones trained by MSE.
        activation: hidden-layer nonlinearity, one of ACTIVATIONS ('relu' as the authors' code).
        min_logvar, max_logvar: soft bounds of the predicted log-variance, normalised output units.
        excluded_inputs: state indices not fed to the networks (horizontal positions, see module doc).
    """

    n_members: int = 5
    hidden: int = 200
    n_hidden_layers: int = 4
    probabilistic: bool = True
    activation: str = "relu"
    min_logvar: float = -12.0
    max_logvar: float = 1.0
    excluded_inputs: tuple[int, ...] = HORIZONTAL_POSITION_INDICES

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}")

    @property
    def input_indices(self) -> list[int]:
        """State indices fed to the networks, in order."""
        return [i for i in range(STATE_DIM) if i not in set(self.excluded_inputs)]

    @property
    def in_dim(self) -> int:
        """Network input width: kept state values plus the 4 actions."""
        return len(self.input_indices) + ACTION_DIM

    @property
    def out_dim(self) -> int:
        """Network output width: 37 means, plus 37 log-variances when probabilistic."""
        return STATE_DIM * (2 if self.probabilistic else 1)

    def to_dict(self) -> dict[str, Any]:
        """JSON/torch.save-friendly form."""
        d = asdict(self)
        d["excluded_inputs"] = list(self.excluded_inputs)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DynamicsConfig":
        """Inverse of `to_dict`."""
        d = dict(d)
        d["excluded_inputs"] = tuple(int(i) for i in d.get("excluded_inputs", HORIZONTAL_POSITION_INDICES))
        d.setdefault("activation", "relu")  # files written before the option existed were ReLU
        return cls(**d)


@dataclass
class _Folded:
    """Inference weights with the normalisation folded in.

    ``weights``/``biases``: hidden layers then the mean head, W [E, in, out] and b [E, 1, out];
    ``logvar_w``/``logvar_b``: the raw log-variance head (probabilistic members only, used when sampling);
    ``member_*``: the same per member as contiguous 2-D W [in, out] and b [out] (TS1 path, `addmm`).
    ``state_w``/``action_w``: the first layer's state rows [E, 37, out] and action rows [E, 4, out],
    ``member_state_w``/``member_action_w`` the same per member [37, out], [4, out] (`rollout`: the
    action part of every horizon step is one matmul up front, so a step needs no concatenation).
    ``bounded``: whether any state bound is finite (else `rollout` skips the clamp: it would change
    nothing), for the bound tensors identified by ``bounds_key`` (their ids and in-place versions).
    """

    weights: list[Tensor]
    biases: list[Tensor]
    logvar_w: Tensor | None
    logvar_b: Tensor | None
    member_weights: list[list[Tensor]] = field(default_factory=list)
    member_biases: list[list[Tensor]] = field(default_factory=list)
    member_logvar: list[tuple[Tensor, Tensor]] = field(default_factory=list)
    state_w: Tensor | None = None
    action_w: Tensor | None = None
    member_state_w: list[Tensor] = field(default_factory=list)
    member_action_w: list[Tensor] = field(default_factory=list)
    bounded: bool = True
    bounds_key: tuple = ()


class DynamicsEnsemble(nn.Module):
    """E MLPs predicting the state change over one 1 s decision step; see the module docstring.

    Buffers (saved with the weights): ``in_mean``, ``in_std`` [in_dim] (kept state values then the
    actions), ``out_mean``, ``out_std`` [37] (SI units of the state change).
    """

    def __init__(self, config: DynamicsConfig | None = None, seed: int = 0) -> None:
        super().__init__()
        self.config = config or DynamicsConfig()
        c = self.config
        sizes = [c.in_dim] + [c.hidden] * c.n_hidden_layers + [c.out_dim]
        gen = torch.Generator().manual_seed(seed)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # He-uniform per member, drawn independently: members start (and so end) different.
            bound = math.sqrt(6.0 / fan_in)
            w = (torch.rand(c.n_members, fan_in, fan_out, generator=gen) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(c.n_members, 1, fan_out)))
        self._act, self._act_ = ACTIVATIONS[c.activation]
        self.register_buffer("input_index", torch.tensor(c.input_indices, dtype=torch.long))
        self.register_buffer("in_mean", torch.zeros(c.in_dim))
        self.register_buffer("in_std", torch.ones(c.in_dim))
        self.register_buffer("out_mean", torch.zeros(STATE_DIM))
        self.register_buffer("out_std", torch.ones(STATE_DIM))
        self.register_buffer("unit_index", torch.tensor(_UNIT_VECTOR_INDICES, dtype=torch.long))
        # predicted states are clamped into the training states' range plus a margin (set_normalisation)
        self.register_buffer("state_low", torch.full((STATE_DIM,), float("-inf")))
        self.register_buffer("state_high", torch.full((STATE_DIM,), float("inf")))
        self._folded: _Folded | None = None
        self._renorm: tuple[Tensor, Tensor] = (torch.zeros(0), torch.zeros(0))  # set by fold()
        self.meta: dict[str, Any] = {}  # training metadata of a loaded weights file

    # --- normalisation ---------------------------------------------------------------------------

    @property
    def n_members(self) -> int:
        """Ensemble size E."""
        return self.config.n_members

    def set_normalisation(self, states: Tensor, actions: Tensor, next_states: Tensor) -> None:
        """Fix input/output statistics and state bounds from training transitions ([N, 37], [N, 4], [N, 37]).

        A (nearly) constant value gets std 1, so it normalises to a constant instead of blowing up.
        """
        self.set_state_bounds(torch.cat([states, next_states]))
        x = self.model_input(states, actions)
        d = next_states - states
        for name, data in (("in", x), ("out", d)):
            data = data.double()
            mean, std = data.mean(0), data.std(0)
            scale = data.abs().amax(0).clamp_min(1.0)
            std = torch.where(std > 1e-6 * scale, std, torch.ones_like(std))
            getattr(self, f"{name}_mean").copy_(mean.float())
            getattr(self, f"{name}_std").copy_(std.float())
        self._folded = None

    @torch.no_grad()
    def set_state_bounds(self, states: Tensor, margin: float = STATE_BOUND_MARGIN) -> None:
        """Clamp range of predicted states: the range of ``states`` [N, 37] widened by ``margin`` of it.

        Horizontal positions (not inputs) stay unbounded. Why: an open-loop rollout that leaves the
        training data compounds its error (a member can predict 10^4 kN of thrust ten steps out); the
        clamp keeps it in the region the model knows, which the planner's scores can still rank.
        """
        lo, hi = states.double().amin(0), states.double().amax(0)
        pad = margin * (hi - lo)
        lo, hi = (lo - pad).float(), (hi + pad).float()
        free = torch.tensor(self.config.excluded_inputs, dtype=torch.long)
        lo[free], hi[free] = float("-inf"), float("inf")
        self.state_low.copy_(lo)
        self.state_high.copy_(hi)

    def model_input(self, states: Tensor, actions: Tensor) -> Tensor:
        """Raw network input [..., in_dim]: the kept state values, then the actions."""
        return torch.cat([states.index_select(-1, self.input_index), actions], dim=-1)

    # --- training-time forward (normalised units) ----------------------------------------------

    def forward_normalised(self, x_n: Tensor) -> tuple[Tensor, Tensor | None]:
        """Per-member forward on normalised inputs [E, N, in_dim].

        Returns (mean [E, N, 37], log-variance [E, N, 37] or None), both in normalised output units.
        """
        h = x_n
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < n - 1:
                h = self._act(h)
        if not self.config.probabilistic:
            return h, None
        mean, raw = h[..., :STATE_DIM], h[..., STATE_DIM:]
        return mean, self._bound_logvar(raw)

    def _bound_logvar(self, raw: Tensor) -> Tensor:
        """Softly bound log-variances to [min_logvar, max_logvar] (smooth, so gradients never vanish)."""
        hi, lo = self.config.max_logvar, self.config.min_logvar
        lv = hi - nn.functional.softplus(hi - raw)
        return lo + nn.functional.softplus(lv - lo)

    def normalise_input(self, states: Tensor, actions: Tensor) -> Tensor:
        """Standardised network input [..., in_dim]."""
        return (self.model_input(states, actions) - self.in_mean) / self.in_std

    def normalise_delta(self, delta: Tensor) -> Tensor:
        """Standardised state change [..., 37]."""
        return (delta - self.out_mean) / self.out_std

    def loss(self, states: Tensor, actions: Tensor, next_states: Tensor) -> Tensor:
        """Per-member training loss on per-member batches [E, B, ...] -> [E].

        Probabilistic: Gaussian NLL (up to a constant, mean over outputs); deterministic: MSE; both in
        normalised output units.
        """
        mean, logvar = self.forward_normalised(self.normalise_input(states, actions))
        target = self.normalise_delta(next_states - states)
        err2 = (mean - target) ** 2
        if logvar is None:
            return err2.mean(dim=(1, 2))
        return (0.5 * (err2 * torch.exp(-logvar) + logvar)).mean(dim=(1, 2))

    def train(self, mode: bool = True) -> "DynamicsEnsemble":
        """Switch modes; the folded inference weights are rebuilt when next needed."""
        self._folded = None
        return super().train(mode)

    # --- inference (SI units) ---------------------------------------------------------------------

    @torch.no_grad()
    def fold(self) -> _Folded:
        """Build inference weights: normalisation folded into the first and last layer (cached).

        First layer: x_n = (x - m) / s, so W x_n + b = (W / s) x + (b - (m / s) W); excluded state values
        get zero rows, so the layer reads the full state directly (no index op while planning).
        Mean head: delta = out_n * s_out + m_out, folded into its weights and bias. The log-variance head
        is kept apart, so mean-only planning does not compute it.
        """
        if self._folded is not None:
            return self._folded
        c = self.config
        ws = [w.detach().float() for w in self.weights]
        bs = [b.detach().float() for b in self.biases]
        w0 = ws[0] / self.in_std[None, :, None]
        b0 = bs[0] - torch.einsum("i,eio->eo", self.in_mean / self.in_std, ws[0])[:, None, :]
        full = torch.zeros(c.n_members, STATE_DIM + ACTION_DIM, w0.shape[2])
        full[:, self.input_index] = w0[:, : len(c.input_indices)]
        full[:, STATE_DIM:] = w0[:, len(c.input_indices) :]
        ws[0], bs[0] = full, b0
        wl, bl = ws[-1], bs[-1]
        ws[-1] = wl[..., :STATE_DIM] * self.out_std
        bs[-1] = bl[..., :STATE_DIM] * self.out_std + self.out_mean
        lv_w = wl[..., STATE_DIM:].contiguous() if c.probabilistic else None
        lv_b = bl[..., STATE_DIM:].contiguous() if c.probabilistic else None
        ws = [w.contiguous() for w in ws]
        bs = [b.contiguous() for b in bs]
        folded = _Folded(ws, bs, lv_w, lv_b)
        folded.member_weights = [[w[e].contiguous() for w in ws] for e in range(c.n_members)]
        folded.member_biases = [[b[e, 0].contiguous() for b in bs] for e in range(c.n_members)]
        if lv_w is not None and lv_b is not None:
            folded.member_logvar = [(lv_w[e].contiguous(), lv_b[e, 0].contiguous()) for e in range(c.n_members)]
        folded.state_w = ws[0][:, :STATE_DIM].contiguous()
        folded.action_w = ws[0][:, STATE_DIM:].contiguous()
        folded.member_state_w = [folded.state_w[e].contiguous() for e in range(c.n_members)]
        folded.member_action_w = [folded.action_w[e].contiguous() for e in range(c.n_members)]
        # Unit-axis renormalisation as one small matmul: sq @ G sums the squares within each attitude
        # axis (and is 0 elsewhere), plus 1 for the other values, so nxt * rsqrt(.) only rescales axes.
        g = torch.zeros(STATE_DIM, STATE_DIM)
        add = torch.ones(STATE_DIM)
        for k in range(0, len(_UNIT_VECTOR_INDICES), 3):
            idx = list(_UNIT_VECTOR_INDICES[k : k + 3])
            for i in idx:
                g[idx, i] = 1.0
                add[i] = 1e-12
        self._renorm = (g, add)
        self._folded = folded
        return folded

    def _finish(self, states: Tensor, delta: Tensor, h: Tensor, logvar_head: tuple[Tensor, Tensor] | None,
                generator: torch.Generator | None) -> Tensor:
        """Next state = state + (sampled) change, attitude axes rescaled to unit length."""
        if generator is not None and logvar_head is not None:
            w, b = logvar_head
            raw = torch.baddbmm(b, h, w) if h.dim() == 3 else torch.addmm(b, h, w)
            std = torch.exp(0.5 * self._bound_logvar(raw)) * self.out_std
            delta = delta + std * torch.randn(delta.shape, generator=generator, dtype=delta.dtype)
        nxt = torch.clamp(states + delta, self.state_low, self.state_high)
        g, add = self._renorm
        return nxt * torch.rsqrt(torch.addmm(add, (nxt * nxt).reshape(-1, STATE_DIM), g)).view(nxt.shape)

    def step_all(self, states: Tensor, actions: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Next states from every member on its own batch: [E, N, 37], [E, N, 4] -> [E, N, 37].

        With ``generator`` (probabilistic members only) the change is sampled from each member's Gaussian;
        otherwise each member's mean is used.
        """
        f = self.fold()
        h = torch.cat([states, actions], dim=-1)
        n = len(f.weights)
        for i in range(n - 1):
            h = self._act_(torch.baddbmm(f.biases[i], h, f.weights[i]))
        delta = torch.baddbmm(f.biases[-1], h, f.weights[-1])
        head = (f.logvar_w, f.logvar_b) if f.logvar_w is not None else None
        return self._finish(states, delta, h, head, generator)  # type: ignore[arg-type]

    def step(
        self, states: Tensor, actions: Tensor, member: int, generator: torch.Generator | None = None
    ) -> Tensor:
        """Next states from one member: [N, 37], [N, 4] -> [N, 37] (TS1 planning path)."""
        f = self.fold()
        ws, bs = f.member_weights[member], f.member_biases[member]
        h = torch.cat([states, actions], dim=-1)
        n = len(ws)
        for i in range(n - 1):
            h = self._act_(torch.addmm(bs[i], h, ws[i]))
        delta = torch.addmm(bs[-1], h, ws[-1])
        head = f.member_logvar[member] if f.member_logvar else None
        return self._finish(states, delta, h, head, generator)

    def rollout(
        self, state: Tensor, actions: Tensor, member: int | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Open-loop predicted states of action sequences from one state, time-major.

        Args:
            state: the start state [37] (or one per candidate [N, 37]; with ``member`` None also [E, N, 37]).
            actions: action sequences [N, H, 4].
            member: the one member predicting every step (TS1), or None: every member propagates every
                candidate on its own trajectory (one particle per member).
            generator: sample each step's change from the members' Gaussians (probabilistic members
                only); None: the mean.

        Returns:
            [H + 1, N, 37] (``member`` given) or [H + 1, E, N, 37] (None): index 0 is ``state``, index
            h + 1 the state after action h. The same states as applying `step` / `step_all` H times
            (float rounding aside): the action part of the first layer is computed for all H steps in
            one matmul, and each step writes into one preallocated buffer.
        """
        f = self.fold()
        n, horizon = actions.shape[0], actions.shape[1]
        e = self.n_members
        lead = (n,) if member is not None else (e, n)
        out = torch.empty((horizon + 1, *lead, STATE_DIM), dtype=actions.dtype, device=actions.device)
        out[0] = state
        steps = out.unbind(0)
        if generator is not None and f.logvar_w is not None:
            # sampled dynamics: the per-step path, so the noise is drawn exactly as `step` / `step_all` do
            if member is None:
                acts = actions.unsqueeze(0).expand(e, *actions.shape)
                for h in range(horizon):
                    steps[h + 1].copy_(self.step_all(steps[h], acts[:, :, h], generator))
            else:
                for h in range(horizon):
                    steps[h + 1].copy_(self.step(steps[h], actions[:, h], member, generator))
            return out
        a_tm = actions.transpose(0, 1).reshape(horizon * n, ACTION_DIM)  # time-major rows
        if member is not None:
            ws, bs = f.member_weights[member], f.member_biases[member]
            w_state = f.member_state_w[member]
            # first layer's action part (and bias) of every step at once: [H, N, hidden]
            pre = torch.addmm(bs[0], a_tm, f.member_action_w[member]).view(horizon, n, -1).unbind(0)
            mm = torch.addmm
        else:
            ws, bs = f.weights, f.biases
            w_state = f.state_w
            pre = torch.matmul(a_tm.view(horizon, 1, n, ACTION_DIM), f.action_w).add_(bs[0]).unbind(0)
            mm = torch.baddbmm
        hidden = list(zip(bs[1:-1], ws[1:-1]))
        b_last, w_last = bs[-1], ws[-1]
        batched = member is None
        fused = not batched and self.config.activation == "relu" and _ADDMM_RELU is not None
        act = self._act_
        lo, hi = self.state_low, self.state_high
        key = (id(lo), lo._version, id(hi), hi._version)
        if f.bounds_key != key:  # the bounds are read live, as in `_finish`
            f.bounded, f.bounds_key = bool(torch.isfinite(lo).any() or torch.isfinite(hi).any()), key
        bounded = f.bounded
        g, add = self._renorm
        shape = steps[0].shape
        for h in range(horizon):
            s = steps[h]
            x = act(pre[h].baddbmm_(s, w_state) if batched else pre[h].addmm_(s, w_state))  # in place: no copy
            if fused:
                for b, w in hidden:
                    x = _ADDMM_RELU(b, x, w)
            else:
                for b, w in hidden:
                    x = act(mm(b, x, w))
            nxt = mm(b_last, x, w_last).add_(s)  # state + change
            if bounded:
                nxt = nxt.clamp_(lo, hi)
            # attitude axes to unit length, as in `_finish`
            if batched:
                scale = torch.addmm(add, (nxt * nxt).view(-1, STATE_DIM), g).rsqrt_().view(shape)
            else:
                scale = torch.addmm(add, nxt * nxt, g).rsqrt_()
            torch.mul(nxt, scale, out=steps[h + 1])
        return out

    def predict_next(self, states: Tensor, actions: Tensor) -> Tensor:
        """Every member's mean next state for one shared batch: [N, 37], [N, 4] -> [E, N, 37]."""
        e = self.n_members
        return self.step_all(
            states.unsqueeze(0).expand(e, *states.shape).contiguous(),
            actions.unsqueeze(0).expand(e, *actions.shape).contiguous(),
        )

    def extra_repr(self) -> str:
        c = self.config
        kind = "probabilistic" if c.probabilistic else "deterministic"
        return f"{c.n_members} x {c.n_hidden_layers} x {c.hidden} {c.activation}, {kind}"


# --- weights files ---------------------------------------------------------------------------------

WEIGHTS_FORMAT = "jetx.dynamics"
WEIGHTS_VERSION = 1


def default_weights_path(task: str) -> Path:
    """Where the shipped pretrained ensemble of ``task`` lives: ``jetx/assets/dynamics_<task>.pt``."""
    return ASSETS_DIR / f"dynamics_{task}.pt"


def save_dynamics(
    model: DynamicsEnsemble, path: str | Path, task: str, meta: dict[str, Any] | None = None,
    dtype: torch.dtype = torch.float16,
) -> None:
    """Write the ensemble with its normalisation, architecture, simulator fingerprint and ``meta``.

    Weights are stored in ``dtype`` (float16 halves the file); normalisation buffers stay float32.
    The file is written to a temporary name and renamed, so a crash never leaves a half-written file.
    """
    from jetx.versions import versions

    fp = sim_fingerprint(task)
    state = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        state[k] = v.to(dtype) if (k.startswith("weights.") or k.startswith("biases.")) else v.clone()
    payload = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "task": task,
        "sim_hash": fp["hash"],
        "sim_config": fp["config"],
        "model_config": model.config.to_dict(),
        "state_dict": state,
        "meta": meta or {},
        "versions": versions(),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def read_weights_file(path: str | Path) -> dict[str, Any]:
    """The raw payload of a weights file (safe loader: tensors and plain data only); JetxError if unreadable."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # torch raises many types for a truncated/garbled file
        raise JetxError(f"{path}: corrupt dynamics weights file ({type(exc).__name__})") from exc
    if not isinstance(payload, dict) or payload.get("format") != WEIGHTS_FORMAT:
        raise JetxError(f"{path}: not a jetx dynamics weights file")
    return payload


def load_dynamics(task: str, path: str | Path | None = None, check_sim: bool = True) -> DynamicsEnsemble:
    """Load a pretrained ensemble for ``task`` (default: the shipped ``jetx/assets/dynamics_<task>.pt``).

    Raises JetxError telling the user to run ``jetx pretrain --task <task>`` when the file is missing,
    corrupt, for another task or format version, does not match its architecture, holds non-finite
    weights, or was trained on a different simulator configuration (``check_sim``; see `sim_fingerprint`).
    """
    path = Path(path) if path is not None else default_weights_path(task)
    shipped = default_weights_path(task)
    if path == shipped:
        fix = f"run `jetx pretrain --task {task}`"
    else:  # never suggest overwriting another file (a shipped asset of another task, say)
        fix = (f"give a {task} weights file (or leave out --dynamics for the shipped {shipped.name}), "
               f"or make one with `jetx pretrain --task {task} --out NEW_FILE.pt`")
    try:
        payload = read_weights_file(path)
    except FileNotFoundError:
        if path != shipped:
            fix = f"run `jetx pretrain --task {task} --out {path}`, or leave out --dynamics"
        raise JetxError(f"no pretrained dynamics for task {task!r} at {path}; {fix}") from None
    except JetxError as exc:
        raise JetxError(f"{exc}; {fix}") from None
    if payload.get("version") != WEIGHTS_VERSION:
        raise JetxError(f"{path}: weights file version {payload.get('version')!r}, expected {WEIGHTS_VERSION}; {fix}")
    if payload.get("task") != task:
        raise JetxError(f"{path}: dynamics were trained for task {payload.get('task')!r}, not {task!r}; {fix}")
    if check_sim:
        expected = sim_fingerprint(task)["hash"]
        if payload.get("sim_hash") != expected:
            raise JetxError(
                f"{path}: stale dynamics, trained on simulator configuration {str(payload.get('sim_hash'))[:12]} "
                f"but the simulator is now {expected[:12]}; {fix}"
            )
    try:
        config = DynamicsConfig.from_dict(payload["model_config"])
        model = DynamicsEnsemble(config)
        state = {k: v.float() for k, v in payload["state_dict"].items()}
        for key in ("state_low", "state_high"):  # files written before the state clamp: unbounded
            state.setdefault(key, getattr(model, key).clone())
        model.load_state_dict(state, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise JetxError(f"{path}: weights do not match the dynamics architecture ({type(exc).__name__}); {fix}") from None
    bounds = ("state_low", "state_high")  # may be +-inf (unbounded), never NaN
    if not all((~torch.isnan(t) if k in bounds else torch.isfinite(t)).all()
               for k, t in model.state_dict().items() if t.is_floating_point()):
        raise JetxError(f"{path}: dynamics weights contain NaN or inf; {fix}")
    model.meta = payload.get("meta", {})
    model.eval()
    return model
