"""The install-time numba warm-up: every kernel module is covered, and a later process loads the cache."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from jetx.trainer.warmup import KERNEL_MODULES

ROOT = Path(__file__).resolve().parents[3]


def test_every_numba_module_is_warmed_up():
    using = set()
    for path in (ROOT / "jetx").rglob("*.py"):
        # a module with a kernel decorated by numba's njit or jetx's cached_njit
        if re.search(r"^\s*@(numba\.)?(cached_)?njit\b", path.read_text(), re.M):
            using.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert using == set(KERNEL_MODULES)


def _python(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600, check=True)
    return done.stdout


def test_a_second_process_loads_every_kernel_from_the_cache():
    out = _python("import json; from jetx.trainer.warmup import compile_kernels; print(json.dumps(compile_kernels()))")
    assert set(json.loads(out.splitlines()[-1]).values()) == {"ok"}
    # a fresh process fitting a tree of another size and planning: nothing compiled, the kernels loaded
    out = _python(
        "import json, warnings, numpy as np, torch\n"
        "from jetx.trainer.reward.fit import fit_reward_tree\n"
        "from jetx.trainer.reward.synth import synthetic_problem\n"
        "from jetx.trainer.warmup import WARMUPS, cache_report\n"
        "warnings.simplefilter('ignore')\n"
        "pr = synthetic_problem(n_traj=40, n_prefs=200, seed=3, walk=True)\n"
        "fit_reward_tree(pr.X, pr.traj, pr, 'tree', feature_names=pr.feature_names)\n"
        "WARMUPS['reference-jet track'](); WARMUPS['planner rollout']()\n"
        "print(json.dumps(cache_report()))\n"
    )
    report = json.loads(out.splitlines()[-1])
    assert "compiled" not in report.values(), report
    assert sum(v == "loaded" for v in report.values()) >= 5


def test_the_install_step_never_fails(tmp_path):
    # numba unusable (here: an import that fails): the warm-up says so and exits 0, so install.sh goes on
    (tmp_path / "numba.py").write_text("raise ImportError('no numba here')\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "warm_numba.py")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0
    assert "numba warm-up skipped: ImportError: no numba here" in done.stdout
