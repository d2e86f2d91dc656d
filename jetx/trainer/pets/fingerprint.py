"""The simulator fingerprint a dynamics model is trained against (`sim_fingerprint`).

A weights file records the hash of `sim_config` of its task when it is written (`jetx.trainer.pets.dynamics
.save_dynamics`); loading it compares the hash with today's, so a change of the simulated task marks old
weights stale instead of letting a planner trust dynamics of another simulator.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from jetx.trainer.flight.state import ACTION_DIM, STATE_DIM

# Probe actions for the action-mapping fingerprint: the corners, the centre and a few asymmetric points.
_PROBE_ACTIONS: tuple[tuple[float, float, float, float], ...] = (
    (-1.0, -1.0, -1.0, -1.0), (1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0),
    (0.5, -0.25, 0.75, -0.5), (-0.5, 0.25, -0.75, 0.5),
)


class _RecordingNode:
    """Stands in for a JSBSim property node: records the value `EgoJet.apply` sets."""

    def __init__(self) -> None:
        self.value = float("nan")

    def set_double_value(self, v: float) -> None:
        self.value = float(v)


def _action_mapping_probe() -> list[list[float]]:
    """Pilot inputs (elevator, aileron, rudder, throttle commands) `EgoJet.apply` sets for the probes.

    Runs the simulator's own mapping code on recording nodes (no JSBSim needed), so any change of the
    mapping, however it is written, changes the fingerprint.
    """
    import numpy as np

    from jetx.trainer.flight.sim import EgoJet

    fake = type("_Probe", (), {})()
    for name in ("_elev", "_ail", "_rud", "_thr"):
        setattr(fake, name, _RecordingNode())
    out = []
    for a in _PROBE_ACTIONS:
        EgoJet.apply(fake, np.asarray(a, dtype=np.float64))  # type: ignore[arg-type]
        out.append([round(getattr(fake, n).value, 9) for n in ("_elev", "_ail", "_rud", "_thr")])
    return out


def _module_constants(module: Any) -> dict[str, Any]:
    """The module's UPPER_CASE constants made of numbers, strings, tuples and dicts (JSON-able)."""
    import json

    out = {}
    for name in sorted(vars(module)):
        if not name.isupper() or name.startswith("_"):
            continue
        value = getattr(module, name)
        if isinstance(value, (bool, int, float, str, tuple, list, dict)):
            try:
                out[name] = json.loads(json.dumps(value))
            except (TypeError, ValueError):
                continue
    return out


def _task_setup_probe(task: str) -> dict[str, Any]:
    """The task's initial condition and reference-jet track for a fixed seed (pure Python, no JSBSim).

    Captures the task logic that constants alone do not (how RJ is flown, how the start is drawn).
    """
    import numpy as np

    from jetx.trainer.flight import tasks

    setup = tasks.TASK_SETUPS[task](np.random.default_rng(20240601))
    ic = {k: round(float(v), 6) for k, v in asdict(setup.ic).items()}
    rj = np.round(np.asarray(setup.rj)[:: tasks.RJ_SUBSTEPS], 3)
    return {"ic": ic, "rj": rj.tolist()}


def sim_config(task: str) -> dict[str, Any]:
    """The simulator settings a dynamics model of ``task`` depends on (see `sim_fingerprint`)."""
    from jetx.trainer.flight import reference_jet, sim, task_names, tasks

    return {
        "aircraft": "f16",
        "state_dim": STATE_DIM,
        "action_dim": ACTION_DIM,
        "task": task,
        "sim_constants": _module_constants(sim),
        "task_constants": {**_module_constants(reference_jet), **_module_constants(task_names),
                           **_module_constants(tasks)},
        "action_mapping": _action_mapping_probe(),
        "task_probe": _task_setup_probe(task),
    }


def sim_fingerprint(task: str) -> dict[str, Any]:
    """{"hash": sha256 hex, "config": dict} of the simulator configuration of ``task``.

    What goes in: every UPPER_CASE constant of `jetx.trainer.flight.sim`, `.tasks` and `.reference_jet` (FDM time
    step, frames per step, envelope limits, initial-condition ranges, reference-jet limits, episode
    lengths), the action mapping (probed by running `EgoJet.apply` on recording nodes) and the task's
    initial condition and reference-jet track for one fixed seed (probed from its setup function, pure
    Python). So any change of the simulated task that these reveal marks old weights stale. Not the
    jsbsim version (recorded in the file's ``versions``; a JSBSim release does not by itself make a
    model unusable), and not the F-16 model's aero data.
    """
    import hashlib
    import json

    cfg = sim_config(task)
    digest = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()
    return {"hash": digest, "config": cfg}
