"""Steps per second of the torque env: the plain Gymnasium env against its compiled vector form,
measured in one process, and the ratio.

    .venv/bin/python bench/bench_env.py [--steps N] [--num-envs 64] [--json]

- plain: weightlift_ros.envs.torque.TorqueEnv.step - the core's Plant and TrialJudge, their
  numba leaves called from Python, one 1 ms plant step per call;
- plain (gymnasium.make): the same behind Gymnasium's default wrappers (the passive env checker
  and the order enforcer), as a user gets it;
- vector: weightlift_ros.envs.vector.TorqueVectorEnv.step with ``--num-envs`` sub-envs, one
  compiled loop (batch_step) per call; its rate counts sub-env steps.

Every env is fed the same pre-drawn torques (uniform in +-20 Nm, so trials end on contacts and
limits as well as time out, and resets are part of the work). Rates are the median of
``--repeat`` timings. The last line is ``vector: <N>x plain``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

import weightlift_ros.envs as envs
from weightlift_ros.envs.torque import TorqueEnv
from weightlift_ros.envs.vector import TorqueVectorEnv

AMPLITUDE = 20.0            # Nm


def rate_plain(env: Any, actions: np.ndarray) -> float:
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def rate_vector(env: TorqueVectorEnv, actions: np.ndarray) -> float:
    env.reset(seed=0)
    n = env.num_envs
    batches = actions.reshape(-1, n, 3)
    t0 = time.perf_counter()
    for a in batches:
        env.step(a)
    return batches.shape[0] * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="steps per timing (plain env)")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    plain_actions = rng.uniform(-AMPLITUDE, AMPLITUDE, (a.steps, 3))
    # the vector env gets 16 times the steps (whole batches), so that its timing is not shorter
    vec_actions = rng.uniform(-AMPLITUDE, AMPLITUDE, (a.steps * 16 // a.num_envs * a.num_envs, 3))
    plain = TorqueEnv()
    made = gym.make(envs.TORQUE_ID)
    vec = TorqueVectorEnv(num_envs=a.num_envs)
    rate_plain(plain, plain_actions[:100])       # compile and warm every path
    rate_plain(made, plain_actions[:100])
    rate_vector(vec, vec_actions[: a.num_envs * 10])
    rates: dict[str, list[float]] = {"plain": [], "plain (gymnasium.make)": [], "vector": []}
    for _ in range(a.repeat):
        rates["plain"].append(rate_plain(plain, plain_actions))
        rates["plain (gymnasium.make)"].append(rate_plain(made, plain_actions))
        rates["vector"].append(rate_vector(vec, vec_actions))
    med = {k: statistics.median(v) for k, v in rates.items()}
    ratio = med["vector"] / med["plain"]
    if a.json:
        print(json.dumps({"steps_per_s": med, "num_envs": a.num_envs, "vector_over_plain": ratio}))
        return
    for k, v in med.items():
        print(f"{k:24s} {v:12,.0f} steps/s  (min {min(rates[k]):,.0f})")
    print(f"vector ({a.num_envs} envs): {ratio:.1f}x plain")


if __name__ == "__main__":
    main()
