"""The arm, the task and the arena as plain data (SPEC §1-2), read from ``config/``.

Each fact lives once, in ``config/arm.yaml`` or ``config/arena.yaml``; the dataclasses here only
validate it and pack it into the flat float arrays that the compiled formulas take.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from weightlift_ros.model.config import load_parameters, resolve
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import FloatArray, outside, seconds

INTEGRATORS = ("explicit", "semi_implicit")
# The arm's joints: every formula of the core is written for three (SPEC §1).
JOINTS = 3
SUBSTEPS_RANGE = (1, 1000)

# Layout of ArmModel.packed() - the compiled formulas index it by these positions.
P_L1, P_L2, P_L3, P_M1, P_M2, P_M3, P_G, P_TAU_MAX, P_QLIM, P_LIM2, P_LIM3, P_LIM1 = range(12)


def _section(p: dict[str, Any], name: str) -> dict[str, Any]:
    section = p.get(name)
    if not isinstance(section, dict):
        raise ConfigError(f"{name}: section missing")
    return section


def _missing(d: dict[str, Any], key: str, where: str) -> None:
    if key not in d:
        raise ConfigError(f"{where}.{key}: missing (every value lives in the config file)")


def _floats(d: dict[str, Any], key: str, n: int, where: str) -> list[float]:
    _missing(d, key, where)
    v = d.get(key)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ConfigError(f"{where}.{key}: expected a list of {n} numbers, got {v!r}")
    out = [float(x) for x in v]
    if not all(math.isfinite(x) for x in out):
        raise ConfigError(f"{where}.{key}: every value must be finite, got {v!r}")
    return out


def _radians(d: dict[str, Any], key: str, where: str) -> list[float]:
    """Three angles given in degrees (``*_deg``), in radians."""
    return [math.radians(x) for x in _floats(d, key, 3, where)]


def _float(d: dict[str, Any], key: str, where: str, lo: float, hi: float) -> float:
    _missing(d, key, where)
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}.{key}: expected a number in [{lo}, {hi}], got {v!r}")
    x = float(v)
    if not (lo <= x <= hi):
        raise ConfigError(outside(f"{where}.{key}", x, lo, hi))
    return x


@dataclass(frozen=True)
class ArmModel:
    """Three uniform rods with parallel joint axes; payload is a point mass at the tip."""

    joint_names: tuple[str, str, str]
    link_lengths: tuple[float, float, float]
    link_masses: tuple[float, float, float]
    gravity: float
    torque_limit: float
    limited_joints: tuple[bool, bool, bool]
    joint_limit: float
    dt_ns: int
    integrator: str
    # k: the in-process trial runs its controller, Euler step, contact and goal tests, effort sum
    # and sensor samples at dt/k (docs/model.md, "Chatter"); 1 is the paper's 1 ms. The ROS graph
    # steps at dt: a driver cannot give the controller a finer rate than its messages.
    substeps: int

    def __post_init__(self) -> None:
        lo, hi = SUBSTEPS_RANGE
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) \
                or not lo <= self.substeps <= hi:
            raise ConfigError(f"arm.substeps: expected an integer in [{lo}, {hi}], got "
                              f"{self.substeps!r}")
        if self.dt_ns % self.substeps:
            raise ConfigError(f"arm.substeps: {self.substeps} does not divide dt = {self.dt_ns} ns")

    @property
    def dt(self) -> float:
        return seconds(self.dt_ns)

    @property
    def step_ns(self) -> int:
        """The in-process trial's step: dt / substeps."""
        return self.dt_ns // self.substeps

    @property
    def step(self) -> float:
        return seconds(self.step_ns)

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> ArmModel:
        a = _section(p, "arm")
        names = a.get("joint_names")
        if not isinstance(names, list) or len(names) != 3 or not all(isinstance(n, str) for n in names):
            raise ConfigError(f"arm.joint_names: expected 3 names, got {names!r}")
        lim = a.get("limited_joints")
        if not isinstance(lim, list) or len(lim) != 3 or not all(isinstance(b, bool) for b in lim):
            raise ConfigError(f"arm.limited_joints: expected 3 booleans, got {lim!r}")
        integrator = a.get("integrator")
        if integrator not in INTEGRATORS:
            raise ConfigError(f"arm.integrator: expected one of {INTEGRATORS}, got {integrator!r}")
        dt = _float(a, "dt", "arm", 1e-6, 0.1)
        substeps = a.get("substeps")
        if isinstance(substeps, bool) or not isinstance(substeps, int):
            lo, hi = SUBSTEPS_RANGE
            raise ConfigError(f"arm.substeps: expected an integer in [{lo}, {hi}], got {substeps!r}")
        lengths = _floats(a, "link_lengths", 3, "arm")
        masses = _floats(a, "link_masses", 3, "arm")
        if min(lengths) <= 0 or min(masses) <= 0:
            raise ConfigError("arm.link_lengths / arm.link_masses: every value must be > 0")
        return cls(
            joint_names=(names[0], names[1], names[2]),
            link_lengths=(lengths[0], lengths[1], lengths[2]),
            link_masses=(masses[0], masses[1], masses[2]),
            gravity=_float(a, "gravity", "arm", 0.0, 100.0),
            torque_limit=_float(a, "torque_limit", "arm", 0.0, 1e4),
            limited_joints=(lim[0], lim[1], lim[2]),
            joint_limit=math.radians(_float(a, "joint_limit_deg", "arm", 0.0, 360.0)),
            dt_ns=round(dt * 1e9),
            integrator=integrator,
            substeps=substeps,
        )

    def packed(self) -> FloatArray:
        lim = self.limited_joints
        return np.array(
            [*self.link_lengths, *self.link_masses, self.gravity, self.torque_limit,
             self.joint_limit, float(lim[1]), float(lim[2]), float(lim[0])],
            dtype=np.float64,
        )

    @property
    def integrator_code(self) -> int:
        return INTEGRATORS.index(self.integrator)


@dataclass(frozen=True)
class Task:
    """Start, goal region, time limit and failure cost (SPEC §2)."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    goal_position_tolerance: float
    goal_velocity_tolerance: float
    max_duration_ns: int
    failure_cost: float

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> Task:
        t = _section(p, "task")
        start = _radians(t, "start_deg", "task")
        goal = _radians(t, "goal_deg", "task")
        return cls(
            start=(start[0], start[1], start[2]),
            goal=(goal[0], goal[1], goal[2]),
            goal_position_tolerance=math.radians(
                _float(t, "goal_position_tolerance_deg", "task", 0.0, 180.0)),
            goal_velocity_tolerance=_float(t, "goal_velocity_tolerance", "task", 0.0, 100.0),
            max_duration_ns=round(_float(t, "max_duration", "task", 0.0, 3600.0) * 1e9),
            failure_cost=_float(t, "failure_cost", "task", 0.0, 1e9),
        )

    def packed(self) -> FloatArray:
        return np.array(
            [*self.goal, self.goal_position_tolerance, self.goal_velocity_tolerance],
            dtype=np.float64,
        )


@dataclass(frozen=True)
class Arena:
    """Named axis-aligned rectangles the arm must not touch, and the links' capsule radius."""

    names: tuple[str, ...]
    rects: tuple[tuple[float, float, float, float], ...]
    link_radius: float
    self_contact: bool

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> Arena:
        a = _section(p, "arena")
        _missing(a, "obstacles", "arena")
        names = a["obstacles"]
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"arena.obstacles: expected a list of names, got {names!r}")
        rects = []
        for n in names:
            r = _floats(a, n, 4, "arena")
            if not (r[0] < r[1] and r[2] < r[3]):
                raise ConfigError(f"arena.{n}: need x_min < x_max and y_min < y_max, got {r}")
            rects.append((r[0], r[1], r[2], r[3]))
        _missing(a, "self_contact", "arena")
        sc = a["self_contact"]
        if not isinstance(sc, bool):
            raise ConfigError(f"arena.self_contact: expected true or false, got {sc!r}")
        return cls(
            names=tuple(names),
            rects=tuple(rects),
            link_radius=_float(a, "link_radius", "arena", 0.0, 0.25),
            self_contact=sc,
        )

    def without_obstacles(self) -> Arena:
        return replace(self, names=(), rects=())

    def packed(self) -> FloatArray:
        """Row 0: (link_radius, self_contact, n, 0); rows 1..n: the rectangles."""
        out = np.zeros((1 + len(self.rects), 4), dtype=np.float64)
        out[0, 0] = self.link_radius
        out[0, 1] = 1.0 if self.self_contact else 0.0
        out[0, 2] = len(self.rects)
        for i, r in enumerate(self.rects):
            out[1 + i] = r
        return out


@dataclass(frozen=True)
class ProgramDefaults:
    """The fixed constants of the motor program (SPEC §3)."""

    via_point: tuple[float, float, float]
    kp: float
    kv: float
    convergence_threshold: float

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> ProgramDefaults:
        m = _section(p, "motor_program")
        v = _radians(m, "via_point_deg", "motor_program")
        return cls(
            via_point=(v[0], v[1], v[2]),
            kp=_float(m, "kp", "motor_program", 0.0, 1e5),
            kv=_float(m, "kv", "motor_program", 0.0, 1e5),
            convergence_threshold=math.radians(
                _float(m, "convergence_threshold_deg", "motor_program", 0.0, 180.0)),
        )


@dataclass(frozen=True)
class World:
    """Everything a trial needs besides the policy and the payload."""

    arm: ArmModel
    task: Task
    arena: Arena
    program: ProgramDefaults

    @classmethod
    def load(cls, arm_file: str = "arm.yaml", arena_file: str = "arena.yaml",
             obstacles: bool = True) -> World:
        p = load_parameters(arm_file)
        try:
            arm, task, program = ArmModel.from_params(p), Task.from_params(p), \
                ProgramDefaults.from_params(p)
        except ConfigError as e:
            raise ConfigError(f"{resolve(arm_file)}: {e}") from None
        try:
            arena = Arena.from_params(load_parameters(arena_file))
        except ConfigError as e:
            raise ConfigError(f"{resolve(arena_file)}: {e}") from None
        return cls(arm=arm, task=task, program=program,
                   arena=arena if obstacles else arena.without_obstacles())

    def with_substeps(self, k: int) -> World:
        return replace(self, arm=replace(self.arm, substeps=k))
