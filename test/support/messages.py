"""Synthetic trial messages, serialized as the graph's nodes serialize them: a lockstep trial's
messages built from the in-process trial, and a bag's custom data - for the bag, replay, view and
scene tests."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import contract, typestore
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialResult

WORLD = World.load()
DT = WORLD.arm.dt_ns
T0 = 7_000_000_000      # a trial that does not start at 0 ns


def time_msg(ns: int) -> Any:
    return typestore.typestore().types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns: int) -> Any:
    return typestore.typestore().types["std_msgs/msg/Header"](stamp=time_msg(ns), frame_id="")


def joint_state(ns: int, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> bytes:
    T = typestore.typestore().types
    m = T["sensor_msgs/msg/JointState"](header=header(ns), name=list(WORLD.arm.joint_names),
                                        position=np.asarray(q, dtype=np.float64),
                                        velocity=np.asarray(qd, dtype=np.float64),
                                        effort=np.asarray(tau, dtype=np.float64))
    return typestore.encode("sensor_msgs/msg/JointState", m)


def command(tau: np.ndarray) -> bytes:
    T = typestore.typestore().types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return typestore.encode("std_msgs/msg/Float64MultiArray", T["std_msgs/msg/Float64MultiArray"](
        layout=layout, data=np.asarray(tau, dtype=np.float64)))


def key_values(d: dict[str, str]) -> list[Any]:
    KV = typestore.typestore().types["diagnostic_msgs/msg/KeyValue"]
    return [KV(key=k, value=v) for k, v in d.items()]


def event_array(ns: int, event: str) -> bytes:
    T = typestore.typestore().types
    st = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=2, name="arm_simulator: driver", message=f"protective stop: {event}",
        hardware_id="", values=key_values({"event": event, "stamp_ns": str(ns)}))
    return typestore.encode("diagnostic_msgs/msg/DiagnosticArray",
                      T["diagnostic_msgs/msg/DiagnosticArray"](header=header(ns), status=[st]))


def record_of(program: MotorProgram, payload: float, r: TrialResult, cost: float) -> TrialRecord:
    """The learner's record of trial 0 (a timing phase's initial point) with ``cost``."""
    return TrialRecord.of(0, 0, payload, "timing", 0, 0.1, replace(r, cost=cost), cost,
                          program.timing_vector(), program)


def trial_record(record: TrialRecord) -> bytes:
    T = typestore.typestore().types
    return typestore.encode("diagnostic_msgs/msg/DiagnosticStatus", T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=0, name=record.status_name(), message=record.status_message(), hardware_id="",
        values=key_values(record.key_values())))


Messages = list[tuple[str, int, bytes]]


def synthetic_messages(program: MotorProgram, payload: float, resend_first: int = 3,
                       record_cost: float | None = None) -> tuple[Messages, TrialResult, Any]:
    """The messages a lockstep trial of ``program`` would leave, built from the in-process trial:
    sample 0 re-sent a few times (as the lockstep driver does until it is answered), one command
    per sample, the driver's event if the trial ended in one, t = 0 and the learner's record."""
    trial = run_trial(WORLD, program, payload, record=True)
    r, tr = trial.result, trial.trajectory
    assert tr is not None
    msgs: list[tuple[str, int, bytes]] = []
    n = len(tr.t)
    for _ in range(resend_first):
        msgs.append((contract.JOINT_STATES, T0, joint_state(T0, tr.q[0], tr.qd[0], tr.tau[0])))
    msgs.append((contract.TRIAL_START, T0, typestore.encode("std_msgs/msg/Header", header(T0))))
    for k in range(n):
        s = T0 + k * DT
        if k > 0:
            msgs.append((contract.JOINT_STATES, s, joint_state(s, tr.q[k], tr.qd[k], tr.tau[k])))
        if k + 1 < n:
            msgs.append((contract.COMMANDS, s, command(program.command(k * DT * 1e-9, tr.q[k], tr.qd[k]))))
    if r.outcome not in ("goal", "timeout"):
        s = T0 + r.steps * DT
        msgs.append((contract.DIAGNOSTICS, s, event_array(s, r.outcome)))
    cost = r.cost if record_cost is None else record_cost
    msgs.append((contract.TRIALS, T0 + (n - 1) * DT, trial_record(record_of(program, payload, r, cost))))
    return msgs, r, tr


CUSTOM = {"weightlift_ros.run": "0", "weightlift_ros.trial": "0", "weightlift_ros.payload": "0.5",
          "weightlift_ros.mode": '"lockstep"', "weightlift_ros.not_before_ns": str(T0),
          "weightlift_ros.noise_q_std": "0.0", "weightlift_ros.noise_qd_std": "0.0",
          "weightlift_ros.noise_seed": "0"}

