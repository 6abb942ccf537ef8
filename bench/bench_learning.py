"""Trials per second of whole shaping runs (the paper's schedule, SRS, compiled kernel).

    .venv/bin/python bench/bench_learning.py [--runs N] [--workers K] [--noise]

1. one run in this process, timed trial by trial: the kernel's share and the rest (the shaping
   loop, the optimizer, building each trial's MotorProgram, the trial record);
2. ``--runs`` runs on a process pool of ``--workers`` (weightlift_ros.run.parallel), wall clock.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.model.world import World
from weightlift_ros.run.batch import specs, summarize
from weightlift_ros.run.learn import kernel_evaluator, learn_run
from weightlift_ros.run.parallel import default_workers, run_many
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.search.shaping import TrialRequest
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", action="store_true", help="sensor noise 0.01 rad, 0.05 rad/s")
    args = ap.parse_args()
    world = World.load()
    schedule = ShapingSchedule.load("learning.yaml")
    program = imitation_program(world)
    noise = SensorNoise(0.01, 0.05, 1) if args.noise else None
    load0 = os.getloadavg()[0]

    inner = kernel_evaluator(world, noise)
    spent = [0.0, 0]

    def timed(req: TrialRequest) -> TrialResult:
        t = time.perf_counter()
        r = inner(req)
        spent[0] += time.perf_counter() - t
        spent[1] += r.steps
        return r

    learn_run(world, ShapingSchedule.load("learning_short.yaml"), 0, program=program)  # warm
    t0 = time.perf_counter()
    s = learn_run(world, schedule, args.seed, program=program, evaluator=timed, noise=noise)
    wall = time.perf_counter() - t0
    n = s["trials"]
    print(f"one run in-process (seed {args.seed}{', noise' if noise else ''}): {n} trials to "
          f"{s['max_payload']} kg in {wall:.2f} s = {n / wall:.0f} trials/s; kernel "
          f"{spent[0]:.2f} s ({1e6 * spent[0] / n:.0f} us/trial, {spent[1] / n:.0f} steps/trial, "
          f"{1e9 * spent[0] / spent[1]:.0f} ns/step), the rest {1e6 * (wall - spent[0]) / n:.0f} "
          f"us/trial")

    t0 = time.perf_counter()
    res = run_many(specs(world, schedule, args.runs, args.seed, program, noise), args.workers,
                   progress=False)
    st = summarize(res, time.perf_counter() - t0)
    print(f"{args.runs} runs on {args.workers} worker(s): {st['trials']} trials in "
          f"{st['wall_time']:.1f} s wall = {st['trials_per_second']:.0f} trials/s "
          f"({st['trials_per_second_per_run_process']:.0f} trials/s per run process); mean max "
          f"payload {st['max_payload_mean']:.2f} kg")
    print(f"load average {load0:.2f} -> {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
