"""The record of one finished trial (docs/output.md): one typed object from the shaping schedule
to ``trials.jsonl``, ``/learner/trials`` and back, with one encoder/decoder pair.

:meth:`TrialRecord.to_json` is the ``trials.jsonl`` line (key order as written since the first
release); :meth:`TrialRecord.key_values` is the same record as the string key/values of a
``diagnostic_msgs/DiagnosticStatus`` (strings as they are, every other value as JSON - floats are
``repr``-exact); both decode back to an equal record.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from weightlift_ros.policy.coupling import coupling
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.errors import RecordError
from weightlift_ros.sim.judge import TrialResult

# The motor program's fields as the status lists them, flat beside the record's own (docs/bags.md).
_PROGRAM_KEYS = ("via_points", "goal", "gains", "switch_times", "final_target", "kp", "kv",
                 "torque_limit")


_GRAPH_FIELDS = ("t0_ns", "samples", "lost_messages", "noise_seed", "mode", "wall_time")


@dataclass(frozen=True)
class TrialRecord:
    run: int
    trial: int                  # 0-based, over the whole run
    payload: float              # kg
    phase: str                  # "timing" | "pd"
    phase_trial: int            # 0 is the phase's initial point
    sigma: float                # the search size this test point was drawn with
    outcome: str
    cost: float
    duration: float
    effort: float
    steps: int
    best_cost: float            # the phase's y_best after this trial
    coupling: float             # C of this trial's program (Eq. 2-3)
    x: list[float]              # the test point
    program: dict[str, Any]     # the whole program, as a policy file
    # Trials over the ROS graph only (absent in-process):
    t0_ns: int | None = None            # the stamp of the trial's t = 0 sample
    samples: int | None = None          # samples recorded from t = 0 on
    lost_messages: int | None = None    # messages the transport lost in this trial
    noise_seed: int | None = None       # the driver's noise seed for this trial
    mode: str | None = None             # the driver's mode
    wall_time: float | None = None      # s this trial took

    @classmethod
    def of(cls, run: int, trial: int, payload: float, phase: str, phase_trial: int, sigma: float,
           result: TrialResult, best_cost: float, x: Any, program: MotorProgram) -> TrialRecord:
        return cls(run=run, trial=trial, payload=payload, phase=phase, phase_trial=phase_trial,
                   sigma=sigma, outcome=result.outcome, cost=result.cost,
                   duration=result.duration, effort=result.effort, steps=result.steps,
                   best_cost=best_cost, coupling=coupling(program.gains),
                   x=[float(v) for v in x], program=program.to_json())

    @property
    def result(self) -> TrialResult:
        return TrialResult(self.outcome, self.cost, self.duration, self.effort, self.steps)

    @property
    def success(self) -> bool:
        return self.result.success

    def motor_program(self) -> MotorProgram:
        return MotorProgram.from_json(self.program)

    def with_graph(self, **values: Any) -> TrialRecord:
        """This record with the fields of a trial over the graph filled in."""
        return replace(self, **values)

    # --- trials.jsonl ---------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The ``trials.jsonl`` object; the graph-only fields only for a trial over the graph."""
        over_graph = any(getattr(self, f) is not None for f in _GRAPH_FIELDS)
        return {f.name: getattr(self, f.name) for f in fields(self)
                if over_graph or f.name not in _GRAPH_FIELDS}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> TrialRecord:
        names = {f.name for f in fields(cls)}
        missing = [f.name for f in fields(cls) if f.name not in _GRAPH_FIELDS and f.name not in d]
        if missing:
            raise RecordError(f"trial record: missing {', '.join(missing)}")
        return cls(**{k: v for k, v in d.items() if k in names})

    # --- /learner/trials key/values -------------------------------------------------------
    def key_values(self) -> dict[str, str]:
        """The record as DiagnosticStatus key/values: the record's fields, the program's fields
        flat beside them (``program`` itself is not repeated)."""
        d = self.to_json()
        prog = d.pop("program")
        d.update({k: prog[k] for k in _PROGRAM_KEYS})
        return {k: v if isinstance(v, str) else json.dumps(v) for k, v in d.items()}

    @classmethod
    def from_key_values(cls, kv: Mapping[str, str]) -> TrialRecord:
        d: dict[str, Any] = {}
        text_fields = {f.name for f in fields(cls) if f.type in ("str", "str | None")}
        for k, v in kv.items():
            if k in text_fields:
                d[k] = v
                continue
            try:
                d[k] = json.loads(v)
            except ValueError:
                raise RecordError(f"trial record: {k} is not a JSON value: {v!r}") from None
        d["program"] = {k: d.pop(k) for k in _PROGRAM_KEYS if k in d}
        return cls.from_json(d)

    def status_name(self) -> str:
        return f"learner: run {self.run} trial {self.trial}"

    def status_message(self) -> str:
        return f"{self.outcome}, cost {self.cost:.6f}"

