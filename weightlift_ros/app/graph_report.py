"""A ``weightlift graph`` run seen through its run folder: which folder a run goes to, the
progress line while it learns, what it learned, the bags checked with the ``weightlift evaluate``
judgement, and the lines that report it at the end."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.rosio import contract
from weightlift_ros.run.records import RunFolder

RUN_RANGE = (0, 999)


def pick_run(out: Path, schedule_file: str, seed: int | None) -> tuple[int, list[int]]:
    """The run index when ``--run`` is not given, and the indices it passed over: the first
    OUT/run_NNN that is free or holds a run of this schedule and seed (which the learner then
    resumes). A folder of another schedule or seed would be refused by the learner, so the
    README's short and full rows can run one after the other into the same ``--out``."""
    from weightlift_ros.search.schedule import ShapingSchedule, schedule_file_parameters

    wanted = json.loads(json.dumps(ShapingSchedule.load(schedule_file).as_dict()))
    if seed is None:
        seed = int(schedule_file_parameters(schedule_file)["seed"])
    skipped: list[int] = []
    for run in range(RUN_RANGE[1] + 1):
        saved = RunFolder(out, run).saved_config()
        if saved is None or (saved.get("schedule") == wanted and saved.get("seed") == seed):
            return run, skipped
        skipped.append(run)
    raise ConfigError(f"--run: every run folder {out}/run_000 ... run_{RUN_RANGE[1]:03d} holds "
                      f"another run; choose another --out")


def skipped_line(out: Path, skipped: list[int], folder: RunFolder) -> str:
    return (f"graph: {', '.join(str(RunFolder(out, r).path) for r in skipped)} "
            f"{'holds a run' if len(skipped) == 1 else 'hold runs'} of another schedule or "
            f"seed; this run is {folder.path} (--run N picks a folder)")


def progress_line(folder: RunFolder, t0: float) -> str | None:
    recs = folder.records()
    if not recs:
        return None
    last = recs[-1]
    lifted = [r.payload for r in recs if r.outcome == "goal"]
    dt = time.monotonic() - t0
    return (f"graph: {len(recs)} trials, payload {last.payload:.2f} kg ({last.phase}), "
            f"best cost {last.best_cost:.2f} Nm*s, heaviest lift {max(lifted):.2f} kg, "
            if lifted else
            f"graph: {len(recs)} trials, payload {last.payload:.2f} kg ({last.phase}), "
            f"no lift yet, ") + f"{dt:.0f} s"


def learned(folder: RunFolder) -> dict[str, Any]:
    """What the run learned, from its records (and its summary when it finished)."""
    recs = folder.records()
    summary_file = folder.path / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else None
    lifted = [r for r in recs if r.outcome == "goal"]
    max_payload = max((r.payload for r in lifted), default=None)
    best = min((r.cost for r in lifted if r.payload == max_payload), default=None)
    return {"trials": len(recs), "max_payload": max_payload, "best_cost_at_max_payload": best,
            "finished": summary is not None,
            "end_reason": summary.get("end_reason") if summary else None,
            "bags": str(folder.path / "bags"), "run_folder": str(folder.path)}


def check_bags(folder: RunFolder, arm: str, count: int) -> list[dict[str, Any]]:
    """``weightlift evaluate`` on ``count`` bags spread over the run (first, last, between)."""
    from weightlift_ros.app.bagtools import evaluate
    from weightlift_ros.model.world import World

    recs = folder.records()
    have = [r.trial for r in recs if (folder.bag_path(r.trial) / "metadata.yaml").exists()]
    if not have or count <= 0:
        return []
    picks = sorted({have[round(i * (len(have) - 1) / max(1, count - 1))] for i in range(count)})
    task = World.load(arm).task
    return [evaluate(folder.bag_path(t), task) for t in picks]


def last_line(word: str, wall: float, info: dict[str, Any]) -> str:
    """The run in one line: how it ended (``word``), trials, the heaviest payload and its best
    cost, why the schedule ended, where the bags are."""
    mp = info["max_payload"]
    return (f"graph: {word} after {wall:.1f} s: {info['trials']} trials, max payload "
            f"{'none' if mp is None else f'{mp:g} kg'}"
            + (f", best cost there {info['best_cost_at_max_payload']:.3f} Nm*s"
               if info["best_cost_at_max_payload"] is not None else "")
            + (f" ({info['end_reason']})" if info["end_reason"] else "")
            + f"; bags in {info['bags']}")


def placements(adapter_lines: Sequence[str]) -> int:
    """How often the adapter's operator stand-in put the arm back (its warnings)."""
    return sum(1 for line in adapter_lines if "]: operator: " in line and contract.PLACED in line)


def check_line(check: dict[str, Any]) -> str:
    c = check
    return (f"graph: evaluate {c['bag']}: {c['outcome']}, cost {c['cost']:.9f} - "
            + ("agrees with the live run" if c["agrees"] else
               "no record to compare" if c["agrees"] is None else "DISAGREES with the live run"))
