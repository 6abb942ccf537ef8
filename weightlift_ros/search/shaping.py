"""Shaping (paper §3.2, SPEC §4): the payload schedule, its two learning phases and ending rules,
as an ask/tell loop over whole trials.

:class:`ShapingRun` asks for trials (:class:`TrialRequest`) and is told their results; what
evaluates a trial - the compiled kernel, the in-process step loop, or the ROS graph - is the
caller's business. Replaying recorded results through ``tell`` reproduces the run's state
exactly, which is how every runner resumes after a crash.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.optimizer import OPTIMIZERS, Optimizer
from weightlift_ros.search.schedule import PD, TIMING, ShapingSchedule
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialResult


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

    def tell(self, req: TrialRequest, result: TrialResult) -> TrialRecord:
        if req is not self._pending:
            raise RuntimeError("shaping: tell() must answer the last ask()")
        self._pending = None
        self._opt.tell(req.x, result.cost)
        record = TrialRecord.of(req.run, req.trial, req.payload, req.phase, req.phase_trial,
                                req.sigma, result, self._opt.y_best, req.x, req.program)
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

    def replay(self, records: list[TrialRecord]) -> None:
        """Re-tell recorded trials (resume). Each recorded point must be the one asked now."""
        for rec in records:
            req = self.ask()
            if req is None or rec.trial != req.trial or not np.allclose(
                    np.asarray(rec.x), req.x, rtol=0, atol=1e-12):
                raise RuntimeError(f"resume: trial {rec.trial} in the record does not match "
                                   f"the schedule replayed with this seed")
            self.tell(req, rec.result)

    def summary(self) -> dict[str, Any]:
        return {"run": self.run, "trials": self.trial, "max_payload": self.max_payload,
                "finished": self.finished, "end_reason": self.end_reason,
                "best_cost": self._opt.y_best, "payload": self.payload,
                "best_program": self.best_program.to_json()}
