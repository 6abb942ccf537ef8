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

from .config import ConfigError, load_parameters
from .model import FloatArray
from .motor_program import MotorProgram, coupling
from .srs import Optimizer, SimpleRandomSearch, SRSSettings
from .task import TrialResult

TIMING = "timing"
PD = "pd"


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
        s = p.get("schedule", {})
        r = p.get("srs", {})
        if not isinstance(s, dict) or not isinstance(r, dict):
            raise ConfigError("schedule / srs: expected maps")

        def num(d: dict[str, Any], key: str, where: str, lo: float, hi: float, default: float) -> float:
            v = d.get(key, default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not lo <= v <= hi:
                raise ConfigError(f"{where}.{key}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
            return float(v)

        def count(key: str, default: int) -> int:
            v = s.get(key, default)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1_000_000:
                raise ConfigError(f"schedule.{key}: {v!r} is outside the allowed range [1, 1000000]")
            return v

        alpha = num(r, "alpha", "srs", 0.0, 1.0, 0.3)
        beta = num(r, "beta", "srs", 0.0, 1.0, 0.0)

        def phase(name: str, trials: int, sigma: float, gamma: float) -> PhaseSettings:
            d = r.get(name, {})
            if not isinstance(d, dict):
                raise ConfigError(f"srs.{name}: expected a map")
            where = f"srs.{name}"
            return PhaseSettings(count(f"{name}_trials", trials), SRSSettings(
                sigma=num(d, "sigma", where, 0.0, 1e3, sigma),
                sigma_min=num(d, "sigma_min", where, 0.0, 1e3, 0.01),
                gamma=num(d, "gamma", where, 0.0, 1.0, gamma), alpha=alpha, beta=beta))

        opt = p.get("optimizer", "srs")
        if opt not in OPTIMIZERS:
            raise ConfigError(f"optimizer: expected one of {sorted(OPTIMIZERS)}, got {opt!r}")
        return cls(
            payload_start=num(s, "payload_start", "schedule", 0.0, 100.0, 0.0),
            payload_step=num(s, "payload_step", "schedule", 1e-3, 100.0, 0.25),
            max_payload=num(s, "max_payload", "schedule", 0.0, 100.0, 20.0),
            timing=phase(TIMING, 50, 0.10, 0.95),
            pd=phase(PD, 200, 0.05, 0.99),
            optimizer=opt,
        )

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
    def __init__(self, schedule: ShapingSchedule, program: MotorProgram, seed: int, run: int = 0,
                 failure_cost: float = 500.0) -> None:
        self.schedule = schedule
        self.run = run
        self.rng = np.random.default_rng(seed)
        self.best_program = program
        self.failure_cost = failure_cost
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
