"""CMA-ES's adaptation as a diagnostic for the shoulder reversal and the coupling C: one long PD
search (no schedule) from a start program at a fixed payload, then which parameter groups CMA-ES
widened - its per-coordinate standard deviations (pycma's ``result.stds``) against the initial
sigma - and whether the best program reverses the shoulder torque at the start or couples more.

Groups of the PD vector: the targets theta*_i, row 1 of W1 (how the shoulder's torque mixes the
three joints' PD terms - the row whose sign flips the initial shoulder torque), the rest of W1,
and the later W_i.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.experiments.common import Output, initial_ccw_shoulder_s
from weightlift_ros.model.world import World
from weightlift_ros.policy.coupling import coupling
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.evolution import CMAES
from weightlift_ros.search.schedule import ShapingSchedule


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--evals", type=t["int"]("--evals", 10, 10**6), default=2000,
                   help="trials of the one CMA-ES search (default 2000)")
    p.add_argument("--start", default=None,
                   help="policy file to start from (default: the imitation program)")
    p.add_argument("--payload", type=t["float"]("--payload", 0.0, 20.0), default=0.0,
                   help="kg during the search (default 0)")
    p.add_argument("--sigma", type=t["float"]("--sigma", 1e-4, 10.0), default=0.05,
                   help="CMA-ES's initial sigma (default: the paper's PD sigma, 0.05)")


def groups(n: int) -> dict[str, np.ndarray]:
    """Index sets of the PD vector of n controllers (targets, then W_1..W_n row-major)."""
    w = 3 * n
    return {"targets": np.arange(0, w), "W1 row 1 (shoulder)": np.arange(w, w + 3),
            "W1 rows 2-3": np.arange(w + 3, w + 9), "W2..Wn": np.arange(w + 9, 12 * n)}


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    out = Output(args.out, "pursuit")
    start = MotorProgram.load(args.start) if args.start else imitation_program(world)
    kernel = Kernel(world)
    x0 = start.pd_vector()
    es = CMAES(x0, replace(schedule.pd.srs, sigma=args.sigma, sigma_min=0.0, gamma=1.0),
               np.random.default_rng(args.seed), start.bounds("pd"))
    first = None
    for _ in range(args.evals):
        x = es.ask()
        y = kernel.evaluate(start.with_pd(x), args.payload)[0].cost
        first = y if first is None else first
        es.tell(x, y)
    assert es.x_best is not None
    best = start.with_pd(es.x_best)
    # pycma's own per-coordinate std, sigma * sqrt(diag C): what its adaptation learned
    stds = np.asarray(es._es.result.stds) if es._es is not None else np.full(len(x0), args.sigma)
    r, rec = kernel.evaluate(best, args.payload, record=True)
    assert rec is not None
    table = {g: {"std_mean": float(stds[i].mean()), "std_max": float(stds[i].max()),
                 "growth": float(stds[i].mean() / args.sigma),
                 "moved": float(np.abs(es.x_best[i] - x0[i]).max())}
             for g, i in groups(start.n_controllers).items()}
    out.csv("pursuit_groups.csv", ["group", "std_mean", "std_max", "growth_vs_sigma0",
                                   "largest_move"],
            ([g, t["std_mean"], t["std_max"], t["growth"], t["moved"]] for g, t in table.items()))
    ccw = initial_ccw_shoulder_s(rec)
    res: dict[str, Any] = {"first_cost": first, "best_cost": es.y_best, "best_outcome": r.outcome,
           "coupling_start": coupling(start.gains), "coupling_best": coupling(best.gains),
           "initial_ccw_shoulder_s": ccw, "groups": table,
           "cma_sigma_end": es.sigma}
    out.json("pursuit_best_program.json", best.to_json())
    lines = [f"{args.evals} CMA-ES trials at {args.payload:g} kg: cost {first:.1f} -> "
             f"{es.y_best:.1f} Nm*s; C {res['coupling_start']:.2f} -> {res['coupling_best']:.2f}; "
             f"initial ccw shoulder torque {1e3 * ccw:.0f} ms"]
    lines += [f"{g}: std {t['std_mean']:.3f} (x{t['growth']:.1f} of sigma0), largest move "
              f"{t['moved']:.3f}" for g, t in table.items()]
    m = out.manifest(args, {"evals": args.evals, "payload": args.payload, "sigma": args.sigma,
                            "start": args.start or "imitation program"}, res)
    m["lines"] = lines
    return m
