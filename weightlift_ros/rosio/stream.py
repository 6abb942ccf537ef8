"""The judged view of a trial's messages (:class:`TrialStream`): samples from ``/joint_states``,
events from ``/diagnostics``, t = 0 from ``/motor_program/trial_start`` - read live by the learner
and afterwards from a bag by ``weightlift evaluate``; both then judge with
:func:`weightlift_ros.sim.judge.judge_stream`."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import Task
from weightlift_ros.rosio.bag_reader import Bag, RawMessage
from weightlift_ros.rosio.cdr import JointStateReader, read_header_stamp
from weightlift_ros.rosio.contract import (
    DIAGNOSTICS,
    JOINT_STATES,
    JUDGED,
    TOPICS,
    TRIAL_START,
    TRIALS,
    BagInfo,
    events_in,
)
from weightlift_ros.rosio.errors import BagError, CdrError
from weightlift_ros.rosio.typestore import decode, stamp_ns
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialJudge, TrialResult, judge_stream


@dataclass
class TrialStream:
    """A trial's samples, events and start, read from its messages in arrival (file) order.

    A sample is a ``/joint_states`` message stamped at or after ``not_before_ns`` (the driver's
    first sample after its reset) and later than every earlier sample: the lockstep driver re-sends
    sample 0 until it is answered, and a re-sent sample is not a new one. t0 is the stamp of the
    first ``/motor_program/trial_start`` at or after ``not_before_ns``. With a ``task`` the stream
    is also judged as it arrives (``live``, by :class:`~weightlift_ros.sim.judge.TrialJudge`); the
    final judgement (:meth:`judge`) reads the whole stream, events that came late included.

    ``joint_names``: the joints in the order the judge wants them, from a sample that may list
    them in any order; None (the default) takes each sample's own order. A sample must carry 3
    positions, velocities and efforts (:class:`BagError` otherwise).
    """

    not_before_ns: int = 0
    dt_ns: int | None = None
    task: Task | None = None
    t0_ns: int | None = None
    stamps: list[int] = field(default_factory=list)
    q: list[FloatArray] = field(default_factory=list)
    qd: list[FloatArray] = field(default_factory=list)
    effort: list[FloatArray] = field(default_factory=list)
    events: list[tuple[int, str]] = field(default_factory=list)
    duplicates: int = 0
    stale: int = 0
    gaps: int = 0
    record: TrialRecord | None = None
    live: TrialResult | None = None
    joint_names: tuple[str, ...] | None = None
    _judge: TrialJudge | None = None
    _judged: int = 0            # samples fed to the live judge
    _reader: JointStateReader = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._reader = JointStateReader(self.joint_names, require_effort=True)

    def add(self, topic: str, data: bytes | memoryview) -> int:
        """Take one message; returns 1 if it was a new sample, else 0."""
        if topic == JOINT_STATES:
            b = bytes(data)
            try:
                s, q, qd, effort = self._reader.sample(b)
            except CdrError as e:
                at = f" at {read_header_stamp(b)} ns" if len(b) >= 12 else ""
                raise BagError(f"{JOINT_STATES}{at}: {e}") from None
            if s < self.not_before_ns:
                self.stale += 1         # a straggler from before the driver's reset
                return 0
            if self.stamps and s <= self.stamps[-1]:
                self.duplicates += 1
                return 0
            if self.stamps and self.dt_ns is not None and s - self.stamps[-1] > self.dt_ns:
                self.gaps += 1
            self.stamps.append(s)
            self.q.append(q)
            self.qd.append(qd)
            self.effort.append(effort)
            self._feed()
            return 1
        if topic == DIAGNOSTICS:
            new = events_in(decode(TOPICS[DIAGNOSTICS].msgtype, data).status)
            self.events.extend(new)
            if self._judge is not None:
                for stamp, name in new:
                    self._judge.add_event(stamp, name)
        elif topic == TRIAL_START:
            s = stamp_ns(decode(TOPICS[TRIAL_START].msgtype, data).stamp)
            if self.t0_ns is None and s >= self.not_before_ns:
                self.t0_ns = s
                if self.task is not None:
                    self._judge = TrialJudge(self.task, s)
                    for stamp, name in self.events:
                        self._judge.add_event(stamp, name)
                    self._feed()
        elif topic == TRIALS:
            status = decode(TOPICS[TRIALS].msgtype, data)
            self.record = TrialRecord.from_key_values({v.key: v.value for v in status.values})
        return 0

    def _feed(self) -> None:
        j = self._judge
        if j is None or self.live is not None:
            return
        while self._judged < len(self.stamps):
            i = self._judged
            self._judged += 1
            r = j.update(self.stamps[i], self.q[i], self.qd[i], self.effort[i])
            if r is not None:
                self.live = r
                return

    def missing_samples(self, until_ns: int | None = None) -> int:
        """Samples missing between t0 and ``until_ns`` (default: the last sample) on the driver's
        dt grid - samples the transport lost."""
        if self.t0_ns is None or self.dt_ns is None or not self.stamps:
            return 0
        st = np.array(self.stamps, dtype=np.int64)
        st = st[(st >= self.t0_ns) & (st <= (until_ns if until_ns is not None else st[-1]))]
        if len(st) < 2:
            return 0
        return int(np.sum(np.diff(st) // self.dt_ns - 1))

    def arrays(self) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray]:
        n = len(self.stamps)
        def stack(rows: list[FloatArray]) -> FloatArray:
            return np.array(rows, dtype=np.float64).reshape(n, 3)
        return (np.array(self.stamps, dtype=np.int64), stack(self.q), stack(self.qd),
                stack(self.effort))

    def judge(self, task: Task) -> TrialResult | None:
        """The trial's judgement (None while undecided: the stream ends before the goal, an
        event or the time limit)."""
        if self.t0_ns is None:
            raise BagError("no /motor_program/trial_start: the trial's t = 0 is unknown")
        stamps, q, qd, effort = self.arrays()
        return judge_stream(task, self.t0_ns, stamps, q, qd, effort, self.events)

    @classmethod
    def from_messages(cls, messages: Iterator[RawMessage] | Sequence[RawMessage],
                      not_before_ns: int = 0) -> TrialStream:
        ts = cls(not_before_ns=not_before_ns)
        for m in messages:
            ts.add(m.topic, m.data)
        return ts


def evaluate_bag(path: str | os.PathLike[str], task: Task) -> dict[str, Any]:
    """Judge a trial bag from its own streams and set the result beside the record it carries."""
    bag = Bag.open(path)
    missing = [t for t in JUDGED if t not in bag.topics]
    if missing:
        raise BagError(f"{bag.path}: cannot judge without {', '.join(missing)} (not recorded)")
    info = BagInfo.from_custom_data(bag.custom_data)
    stream = TrialStream.from_messages(bag.messages((*JUDGED, TRIALS)), info.not_before_ns or 0)
    result = stream.judge(task)
    if result is None:
        raise BagError(f"{bag.path}: the recorded stream ends before the trial was decided")
    out: dict[str, Any] = {"bag": str(bag.path), **result.as_dict(), "samples": len(stream.stamps),
                           "t0_ns": stream.t0_ns}
    for key in ("run", "trial", "payload"):
        if getattr(info, key) is not None:
            out[key] = getattr(info, key)
    if stream.record is not None:
        out["recorded"] = {"outcome": stream.record.outcome, "cost": stream.record.cost}
    return out


def agrees(a: dict[str, Any], b: dict[str, Any], tol: float = 1e-9) -> bool:
    """Same outcome and cost within ``tol``."""
    return bool(a.get("outcome") == b.get("outcome")
                and abs(float(a["cost"]) - float(b["cost"])) <= tol)
