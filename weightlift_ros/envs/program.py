"""The task at the motor-program level, the paper's search space: one Gymnasium step = one whole
trial, evaluated by the core's compiled :class:`~weightlift_ros.engine.kernel.Kernel` (the trial
the shaping runs use).

- action: the 26 parameters of the standard two-controller program, as the optimizers see them:
  the timing vector (t*_1, t*_2 in s) then the PD vector (theta*_1, theta*_2, W_1, W_2;
  :meth:`MotorProgram.timing_vector` / :meth:`MotorProgram.pd_vector`). With ``delta=True`` the
  action is added to the base program's parameters instead. Either way the program is clipped
  into :meth:`MotorProgram.bounds` (the box the optimizers search in);
- observation: the base program's 26 parameters and the payload (kg) - constant within an
  episode, so the env is a (contextual) bandit;
- reward: -cost of the trial (its effort on success, the failure cost otherwise); every episode
  is one step (terminated).

The base program is the imitation program of the world (as the shaping runs start from), or
``program=`` / reset(options={"program": MotorProgram}); ``payload`` likewise.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.envs.torque import check_payload, make_noise, make_world, noise_seed
from weightlift_ros.model.units import PAYLOAD_RANGE, FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.noise import SensorNoise

DELTA_SCALE = 1.0       # the delta box is this fraction of each parameter's search range


def program_vector(program: MotorProgram) -> FloatArray:
    """(timing vector, PD vector): the 26 parameters of the standard program."""
    return np.concatenate([program.timing_vector(), program.pd_vector()])


def program_bounds(program: MotorProgram) -> tuple[FloatArray, FloatArray]:
    tl, th = program.bounds("timing")
    pl, ph = program.bounds("pd")
    return np.concatenate([tl, pl]), np.concatenate([th, ph])


def with_vector(program: MotorProgram, x: FloatArray) -> MotorProgram:
    """``program`` with its parameters replaced by x (the layout of :func:`program_vector`)."""
    n = program.n_controllers
    return program.with_timing(x[:n]).with_pd(x[n:])


class MotorProgramEnv(gym.Env[Any, Any]):
    """``gymnasium.make("weightlift_ros/MotorProgram-v0", payload=0.0, delta=False)``."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's own declaration
    size = 0                            # the program's parameter count (26 for the standard one)
    base: MotorProgram
    base_vector: FloatArray
    bounds: tuple[FloatArray, FloatArray]

    def __init__(self, world: World | None = None, payload: float = 0.0,
                 program: MotorProgram | None = None, delta: bool = False,
                 noise: SensorNoise | tuple[float, float] | None = None, obstacles: bool = True,
                 arm: str = "arm.yaml", arena: str = "arena.yaml") -> None:
        self.world = make_world(world, arm, arena, obstacles)
        self.kernel = Kernel(self.world)
        self.payload = check_payload(payload)
        self.noise = make_noise(noise)
        self.delta = bool(delta)
        if program is None:
            from weightlift_ros.engine.imitation import imitation_program

            program = imitation_program(self.world)
        self._set_base(program)
        n = self.size
        lo, hi = self.bounds
        if self.delta:
            half = DELTA_SCALE * (hi - lo) / 2.0
            self.action_space = spaces.Box(-half, half, dtype=np.float64)
        else:
            self.action_space = spaces.Box(lo, hi, dtype=np.float64)
        obs_lo = np.concatenate([lo, [PAYLOAD_RANGE[0]]])
        obs_hi = np.concatenate([hi, [PAYLOAD_RANGE[1]]])
        self.observation_space = spaces.Box(obs_lo, obs_hi, shape=(n + 1,), dtype=np.float64)
        self._noise_seed = 0
        self._done = True

    def _set_base(self, program: MotorProgram) -> None:
        x = program_vector(program)
        if self.size and x.size != self.size:
            raise ValueError(f"program: expected {self.size} parameters "
                             f"({self.base.n_controllers} controllers), got {x.size}")
        self.base = program
        self.base_vector = x
        self.size = x.size
        self.bounds = program_bounds(program)

    def program_of(self, action: FloatArray) -> MotorProgram:
        """The program an action stands for (clipped into the search box)."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != self.size:
            raise ValueError(f"action: expected {self.size} parameters, got {a.size}")
        x = self.base_vector + a if self.delta else a
        return with_vector(self.base, np.clip(x, *self.bounds))

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None:
            if "payload" in options:
                self.payload = check_payload(options["payload"])
            if "program" in options:
                self._set_base(options["program"])
        if self.noise is not None:
            self._noise_seed = noise_seed(options, self.np_random)
        self._done = False
        return self._obs(), {}

    def step(self, action: FloatArray) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("MotorProgramEnv.step: call reset() first (one trial per episode)")
        program = self.program_of(action)
        noise = None
        if self.noise is not None:
            noise = SensorNoise(self.noise.q_std, self.noise.qd_std, self._noise_seed)
        result, _ = self.kernel.evaluate(program, self.payload, noise)
        self._done = True
        return self._obs(), -result.cost, True, False, {"trial": result.as_dict()}

    def _obs(self) -> FloatArray:
        return np.concatenate([self.base_vector, [self.payload]])
