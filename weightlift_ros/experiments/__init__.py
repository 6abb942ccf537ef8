"""``weightlift experiment NAME``: the paper's experiments (Figures 2-5, the reversal statistics)
and the optimizer comparison, each writing PNG plots, CSV tables and a NAME.json manifest
(protocol, command, wall time, numbers) under ``--out``."""

from __future__ import annotations

import argparse
import importlib
import json
import math
from pathlib import Path
from typing import Any

from weightlift_ros.app.args import (
    add_backend_args,
    add_world_args,
    fail,
    float_arg,
    int_arg,
    schedule_from,
    world_from,
)
from weightlift_ros.model.units import PAYLOAD_RANGE, SEED_RANGE, outside

NAMES = {
    "fig2": "configuration-space trajectories: single PD, imitation, learned 4.5 kg, reversal",
    "fig3": "coupling C against trial for payload conditions, significance against 0 kg",
    "fig4": "strobe of a reversal solution every 0.1 s in the arena",
    "fig5": "maximum payload after learning: standard, extra via point, reversal via points",
    "reversal": "how often runs find the reversal solution (sensor noise, large sigma)",
    "optimizers": "SRS against CMA-ES, sep-CMA-ES and the (1+1)-ES on the paper's schedule",
    "pursuit": "one long CMA-ES PD search: which parameters it widens, shoulder reversal, C",
    "bounds": "the baseline pair: straight-arm energy bound, quasi-static path bound, PD work",
    "chatter": "the 1 ms PD chatter: sign flips, PD3 settling, effort, capacities at dt/k",
}


def _floats(name: str, n: int | None, lo: float, hi: float) -> Any:
    def parse(s: str) -> list[float]:
        try:
            v = [float(x) for x in s.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected comma-separated numbers, got {s!r}") from None
        if (n is not None and len(v) != n) or not v:
            want = n if n is not None else "one or more"
            raise argparse.ArgumentTypeError(
                f"{name}: expected {want} comma-separated numbers, got {s!r}")
        if not all(math.isfinite(x) and lo <= x <= hi for x in v):
            raise argparse.ArgumentTypeError(outside(name, s, lo, hi))
        return v
    return parse


def register(subparsers: Any) -> None:
    from weightlift_ros.run.parallel import default_workers

    p = subparsers.add_parser("experiment", help="the paper's experiments (Figures 2-5) and more")
    sub = p.add_subparsers(dest="experiment", required=True, parser_class=type(p))
    for name, help_ in NAMES.items():
        e = sub.add_parser(name, help=help_, description=help_)
        add_world_args(e)
        e.add_argument("--runs", type=int_arg("--runs", 1, 100000), default=50,
                       help="learning runs per condition (default 50, the paper's)")
        e.add_argument("--out", default=f"results/{name}",
                       help=f"output folder (default: results/{name}, the committed results: a "
                            f"folder that holds them already is refused without --overwrite)")
        e.add_argument("--overwrite", action="store_true",
                       help="replace the results the output folder holds")
        e.add_argument("--workers", type=int_arg("--workers", 1, 64), default=default_workers(),
                       help="processes running runs in parallel (results do not depend on it)")
        add_backend_args(e)
        e.add_argument("--seed", type=int_arg("--seed", *SEED_RANGE), default=1,
                       help="run r of a condition has seed SEED + r")
        e.add_argument("--schedule", default="learning.yaml", help="schedule parameter file")
        e.add_argument("--max-payload", type=float_arg("--max-payload", *PAYLOAD_RANGE), default=None,
                       help="cap the schedule (kg; default: the schedule's)")
        e.add_argument("--no-progress", action="store_true", help="no progress bars")
        e.add_argument("--json", action="store_true", help="print the manifest as JSON")
        mod = importlib.import_module(f"{__name__}.{_module(name)}")
        mod.add_args(e, {"int": int_arg, "float": float_arg, "floats": _floats})
        e.set_defaults(func=_run, experiment_module=_module(name))


def _module(name: str) -> str:
    return "optimizers_cmp" if name == "optimizers" else name


def _run(args: argparse.Namespace) -> int:
    from weightlift_ros.run.parallel import using_backend

    manifest_file = Path(args.out) / f"{args.experiment}.json"
    if manifest_file.exists() and not args.overwrite:
        # results/NAME is in git: a long sweep must not replace it unasked
        fail(f"--out: {args.out} already holds {args.experiment}'s results ({manifest_file}); "
             f"give --out DIR for a new folder, or --overwrite to replace them")
    schedule = schedule_from(args)
    world = world_from(args)
    mod = importlib.import_module(f"{__name__}.{args.experiment_module}")
    with using_backend(args.backend, args.address, args.workers):
        manifest: dict[str, Any] = mod.run(args, world, schedule)
    if args.json:
        print(json.dumps(manifest, default=str))
    else:
        print(f"{args.experiment}: {manifest['wall_time_s']:.1f} s wall; wrote "
              f"{', '.join(manifest['files'])} in {args.out}")
        for line in manifest.get("lines", []):
            print(f"  {line}")
    return 0
