"""The torque env in batch: ``num_envs`` trials stepped together by one compiled loop.

:func:`batch_step` is the loop body of the compiled trial kernel (engine/kernel.py) with the
action in place of the motor program: the same numba leaves in the same order - plant.saturate,
dynamics.step_sc, geometry.step_event_sc, judge.effort_increment, judge.in_goal - and the
judge's order of decisions (event, goal, time limit). No formula of its own; test/test_envs.py
checks every observation and reward against :class:`~weightlift_ros.envs.torque.TorqueEnv`
bit for bit, also with sensor noise.

Sub-env i reads its sensor noise from a table of rows drawn at its reset by the kernel's
:class:`~weightlift_ros.sim.noise.NoiseStream` (the very numbers the plant reads).
Autoreset is Gymnasium's default, next-step: the step after a sub-env's episode ended resets it
(its action is ignored, reward 0); with ``autoreset_mode=AutoresetMode.SAME_STEP`` (what skrl's
trainers expect) the step that ends an episode returns the next trial's first observation and
the final one in ``info["final_obs"]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from weightlift_ros.engine.kernel import OUTCOME_GOAL, OUTCOME_TIMEOUT
from weightlift_ros.envs.torque import (
    OBS_SIZE,
    action_space,
    check_frame_skip,
    check_payload,
    make_noise,
    make_world,
    noise_seed,
    observation_space,
)
from weightlift_ros.jit import njit
from weightlift_ros.model.units import FloatArray, seconds
from weightlift_ros.model.world import P_TAU_MAX, World
from weightlift_ros.sim.dynamics import step_sc
from weightlift_ros.sim.events import EVENT_NONE, event_name
from weightlift_ros.sim.geometry import link_sincos, step_event_sc, sweep_resolution
from weightlift_ros.sim.judge import GOAL, TIMEOUT, effort_increment, in_goal
from weightlift_ros.sim.noise import NoiseStream, SensorNoise
from weightlift_ros.sim.plant import saturate

RUNNING = 0             # outcome of a sub-env whose trial goes on (event codes start at 1)
NUM_ENVS_RANGE = (1, 4096)


@njit
def batch_step(model: FloatArray, integrator: int, dt_ns: int, task: FloatArray,
               max_duration_ns: int, arena: FloatArray, failure_cost: float, frame_skip: int,
               payload: FloatArray, action: FloatArray, q: FloatArray, qd: FloatArray,
               k: np.ndarray, effort: FloatArray, noise: FloatArray, active: np.ndarray,
               obs: FloatArray, reward: FloatArray, outcome: np.ndarray) -> None:
    """Advance every active sub-env by ``frame_skip`` plant steps (or until its trial is
    decided). ``noise`` is (n, rows, 6) or (n, 0, 6) for none. Writes obs (n, 8), reward (n,)
    and outcome (n,): RUNNING, OUTCOME_GOAL, OUTCOME_TIMEOUT or an event code."""
    n = q.shape[0]
    torque_limit = model[P_TAU_MAX]
    dt = seconds(dt_ns)
    use_noise = noise.shape[1] > 0
    res = sweep_resolution(arena)
    applied = np.zeros(3)
    qp = np.zeros(3)
    qm = np.zeros(3)
    qdm = np.zeros(3)
    scratch = np.zeros(3)
    for i in range(n):
        if not active[i]:
            continue
        qi = q[i]
        qdi = qd[i]
        r = 0.0
        code = RUNNING
        for _ in range(frame_skip):
            saturate(action[i], torque_limit, applied)
            qp[0] = qi[0]
            qp[1] = qi[1]
            qp[2] = qi[2]
            s1, c1, s2, c2, s3, c3 = link_sincos(qi)
            step_sc(model, integrator, dt, qi, qdi, applied, payload[i], s1, c1, s2, c2, s3, c3)
            k[i] += 1
            kk = k[i]
            s1, c1, s2, c2, s3, c3 = link_sincos(qi)
            event = step_event_sc(model, arena, res, qp, qi, s1, c1, s2, c2, s3, c3, scratch)
            for j in range(3):
                qm[j] = qi[j] + noise[i, kk, j] if use_noise else qi[j]
                qdm[j] = qdi[j] + noise[i, kk, 3 + j] if use_noise else qdi[j]
            inc = effort_increment(applied, dt)
            effort[i] += inc
            r -= inc
            if event != EVENT_NONE:
                code = event
            elif in_goal(task, qm, qdm):
                code = OUTCOME_GOAL
            elif kk * dt_ns >= max_duration_ns:
                code = OUTCOME_TIMEOUT
            if code != RUNNING:
                break
        if code != RUNNING and code != OUTCOME_GOAL:
            r -= failure_cost
        reward[i] = r
        outcome[i] = code
        for j in range(3):
            obs[i, j] = qm[j]
            obs[i, 3 + j] = qdm[j]
        obs[i, 6] = seconds(k[i] * dt_ns)
        obs[i, 7] = payload[i]


class TorqueVectorEnv(VectorEnv[Any, Any, Any]):
    """``gymnasium.make_vec("weightlift_ros/Torque-v0", num_envs=n,
    vectorization_mode="vector_entry_point", payload=0.0)``. reset(options=) takes ``payload``
    (one value or one per sub-env) and ``noise_seed`` (one per sub-env)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}  # noqa: RUF012 - gymnasium's

    def __init__(self, num_envs: int = 1, world: World | None = None, payload: float = 0.0,
                 noise: SensorNoise | tuple[float, float] | None = None, obstacles: bool = True,
                 arm: str = "arm.yaml", arena: str = "arena.yaml", frame_skip: int = 1,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        lo, hi = NUM_ENVS_RANGE
        if not (isinstance(num_envs, int) and lo <= num_envs <= hi):
            raise ValueError(f"num_envs: {num_envs} is outside the allowed range [{lo}, {hi}]")
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        mode = AutoresetMode(autoreset_mode)
        if mode not in modes:
            raise ValueError(f"autoreset_mode: {mode.value!r} is not one of "
                             f"{', '.join(m.value for m in modes)}")
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.world = make_world(world, arm, arena, obstacles)
        self.num_envs = num_envs
        self.noise = make_noise(noise)
        self.frame_skip = check_frame_skip(frame_skip)
        self.single_observation_space = observation_space(self.world)
        self.single_action_space = action_space(self.world)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        w = self.world
        self._model = w.arm.packed()
        self._task = w.task.packed()
        self._arena = w.arena.packed()
        self._start = np.array(w.task.start, dtype=np.float64)
        self._max_steps = w.task.max_duration_ns // w.arm.dt_ns + 1
        self.payload = np.full(num_envs, check_payload(payload))
        self._q = np.zeros((num_envs, 3))
        self._qd = np.zeros((num_envs, 3))
        self._k = np.zeros(num_envs, dtype=np.int64)
        self._effort = np.zeros(num_envs)
        rows = self._max_steps + 1 if self.noise is not None else 0
        self._noise = np.zeros((num_envs, rows, 6))
        self._obs = np.zeros((num_envs, OBS_SIZE))
        self._reward = np.zeros(num_envs)
        self._outcome = np.zeros(num_envs, dtype=np.int64)
        self._active = np.zeros(num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)
        self._action = np.zeros((num_envs, 3))

    def _reset_one(self, i: int, seed: int | None) -> None:
        self._q[i] = self._start
        self._qd[i] = 0.0
        self._k[i] = 0
        self._effort[i] = 0.0
        self._obs[i, :3] = self._q[i]
        self._obs[i, 3:6] = self._qd[i]
        if self.noise is not None:
            s = noise_seed(None, self.np_random) if seed is None else seed
            rows = self._noise.shape[1]
            self._noise[i] = NoiseStream(SensorNoise(self.noise.q_std, self.noise.qd_std, s),
                                         rows).table(rows)
            self._obs[i, :6] += self._noise[i, 0]
        self._obs[i, 6] = 0.0
        self._obs[i, 7] = self.payload[i]
        self._active[i] = True
        self._autoreset[i] = False

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[FloatArray, dict[str, Any]]:
        """``seed`` seeds the env's generator (the sub-envs' noise seeds are drawn from it
        unless ``options["noise_seed"]`` gives them)."""
        super().reset(seed=seed)
        if options is not None and "payload" in options:
            p = np.broadcast_to(np.asarray(options["payload"], dtype=np.float64), (self.num_envs,))
            self.payload = np.array([check_payload(x) for x in p])
        seeds: list[int | None] = [None] * self.num_envs
        if options is not None and "noise_seed" in options:
            seeds = [int(s) for s in options["noise_seed"]]
            if len(seeds) != self.num_envs:
                raise ValueError(f"noise_seed: expected {self.num_envs} seeds, got {len(seeds)}")
        for i in range(self.num_envs):
            self._reset_one(i, seeds[i])
        return self._obs.copy(), {}

    def step(self, actions: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray,
                                                 dict[str, Any]]:
        self._action[:] = actions
        restart = np.flatnonzero(self._autoreset)
        self._active[restart] = False
        w = self.world
        batch_step(self._model, w.arm.integrator_code, w.arm.dt_ns, self._task,
                   w.task.max_duration_ns, self._arena, w.task.failure_cost, self.frame_skip,
                   self.payload, self._action, self._q, self._qd, self._k, self._effort,
                   self._noise, self._active, self._obs, self._reward, self._outcome)
        stepped = self._active.copy()
        done = stepped & (self._outcome != RUNNING)
        truncated = done & (self._outcome == OUTCOME_TIMEOUT)
        terminated = done & ~truncated
        reward = np.where(stepped, self._reward, 0.0)
        info: dict[str, Any] = {}
        if done.any():
            info["outcome"] = np.array([self._name(int(c)) if d else "" for c, d in
                                        zip(self._outcome, done, strict=True)], dtype=object)
            info["_outcome"] = done.copy()
            info["effort"] = np.where(done, self._effort, 0.0)
            info["_effort"] = done.copy()
        for i in restart:
            self._reset_one(int(i), None)
        self._active[done] = False
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            if done.any():
                info["final_obs"] = np.where(done[:, None], self._obs, 0.0)
                info["_final_obs"] = done.copy()
            for i in np.flatnonzero(done):
                self._reset_one(int(i), None)
        else:
            self._autoreset[:] = done
        return self._obs.copy(), reward, terminated, truncated, info

    def _name(self, code: int) -> str:
        if code == OUTCOME_GOAL:
            return GOAL
        if code == OUTCOME_TIMEOUT:
            return TIMEOUT
        return event_name(code, self.world.arena.names)

