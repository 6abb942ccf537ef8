"""Shaping (paper §3.2, SPEC §4): the payload schedule, its two learning phases and ending rules,
as an ask/tell loop over whole trials.

:class:`ShapingRun` asks for trials (:class:`TrialRequest`) and is told their results; what
evaluates a trial - the compiled kernel, the in-process step loop, or the ROS graph - is the
caller's business. Replaying recorded results through ``tell`` reproduces the run's state
exactly, which is how every runner resumes after a crash.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .config import ConfigError, flatten, load_parameters
from .model import PAYLOAD_RANGE, FloatArray
from .motor_program import MotorProgram, coupling
from .srs import Optimizer, SimpleRandomSearch, SRSSettings
from .task import TrialResult

TIMING = "timing"
PD = "pd"


# The schedule's parameters, as the learner node declares them and as config/learning.yaml sets
# them: dotted name -> (default, lowest, highest, meaning). The defaults are the paper's (SPEC §4).
SCHEDULE_PARAMETERS: dict[str, tuple[float | int, float, float, str]] = {
    "schedule.payload_start": (0.0, *PAYLOAD_RANGE, "first payload, kg"),
    "schedule.payload_step": (0.25, 1e-3, 100.0, "payload added after each payload's phases, kg"),
    "schedule.max_payload": (20.0, *PAYLOAD_RANGE, "the schedule's cap, kg"),
    "schedule.timing_trials": (50, 1, 1_000_000, "evaluations per timing phase (initial point included)"),
    "schedule.pd_trials": (200, 1, 1_000_000, "evaluations per PD phase (initial point included)"),
    "srs.alpha": (0.3, 0.0, 1.0, "SRS step toward the best / test point"),
    "srs.beta": (0.0, 0.0, 1.0, "SRS probability of stepping toward the test point"),
    "srs.timing.sigma": (0.10, 0.0, 1e3, "timing phase initial search size sigma, s"),
    "srs.timing.sigma_min": (0.01, 0.0, 1e3, "timing phase minimum sigma, s"),
    "srs.timing.gamma": (0.95, 0.0, 1.0, "timing phase sigma decay"),
    "srs.pd.sigma": (0.05, 0.0, 1e3, "PD phase initial search size sigma (rad, gain)"),
    "srs.pd.sigma_min": (0.01, 0.0, 1e3, "PD phase minimum sigma"),
    "srs.pd.gamma": (0.99, 0.0, 1.0, "PD phase sigma decay"),
}


@dataclass(frozen=True)
class PhaseSettings:
    trials: int                 # evaluations in the phase, the initial point's included
    srs: SRSSettings


@dataclass(frozen=True)
class ShapingSchedule:
    payload_start: float = 0.0
    payload_step: float = 0.25
    max_payload: float = 20.0
    timing: PhaseSettings = field(default_factory=lambda: PhaseSettings(
        50, SRSSettings(sigma=0.10, sigma_min=0.01, gamma=0.95)))
    pd: PhaseSettings = field(default_factory=lambda: PhaseSettings(
        200, SRSSettings(sigma=0.05, sigma_min=0.01, gamma=0.99)))
    optimizer: str = "srs"

    @property
    def trials_per_payload(self) -> int:
        return self.timing.trials + self.pd.trials

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> ShapingSchedule:
        """From a node's nested parameters (``schedule.*``, ``srs.*``, ``optimizer``); every value
        missing takes its default from SCHEDULE_PARAMETERS, every value is range-checked."""
        flat = flatten({k: p[k] for k in ("schedule", "srs") if k in p})
        v: dict[str, Any] = {}
        for name, (default, lo, hi, _) in SCHEDULE_PARAMETERS.items():
            x = flat.get(name, default)
            want_int = isinstance(default, int)
            ok_type = isinstance(x, int) if want_int else isinstance(x, (int, float))
            if isinstance(x, bool) or not ok_type or not math.isfinite(x) or not lo <= x <= hi:
                rng = f"[{int(lo)}, {int(hi)}] (an integer)" if want_int else f"[{lo:g}, {hi:g}]"
                raise ConfigError(f"{name}: {x!r} is outside the allowed range {rng}")
            v[name] = x if want_int else float(x)
        unknown = sorted(set(flat) - set(SCHEDULE_PARAMETERS))
        if unknown:
            raise ConfigError(f"{unknown[0]}: not a schedule parameter "
                              f"(known: {', '.join(SCHEDULE_PARAMETERS)})")

        def phase(name: str) -> PhaseSettings:
            return PhaseSettings(v[f"schedule.{name}_trials"], SRSSettings(
                sigma=v[f"srs.{name}.sigma"], sigma_min=v[f"srs.{name}.sigma_min"],
                gamma=v[f"srs.{name}.gamma"], alpha=v["srs.alpha"], beta=v["srs.beta"]))

        opt = p.get("optimizer", "srs")
        if opt not in OPTIMIZERS:
            raise ConfigError(f"optimizer: expected one of {sorted(OPTIMIZERS)}, got {opt!r}")
        return cls(payload_start=v["schedule.payload_start"], payload_step=v["schedule.payload_step"],
                   max_payload=v["schedule.max_payload"], timing=phase(TIMING), pd=phase(PD),
                   optimizer=opt)

    @classmethod
    def load(cls, path: str = "learning.yaml", node: str = "learner") -> ShapingSchedule:
        return cls.from_params(load_parameters(path, node))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _srs(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
         bounds: tuple[FloatArray, FloatArray]) -> Optimizer:
    return SimpleRandomSearch(x0, settings, rng, *bounds)


OptimizerFactory = Callable[[FloatArray, SRSSettings, np.random.Generator,
                             tuple[FloatArray, FloatArray]], Optimizer]
OPTIMIZERS: dict[str, OptimizerFactory] = {"srs": _srs}


def register_optimizer(name: str, factory: OptimizerFactory) -> None:
    OPTIMIZERS[name] = factory


@dataclass(frozen=True)
class TrialRequest:
    run: int
    trial: int                  # 0-based, over the whole run
    payload: float
    phase: str
    phase_trial: int            # 0 is the phase's initial point
    sigma: float                # the search size this test point was drawn with
    x: FloatArray
    program: MotorProgram


def trial_record(req: TrialRequest, result: TrialResult, y_best: float) -> dict[str, Any]:
    """One line of a run's ``trials.jsonl`` (docs/output.md)."""
    return {
        "run": req.run, "trial": req.trial, "payload": req.payload, "phase": req.phase,
        "phase_trial": req.phase_trial, "sigma": req.sigma, **result.as_dict(),
        "best_cost": y_best, "coupling": coupling(req.program.gains),
        "x": req.x.tolist(), "program": req.program.to_json(),
    }


class ShapingRun:
    def __init__(self, schedule: ShapingSchedule, program: MotorProgram, seed: int,
                 run: int = 0) -> None:
        self.schedule = schedule
        self.run = run
        self.rng = np.random.default_rng(seed)
        self.best_program = program
        self.payload = schedule.payload_start
        self.trial = 0
        self.phase = TIMING
        self.phase_trial = 0
        self.max_payload: float | None = None      # heaviest payload lifted so far
        self.lifted_here = False
        self.finished = False
        self.end_reason = ""
        self._pending: TrialRequest | None = None
        self._opt = self._new_optimizer()

    def _new_optimizer(self) -> Optimizer:
        ph = self.schedule.timing if self.phase == TIMING else self.schedule.pd
        x0 = self.best_program.timing_vector() if self.phase == TIMING else self.best_program.pd_vector()
        factory = OPTIMIZERS[self.schedule.optimizer]
        return factory(x0, ph.srs, self.rng, self.best_program.bounds(self.phase))

    def _program(self, x: FloatArray) -> MotorProgram:
        if self.phase == TIMING:
            return self.best_program.with_timing(x)
        return self.best_program.with_pd(x)

    @property
    def y_best(self) -> float:
        return self._opt.y_best

    def ask(self) -> TrialRequest | None:
        if self.finished:
            return None
        if self._pending is not None:
            raise RuntimeError("shaping: tell() the pending trial before asking again")
        sigma = self._opt.sigma
        x = self._opt.ask()
        self._pending = TrialRequest(self.run, self.trial, self.payload, self.phase,
                                     self.phase_trial, float(sigma), x, self._program(x))
        return self._pending

    def tell(self, req: TrialRequest, result: TrialResult) -> dict[str, Any]:
        if req is not self._pending:
            raise RuntimeError("shaping: tell() must answer the last ask()")
        self._pending = None
        self._opt.tell(req.x, result.cost)
        record = trial_record(req, result, self._opt.y_best)
        self.lifted_here = self.lifted_here or result.success
        self.trial += 1
        self.phase_trial += 1
        budget = (self.schedule.timing if self.phase == TIMING else self.schedule.pd).trials
        if self.phase_trial >= budget:
            self._end_phase()
        return record

    def _end_phase(self) -> None:
        assert self._opt.x_best is not None
        self.best_program = self._program(self._opt.x_best)
        self.phase_trial = 0
        if self.phase == TIMING:
            self.phase = PD
            self._opt = self._new_optimizer()
            return
        if not self.lifted_here:
            self.finished = True
            self.end_reason = f"no success at {self.payload:g} kg"
            return
        self.max_payload = self.payload
        nxt = round(self.payload + self.schedule.payload_step, 9)
        if nxt > self.schedule.max_payload + 1e-9:
            self.finished = True
            self.end_reason = f"reached the cap of {self.schedule.max_payload:g} kg"
            return
        self.payload = nxt
        self.lifted_here = False
        self.phase = TIMING
        self._opt = self._new_optimizer()

    def replay(self, records: list[dict[str, Any]]) -> None:
        """Re-tell recorded trials (resume). Each recorded point must be the one asked now."""
        for rec in records:
            req = self.ask()
            if req is None or rec["trial"] != req.trial or not np.allclose(
                    np.asarray(rec["x"]), req.x, rtol=0, atol=1e-12):
                raise RuntimeError(f"resume: trial {rec.get('trial')} in the record does not match "
                                   f"the schedule replayed with this seed")
            self.tell(req, TrialResult(rec["outcome"], rec["cost"], rec["duration"],
                                       rec["effort"], rec["steps"]))

    def summary(self) -> dict[str, Any]:
        return {"run": self.run, "trials": self.trial, "max_payload": self.max_payload,
                "finished": self.finished, "end_reason": self.end_reason,
                "best_cost": self._opt.y_best, "payload": self.payload,
                "best_program": self.best_program.to_json()}
