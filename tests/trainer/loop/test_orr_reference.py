"""Reference data (ORR medians, evaluation dataset): format, cache keys, noise policy. No flying here."""

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.loop.orr_reference import NoisyPolicy, ReferenceData, ReferenceSettings, cache_path


def sample(settings: ReferenceSettings) -> ReferenceData:
    rng = np.random.default_rng(0)
    return ReferenceData(
        settings=settings, oracle_returns=np.array([-10.0, -20.0, -30.0]), random_returns=np.array([-90.0, -80.0, -70.0]),
        eval_X=rng.normal(size=(7, 30)), eval_traj=np.array([0, 0, 0, 1, 1, 2, 2]),
        eval_oracle_rewards=rng.normal(size=7), eval_noise=np.array([0.0, 0.5, 1.0]), info={"note": "hand-made"},
    )


def test_round_trip_and_medians():
    s = ReferenceSettings("chase", rollouts=3, eval_trajectories=3, planner={"iterations": 2})
    ref = sample(s)
    back = ReferenceData.from_bytes(ref.to_bytes())
    assert back.settings == s and back.info == {"note": "hand-made"}
    for name in ("oracle_returns", "random_returns", "eval_X", "eval_traj", "eval_oracle_rewards", "eval_noise"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ref, name))
    assert back.median_oracle == -20.0 and back.median_random == -80.0


def test_cache_key_follows_every_setting(tmp_path, monkeypatch):
    monkeypatch.setenv("JETX_CACHE_DIR", str(tmp_path))
    base = ReferenceSettings("land")
    variants = [ReferenceSettings("chase"), ReferenceSettings("land", rollouts=99),
                ReferenceSettings("land", eval_trajectories=50), ReferenceSettings("land", noise_max=0.5),
                ReferenceSettings("land", planner={"iterations": 2}), ReferenceSettings("land", dynamics="x.pt")]
    keys = {base.key()} | {v.key() for v in variants}
    assert len(keys) == 1 + len(variants)
    assert base.key() == ReferenceSettings("land").key()  # stable
    assert cache_path(base).parent == tmp_path and base.key() in cache_path(base).name


def test_foreign_and_newer_files_are_refused():
    with pytest.raises(JetxError, match="not jetx reference data"):
        ReferenceData.from_bytes(b"PK\x03\x04 garbage", source="r.npz")
    import io
    import json

    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps({"format": "jetx.reference", "version": 99, "settings": {}})))
    with pytest.raises(JetxError, match="newer"):
        ReferenceData.from_bytes(buf.getvalue(), source="r.npz")


def test_noisy_policy_perturbs_and_clips():
    class Fixed:
        name = "fixed"

        def reset(self):
            self.resets = getattr(self, "resets", 0) + 1

        def act(self, state):
            return np.array([0.0, 0.95, -0.95, 0.5])

    base = Fixed()
    quiet = NoisyPolicy(base, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(quiet.act(np.zeros(37)), [0.0, 0.95, -0.95, 0.5])
    loud = NoisyPolicy(base, 2.0, np.random.default_rng(0))
    acts = np.array([loud.act(np.zeros(37)) for _ in range(200)])
    assert np.all(np.abs(acts) <= 1.0) and acts.std(axis=0).min() > 0.3
    loud.reset()
    assert base.resets == 1


def test_larger_data_serves_smaller_requests_by_prefix():
    from jetx.trainer.loop.orr_reference import evalset_noise, serves, subset

    big = ReferenceSettings("chase", rollouts=3, eval_trajectories=3, planner={"iterations": 2})
    small = ReferenceSettings("chase", rollouts=2, eval_trajectories=2, planner={"iterations": 2})
    assert serves(big, small) and not serves(small, big)
    assert not serves(big, ReferenceSettings("chase", rollouts=2, eval_trajectories=2))  # other planner
    part = subset(sample(big), small)
    assert part.settings == small
    assert part.oracle_returns.tolist() == [-10.0, -20.0] and part.random_returns.tolist() == [-90.0, -80.0]
    assert part.eval_traj.tolist() == [0, 0, 0, 1, 1] and part.eval_X.shape == (5, 30)
    assert part.eval_noise.tolist() == [0.0, 0.5]
    # trajectory k's noise depends on k only, so prefixes of any size are the same trajectories
    assert evalset_noise(1.0, 0) == 0.0
    assert [round(evalset_noise(1.0, k), 3) for k in range(1, 5)] == [0.618, 0.236, 0.854, 0.472]


def test_land_data_planned_before_predicted_termination_is_stale():
    # Land's oracle agent flies differently once imagined rollouts stop at the predicted touchdown pass,
    # so reference data made before that (no planning_version: 1) must be rebuilt, not trusted.
    from jetx.trainer.loop.orr_reference import PLANNING_VERSION, ReferenceData, stale_reason

    z = np.zeros(1)
    old = ReferenceData(ReferenceSettings("land"), z, z, np.zeros((1, 30)), z.astype(int), z, z, info={})
    why = stale_reason(old)
    assert why is not None and "planning version 1" in why and PLANNING_VERSION >= 2
