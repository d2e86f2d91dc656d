"""The planner's horizon rollout through the dynamics ensemble: fused, preallocated, one kernel per step tail.

`DynamicsEnsemble.rollout` (jetx.trainer.pets.dynamics) is the reference; `FusedRollout` computes the same
predicted states from the ensemble's folded inference weights (`DynamicsEnsemble.fold`) with less work
around the matmuls, which are what a decision has to pay for (about 100 x 20-row matmuls of 200 x 200
per CEM iteration):

* every buffer (the [H + 1, N, 37] trajectory, the first layer's action part of all H steps, two hidden
  activations) is allocated once per shape and reused, each matmul writes into its buffer (``out=``);
* a step is 5 torch calls: the first layer's state part accumulated onto its precomputed action part
  with the ReLU (``torch._addmm_activation``), three hidden layers likewise, the mean head;
* the tail of the step (state + change, the clamp into the training range, the four attitude axes to unit
  length) is one numba kernel on numpy views of the same buffers instead of six torch calls, and it
  marks the candidates whose predicted state is not finite (NaN or inf anywhere).

TS1 (``member`` given) multiplies [N, .] rows by one member's weights; with ``member`` None every member
propagates every candidate and each layer is one batched matmul over the members (``torch.baddbmm``).

Arithmetic: the matmuls are the reference's (same kernels, same operands, same order). The kernel sums
each axis' three squares left to right in float32 where the reference sums them in a 37-wide matmul, so
a renormalised axis may differ in its last bit; CEM amplifies such differences over later decisions
(docs/pets.md, "Speed").
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import Tensor

from jetx.trainer.flight.state import ACTION_DIM, EJ_FWD, EJ_UP, RJ_FWD, RJ_UP, STATE_DIM
from jetx.trainer.pets.dynamics import ACTIVATIONS, DynamicsEnsemble

# First index of each 3-vector that is renormalised to unit length after every predicted step.
UNIT_AXIS_STARTS: tuple[int, ...] = (EJ_FWD.start, EJ_UP.start, RJ_FWD.start, RJ_UP.start)

# Added to an axis' squared norm before the reciprocal square root (as the reference: an all-zero axis
# stays finite instead of becoming 0 / 0).
_NORM_FLOOR = np.float32(1e-12)


@numba.njit(cache=True, nogil=True)
def step_tail(nxt: np.ndarray, state: np.ndarray, low: np.ndarray, high: np.ndarray, axes: np.ndarray,
              bad: np.ndarray) -> None:
    """In place on ``nxt`` [R, 37] (the predicted change): state + change, clamped to [low, high] (NaN
    stays NaN), each axis of ``axes`` (first indices of 3-vectors) scaled to unit length; ``bad[r]`` is
    set True where row r ends non-finite."""
    one = np.float32(1.0)
    for r in range(nxt.shape[0]):
        finite = True
        for j in range(nxt.shape[1]):
            v = nxt[r, j] + state[r, j]
            if v < low[j]:
                v = low[j]
            elif v > high[j]:
                v = high[j]
            nxt[r, j] = v
        for a in axes:
            x, y, z = nxt[r, a], nxt[r, a + 1], nxt[r, a + 2]
            scale = one / np.sqrt(x * x + y * y + z * z + _NORM_FLOOR)
            nxt[r, a], nxt[r, a + 1], nxt[r, a + 2] = x * scale, y * scale, z * scale
        for j in range(nxt.shape[1]):
            v = nxt[r, j]
            if not (v - v == 0.0):  # NaN or +-inf
                finite = False
        if not finite:
            bad[r] = True


def _relu_addmm_available() -> bool:
    """Whether ``torch._addmm_activation`` (bias, x, w, out=) computes relu(bias + x @ w) here."""
    fn = getattr(torch, "_addmm_activation", None)
    if fn is None:
        return False
    try:
        b, x = torch.tensor([0.5, -2.0]), torch.tensor([[1.0, -1.0], [2.0, 0.5]])
        w, out = torch.tensor([[1.0, 2.0], [3.0, -1.0]]), torch.empty(2, 2)
        fn(b, x, w, out=out)
        return torch.equal(out, torch.relu(torch.addmm(b, x, w)))
    except Exception:  # a changed signature or a missing kernel: addmm then the activation
        return False


_RELU_ADDMM = _relu_addmm_available()


class _Buffers:
    """Preallocated tensors of one rollout shape, and numpy views of those the step kernel touches."""

    def __init__(self, horizon: int, lead: tuple[int, ...], hidden: int) -> None:
        with torch.inference_mode(False):  # normal tensors: written in place in and outside inference mode
            self._allocate(horizon, lead, hidden)

    def _allocate(self, horizon: int, lead: tuple[int, ...], hidden: int) -> None:
        self.out = torch.empty((horizon + 1, *lead, STATE_DIM))
        self.pre = torch.empty((horizon, *lead, hidden))
        self.pres = self.pre.unbind(0)
        self.h = (torch.empty((*lead, hidden)), torch.empty((*lead, hidden)))
        self.bad = np.zeros(int(np.prod(lead)), dtype=np.bool_)
        self.steps = self.out.unbind(0)
        rows = self.out.view(horizon + 1, -1, STATE_DIM).numpy()
        self.rows = [rows[h] for h in range(horizon + 1)]


class FusedRollout:
    """Open-loop mean predictions of a `DynamicsEnsemble` for the planner (see the module docstring).

    Args:
        dynamics: the ensemble; its folded weights are read when called (rebuilt by the ensemble after
            training), its state bounds live.
    """

    def __init__(self, dynamics: DynamicsEnsemble) -> None:
        self.dynamics = dynamics
        self._buffers: dict[tuple, _Buffers] = {}
        self._folded = None
        self._axes = np.array(UNIT_AXIS_STARTS, dtype=np.int64)
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._bounds_key: tuple = ()

    def _weights(self):  # noqa: ANN202 - the ensemble's folded weights
        f = self.dynamics.fold()
        if f is not self._folded:
            self._folded = f
            self._buffers.clear()
        return f

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.dynamics.state_low, self.dynamics.state_high
        key = (id(lo), lo._version, id(hi), hi._version)
        if self._bounds is None or key != self._bounds_key:
            self._bounds = (lo.detach().float().contiguous().numpy().copy(), hi.detach().float().contiguous().numpy().copy())
            self._bounds_key = key
        return self._bounds

    def __call__(self, state: Tensor, actions: Tensor, member: int | None) -> tuple[Tensor, np.ndarray]:
        """Predicted states of action sequences [N, H, 4] from ``state`` [37], time-major.

        Returns ([H + 1, N, 37] (``member`` given) or [H + 1, E, N, 37] (None), bad [N] or [E * N]: True
        where a predicted state was not finite). The trajectory is a reused buffer: valid until the next
        call with the same shape.
        """
        f = self._weights()
        n, horizon = actions.shape[0], actions.shape[1]
        e = self.dynamics.n_members
        batched = member is None
        lead = (e, n) if batched else (n,)
        hidden = f.weights[0].shape[-1]
        key = (horizon, lead)
        buf = self._buffers.get(key)
        if buf is None:
            buf = self._buffers[key] = _Buffers(horizon, lead, hidden)
        buf.out[0] = state
        buf.bad[:] = False
        lo, hi = self._state_bounds()
        a_tm = actions.transpose(0, 1).reshape(horizon * n, ACTION_DIM)  # time-major rows
        if batched:
            ws, bs, w_state = f.weights, f.biases, f.state_w
            torch.matmul(a_tm.view(horizon, 1, n, ACTION_DIM), f.action_w, out=buf.pre).add_(bs[0])
            mm = torch.baddbmm
        else:
            ws, bs, w_state = f.member_weights[member], f.member_biases[member], f.member_state_w[member]
            torch.addmm(bs[0], a_tm, f.member_action_w[member], out=buf.pre.view(horizon * n, hidden))
            mm = torch.addmm
        relu = self.dynamics.config.activation == "relu"
        fused = relu and _RELU_ADDMM and not batched
        act = ACTIVATIONS[self.dynamics.config.activation][1]
        hidden_layers = list(zip(bs[1:-1], ws[1:-1]))
        b_last, w_last = bs[-1], ws[-1]
        h0, h1 = buf.h
        steps, pres, rows, axes, bad = buf.steps, buf.pres, buf.rows, self._axes, buf.bad
        for h in range(horizon):
            s = steps[h]
            if fused:
                torch._addmm_activation(pres[h], s, w_state, out=h0)
                x, y = h0, h1
                for b, w in hidden_layers:
                    torch._addmm_activation(b, x, w, out=y)
                    x, y = y, x
            else:
                x = act(pres[h].baddbmm_(s, w_state) if batched else pres[h].addmm_(s, w_state))
                y = h0
                for b, w in hidden_layers:
                    act(mm(b, x, w, out=y))
                    x, y = y, (h1 if y is h0 else h0)
            mm(b_last, x, w_last, out=steps[h + 1])
            step_tail(rows[h + 1], rows[h], lo, hi, axes, bad)
        return buf.out, bad
