"""Loading JSBSim's F-16: the start-up banner stays out of stdout, JSBSim's errors still reach logging."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

from jetx.trainer.flight.fdm import new_fdm, trimmer_messages_demoted
from jetx.trainer.flight.sim import FDM_DT_S

ROOT = Path(__file__).resolve().parents[3]

# A fresh process (the banner prints once per process), stdout a Python object as under a progress bar
# or pytest's capture: everything written to it is shown afterwards.
_FIRST_FDM = """
import io, sys
held, sys.stdout = sys.stdout, io.StringIO()
from jetx.trainer.flight.sim import EgoJet, InitialCondition
EgoJet().reset(InitialCondition(x=0.0, y=0.0, height=3000.0, airspeed=230.0, heading=0.0))
written, sys.stdout = sys.stdout.getvalue(), held
print(repr(written))
"""


def test_the_first_fdm_of_a_process_prints_nothing():
    done = subprocess.run([sys.executable, "-c", _FIRST_FDM], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "''\n"
    assert "JSBSim" not in done.stderr  # the banner is a debug record: not shown by default


def test_jsbsim_errors_reach_logging(caplog):
    fdm = new_fdm(FDM_DT_S)  # installs the logger of this thread
    with caplog.at_level(logging.DEBUG, logger="jsbsim"):
        other = type(fdm)(None)
        other.set_debug_level(0)
        assert not other.load_model("no_such_aircraft")
    errors = [r for r in caplog.records if r.name == "jsbsim" and r.levelno >= logging.ERROR]
    assert errors and any("no_such_aircraft" in r.getMessage() for r in errors)


def test_the_trimmers_messages_are_demoted_to_debug(caplog):
    fdm = new_fdm(FDM_DT_S)
    with caplog.at_level(logging.DEBUG, logger="jsbsim"), trimmer_messages_demoted():
        other = type(fdm)(None)
        other.set_debug_level(0)
        assert not other.load_model("no_such_aircraft")
    records = [r for r in caplog.records if r.name == "jsbsim"]
    assert records and all(r.levelno == logging.DEBUG for r in records)
