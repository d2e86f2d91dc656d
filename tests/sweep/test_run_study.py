"""scripts/run_study.py: narrowing a study's models for one start, and the copy-back that keeps the
results folder's manifest whole."""

from __future__ import annotations

import importlib.util
import json
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def run_study():
    spec = importlib.util.spec_from_file_location("run_study", ROOT / "scripts" / "run_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_narrow_models_keeps_the_rest_of_the_spec(run_study, tmp_path):
    spec = tmp_path / "table1.toml"
    spec.write_text((ROOT / "sweeps" / "table1.toml").read_text())
    before = tomllib.loads(spec.read_text())
    run_study.narrow_models(spec, ["tree"])
    after = tomllib.loads(spec.read_text())
    assert after["sweep"]["models"] == ["tree"]
    assert {k: v for k, v in after["sweep"].items() if k != "models"} == \
        {k: v for k, v in before["sweep"].items() if k != "models"}
    assert after["base"] == before["base"]


def test_narrow_models_refuses_a_model_not_in_the_spec(run_study, tmp_path, capsys):
    spec = tmp_path / "table1.toml"
    spec.write_text((ROOT / "sweeps" / "table1.toml").read_text())
    with pytest.raises(SystemExit) as exc:
        run_study.narrow_models(spec, ["tree", "tree-jetx"])
    assert exc.value.code == 2
    assert "tree-jetx not in the spec's models" in capsys.readouterr().err
    assert tomllib.loads(spec.read_text())["sweep"]["models"] == ["nn", "tree", "tree-var"]


def test_sync_skips_the_narrowed_manifest(run_study, tmp_path):
    src, dst = tmp_path / "worktree", tmp_path / "here"
    src.mkdir()
    dst.mkdir()
    (src / "sweep.json").write_text(json.dumps({"runs": ["narrowed"]}))
    (dst / "sweep.json").write_text(json.dumps({"runs": ["whole"]}))
    (src / "land-tree-s3.json").write_text("{}")
    assert run_study.sync(src, dst, skip=("sweep.json",)) == ["land-tree-s3.json"]
    assert json.loads((dst / "sweep.json").read_text()) == {"runs": ["whole"]}
    assert run_study.sync(src, dst) == ["sweep.json"]
