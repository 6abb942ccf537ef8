"""A black-box baseline on the motor-program env: CMA-ES (search/evolution.py, the optimizer
the shaping runs can use) asks a program, the env runs it as one whole trial, reward = -cost.

    .venv/bin/python bench/baseline_cmaes.py [--payload 0] [--budget 2000] [--seed 1] [--json]

CMA-ES searches all 26 parameters at once - no shaping, no timing/PD phases - from the
imitation program, in coordinates scaled by the schedule's phase sigmas (0.10 s for the switch
times, 0.05 for targets and gains: config/learning.yaml), so that its unit step is the size SRS
starts from. Prints the best cost after each tenth of the budget and the first trial that
lifted the payload.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import gymnasium as gym
import numpy as np

import weightlift_ros.envs as envs
from weightlift_ros.envs.program import MotorProgramEnv, program_vector
from weightlift_ros.search.evolution import CMAES
from weightlift_ros.search.schedule import ShapingSchedule


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--payload", type=float, default=0.0)
    ap.add_argument("--budget", type=int, default=2000, help="trials")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    env = gym.make(envs.PROGRAM_ID, payload=a.payload)
    raw = env.unwrapped
    assert isinstance(raw, MotorProgramEnv)
    sch = ShapingSchedule.load("learning.yaml")
    n = raw.base.n_controllers
    scale = np.concatenate([np.full(n, sch.timing.srs.sigma), np.full(12 * n, sch.pd.srs.sigma)])
    x0 = program_vector(raw.base)
    lo, hi = raw.bounds
    es = CMAES(np.zeros(x0.size), replace(sch.pd.srs, sigma=1.0, sigma_min=0.0, gamma=1.0),
               np.random.default_rng(a.seed), ((lo - x0) / scale, (hi - x0) / scale))
    env.reset(seed=a.seed)
    best, first_lift, curve = np.inf, None, []
    t0 = time.monotonic()
    for t in range(a.budget):
        z = es.ask()
        env.reset()
        _, reward, *_, info = env.step(x0 + scale * z)
        cost = -float(reward)
        es.tell(z, cost)
        best = min(best, cost)
        if info["trial"]["outcome"] == "goal" and first_lift is None:
            first_lift = t
        if (t + 1) % max(1, a.budget // 10) == 0:
            curve.append((t + 1, best))
    wall = time.monotonic() - t0
    env.reset()
    initial = -float(env.step(x0)[1])
    out = {"payload": a.payload, "budget": a.budget, "seed": a.seed, "initial_cost": initial,
           "best_cost": best, "first_lift_trial": first_lift, "curve": curve, "wall_s": wall,
           "trials_per_s": a.budget / wall}
    if a.json:
        print(json.dumps(out))
        return
    print(f"CMA-ES on {envs.PROGRAM_ID} at {a.payload:g} kg, seed {a.seed}: initial (imitation) "
          f"cost {initial:.2f}, best {best:.2f} Nm*s after {a.budget} trials "
          f"(first lift at trial {first_lift}); {wall:.1f} s, {a.budget / wall:.0f} trials/s")
    print("  best cost by trial: " + ", ".join(f"{t}: {c:.1f}" for t, c in curve))


if __name__ == "__main__":
    main()
