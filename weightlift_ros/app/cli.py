"""``weightlift``: the command line of the core (and, through registered modules, of the rest).

Bad input is one line on stderr naming the field and the allowed range, exit code 2, and nothing
written.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from weightlift_ros import __version__, experiments
from weightlift_ros.app import bagtools, description, graph, view
from weightlift_ros.app.args import (
    JSON_HELP,
    Parser,
    add_backend_args,
    add_world_args,
    emit,
    fail,
    int_arg,
    noise_from,
    payload_arg,
    payload_type,
    policy_from,
    schedule_from,
    world_from,
)
from weightlift_ros.experiments import calibration, run_plots
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import PAYLOAD_RANGE, SEED_RANGE
from weightlift_ros.model.world import World
from weightlift_ros.policy.coupling import coupling
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio.errors import BagError
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.records import is_output_error, output_error
from weightlift_ros.search.schedule import schedule_file_parameters
from weightlift_ros.sim.noise import SensorNoise

CAPACITY_STEP = 0.05


# --- commands -----------------------------------------------------------------------------------
def world_and_policy(args: argparse.Namespace) -> tuple[World, MotorProgram]:
    world = world_from(args)
    return world, policy_from(world, args.policy)


def cmd_trial(args: argparse.Namespace) -> int:
    from weightlift_ros.engine.trial import run_trial

    world, program = world_and_policy(args)
    r = run_trial(world, program, args.payload, noise_from(args)).result
    obj = {**r.as_dict(), "payload": args.payload, "policy": args.policy,
           "coupling": coupling(program.gains)}
    emit(args, obj, f"{r.outcome}: cost {r.cost:.3f} Nm*s after {r.duration:.3f} s "
                    f"(effort {r.effort:.3f} Nm*s) at {args.payload:g} kg")
    return 0


def cmd_imitate(args: argparse.Namespace) -> int:
    from weightlift_ros.engine.imitation import imitate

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
    from weightlift_ros.engine.kernel import Kernel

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
    world, program = world_and_policy(args)
    cap, first_fail = capacity(world, program, noise_from(args), limit=args.max_payload)
    obj = {"capacity": cap, "first_failure": first_fail, "step": CAPACITY_STEP, "policy": args.policy}
    emit(args, obj, f"capacity: {'nothing' if cap is None else f'{cap:.2f} kg'}"
                    f" (first failure at {first_fail} kg)")
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    from weightlift_ros.run.learn import Progress, learn_run

    world = world_from(args)
    schedule = schedule_from(args)
    noise = noise_from(args)
    from weightlift_ros.engine.imitation import imitation_program
    from weightlift_ros.run.batch import run_noise, specs
    from weightlift_ros.run.parallel import check_backend, run_many

    seed = args.seed if args.seed is not None else int(schedule_file_parameters(args.schedule)["seed"])
    check_backend(args.backend, args.address)
    program = imitation_program(world)
    out = Path(args.out) if args.out else None
    t0 = time.monotonic()
    results = []
    many = args.workers > 1 or args.backend != "pool"
    if many:
        # run r: seed + r and its own noise seed, on a process pool or Ray (run/parallel.py)
        results = [r.summary for r in run_many(
            specs(world, schedule, args.runs, seed, program, noise, out), args.workers,
            backend=args.backend, address=args.address)]
    for run in range(0 if many else args.runs):
        progress = Progress(sys.stderr, label="")
        s = learn_run(world, schedule, seed + run, run, out, program=program,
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
    if out is not None:
        run_plots.announce(out, sys.stderr if args.json else sys.stdout)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="weightlift", description=__doc__)
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                    help="print the package's version and exit")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("trial", help="run one trial and judge it")
    add_world_args(p)
    p.add_argument("--policy", default="imitation", help="single-pd, imitation or a policy JSON file")
    p.add_argument("--payload", type=payload_arg, default=0.0,
                   help=f"kg at the tip, in [{PAYLOAD_RANGE[0]:g}, {PAYLOAD_RANGE[1]:g}]")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_trial)

    p = sub.add_parser("imitate", help="the imitation trial: print t1*, t2*")
    add_world_args(p)
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_imitate)

    p = sub.add_parser("capacity", help=f"heaviest payload a fixed policy lifts, to {CAPACITY_STEP} kg")
    add_world_args(p)
    p.add_argument("--policy", default="imitation",
                   help="single-pd, imitation (default) or a policy JSON file")
    p.add_argument("--max-payload", type=payload_type("--max-payload"), default=20.0,
                   help="kg: stop searching there (default 20)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_capacity)

    p = sub.add_parser("learn", help="shaping runs in-process")
    add_world_args(p)
    p.add_argument("--runs", type=int_arg("--runs", 1, 10000), default=1,
                   help="independent shaping runs, in [1, 10000] (default 1)")
    p.add_argument("--seed", type=int_arg("--seed", *SEED_RANGE), default=None,
                   help="seed of run 0 (run r: seed + r); default: the schedule file's seed")
    p.add_argument("--schedule", default="learning.yaml", help="schedule parameter file")
    p.add_argument("--max-payload", type=payload_type("--max-payload"), default=None,
                   help="cap the schedule (kg)")
    p.add_argument("--out", default=None, help="output folder (resumes a run found there)")
    p.add_argument("--workers", type=int_arg("--workers", 1, 64), default=1,
                   help="processes running runs in parallel (results do not depend on it)")
    add_backend_args(p)
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_learn)

    for register in (bagtools.register, graph.register, experiments.register,
                     calibration.register, run_plots.register, description.register,
                     view.register):
        register(sub)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, ConfigError, BagError) as e:
        # Bad input, exit 2: an argument, a configuration file, or a bag given to the command
        # that is damaged or incomplete (refused before it is used; docs/running.md).
        fail(str(e))
    except OSError as e:
        if not is_output_error(e):
            fail(f"{e.filename or ''}: {e.strerror or e}")     # e.g. an input file that is missing
        print(f"weightlift: error: {output_error(e)}", file=sys.stderr)
        return ExitCode.OUTPUT


if __name__ == "__main__":
    raise SystemExit(main())
