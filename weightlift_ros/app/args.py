"""The command line's argument types and shared options: each bad value is one line naming the
option and its allowed range (exit code 2)."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import NOISE_STD_RANGE, PAYLOAD_RANGE, SEED_RANGE, outside
from weightlift_ros.model.world import SUBSTEPS_RANGE, World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.noise import SensorNoise


def fail(msg: str) -> NoReturn:
    print(f"weightlift: error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def number_arg(name: str, lo: float, hi: float, kind: type = float,
               unit: str = "") -> Callable[[str], Any]:
    """An argparse type for a finite number (``kind``: float or int) in [lo, hi]; errors name the
    option ``name`` and its range."""
    what = "an integer" if kind is int else f"a number{' in ' + unit if unit else ''}"

    def parse(s: str) -> Any:
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected {what}, got {s!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(outside(name, s, lo, hi, unit))
        return v
    return parse


def payload_type(name: str) -> Callable[[str], float]:
    """An argparse type for a payload in kg."""
    return number_arg(name, *PAYLOAD_RANGE, unit="kg")


def int_arg(name: str, lo: int, hi: int) -> Callable[[str], int]:
    return number_arg(name, lo, hi, int)


def float_arg(name: str, lo: float, hi: float) -> Callable[[str], float]:
    return number_arg(name, lo, hi)


payload_arg = payload_type("--payload")


def choices_from(option: str, text: str, allowed: Sequence[str]) -> list[str]:
    """A comma-separated list of names, each one of ``allowed`` (the error names the option)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        fail(f"{option}: {','.join(bad) or 'nothing'} is not among {', '.join(sorted(allowed))}")
    return names


def noise_arg(s: str) -> tuple[float, float]:
    parts = s.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--noise: expected Q_STD[,QD_STD], got {s!r}") from None
    if len(vals) == 1:
        vals = [vals[0], vals[0]]
    lo, hi = NOISE_STD_RANGE
    if len(vals) != 2 or not all(math.isfinite(v) and lo <= v <= hi for v in vals):
        raise argparse.ArgumentTypeError(f"--noise: {s} is outside the allowed range: Q_STD[,QD_STD], "
                                         f"each in [{lo:g}, {hi:g}] (rad, rad/s)")
    return vals[0], vals[1]


JSON_HELP = "print the result as one JSON object instead of text"


def add_world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", default="arm.yaml", help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--arena", default="arena.yaml", help="arena parameter file (default: config/arena.yaml)")
    p.add_argument("--no-obstacles", action="store_true", help="drop every obstacle rectangle")
    p.add_argument("--noise", type=noise_arg, default=None, metavar="Q_STD[,QD_STD]",
                   help="sensor noise std on measured q (rad) and qd (rad/s)")
    p.add_argument("--noise-seed", type=int_arg("--noise-seed", *SEED_RANGE), default=0,
                   help=f"seed of the sensor noise stream with --noise, in [{SEED_RANGE[0]}, "
                        f"{SEED_RANGE[1]}] (default 0; each run of several derives its own)")
    p.add_argument("--substeps", type=int_arg("--substeps", *SUBSTEPS_RANGE), default=None,
                   metavar="K", help="controller and Euler at dt/K in-process (default: arm.substeps "
                   "of the arm file, 1 = the paper; docs/model.md)")


def add_backend_args(p: argparse.ArgumentParser) -> None:
    """--backend and --address: where the runs of a sweep run (run/parallel.py)."""
    p.add_argument("--backend", choices=("pool", "ray"), default="pool",
                   help="pool: a local process pool (default); ray: Ray tasks (pip install .[ray])")
    p.add_argument("--address", default=None,
                   help="with --backend ray: an existing Ray cluster (e.g. auto or HOST:6379); "
                        "default: a local Ray with --workers CPUs")


def world_from(args: argparse.Namespace) -> World:
    try:
        world = World.load(args.arm, args.arena, obstacles=not args.no_obstacles)
        k = getattr(args, "substeps", None)
        return world if k is None else world.with_substeps(k)
    except ConfigError as e:
        fail(str(e))


def noise_from(args: argparse.Namespace) -> SensorNoise | None:
    if args.noise is None:
        return None
    return SensorNoise(args.noise[0], args.noise[1], args.noise_seed)


def policy_from(world: World, spec: str) -> MotorProgram:
    if spec == "single-pd":
        return MotorProgram.single_pd(world)
    if spec == "imitation":
        from weightlift_ros.engine.imitation import imitation_program

        return imitation_program(world)
    path = Path(spec)
    if not path.is_file():
        fail(f"--policy: expected single-pd, imitation or a policy JSON file; no file {spec!r}")
    try:
        return MotorProgram.load(path)
    except ValueError as e:
        fail(f"--policy {spec}: {e}")


def emit(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    print(json.dumps(obj) if args.json else text)


def schedule_from(args: argparse.Namespace) -> ShapingSchedule:
    """``--schedule FILE`` with ``--max-payload`` as an optional cap over it."""
    try:
        schedule = ShapingSchedule.load(args.schedule)
    except ConfigError as e:
        fail(str(e))
    if args.max_payload is not None:
        schedule = replace(schedule, max_payload=args.max_payload)
    return schedule


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is the one line that names the field (exit code 2)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # argparse takes "-inf" or "-0.1,0.2" for an option and says only "expected one argument";
        # read them as values, so that the type check can name the allowed range
        self._negative_number_matcher = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)

    def error(self, message: str) -> NoReturn:
        message = message.replace("argument --", "--")
        # "--payload: --payload: ..." when our own type function named the field already
        head, _, rest = message.partition(": ")
        if rest.startswith(head + ":"):
            message = rest
        if message.startswith("unrecognized arguments"):
            message += " (the allowed options: weightlift COMMAND --help)"
        fail(message)
