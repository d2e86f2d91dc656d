"""`jetx fit` and `jetx score` end to end on the shipped example, and their bad-input errors."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from jetx.trainer.reward.tree import RewardTree

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE_T = ROOT / "examples" / "tiny_trajectories.csv"
EXAMPLE_P = ROOT / "examples" / "tiny_preferences.csv"


def test_shipped_example_is_what_its_script_writes(tmp_path) -> None:
    import importlib.util

    script = ROOT / "examples" / "make_tiny_example.py"
    spec = importlib.util.spec_from_file_location("make_tiny_example", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(tmp_path)
    assert (tmp_path / "tiny_trajectories.csv").read_text() == EXAMPLE_T.read_text()
    assert (tmp_path / "tiny_preferences.csv").read_text() == EXAMPLE_P.read_text()


def test_fit_and_score_end_to_end(tmp_path, run_cli) -> None:
    out = tmp_path / "tree.json"
    code, stdout, err = run_cli(["fit", "--trajectories", str(EXAMPLE_T), "--preferences", str(EXAMPLE_P),
                                 "--out", str(out), "--sign", "negative"])
    assert code == 0, err
    tree = RewardTree.load(str(out))
    assert "1 leaf, 1 of them linear" in stdout and "0-1 loss" in stdout and "time" in stdout
    assert "ignored non-numeric columns: task" in stdout
    # the rules: 96 timesteps allow no split of 50 + 50, so one linear leaf with its clip range
    assert "leaf 1: reward = " in stdout and "alt: +0.033 per unit, clipped to " in stdout
    assert tree.feature_names == ["alt", "dist", "speed"]
    assert tree.fit_info["loss_01"] <= 0.1

    # per-trajectory returns on stdout equal the tree's own returns
    code, stdout, err = run_cli(["score", "--tree", str(out), "--trajectories", str(EXAMPLE_T)])
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(stdout)))
    assert list(rows[0]) == ["traj", "return"]
    data = np.genfromtxt(EXAMPLE_T, delimiter=",", names=True, dtype=None, encoding="utf-8")
    X = np.column_stack([data["alt"], data["dist"], data["speed"]])
    ids, ret = tree.returns(X, data["traj"])
    assert [int(r["traj"]) for r in rows] == ids.tolist()
    assert np.array_equal([float(r["return"]) for r in rows], ret)  # written with full precision

    # per-step rows to a file
    steps = tmp_path / "steps.csv"
    code, _, err = run_cli(["score", "--tree", str(out), "--trajectories", str(EXAMPLE_T), "--out", str(steps),
                            "--per-step"])
    assert code == 0, err
    rows = list(csv.DictReader(steps.open()))
    assert list(rows[0]) == ["traj", "t", "leaf", "reward"] and len(rows) == len(X)
    assert [int(r["leaf"]) for r in rows] == tree.apply(X).tolist()

    # the same fit from Parquet files, with the features named explicitly
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    tp, pp = tmp_path / "t.parquet", tmp_path / "p.parquet"
    pq.write_table(pacsv.read_csv(EXAMPLE_T), tp)
    pq.write_table(pacsv.read_csv(EXAMPLE_P), pp)
    out2 = tmp_path / "tree2.json"
    code, _, err = run_cli(["fit", "--trajectories", str(tp), "--preferences", str(pp), "--out", str(out2),
                            "--sign", "negative", "--features", "alt,dist,speed"])
    assert code == 0, err
    a = json.loads(out.read_text())
    b = json.loads(out2.read_text())
    assert a["nodes"] == b["nodes"] and a["provenance"] == b["provenance"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


GOOD_T = "traj,t,alt,dist\n1,0,10,5\n1,1,60,7\n2,0,70,20\n2,1,80,21\n3,0,20,3\n3,1,40,2\n"
GOOD_P = "a,b,p\n1,2,0.0\n2,3,1.0\n1,3,1.0\n"


@pytest.mark.parametrize("traj_text, pref_text, expect", [
    (GOOD_T, "a,b,p\n1,2,0.0\n2,9,1.0\n", "p.csv row 2, column 'b': trajectory 9 is not in"),
    (GOOD_T, "a,b,p\n1,2,0.0\n3,3,1.0\n", "p.csv row 2: compares trajectory 3 with itself"),
    (GOOD_T, "a,b,p\n1,2,1.5\n", "p.csv row 1, column 'p': 1.5 is outside [0, 1]"),
    (GOOD_T, "a,b,p\n1,2,\n", "p.csv row 1, column 'p': missing value"),
    (GOOD_T, "a,b,p\n", "p.csv: no preferences"),
    (GOOD_T, "a,b,p\n1,2,0.0\n2,3,1.0\n1,2,0.0\n", "p.csv row 3: duplicate of row 1"),
    (GOOD_T, "a,b\n1,2\n", "p.csv: no 'p' column"),
    (GOOD_T, "a,b,p\n1,2,x\n", "p.csv row 1, column 'p': 'x' is not a number"),
    (GOOD_T.replace("60", "nan"), GOOD_P, "t.csv row 2, column 'alt': missing value"),
    (GOOD_T.replace("60", "inf"), GOOD_P, "t.csv row 2, column 'alt': value inf is not finite"),
    (GOOD_T.replace("70", "7O"), GOOD_P, "t.csv row 3, column 'alt': '7O' is not a number"),
    (GOOD_T + "2,1,1,1\n", GOOD_P, "t.csv row 7: duplicate of row 4 (traj 2, t 1)"),
    (GOOD_T.replace("3,1,40", "3.5,1,40"), GOOD_P, "t.csv row 6, column 'traj': 3.5 is not an integer"),
    (GOOD_T + "4,0\n", GOOD_P, "t.csv: not a valid CSV file (line 8: 2 fields where the header has 4)"),
    ("traj,alt\n1,2\n", GOOD_P, "t.csv: no 't' column"),
])
def test_bad_input_is_one_line_with_exit_code_2(tmp_path, run_cli, traj_text, pref_text, expect) -> None:
    t = _write(tmp_path / "t.csv", traj_text)
    p = _write(tmp_path / "p.csv", pref_text)
    code, out, err = run_cli(["fit", "--trajectories", str(t), "--preferences", str(p),
                              "--out", str(tmp_path / "x.json")])
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expect in err, err
    assert "Traceback" not in err and not (tmp_path / "x.json").exists()


def test_files_that_are_not_csv_or_parquet(tmp_path, run_cli) -> None:
    p = _write(tmp_path / "p.csv", GOOD_P)
    cases = [
        (_write(tmp_path / "t.json", "{}"), "not a CSV (.csv) or Parquet (.parquet) file"),
        (tmp_path / "missing.csv", "no such file"),
        (tmp_path / "fake.parquet", "not a Parquet file"),
        (tmp_path / "bin.csv", "not a CSV file (binary content)"),
    ]
    (tmp_path / "fake.parquet").write_text(GOOD_T)
    (tmp_path / "bin.csv").write_bytes(b"\x7fELF\x00\x01\x02" * 50)
    for path, expect in cases:
        code, _, err = run_cli(["fit", "--trajectories", str(path), "--preferences", str(p),
                                "--out", str(tmp_path / "x.json")])
        assert code == 2 and expect in err and err.count("\n") == 1, err


def test_score_errors(tmp_path, run_cli) -> None:
    t = _write(tmp_path / "t.csv", GOOD_T)
    code, _, err = run_cli(["score", "--tree", str(tmp_path / "none.json"), "--trajectories", str(t)])
    assert code == 2 and "cannot read reward tree" in err
    bad = _write(tmp_path / "bad.json", '{"schema": "other"}')
    code, _, err = run_cli(["score", "--tree", str(bad), "--trajectories", str(t)])
    assert code == 2 and "not a jetx reward tree" in err
    tree = RewardTree.single_leaf(["alt", "speed"], -1.0)
    tree.save(str(tmp_path / "tree.json"))
    code, _, err = run_cli(["score", "--tree", str(tmp_path / "tree.json"), "--trajectories", str(t)])
    assert code == 2 and "no column(s) 'speed'" in err


def test_bad_options(tmp_path, run_cli) -> None:
    t = _write(tmp_path / "t.csv", GOOD_T)
    p = _write(tmp_path / "p.csv", GOOD_P)
    base = ["fit", "--trajectories", str(t), "--preferences", str(p), "--out", str(tmp_path / "x.json")]
    paper = base + ["--recipe", "paper"]
    for argv, expect in ((paper + ["--split", "gini"], "split must be one of"),
                         (paper + ["--alpha", "-1"], "alpha must be"),
                         (base + ["--max-leaves", "0"], "'--max-leaves'"),
                         (base + ["--features", "alt,nope"], "'nope'"),
                         (base + ["--sign", "up"], "--sign must be one of positive, negative, auto, got 'up'"),
                         (base + ["--recipe", "cart"], "unknown recipe 'cart'; recipes are: paper, jetx, tree"),
                         (base + ["--folds", "4"], "folds must be an integer from 2 to the number of "
                                                   "preferences (3), got 4"),
                         (base + ["--split", "var", "--alpha", "0.1"],
                          "--split and --alpha belong to the paper recipe, not to jetx"),
                         (paper + ["--folds", "2"], "--folds belongs to the jetx recipe, not to paper")):
        code, _, err = run_cli(argv)
        assert code == 2 and expect in err and err.count("\n") == 1, err


def test_tiny_graph_falls_back_and_says_so(tmp_path, run_cli) -> None:
    """Three preferences: too few to cross-validate (jetx) or to hold some out (paper, --sign auto)."""
    t = _write(tmp_path / "t.csv", GOOD_T)
    p = _write(tmp_path / "p.csv", GOOD_P)
    base = ["fit", "--trajectories", str(t), "--preferences", str(p), "--out", str(tmp_path / "x.json")]
    code, out, err = run_cli(base)
    assert code == 0, err
    assert "too few strict preferences (3) to cross-validate" in err and "BIC test" in out
    code, out, err = run_cli(base + ["--recipe", "paper"])
    assert code == 0, err
    assert "too few preferences to hold some out" in out and "chosen on the training 0-1 loss" in out


def test_both_recipes_write_trees_that_render(tmp_path, run_cli) -> None:
    """Each recipe's tree round-trips through its JSON file and renders in `jetx tree` and `jetx explain`."""
    for recipe in ("paper", "jetx"):
        out = tmp_path / f"{recipe}.json"
        code, stdout, err = run_cli(["fit", "--trajectories", str(EXAMPLE_T), "--preferences", str(EXAMPLE_P),
                                     "--out", str(out), "--recipe", recipe])
        assert code == 0, err
        assert f"{recipe} recipe" in stdout
        tree = RewardTree.load(str(out))
        assert RewardTree.from_json(tree.to_json()) == tree
        code, dot, err = run_cli(["tree", str(out), "--out", str(tmp_path / f"{recipe}.dot")])
        assert code == 0, err
        text = (tmp_path / f"{recipe}.dot").read_text()
        assert all(f"leaf {leaf}" in text for leaf in tree.leaves())
        code, story, err = run_cli(["explain", str(out), "--leaf", "1"])
        assert code == 0, err
        assert "leaf 1 of" in story
