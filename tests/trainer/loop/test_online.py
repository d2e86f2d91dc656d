"""The online loop: preference schedule, exact resume, SIGKILL safety, eval, `jetx runs`, CLI errors.

Runs here fly the real JSBSim tasks with the shipped PETS dynamics, with a cheap planner setting (2 CEM
iterations of 8 candidates instead of 10 of 20) and tiny reference data, so the whole file takes well
under a minute or two on 2 shared cores; the loop itself is the one `jetx train` runs.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.trainer.loop.config import TrainConfig
from jetx.trainer.loop.online import _prefs_after, episode_streams, n_new_prefs, prefs_target, resume, train
from jetx.trainer.loop.runs import content_digest, list_runs
from jetx.trainer.loop.store import RunStore

from cheap_loop import CHEAP


def cheap(**kw) -> TrainConfig:
    return TrainConfig(**{**CHEAP, "task": "chase", "model": "tree", "episodes": 5, "prefs": 8, "seed": 3, **kw})


@pytest.fixture(scope="module")
def finished_run(cache_dir, tmp_path_factory):
    """One finished tiny tree run, shared by the read-only tests."""
    run = tmp_path_factory.mktemp("runs") / "chase-tree"
    train(cheap(), run)
    return run


# -- the schedule (pure) ------------------------------------------------------------------------------


def test_paper_budget_is_spread_exactly_with_none_in_the_first_episode():
    cfg = TrainConfig()
    assert cfg.k_batch == 5.0
    done, per_episode = 0, []
    for e in range(1, cfg.episodes + 1):
        k = n_new_prefs(cfg, e, done)
        assert k <= e - 1  # one pair per earlier trajectory at most: pairs never repeat
        per_episode.append(k)
        done += k
    assert per_episode[0] == 0 and done == 1000 == _prefs_after(cfg, 200)
    assert per_episode[1:5] == [1, 2, 3, 4]  # episodes 2..5 can pair with 1..4 earlier trajectories
    assert sum(per_episode[:10]) == prefs_target(cfg, 10) == 45  # the early shortfall is made up by episode 10
    assert set(per_episode[10:]) <= {5, 6}  # then K_batch = 5 (an extra one where the floor steps)


def test_small_budgets_and_validation():
    cfg = TrainConfig(episodes=4, prefs=6)  # 6 = every pair of 4 trajectories
    assert [n_new_prefs(cfg, e, _prefs_after(cfg, e - 1)) for e in range(1, 5)] == [0, 1, 2, 3]
    for bad, match in ((dict(prefs=7, episodes=4), "distinct pairs"), (dict(task="mars"), "unknown task"),
                       (dict(model="svm"), "unknown model"), (dict(episodes=0), "episodes"),
                       (dict(gamma=0.0), "gamma"), (dict(epsilon=2.0), "epsilon"), (dict(alpha=-1.0), "alpha")):
        with pytest.raises(JetxError, match=match):
            TrainConfig(**bad)
    assert TrainConfig(task="land").tree_return_sign == "negative"
    assert TrainConfig(task="chase").tree_return_sign == "positive"


def test_episode_streams_depend_only_on_seed_and_episode():
    a, b, c = episode_streams(0, 7), episode_streams(0, 7), episode_streams(0, 8)
    assert a.ic_seed == b.ic_seed != c.ic_seed
    assert a.pairs.random() == b.pairs.random()
    assert a.fit.random() != c.fit.random()


# -- runs -----------------------------------------------------------------------------------------------


def check_invariants(run: Path, cfg: TrainConfig) -> int:
    """The store of a (possibly killed) run is a consistent prefix of the run; returns its episodes."""
    with RunStore.open(run) as store:
        n = len(store.online_episodes())
        assert store.online_episodes() == list(range(1, n + 1))
        assert store.trajectory_ids() == list(range(n))
        assert store.n_updates == store.n_metrics() == n
        prefs = store.preferences()
        assert len(prefs) == _prefs_after(cfg, n)
        pairs = {frozenset((int(x), int(y))) for x, y in zip(prefs.a, prefs.b)}
        assert len(pairs) == len(prefs)  # no pair twice
        assert np.all(prefs.a != prefs.b)
        # each episode's preferences compare its new trajectory with earlier ones
        assert np.all(prefs.a == prefs.episode - 1) and np.all(prefs.b < prefs.a)
    return n


@pytest.mark.parametrize("model", ["tree", "nn"])
def test_resumed_run_equals_uninterrupted_run(cache_dir, tmp_path, model):
    cfg = cheap(model=model, **({"episodes": 4, "prefs": 6} if model == "nn" else {}))  # NN updates cost ~1 s
    n = cfg.episodes
    whole = train(cfg, tmp_path / "whole")
    assert whole.status == "finished" and whole.episodes_done == n

    class Crash(Exception):
        pass

    def crash_after_2(row, _cfg):
        if row["episode"] == 2:
            raise Crash

    with pytest.raises(Crash):
        train(cfg, tmp_path / "cut", progress=crash_after_2)
    assert check_invariants(tmp_path / "cut", cfg) == 2
    with RunStore.open(tmp_path / "cut") as store:
        assert store.status == "stopped"
    res = resume(tmp_path / "cut")
    assert res.resumed_from == 2 and res.status == "finished"
    assert check_invariants(tmp_path / "cut", cfg) == n
    assert content_digest(tmp_path / "cut") == content_digest(tmp_path / "whole")
    if model == "tree":  # the digest does tell runs apart: another seed differs in every table
        train(cheap(model=model, seed=4), tmp_path / "other")
        other = content_digest(tmp_path / "other")
        assert all(other[k] != v for k, v in content_digest(tmp_path / "whole").items())


def test_metrics_models_and_store_contents(finished_run, cache_dir, tmp_path):
    with RunStore.open(finished_run) as store:
        rows = store.metrics()
        assert [r["episode"] for r in rows] == [1, 2, 3, 4, 5]
        first, last = rows[0], rows[-1]
        assert first["n_prefs"] == 0 and first["loss_01"] is None and first["n_leaves"] == 1
        assert last["n_prefs"] == 8 and 0.0 <= last["loss_01"] <= 1.0
        for r in rows:
            assert r["oracle_return"] == pytest.approx(store.trajectory(r["episode"] - 1).oracle_return)
            for key in ("orr", "eval_pearson", "eval_kendall", "fly_s", "fit_s", "metrics_s"):
                assert key in r
        # the tree of every update is stored, with leaf ids of the trajectory it flew next
        tree = store.reward_tree(4)
        tr = store.trajectory(4)
        np.testing.assert_array_equal(tr.info["leaf_ids"], tree.apply(tr.features))
        assert store.reward_tree().n_leaves == last["n_leaves"]
        assert store.artifact("reference") is not None
    # the variance-criterion tree and the oracle agent run through the same loop
    var = train(cheap(model="tree-var", episodes=3, prefs=3), tmp_path / "var")
    assert var.last_metrics["n_leaves"] >= 1
    jx = train(cheap(model="tree-jetx", episodes=3, prefs=3), tmp_path / "jetx")
    with RunStore.open(tmp_path / "jetx", readonly=True) as store:
        assert store.reward_tree().fit_info["recipe"] == "jetx"
    assert jx.last_metrics["n_leaves"] >= 1
    orc = train(cheap(model="oracle", episodes=3, prefs=3), tmp_path / "oracle")
    assert orc.last_metrics["n_leaves"] is None and orc.last_metrics["eval_kendall"] == pytest.approx(1.0)


def _committed(run: Path) -> int:
    try:
        with RunStore.open(run) as store:
            return len(store.online_episodes())
    except (JetxError, sqlite3.Error):
        return 0  # not created yet, or being created


@pytest.mark.slow
def test_sigkill_at_random_points_loses_nothing_and_ends_like_an_uninterrupted_run(cache_dir, tmp_path):
    cfg = cheap(episodes=8, prefs=20, seed=11)
    (tmp_path / "cheap.json").write_text(json.dumps({**CHEAP}))
    train(cfg, tmp_path / "whole")  # also puts the reference data in the cache for the subprocesses
    run = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    rng = random.Random(20240601)
    kills, seen_prefs, seen_traj = 0, [], []
    t_start = time.time()
    while True:
        if (run / "run.sqlite").exists():
            args = ["--resume", str(run)]
        else:
            args = ["--run", str(run), "--config", str(tmp_path / "cheap.json"), "--task", "chase", "--model",
                    "tree", "--episodes", "8", "--prefs", "20", "--seed", "11"]
        proc = subprocess.Popen([sys.executable, "-m", "jetx.cli", "train", *args, "--quiet"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        if kills >= 4:
            out, err = proc.communicate(timeout=120)
            assert proc.returncode == 0, err.decode()
            break
        if kills == 0:
            time.sleep(rng.uniform(0.3, 3.0))  # anywhere in start-up: imports, store creation, set-up
        else:
            base = _committed(run)
            deadline = time.time() + 90
            while proc.poll() is None and _committed(run) <= base and time.time() < deadline:
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 0.8))  # then somewhere inside the next episode
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.communicate()
        if (run / "run.sqlite").exists() and _committed(run):
            n = check_invariants(run, cfg)
            with RunStore.open(run) as store:
                prefs = store.preferences()
                now = list(zip(prefs.a.tolist(), prefs.b.tolist(), prefs.p.tolist()))
                trajs = [store.trajectory(i).states.tobytes() for i in range(n)]
            assert now[:len(seen_prefs)] == seen_prefs  # every committed preference survived, unchanged
            assert trajs[:len(seen_traj)] == seen_traj
            seen_prefs, seen_traj = now, trajs
        if proc.returncode == 0:
            break  # it finished before the kill landed
    assert check_invariants(run, cfg) == 8
    with RunStore.open(run) as store:
        assert store.status == "finished"
    assert content_digest(run) == content_digest(tmp_path / "whole")
    assert time.time() - t_start < 240


# -- eval and runs ----------------------------------------------------------------------------------------


def test_eval_json_reuses_reference_rollouts_and_matches_a_fresh_flight(finished_run, run_cli):
    out = json.loads(run_cli.ok(["eval", str(finished_run), "--rollouts", "2", "--json"]).out.strip().splitlines()[-1])
    for key in ("orr", "median_return_model", "median_return_oracle", "median_return_random", "rollouts"):
        assert key in out
    assert out["rollouts"] == 2
    mo, mm, mr = out["median_return_oracle"], out["median_return_model"], out["median_return_random"]
    assert out["orr"] == pytest.approx((mo - mm) / (mo - mr))
    assert out["oracle_random_source"] == {"oracle": "reference data", "random": "reference data"}
    fresh = json.loads(run_cli.ok(["eval", str(finished_run), "--rollouts", "2", "--json", "--fresh"]).out
                       .strip().splitlines()[-1])
    assert fresh["oracle_random_source"] == {"oracle": "flown", "random": "flown"}
    assert fresh["median_return_oracle"] == mo and fresh["median_return_random"] == mr  # deterministic
    assert fresh["median_return_model"] == mm


def test_runs_lists_states(finished_run, tmp_path, run_cli):
    root = tmp_path / "runs"
    root.mkdir()
    os.symlink(finished_run, root / "done")
    (root / "broken").mkdir()
    (root / "broken" / "run.sqlite").write_bytes(b"not a database at all")
    with RunStore.create(root / "killed", {"train": cheap().to_dict()}) as store:
        store.set_status("running")  # as a SIGKILLed process leaves it
    rows = {Path(r.path).name: r for r in list_runs(root)}
    assert rows["done"].status == "finished" and rows["done"].episodes_done == 5 and rows["done"].prefs_done == 8
    assert rows["killed"].status == "interrupted"
    assert rows["broken"].status == "error"
    text = run_cli.ok(["runs", str(root)]).out
    assert "finished" in text and "interrupted" in text and "error:" in text


# -- bad input: one line, exit 2 -----------------------------------------------------------------------------


def test_cli_errors_are_one_line_with_exit_2(tmp_path, run_cli):
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "run.sqlite").write_bytes(os.urandom(4096))
    assert "not a jetx run store" in run_cli.error(["train", "--resume", str(corrupt)])

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    con = sqlite3.connect(foreign / "run.sqlite")
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
    con.execute("INSERT INTO meta VALUES ('schema', 'someone.else')")
    con.commit()
    con.close()
    assert "something else" in run_cli.error(["train", "--resume", str(foreign)])
    assert "something else" in run_cli.error(["eval", str(foreign)])

    newer = tmp_path / "newer"
    RunStore.create(newer, {"train": cheap().to_dict()}).close()
    con = sqlite3.connect(newer / "run.sqlite")
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    assert "newer" in run_cli.error(["train", "--resume", str(newer)])

    ok = tmp_path / "ok"
    RunStore.create(ok, {"train": cheap().to_dict()}).close()
    changed = tmp_path / "changed"
    with RunStore.create(changed, {"train": cheap().to_dict()}) as store:
        store.set_meta("dynamics_sha256", "0" * 64)  # as if the weights file was replaced since
    assert "dynamics weights changed" in run_cli.error(["train", "--resume", str(changed)])
    assert "contradicts" in run_cli.error(["train", "--resume", str(ok), "--seed", "4"])
    assert "contradicts" in run_cli.error(["train", "--resume", str(ok), "--model", "nn"])
    assert "already exists" in run_cli.error(["train", "--run", str(ok), "--seed", "3"])
    assert "no reward model yet" in run_cli.error(["eval", str(ok)])
    assert "no such run" in run_cli.error(["train", "--resume", str(tmp_path / "nothing")])

    assert "unknown task" in run_cli.error(["train", "--task", "mars", "--run", str(tmp_path / "x")])
    assert "distinct pairs" in run_cli.error(["train", "--episodes", "3", "--prefs", "9"])
    assert "--episodes" in run_cli.error(["train", "--episodes", "0"])
    bad = tmp_path / "bad.json"
    bad.write_text('{"planner_iterations": 2, "warp_drive": true}')
    assert "unknown settings" in run_cli.error(["train", "--config", str(bad)])
    bad.write_text("{not json")
    assert "not JSON" in run_cli.error(["train", "--config", str(bad)])
    assert "no such folder" in run_cli.error(["runs", str(tmp_path / "nowhere")])
    assert not (tmp_path / "x").exists()  # a refused run leaves nothing behind


def test_resuming_a_finished_run_changes_nothing(finished_run, run_cli):
    before = content_digest(finished_run)
    result = run_cli.ok(["train", "--resume", str(finished_run), "--quiet"])
    assert content_digest(finished_run) == before
    assert result.out == ""  # --quiet
