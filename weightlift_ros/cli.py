"""``weightlift``: the command line of the core (and, through registered modules, of the rest).

Bad input is one line on stderr naming the field and the allowed range, exit code 2, and nothing
written.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

from .config import ConfigError
from .model import PAYLOAD_RANGE, SEED_RANGE, World
from .motor_program import MotorProgram, coupling
from .noise import NOISE_STD_RANGE, SensorNoise
from .shaping import ShapingSchedule

# Modules that add their own sub-commands: each has ``register(subparsers)``.
EXTENSIONS = ("weightlift_ros.bagtools", "weightlift_ros.graph", "weightlift_ros.experiments",
              "weightlift_ros.calibration")

CAPACITY_STEP = 0.05


class InputError(ValueError):
    pass


def fail(msg: str) -> NoReturn:
    print(f"weightlift: error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def payload_type(name: str) -> Callable[[str], float]:
    """An argparse type for a payload in kg; errors name the option ``name``."""
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number in kg, got {s!r}") from None
        if not (math.isfinite(v) and PAYLOAD_RANGE[0] <= v <= PAYLOAD_RANGE[1]):
            raise argparse.ArgumentTypeError(
                f"{name}: {s} is outside the allowed range "
                f"[{PAYLOAD_RANGE[0]:g}, {PAYLOAD_RANGE[1]:g}] kg")
        return v
    return parse


payload_arg = payload_type("--payload")


def int_arg(name: str, lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type for an integer in [lo, hi]; errors name the option ``name``."""
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {s!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name}: {v} is outside the allowed range [{lo}, {hi}]")
        return v
    return parse


def float_arg(name: str, lo: float, hi: float) -> Callable[[str], float]:
    """An argparse type for a finite number in [lo, hi]; errors name the option ``name``."""
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {s!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{name}: {s} is outside the allowed range [{lo:g}, {hi:g}]")
        return v
    return parse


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


def add_world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", default="arm.yaml", help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--arena", default="arena.yaml", help="arena parameter file (default: config/arena.yaml)")
    p.add_argument("--no-obstacles", action="store_true", help="drop every obstacle rectangle")
    p.add_argument("--noise", type=noise_arg, default=None, metavar="Q_STD[,QD_STD]",
                   help="sensor noise std on measured q (rad) and qd (rad/s)")
    p.add_argument("--noise-seed", type=int_arg("--noise-seed", *SEED_RANGE), default=0)


def world_from(args: argparse.Namespace) -> World:
    try:
        return World.load(args.arm, args.arena, obstacles=not args.no_obstacles)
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
        from .trial import imitation_program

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


# --- commands -----------------------------------------------------------------------------------
def cmd_trial(args: argparse.Namespace) -> int:
    from .trial import run_trial

    world = world_from(args)
    program = policy_from(world, args.policy)
    trial = run_trial(world, program, args.payload, noise_from(args))
    r = trial.result
    obj = {**r.as_dict(), "payload": args.payload, "policy": args.policy,
           "coupling": coupling(program.gains)}
    emit(args, obj, f"{r.outcome}: cost {r.cost:.3f} Nm*s after {r.duration:.3f} s "
                    f"(effort {r.effort:.3f} Nm*s) at {args.payload:g} kg")
    return 0


def cmd_imitate(args: argparse.Namespace) -> int:
    from .trial import imitate

    world = world_from(args)
    im = imitate(world)
    r = im.trial.result
    obj = {"switch_times": im.switch_times, **r.as_dict()}
    ts = ", ".join(f"t{i + 1}* = {t:.3f} s" for i, t in enumerate(im.switch_times))
    emit(args, obj, f"imitation trial: {ts}; {r.outcome}, cost {r.cost:.3f} Nm*s")
    return 0 if im.complete else 1


def capacity(world: World, program: MotorProgram, noise: SensorNoise | None = None,
             step: float = CAPACITY_STEP, limit: float = 20.0) -> tuple[float | None, float | None]:
    """(heaviest payload p on the step grid such that every payload 0..p lifts, first failing
    payload); the first is None when 0 kg fails already."""
    from .kernel import Kernel

    kernel = Kernel(world)
    best: float | None = None
    k = 0
    while True:
        p = round(k * step, 9)
        if p > limit + 1e-9:
            return best, None
        if not kernel.evaluate(program, p, noise)[0].success:
            return best, p
        best = p
        k += 1


def cmd_capacity(args: argparse.Namespace) -> int:
    world = world_from(args)
    program = policy_from(world, args.policy)
    cap, first_fail = capacity(world, program, noise_from(args), limit=args.max_payload)
    obj = {"capacity": cap, "first_failure": first_fail, "step": CAPACITY_STEP, "policy": args.policy}
    emit(args, obj, f"capacity: {'nothing' if cap is None else f'{cap:.2f} kg'}"
                    f" (first failure at {first_fail} kg)")
    return 0


def schedule_from(args: argparse.Namespace) -> ShapingSchedule:
    """``--schedule FILE`` with ``--max-payload`` as an optional cap over it."""
    try:
        schedule = ShapingSchedule.load(args.schedule)
    except ConfigError as e:
        fail(str(e))
    if args.max_payload is not None:
        schedule = replace(schedule, max_payload=args.max_payload)
    return schedule


def cmd_learn(args: argparse.Namespace) -> int:
    from .learn import Progress, learn_run

    world = world_from(args)
    schedule = schedule_from(args)
    noise = noise_from(args)
    from .parallel import run_many, run_noise, specs
    from .trial import imitation_program

    program = imitation_program(world)
    out = Path(args.out) if args.out else None
    t0 = time.monotonic()
    results = []
    if args.workers > 1:
        # run r: seed + r and its own noise seed, on a process pool (weightlift_ros/parallel.py)
        results = [r.summary for r in run_many(
            specs(world, schedule, args.runs, args.seed, program, noise, out), args.workers)]
    for run in range(args.runs if args.workers == 1 else 0):
        progress = Progress(sys.stderr, label="")
        s = learn_run(world, schedule, args.seed + run, run, out, program=program,
                      noise=run_noise(noise, run), progress=progress)
        results.append(s)
    wall = time.monotonic() - t0
    pays = [s["max_payload"] for s in results]
    trials = sum(s["trials"] for s in results)
    summary = {"runs": args.runs, "max_payload": pays, "trials": trials, "wall_time": wall,
               "trials_per_second": trials / wall if wall > 0 else None,
               "end_reasons": [s["end_reason"] for s in results], "out": str(out) if out else None}
    emit(args, summary, "\n".join(
        [f"run {i}: max payload {p} kg after {s['trials']} trials ({s['end_reason']})"
         for i, (p, s) in enumerate(zip(pays, results, strict=True))]
        + [f"{args.runs} run(s), {trials} trials in {wall:.1f} s ({trials / max(wall, 1e-9):.0f} trials/s)"]))
    return 0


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


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="weightlift", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("trial", help="run one trial and judge it")
    add_world_args(p)
    p.add_argument("--policy", default="imitation", help="single-pd, imitation or a policy JSON file")
    p.add_argument("--payload", type=payload_arg, default=0.0,
                   help=f"kg at the tip, in [{PAYLOAD_RANGE[0]:g}, {PAYLOAD_RANGE[1]:g}]")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_trial)

    p = sub.add_parser("imitate", help="the imitation trial: print t1*, t2*")
    add_world_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_imitate)

    p = sub.add_parser("capacity", help=f"heaviest payload a fixed policy lifts, to {CAPACITY_STEP} kg")
    add_world_args(p)
    p.add_argument("--policy", default="imitation")
    p.add_argument("--max-payload", type=payload_type("--max-payload"), default=20.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_capacity)

    p = sub.add_parser("learn", help="shaping runs in-process")
    add_world_args(p)
    p.add_argument("--runs", type=int_arg("--runs", 1, 10000), default=1)
    p.add_argument("--seed", type=int_arg("--seed", *SEED_RANGE), default=1)
    p.add_argument("--schedule", default="learning.yaml", help="schedule parameter file")
    p.add_argument("--max-payload", type=payload_type("--max-payload"), default=None,
                   help="cap the schedule (kg)")
    p.add_argument("--out", default=None, help="output folder (resumes a run found there)")
    p.add_argument("--workers", type=int_arg("--workers", 1, 64), default=1,
                   help="processes running runs in parallel (results do not depend on it)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_learn)

    for name in EXTENSIONS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        mod.register(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, ConfigError) as e:
        fail(str(e))


if __name__ == "__main__":
    raise SystemExit(main())
