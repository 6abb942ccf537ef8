"""``weightlift graph`` without ``--run``: the README's short and full rows into one ``--out``
each get their own run folder, and the same command again resumes its own."""

from __future__ import annotations

from pathlib import Path

from weightlift_ros.app.graph_report import pick_run, placements
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule, schedule_file_parameters


def _started(out: Path, run: int, schedule: str, seed: int | None = None) -> None:
    if seed is None:
        seed = int(schedule_file_parameters(schedule)["seed"])
    RunFolder(out, run).create({"schedule": ShapingSchedule.load(schedule).as_dict(),
                                "seed": seed})


def test_first_free_folder(tmp_path: Path) -> None:
    assert pick_run(tmp_path, "learning_short.yaml", None) == (0, [])


def test_same_schedule_resumes_its_folder(tmp_path: Path) -> None:
    _started(tmp_path, 0, "learning_short.yaml")
    assert pick_run(tmp_path, "learning_short.yaml", None) == (0, [])


def test_other_schedule_or_seed_gets_the_next_folder(tmp_path: Path) -> None:
    _started(tmp_path, 0, "learning_short.yaml")
    assert pick_run(tmp_path, "learning.yaml", None) == (1, [0])
    _started(tmp_path, 1, "learning.yaml")
    assert pick_run(tmp_path, "learning.yaml", None) == (1, [0])
    seed = int(schedule_file_parameters("learning_short.yaml")["seed"])
    assert pick_run(tmp_path, "learning_short.yaml", seed + 1) == (2, [0, 1])


def test_placements_counts_the_adapters_placement_warnings_only() -> None:
    lines = [
        "[INFO] [1.0] [arm_simulator]: adapter up (lockstep): homing to [0.0, 0.0, 0.0], "
        "operator: bare_arm",
        "[WARN] [2.0] [arm_simulator]: operator: homing cannot retrace: no straight way off the "
        "posture q = [-1.7, -0.4, -0.38]; bare_arm put the arm at the start (1 so far)",
        "[WARN] [3.0] [arm_simulator]: reset failed: payload 0.5 kg requested, the arm carries "
        "0 kg: an operator must mount it, then set arm_simulator mounted_payload:=0.5",
        "[WARN] [4.0] [arm_simulator]: operator: homing did not hold the start posture within "
        "30 s; bare_arm put the arm at the start (2 so far)",
    ]
    assert placements(lines) == 2
    assert placements([]) == 0
