"""How often learning finds the reversal solution: runs of the paper's schedule with and without
sensor noise and with the paper's or a large initial search size sigma (both phases' sigma times
--sigma-factor), 50 runs each.

Each run's final best program is replayed noise free at the run's maximum payload and classified
(common.classify): "reversal" when q2 > 0 and q3 > 0 together in at least half of the samples -
the middle and distal joints bent opposite to the standard solution (q2, q3 < 0) through much of
the movement; "elbow"/"wrist" when only q2 (or q3) is. The reversal solution with the heaviest
payload is written to reversal_solution.json, with its configurations at t = 0.40 s and 0.80 s
(the reversal via points of Figure 5).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.app.args import fail
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import (
    ELBOW_REVERSAL,
    REVERSAL,
    STANDARD,
    WRIST_REVERSAL,
    Output,
    scaled_sigma,
    shape_of,
    solution_record,
    wilson,
)
from weightlift_ros.model.world import World
from weightlift_ros.run.batch import RunResult, specs, summarize
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.noise import SensorNoise

DEFAULT_NOISE = (0.01, 0.05)        # rad, rad/s: about 0.6 deg and 3 deg/s


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--sigma-factor", type=t["float"]("--sigma-factor", 1.0, 100.0), default=5.0,
                   help="the large initial sigma: the paper's times this (default 5)")
    p.add_argument("--conditions", default="plain,noise,large-sigma,noise+large-sigma",
                   help="comma-separated subset of plain, noise, large-sigma, noise+large-sigma")
    p.add_argument("--redraw", action="store_true",
                   help="only draw reversal.png again from the reversal_summary.csv in --out")


def draw(names: list[str], reversal: list[int], runs: list[int], path: Path) -> Path:
    return plots.proportions(names, reversal, runs, path, "share of runs ending as reversal",
                             "reversal solutions per condition (95 % Wilson intervals)")


def redraw(out: Path) -> dict[str, Any]:
    """reversal.png again from the reversal_summary.csv in ``out`` (no runs)."""
    with open(out / "reversal_summary.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    draw([r["condition"] for r in rows], [int(r["reversal"]) for r in rows],
         [int(r["runs"]) for r in rows], out / "reversal.png")
    return {"wall_time_s": 0.0, "files": ["reversal.png"], "lines": ["redrawn from the CSV"]}


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    if args.redraw:
        return redraw(Path(args.out))
    names = [c.strip() for c in args.conditions.split(",") if c.strip()]
    allowed = ("plain", "noise", "large-sigma", "noise+large-sigma")
    if not names or any(c not in allowed for c in names):
        fail(f"--conditions: expected a comma-separated subset of {', '.join(allowed)}, "
             f"got {args.conditions!r}")
    out = Output(args.out, "reversal")
    q_std, qd_std = args.noise if args.noise is not None else DEFAULT_NOISE
    program = imitation_program(world)
    kinds = (STANDARD, REVERSAL, ELBOW_REVERSAL, WRIST_REVERSAL)
    table: dict[str, dict[str, Any]] = {}
    found: list[tuple[float, str, RunResult]] = []
    rows = []
    for ci, c in enumerate(names):
        noise = SensorNoise(q_std, qd_std, args.noise_seed) if "noise" in c else None
        sch = scaled_sigma(schedule, args.sigma_factor) if "large-sigma" in c else schedule
        import time

        t0 = time.monotonic()
        # each condition its own seeds: SEED + 10000 * condition + run
        res = run_many(specs(world, sch, args.runs, args.seed + 10000 * ci, program, noise,
                             label=c), args.workers, progress=not args.no_progress,
                       desc=f"reversal {c}")
        st = summarize(res, time.monotonic() - t0)
        counts = dict.fromkeys(kinds, 0)
        pays: dict[str, list[float]] = {k: [] for k in kinds}
        for r in res:
            pay = r.max_payload or 0.0
            sh = shape_of(world, r.best_program, pay)
            counts[sh.kind] += 1
            pays[sh.kind].append(pay)
            rows.append([c, r.run, r.seed, pay, r.trials, sh.kind, sh.both_positive,
                         sh.q2_positive, sh.q3_positive, sh.outcome])
            if sh.kind == REVERSAL:
                found.append((pay, c, r))
        lo, hi = wilson(counts[REVERSAL], len(res))
        table[c] = {"runs": len(res), "counts": counts, "reversal_fraction": counts[REVERSAL] / len(res),
                    "reversal_ci95": [lo, hi],
                    "max_payload_mean_by_kind": {k: float(np.mean(v)) if v else None
                                                 for k, v in pays.items()},
                    "max_payload_mean": float(np.mean([r.max_payload or 0.0 for r in res])),
                    "noise": None if noise is None else [q_std, qd_std],
                    "sigma": [sch.timing.srs.sigma, sch.pd.srs.sigma],
                    "wall_time": st["wall_time"], "trials": st["trials"]}
    out.csv("reversal_runs.csv", ["condition", "run", "seed", "max_payload_kg", "trials", "kind",
                                  "frac_q2_q3_positive", "frac_q2_positive", "frac_q3_positive",
                                  "noise_free_outcome"], rows)
    out.csv("reversal_summary.csv", ["condition", "runs", "reversal", "elbow", "wrist", "standard",
                                     "reversal_fraction", "ci95_lo", "ci95_hi",
                                     "max_payload_mean_kg", "reversal_payload_mean_kg", "wall_s"],
            ([c, t["runs"], t["counts"][REVERSAL], t["counts"][ELBOW_REVERSAL],
              t["counts"][WRIST_REVERSAL], t["counts"][STANDARD], t["reversal_fraction"],
              *t["reversal_ci95"], t["max_payload_mean"],
              t["max_payload_mean_by_kind"][REVERSAL], t["wall_time"]] for c, t in table.items()))
    draw(names, [table[c]["counts"][REVERSAL] for c in names], [table[c]["runs"] for c in names],
         out.file("reversal.png"))
    solution = None
    if found:
        pay, c, r = max(found, key=lambda f: (f[0], -f[2].run))
        solution = solution_record(world, r.best_program, pay, condition=c, run=r.run, seed=r.seed)
        out.json("reversal_solution.json", solution)
        out.json("reversal_candidates.json", [
            {"condition": c2, "run": r2.run, "seed": r2.seed, "payload": p2,
             "program": r2.best_program.to_json()} for p2, c2, r2 in found])
    lines = [f"{c}: {t['counts'][REVERSAL]}/{t['runs']} reversal "
             f"({100 * t['reversal_fraction']:.1f}%, 95% CI {100 * t['reversal_ci95'][0]:.1f}-"
             f"{100 * t['reversal_ci95'][1]:.1f}%), elbow-only {t['counts'][ELBOW_REVERSAL]}, "
             f"mean max payload {t['max_payload_mean']:.2f} kg, {t['wall_time']:.0f} s"
             for c, t in table.items()]
    lines.append("reversal solution: " + (f"{solution['payload']:g} kg ({solution['condition']}, "
                                          f"run {solution['run']})" if solution else "none found"))
    m = out.manifest(args, {"conditions": names, "sigma_factor": args.sigma_factor,
                            "noise": [q_std, qd_std], "detector": "q2 > 0 and q3 > 0 in >= 50% of "
                            "the noise-free replay's samples at the run's max payload",
                            "schedule": schedule.as_dict()},
                     {"conditions": table, "solution": solution})
    m["lines"] = lines
    return m
