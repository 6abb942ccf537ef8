"""The motor program (paper §3.2, SPEC §3): switched PD controllers with learned gains and times.

PD_i: tau = sat(W_i [Kp (theta*_i - theta) - Kv theta_dot]). The program runs the learned
controllers PD_1 .. PD_n in turn, PD_i while t < t_i (and every earlier t_j has passed), then the
fixed final controller - a copy of the initial goal controller (target = the task's goal, W = I) -
until the trial ends. The standard program has n = 2 (via point, goal); coaching adds via points.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray, outside
from weightlift_ros.model.world import World

# Validation ranges: one place, used by the core, the CLI and the controller node's descriptors.
TARGET_RANGE = (-2.0 * math.pi, 2.0 * math.pi)      # rad
GAIN_RANGE = (-20.0, 20.0)                          # dimensionless entries of W
SWITCH_TIME_RANGE = (0.0, 10.0)                     # s
KP_RANGE = (0.0, 1e5)
KV_RANGE = (0.0, 1e5)
TORQUE_LIMIT_RANGE = (0.0, 1e4)
MAX_CONTROLLERS = 8
# A program's named fields - its policy-file keys and the controller node's parameters: the
# allowed range of each value, its unit, and what it is (N via points, N + 1 learned controllers).
PROGRAM_FIELDS: dict[str, tuple[tuple[float, float], str, str]] = {
    "via_points": (TARGET_RANGE, "rad", "3N values: the via points theta*_1..theta*_N, joint order"),
    "goal": (TARGET_RANGE, "rad", "3 values: the goal controller's target theta*_(N+1)"),
    "gains": (GAIN_RANGE, "", "9(N+1) values: W_1..W_(N+1), each 3x3 row-major"),
    "switch_times": (SWITCH_TIME_RANGE, "s", "N+1 values: t*_1..t*_(N+1), s since the trial start"),
    "final_target": (TARGET_RANGE, "rad", "3 values: the fixed final controller's target"),
    "kp": (KP_RANGE, "Nm/rad", "proportional gain of every PD controller"),
    "kv": (KV_RANGE, "Nm*s/rad", "derivative gain of every PD controller"),
    "torque_limit": (TORQUE_LIMIT_RANGE, "Nm", "the program's own saturation of each torque"),
}


@leaf
def pd_torque(t: float, q: FloatArray, qd: FloatArray, targets: FloatArray, gains: FloatArray,
              switch_times: FloatArray, final_target: FloatArray, kp: float, kv: float,
              tau_max: float, out: FloatArray) -> int:
    """The program's saturated torque at time t into ``out``; returns the active controller's
    index (n for the final controller)."""
    n = switch_times.shape[0]
    i = 0
    while i < n and t >= switch_times[i]:
        i += 1
    if i < n:
        e0 = kp * (targets[i, 0] - q[0]) - kv * qd[0]
        e1 = kp * (targets[i, 1] - q[1]) - kv * qd[1]
        e2 = kp * (targets[i, 2] - q[2]) - kv * qd[2]
        t0 = gains[i, 0, 0] * e0 + gains[i, 0, 1] * e1 + gains[i, 0, 2] * e2
        t1 = gains[i, 1, 0] * e0 + gains[i, 1, 1] * e1 + gains[i, 1, 2] * e2
        t2 = gains[i, 2, 0] * e0 + gains[i, 2, 1] * e1 + gains[i, 2, 2] * e2
    else:
        t0 = kp * (final_target[0] - q[0]) - kv * qd[0]
        t1 = kp * (final_target[1] - q[1]) - kv * qd[1]
        t2 = kp * (final_target[2] - q[2]) - kv * qd[2]
    out[0] = min(tau_max, max(-tau_max, t0))
    out[1] = min(tau_max, max(-tau_max, t1))
    out[2] = min(tau_max, max(-tau_max, t2))
    return i


def _check(name: str, a: FloatArray, lo: float, hi: float, unit: str = "") -> None:
    # fast path (a program is built per trial): min/max propagate NaN, so this passes exactly
    # when every value is finite and in [lo, hi]
    if a.size == 0 or (lo <= a.min() and a.max() <= hi):
        return
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: every value must be finite")
    bad = (a < lo) | (a > hi)
    if np.any(bad):
        v = float(a[bad][0])
        raise ValueError(outside(name, repr(v), lo, hi, unit))


@dataclass(frozen=True, eq=False)
class MotorProgram:
    """n learned controllers and the fixed final one. Arrays are read-only copies."""

    targets: FloatArray        # (n, 3) theta*_i: via points, then the goal controller's target
    gains: FloatArray          # (n, 3, 3) W_i
    switch_times: FloatArray   # (n,) t*_i, s since the trial start
    final_target: FloatArray   # (3,) the fixed final controller's target (the task's goal)
    kp: float                  # the nominal gains and the limit: from config/arm.yaml via World
    kv: float
    torque_limit: float

    def __post_init__(self) -> None:
        for name in ("targets", "gains", "switch_times", "final_target"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        self.validate()

    @property
    def n_controllers(self) -> int:
        return int(self.switch_times.shape[0])

    @property
    def via_points(self) -> FloatArray:
        return self.targets[:-1]

    @property
    def goal(self) -> FloatArray:
        return self.targets[-1]

    def validate(self) -> None:
        n = self.switch_times.shape[0] if self.switch_times.ndim == 1 else -1
        if not (1 <= n <= MAX_CONTROLLERS):
            raise ValueError(f"switch_times: expected 1 to {MAX_CONTROLLERS} values, got shape "
                             f"{self.switch_times.shape}")
        if self.targets.shape != (n, 3):
            raise ValueError(f"targets (via_points + goal): expected {3 * n} values "
                             f"({n} controllers x 3 joints), got {self.targets.size}")
        if self.gains.shape != (n, 3, 3):
            raise ValueError(f"gains: expected {9 * n} values ({n} 3x3 matrices), got "
                             f"{self.gains.size}")
        if self.final_target.shape != (3,):
            raise ValueError(f"final_target: expected 3 values, got {self.final_target.size}")
        _check("targets", self.targets, *TARGET_RANGE)
        _check("final_target", self.final_target, *TARGET_RANGE)
        _check("gains", self.gains, *GAIN_RANGE)
        _check("switch_times", self.switch_times, *SWITCH_TIME_RANGE)
        _check("kp", np.array([self.kp]), *KP_RANGE)
        _check("kv", np.array([self.kv]), *KV_RANGE)
        _check("torque_limit", np.array([self.torque_limit]), *TORQUE_LIMIT_RANGE)

    # --- construction -------------------------------------------------------------------
    @staticmethod
    def initial_targets(world: World, via_points: list[list[float]] | FloatArray | None = None
                        ) -> FloatArray:
        """(N + 1, 3): ``via_points`` (default: the world's via point), then the task's goal."""
        vias = np.array([world.program.via_point] if via_points is None else via_points,
                        dtype=np.float64).reshape(-1, 3)
        return np.vstack([vias, np.array(world.task.goal, dtype=np.float64)[None, :]])

    @classmethod
    def initial(cls, world: World, switch_times: list[float] | FloatArray,
                via_points: list[list[float]] | FloatArray | None = None) -> MotorProgram:
        """Targets at the via points then the goal, every W = I (the program before learning)."""
        targets = cls.initial_targets(world, via_points)
        goal = targets[-1].copy()
        n = targets.shape[0]
        return cls(targets=targets, gains=np.tile(np.eye(3), (n, 1, 1)),
                   switch_times=np.asarray(switch_times, dtype=np.float64), final_target=goal,
                   kp=world.program.kp, kv=world.program.kv, torque_limit=world.arm.torque_limit)

    @classmethod
    def single_pd(cls, world: World) -> MotorProgram:
        """Only the fixed goal controller from t = 0: the simple equilibrium-point solution."""
        goal = np.array(world.task.goal)
        return cls(targets=goal[None, :], gains=np.eye(3)[None], switch_times=np.zeros(1),
                   final_target=goal, kp=world.program.kp, kv=world.program.kv,
                   torque_limit=world.arm.torque_limit)

    def replace_arrays(self, **arrays: Any) -> MotorProgram:
        d = self.as_arrays()
        d.update(arrays)
        return MotorProgram(**d)

    def as_arrays(self) -> dict[str, Any]:
        return {"targets": self.targets, "gains": self.gains, "switch_times": self.switch_times,
                "final_target": self.final_target, "kp": self.kp, "kv": self.kv,
                "torque_limit": self.torque_limit}

    # --- the two search spaces (SPEC §3: timing x in R^n, PD x in R^(12 n)) ---------------
    def timing_vector(self) -> FloatArray:
        return self.switch_times.copy()

    def with_timing(self, x: FloatArray) -> MotorProgram:
        return self.replace_arrays(switch_times=np.asarray(x, dtype=np.float64))

    def pd_vector(self) -> FloatArray:
        """(theta*_1 .. theta*_n, W_1 .. W_n) flattened: 24 values for the standard program."""
        return np.concatenate([self.targets.ravel(), self.gains.ravel()])

    def with_pd(self, x: FloatArray) -> MotorProgram:
        n = self.n_controllers
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (12 * n,):
            raise ValueError(f"pd vector: expected {12 * n} values, got {x.size}")
        return self.replace_arrays(targets=x[: 3 * n].reshape(n, 3), gains=x[3 * n:].reshape(n, 3, 3))

    def bounds(self, space: str) -> tuple[FloatArray, FloatArray]:
        """The box the search must stay in for ``space`` = "timing" or "pd"."""
        n = self.n_controllers
        if space == "timing":
            return np.full(n, SWITCH_TIME_RANGE[0]), np.full(n, SWITCH_TIME_RANGE[1])
        lo = np.concatenate([np.full(3 * n, TARGET_RANGE[0]), np.full(9 * n, GAIN_RANGE[0])])
        hi = np.concatenate([np.full(3 * n, TARGET_RANGE[1]), np.full(9 * n, GAIN_RANGE[1])])
        return lo, hi

    # --- the policy -----------------------------------------------------------------------
    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray | None = None) -> FloatArray:
        out = np.empty(3) if out is None else out
        pd_torque(t, q, qd, self.targets, self.gains, self.switch_times, self.final_target,
                  self.kp, self.kv, self.torque_limit, out)
        return out

    # --- the program's fields: policy files, trial records and the controller's parameters --
    def to_fields(self, nested: bool = False) -> dict[str, Any]:
        """The program as named fields (:data:`PROGRAM_FIELDS`): flat lists, as the controller's
        parameters take them, or ``nested`` (via points as [x, y, z] rows, each W as 3 rows), as
        policy files and trial records keep them."""
        def arr(a: FloatArray) -> list[Any]:
            return a.tolist() if nested else a.ravel().tolist()

        return {"via_points": arr(self.via_points), "goal": self.goal.tolist(),
                "gains": arr(self.gains), "switch_times": self.switch_times.tolist(),
                "final_target": self.final_target.tolist(), "kp": self.kp, "kv": self.kv,
                "torque_limit": self.torque_limit}

    @classmethod
    def from_fields(cls, d: Mapping[str, Any], size_hint: str = "") -> MotorProgram:
        """The program of named fields, flat or nested (``final_target`` defaults to the goal);
        a missing, non-numeric, out-of-range or wrong-length field is a ValueError that names it
        and its allowed range or length (``size_hint`` is added to a length error)."""
        def arr(key: str) -> FloatArray:
            if key not in d:
                raise ValueError(f"{key}: missing")
            try:
                a = np.array(d[key], dtype=np.float64).ravel()
            except (TypeError, ValueError):
                raise ValueError(f"{key}: expected numbers, got {d[key]!r}") from None
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{key}: every value must be finite")
            (lo, hi), unit, _ = PROGRAM_FIELDS[key]
            _check(key, a, lo, hi, unit)
            return a

        def num(key: str) -> float:
            if key not in d:
                raise ValueError(f"{key}: missing")
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{key}: expected a finite number, got {v!r}")
            (lo, hi), unit, _ = PROGRAM_FIELDS[key]
            _check(key, np.array([v], dtype=np.float64), lo, hi, unit)
            return float(v)

        vias = arr("via_points")
        if vias.size % 3 != 0:
            raise ValueError(f"via_points: expected a multiple of 3 values, got {vias.size}")
        n = vias.size // 3 + 1
        if n > MAX_CONTROLLERS:
            raise ValueError(f"via_points: at most {3 * (MAX_CONTROLLERS - 1)} values "
                             f"({MAX_CONTROLLERS - 1} via points), got {vias.size}")
        goal = arr("goal")
        if goal.size != 3:
            raise ValueError(f"goal: expected 3 values, got {goal.size}")
        gains = arr("gains")
        if gains.size != 9 * n:
            raise ValueError(f"gains: expected {9 * n} values ({n} 3x3 matrices), got "
                             f"{gains.size}{size_hint}")
        st = arr("switch_times")
        if st.size != n:
            raise ValueError(f"switch_times: expected {n} values, got {st.size}{size_hint}")
        final = arr("final_target") if "final_target" in d else goal.copy()
        if final.size != 3:
            raise ValueError(f"final_target: expected 3 values, got {final.size}")
        return cls(targets=np.vstack([vias.reshape(-1, 3), goal[None, :]]),
                   gains=gains.reshape(n, 3, 3), switch_times=st, final_target=final,
                   kp=num("kp"), kv=num("kv"), torque_limit=num("torque_limit"))

    def to_json(self) -> dict[str, Any]:
        """The policy file / trial record form (nested lists)."""
        return self.to_fields(nested=True)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> MotorProgram:
        return cls.from_fields(d)

    @classmethod
    def load(cls, path: str | Path) -> MotorProgram:
        with open(path, encoding="utf-8") as f:
            try:
                d = json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"policy file {path}: not JSON ({e})") from None
        if not isinstance(d, dict):
            raise ValueError(f"policy file {path}: expected a JSON object")
        return cls.from_json(d)
