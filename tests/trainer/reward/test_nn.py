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


@pytest.mark.parametrize("scaling", ["running", "frozen"])
def test_learns_a_known_reward_from_preferences(scaling):
    torch.set_num_threads(1)
    X, traj, a, b, p, r, G = problem()
    model = NNRewardModel(NAMES, seed=0, config=NNConfig(hidden=64, input_scaling=scaling))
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


def test_seeded_init_frozen_input_scaling_and_no_prefs_is_a_no_op():
    X, traj, a, b, p, *_ = problem(seed=2, n_traj=10, n_prefs=30)
    cfg = NNConfig(hidden=16, minibatches=2, input_scaling="frozen")
    m1 = NNRewardModel(NAMES, seed=5, config=cfg)
    m2 = NNRewardModel(NAMES, seed=5, config=cfg)
    m3 = NNRewardModel(NAMES, seed=6, config=cfg)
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


def test_input_scalings_raw_and_running():
    X, traj, a, b, p, *_ = problem(seed=4, n_traj=10, n_prefs=30)
    raw = NNRewardModel(NAMES, seed=5, config=NNConfig(hidden=16, minibatches=2, input_scaling="raw"))
    raw.update(X, traj, a, b, p, np.random.default_rng(0))
    assert not raw.normalised and torch.equal(raw.mean, torch.zeros(F)) and torch.equal(raw.std, torch.ones(F))
    run = NNRewardModel(NAMES, seed=5, config=NNConfig(hidden=16, minibatches=2, input_scaling="running"))
    run.update(X, traj, a, b, p, np.random.default_rng(0))
    np.testing.assert_allclose(run.mean.numpy(), X.mean(0), rtol=1e-5, atol=1e-5)
    run.update(X * 3.0, traj, a, b, p, np.random.default_rng(0))  # all data so far, at every update
    np.testing.assert_allclose(run.std.numpy(), 3.0 * X.std(0), rtol=1e-5)
    with pytest.raises(JetxError, match="input_scaling"):
        NNConfig(input_scaling="whitened")


def _equal_length_problem(T=10, n_traj=30, seed=0):
    X, traj, a, b, p, *_ = problem(seed=seed, n_traj=n_traj, T=T, n_prefs=120)
    # some trajectories end in an absorbing failure: their last transition repeats to the step limit
    for k in range(0, n_traj, 4):
        rows = np.flatnonzero(traj == np.unique(traj)[k])
        X[rows[4:]] = X[rows[3]]
    return X, traj, a, b, p


@pytest.mark.parametrize("sign", ["positive", "negative"])
def test_output_normalisation_keeps_every_pairwise_preference_prediction(sign):
    """The per-update shift to a common sign and division by the std leave the predicted preferred side
    of every pair (equal lengths: a shift per step cancels), rescale the predicted return differences by
    one positive factor, and give outputs of one sign with unit std over the data."""
    torch.set_num_threads(1)
    X, traj, a, b, p = _equal_length_problem()
    model = NNRewardModel(NAMES, seed=2, config=NNConfig(hidden=32, minibatches=20, input_scaling="running"),
                          output_sign=sign)
    for k in range(3):
        model.update(X, traj, a, b, p, np.random.default_rng(k))
    raw, norm = model.raw_predict(X), model.predict(X)
    ids = np.unique(traj)
    G_raw = np.array([raw[traj == i].sum() for i in ids])
    G = np.array([norm[traj == i].sum() for i in ids])
    i, j = np.triu_indices(ids.shape[0], k=1)
    d_raw, d = G_raw[i] - G_raw[j], G[i] - G[j]
    assert np.array_equal(np.sign(d), np.sign(d_raw)) and np.count_nonzero(d_raw) == d_raw.size
    np.testing.assert_allclose(d * model.out_scale, d_raw, rtol=1e-4, atol=1e-4 * np.abs(d_raw).max())
    assert (norm >= -1e-6).all() if sign == "positive" else (norm <= 1e-6).all()
    assert norm.std() == pytest.approx(1.0, rel=1e-4) and model.out_scale != 1.0
    # ... and it survives serialisation
    copy = NNRewardModel.from_bytes(model.to_bytes(optimizer=False))
    np.testing.assert_array_equal(copy.predict(X), norm)


def test_output_shift_moves_predictions_between_trajectories_of_different_lengths():
    """Between trajectories of different lengths (Land's early touchdowns) the common-sign shift is not a
    no-op: it adds one amount per step, so a return moves with the trajectory's length; after it every
    reward is <= 0 and each extra step costs, as with the oracle's all-negative rewards."""
    X, traj, a, b, p, *_ = problem(seed=3, n_traj=12, T=10, n_prefs=40)
    model = NNRewardModel(NAMES, seed=1, config=NNConfig(hidden=16, minibatches=5), output_sign="negative")
    model.update(X, traj, a, b, p, np.random.default_rng(0))
    offset = model.predict(X) - model.raw_predict(X) / model.out_scale
    np.testing.assert_allclose(offset, -model.out_shift / model.out_scale, rtol=1e-4, atol=1e-5)
    assert model.out_shift != 0.0 and (model.predict(X) <= 1e-6).all()
    short, long = model.predict(X[:4]).sum(), model.predict(X[:8]).sum()
    assert long < short <= 0


def test_absorbing_repeats_go_through_the_network_once_with_the_same_gradient():
    """Minibatch returns from each trajectory's rows once (repeats weighted) give the loss and gradients
    of summing every row of every preference's two trajectories."""
    torch.set_num_threads(1)
    X, traj, a, b, p = _equal_length_problem(n_traj=12)
    cfg = NNConfig(hidden=16, minibatches=1, batch_size=len(a), input_scaling="raw", output_norm=False)
    model = NNRewardModel(NAMES, seed=0, config=cfg)
    info = model.update(X, traj, a, b, p, np.random.default_rng(0))  # one step; its gradients stay
    assert info["rows"] < info["rows_with_repeats"] == X.shape[0]
    # the same step by the plain definition, from the same start
    ref = NNRewardModel(NAMES, seed=0, config=cfg)
    ids = {int(t): np.flatnonzero(traj == t) for t in np.unique(traj)}
    Xt = torch.from_numpy(X.astype(np.float32))
    G = {t: ref.net(Xt[rows]).sum() for t, rows in ids.items()}
    logits = torch.stack([G[int(i)] - G[int(j)] for i, j in zip(a, b)])
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, torch.from_numpy(p.astype(np.float32)))
    assert loss.item() == pytest.approx(info["loss_nll_first"], rel=1e-5)
    loss.backward()
    for w, w_ref in zip(model.net.parameters(), ref.net.parameters()):
        torch.testing.assert_close(w.grad, w_ref.grad, rtol=1e-4, atol=1e-6)


def test_version_1_files_load_as_frozen_and_unnormalised():
    import io

    model = NNRewardModel(NAMES, seed=3, config=NNConfig(hidden=8))
    payload = torch.load(io.BytesIO(model.to_bytes(optimizer=False)), weights_only=True)
    payload["version"] = 1
    for key in ("output_sign", "out_shift", "out_scale"):
        payload.pop(key)
    for key in ("input_scaling", "output_norm"):
        payload["config"].pop(key)
    buf = io.BytesIO()
    torch.save(payload, buf)
    old = NNRewardModel.from_bytes(buf.getvalue())
    assert old.config.input_scaling == "frozen" and not old.config.output_norm
    assert (old.out_shift, old.out_scale) == (0.0, 1.0)
