"""``weightlift plot RUN_DIR``: a learning run's own figures, from what the run wrote (docs/output.md).

For each run folder (``RUN_DIR/run_NNN``, or RUN_DIR itself when it holds ``trials.jsonl``), into
``run_NNN/plots/``:

- ``learning_curve.png``: payload and best cost (the phase's y_best) against trial;
- ``filmstrip.png``: the best lift at the heaviest payload lifted - the cheapest successful trial
  there, re-simulated in-process (noise free) from its record's ``program``;
- ``bag_trial_NNNNN.png``: with bags (the ROS learner), q and tau against time from one trial's
  bag (the best lift's when it was recorded, else the last trial's), t1*, t2*, ... marked.

With more than one run, ``RUN_DIR/plots/learning_curves.png`` overlays every run's curves.
``weightlift plot A B ... --out DIR`` compares runs of several folders (e.g. one graph in lockstep
and one in realtime): each folder's own figures as above, and ``DIR/learning_curves.png``
overlaying every run of them, each labelled by its folder.
Records are read by key; extra keys are ignored, a torn last line is skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import Arena, ArmModel, ProgramDefaults, Task, World


# --- reading a run folder ------------------------------------------------------------------------
def read_records(run: Path) -> list[dict[str, Any]]:
    """trials.jsonl as dicts; a line that is not a JSON object (a torn last line) is skipped."""
    out: list[dict[str, Any]] = []
    path = run / "trials.jsonl"
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def _build(cls: Any, d: dict[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    return cls(**{k: _tuples(v) for k, v in d.items() if k in names})


def world_of(run: Path) -> World:
    """The world the run recorded in config.json, else the configured one."""
    cfg = run / "config.json"
    if cfg.is_file():
        w = json.loads(cfg.read_text(encoding="utf-8")).get("world")
        if isinstance(w, dict) and all(isinstance(w.get(k), dict)
                                       for k in ("arm", "task", "arena", "program")):
            return World(arm=_build(ArmModel, w["arm"]), task=_build(Task, w["task"]),
                         arena=_build(Arena, w["arena"]), program=_build(ProgramDefaults, w["program"]))
    return World.load()


def run_folders(run_dir: Path) -> list[Path]:
    if (run_dir / "trials.jsonl").is_file():
        return [run_dir]
    return sorted(p for p in run_dir.glob("run_*") if (p / "trials.jsonl").is_file())


def best_lift(records: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The cheapest successful trial at the heaviest payload with a success."""
    wins = [r for r in records if r.get("outcome") == "goal" and "program" in r]
    if not wins:
        return None
    top = max(float(r["payload"]) for r in wins)
    return min((r for r in wins if float(r["payload"]) == top), key=lambda r: float(r["cost"]))


# --- the figures ---------------------------------------------------------------------------------
def _curve(records: list[dict[str, Any]]) -> tuple[FloatArray, FloatArray, FloatArray]:
    rs = sorted(records, key=lambda r: int(r["trial"]))
    return (np.array([int(r["trial"]) for r in rs], dtype=float),
            np.array([float(r["payload"]) for r in rs]),
            np.array([float(r["best_cost"]) for r in rs]))


def filmstrip_of(world: World, record: dict[str, Any], path: Path, title: str) -> Path:
    from weightlift_ros.engine.trial import run_trial
    from weightlift_ros.experiments import plots
    from weightlift_ros.policy.motor_program import MotorProgram

    program = MotorProgram.from_json(record["program"])
    trial = run_trial(world, program, float(record["payload"]), record=True)
    tr = trial.trajectory
    assert tr is not None
    idx = np.linspace(0, len(tr.t) - 1, plots.FILMSTRIP_FRAMES).round().astype(int)
    r = trial.result
    return plots.filmstrip(world, [(float(tr.t[i]), tr.q[i]) for i in idx], path,
                           f"{title}: {r.outcome}, {r.cost:.1f} Nm*s, {r.duration:.2f} s "
                           f"(noise-free replay)")


def bag_figure(bag_path: Path, records: list[dict[str, Any]], path: Path) -> Path | None:
    from weightlift_ros.experiments import plots
    from weightlift_ros.rosio.bag_reader import Bag
    from weightlift_ros.rosio.contract import JUDGED, TRIALS
    from weightlift_ros.rosio.stream import TrialStream

    bag = Bag.open(bag_path)
    cd = bag.custom_data
    stream = TrialStream.from_messages(bag.messages((*JUDGED, TRIALS)),
                                       int(cd.get("weightlift_ros.not_before_ns", 0)))
    if stream.t0_ns is None or not stream.stamps:
        return None
    stamps, q, _qd, tau = stream.arrays()
    t = (stamps - stream.t0_ns) * 1e-9
    trial = json.loads(cd["weightlift_ros.trial"]) if "weightlift_ros.trial" in cd else None
    rec = next((r for r in records if r.get("trial") == trial), None)
    switch = [float(s) for s in rec["program"]["switch_times"]] if rec and "program" in rec else []
    payload = f", {rec['payload']:g} kg" if rec and "payload" in rec else ""
    return plots.q_and_tau(t, np.degrees(q), tau, path,
                           f"{bag.path.name}{payload}: recorded q and applied tau", switch)


Curve = tuple[FloatArray, FloatArray, FloatArray]


def curve_records(run: Path) -> list[dict[str, Any]]:
    """The records of one run folder that a learning curve can show."""
    return [r for r in read_records(run) if all(k in r for k in ("trial", "payload", "best_cost"))]


def run_curve(run: Path) -> Curve | None:
    """(trial, payload, best cost) of one run folder's records, or None without any."""
    records = curve_records(run)
    return _curve(records) if records else None


def compare_runs(run_dirs: list[Path], out: Path) -> list[Path]:
    """Each of ``run_dirs``'s figures (:func:`plot_run`), then ``out/learning_curves.png`` with
    every run of them, labelled ``FOLDER/run_NNN``; returns the paths."""
    paths: list[Path] = []
    curves: dict[str, Curve] = {}
    for run_dir in run_dirs:
        paths += plot_run(run_dir)
        for run in run_folders(run_dir):
            curve = run_curve(run)
            if curve is not None:
                curves[str(run)] = curve
    from weightlift_ros.experiments import plots

    out.mkdir(parents=True, exist_ok=True)
    paths.append(plots.learning_curves(curves, out / "learning_curves.png",
                                       f"{len(curves)} runs of {len(run_dirs)} folders: learning"))
    return paths


def plot_run(run_dir: Path, out: Path | None = None) -> list[Path]:
    """Draw the figures of every run under ``run_dir`` (see the module doc); returns their paths.
    ``out`` (default: each run's ``plots/``) collects them in one folder instead."""
    from weightlift_ros.experiments import plots

    run_dir = Path(run_dir)
    runs = run_folders(run_dir)
    if not runs:
        raise ValueError(f"RUN_DIR: no trials.jsonl in {run_dir} or its run_NNN folders")
    paths: list[Path] = []
    curves: dict[str, Curve] = {}
    for run in runs:
        records = curve_records(run)
        if not records:
            continue
        curve = _curve(records)
        dest = (out / run.name) if out is not None and len(runs) > 1 else (out or run / "plots")
        dest.mkdir(parents=True, exist_ok=True)
        curves[run.name] = curve
        paths.append(plots.learning_curves({run.name: curve}, dest / "learning_curve.png",
                                           f"{run.name}: learning"))
        world = world_of(run)
        top = best_lift(records)
        if top is not None:
            paths.append(filmstrip_of(world, top, dest / "filmstrip.png",
                                      f"{run.name}, trial {top['trial']}, {top['payload']:g} kg"))
        bags = sorted((run / "bags").glob("trial_*")) if (run / "bags").is_dir() else []
        if bags:
            chosen = bags[-1]
            if top is not None:
                named = run / "bags" / f"trial_{int(top['trial']):05d}"
                chosen = named if named.is_dir() else chosen
            p = bag_figure(chosen, records, dest / f"bag_{chosen.name}.png")
            if p is not None:
                paths.append(p)
    if len(curves) > 1:
        dest = out or run_dir / "plots"
        dest.mkdir(parents=True, exist_ok=True)
        paths.append(plots.learning_curves(curves, dest / "learning_curves.png",
                                           f"{len(curves)} runs: learning"))
    return paths


# --- the command ---------------------------------------------------------------------------------
def cmd_plot(args: argparse.Namespace) -> int:
    from weightlift_ros.app.args import fail

    run_dirs = [Path(d) for d in args.run_dir]
    for run_dir in run_dirs:
        if not run_dir.is_dir():
            fail(f"RUN_DIR: {run_dir} is not a folder")
    if len(run_dirs) > 1 and not args.out:
        fail("--out: needed with more than one RUN_DIR (the folder of the comparison)")
    try:
        paths = (compare_runs(run_dirs, Path(args.out)) if len(run_dirs) > 1
                 else plot_run(run_dirs[0], Path(args.out) if args.out else None))
    except ValueError as e:
        fail(str(e))
    print("\n".join(str(p) for p in paths) if paths else "no figures (no records)")
    return 0


def announce(run_dir: Path, stream: Any = sys.stdout) -> None:
    """Draw a finished run's figures and say where they went; a plotting error is a warning."""
    try:
        paths = plot_run(run_dir)
    except Exception as e:  # noqa: BLE001 - figures are a by-product: never fail the run for one
        print(f"warning: no figures for {run_dir}: {type(e).__name__}: {e}", file=sys.stderr)
        return
    folders = sorted({str(p.parent) for p in paths})
    print(f"figures: {len(paths)} PNG in {', '.join(folders)}", file=stream)


def register(sub: Any) -> None:
    p = sub.add_parser("plot", help="a learning run's figures: learning curve, filmstrip, a bag; "
                       "with several RUN_DIRs also their learning curves overlaid")
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="+",
                   help="a --out folder of weightlift learn / graph, or one run_NNN folder in it")
    p.add_argument("--out", default=None,
                   help="write the figures here (default: RUN_NNN/plots); with several RUN_DIRs "
                        "(needed) the folder of their overlaid learning curves")
    p.set_defaults(func=cmd_plot)
