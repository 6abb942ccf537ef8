"""The 1 ms chatter: the goal PD law (Kp 1000, Kv 250) under explicit Euler at dt = 1 ms is
unstable in the arm's fastest mode (stability of qdd = -M^-1 Kv qd needs dt Kv / mu_min < 2, mu_min
the smallest eigenvalue of the mass matrix). Measured here for each k of --substeps-list (the
controller and the Euler step at dt/k, arm.substeps):

- the stability number dt/k * Kv / mu_min straight (start, goal) and folded (the via point);
- sign flips of the applied torque per joint (the share of steps whose torque has the opposite sign
  of the step before) in the imitation trial and the single PD at 0 kg;
- PD3 (the fixed goal controller) started at rest at the goal: where it settles (mean |q - goal|
  over the last 0.5 s of 2 s) and whether it ever stays in the goal box;
- the imitation trial's t* and effort, and the capacities of calibration.baseline_rows (single PD,
  imitation program, via-point policy) at dt/k;
- "held": the simulator sub-stepping at dt/k with the controller's command held for the whole dt
  (what a ROS driver could do alone, without a faster controller).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.engine.imitation import imitate
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.calibration import baseline_rows
from weightlift_ros.experiments.common import Output
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.dynamics import inverse_dynamics
from weightlift_ros.sim.judge import in_goal

SETTLE_S = 2.0          # PD3 at the goal: how long to watch
TAIL_S = 0.5            # ... and the window its settling error is averaged over


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--substeps-list", type=t["floats"]("--substeps-list", None, 1, 1000),
                   default=[1.0, 2.0, 5.0, 10.0], help="the k to compare (default 1,2,5,10)")
    p.add_argument("--no-capacities", action="store_true",
                   help="skip the capacity scans (the slow part at large k)")


def mass_matrix(world: World, q: FloatArray, payload: float = 0.0) -> FloatArray:
    """M(q) by columns: inverse dynamics at zero velocity, unit acceleration, minus gravity."""
    z = np.zeros(3)
    g = inverse_dynamics(q, z, z, payload, world.arm)
    return np.column_stack([inverse_dynamics(q, z, np.eye(3)[j], payload, world.arm) - g
                            for j in range(3)])


def stability_number(world: World, q: FloatArray, kv: float) -> float:
    """step * Kv / mu_min: explicit Euler on the damping term is stable only below 2."""
    mu_min = float(np.linalg.eigvalsh(mass_matrix(world, q)).min())
    return world.arm.step * kv / mu_min


def flip_rates(tau: FloatArray) -> list[float]:
    """Per joint: the share of steps whose applied torque has the opposite sign of the step
    before (tau (n, 3), row 0 the torque of the first step)."""
    s = np.sign(tau)
    return [float(np.mean(s[1:, j] * s[:-1, j] < 0)) for j in range(3)]


class HeldCommand:
    """A policy whose command is recomputed only every ``k`` steps and held in between: the
    simulator sub-stepping at dt/k under a controller that still runs at dt."""

    def __init__(self, policy: Any, k: int) -> None:
        self.policy = policy
        self.k = k
        self.n = 0
        self.held = np.zeros(3)

    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray) -> FloatArray:
        if self.n % self.k == 0:
            self.policy.command(t, q, qd, self.held)
        self.n += 1
        out[:] = self.held
        return out


def settle_at_goal(world: World) -> dict[str, Any]:
    """PD3 from rest at the goal, 0 kg, SETTLE_S: the judge's goal box is made empty (a negative
    tolerance) so that the trial runs the full time; the real box is tested on the record."""
    task = replace(world.task, start=world.task.goal, goal_position_tolerance=-1.0,
                   max_duration_ns=round(SETTLE_S * 1e9))
    w = replace(world, task=task, arena=world.arena.without_obstacles())
    trial = run_trial(w, MotorProgram.single_pd(w), 0.0, record=True)
    tr = trial.trajectory
    assert tr is not None
    goal = np.array(world.task.goal)
    tail = tr.t >= SETTLE_S - TAIL_S
    err = np.degrees(np.abs(tr.q[tail] - goal).mean(axis=0))
    box = world.task.packed()
    inside = np.array([in_goal(box, q, qd) for q, qd in zip(tr.q, tr.qd, strict=True)])
    return {"error_deg": err.round(3).tolist(), "in_goal_box_fraction": float(inside.mean()),
            "in_goal_box_last_0.5s": float(inside[tail].mean()), "flips": flip_rates(tr.tau[1:]),
            "t": tr.t, "tau": tr.tau}


def measure(world: World, capacities: bool) -> dict[str, Any]:
    kv = world.program.kv
    im = imitate(world, record=True)
    assert im.trial.trajectory is not None
    bare = replace(world, arena=world.arena.without_obstacles())
    single = run_trial(bare, MotorProgram.single_pd(bare), 0.0, record=True)
    assert single.trajectory is not None
    settle = settle_at_goal(world)
    row: dict[str, Any] = {
        "substeps": world.arm.substeps, "step_ms": world.arm.step * 1e3,
        "stability_start": stability_number(world, np.array(world.task.start), kv),
        "stability_via": stability_number(world, np.array(world.program.via_point), kv),
        "imitation_switch_times": im.switch_times, "imitation_cost": im.trial.result.cost,
        "imitation_flips": flip_rates(im.trial.trajectory.tau[1:]),
        "single_pd_cost": single.result.cost, "single_pd_flips": flip_rates(single.trajectory.tau[1:]),
        "pd3_settle_error_deg": settle["error_deg"],
        "pd3_in_goal_box_last_0.5s": settle["in_goal_box_last_0.5s"],
        "pd3_flips": settle["flips"], "_settle": settle,
    }
    if world.arm.substeps > 1:
        # the same imitation program (its own t*) with the command held over the whole dt
        program = MotorProgram.initial(world, im.switch_times)
        held = run_trial(world, HeldCommand(program, world.arm.substeps), 0.0, record=True)
        assert held.trajectory is not None
        row["held_imitation_outcome"] = held.result.outcome
        row["held_imitation_cost"] = held.result.cost
        row["held_imitation_flips"] = flip_rates(held.trajectory.tau[1:])
    if capacities:
        rows = baseline_rows(world)
        row["single_pd_capacity"] = rows["single_pd_capacity"]["capacity"]
        cap = rows["imitation_program_capacity"]
        row["imitation_program_capacity"] = None if cap is None else cap["capacity"]
        row["imitation_program_lifted"] = None if cap is None else cap["lifted"]
        row["via_point_policy_capacity"] = rows["via_point_policy_capacity"]["capacity"]
    return row


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    out = Output(args.out, "chatter")
    ks = [int(k) for k in args.substeps_list]
    rows = [measure(world.with_substeps(k), not args.no_capacities) for k in ks]
    cols = ["substeps", "step_ms", "stability_start", "stability_via", "imitation_cost",
            "single_pd_cost", "held_imitation_cost", "single_pd_capacity",
            "imitation_program_capacity", "via_point_policy_capacity"]
    lists = ["imitation_switch_times", "imitation_flips", "single_pd_flips", "pd3_flips",
             "pd3_settle_error_deg", "held_imitation_flips"]
    out.csv("chatter.csv", cols + lists + ["pd3_in_goal_box_last_0.5s"],
            ([r.get(c) for c in cols] + [" ".join(f"{x:.4g}" for x in r.get(c) or []) for c in lists]
             + [r["pd3_in_goal_box_last_0.5s"]] for r in rows))
    plots.torque_traces({f"k = {r['substeps']} ({r['step_ms']:g} ms)": (r["_settle"]["t"],
                                                                        r["_settle"]["tau"])
                         for r in rows}, out.file("chatter.png"),
                        "PD3 started at rest at the goal, 0 kg: applied torque", t_max=0.05)
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    lines = [f"k={r['substeps']}: dt*Kv/mu_min {r['stability_start']:.2f} (start) "
             f"{r['stability_via']:.2f} (via point); imitation {r['imitation_cost']:.1f} Nm*s, flips "
             f"{[round(100 * f) for f in r['imitation_flips']]}%; PD3 at goal settles "
             f"{r['pd3_settle_error_deg']} deg off, in box {100 * r['pd3_in_goal_box_last_0.5s']:.0f}% "
             f"of the last 0.5 s; capacities single {r.get('single_pd_capacity')}, imitation "
             f"program {r.get('imitation_program_capacity')}, via-point policy "
             f"{r.get('via_point_policy_capacity')}"
             + (f"; held command: {r['held_imitation_outcome']} {r['held_imitation_cost']:.1f} Nm*s"
                if "held_imitation_cost" in r else "") for r in clean]
    m = out.manifest(args, {"substeps": ks, "settle_s": SETTLE_S, "tail_s": TAIL_S}, {"rows": clean})
    m["lines"] = lines
    return m
