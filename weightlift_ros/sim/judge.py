"""Judging a trial (SPEC §2): the goal region, the effort cost and the failure reasons.

:class:`TrialJudge` is the one judgement of a trial. It consumes the measured stream, sample by
sample - (stamp, q, qd, applied torque since the previous sample) plus the driver's events - and
is used live by the in-process trial and by the ROS learner, and afterwards on recorded bags.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray, seconds
from weightlift_ros.model.world import Task

GOAL = "goal"
TIMEOUT = "timeout"


@leaf
def in_goal(task: FloatArray, q: FloatArray, qd: FloatArray) -> bool:
    """Every |q_j - goal_j| <= position tolerance and every |qd_j| <= velocity tolerance."""
    tp = task[3]
    tv = task[4]
    return (abs(q[0] - task[0]) <= tp and abs(q[1] - task[1]) <= tp and abs(q[2] - task[2]) <= tp
            and abs(qd[0]) <= tv and abs(qd[1]) <= tv and abs(qd[2]) <= tv)


@leaf
def effort_increment(tau: FloatArray, dt: float) -> float:
    """The effort integrand sum_j |tau_j| times the sample interval (Nm*s)."""
    return (abs(tau[0]) + abs(tau[1]) + abs(tau[2])) * dt


@dataclass(frozen=True)
class TrialResult:
    outcome: str            # "goal", "timeout", "joint_limit" or "contact:<what>"
    cost: float             # integrated effort on success, the failure cost otherwise (Nm*s)
    duration: float         # s from the trial start to the deciding sample
    effort: float           # integrated effort up to the deciding sample, also on failure
    steps: int              # samples after the start

    @property
    def success(self) -> bool:
        return self.outcome == GOAL

    def as_dict(self) -> dict[str, Any]:
        return {"outcome": self.outcome, "cost": self.cost, "duration": self.duration,
                "effort": self.effort, "steps": self.steps}


class TrialJudge:
    """Incremental judgement of one trial that started at ``t0_ns``, from its samples and the
    driver's events: an event counts at the first sample stamped at or after it (and at or after
    t0), whenever it arrives before that sample is fed."""

    def __init__(self, task: Task, t0_ns: int) -> None:
        self._task = task
        self._packed = task.packed()
        self.t0_ns = t0_ns
        self._last_ns: int | None = None
        self._effort = 0.0
        self._steps = 0
        self._events: list[tuple[int, str]] = []
        self.result: TrialResult | None = None

    @property
    def done(self) -> bool:
        return self.result is not None

    def _finish(self, outcome: str, stamp_ns: int) -> TrialResult:
        cost = self._effort if outcome == GOAL else self._task.failure_cost
        self.result = TrialResult(outcome, cost, seconds(stamp_ns - self.t0_ns), self._effort,
                                  self._steps)
        return self.result

    def add_event(self, stamp_ns: int, name: str) -> None:
        """A driver event (``joint_limit``, ``contact:<what>``) stamped ``stamp_ns``."""
        bisect.insort(self._events, (stamp_ns, name))

    def _event_at(self, stamp_ns: int) -> str | None:
        """The earliest pending event at or before this sample (and at or after t0); consumes
        every pending event up to the sample."""
        n = bisect.bisect_right(self._events, (stamp_ns, "\uffff"))
        due, self._events = self._events[:n], self._events[n:]
        return next((name for s, name in due if s >= self.t0_ns), None)

    def update(self, stamp_ns: int, q: FloatArray, qd: FloatArray, effort: FloatArray,
               event: str | None = None) -> TrialResult | None:
        """Feed one sample; ``effort`` is the torque applied since the previous sample; ``event``
        an event of this very sample (:meth:`add_event` at its stamp). Returns the result once
        the trial is decided (and keeps returning it)."""
        if event is not None:
            self.add_event(stamp_ns, event)
        if self.result is not None or stamp_ns < self.t0_ns:
            return self.result
        if self._last_ns is not None:
            self._effort += effort_increment(effort, seconds(stamp_ns - self._last_ns))
            self._steps += 1
        self._last_ns = stamp_ns
        name = self._event_at(stamp_ns) if self._events else None
        if name is not None:
            return self._finish(name, stamp_ns)
        if in_goal(self._packed, q, qd):
            return self._finish(GOAL, stamp_ns)
        if stamp_ns - self.t0_ns >= self._task.max_duration_ns:
            return self._finish(TIMEOUT, stamp_ns)
        return None


def judge_stream(task: Task, t0_ns: int, stamps_ns: list[int] | np.ndarray, q: FloatArray,
                 qd: FloatArray, effort: FloatArray,
                 events: list[tuple[int, str]] | None = None) -> TrialResult | None:
    """Judge a recorded stream: arrays of shape (n,), (n,3), (n,3), (n,3) and the driver's events
    as (stamp_ns, name), with :class:`TrialJudge`'s rule."""
    judge = TrialJudge(task, t0_ns)
    for stamp, name in events or []:
        judge.add_event(stamp, name)
    for i in range(len(stamps_ns)):
        r = judge.update(int(stamps_ns[i]), q[i], qd[i], effort[i])
        if r is not None:
            return r
    return judge.result
