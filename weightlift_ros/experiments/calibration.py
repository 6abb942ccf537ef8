"""``weightlift calibrate``: the paper's baseline numbers (§3.1) for the model and its variants.

The paper gives no obstacle geometry and leaves the Euler variant, the convergence threshold and
the contact model open. This computes, for the configured world and for documented variants of it
- each a :class:`~weightlift_ros.model.world.World` built with ``dataclasses.replace``, the physics
untouched - the baseline table of docs/calibration.md:

* the single goal PD (W = I) without obstacles at 0, 0.25, 0.5, 0.75 and 1 kg, and its capacity;
* the same policy in the arena at 0 kg (the paper: it sweeps through the striped obstacle);
* the imitation trial at 0 kg (t1*, t2*, cost, outcome);
* the capacity of the imitation program (PD1 until t1*, PD2 until t2*, then PD3), the program
  learning starts from, and of the closed-loop via-point policy (PD1 until converged, then PD2,
  re-run at each payload) - the paper's "convergence first to the via point and then to the goal
  extends the payload capacity to about 2 kg" can be read either way.

Each row's gap to the paper is a number (kg, or 0/1 for a pass/fail row); a variant is proposed
as the new default only if it is closer to the paper than the configured world on every row.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from weightlift_ros.app.args import JSON_HELP, fail, int_arg
from weightlift_ros.engine.imitation import imitate
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import SUBSTEPS_RANGE, World
from weightlift_ros.policy.imitation import ImitationPolicy
from weightlift_ros.policy.motor_program import MotorProgram

SINGLE_PD_PAYLOADS = (0.0, 0.25, 0.5, 0.75, 1.0)
STEP = 0.05                  # kg, the capacity grid (as `weightlift capacity`)
SCAN_LIMIT = 3.0             # kg; past the paper's 2 kg, to see payloads lifted above a failure

# The paper's §3.1, as numbers. Single PD: lifts 0 kg, "fails with payloads as small as 0.5 kg"
# (0.25 kg is not stated); arena: the direct path fails on the obstacle; imitation trial: succeeds
# at 0 kg; via point then goal: "about 2 kg".
PAPER: dict[str, Any] = {
    "single_pd_no_obstacles": {"0.0": "goal", "0.5": "fail", "0.75": "fail", "1.0": "fail"},
    "single_pd_first_failure_max": 0.5,
    "single_pd_arena": "contact:striped_obstacle",
    "imitation_outcome": "goal",
    "imitation_capacity": 2.0,
}

ROWS = ("single_pd", "single_pd_arena", "imitation_0kg", "imitation_program_capacity",
        "via_point_policy_capacity")


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    world: World


def _support(world: World, rect: tuple[float, float, float, float]) -> World:
    names = world.arena.names
    if "support_structure" not in names:
        return world
    rects = list(world.arena.rects)
    rects[names.index("support_structure")] = rect
    return replace(world, arena=replace(world.arena, rects=tuple(rects)))


def variants(base: World) -> list[Variant]:
    """The configured world first, then one documented change at a time, then combinations."""
    arm, arena, prog = base.arm, base.arena, base.program
    out = [Variant("baseline", "config/arm.yaml + config/arena.yaml as configured", base)]
    other = "semi_implicit" if arm.integrator == "explicit" else "explicit"
    out.append(Variant(other, f"Euler {other.replace('_', '-')} instead of {arm.integrator}",
                       replace(base, arm=replace(arm, integrator=other))))
    for deg in (1.0, 2.0, 10.0):
        if not math.isclose(math.radians(deg), prog.convergence_threshold):
            out.append(Variant(f"threshold_{deg:g}deg", f"convergence threshold {deg:g} deg",
                               replace(base, program=replace(prog, convergence_threshold=math.radians(deg)))))
    for r in (0.0, 0.05, 0.1):
        if not math.isclose(r, arena.link_radius):
            label = "segments (radius 0)" if r == 0 else f"capsules of radius {r:g} m"
            out.append(Variant(f"radius_{r:g}", f"links as {label}",
                               replace(base, arena=replace(arena, link_radius=r))))
    if "support_structure" in arena.names:
        x0, x1, y0, y1 = arena.rects[arena.names.index("support_structure")]
        out.append(Variant("post_lower", f"support post top at y = {y1 - 0.5:g} m (not {y1:g})",
                           _support(base, (x0, x1, y0, y1 - 0.5))))
        out.append(Variant("post_right", f"support post at x = [{x0 + 0.5:g}, {x1 + 0.5:g}] m",
                           _support(base, (x0 + 0.5, x1 + 0.5, y0, y1))))
        out.append(Variant("no_post", "no support structure (striped obstacle only)",
                           replace(base, arena=replace(
                               arena, names=tuple(n for n in arena.names if n != "support_structure"),
                               rects=tuple(r for n, r in zip(arena.names, arena.rects, strict=True)
                                           if n != "support_structure")))))
    seg = replace(arena, link_radius=0.0)
    out.append(Variant(f"radius_0+{other}", f"segments and Euler {other.replace('_', '-')}",
                       replace(base, arm=replace(arm, integrator=other), arena=seg)))
    return out


# --- the rows ------------------------------------------------------------------------------------
def _scan(lifts: Callable[[float], tuple[bool, str]], limit: float = SCAN_LIMIT) -> dict[str, Any]:
    """Capacity on the STEP grid: the heaviest p with every payload 0..p lifted, the first failure
    and its outcome, and every grid payload up to ``limit`` that lifts."""
    capacity: float | None = None
    first: float | None = None
    first_outcome: str | None = None
    lifted = []
    for k in range(round(limit / STEP) + 1):
        p = round(k * STEP, 9)
        ok, outcome = lifts(p)
        if ok:
            lifted.append(p)
            if first is None:
                capacity = p
        elif first is None:
            first, first_outcome = p, outcome
    return {"capacity": capacity, "first_failure": first, "first_failure_outcome": first_outcome,
            "heaviest_lifted": lifted[-1] if lifted else None, "lifted": lifted}


def baseline_rows(world: World) -> dict[str, Any]:
    bare = replace(world, arena=world.arena.without_obstacles())
    single = MotorProgram.single_pd(world)
    kb = Kernel(bare)
    rows: dict[str, Any] = {}
    rows["single_pd_no_obstacles"] = {
        f"{m:g}": _result(kb.evaluate(single, m)[0]) for m in SINGLE_PD_PAYLOADS}

    def single_lifts(m: float) -> tuple[bool, str]:
        r = kb.evaluate(single, m)[0]
        return r.success, r.outcome

    rows["single_pd_capacity"] = _scan(single_lifts, limit=2.0)
    rows["single_pd_arena"] = _result(Kernel(world).evaluate(single, 0.0)[0])
    im = imitate(world)
    rows["imitation"] = {"switch_times": im.switch_times, **_result(im.trial.result),
                         "complete": im.complete}
    if im.complete:
        program = MotorProgram.initial(world, im.switch_times)
        k = Kernel(world)

        def program_lifts(m: float) -> tuple[bool, str]:
            r = k.evaluate(program, m)[0]
            return r.success, r.outcome

        rows["imitation_program_capacity"] = _scan(program_lifts)
    else:
        rows["imitation_program_capacity"] = None

    def policy_lifts(m: float) -> tuple[bool, str]:
        r = run_trial(world, ImitationPolicy.for_world(world), m).result
        return r.success, r.outcome

    rows["via_point_policy_capacity"] = _scan(policy_lifts)
    return rows


def _result(r: Any) -> dict[str, Any]:
    return {"outcome": r.outcome, "cost": r.cost, "duration": r.duration}


def gaps(rows: dict[str, Any]) -> dict[str, float]:
    """Each row's distance to the paper: kg for capacities, 0 (matches) or 1 for outcomes."""
    single = rows["single_pd_no_obstacles"]
    first = rows["single_pd_capacity"]["first_failure"]
    g_single = (0.0 if single["0"]["outcome"] == "goal" else 1.0) + (
        max(0.0, (first if first is not None else 2.0 + STEP) - PAPER["single_pd_first_failure_max"]))
    arena = 0.0 if rows["single_pd_arena"]["outcome"] == PAPER["single_pd_arena"] else 1.0
    im = 0.0 if rows["imitation"]["outcome"] == "goal" and rows["imitation"]["complete"] else 1.0
    target = float(PAPER["imitation_capacity"])

    def cap_gap(row: dict[str, Any] | None) -> float:
        if row is None or row["capacity"] is None:
            return target
        return abs(row["capacity"] - target)

    return {"single_pd": round(g_single, 9), "single_pd_arena": arena, "imitation_0kg": im,
            "imitation_program_capacity": round(cap_gap(rows["imitation_program_capacity"]), 9),
            "via_point_policy_capacity": round(cap_gap(rows["via_point_policy_capacity"]), 9)}


def calibrate(base: World, only: list[str] | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    out: list[dict[str, Any]] = []
    for var in variants(base):
        if only and var.name not in only and var.name != "baseline":
            continue
        rows = baseline_rows(var.world)
        out.append({"name": var.name, "description": var.description, "rows": rows,
                    "gaps": gaps(rows)})
        if progress is not None:
            progress(f"calibrate: {var.name} done")
    base_gaps = out[0]["gaps"]
    every, pareto = [], []
    for v in out[1:]:
        g = v["gaps"]
        if all(g[r] < base_gaps[r] for r in ROWS):
            every.append(v["name"])
        if all(g[r] <= base_gaps[r] for r in ROWS) and any(g[r] < base_gaps[r] for r in ROWS):
            pareto.append(v["name"])
    for v in out:
        v["total_gap"] = round(sum(v["gaps"].values()), 9)
    least = min(v["total_gap"] for v in out)
    closest = [v["name"] for v in out if v["total_gap"] == least]
    # the default changes only for a variant closer to the paper on every row
    change = min((v for v in out if v["name"] in every), key=lambda v: v["total_gap"], default=None)
    return {"paper": PAPER, "rows": list(ROWS), "variants": out,
            "proposal": {"closest_overall": closest, "better_on_every_row": every,
                         "no_row_worse_one_better": pareto,
                         "change_default_to": change["name"] if change else None}}


# --- text --------------------------------------------------------------------------------------
def _fmt_cap(row: dict[str, Any] | None) -> str:
    if row is None:
        return "n/a"
    cap = "none" if row["capacity"] is None else f"{row['capacity']:.2f}"
    s = f"{cap} kg (fails {row['first_failure']} kg: {row['first_failure_outcome']})"
    if row["heaviest_lifted"] is not None and row["heaviest_lifted"] != row["capacity"]:
        s += f"; lifts up to {row['heaviest_lifted']:.2f} kg off and on"
    return s


def markdown(report: dict[str, Any]) -> str:
    """The variant table of docs/calibration.md."""
    head = ("| variant | single PD, no obstacles: 0 / 0.25 / 0.5 / 0.75 / 1 kg | single PD capacity "
            "| single PD in arena | imitation t1*, t2*, cost | imitation program capacity "
            "| via-point policy capacity | gaps |")
    lines = [head, "|" + "---|" * 8]
    for v in report["variants"]:
        r = v["rows"]
        single = " / ".join("ok" if x["outcome"] == "goal" else x["outcome"]
                            for x in r["single_pd_no_obstacles"].values())
        im = r["imitation"]
        ts = ", ".join(f"{t:.3f}" for t in im["switch_times"])
        g = v["gaps"]
        gap = " / ".join(f"{g[k]:g}" for k in ROWS)
        lines.append(
            f"| {v['name']} | {single} | {_fmt_cap(r['single_pd_capacity'])} "
            f"| {r['single_pd_arena']['outcome']} | {ts} s, {im['cost']:.2f} Nm*s ({im['outcome']}) "
            f"| {_fmt_cap(r['imitation_program_capacity'])} | {_fmt_cap(r['via_point_policy_capacity'])} "
            f"| {gap} (sum {v['total_gap']:g}) |")
    return "\n".join(lines) + "\n"


def text(report: dict[str, Any]) -> str:
    out = [markdown(report)]
    p = report["proposal"]
    out.append(f"closest to the paper (least summed gap): {', '.join(p['closest_overall'])}")
    out.append(f"better than the configured world on every row: "
               f"{', '.join(p['better_on_every_row']) or 'none'}; no row worse and one better: "
               f"{', '.join(p['no_row_worse_one_better']) or 'none'}")
    out.append(f"change the default to: {p['change_default_to'] or 'no (keep the configured world)'}")
    return "\n".join(out)


# --- CLI -----------------------------------------------------------------------------------------
def cmd_calibrate(args: argparse.Namespace) -> int:
    from weightlift_ros.model.errors import ConfigError

    try:
        base = World.load(args.arm, args.arena)
        if args.substeps is not None:
            base = base.with_substeps(args.substeps)
    except ConfigError as e:
        fail(str(e))
    names = [v.name for v in variants(base)]
    only = None
    if args.only:
        only = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in only if n not in names]
        if unknown:
            fail(f"--only: unknown variant {unknown[0]!r}; allowed: {', '.join(names)}")
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        fail(f"--out: {out} exists and is not a folder")
    report = calibrate(base, only, progress=lambda s: print(s, file=sys.stderr, flush=True))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "calibration.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n",
                                              encoding="utf-8")
        (out / "calibration.md").write_text(markdown(report), encoding="utf-8")
    print(json.dumps(report) if args.json else text(report))
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("calibrate", help="the paper's baseline table for the model and its variants")
    p.add_argument("--arm", default="arm.yaml", help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--arena", default="arena.yaml", help="arena parameter file (default: config/arena.yaml)")
    p.add_argument("--substeps", type=int_arg("--substeps", *SUBSTEPS_RANGE), default=None,
                   metavar="K", help="controller and Euler at dt/K (default: arm.substeps; "
                   "docs/model.md)")
    p.add_argument("--only", default=None, metavar="NAME[,NAME]",
                   help="compute only these variants (the configured baseline always)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="also write DIR/calibration.json and DIR/calibration.md")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_calibrate)
