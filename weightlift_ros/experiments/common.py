"""What the experiments share: output folders and tables, schedules, coached programs, the
reversal detector and the statistics."""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.experiments import coaching
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.parallel import backend_info
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

# --- the reversal detector -----------------------------------------------------------------------
# The standard solution keeps the elbow and the wrist bent clockwise (q2, q3 < 0, like the via
# point (-150, -120, -90) deg) for nearly all of the lift; the reversal solution bends them the
# other way "throughout much of the movement" (paper §4). A solution is a reversal when, over its
# noise-free trial at its payload (from t = 0 to the trial's end), q2 > 0 and q3 > 0 together in at
# least REVERSAL_FRACTION of the samples; "elbow reversal" when only q2 > 0 does.
REVERSAL_FRACTION = 0.5
STANDARD, REVERSAL, ELBOW_REVERSAL, WRIST_REVERSAL = "standard", "reversal", "elbow", "wrist"
VIA_TIMES = (0.40, 0.80)            # s: where the paper takes the two reversal via points


@dataclass(frozen=True)
class Shape:
    kind: str
    both_positive: float            # fraction of samples with q2 > 0 and q3 > 0
    q2_positive: float
    q3_positive: float
    outcome: str


def classify(q: FloatArray, outcome: str = "") -> Shape:
    """The kind of solution a trajectory q (n, 3) shows (see REVERSAL_FRACTION)."""
    q2p = q[:, 1] > 0.0
    q3p = q[:, 2] > 0.0
    both, f2, f3 = float(np.mean(q2p & q3p)), float(np.mean(q2p)), float(np.mean(q3p))
    if both >= REVERSAL_FRACTION:
        kind = REVERSAL
    elif f2 >= REVERSAL_FRACTION:
        kind = ELBOW_REVERSAL
    elif f3 >= REVERSAL_FRACTION:
        kind = WRIST_REVERSAL
    else:
        kind = STANDARD
    return Shape(kind, both, f2, f3, outcome)


def trajectory(world: World, program: MotorProgram, payload: float,
               noise: SensorNoise | None = None) -> tuple[TrialResult, FloatArray]:
    """The trial and its samples (n, 10): t, q, qd, applied tau."""
    result, rec = Kernel(world).evaluate(program, payload, noise, record=True)
    assert rec is not None
    return result, rec


def shape_of(world: World, program: MotorProgram, payload: float) -> Shape:
    r, rec = trajectory(world, program, payload)
    return classify(rec[:, 1:4], r.outcome)


def initial_ccw_shoulder_s(rec: FloatArray) -> float:
    """How long (s) the applied shoulder torque is counterclockwise (> 0) from the trial's start:
    the paper's learned solutions reverse the sign of the shoulder torque for the first 100 to
    200 ms, where the imitation program pushes clockwise (toward the via point) from t = 0."""
    tau1 = rec[1:, 7]
    neg = np.nonzero(tau1 <= 0.0)[0]
    k = int(neg[0]) if len(neg) else len(tau1)
    return float(rec[k, 0])


def configuration_at(rec: FloatArray, t: float) -> FloatArray:
    """q at the sample nearest time t (s)."""
    i = int(np.argmin(np.abs(rec[:, 0] - t)))
    return np.array(rec[i, 1:4])


# --- coaching (SPEC §3: N via points) -----------------------------------------------------------
def extra_via_point_deg() -> list[float]:
    return [float(x) for x in coaching.EXTRA_VIA_POINT_DEG]


def reversal_via_points_deg(solution: dict[str, Any] | None = None) -> list[list[float]]:
    """The two reversal via points: from a reversal solution file's configurations at t = 0.40 s
    and 0.80 s, else the shipped ones (which came from such a file, see coaching.py)."""
    if solution is not None:
        return [[float(x) for x in v] for v in solution["via_points_deg"]]
    return [[float(x) for x in v] for v in coaching.REVERSAL_VIA_POINTS_DEG]


def coached_program(world: World, vias_deg: Sequence[Sequence[float]]) -> MotorProgram:
    from weightlift_ros.engine.imitation import imitation_program

    return imitation_program(world, np.radians(np.asarray(vias_deg, dtype=np.float64)))


def load_solution(path: str | os.PathLike[str] | None) -> dict[str, Any] | None:
    """A reversal solution file written by ``weightlift experiment reversal``, or None."""
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        return None
    d: dict[str, Any] = json.loads(p.read_text(encoding="utf-8"))
    return d


def solution_record(world: World, program: MotorProgram, payload: float, **info: Any
                    ) -> dict[str, Any]:
    """A reversal solution file: the program, its payload, its shape and its configurations at
    VIA_TIMES (the reversal via points, degrees)."""
    r, rec = trajectory(world, program, payload)
    shape = classify(rec[:, 1:4], r.outcome)
    vias = [np.degrees(configuration_at(rec, t)).round(3).tolist() for t in VIA_TIMES]
    return {"program": program.to_json(), "payload": payload, "shape": shape.__dict__,
            "noise_free_trial": r.as_dict(), "via_times": list(VIA_TIMES),
            "via_points_deg": vias, **info}


# --- schedules ----------------------------------------------------------------------------------
def scaled_sigma(schedule: ShapingSchedule, factor: float) -> ShapingSchedule:
    """Both phases' initial search size sigma times ``factor`` (the 'large initial sigma')."""
    t, p = schedule.timing, schedule.pd
    return replace(schedule, timing=replace(t, srs=replace(t.srs, sigma=t.srs.sigma * factor)),
                   pd=replace(p, srs=replace(p.srs, sigma=p.srs.sigma * factor)))


# --- statistics ---------------------------------------------------------------------------------
def welch(a: Iterable[float], b: Iterable[float]) -> float:
    """Two-sided Welch t-test p-value (nan when a sample has fewer than 2 values)."""
    from scipy import stats

    x, y = np.asarray(list(a), dtype=float), np.asarray(list(b), dtype=float)
    if len(x) < 2 or len(y) < 2:
        return math.nan
    if np.ptp(x) == 0 and np.ptp(y) == 0:       # no spread: equal or certainly different
        return 1.0 if x[0] == y[0] else 0.0
    return float(stats.ttest_ind(x, y, equal_var=False).pvalue)


def mann_whitney(a: Iterable[float], b: Iterable[float]) -> float:
    from scipy import stats

    x, y = np.asarray(list(a), dtype=float), np.asarray(list(b), dtype=float)
    if len(x) < 1 or len(y) < 1:
        return math.nan
    if np.ptp(np.concatenate([x, y])) == 0:
        return 1.0
    return float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (95 % at z = 1.96): unlike p +- z sd it stays in
    [0, 1] and is not empty at k = 0 or k = n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def mean_sd(x: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(x, dtype=float)
    return float(a.mean()) if len(a) else math.nan, float(a.std(ddof=1)) if len(a) > 1 else math.nan


# --- output -------------------------------------------------------------------------------------
class Output:
    """An experiment's folder: tables (CSV), a manifest (NAME.json) and plots (PNG)."""

    def __init__(self, root: str | os.PathLike[str], name: str) -> None:
        self.path = Path(root)
        self.name = name
        self.path.mkdir(parents=True, exist_ok=True)
        self.t0 = time.monotonic()
        self.files: list[str] = []

    def file(self, name: str) -> Path:
        self.files.append(name)
        return self.path / name

    def csv(self, name: str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
        p = self.file(name)
        with open(p, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(header)
            for r in rows:
                w.writerow([_fmt(v) for v in r])
        return p

    def json(self, name: str, obj: Any) -> Path:
        p = self.file(name)
        p.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n",
                     encoding="utf-8")
        return p

    def manifest(self, args: argparse.Namespace, protocol: dict[str, Any],
                 results: dict[str, Any]) -> dict[str, Any]:
        wall = time.monotonic() - self.t0
        m = {"experiment": self.name, "command": command_line(), "wall_time_s": wall,
             "workers": getattr(args, "workers", None), "runs": getattr(args, "runs", None),
             **backend_info(),
             "load_average": os.getloadavg()[0], "cpus": os.cpu_count(),
             "protocol": protocol, "results": results}
        self.json(f"{self.name}.json", m)
        m["files"] = sorted(set(self.files))
        return m


def _fmt(v: Any) -> Any:
    if isinstance(v, float):       # 10 significant digits: p-values of 1e-35 stay visible
        return "" if math.isnan(v) else f"{v:.10g}"
    return v


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def command_line() -> str:
    argv = sys.argv[1:] if Path(sys.argv[0]).name in ("weightlift", "cli.py") else sys.argv
    return " ".join(["weightlift", *argv]) if argv and argv[0] == "experiment" else " ".join(argv)
