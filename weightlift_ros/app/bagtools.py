"""``weightlift evaluate BAG`` and ``weightlift bags RUN_DIR``: judge recorded trials offline.

``evaluate`` judges a trial bag from its own streams with the function the learner judges live
runs with (:class:`weightlift_ros.rosio.stream.TrialStream`, then
:func:`weightlift_ros.sim.judge.judge_stream`)
and sets the result beside the learner's record of the same trial - the ``/learner/trials``
message inside the bag and the run's ``trials.jsonl`` line (for the imitation trial's bag, the
run's ``imitation.json``). Exit code 1 if they disagree.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from weightlift_ros.app.args import JSON_HELP, fail, float_arg, int_arg
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import Task, World
from weightlift_ros.rosio.bag_check import check_rosbag2
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.errors import BagError
from weightlift_ros.rosio.stream import agrees, evaluate_bag
from weightlift_ros.run.records import IMITATION_FILE, RunFolder
from weightlift_ros.search.trial_record import TrialRecord

TOLERANCE = 1e-9


def run_folder_of(bag_path: Path) -> RunFolder | None:
    """The run folder holding a bag at ``run_NNN/bags/trial_NNNNN`` (None elsewhere)."""
    run_dir = bag_path.resolve().parent.parent
    if bag_path.resolve().parent.name != "bags" or not run_dir.name.startswith("run_"):
        return None
    try:
        run = int(run_dir.name[4:])
    except ValueError:
        return None
    folder = RunFolder(run_dir.parent, run)
    return folder if folder.trials_file.exists() else None


def jsonl_record(bag_path: Path, trial: int | None) -> TrialRecord | None:
    folder = run_folder_of(bag_path)
    if folder is None or trial is None:
        return None
    return next((rec for rec in folder.records() if rec.trial == trial), None)


def imitation_record(bag_path: Path) -> dict[str, Any] | None:
    """The run's ``imitation.json`` beside a bag at ``run_NNN/bags/imitation``."""
    p = bag_path.resolve()
    info = p.parent.parent / IMITATION_FILE
    if p.parent.name != "bags" or not info.exists():
        return None
    rec: dict[str, Any] = json.loads(info.read_text(encoding="utf-8"))
    return rec


def evaluate(path: str | Path, task: Task, tol: float = TOLERANCE) -> dict[str, Any]:
    """The bag's judgement, the records it is checked against, and whether all agree. The bag is
    checked whole first (:meth:`Bag.check`): a damaged one is refused, never judged."""
    Bag.open(path).check()
    out = evaluate_bag(path, task)
    if out.get("trial") == "imitation":
        rec = imitation_record(Path(path))
        if rec is not None:
            out["imitation_json"] = {"outcome": rec["outcome"], "cost": rec["cost"]}
    else:
        line = jsonl_record(Path(path), out.get("trial"))
        if line is not None:
            out["trials_jsonl"] = {"outcome": line.outcome, "cost": line.cost}
    checks = [out[k] for k in ("recorded", "trials_jsonl", "imitation_json") if k in out]
    out["agrees"] = all(agrees(out, c, tol) for c in checks) if checks else None
    return out


def _task(arm: str) -> Task:

    try:
        return World.load(arm).task
    except ConfigError as e:
        fail(str(e))


def cmd_evaluate(args: argparse.Namespace) -> int:

    task = _task(args.arm)
    try:
        out = evaluate(args.bag, task, args.tolerance)
    except BagError as e:
        fail(f"BAG: {e}")
    if args.json:
        print(json.dumps(out))
    else:
        where = ""
        if "trial" in out:
            where = f"trial {out['trial']}" + (f" (run {out['run']}, {out['payload']:g} kg)"
                                              if "run" in out and "payload" in out else "")
        print(f"{where + ': ' if where else ''}{out['outcome']}, cost {out['cost']:.9f} Nm*s after "
              f"{out['duration']:.3f} s ({out['steps']} steps)")
        for key, label in (("recorded", "/learner/trials in the bag"),
                           ("trials_jsonl", "trials.jsonl"), ("imitation_json", "imitation.json")):
            if key in out:
                r = out[key]
                same = "agrees" if agrees(out, r, args.tolerance) else "DISAGREES"
                print(f"  {label}: {r['outcome']}, cost {float(r['cost']):.9f} Nm*s - {same}")
    return 1 if out["agrees"] is False else 0


def bag_rows(run_dir: Path) -> list[dict[str, Any]]:
    """One row per trial of a run folder: its record and its bag (path and size, or None)."""
    try:
        run = int(run_dir.name.removeprefix("run_"))
    except ValueError:
        raise BagError(f"{run_dir}: not a run folder (expected run_NNN)") from None
    folder = RunFolder(run_dir.parent, run)
    if not folder.trials_file.exists():
        raise BagError(f"{run_dir}: no trials.jsonl")
    rows = []
    for rec in folder.records():
        p = folder.bag_path(rec.trial)
        size = Bag.open(p).size_bytes() if (p / "metadata.yaml").exists() else None
        rows.append({"trial": rec.trial, "payload": rec.payload, "phase": rec.phase,
                     "outcome": rec.outcome, "cost": rec.cost,
                     "bag": str(p) if size is not None else None, "bytes": size})
    return rows


def bag_folders(path: Path) -> list[Path]:
    """Every bag under ``path``: a bag itself, a run folder (its trials' bags and the imitation
    bag, and any ``.partial``/other folder under ``bags/`` that holds a metadata.yaml), or a
    folder of run folders."""
    if (path / "metadata.yaml").is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"{path}: not a folder")
    runs = [path] if (path / "bags").is_dir() else sorted(
        p for p in path.glob("run_*") if (p / "bags").is_dir())
    if not runs:
        raise BagError(f"{path}: neither a bag, a run folder (run_NNN) nor a folder of run folders")
    return [b for r in runs for b in sorted((r / "bags").iterdir())
            if b.is_dir() and not b.name.startswith(".")]


def check_rows(path: Path) -> list[dict[str, Any]]:
    """Each bag under ``path`` checked whole: its path, and None or the damage found, then None or
    how its topics differ from a bag as rosbag2 writes it (a sound bag written before every topic
    got a channel at the start: it still reads and evaluates)."""
    rows = []
    for b in bag_folders(path):
        row: dict[str, Any] = {"bag": str(b), "damage": None, "rosbag2": None, "messages": None}
        try:
            bag = Bag.open(b)
            found = bag.check()
            row["messages"] = sum(found.counts.values())
            check_rosbag2(bag.path, bag.info, found)
        except BagError as e:
            row["damage" if row["messages"] is None else "rosbag2"] = str(e)
        rows.append(row)
    return rows


def cmd_check(args: argparse.Namespace, paths: list[str]) -> int:
    if not paths:
        fail("bags check: expected PATH (a bag, a run folder or a folder of runs)")
    rows = []
    for p in paths:
        try:
            rows.extend(check_rows(Path(p)))
        except BagError as e:
            fail(f"PATH: {e}")
    bad = [r for r in rows if r["damage"]]
    unlike = [r for r in rows if r["rosbag2"]]
    if args.json:
        print(json.dumps(rows))
    else:
        for r in bad:
            print(f"DAMAGED {r['damage']}")
        for r in unlike:
            print(f"NOT ROSBAG2 {r['rosbag2']}")
        print(f"{len(rows)} bags checked whole (CRCs, summary, index, metadata.yaml, the topics "
              f"of all three as rosbag2 lists them): {len(rows) - len(bad) - len(unlike)} sound, "
              f"{len(bad)} damaged" + (f", {len(unlike)} readable but not as rosbag2 writes a "
                                       f"bag (they still read and evaluate)" if unlike else ""))
    return 1 if bad or unlike else 0


def cmd_bags(args: argparse.Namespace) -> int:
    words = list(args.words)
    if words[0] == "check":
        return cmd_check(args, words[1:])
    if words[0] == "picture":
        from weightlift_ros.app.bagpicture import cmd_picture
        return cmd_picture(args, words[1:])
    if len(words) != 1:
        fail(f"bags: expected RUN_DIR, 'check PATH...' or 'picture BAG', got {' '.join(words)}")
    try:
        rows = bag_rows(Path(words[0]))
    except BagError as e:
        fail(f"RUN_DIR: {e}")
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        size = f"{r['bytes'] / 1024:8.1f} KiB" if r["bytes"] is not None else "  (no bag)  "
        print(f"trial {r['trial']:5d}  {r['payload']:5.2f} kg  {r['phase']:6s}  {r['outcome']:24s} "
              f"{r['cost']:9.3f}  {size}  {r['bag'] or ''}")
    sizes = [r["bytes"] for r in rows if r["bytes"] is not None]
    if sizes:
        print(f"{len(sizes)} bags, {sum(sizes) / 2**20:.1f} MiB, "
              f"{sum(sizes) / len(sizes) / 1024:.1f} KiB per trial")
    return 0


def register(sub: Any) -> None:

    p = sub.add_parser("evaluate", help="judge a trial bag; compare with the live run's record")
    p.add_argument("bag", metavar="BAG",
                   help="a trial bag folder (run_NNN/bags/trial_NNNNN, or run_NNN/bags/imitation)")
    p.add_argument("--arm", default="arm.yaml", help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--tolerance", type=float_arg("--tolerance", 0.0, 1e6), default=TOLERANCE,
                   help=f"cost agreement tolerance, Nm*s (default {TOLERANCE:g})")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "bags", help="list a run folder's trials and bags; check bags whole; draw one",
        description="weightlift bags RUN_DIR: the run's trials and their bags. weightlift bags "
        "check PATH...: every bag under PATH (a bag, a run folder, or a folder of runs) checked "
        "whole - every CRC, the summary against the data, the chunk index, metadata.yaml, and "
        "every topic a channel with a Statistics count, listed alike by metadata.yaml, the "
        "embedded rosbag2 metadata and the MCAP summary - one line per bag that fails, exit 1 "
        "if any. weightlift bags picture BAG --out PNG: the arm "
        "drawn from the bag's own /tf (and its arena from /arm/markers).")
    p.add_argument("words", nargs="+", metavar="RUN_DIR | check PATH... | picture BAG",
                   help="what to do (see above)")
    p.add_argument("--out", default="arm.png", help="picture: the PNG to write (default arm.png)")
    p.add_argument("--poses", type=int_arg("--poses", 1, 100), default=8,
                   help="picture: how many poses of the trial to draw, evenly in time (default 8)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_bags)
