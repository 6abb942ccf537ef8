"""Figure 3: the coupling C = 2 - [D(W1) + D(W2)] of the best motor program so far against the
trial number, for several payload conditions, 50 runs each.

Payload condition P: the paper's shaping schedule from 0 kg in 0.25 kg steps up to P, then held
at P (one timing + PD block after another, each a fresh search from the best program) until the
run has ``--trials`` trials; P = 0 is the no-payload condition, learning at 0 kg throughout. A run
that fails to lift a payload on its way stops there and drops out of the later statistics.
Condition i (0 kg first) has its own seeds, SEED + 10000 i + run, so conditions are independent.
Every ``--every`` trials each condition is compared with P = 0 by Welch's two-sided t-test on the
runs' C; a solid marker means p < ``--alpha`` (0.01, as in the paper; one test per sampled trial,
no correction for multiplicity). The Mann-Whitney U test is reported alongside in the table.
"""

from __future__ import annotations

import argparse
import csv
import math
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import Output, mann_whitney, welch
from weightlift_ros.model.world import World
from weightlift_ros.run.batch import RunResult, specs
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search.schedule import ShapingSchedule


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--payloads", type=t["floats"]("--payloads", None, 0.0, 20.0),
                   default=[0.0, 1.0, 2.0, 3.0, 4.0], help="payload conditions, kg (0 = no payload)")
    p.add_argument("--trials", type=t["int"]("--trials", 10, 10**6), default=5000,
                   help="trials per run (default 5000: the standard run's length to 4.5 kg)")
    p.add_argument("--every", type=t["int"]("--every", 1, 10**5), default=50,
                   help="sample C every this many trials")
    p.add_argument("--alpha", type=t["float"]("--alpha", 1e-12, 0.5), default=0.01,
                   help="significance level of the per-sample tests against no payload "
                        "(default 0.01, the paper's)")
    p.add_argument("--redraw", action="store_true",
                   help="only draw fig3_effort.png again from the fig3_coupling.csv in --out")


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    if args.redraw:
        return redraw(Path(args.out), schedule)
    out = Output(args.out, "fig3")
    program = imitation_program(world)
    pays = sorted(set(args.payloads))
    if 0.0 not in pays:
        pays = [0.0, *pays]
    grid = np.arange(0, args.trials, args.every)
    coupling: dict[float, np.ndarray] = {}
    effort: dict[float, np.ndarray] = {}
    reached: dict[float, int] = {}
    for i, p in enumerate(pays):
        sch = replace(schedule, max_payload=p)
        # independent samples for the two-sample tests: condition i's runs have seeds
        # SEED + 10000 i + r (common seeds would pair the conditions' runs)
        res = run_many(specs(world, sch, args.runs, args.seed + 10000 * i, program, None,
                             hold_trials=args.trials, trace_every=args.every, label=f"{p:g} kg"),
                       args.workers, progress=not args.no_progress, desc=f"fig3 {p:g} kg")
        coupling[p] = _grid(res, grid, "trace_coupling")
        effort[p] = _grid(res, grid, "trace_best_cost")
        reached[p] = sum(1 for r in res if r.max_payload is not None and r.max_payload >= p - 1e-9)
    rows = []
    sig: dict[str, np.ndarray] = {}
    series = {}
    counts = {}
    # means and tests over the runs still going: a column may be all NaN (nothing left to say)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for p in pays:
            c = coupling[p]
            n = np.sum(~np.isnan(c), axis=0)
            mean = np.nanmean(c, axis=0)
            sem = np.nanstd(c, axis=0, ddof=1) / np.sqrt(np.maximum(n, 1))
            label = "no payload" if p == 0 else f"{p:g} kg"
            series[label] = (mean, np.nan_to_num(sem))
            pw = np.array([welch(_col(c, i), _col(coupling[0.0], i)) if p else math.nan
                           for i in range(len(grid))])
            pm = np.array([mann_whitney(_col(c, i), _col(coupling[0.0], i)) if p else math.nan
                           for i in range(len(grid))])
            if p:
                sig[label] = np.nan_to_num(pw, nan=1.0) < args.alpha
                counts[label] = {"significant_samples": int(sig[label].sum()), "samples": len(grid),
                                 "significant_mwu": int(np.sum(np.nan_to_num(pm, nan=1.0) < args.alpha)),
                                 "first_significant_trial": int(grid[np.argmax(sig[label])])
                                 if sig[label].any() else None}
            for i, tr in enumerate(grid):
                rows.append([p, int(tr), int(n[i]), float(mean[i]), float(np.nanstd(c[:, i], ddof=1))
                             if n[i] > 1 else math.nan, float(pw[i]), float(pm[i]),
                             float(np.nanmean(effort[p][:, i]))])
    out.csv("fig3_coupling.csv", ["payload_kg", "trial", "runs", "C_mean", "C_sd",
                                  "p_welch_vs_0kg", "p_mwu_vs_0kg", "best_cost_mean"], rows)
    plots.curves(grid.astype(float), series, sig, out.file("fig3.png"), "coupling C",
                 f"coupling of the best program ({args.runs} runs per condition; solid: "
                 f"Welch p < {args.alpha:g} vs no payload)")
    e_series = {("no payload" if p == 0 else f"{p:g} kg"): (
        np.nanmean(effort[p], axis=0), np.zeros(len(grid))) for p in pays}
    draw_effort(grid, e_series, pays, schedule, out.file("fig3_effort.png"))
    final = {("no payload" if p == 0 else f"{p:g} kg"): {
        "C_mean_at_end": float(np.nanmean(coupling[p][:, -1])),
        "runs_reaching_payload": reached[p]} for p in pays}
    lines = [f"{k}: C at trial {grid[-1]} = {v['C_mean_at_end']:.3f} "
             f"({v['runs_reaching_payload']}/{args.runs} runs reached the payload)"
             for k, v in final.items()]
    lines += [f"{k}: Welch p < {args.alpha:g} at {v['significant_samples']}/{v['samples']} sampled "
              f"trials (MWU: {v['significant_mwu']}), first at trial {v['first_significant_trial']}"
              for k, v in counts.items()]
    m = out.manifest(args, {"payloads": pays, "trials": args.trials, "every": args.every,
                            "alpha": args.alpha, "test": "Welch two-sided t-test per sampled "
                            "trial vs 0 kg (MWU alongside)", "schedule": schedule.as_dict()},
                     {"final": final, "significance": counts})
    m["lines"] = lines
    return m


def draw_effort(grid: np.ndarray, series: dict[str, tuple[np.ndarray, np.ndarray]],
                pays: list[float], schedule: ShapingSchedule, path: Path) -> Path:
    """The best cost at the current payload: each payload step (every block of timing + PD
    trials, until P) re-measures the best program at the heavier payload, so the curve jumps up
    and learning brings it down again - the teeth end where the condition reaches P (dotted)."""
    block = schedule.trials_per_payload
    reach = {("no payload" if p == 0 else f"{p:g} kg"): block * round(p / schedule.payload_step)
             for p in pays}
    return plots.curves(grid.astype(float), series, None, path,
                        "best cost at the current payload (Nm*s)",
                        f"effort of the best program, mean over runs: payload +"
                        f"{schedule.payload_step:g} kg every {block} trials up to P (dotted), each "
                        f"step re-measured at the heavier payload", vlines=reach)


def redraw(out: Path, schedule: ShapingSchedule) -> dict[str, Any]:
    """fig3_effort.png again from the fig3_coupling.csv in ``out`` (no runs)."""
    with open(out / "fig3_coupling.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    pays = sorted({float(r["payload_kg"]) for r in rows})
    series = {}
    grid = np.array(sorted({int(r["trial"]) for r in rows}))
    for p in pays:
        by = {int(r["trial"]): float(r["best_cost_mean"] or "nan") for r in rows
              if float(r["payload_kg"]) == p}
        series["no payload" if p == 0 else f"{p:g} kg"] = (
            np.array([by.get(int(t), np.nan) for t in grid]), np.zeros(len(grid)))
    draw_effort(grid, series, pays, schedule, out / "fig3_effort.png")
    return {"wall_time_s": 0.0, "files": ["fig3_effort.png"], "lines": ["redrawn from the CSV"]}


def _grid(res: list[RunResult], grid: np.ndarray, key: str) -> np.ndarray:
    """runs x grid values; NaN after a run stopped."""
    a = np.full((len(res), len(grid)), np.nan)
    for i, r in enumerate(res):
        vals = getattr(r, key)
        pos = {t: v for t, v in zip(r.trace_trials, vals, strict=True)}
        for j, t in enumerate(grid):
            if int(t) in pos:
                a[i, j] = pos[int(t)]
    return a


def _col(a: np.ndarray, i: int) -> np.ndarray:
    c = a[:, i]
    return c[~np.isnan(c)]
