"""jetx: interpretable reward trees for fast-jet handling, learnt from pairwise preferences.

Data flows one way: sim -> features -> annotator -> preference store -> reward model -> planner -> sim.
`jetx.trainer` holds that pipeline; `jetx.explain` and `jetx.viz` only read its outputs.
"""

__version__ = "0.1.0"

# `import jetx` registers the Gymnasium environments jetx/Follow-v0, jetx/Chase-v0 and jetx/Land-v0
# (only Gymnasium is imported here; the simulator loads when an environment is made).
from jetx.trainer.flight.env_registry import register_envs as _register_envs  # noqa: E402

_register_envs()
