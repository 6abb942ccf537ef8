"""Why the baseline pair (single PD < 0.5 kg, via point then goal about 2 kg) is hard to get from
this model: two bounds computed from the core's dynamics (sim/dynamics.py), and the measured work.

- **Energy bound, straight arm.** The shoulder alone (saturated at tau_max over the half turn,
  elbow and wrist held straight, no losses) supplies at most tau_max * pi; raising the straight arm
  from hanging to upright needs energy(goal) - energy(start) = 2 g (first mass moment). The
  payload where they are equal bounds what a momentum-free straight swing can lift.
- **Quasi-static bound.** The heaviest payload for which some path from start to goal exists on
  which every joint's gravity torque stays within tau_max (configurations on a grid of --grid
  degrees, q1 in [-200, 20], q2 and q3 within the joint limit, 6-connected): what a slow
  folded-arm lift could do, with no obstacle in the way.
- **Measured**: the work each joint does in the single-PD trial just below and at its capacity,
  and the energy the arm ends with.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.engine.trial import run_trial
from weightlift_ros.experiments.common import Output
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.dynamics import energy, inverse_dynamics


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--grid", type=t["float"]("--grid", 1.0, 30.0), default=5.0,
                   help="grid step of the quasi-static search, deg (default 5)")
    p.add_argument("--single-pd-payloads", type=t["floats"]("--single-pd-payloads", None, 0.0, 20.0),
                   default=[0.5, 0.8, 0.85], help="payloads of the measured single-PD trials")


def straight_arm_bound(world: World) -> dict[str, float]:
    z = np.zeros(3)
    start, goal = np.array(world.task.start), np.array(world.task.goal)

    def rise(m: float) -> float:
        return energy(goal, z, m, world.arm) - energy(start, z, m, world.arm)

    supply = world.arm.torque_limit * math.pi
    r0, r1 = rise(0.0), rise(1.0)            # the rise is linear in the payload
    m_star = (supply - r0) / (r1 - r0)
    return {"shoulder_work_max_J": supply, "rise_0kg_J": r0, "rise_per_kg_J": r1 - r0,
            "payload_bound_kg": m_star,
            "g_first_moment_bound_Nm": supply / 2.0}


def gravity_grid(world: World, step_deg: float
                 ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """G(q) at 0 kg and its change per kg of payload on the grid (the torque is linear in the
    payload mass), shape (n1, n2, n3, 3) each."""
    lim = math.degrees(world.arm.joint_limit)
    # multiples of the step, so that start, goal and the horizontal links lie on the grid
    a1 = step_deg * np.arange(math.ceil(-200.0 / step_deg), math.floor(20.0 / step_deg) + 1)
    a2 = step_deg * np.arange(math.ceil(-lim / step_deg), math.floor(lim / step_deg) + 1)
    shape = (len(a1), len(a2), len(a2))
    g0 = np.empty((*shape, 3))
    g1 = np.empty((*shape, 3))
    z = np.zeros(3)
    for i, x in enumerate(np.radians(a1)):
        for j, y in enumerate(np.radians(a2)):
            for k, w in enumerate(np.radians(a2)):
                q = np.array([x, y, w])
                g0[i, j, k] = inverse_dynamics(q, z, z, 0.0, world.arm)
                g1[i, j, k] = inverse_dynamics(q, z, z, 1.0, world.arm) - g0[i, j, k]
    return g0, g1, (a1, a2)


def connected(feasible: np.ndarray, a: tuple[int, int, int], b: tuple[int, int, int]) -> bool:
    from scipy import ndimage

    labels, _ = ndimage.label(feasible)         # 6-connectivity
    return bool(feasible[a] and feasible[b] and labels[a] == labels[b])


def quasi_static_bound(world: World, step_deg: float) -> dict[str, Any]:
    g0, g1, (a1, a2) = gravity_grid(world, step_deg)
    tau = world.arm.torque_limit

    def idx(q_deg: tuple[float, ...]) -> tuple[int, int, int]:
        return (int(np.argmin(np.abs(a1 - q_deg[0]))), int(np.argmin(np.abs(a2 - q_deg[1]))),
                int(np.argmin(np.abs(a2 - q_deg[2]))))

    s = idx(tuple(np.degrees(world.task.start)))
    g = idx(tuple(np.degrees(world.task.goal)))

    def ok(m: float) -> bool:
        return connected(np.all(np.abs(g0 + m * g1) <= tau, axis=-1), s, g)

    lo, hi = 0.0, 20.0
    if not ok(lo):
        return {"payload_bound_kg": None}
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    # the straight arm's own quasi-static limit: held horizontal (q1 = -90 deg)
    hor = idx((-90.0, 0.0, 0.0))
    m_straight = (tau - abs(g0[hor][0])) / abs(g1[hor][0])
    return {"payload_bound_kg": lo, "grid_deg": step_deg, "straight_arm_horizontal_kg": m_straight}


def single_pd_work(world: World, payloads: list[float]) -> list[dict[str, Any]]:
    bare = replace(world, arena=world.arena.without_obstacles())
    out = []
    for m in payloads:
        trial = run_trial(bare, MotorProgram.single_pd(bare), m, record=True)
        tr = trial.trajectory
        assert tr is not None
        dt = np.diff(tr.t)
        work = [float(np.sum(tr.tau[1:, j] * tr.qd[1:, j] * dt)) for j in range(3)]
        out.append({"payload": m, "outcome": trial.result.outcome, "work_J": work,
                    "highest_q1_deg": float(np.degrees(tr.q[:, 0].min())),
                    "energy_start_J": energy(tr.q[0], tr.qd[0], m, world.arm),
                    "energy_end_J": energy(tr.q[-1], tr.qd[-1], m, world.arm)})
    return out


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    out = Output(args.out, "bounds")
    straight = straight_arm_bound(world)
    quasi = quasi_static_bound(world, args.grid)
    work = single_pd_work(world, args.single_pd_payloads)
    out.csv("bounds_single_pd.csv", ["payload_kg", "outcome", "work_shoulder_J", "work_elbow_J",
                                     "work_wrist_J", "highest_q1_deg", "energy_start_J",
                                     "energy_end_J"],
            ([w["payload"], w["outcome"], *w["work_J"], w["highest_q1_deg"], w["energy_start_J"],
              w["energy_end_J"]] for w in work))
    lines = [f"straight arm, energy: the shoulder supplies <= {straight['shoulder_work_max_J']:.1f} J; "
             f"the rise needs {straight['rise_0kg_J']:.1f} + {straight['rise_per_kg_J']:.2f} J/kg "
             f"-> payload <= {straight['payload_bound_kg']:.2f} kg",
             f"quasi-static path (grid {args.grid:g} deg): payload <= "
             f"{quasi['payload_bound_kg']:.2f} kg; straight arm held horizontal: "
             f"{quasi['straight_arm_horizontal_kg']:.2f} kg"]
    lines += [f"single PD {w['payload']:g} kg: {w['outcome']}, work (shoulder, elbow, wrist) "
              f"{', '.join(f'{x:.1f}' for x in w['work_J'])} J, highest q1 {w['highest_q1_deg']:.1f} deg"
              for w in work]
    m = out.manifest(args, {"grid_deg": args.grid}, {"straight_arm": straight,
                                                     "quasi_static": quasi, "single_pd": work})
    m["lines"] = lines
    return m
