"""Registration of the Gymnasium environment ids, without importing the simulator.

`jetx/__init__.py` calls `register_envs` so that ``import jetx`` is enough for
``gymnasium.make("jetx/Chase-v0")``; only Gymnasium itself is imported here (the environment class,
JSBSim and the features load when an environment is made). Gymnasium 1.x has no entry-point plugins.
"""

from __future__ import annotations

ENV_IDS: dict[str, str] = {"follow": "jetx/Follow-v0", "chase": "jetx/Chase-v0", "land": "jetx/Land-v0"}
ENTRY_POINT = "jetx.trainer.flight.envs:JetxEnv"


def register_envs() -> bool:
    """Register jetx/Follow-v0, jetx/Chase-v0 and jetx/Land-v0 (idempotent); False if gymnasium is missing."""
    try:
        import gymnasium
    except ImportError:
        return False
    for task, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"task": task})
    return True
