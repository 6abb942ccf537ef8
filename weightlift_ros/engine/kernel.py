"""The whole trial as one compiled loop: dynamics, motor program, saturation, contacts, goal test
and cost.

The kernel shares code with the core - it has no formula of its own. Each step calls the very
numba functions that :func:`weightlift_ros.engine.trial.run_trial` (through Plant.apply, MotorProgram.command
and TrialJudge) and the ROS simulator call, in the same order: motor_program.pd_torque,
plant.saturate, dynamics.step_sc, geometry.step_event_sc, task.effort_increment and
task.in_goal. The only difference is bookkeeping: ``step_inplace``/``step_event`` compute a
configuration's sin/cos themselves (geometry.link_sincos), while the kernel computes them once per
configuration and passes them to both - the same numbers either way. test/test_kernel.py proves
the equality (outcome, steps, cost and effort to 1e-9; in fact bit for bit), also with sensor
noise and against the pure-Python path (NUMBA_DISABLE_JIT=1). docs/performance.md has the speed.
"""

from __future__ import annotations

import numpy as np

from weightlift_ros.jit import njit
from weightlift_ros.model.units import FloatArray, seconds
from weightlift_ros.model.world import P_TAU_MAX, World
from weightlift_ros.policy.motor_program import MotorProgram, pd_torque
from weightlift_ros.sim.dynamics import step_sc
from weightlift_ros.sim.events import EVENT_NONE, event_name
from weightlift_ros.sim.geometry import link_sincos, step_event_sc, sweep_resolution
from weightlift_ros.sim.judge import GOAL, TIMEOUT, TrialResult, effort_increment, in_goal
from weightlift_ros.sim.noise import NoiseStream, SensorNoise
from weightlift_ros.sim.plant import saturate

OUTCOME_GOAL = -1
OUTCOME_TIMEOUT = -2
OUTCOME_MORE_NOISE = -3     # the noise rows ran out: extend the table and call again to resume
_EMPTY_NOISE = np.zeros((0, 6))
_EMPTY_REC = np.zeros((0, 10))
NOISE_ROWS = 512            # noise rows drawn per extension of a trial's table


@njit
def trial_kernel(model: FloatArray, integrator: int, dt_ns: int, task: FloatArray,
                 max_duration_ns: int, arena: FloatArray, start: FloatArray,
                 targets: FloatArray, gains: FloatArray, switch_times: FloatArray,
                 final_target: FloatArray, kp: float, kv: float, tau_max: float,
                 payload: float, noise: FloatArray, rec: FloatArray,
                 state: FloatArray) -> tuple[int, float, int]:
    """Returns (outcome, effort, steps): outcome OUTCOME_GOAL, OUTCOME_TIMEOUT or an event code.

    ``dt_ns`` is the step: the arm's dt divided by ``arm.substeps`` (Kernel passes it).

    ``noise`` is (0, 6) (no sensor noise) or the first rows of the trial's noise stream, one per
    sample; when a step needs a row beyond them the kernel saves its state and returns
    OUTCOME_MORE_NOISE, and a call with a longer table (same ``rec`` and ``state``) resumes
    exactly where it stopped - so a noisy trial draws only the noise it uses. ``state`` (8,) is
    (k, effort, q, qd) with k = -1 for a fresh trial. ``rec`` is (0, 10) or receives per sample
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
    last_row = noise.shape[0] - 1 if use_noise else 1 << 62
    record = rec.shape[0] > 0
    effort = 0.0
    k = 0
    if state[0] >= 0.0:
        k = int(state[0])
        effort = state[1]
        for j in range(3):
            q[j] = state[2 + j]
            qd[j] = state[5 + j]
    for j in range(3):
        qm[j] = q[j] + noise[k, j] if use_noise else q[j]
        qdm[j] = qd[j] + noise[k, 3 + j] if use_noise else qd[j]
    if state[0] < 0.0:
        if record:
            rec[0, 0] = 0.0
            for j in range(3):
                rec[0, 1 + j] = qm[j]
                rec[0, 4 + j] = qdm[j]
                rec[0, 7 + j] = 0.0
        if in_goal(task, qm, qdm):
            return OUTCOME_GOAL, effort, 0
    res = sweep_resolution(arena)
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    while True:
        if k >= last_row:
            state[0] = k
            state[1] = effort
            for j in range(3):
                state[2 + j] = q[j]
                state[5 + j] = qd[j]
            return OUTCOME_MORE_NOISE, effort, k
        pd_torque(seconds(k * dt_ns), qm, qdm, targets, gains, switch_times, final_target,
                  kp, kv, tau_max, cmd)
        saturate(cmd, torque_limit, applied)
        qp[0] = q[0]
        qp[1] = q[1]
        qp[2] = q[2]
        # Plant.apply: step_inplace then step_event; here the new configuration's sin/cos are
        # computed once and serve both its contact test and the next step's dynamics
        step_sc(model, integrator, dt, q, qd, applied, payload, s1, c1, s2, c2, s3, c3)
        k += 1
        s1, c1, s2, c2, s3, c3 = link_sincos(q)
        code = step_event_sc(model, arena, res, qp, q, s1, c1, s2, c2, s3, c3, scratch)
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
        self.max_steps = world.task.max_duration_ns // world.arm.step_ns + 1

    def evaluate(self, program: MotorProgram, payload: float, noise: SensorNoise | None = None,
                 record: bool = False) -> tuple[TrialResult, FloatArray | None]:
        w = self.world
        stream = None
        if noise is not None and noise.enabled:
            stream = NoiseStream(noise, self.max_steps + 1)
        table = _EMPTY_NOISE
        rec = np.zeros((self.max_steps + 1, 10)) if record else _EMPTY_REC
        state = np.full(8, -1.0)
        while True:
            if stream is not None:
                table = stream.table(stream.rows + NOISE_ROWS)
            code, effort, steps = trial_kernel(
                self._model, w.arm.integrator_code, w.arm.step_ns, self._task,
                w.task.max_duration_ns, self._arena, self._start, program.targets, program.gains,
                program.switch_times, program.final_target, program.kp, program.kv,
                program.torque_limit, float(payload), table, rec, state)
            if code != OUTCOME_MORE_NOISE:
                break
        if code == OUTCOME_GOAL:
            outcome = GOAL
        elif code == OUTCOME_TIMEOUT:
            outcome = TIMEOUT
        else:
            outcome = event_name(code, w.arena.names)
        cost = effort if outcome == GOAL else w.task.failure_cost
        result = TrialResult(outcome, cost, seconds(steps * w.arm.step_ns), effort, steps)
        return result, (rec[: steps + 1] if record else None)
