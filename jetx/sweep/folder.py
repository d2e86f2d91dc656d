"""A sweep's output folder: its manifest, and the state of each run folder in it.

Layout (`jetx.sweep.runner` describes what writes each part)::

    OUT/sweep.json            manifest: the spec, every run's coordinates and calibrated beta
    OUT/sweep.lock            held while a `jetx sweep` process works on OUT
    OUT/cache/                reference data and calibration results shared by the sweep's runs
    OUT/runs/NAME/            one ordinary run folder per run, plus sweep_result.json and sweep.log
    OUT/results/NAME.json     each finished run's results file (`jetx.sweep.results`)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jetx.errors import JetxError
from jetx.sweep.spec import SweepSpec

MANIFEST = "sweep.json"
MANIFEST_FORMAT = "jetx.sweep"
MANIFEST_VERSION = 1
RESULT_FILE = "sweep_result.json"
LOG_FILE = "sweep.log"


# -- the output folder -------------------------------------------------------------------------------


def read_manifest(out: Path) -> dict[str, Any] | None:
    """The manifest of a sweep folder, or None if there is none; JetxError if it is not one."""
    path = Path(out) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise JetxError(f"{path}: not a jetx sweep manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise JetxError(f"{path}: not a jetx sweep manifest")
    if int(data.get("version", 0)) > MANIFEST_VERSION:
        raise JetxError(f"{path}: sweep manifest version {data['version']} is newer than this jetx supports")
    return data


def check_output(out: Path, spec: SweepSpec) -> dict[str, Any] | None:
    """JetxError unless `out` is new, empty, or holds this same sweep (by name); its manifest if any."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise JetxError(f"{out}: exists and is not a folder")
    manifest = read_manifest(out) if out.is_dir() else None
    if manifest is not None:
        if manifest.get("name") != spec.name:
            raise JetxError(f"{out} holds another sweep ({manifest.get('name')!r}, from "
                            f"{manifest.get('spec_file')}); choose another --out")
        return manifest
    if out.is_dir() and any(out.iterdir()):
        raise JetxError(f"{out} is not empty and holds no jetx sweep; choose an empty or new --out folder")
    return None


# -- run state -----------------------------------------------------------------------------------------


def run_state(run_dir: Path, eval_rollouts: int) -> tuple[str, int]:
    """('finished' | 'partial' | 'new', episodes committed) of one run folder."""
    from jetx.trainer.loop.evaluate import stored_evaluation
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return "new", 0
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            cfg = load_config(store)
            done = len(store.online_episodes())
            finished = (store.status == "finished" and done == cfg.episodes
                        and stored_evaluation(store, eval_rollouts) is not None)
            return ("finished" if finished else "partial"), done
    except Exception:  # torn or foreign file: the worker decides (restart if empty, else error)
        return "partial", 0


def episodes_done(run_dir: Path) -> int:
    """Committed episodes of a run, read cheaply from its store (0 if unreadable right now)."""
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return 0
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            return int(store.get_meta("episodes_done", 0) or 0)
    except Exception:
        return 0


def check_same_settings(run_dir: Path, want: dict[str, Any], name: str) -> None:
    """JetxError if a run folder already holds a run with other settings than planned."""
    from jetx.trainer.loop.config import load_config
    from jetx.trainer.loop.store import RunStore, store_path

    if not store_path(run_dir).exists():
        return
    try:
        with RunStore.open(run_dir, readonly=True) as store:
            have = load_config(store).to_dict()
    except JetxError:
        return  # unreadable or empty: the worker restarts it or reports it
    for key in sorted(set(have) | set(want)):
        if have.get(key) != want.get(key):
            raise JetxError(f"{run_dir}: run {name} was made with {key} = {have.get(key)!r} but the spec now "
                            f"gives {want.get(key)!r}; restore the spec or use another --out")


# -- backends ----------------------------------------------------------------------------------------
