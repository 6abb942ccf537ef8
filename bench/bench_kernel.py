"""One 5 s trial (5000 steps of 1 ms), timed four ways in one run, and MuJoCo's bare step loop.

    .venv/bin/python bench/bench_kernel.py [--repeat N] [--json]

- kernel: weightlift_ros.engine.kernel.Kernel.evaluate - the whole trial in one compiled loop;
- run_trial (jit leaves): weightlift_ros.engine.trial.run_trial, the step-by-step in-process trial
  (Plant, MotorProgram.command, TrialJudge), its numba-compiled formulas called from Python;
- run_trial (pure Python): the same, in a subprocess with NUMBA_DISABLE_JIT=1, i.e. the very same
  source with every formula interpreted;
- MuJoCo: the model mujoco_driver steps (weightlift_ros.mjsim.plant: the generated URDF, the same
  dt) with its collision detection off, bare mj_step - no controller, no contacts, no judge - as a
  Python loop of mj_step calls and as one mj_step(nstep=5000) call.

The trial is the imitation program at a payload where it times out, so that all 5000 steps run
with the arm moving (sweeping contact tests, switching controllers). Times are the median of
``--repeat`` runs (min in brackets). The last line is ``kernel: <N>x MuJoCo``, against the faster
of MuJoCo's two loops.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.mjsim.plant import compiled
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.dynamics import forward_dynamics

STEPS = 5000
REPO = Path(__file__).resolve().parent.parent

_PURE = """
import json, sys, time
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.jit import HAVE_NUMBA
import numba
assert numba.config.DISABLE_JIT, "NUMBA_DISABLE_JIT not in effect"
d = json.load(sys.stdin)
w = World.load()
p = MotorProgram.from_json(d["program"])
t = time.perf_counter()
r = run_trial(w, p, d["payload"]).result
print(json.dumps({"seconds": time.perf_counter() - t, "steps": r.steps, "outcome": r.outcome,
                  "effort": r.effort}))
"""


def timeout_case(world: World) -> tuple[MotorProgram, float]:
    """The imitation program at the lightest payload (from 5 kg up) where it runs the full 5 s."""
    program = imitation_program(world)
    kernel = Kernel(world)
    for payload in (5.0, 5.5, 6.0, 4.5, 7.0, 8.0):
        if kernel.evaluate(program, payload)[0].steps == STEPS:
            return program, payload
    raise SystemExit("bench: no payload makes the imitation program time out; adapt timeout_case")


def timed(fn: Callable[[], object], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50, help="repetitions of the fast timings")
    ap.add_argument("--json", action="store_true", help="also print the numbers as one JSON line")
    args = ap.parse_args()
    load0 = os.getloadavg()
    world = World.load()
    program, payload = timeout_case(world)
    kernel = Kernel(world)
    result = kernel.evaluate(program, payload)[0]          # compiled already; warm
    assert result.steps == STEPS, result

    times: dict[str, list[float]] = {}
    times["kernel"] = timed(lambda: kernel.evaluate(program, payload), args.repeat)
    ref = run_trial(world, program, payload).result
    assert ref == result, (ref, result)
    times["run_trial (jit leaves)"] = timed(lambda: run_trial(world, program, payload),
                                            max(3, args.repeat // 10))

    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    pure = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", _PURE], input=json.dumps(
            {"program": program.to_json(), "payload": payload}), env=env, cwd=REPO,
            capture_output=True, text=True, check=True)
        d = json.loads(proc.stdout)
        assert d["steps"] == STEPS and d["outcome"] == result.outcome, d
        assert abs(d["effort"] - result.effort) <= 1e-9, (d["effort"], result.effort)
        pure.append(d["seconds"])
    times["run_trial (pure Python)"] = pure

    import mujoco

    m = compiled(world, payload, contacts=False)
    data = mujoco.MjData(m)
    # the same arm: MuJoCo's accelerations against the core's in one arbitrary state
    q, qd, tau = np.array([0.3, -0.5, 0.7]), np.array([0.2, -1.0, 0.5]), np.array([3.0, -2.0, 1.0])
    data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qd, tau
    mujoco.mj_forward(m, data)
    qacc_diff = float(np.max(np.abs(data.qacc - forward_dynamics(q, qd, tau, payload))))

    def mj_loop() -> None:
        mujoco.mj_resetData(m, data)
        for _ in range(STEPS):
            mujoco.mj_step(m, data)

    def mj_nstep() -> None:
        mujoco.mj_resetData(m, data)
        mujoco.mj_step(m, data, nstep=STEPS)

    mj_loop()
    times["MuJoCo mj_step, Python loop"] = timed(mj_loop, args.repeat)
    times["MuJoCo mj_step(nstep=5000)"] = timed(mj_nstep, args.repeat)
    load1 = os.getloadavg()

    med = {k: statistics.median(v) for k, v in times.items()}
    k0 = med["kernel"]
    print(f"one {STEPS}-step trial: imitation program at {payload:g} kg ({result.outcome}); "
          f"load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'':32s} {'median':>11s} {'(min)':>11s} {'per step':>10s} {'vs kernel':>10s}")
    for k, v in times.items():
        print(f"{k:32s} {med[k] * 1e3:8.3f} ms ({min(v) * 1e3:7.3f} ms) {med[k] / STEPS * 1e9:7.0f} ns "
              f"{med[k] / k0:9.1f}x")
    print(f"MuJoCo vs core accelerations in one state: max |diff| {qacc_diff:.1e} rad/s^2")
    mj = min(med["MuJoCo mj_step, Python loop"], med["MuJoCo mj_step(nstep=5000)"])
    if args.json:
        print(json.dumps({"payload": payload, "median_s": med, "load": [load0[0], load1[0]],
                          "qacc_diff": qacc_diff, "kernel_x_mujoco": mj / k0}))
    print(f"kernel: {mj / k0:.1f}x MuJoCo")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
