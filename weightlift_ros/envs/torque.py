"""The task at the torque level: one Gymnasium step = one plant step (1 ms) of the core's
:class:`~weightlift_ros.sim.plant.Plant`, judged by the core's
:class:`~weightlift_ros.sim.judge.TrialJudge` - the same objects, in the same order, as
:func:`weightlift_ros.engine.trial.run_trial`, so a policy driven through this env lives the very
trial the core would judge (test/test_envs.py checks it bit for bit).

- action: the three joint torques (Nm), Box(-limit, +limit); the plant saturates what lies
  outside, as the arm's driver does;
- observation: the measured q (rad), qd (rad/s), the trial time t (s) and the payload (kg);
- reward: -sum_j |tau_j| * dt per plant step (the judge's effort integrand of the applied torque),
  and on the deciding step of a failure additionally -failure_cost;
- terminated on the goal region or a failure event (joint limit, contact); truncated at the
  task's 5 s. The core's judge charges the failure cost for a timeout too, and so does the last
  step here: without it, applying no torque at all (return 0) would be the optimum.

The return is therefore -(effort + failure_cost if the trial failed); the judge's cost of a
failed trial is the failure cost alone. ``info`` of the deciding step holds the judge's
TrialResult as a dict under "trial".
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from weightlift_ros.model.units import PAYLOAD_RANGE, FloatArray, seconds
from weightlift_ros.model.world import World
from weightlift_ros.sim.judge import GOAL, TIMEOUT, TrialJudge, TrialResult, effort_increment
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

OBS_SIZE = 8            # q (3), qd (3), t, payload
FRAME_SKIP_RANGE = (1, 1000)


def make_world(world: World | None, arm: str, arena: str, obstacles: bool) -> World:
    return world if world is not None else World.load(arm, arena, obstacles=obstacles)


def check_payload(payload: float) -> float:
    lo, hi = PAYLOAD_RANGE
    p = float(payload)
    if not (np.isfinite(p) and lo <= p <= hi):
        raise ValueError(f"payload: {payload} is outside the allowed range [{lo:g}, {hi:g}] kg")
    return p


def make_noise(noise: SensorNoise | tuple[float, float] | None) -> SensorNoise | None:
    """``noise`` as (q_std, qd_std) or a SensorNoise; the seed comes from reset()."""
    if noise is None:
        return None
    n = noise if isinstance(noise, SensorNoise) else SensorNoise(float(noise[0]), float(noise[1]))
    return n.validate() if n.enabled else None


def check_frame_skip(frame_skip: int) -> int:
    lo, hi = FRAME_SKIP_RANGE
    if not (isinstance(frame_skip, int) and lo <= frame_skip <= hi):
        raise ValueError(f"frame_skip: {frame_skip} is outside the allowed range [{lo}, {hi}]")
    return frame_skip


def noise_seed(options: dict[str, Any] | None, rng: np.random.Generator) -> int:
    """The trial's noise seed: options["noise_seed"], else a draw from the env's generator (so
    reset(seed=s) fixes it)."""
    if options is not None and "noise_seed" in options:
        s = int(options["noise_seed"])
        if not 0 <= s < 2**63:
            raise ValueError(f"noise_seed: {s} is outside the allowed range [0, 2^63)")
        return s
    return int(rng.integers(0, 2**63 - 1))


def observation_space(world: World) -> spaces.Box:
    # measured values carry sensor noise and the payload its range: no tighter box holds them all
    lo = np.full(OBS_SIZE, -np.inf)
    hi = np.full(OBS_SIZE, np.inf)
    lo[6], hi[6] = 0.0, seconds(world.task.max_duration_ns)
    lo[7], hi[7] = PAYLOAD_RANGE
    return spaces.Box(lo, hi, dtype=np.float64)


def action_space(world: World) -> spaces.Box:
    limit = world.arm.torque_limit
    return spaces.Box(-limit, limit, shape=(3,), dtype=np.float64)


class TorqueEnv(gym.Env[Any, Any]):
    """``gymnasium.make("weightlift_ros/Torque-v0", payload=0.0, noise=None, obstacles=True)``.

    Options of reset(): ``payload`` (kg) for this and the following trials, ``noise_seed``.
    ``frame_skip`` > 1 holds each action for that many plant steps (one reward for them all); the
    default 1 is the core's trial exactly."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}  # noqa: RUF012 - gymnasium's own declaration

    def __init__(self, world: World | None = None, payload: float = 0.0,
                 noise: SensorNoise | tuple[float, float] | None = None, obstacles: bool = True,
                 arm: str = "arm.yaml", arena: str = "arena.yaml", frame_skip: int = 1,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of "
                             f"{self.metadata['render_modes']} or None")
        self.world = make_world(world, arm, arena, obstacles)
        self.payload = check_payload(payload)
        self.noise = make_noise(noise)
        self.frame_skip = check_frame_skip(frame_skip)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.world)
        self.action_space = action_space(self.world)
        self._dt_ns = self.world.arm.dt_ns
        self._dt = seconds(self._dt_ns)
        self._tau = np.zeros(3)
        self._plant: Plant | None = None
        self._judge: TrialJudge | None = None
        self._q = np.zeros(3)
        self._qd = np.zeros(3)
        self._renderer: Any = None

    # --- the trial -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None and "payload" in options:
            self.payload = check_payload(options["payload"])
        noise = None
        if self.noise is not None:
            noise = SensorNoise(self.noise.q_std, self.noise.qd_std, noise_seed(options, self.np_random))
        self._plant = Plant(self.world, self.payload, noise)
        self._judge = TrialJudge(self.world.task, 0)
        self._q, self._qd = self._plant.measured()
        # run_trial judges the start sample too; a task whose start is already decided has no
        # step to take
        decided = self._judge.update(0, self._q, self._qd, self._plant.applied)
        if decided is not None:
            raise ValueError(f"task.start: the trial is decided at its start ({decided.outcome})")
        return self._obs(), {}

    def step(self, action: FloatArray) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        plant, judge = self._plant, self._judge
        if plant is None or judge is None or judge.result is not None:
            raise RuntimeError("TorqueEnv.step: call reset() first (the trial is over or not started)")
        self._tau[:] = action
        reward = 0.0
        result: TrialResult | None = None
        for _ in range(self.frame_skip):
            event = plant.apply(self._tau)
            self._q, self._qd = plant.measured()
            reward -= effort_increment(plant.applied, self._dt)
            result = judge.update(plant.k * self._dt_ns, self._q, self._qd, plant.applied, event)
            if result is not None:
                break
        info: dict[str, Any] = {}
        terminated = truncated = False
        if result is not None:
            info["trial"] = result.as_dict()
            if result.outcome != GOAL:
                reward -= self.world.task.failure_cost
            truncated = result.outcome == TIMEOUT
            terminated = not truncated
        return self._obs(), reward, terminated, truncated, info

    def _obs(self) -> FloatArray:
        assert self._plant is not None
        t = seconds(self._plant.k * self._dt_ns)
        return np.concatenate([self._q, self._qd, [t, self.payload]])

    @property
    def result(self) -> TrialResult | None:
        """The judge's result once the trial is decided."""
        return None if self._judge is None else self._judge.result

    # --- drawing ---------------------------------------------------------------------------
    def render(self) -> Any:
        if self.render_mode is None:
            gym.logger.warn("TorqueEnv.render: no render_mode was given (use 'rgb_array')")
            return None
        if self._renderer is None:
            from weightlift_ros.envs.render import ArenaRenderer

            self._renderer = ArenaRenderer(self.world)
        q = self.world.task.start if self._plant is None else self._plant.q
        t = 0.0 if self._plant is None else seconds(self._plant.k * self._dt_ns)
        return self._renderer.draw(np.asarray(q, dtype=np.float64), t, self.payload)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
