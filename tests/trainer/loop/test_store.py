"""The SQLite run store: round trips, ids, constraints, read-only opening, foreign files."""

import sqlite3

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.reward.tree import RewardTree
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory


def make_traj(rng: np.random.Generator, T: int = 5) -> Trajectory:
    return Trajectory(
        "chase", rng.normal(size=(T + 1, 37)), rng.uniform(-1, 1, (T, 4)), rng.normal(size=(T, 30)),
        rng.normal(size=T), seed=int(rng.integers(100)), end_reason="time_limit", info={"policy": "random"},
    )


def test_round_trip_of_a_run(tmp_path):
    rng = np.random.default_rng(1)
    trajs = [make_traj(rng, T) for T in (5, 3, 4)]
    with RunStore.create(tmp_path / "run", {"task": "chase", "seed": 0}) as store:
        ids = [store.add_trajectory(t, episode=i, leaf_ids=np.arange(t.length)) for i, t in enumerate(trajs)]
        store.add_preference(1, 0, 1.0, "oracle", episode=1)
        store.add_preference(2, 0, 0.5, "oracle", episode=2)
        tree = RewardTree.single_leaf([f"f{i}" for i in range(30)], 1.5)
        assert store.add_update(2, "tree", tree=tree, loss_01=0.25) == 1
        store.put_metrics(2, {"orr": 0.3})
    assert ids == [0, 1, 2]
    store = RunStore.open(tmp_path / "run")
    assert store.config == {"task": "chase", "seed": 0}
    assert "jetx" in store.versions
    back = store.trajectory(1)
    np.testing.assert_array_equal(back.states, trajs[1].states)
    np.testing.assert_array_equal(back.info["leaf_ids"], np.arange(3))
    assert back.info["episode"] == 1 and back.info["policy"] == "random"
    X, owner = store.features()
    assert X.shape == (12, 30) and owner.tolist() == [0] * 5 + [1] * 3 + [2] * 4
    prefs = store.preferences()
    assert prefs.a.tolist() == [1, 2] and prefs.p.tolist() == [1.0, 0.5]
    assert store.reward_tree() == tree and store.update(1).loss_01 == 0.25
    assert store.metrics() == [{"episode": 2, "orr": 0.3}]


def test_constraints_reject_bad_preferences(tmp_path):
    rng = np.random.default_rng(2)
    store = RunStore.create(tmp_path / "run", {})
    store.add_trajectory(make_traj(rng))
    store.add_trajectory(make_traj(rng))
    store.add_preference(0, 1, 1.0, "alice")
    with pytest.raises(JetxError, match="UNIQUE"):
        store.add_preference(0, 1, 0.0, "alice")
    store.add_preference(0, 1, 0.0, "bob")  # another annotator may answer the same pair
    with pytest.raises(JetxError, match="itself"):
        store.add_preference(1, 1, 1.0, "alice")
    with pytest.raises(JetxError, match="outside"):
        store.add_preference(0, 1, 1.5, "alice")
    with pytest.raises(JetxError, match="rejected"):
        store.add_preference(0, 7, 1.0, "alice")  # unknown trajectory
    assert len(store.preferences()) == 2 and len(store.preferences("bob")) == 1


def test_a_failed_transaction_leaves_nothing_behind(tmp_path):
    rng = np.random.default_rng(3)
    store = RunStore.create(tmp_path / "run", {})
    with pytest.raises(RuntimeError):
        with store.transaction():
            store.add_trajectory(make_traj(rng))
            raise RuntimeError("crash mid-episode")
    assert store.n_trajectories() == 0


def test_missing_out_of_range_and_foreign_inputs(tmp_path):
    with pytest.raises(JetxError, match="no such run"):
        RunStore.open(tmp_path / "nothing")
    store = RunStore.create(tmp_path / "run", {})
    with pytest.raises(JetxError, match="no reward-model updates"):
        store.reward_tree()
    with pytest.raises(JetxError, match="valid: none yet"):
        store.trajectory(0)
    with pytest.raises(JetxError, match="already exists"):
        RunStore.create(tmp_path / "run", {})
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "run.sqlite").write_text("not a database")
    with pytest.raises(JetxError, match="not an SQLite file"):
        RunStore.open(tmp_path / "junk")
    other = tmp_path / "other" / "run.sqlite"
    other.parent.mkdir()
    sqlite3.connect(other).execute("CREATE TABLE meta (key TEXT, value TEXT)").connection.commit()
    with pytest.raises(JetxError, match="something else"):
        RunStore.open(other)


def test_newer_schema_is_refused(tmp_path):
    store = RunStore.create(tmp_path / "run", {})
    store._conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    store.close()
    with pytest.raises(JetxError, match="newer"):
        RunStore.open(tmp_path / "run")


def test_read_only_store_refuses_writes(tmp_path):
    RunStore.create(tmp_path / "run", {}).close()
    store = RunStore.open(tmp_path / "run", readonly=True)
    with pytest.raises(JetxError, match="read-only"):
        store.set_status("running")


@pytest.mark.parametrize("name", ["run#1", "run?mode=rwc", "run%41", "run \udcff"])
def test_read_only_open_of_a_run_whose_name_a_uri_would_cut(tmp_path, name):
    rng = np.random.default_rng(3)
    with RunStore.create(tmp_path / name, {"task": "chase", "seed": 0}) as store:
        store.add_trajectory(make_traj(rng), episode=0)
    def files() -> list[str]:  # SQLite's own -wal/-shm companions of a WAL store aside
        return sorted(p.name for p in tmp_path.rglob("*") if not p.name.endswith(("-wal", "-shm")))

    before = files()
    store = RunStore.open(tmp_path / name)
    assert store.config == {"task": "chase", "seed": 0}
    assert store.features()[0].shape == (5, 30)
    assert files() == before  # no stray file made by a cut path


def test_a_reversed_pair_from_the_same_annotator_is_refused(tmp_path):
    rng = np.random.default_rng(4)
    with RunStore.create(tmp_path / "run", {}) as store:
        for _ in range(2):
            store.add_trajectory(make_traj(rng))
        store.add_preference(0, 1, 1.0, "alice")
        with pytest.raises(JetxError, match=r"already answered the pair as \(0, 1\)"):
            store.add_preference(1, 0, 1.0, "alice")
        store.add_preference(1, 0, 0.0, "bob")  # another annotator may answer it either way
        assert len(store.preferences("alice")) == 1 and len(store.preferences()) == 2


def test_a_full_disk_is_one_clear_error_and_keeps_what_was_written(tmp_path):
    rng = np.random.default_rng(5)
    store = RunStore.create(tmp_path / "run", {})
    store.add_trajectory(make_traj(rng))
    pages = store._conn.execute("PRAGMA page_count").fetchone()[0]
    store._conn.execute(f"PRAGMA max_page_count = {pages + 2}")  # the database file cannot grow: SQLITE_FULL
    big = Trajectory("chase", rng.normal(size=(2001, 37)), rng.uniform(-1, 1, (2000, 4)),
                     rng.normal(size=(2000, 30)), rng.normal(size=2000), seed=1, end_reason="time_limit")
    with pytest.raises(JetxError, match="cannot write the run store .*full.*last completed write"):
        with store.transaction():
            store.add_trajectory(big)
    store.close()
    again = RunStore.open(tmp_path / "run")
    assert again.n_trajectories() == 1
