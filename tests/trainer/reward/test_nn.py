"""The NN reward baseline: it learns a known reward from preferences, round-trips, and is seeded."""

import numpy as np
import pytest
import torch
from scipy.stats import kendalltau

from jetx.errors import JetxError
from jetx.trainer.reward.nn import NNConfig, NNRewardModel

F = 6
NAMES = [f"f{i}" for i in range(F)]


def problem(seed=0, n_traj=60, T=10, n_prefs=300):
    """Trajectories with features of mixed scales and preferences from a known reward."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_traj * T, F)) * np.array([1.0, 50.0, 0.1, 5.0, 1.0, 200.0])
    traj = np.repeat(np.arange(n_traj) * 3 + 5, T)  # non-contiguous ids, as the contract allows
    r = -np.abs(X[:, 1] - 20.0) / 50.0 - 2.0 * (X[:, 0] < -0.5) + 0.5 * X[:, 3] / 5.0
    ids = np.unique(traj)
    G = {int(i): float(r[traj == i].sum()) for i in ids}
    a = rng.choice(ids, n_prefs)
    b = rng.choice(ids, n_prefs)
    keep = a != b
    a, b = a[keep], b[keep]
    p = np.array([1.0 if G[i] > G[j] else 0.0 for i, j in zip(a, b)])
    return X, traj, a, b, p, r, G


def test_learns_a_known_reward_from_preferences():
    torch.set_num_threads(1)
    X, traj, a, b, p, r, G = problem()
    model = NNRewardModel(NAMES, seed=0, config=NNConfig(hidden=64))
    rng = np.random.default_rng(0)
    first = model.update(X, traj, a, b, p, rng)
    for _ in range(9):
        last = model.update(X, traj, a, b, p, rng)
    assert last["loss_nll_last"] < first["loss_nll_first"]
    ids, pred = model.returns(X, traj)
    tau = kendalltau(pred, [G[int(i)] for i in ids]).statistic
    assert tau > 0.8
    # per-step rewards also line up with the true ones, though only returns were ever compared
    assert np.corrcoef(model.predict(X), r)[0, 1] > 0.6


def test_paper_architecture_and_defaults():
    cfg = NNConfig()
    assert (cfg.hidden, cfg.layers, cfg.lr, cfg.minibatches, cfg.batch_size) == (256, 3, 3e-4, 100, 32)
    model = NNRewardModel(NAMES)
    linears = [m for m in model.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(F, 256), (256, 256), (256, 256), (256, 1)]
    assert all(isinstance(m, torch.nn.LeakyReLU) for m in model.net[1:-1:2])


def test_predict_numpy_and_torch_shapes_and_kinds():
    model = NNRewardModel(NAMES, seed=1, config=NNConfig(hidden=16))
    x = np.random.default_rng(0).normal(size=(3, 4, F))
    out_np = model.predict(x)
    assert isinstance(out_np, np.ndarray) and out_np.shape == (3, 4) and out_np.dtype == np.float64
    out_t = model.predict(torch.from_numpy(x).float())
    assert isinstance(out_t, torch.Tensor) and out_t.shape == (3, 4) and out_t.dtype == torch.float32
    np.testing.assert_allclose(out_t.numpy(), out_np, rtol=1e-6)
    with pytest.raises(JetxError, match="expects 6 features"):
        model.predict(np.zeros((2, 5)))


def test_bytes_round_trip_continues_training_identically():
    """Weights + Adam moments survive serialisation: training on from the copy gives the same bits."""
    torch.set_num_threads(1)
    X, traj, a, b, p, *_ = problem(seed=1, n_traj=20, n_prefs=60)
    cfg = NNConfig(hidden=32, minibatches=5)
    model = NNRewardModel(NAMES, seed=3, config=cfg)
    model.update(X, traj, a, b, p, np.random.default_rng(1))
    copy = NNRewardModel.from_bytes(model.to_bytes(optimizer=True))
    model.update(X, traj, a, b, p, np.random.default_rng(2))
    copy.update(X, traj, a, b, p, np.random.default_rng(2))
    np.testing.assert_array_equal(model.predict(X), copy.predict(X))
    # without the optimiser state the weights are the same but Adam restarts: training diverges
    light = NNRewardModel.from_bytes(model.to_bytes(optimizer=False))
    np.testing.assert_array_equal(light.predict(X), model.predict(X))
    light.update(X, traj, a, b, p, np.random.default_rng(3))
    model.update(X, traj, a, b, p, np.random.default_rng(3))
    assert not np.array_equal(light.predict(X), model.predict(X))


def test_seeded_init_normalisation_frozen_and_no_prefs_is_a_no_op():
    X, traj, a, b, p, *_ = problem(seed=2, n_traj=10, n_prefs=30)
    m1 = NNRewardModel(NAMES, seed=5, config=NNConfig(hidden=16, minibatches=2))
    m2 = NNRewardModel(NAMES, seed=5, config=NNConfig(hidden=16, minibatches=2))
    m3 = NNRewardModel(NAMES, seed=6, config=NNConfig(hidden=16, minibatches=2))
    np.testing.assert_array_equal(m1.predict(X), m2.predict(X))
    assert not np.array_equal(m1.predict(X), m3.predict(X))
    before = m1.predict(X)
    info = m1.update(X, traj, a[:0], b[:0], p[:0], np.random.default_rng(0))
    assert info["steps"] == 0 and not m1.normalised
    np.testing.assert_array_equal(m1.predict(X), before)
    m1.update(X, traj, a, b, p, np.random.default_rng(0))
    mean = m1.mean.clone()
    np.testing.assert_allclose(mean.numpy(), X.mean(0), rtol=1e-5, atol=1e-5)
    m1.update(X * 3.0, traj, a, b, p, np.random.default_rng(0))  # later data never moves the scaling
    assert torch.equal(m1.mean, mean)


def test_garbage_bytes_are_a_one_line_error():
    with pytest.raises(JetxError, match="not a saved NN reward model"):
        NNRewardModel.from_bytes(b"definitely not torch", source="x.bin")
