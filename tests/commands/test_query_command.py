"""`jetx query`: the next pairs of logged flights to ask, round trips with `jetx fit`, bad input."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from jetx.trainer.loop.query import STRATEGIES
from jetx.trainer.reward.synth import synthetic_problem
from jetx.trainer.reward.tabular import write_rows


def problem(n_traj: int, n_prefs: int):
    return synthetic_problem(n_traj=n_traj, n_prefs=n_prefs, n_feat=4, min_len=5, max_len=8, seed=0)


def write_problem(tmp_path: Path, pr) -> Path:
    lengths = np.bincount(pr.traj)
    cols = {"traj": pr.traj, "t": np.concatenate([np.arange(n) for n in lengths])}
    cols.update({n: pr.X[:, j] for j, n in enumerate(pr.feature_names)})
    path = tmp_path / "t.csv"
    write_rows(cols, path)
    return path


def read_pairs(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.mark.parametrize("strategy, recipe", [(s, "paper") for s in STRATEGIES] + [("structure", "jetx")])
def test_jetx_query_round_trips_with_jetx_fit(tmp_path, run_cli, strategy, recipe):
    pr = problem(n_traj=20, n_prefs=0)
    tpath = write_problem(tmp_path, pr)
    ret = np.bincount(pr.traj, weights=pr.true_reward)
    ppath = tmp_path / "p.csv"
    ppath.write_text("")  # an empty file: the first round
    answered: list[tuple[int, int, float]] = []
    for round_ in range(3):
        out = tmp_path / f"pairs{round_}.csv"
        code, printed, err = run_cli(["query", "--trajectories", str(tpath), "--preferences", str(ppath), "--n", "8",
                                      "--strategy", strategy, "--out", str(out), "--sign", "negative",
                                      "--recipe", recipe])
        rows = read_pairs(printed)
        assert code == 0 and read_pairs(out.read_text()) == rows and len(rows) == 8 and all(r["why"] for r in rows)
        assert "8 pairs by" in err
        got = [(int(r["a"]), int(r["b"])) for r in rows]
        assert not {(min(x), max(x)) for x in got} & {(min(a, b), max(a, b)) for a, b, _ in answered}
        # the expert fills in p, and the answers are appended to the preferences file
        answered += [(a, b, 1.0 if ret[a] > ret[b] else 0.0 if ret[a] < ret[b] else 0.5) for a, b in got]
        write_rows({"a": np.array([x[0] for x in answered]), "b": np.array([x[1] for x in answered]),
                    "p": np.array([x[2] for x in answered])}, ppath)
        code, printed, _ = run_cli(["fit", "--trajectories", str(tpath), "--preferences", str(ppath), "--out",
                                    str(tmp_path / "tree.json"), "--sign", "negative"])
        assert code == 0 and "reward tree" in printed
    assert len({(min(a, b), max(a, b)) for a, b, _ in answered}) == 24
    # no preferences file at all is a first round too, and the same seed gives the same pairs
    args = ["query", "--trajectories", str(tpath), "--n", "3", "--strategy", strategy, "--seed", "4",
            "--recipe", recipe]
    first = run_cli(args)
    assert run_cli(args)[1] == first[1] and len(read_pairs(first[1])) == 3
    # the recipe reaches the strategy: the pairs are those of its trees
    from jetx.commands.query import query_files
    from jetx.trainer.loop.query import QueryData, candidate_pairs, select_pairs
    from jetx.trainer.reward.recipes import recipe_for
    from jetx.trainer.reward.tabular import load_preferences, load_trajectories

    trajs, prefs = load_trajectories(tpath), load_preferences(ppath)
    data = QueryData(trajs.X, trajs.traj, prefs.a, prefs.b, prefs.p, trajs.feature_names,
                     recipe_for(recipe, return_sign="negative"))
    ids = np.unique(trajs.traj)
    direct = select_pairs(strategy, data, 4, np.random.default_rng(1),
                          candidates=candidate_pairs(ids, {(min(a, b), max(a, b)) for a, b, _ in answered}))
    via = query_files(tpath, ppath, 4, strategy, 1, return_sign="negative", recipe=recipe).pairs
    assert [(q.a, q.b, q.reason) for q in via] == [(q.a, q.b, q.reason) for q in direct]


@pytest.mark.parametrize("args, message", [
    (["--strategy", "best"], "unknown query strategy 'best'"),
    (["--n", "0"], "'--n': Input should be greater than or equal to 1 (valid: 1..100000000)"),
    (["--n", "-3"], "'--n': Input should be greater than or equal to 1 (valid: 1..100000000)"),
    (["--preferences", "BAD"], "trajectory 99 is not in"),
    (["--recipe", "cart"], "--recipe must be paper or jetx, got 'cart'"),
    (["--recipe", "jetx", "--split", "var"], "--split var belongs to the paper recipe"),
])
def test_jetx_query_bad_input_is_one_line_exit_2(tmp_path, run_cli, args, message):
    pr = problem(n_traj=10, n_prefs=5)
    tpath = write_problem(tmp_path, pr)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b,p\n1,2,1\n99,3,0\n")
    args = [str(bad) if x == "BAD" else x for x in args]
    code, _, err = run_cli(["query", "--trajectories", str(tpath), *args])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_train_refuses_an_unknown_strategy(tmp_path, run_cli):
    code, _, err = run_cli(["train", "--query", "best", "--run", str(tmp_path / "x")])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "unknown query strategy 'best'" in lines[0]
