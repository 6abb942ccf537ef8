"""In-process shaping runs: the core's ShapingRun evaluated by the compiled kernel (or the
step-by-step trial), recorded to a run folder, resumable, with progress lines."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.search.shaping import ShapingRun, TrialRequest
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

Evaluator = Callable[[TrialRequest], TrialResult]


def kernel_evaluator(world: World, noise: SensorNoise | None = None) -> Evaluator:
    kernel = Kernel(world)

    def evaluate(req: TrialRequest) -> TrialResult:
        n = None if noise is None else SensorNoise(noise.q_std, noise.qd_std, noise.seed + req.trial)
        return kernel.evaluate(req.program, req.payload, n)[0]

    return evaluate


def python_evaluator(world: World, noise: SensorNoise | None = None) -> Evaluator:
    def evaluate(req: TrialRequest) -> TrialResult:
        n = None if noise is None else SensorNoise(noise.q_std, noise.qd_std, noise.seed + req.trial)
        return run_trial(world, req.program, req.payload, n).result

    return evaluate


def run_config(world: World, schedule: ShapingSchedule, seed: int, program: MotorProgram,
               noise: SensorNoise | None) -> dict[str, Any]:
    return {"world": asdict(world), "schedule": schedule.as_dict(), "seed": seed,
            "initial_program": program.to_json(), "noise": asdict(noise) if noise else None}


class Progress:
    """One line per finished payload (trials, payload, best cost, rate) on a stream."""

    def __init__(self, stream: TextIO | None = sys.stderr, label: str = "") -> None:
        self.stream = stream
        self.label = label
        self.t0 = time.monotonic()
        self.trials = 0

    def payload_done(self, run: ShapingRun, payload: float, best: float, lifted: bool) -> None:
        if self.stream is None:
            return
        dt = time.monotonic() - self.t0
        rate = self.trials / dt if dt > 0 else 0.0
        print(f"{self.label}run {run.run} trial {run.trial:6d}  payload {payload:5.2f} kg  "
              f"{'lifted' if lifted else 'FAILED'}  best cost {best:7.2f} Nm*s  "
              f"{rate:7.1f} trials/s", file=self.stream, flush=True)


def learn_run(world: World, schedule: ShapingSchedule, seed: int, run: int = 0,
              out: str | Path | None = None, evaluator: Evaluator | None = None,
              program: MotorProgram | None = None, noise: SensorNoise | None = None,
              progress: Progress | None = None) -> dict[str, Any]:
    """One shaping run; with ``out``, every finished trial is on disk and a rerun resumes."""
    program = program or imitation_program(world)
    evaluate = evaluator or kernel_evaluator(world, noise)
    shaping = ShapingRun(schedule, program, seed, run)
    folder = None
    if out is not None:
        folder = RunFolder(out, run)
        folder.create(run_config(world, schedule, seed, program, noise))
        done = folder.records()
        shaping.replay(done)
        folder.truncate_to(done)
    t0 = time.monotonic()
    curve: list[float] = []
    while True:
        req = shaping.ask()
        if req is None:
            break
        result = evaluate(req)
        payload, before = req.payload, shaping.lifted_here
        rec = shaping.tell(req, result)
        curve.append(rec["best_cost"])
        if folder is not None:
            folder.append(rec)
        if progress is not None:
            progress.trials += 1
            if shaping.payload != payload or shaping.finished:
                progress.payload_done(shaping, payload, rec["best_cost"], before or result.success)
    summary = shaping.summary()
    summary["wall_time"] = time.monotonic() - t0
    if folder is not None:
        folder.write_summary(summary)
    return summary


def load_records(out: str | Path, run: int = 0) -> list[dict[str, Any]]:
    return RunFolder(out, run).records()
