"""Gymnasium environments for the three tasks: ``jetx/Follow-v0``, ``jetx/Chase-v0``, ``jetx/Land-v0``.

Importing this module (``import jetx`` does) registers them, so any Gymnasium agent can fly them::

    import gymnasium as gym
    import jetx  # noqa: F401  (registers the environments)
    env = gym.make("jetx/Chase-v0")
    obs, info = env.reset(seed=3)

Without importing jetx first, ``gym.make("jetx.trainer.flight.envs:jetx/Chase-v0")`` imports and registers in
one go (Gymnasium 1.x dropped entry-point plugins).

* observation: the 37-float state of jetx.trainer.flight.state (float64, unbounded Box; SI units, ENU frame);
* action: Box([-1, 1]^4, float32): pitch, roll, yaw, thrust demands (mapping: jetx.trainer.flight.sim);
* reward: the task's oracle reward of the transition (jetx.trainer.flight.oracles.reward);
* terminated: Land passed the touchdown point, or the flight ended (ground contact, hard landing,
  overspeed, departure, FDM divergence); truncated: the task's step limit (20 / 20 / 25);
* info: ``features`` (the transition's 30 features, FEATURE_NAMES order), ``end_reason`` (None while
  flying), ``frames`` and ``on_ground``; reset's info has ``initial_conditions``.

Each environment keeps one JSBSim F-16 and re-initialises it on every reset (exact, see jetx.trainer.flight.sim).
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium
import numpy as np
from gymnasium import spaces

from jetx.errors import JetxError
from jetx.trainer.flight.env_registry import ENV_IDS, register_envs
from jetx.trainer.flight.features import features
from jetx.trainer.flight.oracles import reward
from jetx.trainer.flight.sim import EgoJet
from jetx.trainer.flight.state import ACTION_DIM, STATE_DIM
from jetx.trainer.flight.task_names import check_task
from jetx.trainer.flight.tasks import TaskEpisode



class JetxEnv(gymnasium.Env):
    """One jetx task as a Gymnasium environment (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, task: str = "chase", render_mode: Optional[str] = None) -> None:
        self.task = check_task(task)
        if render_mode is not None:
            raise JetxError(f"jetx environments do not render (got render_mode={render_mode!r}); use jetx.viz")
        self.render_mode = None
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(STATE_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self._jet = EgoJet()
        self._episode = None

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; initial conditions from the environment's seeded `np_random`."""
        super().reset(seed=seed)
        self._episode = TaskEpisode(self.task, self.np_random, jet=self._jet)
        return self._episode.state.copy(), {"initial_conditions": dict(self._episode.info["initial_conditions"])}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One 1 s decision step; reward = oracle reward of (previous state, new state)."""
        if self._episode is None:
            raise JetxError("call reset() before step()")
        prev = self._episode.state
        res = self._episode.step(action)
        feats = np.asarray(features(prev, res.state), dtype=np.float64)
        r = float(reward(self.task, feats))
        info = {"features": feats, "end_reason": res.end_reason, **res.info}
        return res.state.copy(), r, res.terminated, res.truncated, info


register_envs()

__all__ = ["ENV_IDS", "JetxEnv", "register_envs"]
