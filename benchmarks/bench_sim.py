"""Environment steps per second of each task beside the raw JSBSim F-16 frame rate, in the same run.

Usage: python benchmarks/bench_sim.py [--episodes N]

Timed in one thread, episode by episode, in cycles over the three tasks:

* env: one episode of ``gymnasium.make("jetx/<Task>-v0")`` with uniform random actions, *including*
  its ``reset`` (re-initialising the environment's JSBSim FDM exactly, the task's initial conditions
  and reference jet; each environment's first reset, which loads its FDM, falls in the warm-up) and,
  per step, the 120 FDM frames, the state read-out, the ground/envelope checks, the 30 features and
  the oracle reward. Reported with resets (``env_steps_per_s``) and over the ``step`` calls alone
  (``env_steps_per_s_stepping``);
* raw FDM, right after each env episode and for as many 1 s steps: ``fdm.run()`` in a bare Python loop
  on a trimmed, cruising F-16 (no jetx code in the loop). ``fdm_frames_per_s`` is its frame rate;
  divided by 120 it is the decision-step rate the FDM alone allows;
* replay: the same episode's actions flown again from the same start with nothing but ``fdm.run()``
  between them, so the FDM work of exactly those flight conditions (ground contact in Land costs the
  FDM more than cruise) is known (``fdm_replay_steps_per_s``). One replay jet serves all episodes, so
  no FDM is loaded between the timed episodes (loading one churns the caches the next episode uses).

Times are this thread's CPU time (``time.thread_time``), so load from other processes on a shared
machine does not stretch them, and env and raw runs alternate every episode, so what remains of it
(caches, frequency) affects both alike; the ratios (env / raw, by task) are the figures to compare. Prints a line per task and, as the
last line, one JSON object with ``env_steps_per_s`` (by task) and ``fdm_frames_per_s`` plus the extras
``env_steps_per_s_stepping``, ``fdm_replay_steps_per_s``, ``ratio`` and ``ratio_stepping`` (by task,
against the raw FDM rate measured alongside that task's episodes) and ``ratio_stepping_vs_replay``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import gymnasium as gym
import numpy as np

import jetx  # noqa: F401  (registers the environments)
from jetx.trainer.flight.env_registry import ENV_IDS
from jetx.trainer.flight.sim import FRAMES_PER_STEP, EgoJet, InitialCondition
from jetx.trainer.flight.tasks import prefill_trim_table

_IC_FIELDS = [f.name for f in dataclasses.fields(InitialCondition)]
# CPU time of this thread: on a shared machine, other processes' load stretches wall-clock time by
# whatever share of the cores they take, but not the CPU time this thread itself spends.
clock = time.thread_time


def cruising_fdm_run():  # noqa: ANN201 - bound fdm.run
    jet = EgoJet()
    jet.reset(InitialCondition(x=0.0, y=0.0, height=3000.0, airspeed=230.0, heading=0.0))
    return jet, jet.fdm.run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=40, help="timed episodes per task (default 40)")
    args = ap.parse_args()

    envs = {task: gym.make(env_id) for task, env_id in ENV_IDS.items()}
    for task in envs:  # trim every grid node the starts can use, so no timed episode pays for it
        prefill_trim_table(task)
    rng = np.random.default_rng(0)
    totals = {t: dict(steps=0, env=0.0, stepping=0.0, raw=0.0, replay=0.0) for t in envs}
    cruise_jet, run = cruising_fdm_run()
    replay = EgoJet()  # re-initialised for every replay (exact, like the environments' own jets)
    for cycle in range(-2, args.episodes):  # the first 2 cycles warm up
        for task, env in envs.items():
            actions = rng.uniform(-1.0, 1.0, (30, 4)).astype(np.float32)
            t0 = clock()
            env.reset(seed=10_000 + cycle)
            ic = env.unwrapped._episode.info["initial_conditions"]
            stepping, n, done = 0.0, 0, False
            while not done:
                ts = clock()
                _, _, terminated, truncated, _ = env.step(actions[n])
                stepping += clock() - ts
                n += 1
                done = terminated or truncated
            t_env = clock() - t0

            if cruise_jet.state[2] < 1500.0:  # keep the raw loop cruising
                cruise_jet, run = cruising_fdm_run()
            t0 = clock()
            for _ in range(n * FRAMES_PER_STEP):
                run()
            t_raw = clock() - t0
            cruise_jet.state = cruise_jet._read_state()

            replay.reset(InitialCondition(**{k: ic[k] for k in _IC_FIELDS}))
            rrun = replay.fdm.run
            t0 = clock()
            for a in actions[:n]:
                replay.apply(a.astype(np.float64))
                for _ in range(FRAMES_PER_STEP):
                    rrun()
            t_replay = clock() - t0
            if cycle >= 0:
                tot = totals[task]
                tot["steps"] += n
                tot["env"] += t_env
                tot["stepping"] += stepping
                tot["raw"] += t_raw
                tot["replay"] += t_replay

    out = {"env_steps_per_s": {}, "fdm_frames_per_s": 0.0, "env_steps_per_s_stepping": {},
           "fdm_replay_steps_per_s": {}, "ratio": {}, "ratio_stepping": {}, "ratio_stepping_vs_replay": {}}
    raw_frames = sum(t["steps"] for t in totals.values()) * FRAMES_PER_STEP
    out["fdm_frames_per_s"] = round(raw_frames / sum(t["raw"] for t in totals.values()), 1)
    print(f"raw FDM: {out['fdm_frames_per_s']:,.0f} frames/s = {out['fdm_frames_per_s'] / FRAMES_PER_STEP:,.0f} "
          f"steps/s (bare fdm.run loop, cruising F-16)")
    for task, tot in totals.items():
        n = tot["steps"]
        raw_steps = n / tot["raw"]
        env, stepping, replay = n / tot["env"], n / tot["stepping"], n / tot["replay"]
        out["env_steps_per_s"][task] = round(env, 1)
        out["env_steps_per_s_stepping"][task] = round(stepping, 1)
        out["fdm_replay_steps_per_s"][task] = round(replay, 1)
        out["ratio"][task] = round(env / raw_steps, 3)
        out["ratio_stepping"][task] = round(stepping / raw_steps, 3)
        out["ratio_stepping_vs_replay"][task] = round(stepping / replay, 3)
        print(f"{task:<6} env {env:5.0f} steps/s with resets ({env / raw_steps:.0%} of the raw FDM's {raw_steps:.0f}), "
              f"{stepping:5.0f} stepping only ({stepping / raw_steps:.0%}); same flights bare: {replay:5.0f} steps/s "
              f"(stepping = {stepping / replay:.0%} of it); {n} steps in {args.episodes} episodes")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
