"""`jetx sweep` and `jetx sweep-report`: spec checks, calibration, aggregation by hand, and a real tiny
sweep that is killed, resumed, and compared with an uninterrupted one (on Ray when Ray is installed).

The real sweep uses tiny untrained dynamics ensembles written here (so it needs no shipped weights) and
the cheapest planner and reference settings the loop accepts: its numbers are meaningless, but they
are exact, which is what resuming and backend equivalence are judged by.
"""

from __future__ import annotations

import dataclasses

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jetx.commands.sweeps import SweepView, format_summary
from jetx.sweep import aggregate as agg
from jetx.sweep.folder import MANIFEST, MANIFEST_FORMAT, MANIFEST_VERSION, run_state
from jetx.sweep.jobs import JobResult, RunJob
from jetx.sweep.report import curves_figure, sweep_report
from jetx.sweep.results import RunRecord, read_results, read_run, write_result
from jetx.sweep.runner import RunsPlanned, run_sweep
from jetx.sweep.spec import load_spec, parse_spec
from jetx.sweep.worker import calibrate_error_rate, eval_returns
from jetx.trainer.loop.config import TrainConfig
from jetx.trainer.flight.oracles import discounted_return, expected_error_rate
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory

TINY_SPEC = """
[sweep]
name = "tiny"
tasks = ["chase", "follow"]
models = ["tree", "nn"]
seeds = 2
eval_rollouts = 1

[base]
episodes = 3
prefs = 3
planner_horizon = 2
planner_iterations = 1
planner_candidates = 4
planner_elites = 2
reference_rollouts = 1
eval_trajectories = 3
dynamics = "{dyn}/dynamics_{{task}}.pt"
"""


# -- specs -------------------------------------------------------------------------------------------


def test_one_at_a_time_expansion_shares_the_base_point(tmp_path):
    spec = parse_spec({
        "sweep": {"name": "s", "tasks": ["chase"], "models": ["nn", "tree"], "seeds": [3, 7]},
        "base": {"episodes": 50, "prefs": 100},
        "vary": {"prefs": [50, 100, 200], "error_rate": [0.2], "gamma": [0.9]},
    })
    plans = spec.plans()
    # points: base, prefs 50, prefs 200 (100 is the base), error 0.2, gamma 0.9 -> 5 x 2 models x 2 seeds
    assert len(plans) == 20 and len({p.name for p in plans}) == 20
    names = [p.name for p in plans if p.model == "nn" and p.seed == 3]
    assert names == ["chase-nn-s3", "chase-nn-s3-prefs50", "chase-nn-s3-prefs200", "chase-nn-s3-error_rate0.2",
                     "chase-nn-s3-gamma0.9"]
    by = {p.name: p for p in plans}
    base = by["chase-nn-s3"]
    assert base.error_rate == 0.0 and base.config().beta == 0.0 and base.config().prefs == 100
    noisy = by["chase-nn-s3-error_rate0.2"]
    assert noisy.needs_calibration and noisy.config(beta=2.5).beta == 2.5 and noisy.config(beta=2.5).prefs == 100
    assert by["chase-nn-s3-gamma0.9"].config().gamma == 0.9
    assert all(p.config().torch_threads == 1 for p in plans)


@pytest.mark.parametrize("name, runs", [("table1", 90), ("table1-jetx", 30), ("sensitivity", 480), ("tiny", 8), ("land-mini", 18),
                                       ("query", 60), ("query-mini", 12), ("query-mixed", 20),
                                       ("query-jetx", 30)])
def test_shipped_specs_expand_to_the_papers_studies(name, runs, run_cli):
    path = Path(__file__).resolve().parents[2] / "sweeps" / f"{name}.toml"
    spec = load_spec(path)
    plans = spec.plans()
    assert len(plans) == runs and len({p.name for p in plans}) == runs
    if name == "sensitivity":
        assert spec.seeds == (0, 1, 2, 3, 4) and set(spec.models) == {"nn", "tree"}
        noisy = [p for p in plans if p.needs_calibration]
        assert sorted({p.error_rate for p in noisy}) == [0.1, 0.2, 0.3, 0.4, 0.45] and len(noisy) == 5 * 30
        assert sorted({p.config().gamma for p in plans}) == [0.8, 0.9, 0.95, 0.98, 1.0]
    if name.startswith("table1"):  # the paper's 90 runs and jetx's column: the same settings
        assert all(p.config().beta == 0 and (p.config().episodes, p.config().prefs) == (200, 1000) for p in plans)
        assert spec.seeds == tuple(range(10)) and spec.eval_rollouts == 100
    code, out, _ = run_cli(["sweep", str(path), "--dry-run"])
    assert code == 0 and out.splitlines()[-1].startswith(f"{runs} runs")


def test_grid_mode_is_the_cartesian_product():
    spec = parse_spec({"sweep": {"name": "g", "tasks": ["land"], "models": ["tree"], "seeds": 1, "mode": "grid"},
                       "base": {"episodes": 30}, "vary": {"prefs": [10, 20], "alpha": [0.001, 0.01]}})
    assert sorted(p.name for p in spec.plans()) == sorted(
        f"land-tree-s0-prefs{k}-alpha{a}" for k in (10, 20) for a in ("0.001", "0.01"))


@pytest.mark.parametrize("text, needle", [
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\nworkers=3\n', "unknown key 'workers' in [sweep]"),
    ('[sweep]\nname="x"\ntasks=["fly"]\nmodels=["nn"]\nseeds=1\n', "unknown task 'fly'"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["cnn"]\nseeds=1\n', "unknown model 'cnn'"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[base]\nbudget=3\n', "unknown key 'budget' in [base]"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[runs]\n', "unknown table [runs]"),
    ('[sweep]\nname="x"\ntasks=[]\nmodels=["nn"]\nseeds=1\n', "the grid is empty: [sweep] tasks"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=0\n', "the grid is empty: [sweep] seeds"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[vary]\ngamma=[]\n', "the grid is empty: [vary] gamma"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[base]\nbeta=1.0\n[vary]\nerror_rate=[0.1]\n',
     "beta or as error_rate, not both"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[vary]\nerror_rate=[0.6]\n', "error_rate must be 0"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[base]\nepisodes=3\nprefs=10\n',
     "run chase-nn-s0: --prefs 10 is more than"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[base]\nepisodes="many"\n', "episodes must be of type int"),
    ('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n[base]\ntorch_threads=4\n', "torch_threads is fixed"),
    ('[sweep]\nname="x"\ntasks=["chase"\n', "not valid TOML"),
])
def test_bad_specs_exit_2_with_one_line(tmp_path, run_cli, text, needle):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    code, _, err = run_cli(["sweep", str(spec), "--out", str(tmp_path / "out")])
    assert code == 2
    assert err.startswith(f"error: {spec}") and needle in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_missing_spec_and_bad_workers(tmp_path, run_cli):
    code, _, err = run_cli(["sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")])
    assert code == 2 and "no such sweep spec file" in err
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname="x"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n')
    code, _, err = run_cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"])
    assert code == 2 and "'--workers'" in err and "valid: 1..1024" in err


def test_output_folder_of_another_sweep_or_foreign_files(tmp_path, run_cli):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname="mine"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n')
    other = tmp_path / "other"
    other.mkdir()
    (other / MANIFEST).write_text(json.dumps({"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION,
                                              "name": "table1", "spec_file": "sweeps/table1.toml"}))
    code, _, err = run_cli(["sweep", str(spec), "--out", str(other)])
    assert code == 2 and "holds another sweep ('table1'" in err and err.count("\n") == 1
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    code, _, err = run_cli(["sweep", str(spec), "--out", str(foreign)])
    assert code == 2 and "is not empty and holds no jetx sweep" in err


def test_unreachable_ray_address_is_one_line(tmp_path, run_cli):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname="mine"\ntasks=["chase"]\nmodels=["nn"]\nseeds=1\n')
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = run_cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--ray", f"127.0.0.1:{port}"])
    assert code == 2 and err.count("\n") == 1
    try:
        import ray  # noqa: F401
    except ImportError:
        assert "Ray, which is not installed" in err
    else:
        assert f"cannot reach a Ray cluster at 127.0.0.1:{port}" in err
    assert not (tmp_path / "o").exists()  # nothing written before the cluster answered
    code, _, err = run_cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--ray", "http://h:1"])
    assert code == 2


# -- calibration -----------------------------------------------------------------------------------


class _Ref:
    """The two fields of ReferenceData that calibration reads."""

    def __init__(self, rewards: list[np.ndarray]) -> None:
        self.eval_oracle_rewards = np.concatenate(rewards)
        self.eval_traj = np.concatenate([np.full(len(r), i) for i, r in enumerate(rewards)])


def test_calibrated_beta_hits_the_target_error_rate_on_all_evaluation_pairs():
    rng = np.random.default_rng(4)
    rewards = [rng.normal(-3.0, 1.0, size=int(rng.integers(5, 12))) for _ in range(25)]
    ref = _Ref(rewards)
    for gamma in (1.0, 0.9):
        rets = np.array([discounted_return(r, gamma) for r in rewards])
        np.testing.assert_allclose(eval_returns(ref, gamma), rets)
        i, j = np.triu_indices(25, 1)
        for target in (0.1, 0.3, 0.45):
            beta = calibrate_error_rate(ref, target, gamma)
            assert beta > 0
            assert expected_error_rate(rets[i], rets[j], beta) == pytest.approx(target, abs=1e-6)
    # noisier targets need hotter oracles
    assert calibrate_error_rate(ref, 0.1) < calibrate_error_rate(ref, 0.2) < calibrate_error_rate(ref, 0.4)


# -- aggregation on hand-built stores --------------------------------------------------------------------


def _traj(task: str, T: int = 2) -> Trajectory:
    z = np.zeros
    return Trajectory(task, z((T + 1, 37)), z((T, 4)), z((T, 30)), z(T), seed=0, end_reason="time_limit",
                      info={"policy": "hand"})


def _hand_run(folder: Path, task: str, model: str, seed: int, orr: float | None, tau: float,
              finished: bool = True, sweep: dict | None = None, **settings: object) -> None:
    cfg = TrainConfig(task=task, model=model, seed=seed, **{"episodes": 20, "prefs": 100, **settings})
    name = f"{task}-{model}-s{seed}" + "".join(f"-{k}{v}" for k, v in settings.items() if k != "episodes")
    store = RunStore.create(folder / "runs" / name, {"train": cfg.to_dict(), "task": task, "model": model,
                                                      "seed": seed})
    n = cfg.episodes if finished else 3
    with store.transaction():
        for e in range(1, n + 1):
            store.add_trajectory(_traj(task), episode=e, traj_id=e - 1)
            store.put_metrics(e, {"orr": 0.5, "eval_kendall": tau if e == n else -1.0, "n_leaves": 4})
    store.set_status("finished" if finished else "running")
    if sweep is not None:
        store.set_meta("sweep", sweep)
    if orr is not None:
        store.put_artifact("eval/5", json.dumps({"orr": orr, "rollouts": 5}).encode())
    store.close()


def test_table1_medians_and_minima_by_hand(tmp_path):
    for seed, orr in enumerate([0.3, -0.1, 0.2]):
        _hand_run(tmp_path, "follow", "nn", seed, orr, tau=0.8)
    for seed, orr in enumerate([0.5, 0.1, 0.4, 0.2]):
        _hand_run(tmp_path, "follow", "tree", seed, orr, tau=0.5 + 0.1 * seed)
    _hand_run(tmp_path, "chase", "tree", 0, 0.05, tau=0.7)
    _hand_run(tmp_path, "chase", "tree", 1, None, tau=0.7)  # finished but never evaluated: left out
    _hand_run(tmp_path, "chase", "tree", 2, None, tau=0.7, finished=False)  # killed: left out
    data = agg.load_sweep(tmp_path)
    assert data.varied == [] and data.manifest is None
    rows = {(r.task, r.model): r for r in agg.table1(data)}
    assert list(rows) == [("follow", "nn"), ("follow", "tree"), ("chase", "tree")]  # the paper's order
    nn, tree, chase = rows[("follow", "nn")], rows[("follow", "tree")], rows[("chase", "tree")]
    assert (nn.orr.n, nn.orr.median, nn.orr.minimum) == (3, pytest.approx(0.2), pytest.approx(-0.1))
    assert (tree.orr.n, tree.orr.median, tree.orr.minimum) == (4, pytest.approx(0.3), pytest.approx(0.1))
    assert tree.orr.q1 == pytest.approx(0.175) and tree.orr.q3 == pytest.approx(0.425)  # numpy's linear rule
    assert tree.rank_corr.median == pytest.approx(0.65)  # taus 0.5, 0.6, 0.7, 0.8 of the last episode
    assert (chase.orr.n, chase.runs, chase.orr.median) == (1, 3, pytest.approx(0.05))
    assert (nn.paper_median, nn.paper_min, tree.paper_median, chase.paper_min) == (0.0, -0.01, 0.12, -0.011)
    md = agg.table1_markdown(list(rows.values()))
    assert "| median ORR, jetx | .200 | .300 | .050 |" in md
    assert "| min ORR, jetx | -.100 | .100 | .050 |" in md
    assert "| median ORR, paper | .000 | .120 | .040 |" in md
    assert "| repeats, jetx (paper 10) | 3 | 4 | 1 of 3 |" in md
    csv = agg.table1_csv(list(rows.values())).splitlines()
    assert csv[1].startswith("follow,nn,3,3,0.2") and ",0.0,-0.01," in csv[1]
    counts = agg.status_counts(data)
    assert counts == {"complete": 8, "not_evaluated": 1, "unfinished": 1, "failed": 0}


def test_evaluation_noise_is_the_bootstrap_se_of_one_runs_orr():
    def run(returns: list[float] | None, oracle: float = -10.0, random: float = -110.0) -> RunRecord:
        ev = None if returns is None else {"returns_model": returns, "median_return_oracle": oracle,
                                           "median_return_random": random}
        return RunRecord("r", "r", "land", "tree", 0, {}, "finished", 1, 1, orr=0.1, evaluation=ev)

    rng = np.random.default_rng(5)
    returns = (-20.0 + 8.0 * rng.standard_normal(100)).tolist()
    se = agg.eval_noise(run(returns))
    assert se == agg.eval_noise(run(returns)) and 0.0 < se < 0.1  # reproducible; ~8 / 100 * 1.25 / sqrt(100)
    # returns twice as far from the oracle median: every resampled ORR doubles, so does the SE
    assert agg.eval_noise(run([-10.0 + 2.0 * (x + 10.0) for x in returns])) == pytest.approx(2.0 * se)
    assert agg.eval_noise(run([-30.0] * 100)) == pytest.approx(0.0, abs=1e-12)
    assert agg.eval_noise(run(None)) is None and agg.eval_noise(run(returns, oracle=-5.0, random=-5.0)) is None
    row = agg.TableRow("land", "tree", agg.Stats.of([0.1]), agg.Stats.of([0.5]), 1, None, None, [(0, 0.1)], se)
    assert f"| evaluation noise of one run's ORR (bootstrap SE, median) | {agg.paper_number(se)} |" \
        in agg.table1_markdown([row])


def _manifest(folder: Path, base: dict, vary: dict) -> None:
    (folder / MANIFEST).write_text(json.dumps({
        "format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "name": "sens", "spec_file": "s.toml",
        "spec": {"name": "sens", "base": base, "vary": vary, "eval_rollouts": 5}, "runs": []}))


def test_sensitivity_medians_and_nn_minus_tree_gap_by_hand(tmp_path):
    _manifest(tmp_path, {"episodes": 20, "prefs": 100}, {"prefs": [50]})
    # ORR per (task, model, prefs) over 2 seeds; medians are the means of the two
    table = {("chase", "nn", 100): (0.1, 0.3), ("chase", "tree", 100): (0.4, 0.6),
             ("chase", "nn", 50): (0.2, 0.2), ("chase", "tree", 50): (0.5, 0.9),
             ("land", "nn", 100): (0.0, 0.0), ("land", "tree", 100): (0.2, 0.2),
             ("land", "nn", 50): (0.1, 0.3), ("land", "tree", 50): (0.1, 0.1)}
    for (task, model, prefs), orrs in table.items():
        for seed, orr in enumerate(orrs):
            extra = {} if prefs == 100 else {"prefs": prefs}
            _hand_run(tmp_path, task, model, seed, orr, tau=0.9 if model == "nn" else 0.6, **extra)
    data = agg.load_sweep(tmp_path)
    assert data.varied == ["prefs"] and data.base["prefs"] == 100
    # Table 1 uses the base point only
    rows = {(r.task, r.model): r.orr.median for r in agg.table1(data)}
    assert rows == {("chase", "nn"): pytest.approx(0.2), ("chase", "tree"): pytest.approx(0.5),
                    ("land", "nn"): pytest.approx(0.0), ("land", "tree"): pytest.approx(0.2)}
    points, gaps = agg.sensitivity(data)
    med = {(p.task, p.model, p.value): p.orr.median for p in points}
    assert med[("chase", "tree", 50)] == pytest.approx(0.7) and med[("land", "nn", 50)] == pytest.approx(0.2)
    gap = {g.value: g for g in gaps}
    # prefs 50: chase 0.2 - 0.7 = -0.5, land 0.2 - 0.1 = 0.1 -> mean -0.2; prefs 100: (-0.3 + -0.2) / 2
    assert gap[50].orr_gap == pytest.approx(-0.2) and gap[100].orr_gap == pytest.approx(-0.25)
    assert gap[50].rank_corr_gap == pytest.approx(0.3) and gap[100].is_base and not gap[50].is_base
    assert gap[50].tasks == ["chase", "land"]
    text = agg.sensitivity_csv(points, gaps)
    import csv

    rows_csv = {(r["factor"], r["value"], r["task"], r["model"]): r for r in csv.DictReader(text.splitlines())}
    r = rows_csv[("prefs", "50", "chase", "tree")]
    assert (r["is_base"], r["repeats"], float(r["orr_median"])) == ("0", "2", pytest.approx(0.7))
    assert float(rows_csv[("prefs", "50", "mean:chase+land", "nn-tree")]["orr_median"]) == pytest.approx(-0.2)
    result = sweep_report(tmp_path)
    html = Path(result.paths["html"]).read_text()
    assert "Sensitivity to preferences K_max" in html
    assert '"ticktext":["50","\\u003cb\\u003e100\\u003c\\u002fb\\u003e"]' in html  # the base value in bold
    assert Path(result.paths["sensitivity_md"]).read_text().count("(base)") == 2


def test_grid_cells_of_two_varied_settings_by_hand(tmp_path):
    _manifest(tmp_path, {"episodes": 20, "prefs": 100}, {"query": ["random", "structure"], "prefs": [50, 100]})
    table = {("random", 100): (0.1, 0.3), ("random", 50): (0.5, 0.7), ("structure", 50): (0.2, 0.4, 0.0),
             ("structure", 100): (None,)}  # never evaluated: no cell
    for (query, prefs), orrs in table.items():
        for seed, orr in enumerate(orrs):
            _hand_run(tmp_path, "chase", "tree", seed, orr, tau=0.5, **{"query": query, "prefs": prefs})
    data = agg.load_sweep(tmp_path)
    cells = agg.grid_cells(data)
    got = [(c.point["query"], c.point["prefs"], c.orr.n, c.orr.median, c.orr.minimum) for c in cells]
    assert data.varied == ["prefs", "query"]  # the reports' setting order: the paper's studies first
    assert got == [("random", 50, 2, pytest.approx(0.6), 0.5), ("structure", 50, 3, pytest.approx(0.2), 0.0),
                   ("random", 100, 2, pytest.approx(0.2), 0.1)]
    md = agg.grid_markdown(cells, data)
    assert "| chase | Tree (0-1) | 50 | structure | 3 | .200 [.100, .300] | .000 | .500 |" in md
    paths = agg.write_tables(data, tmp_path)
    assert paths["grid_md"].read_text().endswith(md) and "50,structure,3,0.2" in paths["grid_csv"].read_text()


def test_grid_learning_curves_pool_the_repeats_of_each_cell(tmp_path):
    _manifest(tmp_path, {"episodes": 20, "prefs": 100}, {"query": ["random", "structure"], "prefs": [50, 100]})
    for (query, prefs), seeds in {("random", 100): 2, ("structure", 50): 3, ("random", 50): 1}.items():
        for seed in range(seeds):
            _hand_run(tmp_path, "chase", "tree", seed, 0.1, tau=0.5, **{"query": query, "prefs": prefs})
    data = agg.load_sweep(tmp_path)
    fig = curves_figure(data, "chase", window=2)
    legend = [t.name for t in fig.data if t.showlegend]
    # one entry per cell, in the grid's order (budget, then strategy), each naming its repeats
    assert legend == ["Tree (0-1), prefs 50, query random", "Tree (0-1), prefs 50, query structure (3 runs)",
                      "Tree (0-1), prefs 100, query random (2 runs)"]
    assert "6 runs; per grid cell" in fig.layout.title.text


def test_one_factor_study_draws_learning_curves_per_value(tmp_path):
    _manifest(tmp_path, {"episodes": 20, "prefs": 100}, {"query": ["random", "structure"]})
    for query, seeds in {"random": 2, "structure": 1}.items():
        for seed in range(seeds):
            _hand_run(tmp_path, "chase", "tree", seed, 0.1, tau=0.5, **{"query": query})
    data = agg.load_sweep(tmp_path)
    assert data.varied == ["query"] and not data.is_grid
    fig = curves_figure(data, "chase", window=2)
    assert [t.name for t in fig.data if t.showlegend] == ["Tree (0-1), query random (2 runs)",
                                                          "Tree (0-1), query structure"]
    assert "3 runs; per value of query" in fig.layout.title.text


def test_sensitivity_leaves_out_runs_still_in_flight(tmp_path):
    """A noisy run in flight has no recorded target error rate yet: it must not become a row of its own."""
    _manifest(tmp_path, {"episodes": 20, "prefs": 100, "error_rate": 0.0}, {"error_rate": [0.3]})
    _hand_run(tmp_path, "chase", "tree", 0, 0.1, tau=0.8)
    _hand_run(tmp_path, "chase", "tree", 0, 0.2, tau=0.7, sweep={"error_rate": 0.3}, beta=30.0)
    _hand_run(tmp_path, "chase", "tree", 1, None, tau=0.5, finished=False, sweep={}, beta=30.0)  # in flight
    data = agg.load_sweep(tmp_path)
    points, gaps = agg.sensitivity(data)
    assert sorted(p.value for p in points if p.factor == "error_rate") == [0.0, 0.3]
    assert [g.value for g in gaps if g.factor == "error_rate"] == [0.0, 0.3]
    assert "None" not in agg.sensitivity_markdown(points, gaps, data)


def test_results_files_round_trip_and_give_the_report_of_the_run_folders(tmp_path):
    """Each run folder's compact result written as a file and read back is the same record, and the
    report built from the results folder alone equals the one built from the run folders."""
    runs = tmp_path / "study"
    for seed, orr in enumerate([0.3, -0.1, 0.2]):
        _hand_run(runs, "follow", "nn", seed, orr, tau=0.8)
    for seed, orr in enumerate([0.5, 0.1]):
        _hand_run(runs, "land", "tree", seed, orr, tau=0.5 + 0.1 * seed)
    results = tmp_path / "files" / "study"  # no manifest: the study is named after its folder
    for run_dir in sorted((runs / "runs").iterdir()):
        record = read_run(run_dir)
        path = write_result(results, record)
        back = RunRecord.from_dict(json.loads(path.read_text()), str(path))
        assert {**back.__dict__, "path": None} == {**record.__dict__, "path": None}
        assert back.metric_series("rank_corr")[1][-1] == record.rank_corr and record.metrics["episode"][0] == 1
    old = json.loads(path.read_text())
    del old["final_model"]  # a file written before the final model was recorded
    assert RunRecord.from_dict(old, str(path)).final_model is None
    from_runs = agg.load_sweep(runs)
    from_files = agg.load_sweep(results)
    assert from_files.skipped_dirs == [] and from_files.commit == from_runs.commit != "unknown"
    for fn in (agg.table1_markdown, agg.table1_csv):
        assert fn(agg.table1(from_files)) == fn(agg.table1(from_runs))
    md = agg.table1_markdown(agg.table1(from_files))
    assert "| IQR of ORR, jetx | .050 to .250 |" in md and "| Follow NN | 1: -.100, 2: .200, 0: .300 |" in md
    a = sweep_report(runs, out=tmp_path / "a.html")
    b = sweep_report(results, out=tmp_path / "b.html")
    assert a.table1 == b.table1 and a.counts == b.counts
    assert Path(a.paths["table1_md"]).read_text() == Path(b.paths["table1_md"]).read_text()


@pytest.mark.parametrize("study", sorted(p.name for p in (Path(__file__).resolve().parents[2] / "docs" / "results").iterdir()
                                         if p.is_dir()))
def test_committed_results_files_still_load(study):
    """The studies' committed results files predate the final model: they load whole, with it None."""
    folder = Path(__file__).resolve().parents[2] / "docs" / "results" / study
    records, skipped, commit = read_results(folder)
    assert records and all(r.final_model is None and r.commit == commit for r in records)
    assert all("made by commit" in line for line in skipped), skipped


def test_truncated_and_foreign_commit_results_are_named_and_left_out(tmp_path, run_cli):
    runs = tmp_path / "study"
    for seed, orr in enumerate([0.3, -0.1, 0.2, 0.4]):
        _hand_run(runs, "chase", "nn", seed, orr, tau=0.8)
    results = tmp_path / "results"
    for run_dir in sorted((runs / "runs").iterdir()):
        write_result(results, read_run(run_dir))
    cut = results / "chase-nn-s1.json"
    cut.write_text(cut.read_text()[:200])  # an interrupted copy
    other = results / "chase-nn-s2.json"
    d = json.loads(other.read_text())
    d["commit"] = "0123456789abcdef"
    other.write_text(json.dumps(d))
    gone = results / "chase-nn-s3.json"
    d = json.loads(gone.read_text())
    del d["orr"]
    gone.write_text(json.dumps(d))
    (results / "notes.json").write_text('{"about": "not a result"}')
    records, skipped, commit = read_results(results)
    assert [r.name for r in records] == ["chase-nn-s0"] and commit == records[0].commit
    assert [s.split(":")[0] for s in skipped] == ["chase-nn-s1.json", "chase-nn-s3.json", "chase-nn-s2.json"]
    assert "truncated" in skipped[0] and "missing orr" in skipped[1] and "0123456789abcdef" in skipped[2]
    code, out, err = run_cli(["sweep-report", str(results), "--out", str(tmp_path / "r.html")])
    assert code == 0 and "| repeats, jetx (paper 10) | 1 |" in out
    assert err.count("left out: chase-nn-s") == 3
    only = read_results(results, commit="0123456789abcdef")[0]
    assert [r.name for r in only] == ["chase-nn-s2"]


def test_sweep_report_errors(tmp_path, run_cli):
    code, _, err = run_cli(["sweep-report", str(tmp_path / "none")])
    assert code == 2 and "no such folder" in err
    code, _, err = run_cli(["sweep-report", str(tmp_path)])
    assert code == 2 and "no training runs found" in err


def test_eta_follows_the_episode_rate():
    view = SweepView(show=False)
    view.runs_planned(RunsPlanned("s", total=4, skipped=1, from_results=0, to_run=3, units_total=400,
                                  units_done=100, backend="local", slots=2, commit="0" * 40))
    assert view.eta_s() is None
    view.t0 -= 10.0  # 10 s in, 2 runs of 100 episodes finish
    for name in ("a", "b"):
        job = RunJob(name, "/nonexistent/r.json", "/nonexistent/r.log", {}, f"/nonexistent/{name}", {}, 0, {},
                     episodes=100, done_before=0, seed_rank=0)
        view.run_started(job)
        view.run_ended(job, JobResult("run", name, "finished"))
    assert view.units_done() == 300 and view.done == 2
    assert view.eta_s() == pytest.approx(5.0, rel=0.05)  # 100 left at 20 per second
    view.run_ended(dataclasses.replace(job, name="c"), JobResult("run", "c", "failed", "boom"))
    assert view.failed == 1 and view.units_done() == 300


def test_job_results_round_trip_through_their_json_form():
    from jetx.errors import JetxError
    from jetx.sweep.jobs import CalibratedBeta, PrepareOutcome, RunOutcome

    prep = JobResult("prepare", "chase-k", "finished", None,
                     PrepareOutcome("chase-k", "chase", "cache", 1.5, -10.0, -100.0, 30,
                                    (CalibratedBeta(0.3, 1.0, 0.0, 2.5),)), pid=7, host="h", started=1.0,
                     wall_s=2.0, cpu_s=1.9, max_rss_mb=300.0, pss_mb=None)
    d = json.loads(json.dumps(prep.to_dict()))
    assert d["betas"] == [{"error_rate": 0.3, "gamma": 1.0, "epsilon": 0.0, "beta": 2.5}] and d["origin"] == "cache"
    assert JobResult.from_dict(d, "p.json") == prep and prep.outcome.covers(((0.3, 1.0, 0.0),))
    assert not prep.outcome.covers(((0.2, 1.0, 0.0),))
    run = JobResult("run", "r", "finished", None, RunOutcome(0.1, 3, 0, 1.0, 0.5, {"fly_s": 0.2}, 0.5, None, 4))
    assert JobResult.from_dict(run.to_dict(), "r.json") == run and run.to_dict()["n_leaves"] == 4
    failed = JobResult("run", "r", "failed", "boom")
    assert JobResult.from_dict(failed.to_dict(), "r.json") == failed
    with pytest.raises(JetxError, match="not a jetx sweep job result"):
        JobResult.from_dict({"kind": "run"}, "x.json")
    with pytest.raises(JetxError, match="incomplete sweep job result"):
        JobResult.from_dict({k: v for k, v in run.to_dict().items() if k != "orr"}, "x.json")


# -- a real tiny sweep ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A spec of 2 tasks x 2 models x 2 seeds over tiny dynamics, and a private reference cache."""
    from jetx.trainer.pets.dynamics import DynamicsConfig, DynamicsEnsemble, save_dynamics

    root = tmp_path_factory.mktemp("sweep")
    for task in ("chase", "follow"):
        save_dynamics(DynamicsEnsemble(DynamicsConfig(n_members=2, hidden=8, n_hidden_layers=1), seed=0),
                      root / f"dynamics_{task}.pt", task)
    spec = root / "tiny.toml"
    spec.write_text(TINY_SPEC.format(dyn=root))
    old = os.environ.get("JETX_CACHE_DIR")
    os.environ["JETX_CACHE_DIR"] = str(root / "cache")
    yield root, spec
    if old is None:
        os.environ.pop("JETX_CACHE_DIR", None)
    else:
        os.environ["JETX_CACHE_DIR"] = old


def _fingerprint(run_dir: Path) -> dict:
    """Everything a run produced that must not depend on how it was scheduled (no timings)."""
    from jetx.trainer.loop.evaluate import stored_evaluation
    from jetx.trainer.loop.runs import content_digest

    with RunStore.open(run_dir) as store:
        ev = stored_evaluation(store)
        config = store.config["train"]
    return {**content_digest(run_dir), "eval": (ev["orr"], ev["returns_model"]), "config": config}


def _check_final_models(out: Path) -> None:
    """Each results file's final model is its run's last update: the tree itself, the NN's size and digest."""
    import hashlib

    from jetx.trainer.reward.nn import NNRewardModel
    from jetx.trainer.reward.tree import RewardTree

    records, skipped, _ = read_results(out / "results")
    assert skipped == [] and len(records) == 8
    for rec in records:
        model = rec.final_model
        assert model is not None and model.update == rec.episodes
        with RunStore.open(out / "runs" / rec.name) as store:
            up = store.update()
        if rec.model == "nn":
            assert model.kind == "nn" and model.tree is None
            assert model.sha256 == hashlib.sha256(up.model_blob).hexdigest()
            net = NNRewardModel.from_bytes(up.model_blob).net
            assert model.parameters == sum(p.numel() for p in net.parameters()) > 0
            sizes = model.layer_sizes
            assert sizes[0] == len(NNRewardModel.from_bytes(up.model_blob).feature_names) and sizes[-1] == 1
            assert model.parameters == sum((a + 1) * b for a, b in zip(sizes, sizes[1:]))  # weights + biases
        else:
            assert model.kind == "tree" and model.sha256 is None and model.parameters is None
            assert model.tree == json.loads(up.model_json)  # the stored tree JSON, whole
            assert RewardTree.from_dict(model.tree).n_leaves == rec.n_leaves


def test_tiny_sweep_killed_resumed_and_identical_on_another_backend(tiny, monkeypatch):
    root, spec = tiny
    names = [p.name for p in load_spec(spec).plans()]
    assert len(names) == 8
    out = root / "killed"
    # 1. a `jetx sweep` process, SIGKILLed once two runs have finished
    proc = subprocess.Popen([sys.executable, "-m", "jetx.cli", "sweep", str(spec), "--out", str(out),
                             "--workers", "2", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if sum(run_state(out / "runs" / n, 1)[0] == "finished" for n in names) >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    time.sleep(1.0)
    states = {n: run_state(out / "runs" / n, 1)[0] for n in names}
    finished_before = sorted(n for n, s in states.items() if s == "finished")
    assert 2 <= len(finished_before) < len(names)
    from jetx.trainer.loop.lock import run_lock

    # the workers died with the sweep (no orphan keeps training)
    assert not any(run_lock(out / "runs" / n).held() for n in names)

    # 2. the same command again finishes only the missing runs, those left part-done first
    part_done = sorted(n for n in names if states[n] == "partial" and run_state(out / "runs" / n, 1)[1] > 0)
    summary = run_sweep(spec, out, workers=2)
    assert summary.failed == {}
    assert sorted(summary.executed[:len(part_done)]) == part_done
    assert sorted(summary.skipped) == finished_before
    assert sorted(summary.executed) == sorted(set(names) - set(finished_before))
    assert all(run_state(out / "runs" / n, 1)[0] == "finished" for n in names)
    again = run_sweep(spec, out, workers=2)
    assert again.executed == [] and len(again.skipped) == 8

    # 3. an uninterrupted sweep on another backend (Ray if installed) gives identical runs
    try:
        import ray  # noqa: F401
        backend = "local"
    except ImportError:
        backend = None
    fresh = root / ("ray" if backend else "fresh")
    other = run_sweep(spec, fresh, workers=2, ray=backend)
    assert other.failed == {} and sorted(other.executed) == sorted(names) and other.resumed == []
    # equally long runs start seed by seed, so a study stopped part-way has every cell's first repeats
    started_seeds = [int(n.rsplit("-s", 1)[1]) for n in other.executed]
    assert started_seeds == sorted(started_seeds) and len(set(started_seeds)) == 2
    for n in names:
        assert _fingerprint(out / "runs" / n) == _fingerprint(fresh / "runs" / n), n
    results = [json.loads((out / "runs" / n / "sweep_result.json").read_text()) for n in summary.executed]
    assert all(r["max_rss_mb"] > 50 and r["status"] == "finished" for r in results)

    # 4. every finished run left its results file, and they alone give the same report
    files = sorted(p.name for p in (out / "results").glob("*-s*.json"))
    assert files == sorted(f"{n}.json" for n in names) and (out / "results" / MANIFEST).is_file()
    _check_final_models(out)
    from jetx.viz.png import png_available

    img = root / "img" if png_available() else None  # PNGs need kaleido or Chromium
    from_files = sweep_report(out / "results", out=root / "from-files.html", img=img)
    assert from_files.skipped == []
    if img is not None:
        assert sorted(p.name for p in img.glob("*.png")) == sorted(
            f"tiny-fig{k}-{t}.png" for k in (4, 5) for t in ("chase", "follow"))

    # 5. the report of the sweep: 2 repeats per cell, the paper beside it
    result = sweep_report(out)
    assert result.table1 == from_files.table1
    assert "| repeats, jetx (paper 10) | 2 | 2 | 2 | 2 |" in result.table1
    assert "Follow NN" in result.table1 and "Chase Tree (0-1)" in result.table1
    html = Path(result.paths["html"]).read_text()
    assert "Figure 4: learning curves" in html and "curves-chase" in html and "curves-follow" in html
    assert "Figure 5: trajectories" in html and "traj-chase" in html
    lines = Path(result.paths["table1_csv"]).read_text().splitlines()
    assert len(lines) == 5 and all(math.isfinite(float(r.split(",")[4])) for r in lines[1:])

    # 6. continued elsewhere (run folders gone, results files kept): a run whose results file records it
    # finished by this commit with these settings is not run again; one of another commit is
    moved = root / "moved"
    shutil.copytree(out, moved, ignore=shutil.ignore_patterns("runs"))
    clean = "1" * 40  # the tests may run on an uncommitted tree, whose commit never matches
    monkeypatch.setattr("jetx.versions.source_commit", lambda: clean)
    for n in names:
        path = moved / "results" / f"{n}.json"
        data = json.loads(path.read_text())
        path.write_text(json.dumps({**data, "commit": "0" * 40 if n == names[1] else clean}))
    elsewhere = run_sweep(spec, moved, workers=2)
    assert elsewhere.failed == {} and elsewhere.executed == [names[1]]
    assert sorted(elsewhere.from_results) == sorted(set(names) - {names[1]})
    closing = format_summary(elsewhere)
    assert "7 of them known from results files alone" in closing and f"sweep-report {moved / 'results'}" in closing


def test_tiny_sweep_with_calibrated_oracle_noise(tiny, run_cli):
    root, spec = tiny
    noisy = root / "noisy.toml"
    text = spec.read_text().replace('tasks = ["chase", "follow"]', 'tasks = ["chase"]') \
        .replace('models = ["tree", "nn"]', 'models = ["tree"]').replace("seeds = 2", "seeds = 1")
    noisy.write_text(text.replace('name = "tiny"', 'name = "noisy"') + "\n[vary]\nerror_rate = [0.3]\n")
    code, out, _ = run_cli(["sweep", str(noisy), "--out", str(root / "noisy"), "--quiet"])
    assert code == 0, out
    with RunStore.open(root / "noisy" / "runs" / "chase-tree-s0-error_rate0.3") as store:
        beta, meta = store.config["train"]["beta"], store.get_meta("sweep")
    assert beta > 0 and meta["error_rate"] == 0.3 and meta["beta"] == beta
    prep = json.loads(next((root / "noisy" / "cache").glob("prepare-chase-*.json")).read_text())
    assert prep["betas"] == [{"error_rate": 0.3, "gamma": 1.0, "epsilon": 0.0, "beta": beta}]
    with RunStore.open(root / "noisy" / "runs" / "chase-tree-s0") as store:
        assert store.config["train"]["beta"] == 0.0
    result = sweep_report(root / "noisy")
    assert result.varied == ["error_rate"]


def test_sweep_varies_query_and_the_study_spec_expands_as_planned():
    from jetx.errors import JetxError
    from jetx.trainer.loop.query import STRATEGIES

    spec = parse_spec({"sweep": {"name": "q", "tasks": ["chase"], "models": ["tree"], "seeds": 1, "mode": "grid"},
                       "vary": {"query": ["random", "structure"], "prefs": [250, 1000]}})
    names = sorted(p.name for p in spec.plans())
    assert names == ["chase-tree-s0", "chase-tree-s0-prefs250", "chase-tree-s0-querystructure",
                     "chase-tree-s0-querystructure-prefs250"]
    assert {p.config().query for p in spec.plans()} == {"random", "structure"}
    with pytest.raises(JetxError, match="unknown query strategy"):
        parse_spec({"sweep": {"name": "q", "tasks": ["chase"], "models": ["tree"], "seeds": 1},
                    "vary": {"query": ["best"]}})
    sweeps = Path(__file__).resolve().parents[2] / "sweeps"
    study = load_spec(sweeps / "query.toml")
    plans = study.plans()
    cells = {(p.task, p.config().query, p.config().prefs) for p in plans}
    assert {t for t, _, _ in cells} == {"chase", "follow"} and {p.model for p in plans} == {"tree"}
    for task in ("chase", "follow"):
        assert (task, "random", 1000) in cells
        for s in ("disagreement", "structure"):
            assert {(task, s, 250), (task, s, 1000)} <= cells
    assert len(study.seeds) >= 5 and all(p.config().episodes == 200 for p in plans)
    # the random-1000 cells are Table 1's runs of the same names and settings (their results are reused)
    table1 = {p.name: p.config() for p in load_spec(sweeps / "table1.toml").plans()}
    base = [p for p in plans if p.config().query == "random" and p.config().prefs == 1000]
    assert len(base) == 10 and all(table1.get(p.name) == p.config() for p in base)
    # jetx's recipe at a quarter of the labels: its baseline is Table 1's jetx column, bar the budget
    jetx = load_spec(sweeps / "query-jetx.toml").plans()
    table1_jetx = {(p.task, p.seed): p.config() for p in load_spec(sweeps / "table1-jetx.toml").plans()}
    assert {(p.config().query, p.config().prefs) for p in jetx} == {(q, 250) for q in ("random", "structure", "mixed")}
    assert all(dataclasses.replace(p.config(), query="random", prefs=1000) == table1_jetx[(p.task, p.seed)]
               for p in jetx)
    # the mixed strategy's runs are the query study's, bar the strategy (its random cells are the baseline)
    mixed = load_spec(sweeps / "query-mixed.toml").plans()
    query = {(p.task, p.seed, p.config().prefs): p.config() for p in load_spec(sweeps / "query.toml").plans()
             if p.config().query == "random"}
    assert len(mixed) == 20 and {p.config().query for p in mixed} == {"mixed"} and "mixed" in STRATEGIES
    assert all(dataclasses.replace(p.config(), query="random") == query[(p.task, p.seed, p.config().prefs)]
               for p in mixed)
