"""One run of a batch of independent shaping runs: its spec (seed ``base + r``, its own noise
streams, optional held blocks at the cap), the run itself - the core's
:func:`weightlift_ros.run.learn.learn_run` with the compiled kernel evaluating its trials - and
what comes back (summary, coupling traces, first lifts). The backends that run many of them are
:mod:`weightlift_ros.run.parallel` (a process pool) and :mod:`weightlift_ros.run.ray_backend`."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.model.world import World
from weightlift_ros.policy.coupling import coupling
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.learn import Evaluator, Progress, kernel_evaluator, learn_run
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.search.shaping import ShapingRun, TrialRequest
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

NOISE_SEED_STRIDE = 1_000_000       # > the trials of any run, so no two runs share a noise stream


@dataclass(frozen=True)
class RunSpec:
    """One shaping run. ``hold_trials``: after the schedule reaches its cap, keep learning at the
    cap (one timing + PD block after another, each a fresh search from the best program) until
    the run has this many trials; 0 = stop at the cap as the schedule says. ``trace_every``: record
    the coupling C and the effort of the best program so far every that many trials (0 = none)."""

    run: int
    seed: int
    schedule: ShapingSchedule
    world: World
    program: MotorProgram | None = None          # None: the imitation program of ``world``
    noise: SensorNoise | None = None
    out: str | None = None
    hold_trials: int = 0
    trace_every: int = 0
    label: str = ""


@dataclass
class RunResult:
    run: int
    seed: int
    label: str
    summary: dict[str, Any]
    trace_trials: list[int] = field(default_factory=list)
    trace_coupling: list[float] = field(default_factory=list)
    trace_best_cost: list[float] = field(default_factory=list)
    # per payload tried: (payload, first trial that lifted it, least successful cost); -1, -1
    # when nothing lifted it
    payloads: list[tuple[float, int, float]] = field(default_factory=list)

    def first_lift(self, payload: float) -> int | None:
        """The first trial (0-based) that lifted at least ``payload``, or None."""
        ts = [t for p, t, _ in self.payloads if p >= payload - 1e-9 and t >= 0]
        return min(ts) if ts else None

    def effort_at(self, payload: float) -> float | None:
        """The least cost of a successful trial at ``payload`` (the learned effort there)."""
        for p, t, c in self.payloads:
            if abs(p - payload) < 1e-9 and t >= 0:
                return c
        return None

    @property
    def max_payload(self) -> float | None:
        mp_ = self.summary.get("max_payload")
        return None if mp_ is None else float(mp_)

    @property
    def trials(self) -> int:
        return int(self.summary["trials"])

    @property
    def best_program(self) -> MotorProgram:
        return MotorProgram.from_json(self.summary["best_program"])

    def as_dict(self) -> dict[str, Any]:
        return {"run": self.run, "seed": self.seed, "label": self.label, "summary": self.summary,
                "trace_trials": self.trace_trials, "trace_coupling": self.trace_coupling,
                "trace_best_cost": self.trace_best_cost, "payloads": self.payloads}


def specs(world: World, schedule: ShapingSchedule, runs: int, base_seed: int,
          program: MotorProgram | None = None, noise: SensorNoise | None = None,
          out: str | Path | None = None, first_run: int = 0, **kw: Any) -> list[RunSpec]:
    """The batch's runs: run r has seed base_seed + r and its own noise seed (module doc)."""
    out_s = None if out is None else str(out)
    return [RunSpec(run=r, seed=base_seed + r, schedule=schedule, world=world, program=program,
                    noise=run_noise(noise, r), out=out_s, **kw)
            for r in range(first_run, first_run + runs)]


def run_noise(noise: SensorNoise | None, run: int) -> SensorNoise | None:
    if noise is None or not noise.enabled:
        return None
    return SensorNoise(noise.q_std, noise.qd_std, noise.seed + NOISE_SEED_STRIDE * run)


class _Tracer:
    """Wraps an evaluator; follows each phase's best point the way the optimizers keep it (the
    phase's initial point, then every strictly better one) and samples its coupling."""

    def __init__(self, evaluate: Evaluator, every: int, offset: int) -> None:
        self.evaluate = evaluate
        self.every = every
        self.offset = offset
        self.best_cost = np.inf
        self.best_gains: np.ndarray | None = None
        self.trials: list[int] = []
        self.coupling: list[float] = []
        self.best: list[float] = []
        self.lifts: dict[float, list[float]] = {}      # payload -> [first trial, least cost]

    def __call__(self, req: TrialRequest) -> TrialResult:
        r = self.evaluate(req)
        lift = self.lifts.setdefault(req.payload, [-1, math.inf])
        if r.success:
            if lift[0] < 0:
                lift[0] = self.offset + req.trial
            lift[1] = min(lift[1], r.cost)
        if req.phase_trial == 0 or r.cost < self.best_cost:
            self.best_cost = r.cost
            self.best_gains = req.program.gains
        t = self.offset + req.trial
        if self.every and t % self.every == 0:
            assert self.best_gains is not None
            self.trials.append(t)
            self.coupling.append(coupling(self.best_gains))
            self.best.append(float(self.best_cost))
        return r


class _QueueProgress(Progress):
    """Reports finished trials to the parent's progress bars."""

    def __init__(self, q: Any) -> None:
        super().__init__(None)
        self.q = q
        self.sent = 0

    def payload_done(self, run: ShapingRun, payload: float, best: float, lifted: bool) -> None:
        if self.q is not None:
            self.q.put(("trials", self.trials - self.sent))
            self.sent = self.trials


# where a pool worker reports finished trials (set in the worker); None: nowhere
QUEUE: Any = None
_PROGRAMS: dict[int, MotorProgram] = {}
    # optimizers register themselves with the shaping module on import; a spawned worker has
    # imported nothing yet


def _initial_program(world: World) -> MotorProgram:
    from weightlift_ros.engine.imitation import imitation_program

    key = hash(repr(world))
    if key not in _PROGRAMS:
        _PROGRAMS[key] = imitation_program(world)
    return _PROGRAMS[key]


def _seed(seed: int, block: int) -> int:
    """The seed of the block-th held block of a run: mixed, so it collides with no run's seed."""
    return int(np.random.SeedSequence([seed, block]).generate_state(1, np.uint64)[0] >> 1)


def run_one(spec: RunSpec, q: Any = None) -> RunResult:
    """One run, in this process."""
    world = spec.world
    program = spec.program if spec.program is not None else _initial_program(world)
    done = 0
    result = RunResult(spec.run, spec.seed, spec.label, {})
    schedule = spec.schedule
    seed = spec.seed
    wall = 0.0
    block = 0
    while True:
        noise = None if spec.noise is None else replace(spec.noise, seed=spec.noise.seed + done)
        tracer = _Tracer(kernel_evaluator(world, noise), spec.trace_every, done)
        out = spec.out if block == 0 else None
        progress = _QueueProgress(q if q is not None else QUEUE)
        s = learn_run(world, schedule, seed, spec.run, out, evaluator=tracer, program=program,
                      noise=noise, progress=progress)
        result.trace_trials += tracer.trials
        result.trace_coupling += tracer.coupling
        result.trace_best_cost += tracer.best
        for p, (t, c) in tracer.lifts.items():
            result.payloads.append((float(p), int(t), float(c) if t >= 0 else -1.0))
        wall += s["wall_time"]
        done += s["trials"]
        if block == 0:
            result.summary = s
        else:
            # the held blocks continue the run: its summary is the last block's, over all trials
            if s["max_payload"] is not None:
                result.summary.update(best_program=s["best_program"], best_cost=s["best_cost"])
            else:
                result.summary.update(end_reason=s["end_reason"], finished=True)
        held = (spec.hold_trials > done and s["max_payload"] is not None
                and s["end_reason"].startswith("reached the cap"))
        if not held:
            break
        block += 1
        cap = schedule.max_payload
        schedule = replace(schedule, payload_start=cap, max_payload=cap)
        program = MotorProgram.from_json(s["best_program"])
        seed = _seed(spec.seed, block)
    result.summary["trials"] = done
    result.summary["wall_time"] = wall
    result.summary["held_blocks"] = block
    return result


def bars(total_runs: int, desc: str, enabled: bool) -> tuple[Any, Any]:
    from tqdm import tqdm

    runs = tqdm(total=total_runs, desc=f"{desc} runs".strip(), unit="run", position=0,
                disable=not enabled, file=sys.stderr, dynamic_ncols=True)
    trials = tqdm(desc=f"{desc} trials".strip(), unit="trial", position=1, disable=not enabled,
                  file=sys.stderr, dynamic_ncols=True, unit_scale=True)
    return runs, trials


def summarize(results: Sequence[RunResult], wall: float) -> dict[str, Any]:
    """Max payload statistics over runs (a run that lifted nothing counts as 0 kg) and speed."""
    pays = np.array([r.max_payload if r.max_payload is not None else 0.0 for r in results])
    trials = sum(r.trials for r in results)
    cpu = sum(float(r.summary["wall_time"]) for r in results)
    return {
        "runs": len(results), "max_payload_mean": float(pays.mean()) if len(pays) else None,
        "max_payload_sd": float(pays.std(ddof=1)) if len(pays) > 1 else None,
        "max_payload_min": float(pays.min()) if len(pays) else None,
        "max_payload_max": float(pays.max()) if len(pays) else None,
        "trials": trials, "wall_time": wall,
        "trials_per_second": trials / wall if wall > 0 else None,
        "trials_per_second_per_run_process": trials / cpu if cpu > 0 else None,
    }
