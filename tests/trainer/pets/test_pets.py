"""PETS agent: dynamics ensemble, weights files, CEM planner and agents.

Tiny ensembles (a few units, quickly trained on synthetic data) stand in for the pretrained ones, so the
whole file runs in seconds; the shipped weights are checked only if present.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from jetx.errors import JetxError
from jetx.trainer.pets.dynamics import (
    DynamicsConfig,
    DynamicsEnsemble,
    default_weights_path,
    load_dynamics,
    read_weights_file,
    save_dynamics,
)
from jetx.trainer.pets.agent import PetsAgent
from jetx.trainer.pets.fused_rollout import FusedRollout
from jetx.trainer.pets.planner import CEMPlanner, ModelObjective, PlannerConfig, truncated_normal
from jetx.trainer.pets.pretrain import PretrainConfig, Transitions, split_episodes, train_ensemble
from jetx.trainer.flight.state import EJ_FWD, EJ_UP, RJ_FWD, RJ_UP, STATE_DIM
from jetx.trainer.reward.models import OracleReward

TINY = DynamicsConfig(n_members=3, hidden=16, n_hidden_layers=2)


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread():
    """One torch thread, as the agent and `jetx pretrain` use: two OpenMP threads on a busy 2-core machine
    make these tiny trainings 10x slower. Restored afterwards for the other test modules."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _plausible_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random states with unit attitude axes, positions in km and thrust in tens of kN."""
    s = rng.normal(size=(n, STATE_DIM)) * 50.0
    s[:, 2] = 1000.0 + 500.0 * rng.random(n)
    s[:, 18] = 5e4 + 1e4 * rng.random(n)
    for sl in (EJ_FWD, EJ_UP, RJ_FWD, RJ_UP):
        v = rng.normal(size=(n, 3))
        s[:, sl] = v / np.linalg.norm(v, axis=1, keepdims=True)
    return s


def _synthetic_transitions(n_episodes: int = 40, T: int = 20, seed: int = 0) -> Transitions:
    """Episodes of a made-up smooth dynamics: positions integrate velocity, the action pushes velocity."""
    rng = np.random.default_rng(seed)
    S, A, N, E = [], [], [], []
    for ep in range(n_episodes):
        s = _plausible_states(rng, 1)[0]
        for _ in range(T):
            a = rng.uniform(-1, 1, 4)
            n = s.copy()
            n[3:6] = s[3:6] + 10.0 * a[:3]
            n[0:3] = s[0:3] + n[3:6]
            n[18] = s[18] + 1e3 * a[3]
            S.append(s), A.append(a), N.append(n), E.append(ep)
            s = n
    f = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
    return Transitions(f(S), f(A), f(N), np.asarray(E))


@pytest.fixture(scope="module")
def trained_tiny() -> tuple[DynamicsEnsemble, Transitions, Transitions, object]:
    data = _synthetic_transitions()
    train, val = split_episodes(data, 0.2, seed=0)
    model = DynamicsEnsemble(TINY, seed=0)
    cfg = PretrainConfig(steps=400, batch=64, eval_every=100, patience=0, lr=3e-3)
    result = train_ensemble(model, train, val, cfg)
    return model, train, val, result


# --- dynamics ------------------------------------------------------------------------------------


def test_training_lowers_validation_error(trained_tiny):
    model, _, _, result = trained_tiny
    first, last = result.history[0]["val_mse"], min(h["val_mse"] for h in result.history)
    assert last < 0.5 * first
    # the synthetic change is learnable: normalised one-step MSE well below the 1.0 of predicting the mean
    assert max(result.val_mse) < 0.3


def test_members_differ_but_agree_roughly(trained_tiny):
    model, _, val, _ = trained_tiny
    s = torch.as_tensor(val.states[:50])
    a = torch.as_tensor(val.actions[:50])
    with torch.inference_mode():
        pred = model.predict_next(s, a)  # [E, 50, 37]
    assert pred.shape == (TINY.n_members, 50, STATE_DIM)
    spread = (pred[0] - pred[1]).abs()[:, 3:6].mean()
    assert spread > 1e-3  # independent init and minibatches: not copies of one network
    true_change = (torch.as_tensor(val.next_states[:50]) - s)[:, 3:6].abs().mean()
    assert spread < true_change  # but they learnt the same dynamics


def test_folded_inference_matches_training_forward(trained_tiny):
    model, _, val, _ = trained_tiny
    e = model.n_members
    s = torch.as_tensor(val.states[:8]).expand(e, 8, STATE_DIM).contiguous()
    a = torch.as_tensor(val.actions[:8]).expand(e, 8, 4).contiguous()
    with torch.no_grad():
        mean_n, logvar = model.forward_normalised(model.normalise_input(s, a))
        ref = s + mean_n * model.out_std + model.out_mean
    with torch.inference_mode():
        got = model.step_all(s, a)
        one = model.step(s[1], a[1], member=1)
    keep = [i for i in range(STATE_DIM) if i not in model.unit_index.tolist()]
    torch.testing.assert_close(got[..., keep], ref[..., keep], rtol=1e-4, atol=1e-2)
    torch.testing.assert_close(one, got[1])
    axes = got.index_select(-1, model.unit_index).view(e, 8, 4, 3)
    torch.testing.assert_close(torch.linalg.vector_norm(axes, dim=-1), torch.ones(e, 8, 4))
    assert logvar is not None and logvar.min() >= TINY.min_logvar and logvar.max() <= TINY.max_logvar


def _stepped(model, s0, actions, member, generator=None):
    """The reference rollout: `step` / `step_all` once per horizon step, stacked time-major."""
    n, horizon = actions.shape[:2]
    if member is None:
        e = model.n_members
        s, acts = s0.expand(e, n, STATE_DIM), actions.unsqueeze(0).expand(e, *actions.shape)
        out = [s]
        for h in range(horizon):
            out.append(s := model.step_all(s, acts[:, :, h], generator))
    else:
        s = s0.expand(n, STATE_DIM)
        out = [s]
        for h in range(horizon):
            out.append(s := model.step(s, actions[:, h], member, generator))
    return torch.stack(out, 0)


def _variant(model, activation="relu", bounded=True):
    """A copy of ``model`` with another activation and/or without state bounds (as pre-clamp files)."""
    from dataclasses import replace

    other = DynamicsEnsemble(replace(model.config, activation=activation))
    other.load_state_dict(model.state_dict())
    if not bounded:
        other.state_low.fill_(float("-inf"))
        other.state_high.fill_(float("inf"))
    return other.eval()


@pytest.mark.parametrize("member", [0, 2, None])
@pytest.mark.parametrize("activation, bounded", [("relu", True), ("relu", False), ("silu", True)])
def test_rollout_matches_stepping(trained_tiny, member, activation, bounded):
    # the optimised horizon loop (first layer's action part up front, one buffer, fused ReLU) predicts
    # the same states as the per-step formula, up to float rounding
    model = _variant(trained_tiny[0], activation, bounded)
    val = trained_tiny[2]
    g = torch.Generator().manual_seed(1)
    s0 = torch.as_tensor(val.states[3])
    actions = torch.rand(20, 10, 4, generator=g) * 2 - 1
    with torch.inference_mode():
        got = model.rollout(s0, actions, member)
        ref = _stepped(model, s0, actions, member)
    lead = (20,) if member is not None else (model.n_members, 20)
    assert got.shape == (11, *lead, STATE_DIM) and got.dtype == torch.float32
    assert torch.equal(got[0], s0.expand(*lead, STATE_DIM))
    scale = ref.abs().amax(dim=tuple(range(ref.dim() - 1)))  # per state value, as the values' units differ
    assert ((got - ref).abs() <= 1e-5 * (scale + 1.0)).all()


def test_rollout_without_the_fused_relu_op(trained_tiny, monkeypatch):
    # torch builds without torch._addmm_activation take addmm then relu_: the same states
    import jetx.trainer.pets.dynamics as dynamics_module

    model, _, val, _ = trained_tiny
    s0 = torch.as_tensor(val.states[2])
    actions = torch.rand(20, 10, 4, generator=torch.Generator().manual_seed(6)) * 2 - 1
    with torch.inference_mode():
        fused = model.rollout(s0, actions, 1)
        monkeypatch.setattr(dynamics_module, "_ADDMM_RELU", None)
        plain = model.rollout(s0, actions, 1)
    torch.testing.assert_close(plain, fused)


def test_rollout_reads_the_state_bounds_live(trained_tiny):
    # bounds set after a first (unbounded) rollout apply to the next one, as they do in `step`
    model = _variant(trained_tiny[0], bounded=False)
    s0 = torch.as_tensor(trained_tiny[2].states[0])
    actions = torch.ones(4, 6, 4)
    with torch.inference_mode():
        model.rollout(s0, actions, 0)
    model.set_state_bounds(torch.as_tensor(trained_tiny[1].states[:10]), margin=0.0)
    with torch.inference_mode():
        got, ref = model.rollout(s0, actions, 0), _stepped(model, s0, actions, 0)
    keep = [i for i in range(STATE_DIM) if i not in model.unit_index.tolist()]
    assert (got[1:, :, keep] <= model.state_high[keep]).all() and (got[1:, :, keep] >= model.state_low[keep]).all()
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("member", [1, None])
def test_sampled_rollout_draws_the_noise_of_stepping(trained_tiny, member):
    model, _, val, _ = trained_tiny
    s0 = torch.as_tensor(val.states[0])
    actions = torch.rand(6, 5, 4, generator=torch.Generator().manual_seed(2)) * 2 - 1
    with torch.inference_mode():
        got = model.rollout(s0, actions, member, torch.Generator().manual_seed(3))
        ref = _stepped(model, s0, actions, member, torch.Generator().manual_seed(3))
        mean = model.rollout(s0, actions, member)
    assert torch.equal(got, ref)
    assert not torch.allclose(got[1:], mean[1:])  # it did sample


def test_deterministic_members_train_with_mse():
    data = _synthetic_transitions(n_episodes=10)
    train, val = split_episodes(data, 0.2, seed=1)
    cfg = DynamicsConfig(n_members=2, hidden=16, n_hidden_layers=2, probabilistic=False)
    model = DynamicsEnsemble(cfg, seed=1)
    res = train_ensemble(model, train, val, PretrainConfig(steps=200, batch=32, eval_every=50, patience=0, lr=3e-3))
    assert res.history[-1]["val_mse"] < res.history[0]["val_mse"]
    mean, logvar = model.forward_normalised(torch.zeros(2, 3, cfg.in_dim))
    assert logvar is None and mean.shape == (2, 3, STATE_DIM)


# --- weights files -------------------------------------------------------------------------------


def test_weights_round_trip_and_bad_files(trained_tiny, tmp_path):
    model, _, val, _ = trained_tiny
    path = tmp_path / "dyn.pt"
    save_dynamics(model, path, "chase", {"note": "test"})
    loaded = load_dynamics("chase", path)
    s, a = torch.as_tensor(val.states[:5]), torch.as_tensor(val.actions[:5])
    with torch.inference_mode():
        torch.testing.assert_close(loaded.predict_next(s, a), model.predict_next(s, a), rtol=1e-2, atol=0.5)
    assert loaded.meta["note"] == "test"

    with pytest.raises(JetxError, match="trained for task 'chase'.*jetx pretrain --task land"):
        load_dynamics("land", path)

    payload = read_weights_file(path)
    payload["sim_hash"] = "0" * 64  # trained on another simulator configuration
    stale = tmp_path / "stale.pt"
    torch.save(payload, stale)
    with pytest.raises(JetxError, match="stale dynamics.*jetx pretrain --task chase"):
        load_dynamics("chase", stale)

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(JetxError, match="corrupt.*jetx pretrain --task chase"):
        load_dynamics("chase", corrupt)

    payload = read_weights_file(path)
    payload["state_dict"]["weights.0"] = payload["state_dict"]["weights.0"][:, :5]
    wrong = tmp_path / "wrong.pt"
    torch.save(payload, wrong)
    with pytest.raises(JetxError, match="do not match"):
        load_dynamics("chase", wrong)

    with pytest.raises(JetxError, match="no pretrained dynamics.*jetx pretrain --task chase"):
        load_dynamics("chase", tmp_path / "missing.pt")


@pytest.mark.parametrize("task", ["follow", "chase", "land"])
def test_shipped_weights_load_and_predict_finite(task):
    path = default_weights_path(task)
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    model = load_dynamics(task)
    assert model.n_members == 5 and model.config.hidden == 200 and model.config.n_hidden_layers == 4
    rng = np.random.default_rng(0)
    s = torch.as_tensor(_plausible_states(rng, 16), dtype=torch.float32)
    a = torch.as_tensor(rng.uniform(-1, 1, (16, 4)), dtype=torch.float32)
    with torch.inference_mode():
        nxt = model.predict_next(s, a)
    assert torch.isfinite(nxt).all()


# --- planner -------------------------------------------------------------------------------------


def test_truncated_normal_stays_in_bounds_and_centres():
    g = torch.Generator().manual_seed(0)
    mean = torch.tensor([[0.0, 0.9, -0.95, 0.3]])
    std = torch.tensor([[0.2, 1.0, 5.0, 1e-9]])
    x = truncated_normal(mean, std, -1.0, 1.0, 20000, g)
    assert x.shape == (20000, 1, 4)
    assert x.min() >= -1.0 and x.max() <= 1.0
    assert abs(float(x[:, 0, 0].mean())) < 0.01 and abs(float(x[:, 0, 0].std()) - 0.2) < 0.01
    torch.testing.assert_close(x[:, 0, 3], torch.full((20000,), 0.3))  # degenerate std: the mean


def test_cem_improves_a_quadratic_over_iterations():
    target = torch.tensor([[0.5, -0.3, 0.8, -0.6]]).repeat(10, 1)

    def objective(seqs: torch.Tensor, it: int) -> torch.Tensor:
        return -((seqs - target) ** 2).sum(dim=(1, 2))

    planner = CEMPlanner(PlannerConfig(), generator=torch.Generator().manual_seed(3))
    errors = []
    for _ in range(5):  # the warm start carries the plan over: the error keeps shrinking
        action, info = planner.plan(objective)
        assert info.mean_returns[-1] > info.mean_returns[0]
        errors.append(float(((info.plan[:-1] - target[:-1]) ** 2).sum()))
        planner._mean = info.plan.clone()  # re-plan the same problem (no shift) to test convergence
    initial_error = float((target**2).sum())  # the plan starts at 0
    assert errors[0] < 0.6 * initial_error
    assert errors[-1] < 0.5 * errors[0]
    assert action.shape == (4,) and torch.isfinite(action).all()


def test_config_validation():
    with pytest.raises(ValueError):
        PlannerConfig(elites=30)
    with pytest.raises(ValueError):
        PlannerConfig(propagation="ts-foo")


class _ExplodingDynamics:
    """A 'diverged' model: NaN for every candidate, or for those whose first pitch action is > -0.7
    (most of them: some elites are non-finite)."""

    n_members = 2

    def __init__(self, partial: bool) -> None:
        self.partial = partial

    def step(self, states, actions, member, generator=None):
        nxt = states + 1.0
        if self.partial:  # states count the steps from 0: only the first action decides
            first = (states[:, :1] == 0) & (actions[:, :1] > -0.7)
            return torch.where(first, torch.full_like(nxt, float("nan")), nxt)
        return torch.full_like(nxt, float("nan"))

    def step_all(self, states, actions, generator=None):
        return torch.full_like(states, float("nan"))


def _zero_reward(s, s1):
    return torch.zeros(s.shape[:-1])


@pytest.mark.parametrize("propagation", ["ts1", "all"])
def test_nan_model_falls_back_to_a_finite_action(propagation):
    cfg = PlannerConfig(propagation=propagation)
    g = torch.Generator().manual_seed(0)
    planner = CEMPlanner(cfg, generator=g)
    planner._mean[0] = torch.tensor([0.1, -0.2, 0.3, 0.4])
    obj = ModelObjective(_ExplodingDynamics(partial=False), _zero_reward, cfg, g)
    obj.set_state(torch.zeros(STATE_DIM))
    action, info = planner.plan(obj)
    assert info.fallback and info.n_nonfinite == cfg.iterations * cfg.candidates
    assert torch.isfinite(action).all()
    torch.testing.assert_close(action, torch.tensor([0.1, -0.2, 0.3, 0.4]))


@pytest.mark.parametrize("beta", [0.5, 0.0])
def test_nan_candidates_are_never_elites(beta):
    cfg = PlannerConfig(elite_weight_beta=beta)
    g = torch.Generator().manual_seed(0)
    planner = CEMPlanner(cfg, generator=g)
    obj = ModelObjective(_ExplodingDynamics(partial=True), _zero_reward, cfg, g)
    obj.set_state(torch.zeros(STATE_DIM))
    action, info = planner.plan(obj)
    assert not info.fallback and info.n_nonfinite > 0
    assert action[0] <= -0.7  # a first pitch above -0.7 diverges: never chosen
    assert math.isfinite(info.best_return) and torch.isfinite(info.plan).all()


def test_diverging_ensemble_falls_back_through_the_rollout_path(trained_tiny):
    # NaN weights in every member: the real ensemble's rollout (not a stand-in with step only) is all
    # NaN, no candidate is finite, and the warm-start action is executed
    model = _variant(trained_tiny[0])
    with torch.no_grad():
        model.biases[-1].fill_(float("nan"))
    model.eval()
    for propagation in ("ts1", "all"):
        cfg = PlannerConfig(propagation=propagation, iterations=3)
        g = torch.Generator().manual_seed(0)
        planner = CEMPlanner(cfg, generator=g)
        obj = ModelObjective(model, _zero_reward, cfg, g)
        obj.set_state(torch.as_tensor(trained_tiny[2].states[0]))
        action, info = planner.plan(obj)
        assert info.fallback and info.n_nonfinite == cfg.iterations * cfg.candidates
        assert torch.equal(action, torch.zeros(4))


@pytest.mark.parametrize("propagation", ["ts1", "all"])
def test_trajectory_reward_path_gives_the_pairwise_returns(trained_tiny, propagation):
    # the agent scores time-major trajectories with trajectory_features; the pairwise reward_fn (the
    # public objective without it) must give the same returns
    from jetx.trainer.pets.agent import PetsAgent
    from jetx.trainer.reward.models import OracleReward

    model, _, val, _ = trained_tiny
    cfg = PlannerConfig(propagation=propagation, discount=0.9)
    agent = PetsAgent(model, OracleReward("chase"), np.random.default_rng(0), cfg)
    plain = ModelObjective(model, agent._reward, cfg, torch.Generator().manual_seed(5))
    agent.objective.generator = torch.Generator().manual_seed(5)
    seqs = torch.rand(20, 10, 4, generator=torch.Generator().manual_seed(4)) * 2 - 1
    for obj in (agent.objective, plain):
        obj.set_state(torch.as_tensor(val.states[1]))
    with torch.inference_mode():
        fast, ref = agent.objective(seqs, 0), plain(seqs, 0)
    assert fast.shape == (20,) and torch.isfinite(ref).all()
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-4)


def test_planner_statistics_match_the_definitions():
    # mean_returns, best_return and the elite update, checked against a direct computation
    cfg = PlannerConfig(iterations=1)
    planner = CEMPlanner(cfg, generator=torch.Generator().manual_seed(0))
    seen = {}

    def objective(seqs, it):
        ret = -(seqs ** 2).sum((1, 2))
        ret[3] = float("nan")
        ret[7] = float("inf")  # non-finite returns of both signs: never elites
        seen["seqs"], seen["ret"] = seqs.clone(), ret.clone()
        return ret

    action, info = planner.plan(objective)
    ret, seqs = seen["ret"], seen["seqs"]
    finite = torch.isfinite(ret)
    assert info.n_nonfinite == 2 and info.mean_returns[0] == pytest.approx(float(ret[finite].mean()), rel=1e-6)
    top, idx = torch.topk(torch.where(finite, ret, float("-inf")), cfg.elites)
    assert info.best_return == pytest.approx(float(top[0])) and torch.equal(action, seqs[idx[0], 0])
    w = torch.exp(cfg.elite_weight_beta * (top - top[0]))
    w = (w / w.sum())[:, None, None]
    e_mean = (w * seqs[idx]).sum(0)
    torch.testing.assert_close(info.plan, 0.5 * torch.zeros(10, 4) + 0.5 * e_mean)


# --- agents --------------------------------------------------------------------------------------


@pytest.mark.parametrize("propagation", ["ts1", "all"])
def test_agent_shapes_dtypes_and_bounds(trained_tiny, propagation):
    from jetx.trainer.pets.agent import PetsAgent
    from jetx.trainer.reward.models import OracleReward

    model, _, val, _ = trained_tiny
    agent = PetsAgent(model, OracleReward("chase"), np.random.default_rng(0), PlannerConfig(propagation=propagation))
    agent.reset()
    action = agent.act(val.states[0].astype(np.float64))
    assert action.shape == (4,) and action.dtype == np.float64
    assert np.all(np.abs(action) <= 1.0) and np.isfinite(action).all()
    info = agent.last_info
    assert info.plan.shape == (10, 4) and info.plan.dtype == torch.float32
    assert len(info.mean_returns) == 10 and math.isfinite(info.best_return)
    # the objective sees [N, H + 1, 37] (ts1) or [E, N, H + 1, 37] (all) predicted states
    seqs = torch.zeros(20, 10, 4)
    traj = agent.objective.rollout(seqs, None if propagation == "all" else 0)
    lead = (model.n_members, 20) if propagation == "all" else (20,)
    assert traj.shape == (*lead, 11, STATE_DIM) and traj.dtype == torch.float32
    with pytest.raises(JetxError, match="37 values"):
        agent.act(np.zeros(5))


def test_seeded_planning_is_reproducible(trained_tiny):
    from jetx.trainer.pets.agent import PetsAgent
    from jetx.trainer.reward.models import OracleReward

    model, _, val, _ = trained_tiny

    def actions(seed: int) -> np.ndarray:
        agent = PetsAgent(model, OracleReward("land"), np.random.default_rng(seed))
        agent.reset()
        return np.stack([agent.act(s) for s in val.states[:4]])

    np.testing.assert_array_equal(actions(7), actions(7))
    assert not np.array_equal(actions(7), actions(8))


def test_agent_rejects_a_reward_model_with_other_features(trained_tiny):
    from jetx.trainer.pets.agent import PetsAgent

    class Partial:
        feature_names = ["dist", "alt"]

        def predict(self, x):
            return x[..., 0]

    with pytest.raises(JetxError, match="FEATURE_NAMES"):
        PetsAgent(trained_tiny[0], Partial(), np.random.default_rng(0))


def test_make_policy_errors():
    from jetx.trainer.pets.policies import make_policy

    with pytest.raises(JetxError, match="unknown policy"):
        make_policy("greedy", "chase", np.random.default_rng(0))
    with pytest.raises(JetxError, match="needs a reward model"):
        make_policy("learnt", "chase", np.random.default_rng(0))
    with pytest.raises(JetxError, match="unknown task"):
        make_policy("oracle", "loop", np.random.default_rng(0))


# --- pretraining entry points --------------------------------------------------------------------


def test_pretrain_on_given_data_writes_a_loadable_file_with_errors(tmp_path):
    from jetx.trainer.pets.pretrain import pretrain

    data = _synthetic_transitions(n_episodes=12)
    out = tmp_path / "dyn.pt"
    cfg = PretrainConfig(steps=60, batch=32, eval_every=20, patience=0)
    told = []
    model, meta = pretrain("follow", out, cfg, TINY, data=data, progress=lambda *event: told.append(event))
    # given data: no collecting; training from 0, a report per validation check, then 'trained'
    assert [(phase, done, total) for phase, done, total, _ in told] == [
        ("training", 0, 60), ("training", 20, 60), ("training", 40, 60), ("training", 60, 60), ("trained", 60, 60)]
    assert told[0][3] == {} and set(told[1][3]) >= {"train_loss", "val_loss", "val_mse"}
    assert told[-1][3] == {"best_val_mse": min(meta["val_mse"])}
    loaded = load_dynamics("follow", out)
    assert loaded.meta["steps_done"] == 60 and loaded.meta["stop_reason"] == "steps"
    errs = meta["errors_random"]
    assert set(errs) == {"1", "10"} and errs["10"]["n"] > 0
    from jetx.trainer.flight.state import STATE_GROUPS

    assert set(errs["1"]["model"]) == set(STATE_GROUPS)
    assert all(math.isfinite(v) for v in errs["1"]["model"].values())
    # continue training from the file: same normalisation, steps add up
    out2 = tmp_path / "dyn2.pt"
    _, meta2 = pretrain("follow", out2, cfg, data=data, init=out)
    assert meta2["steps_before"] == meta["total_steps"] and meta2["total_steps"] > meta["total_steps"]
    torch.testing.assert_close(load_dynamics("follow", out2).in_std, loaded.in_std)
    payload = read_weights_file(out)
    assert payload["state_dict"]["weights.0"].dtype == torch.float16  # small files
    assert payload["state_dict"]["in_std"].dtype == torch.float32  # normalisation kept exact


def test_training_stops_on_a_plateau():
    data = _synthetic_transitions(n_episodes=10)
    train, val = split_episodes(data, 0.2, seed=0)
    model = DynamicsEnsemble(TINY, seed=0)
    # an impossible improvement threshold: every check after the first is "no progress"
    res = train_ensemble(model, train, val, PretrainConfig(steps=10_000, batch=16, eval_every=10, patience=3,
                                                        min_improvement=0.99))
    assert res.stop_reason == "plateau" and res.steps_done == 40


def test_transitions_skip_the_absorbing_failure_padding():
    from jetx.trainer.flight.trajectory import Trajectory

    rng = np.random.default_rng(0)
    S = _plausible_states(rng, 4)
    # 3 flown steps, then padded to 5 with the final state and zero actions (as fly_episode does)
    states = np.concatenate([S, S[-1:], S[-1:]])
    actions = np.concatenate([rng.uniform(-1, 1, (3, 4)), np.zeros((2, 4))])
    tr = Trajectory("land", states, actions, np.zeros((5, 30)), np.zeros(5), end_reason="ground_contact",
                    info={"flown_steps": 3})
    data = Transitions.from_trajectories([tr, tr])
    assert len(data) == 6
    np.testing.assert_allclose(data.next_states[:3], S[1:].astype(np.float32))
    assert [len(a) for _, a in data.episodes()] == [3, 3]


def test_predicted_states_are_clamped_to_the_training_range(trained_tiny, tmp_path):
    model, train, val, _ = trained_tiny
    lo, hi = model.state_low, model.state_high
    assert torch.isinf(lo[[0, 1, 19, 20]]).all() and torch.isfinite(lo[2:19]).all()  # x, y unbounded
    span = torch.as_tensor(np.concatenate([train.states, train.next_states])).amax(0)[18]
    assert float(hi[18]) > float(span)  # the margin widens the range
    far = torch.as_tensor(val.states[:4]).clone()
    far[:, 3:6] *= 1e4  # absurd velocities: the one-step prediction must stay in the box
    with torch.inference_mode():
        nxt = model.step(far, torch.zeros(4, 4), member=0)
    keep = [i for i in range(STATE_DIM) if i not in model.unit_index.tolist()]
    assert (nxt[:, keep] <= hi[keep]).all() and (nxt[:, keep] >= lo[keep]).all()

    # files from before the clamp (no bounds stored) still load, unbounded
    path = tmp_path / "old.pt"
    save_dynamics(model, path, "chase")
    payload = read_weights_file(path)
    del payload["state_dict"]["state_low"], payload["state_dict"]["state_high"]
    torch.save(payload, path)
    old = load_dynamics("chase", path)
    assert torch.isinf(old.state_high).all()


# --- predicted termination ---------------------------------------------------------------------------


class _RunwayDynamics:
    """EJ flies 100 m per step along the runway (+y, RJ at the origin facing +y); state[2] counts steps."""

    n_members = 2

    def step(self, states, actions, member, generator=None):
        nxt = states.clone()
        nxt[..., 1] += 100.0
        nxt[..., 2] += 1.0
        return nxt

    def step_all(self, states, actions, generator=None):
        return self.step(states, actions, 0)


def _runway_start() -> torch.Tensor:
    s = torch.zeros(STATE_DIM)
    s[1] = -350.0  # 350 m short of the touchdown point: s_4 (after step 3) is the first past it
    s[RJ_FWD] = torch.tensor([0.0, 1.0, 0.0])
    return s


@pytest.mark.parametrize("propagation", ["ts1", "all"])
def test_a_candidate_that_passes_the_touchdown_point_scores_only_up_to_that_step(propagation):
    from jetx.trainer.flight.tasks import passed_touchdown, success_termination

    def reward(s, s1):  # 2^h for imagined step h, so the return names the steps that counted
        return torch.pow(2.0, s[..., 2])

    cfg = PlannerConfig(propagation=propagation)
    seqs = torch.zeros(5, cfg.horizon, 4)
    masked = ModelObjective(_RunwayDynamics(), reward, cfg, torch.Generator().manual_seed(0),
                            termination_fn=success_termination("land"))
    plain = ModelObjective(_RunwayDynamics(), reward, cfg, torch.Generator().manual_seed(0))
    for obj in (masked, plain):
        obj.set_state(_runway_start())
    with torch.inference_mode():
        assert torch.equal(masked(seqs, 0), torch.full((5,), 1.0 + 2 + 4 + 8))  # steps 0-3
        assert torch.equal(plain(seqs, 0), torch.full((5,), 2.0**10 - 1))  # all 10 steps
    traj = plain.rollout(seqs, 0)[0]
    flags = passed_touchdown(traj[:-1], traj[1:])
    assert flags.tolist() == [False] * 3 + [True] * 7
    assert success_termination("chase") is None and success_termination("follow") is None


def test_the_simulator_and_the_planner_share_lands_termination():
    """passed_touchdown on numpy (the simulator's path) and torch (the planner's) agree, and the flown
    Land episode ends at the first state it flags."""
    from jetx.trainer.flight.policies import RandomPolicy
    from jetx.trainer.flight.tasks import fly_episode, passed_touchdown, runway_progress

    rng = np.random.default_rng(0)
    s = _plausible_states(rng, 64)
    s1 = _plausible_states(rng, 64)
    s1[:, 1] = rng.normal(size=64) * 30.0
    s1[:, 20] = 0.0
    flags = passed_touchdown(s, s1)
    assert flags.dtype == np.bool_ and 0 < flags.sum() < 64
    assert passed_touchdown(torch.from_numpy(s), torch.from_numpy(s1)).numpy().tolist() == flags.tolist()
    tr = None
    for seed in range(40):
        tr = fly_episode("land", RandomPolicy(np.random.default_rng(seed)), seed)
        if tr.end_reason == "passed_touchdown":
            break
    assert tr is not None and tr.end_reason == "passed_touchdown"
    flown = passed_touchdown(tr.states[:-1], tr.states[1:])
    assert flown[-1] and not flown[:-1].any() and runway_progress(tr.states[-1]) >= 0


def test_make_policy_gives_land_agents_the_touchdown_termination(trained_tiny):
    from jetx.trainer.flight.tasks import passed_touchdown
    from jetx.trainer.pets.policies import make_policy

    model = trained_tiny[0]
    land = make_policy("oracle", "land", np.random.default_rng(0), dynamics=model)
    chase = make_policy("oracle", "chase", np.random.default_rng(0), dynamics=model)
    assert land.objective.termination_fn is passed_touchdown and chase.objective.termination_fn is None


# --- the planner's fused rollout ------------------------------------------------------------------


@pytest.fixture(scope="module")
def chase() -> DynamicsEnsemble:
    return load_dynamics("chase")


def _start(model: DynamicsEnsemble, k: int) -> torch.Tensor:
    # a state inside the training range: the middle of the clamp range, horizontal positions at 0
    lo, hi = model.state_low.clone(), model.state_high.clone()
    mid = torch.where(torch.isfinite(lo) & torch.isfinite(hi), 0.5 * (lo + hi), torch.zeros_like(lo))
    g = torch.Generator().manual_seed(k)
    span = torch.where(torch.isfinite(hi - lo), hi - lo, torch.zeros_like(lo))
    return mid + 0.1 * span * (torch.rand(STATE_DIM, generator=g) - 0.5)


@pytest.mark.parametrize("member", [0, 3, None])
@pytest.mark.parametrize("activation, bounded", [("silu", True), ("relu", True), ("relu", False)])
def test_fused_rollout_is_bit_identical(chase, member, activation, bounded):
    model = chase if (activation, bounded) == ("silu", True) else _variant(chase, activation, bounded)
    fused = FusedRollout(model)
    g = torch.Generator().manual_seed(1)
    for k in range(3):  # the reused buffers give the same states call after call
        s0 = _start(model, k)
        actions = torch.rand(20, 10, 4, generator=g) * 2 - 1
        with torch.inference_mode():
            got, bad = fused(s0, actions, member)
            ref = model.rollout(s0, actions, member)
        assert torch.equal(got, ref)
        assert not bad.any()


def test_fused_rollout_flags_non_finite_candidates(chase):
    fused = FusedRollout(chase)
    actions = torch.zeros(6, 5, 4)
    actions[2, 3] = float("nan")
    with torch.inference_mode():
        traj, bad = fused(_start(chase, 0), actions, 1)
    assert bad.tolist() == [False, False, True, False, False, False]
    assert torch.isnan(traj[4:, 2]).all() and torch.isfinite(traj[:, [0, 1, 3, 4, 5]]).all()
    with torch.inference_mode():
        _, bad = fused(_start(chase, 0), torch.zeros(6, 5, 4), None)
    assert not bad.any()  # the flags are cleared for every call


def test_agent_plans_the_same_actions_as_the_reference_rollout(chase):
    # the whole planner on the fused path and on `DynamicsEnsemble.rollout`: identical decisions
    cfg = PlannerConfig(iterations=4)
    agents = [PetsAgent(chase, OracleReward("chase"), np.random.default_rng(7), cfg) for _ in range(2)]
    agents[1].objective._fused = None  # the reference path
    states = [np.asarray(_start(chase, k), dtype=np.float64) for k in range(4)]
    for s in states:
        a, b = agents[0].act(s), agents[1].act(s)
        assert np.array_equal(a, b)
        assert agents[0].last_info.best_return == agents[1].last_info.best_return


def test_objective_rollout_is_a_copy_of_the_reused_buffer(chase):
    agent = PetsAgent(chase, OracleReward("chase"), np.random.default_rng(0), PlannerConfig())
    agent.objective.set_state(_start(chase, 0))
    first = agent.objective.rollout(torch.zeros(20, 10, 4), 0)
    agent.objective.rollout(torch.ones(20, 10, 4), 0)
    with torch.inference_mode():
        ref = chase.rollout(_start(chase, 0), torch.zeros(20, 10, 4), 0).movedim(0, -2)
    assert torch.equal(first, ref)
