"""The held-out pools shipped for the generalisation and query benchmarks: current, whole, and split right."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks import heldout  # noqa: E402

TASKS = ("follow", "chase", "land")


@pytest.mark.parametrize("task", TASKS)
def test_shipped_pool_was_flown_with_todays_assets(task: str) -> None:
    # A changed reference set or dynamics file without a rebuilt pool would make the benchmarks score
    # yesterday's agents: rebuild with `python benchmarks/heldout.py --task TASK --rebuild`.
    with np.load(heldout.pool_path(task), allow_pickle=False) as f:
        recorded = {k: str(f[f"{k}_sha256"]) for k in ("reference", "dynamics")}
        assert int(f["version"]) == heldout.POOL_VERSION
    assert recorded == heldout.pool_assets(task)


@pytest.mark.parametrize("task", TASKS)
def test_pool_holds_every_agent_and_consistent_rows(task: str) -> None:
    pool = heldout.load_pool(task, build=False)
    ids, counts = np.unique(pool["traj"], return_counts=True)
    assert len(ids) == len(pool["agent"]) == len(pool["noise"]) == 370
    assert np.all(np.diff(pool["traj"]) >= 0), "rows of a trajectory must be contiguous"
    assert pool["X"].dtype == np.float64 and pool["X"].shape == (len(pool["traj"]), len(pool["feature_names"]))
    assert np.all(np.isfinite(pool["X"])) and np.all(np.isfinite(pool["reward"]))
    assert np.bincount(pool["agent"]).tolist() == [heldout.N_ORACLE, heldout.N_RANDOM,
                                                   len(heldout.TREE_SIZES) * heldout.FLIGHTS_PER_TREE]
    assert counts.min() >= 1


def _trajectory_digests(X: np.ndarray, traj: np.ndarray) -> tuple[set[bytes], set[bytes]]:
    """(whole trajectories, first rows) of features as float32 bytes, the precision the pools store."""
    X32 = np.ascontiguousarray(X, dtype=np.float32)
    starts = np.flatnonzero(np.r_[True, traj[1:] != traj[:-1]])
    ends = np.r_[starts[1:], len(traj)]
    return {X32[s:e].tobytes() for s, e in zip(starts, ends)}, {X32[s].tobytes() for s in starts}


@pytest.mark.parametrize("task", TASKS)
def test_pool_shares_no_flight_with_the_evaluation_set_or_reference_rollouts(task: str) -> None:
    # Models tuned and scored on the pools must never have seen the flights Table 1 scores them on.
    from jetx.trainer.loop.orr_reference import ReferenceData, asset_path

    ref = ReferenceData.from_bytes(asset_path(task).read_bytes())
    pool = heldout.load_pool(task, build=False)
    pool_whole, pool_starts = _trajectory_digests(pool["X"], pool["traj"])
    eval_whole, eval_starts = _trajectory_digests(ref.eval_X, ref.eval_traj)
    assert len(pool_whole) == 370 and len(eval_whole) == len(np.unique(ref.eval_traj))
    assert not pool_whole & eval_whole
    assert not pool_starts & eval_starts, "a pool flight starts where an evaluation flight does"
    # the reference rollouts keep only their returns: a shared random flight would repeat one exactly
    ids, inv = np.unique(pool["traj"], return_inverse=True)
    returns = np.bincount(inv, weights=pool["reward"])
    assert not set(returns.tolist()) & (set(ref.random_returns.tolist()) | set(ref.oracle_returns.tolist()))


def test_split_is_disjoint_and_seeded() -> None:
    a = heldout.heldout_split("chase", seed=3)
    b = heldout.heldout_split("chase", seed=3)
    c = heldout.heldout_split("chase", seed=4)
    assert not set(a["ids_train"]) & set(a["ids_test"])
    assert (len(a["ids_train"]), len(a["ids_test"])) == (200, 100)
    assert np.array_equal(a["ids_test"], b["ids_test"]) and not np.array_equal(a["ids_test"], c["ids_test"])
    pa = a["sample_prefs"](50, np.random.default_rng(0))
    pb = b["sample_prefs"](50, np.random.default_rng(0))
    assert all(np.array_equal(x, y) for x, y in zip(pa, pb))
    assert set(pa[0]) | set(pa[1]) <= set(a["ids_train"])


def test_changed_assets_warn_and_wrong_version_refuses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    with np.load(heldout.pool_path("land"), allow_pickle=False) as f:
        pool = {k: f[k] for k in f.files}
    monkeypatch.setattr(heldout, "POOL_DIR", tmp_path)
    np.savez_compressed(heldout.pool_path("land"), **dict(pool, dynamics_sha256=np.array("0" * 64)))
    loaded = heldout.load_pool("land", build=False)
    assert len(np.unique(loaded["traj"])) == 370
    err = capsys.readouterr().err
    assert "land held-out pool was flown with other dynamics assets" in err and "--rebuild" in err
    np.savez_compressed(heldout.pool_path("land"), **dict(pool, version=np.array(heldout.POOL_VERSION + 1)))
    with pytest.raises(ValueError, match="pool version"):
        heldout.load_pool("land", build=False)
    monkeypatch.setattr(heldout, "POOL_DIR", tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match="no held-out pool for land"):
        heldout.load_pool("land", build=False)
