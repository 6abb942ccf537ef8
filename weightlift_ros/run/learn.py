"""The learning loop (paper §3.2-3.3): a shaping run asked and told trial by trial, each trial
evaluated by whatever evaluates it - the compiled kernel, the step-by-step in-process trial, or a
trial over the ROS graph (the learner node's evaluator) - recorded to a run folder, resumable,
with progress lines."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import PlantFactory, run_trial
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.search.shaping import ShapingRun, TrialRequest
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

Evaluator = Callable[[TrialRequest], TrialResult]


def kernel_evaluator(world: World, noise: SensorNoise | None = None) -> Evaluator:
    kernel = Kernel(world)

    def evaluate(req: TrialRequest) -> TrialResult:
        n = None if noise is None else noise.of_trial(req.trial)
        return kernel.evaluate(req.program, req.payload, n)[0]

    return evaluate


def python_evaluator(world: World, noise: SensorNoise | None = None,
                     plant_factory: PlantFactory = Plant) -> Evaluator:
    def evaluate(req: TrialRequest) -> TrialResult:
        n = None if noise is None else noise.of_trial(req.trial)
        return run_trial(world, req.program, req.payload, n, plant_factory=plant_factory).result

    return evaluate


def run_config(world: World, schedule: ShapingSchedule, seed: int, program: MotorProgram,
               noise: SensorNoise | None) -> dict[str, Any]:
    return {"world": asdict(world), "schedule": schedule.as_dict(), "seed": seed,
            "initial_program": program.to_json(), "noise": asdict(noise) if noise else None}


class Progress:
    """One line per finished payload (trial, payload, lifted or not, best cost, rate) into ``sink``
    (a text stream, or a function taking each line - a node's logger), and a line on resume."""

    def __init__(self, sink: TextIO | Callable[[str], object] | None = sys.stderr,
                 label: str = "") -> None:
        self.sink = sink
        self.label = label
        self.t0 = time.monotonic()
        self.trials = 0             # finished in this invocation

    def say(self, line: str) -> None:
        if self.sink is None:
            return
        if callable(self.sink):
            self.sink(line)
        else:
            print(line, file=self.sink, flush=True)

    def resumed(self, run: ShapingRun, folder: RunFolder) -> None:
        self.say(f"{self.label}resuming run {run.run} at trial {run.trial} ({run.trial} finished "
                 f"trials in {folder.trials_file})")

    def payload_done(self, run: ShapingRun, payload: float, best: float, lifted: bool) -> None:
        dt = time.monotonic() - self.t0
        rate = self.trials / dt if dt > 0 else 0.0
        self.say(f"{self.label}run {run.run} trial {run.trial:6d}  payload {payload:5.2f} kg  "
                 f"{'lifted' if lifted else 'FAILED'}  best cost {best:7.2f} Nm*s  "
                 f"{rate:7.1f} trials/s")


# Called with each finished trial's request and record, before the record is appended to the run
# folder; returns the record to append (a runner may fill in fields of its own, write a bag...).
OnTrial = Callable[[TrialRequest, TrialRecord], TrialRecord]


def learn_run(world: World, schedule: ShapingSchedule, seed: int, run: int = 0,
              out: str | Path | None = None, evaluator: Evaluator | None = None,
              program: MotorProgram | None = None, noise: SensorNoise | None = None,
              progress: Progress | None = None, on_trial: OnTrial | None = None,
              should_stop: Callable[[], bool] | None = None, max_trials: int = 0,
              config_extra: dict[str, Any] | None = None,
              summary_extra: dict[str, Any] | None = None,
              before_resume: Callable[[RunFolder], object] | None = None) -> dict[str, Any]:
    """One shaping run - the only learning loop, in-process and over the ROS graph alike. With
    ``out``, every finished trial is on disk before the next starts and a rerun resumes. The run
    stops early when ``should_stop()`` turns true or after ``max_trials`` trials in this call
    (0: no limit); ``summary.json`` is written only when the schedule has ended."""
    program = program or imitation_program(world)
    evaluate = evaluator or kernel_evaluator(world, noise)
    shaping = ShapingRun(schedule, program, seed, run)
    folder = None
    if out is not None:
        folder = RunFolder(out, run)
        folder.create({**run_config(world, schedule, seed, program, noise), **(config_extra or {})})
        done = folder.records()
        shaping.replay(done)
        folder.truncate_to(done)
        if before_resume is not None:
            before_resume(folder)
        if done and progress is not None:
            progress.resumed(shaping, folder)
    t0 = time.monotonic()
    here = 0
    while not (should_stop is not None and should_stop()):
        if max_trials and here >= max_trials:
            break
        req = shaping.ask()
        if req is None:
            break
        result = evaluate(req)
        payload, before = req.payload, shaping.lifted_here
        record = shaping.tell(req, result)
        if on_trial is not None:
            record = on_trial(req, record)
        if folder is not None:
            folder.append(record)
        here += 1
        if progress is not None:
            progress.trials += 1
            if shaping.payload != payload or shaping.finished:
                progress.payload_done(shaping, payload, record.best_cost, before or result.success)
    summary = shaping.summary()
    summary["wall_time"] = time.monotonic() - t0
    summary["trials_this_session"] = here
    if folder is not None and shaping.finished:
        folder.write_summary({**summary, **(config_extra or {}), **(summary_extra or {})})
    return summary


def load_records(out: str | Path, run: int = 0) -> list[TrialRecord]:
    return RunFolder(out, run).records()
