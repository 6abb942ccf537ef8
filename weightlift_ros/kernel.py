"""The whole trial as one compiled loop: dynamics, motor program, saturation, contacts, goal test
and cost. It calls the very formulas that :func:`weightlift_ros.trial.run_trial` and the ROS nodes
call, in the same order, so both give the same outcome and cost (the tests pin this to 1e-9;
in practice they agree bit for bit)."""

from __future__ import annotations

import numpy as np

from .dynamics import step_inplace
from .geometry import step_event
from .jit import njit
from .model import EVENT_NONE, P_TAU_MAX, FloatArray, World, event_name, seconds
from .motor_program import MotorProgram, pd_torque
from .noise import NoiseStream, SensorNoise
from .plant import saturate
from .task import GOAL, TIMEOUT, TrialResult, effort_increment, in_goal

OUTCOME_GOAL = -1
OUTCOME_TIMEOUT = -2
_EMPTY_NOISE = np.zeros((0, 6))
_EMPTY_REC = np.zeros((0, 10))


@njit
def trial_kernel(model: FloatArray, integrator: int, dt_ns: int, task: FloatArray,
                 max_duration_ns: int, arena: FloatArray, start: FloatArray,
                 targets: FloatArray, gains: FloatArray, switch_times: FloatArray,
                 final_target: FloatArray, kp: float, kv: float, tau_max: float,
                 payload: float, noise: FloatArray, rec: FloatArray) -> tuple[int, float, int]:
    """Returns (outcome, effort, steps): outcome OUTCOME_GOAL, OUTCOME_TIMEOUT or an event code.
    ``noise`` is (0, 6) or one row per sample; ``rec`` is (0, 10) or receives per sample
    (t, q, qd, tau applied) and must have a row per possible sample."""
    q = start.copy()
    qd = np.zeros(3)
    qp = np.zeros(3)
    qm = np.zeros(3)
    qdm = np.zeros(3)
    cmd = np.zeros(3)
    applied = np.zeros(3)
    scratch = np.zeros(3)
    torque_limit = model[P_TAU_MAX]
    dt = seconds(dt_ns)
    use_noise = noise.shape[0] > 0
    record = rec.shape[0] > 0
    effort = 0.0
    k = 0
    for j in range(3):
        qm[j] = q[j] + noise[0, j] if use_noise else q[j]
        qdm[j] = qd[j] + noise[0, 3 + j] if use_noise else qd[j]
    if record:
        rec[0, 0] = 0.0
        for j in range(3):
            rec[0, 1 + j] = qm[j]
            rec[0, 4 + j] = qdm[j]
            rec[0, 7 + j] = 0.0
    if in_goal(task, qm, qdm):
        return OUTCOME_GOAL, effort, 0
    while True:
        pd_torque(seconds(k * dt_ns), qm, qdm, targets, gains, switch_times, final_target,
                  kp, kv, tau_max, cmd)
        saturate(cmd, torque_limit, applied)
        qp[0] = q[0]
        qp[1] = q[1]
        qp[2] = q[2]
        step_inplace(model, integrator, dt, q, qd, applied, payload)
        k += 1
        code = step_event(model, arena, qp, q, scratch)
        for j in range(3):
            qm[j] = q[j] + noise[k, j] if use_noise else q[j]
            qdm[j] = qd[j] + noise[k, 3 + j] if use_noise else qd[j]
        effort += effort_increment(applied, seconds(dt_ns))
        if record:
            rec[k, 0] = seconds(k * dt_ns)
            for j in range(3):
                rec[k, 1 + j] = qm[j]
                rec[k, 4 + j] = qdm[j]
                rec[k, 7 + j] = applied[j]
        if code != EVENT_NONE:
            return code, effort, k
        if in_goal(task, qm, qdm):
            return OUTCOME_GOAL, effort, k
        if k * dt_ns >= max_duration_ns:
            return OUTCOME_TIMEOUT, effort, k


class Kernel:
    """Compiled trials for one world: ``evaluate(program, payload)`` -> TrialResult."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._model = world.arm.packed()
        self._task = world.task.packed()
        self._arena = world.arena.packed()
        self._start = np.array(world.task.start, dtype=np.float64)
        self.max_steps = world.task.max_duration_ns // world.arm.dt_ns + 1

    def evaluate(self, program: MotorProgram, payload: float, noise: SensorNoise | None = None,
                 record: bool = False) -> tuple[TrialResult, FloatArray | None]:
        w = self.world
        table = _EMPTY_NOISE
        if noise is not None and noise.enabled:
            table = NoiseStream(noise).table(self.max_steps + 1)
        rec = np.zeros((self.max_steps + 1, 10)) if record else _EMPTY_REC
        code, effort, steps = trial_kernel(
            self._model, w.arm.integrator_code, w.arm.dt_ns, self._task, w.task.max_duration_ns,
            self._arena, self._start, program.targets, program.gains, program.switch_times,
            program.final_target, program.kp, program.kv, program.torque_limit, float(payload),
            table, rec)
        if code == OUTCOME_GOAL:
            outcome = GOAL
        elif code == OUTCOME_TIMEOUT:
            outcome = TIMEOUT
        else:
            outcome = event_name(code, w.arena.names)
        cost = effort if outcome == GOAL else w.task.failure_cost
        result = TrialResult(outcome, cost, seconds(steps * w.arm.dt_ns), effort, steps)
        return result, (rec[: steps + 1] if record else None)
