"""``weightlift plot RUN_DIR`` and the figures ``weightlift learn --out`` ends with (no ROS: the bag
is written by the project's own bag writer from an in-process trial, as test_bag does)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from test.support.messages import CUSTOM, synthetic_messages
from weightlift_ros.app.cli import main
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.experiments import run_plots
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import bag_writer

PNG = b"\x89PNG\r\n\x1a\n"
LEARN = ["learn", "--max-payload", "0.25", "--schedule", "learning_short.yaml"]


def _png(p: Path) -> bool:
    return p.is_file() and p.stat().st_size > 1000 and p.read_bytes()[:8] == PNG


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("learn")
    assert main([*LEARN, "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_learn_ends_with_its_figures(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = run_dir.parent / "again"
    assert main([*LEARN, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"figures: 2 PNG in {out / 'run_000' / 'plots'}" in text
    assert _png(out / "run_000" / "plots" / "learning_curve.png")
    assert _png(out / "run_000" / "plots" / "filmstrip.png")


@pytest.mark.slow
def test_json_output_stays_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*LEARN, "--out", str(tmp_path), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["runs"] == 1
    assert "figures: 2 PNG" in cap.err


def test_best_lift_replays_to_its_record(run_dir: Path) -> None:
    run = run_dir / "run_000"
    records = run_plots.read_records(run)
    top = run_plots.best_lift(records)
    assert top is not None and top["payload"] == 0.25 and top["outcome"] == "goal"
    assert top["cost"] == min(r["cost"] for r in records
                              if r["payload"] == 0.25 and r["outcome"] == "goal")
    world = run_plots.world_of(run)
    assert world == World.load()
    r = run_trial(world, MotorProgram.from_json(top["program"]), top["payload"]).result
    assert (r.outcome, r.cost) == ("goal", top["cost"])


def test_records_tolerate_extra_keys_and_a_torn_line(tmp_path: Path) -> None:
    run = tmp_path / "run_000"
    run.mkdir()
    lines = [json.dumps({"trial": 0, "payload": 0.0, "best_cost": 300.0, "new_field": [1]}),
             json.dumps({"trial": 1, "payload": 0.0, "best_cost": 250.0}), '{"trial": 2, "pay']
    (run / "trials.jsonl").write_text("\n".join(lines), encoding="utf-8")
    assert [r["trial"] for r in run_plots.read_records(run)] == [0, 1]
    paths = run_plots.plot_run(tmp_path)
    assert paths == [run / "plots" / "learning_curve.png"] and _png(paths[0])


@pytest.mark.slow
def test_plot_command_draws_a_bag(run_dir: Path, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    world = World.load()
    msgs, _, _ = synthetic_messages(imitation_program(world), 0.5)
    bag = run_dir / "run_000" / "bags" / "trial_00000"
    bag_writer.write_bag(bag, msgs, custom_data=CUSTOM)
    out = tmp_path / "figs"
    assert main(["plot", str(run_dir), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / n) for n in
                       ("learning_curve.png", "filmstrip.png", "bag_trial_00000.png")]
    assert all(_png(Path(p)) for p in printed)


def test_failures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["plot", str(tmp_path / "nope")])
    assert e.value.code == 2 and "RUN_DIR" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["plot", str(tmp_path)])
    assert e.value.code == 2 and "no trials.jsonl" in capsys.readouterr().err
    run_plots.announce(tmp_path)        # a plotting error after a run is a warning, not a failure
    cap = capsys.readouterr()
    assert cap.err.startswith(f"warning: no figures for {tmp_path}") and cap.out == ""


def _records(run: Path, best: list[float]) -> None:
    run.mkdir(parents=True)
    (run / "trials.jsonl").write_text("\n".join(json.dumps(
        {"trial": i, "payload": 0.25 * (i // 2), "best_cost": c}) for i, c in enumerate(best)),
        encoding="utf-8")


def test_plot_compares_the_runs_of_several_folders(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    lockstep, realtime = tmp_path / "lockstep", tmp_path / "realtime"
    _records(lockstep / "run_000", [300.0, 250.0, 260.0])
    _records(realtime / "run_000", [310.0, 290.0])
    _records(realtime / "run_001", [305.0])
    out = tmp_path / "compare"
    with pytest.raises(SystemExit) as e:
        main(["plot", str(lockstep), str(realtime)])
    assert e.value.code == 2 and "--out: needed with more than one RUN_DIR" in capsys.readouterr().err
    assert main(["plot", str(lockstep), str(realtime), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed[-1] == str(out / "learning_curves.png") and _png(out / "learning_curves.png")
    # each folder's own figures as a single RUN_DIR draws them
    assert str(lockstep / "run_000" / "plots" / "learning_curve.png") in printed
    assert _png(realtime / "plots" / "learning_curves.png")       # its two runs, overlaid
    curves = {str(run): run_plots.run_curve(run) for run in
              (lockstep / "run_000", realtime / "run_000", realtime / "run_001")}
    assert [list(c[2]) for c in curves.values() if c is not None] == [
        [300.0, 250.0, 260.0], [310.0, 290.0], [305.0]]
