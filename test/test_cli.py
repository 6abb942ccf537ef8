"""The `weightlift` command line: results as JSON, and every bad input -> exit 2, one line on
stderr naming the field and its allowed range, nothing written."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from weightlift_ros.app import cli
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram

REPO = Path(__file__).resolve().parent.parent
EXE = REPO / ".venv" / "bin" / "weightlift"
WORLD = World.load()


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def good_policy() -> dict[str, object]:
    return imitation_program(WORLD).to_json()


def write(path: Path, obj: object) -> Path:
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def _with(field: str, value: object) -> dict[str, object]:
    d = good_policy()
    d[field] = value
    return d


# (argv, words the one error line must contain)
BAD_ARGS = [
    (["trial", "--payload", "-1"], ["--payload", "-1", "[0, 100] kg"]),
    (["trial", "--payload", "nan"], ["--payload", "nan", "[0, 100] kg"]),
    (["trial", "--payload", "inf"], ["--payload", "inf", "[0, 100] kg"]),
    (["trial", "--payload", "-inf"], ["--payload", "[0, 100] kg"]),
    (["trial", "--payload", "heavy"], ["--payload", "expected a number"]),
    (["trial", "--payload", "100.5"], ["--payload", "[0, 100] kg"]),
    (["capacity", "--max-payload", "-3"], ["--max-payload", "[0, 100] kg"]),
    (["trial", "--noise", "2"], ["--noise", "[0, 1]"]),
    (["trial", "--noise", "-0.1,0.1"], ["--noise", "[0, 1]"]),
    (["trial", "--noise", "nan"], ["--noise", "[0, 1]"]),
    (["trial", "--noise", "0.1,0.1,0.1"], ["--noise", "Q_STD[,QD_STD]"]),
    (["trial", "--noise", "loud"], ["--noise", "Q_STD[,QD_STD]"]),
    (["trial", "--noise-seed", "-5"], ["--noise-seed", "allowed range"]),
    (["trial", "--bogus"], ["unrecognized arguments: --bogus"]),
    (["capacity", "--policy"], ["--policy", "expected one argument"]),
    (["frobnicate"], ["invalid choice", "trial"]),
    (["trial", "--policy", "/nonexistent/policy.json"], ["--policy", "single-pd, imitation", "no file"]),
    (["trial", "--arm", "nonexistent_arm.yaml"], ["config file not found", "nonexistent_arm.yaml"]),
]


@pytest.mark.parametrize(("argv", "words"), BAD_ARGS)
def test_bad_arguments(argv: list[str], words: list[str], capsys: pytest.CaptureFixture[str],
                       tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run(argv, capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("weightlift: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert list(tmp_path.iterdir()) == []


BAD_POLICIES = [
    ("gains", [1.0] * 17, ["gains", "expected 18 values", "got 17"]),
    ("switch_times", [1.2], ["switch_times", "expected 2 values", "got 1"]),
    ("goal", [0.0, 0.0, 0.0, 0.0], ["goal", "expected 3 values"]),
    ("via_points", [[0.0, 0.0]], ["via_points", "multiple of 3"]),
    ("goal", [float("nan"), 0.0, 0.0], ["goal", "finite"]),
    ("switch_times", "[1.2, 1e999]", ["switch_times", "finite"]),
    ("gains", [[[25.0, 0, 0], [0, 1, 0], [0, 0, 1]], [[1, 0, 0], [0, 1, 0], [0, 0, 1]]],
     ["gains", "25", "[-20, 20]"]),
    ("switch_times", [-1.0, 2.0], ["switch_times", "-1", "[0, 10]"]),
    ("kp", "stiff", ["kp", "finite number"]),
]


@pytest.mark.parametrize(("field", "value", "words"), BAD_POLICIES)
def test_bad_policy_file(field: str, value: object, words: list[str], tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    if isinstance(value, str) and value.startswith("["):
        d = good_policy()
        text = json.dumps(d).replace(json.dumps(d[field]), value)     # 1e999 is not Python JSON
        f = write(tmp_path / "policy.json", text)
    else:
        f = write(tmp_path / "policy.json", _with(field, value))
    for cmd in ("trial", "capacity"):
        code, out, err = run([cmd, "--policy", str(f)], capsys)
        assert code == 2 and out == ""
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert f"--policy {f}" in lines[0]
        for w in words:
            assert w in lines[0], (w, lines[0])
    assert [p.name for p in tmp_path.iterdir()] == ["policy.json"]


@pytest.mark.parametrize(("text", "words"), [
    ("{not json", ["not JSON"]),
    ("[1, 2, 3]", ["expected a JSON object"]),
    ("", ["not JSON"]),
])
def test_policy_not_json(text: str, words: list[str], tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    f = write(tmp_path / "policy.json", text)
    code, _, err = run(["trial", "--policy", str(f)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert all(w in err for w in words)


def test_missing_field_in_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = good_policy()
    del d["gains"]
    f = write(tmp_path / "p.json", d)
    code, _, err = run(["trial", "--policy", str(f)], capsys)
    assert code == 2 and "gains: missing" in err


@pytest.mark.parametrize("extra", [
    ["--runs", "0"], ["--runs", "-2"], ["--runs", "many"], ["--runs", "10001"],
    ["--noise", "1.5"], ["--noise", "inf"], ["--max-payload", "nan"], ["--seed", "-1"],
    ["--schedule", "no_such_schedule.yaml"], ["--bogus"], ["--payload", "1"],
])
def test_bad_learn_writes_nothing(extra: list[str], tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    code, out, err = run(["learn", "--out", str(out_dir), *extra], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    name = extra[0] if extra[0] not in ("--schedule", "--bogus", "--payload") else extra[-1]
    assert name in err
    assert not out_dir.exists()


def test_bad_schedule_field_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (REPO / "config" / "learning_short.yaml").read_text().replace("pd_trials: 24", "pd_trials: 0")
    sched = write(tmp_path / "sched.yaml", text)
    out_dir = tmp_path / "out"
    code, _, err = run(["learn", "--schedule", str(sched), "--out", str(out_dir)], capsys)
    assert code == 2 and "schedule.pd_trials" in err and "[1, 1000000]" in err
    assert not out_dir.exists()


# --- the installed entry point ----------------------------------------------------------------------
@pytest.mark.slow
def test_entry_point_bad_payload(tmp_path: Path) -> None:
    p = subprocess.run([str(EXE), "trial", "--payload", "-0.5"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=60)
    assert p.returncode == 2
    assert p.stdout == ""
    assert p.stderr.strip().splitlines() == [
        "weightlift: error: --payload: -0.5 is outside the allowed range [0, 100] kg"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_entry_point_trial_json(tmp_path: Path) -> None:
    p = subprocess.run([str(EXE), "trial", "--policy", "imitation", "--payload", "0.5", "--json"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    r = Kernel(WORLD).evaluate(imitation_program(WORLD), 0.5)[0]
    assert obj["outcome"] == r.outcome == "goal"
    assert obj["cost"] == pytest.approx(r.cost, rel=1e-9)
    assert obj["duration"] == pytest.approx(r.duration)


# --- results ---------------------------------------------------------------------------------
def test_trial_json_fields(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["trial", "--policy", "single-pd", "--json"], capsys)
    assert code == 0
    obj = json.loads(out)
    assert {"outcome", "cost", "duration", "effort", "steps", "payload", "policy", "coupling"} <= set(obj)
    # the direct path hits the striped obstacle in the arena ...
    assert obj["outcome"] == "contact:striped_obstacle" and obj["cost"] == 500.0
    assert 0 < obj["effort"] < 500 and obj["coupling"] == 0.0
    # ... and lifts the bare arm without obstacles
    code, out, _ = run(["trial", "--policy", "single-pd", "--no-obstacles", "--json"], capsys)
    obj = json.loads(out)
    assert obj["outcome"] == "goal" and obj["cost"] == obj["effort"] < 500
    assert obj["duration"] == pytest.approx(obj["steps"] * 1e-3)


def test_trial_policy_file_and_noise(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prog = imitation_program(WORLD)
    x = prog.pd_vector()
    x[6 + 1] = 0.3                                     # couple W1
    f = write(tmp_path / "p.json", prog.with_pd(x).to_json())
    code, out, _ = run(["trial", "--policy", str(f), "--json"], capsys)
    assert code == 0
    obj = json.loads(out)
    assert obj["coupling"] == pytest.approx(1 - 3 / 3.3)
    code, out2, _ = run(["trial", "--json", "--noise", "0.01,0.05", "--noise-seed", "3"], capsys)
    code, out3, _ = run(["trial", "--json", "--noise", "0.01,0.05", "--noise-seed", "3"], capsys)
    assert out2 == out3
    assert json.loads(out2)["cost"] != json.loads(run(["trial", "--json"], capsys)[1])["cost"]


def test_trial_text(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["trial", "--policy", "imitation"], capsys)
    assert code == 0 and out.startswith("goal: cost ") and "Nm*s" in out


def test_imitate(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["imitate", "--json"], capsys)
    assert code == 0
    obj = json.loads(out)
    assert obj["outcome"] == "goal"
    assert obj["switch_times"] == imitation_program(WORLD).switch_times.tolist()
    code, out, _ = run(["imitate"], capsys)
    assert "t1* = " in out and "t2* = " in out


def test_capacity_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["capacity", "--policy", "imitation", "--max-payload", "1.5", "--json"], capsys)
    assert code == 0
    obj = json.loads(out)
    # the reference: scan the 0.05 kg grid directly
    k = Kernel(WORLD)
    prog = imitation_program(WORLD)
    m = 0
    while k.evaluate(prog, round(m * 0.05, 9))[0].success:
        m += 1
    assert obj["capacity"] == pytest.approx((m - 1) * 0.05)
    assert obj["first_failure"] == pytest.approx(m * 0.05)
    assert obj["step"] == 0.05


def test_capacity_of_a_policy_that_lifts_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = write(tmp_path / "p.json", MotorProgram.single_pd(WORLD).to_json() | {"via_points": []})
    code, out, _ = run(["capacity", "--policy", str(f), "--json"], capsys)
    assert code == 0
    obj = json.loads(out)
    assert obj["capacity"] is None and obj["first_failure"] == 0.0


def test_learn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    code, out, err = run(["learn", "--runs", "1", "--schedule", "learning_short.yaml",
                          "--max-payload", "0.25", "--out", str(out_dir), "--json"], capsys)
    assert code == 0
    s = json.loads(out)
    assert s["runs"] == 1 and s["max_payload"] == [0.25] and s["trials"] == 64
    assert "payload  0.00 kg" in err and "payload  0.25 kg" in err
    lines = (out_dir / "run_000" / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 64
    assert (out_dir / "run_000" / "summary.json").is_file()


@pytest.mark.slow
def test_help_runs() -> None:
    p = subprocess.run([sys.executable, "-m", "weightlift_ros.app.cli", "--help"], capture_output=True,
                       text=True, timeout=60, cwd=REPO)
    assert p.returncode == 0 and "trial" in p.stdout and "learn" in p.stdout


# --- calibrate -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_calibrate_baseline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from weightlift_ros.app.cli import capacity

    out_dir = tmp_path / "cal"
    code, out, _ = run(["calibrate", "--only", "baseline", "--json", "--out", str(out_dir)], capsys)
    assert code == 0
    report = json.loads(out)
    assert json.loads((out_dir / "calibration.json").read_text()) == report
    assert (out_dir / "calibration.md").read_text().startswith("| variant |")
    [base] = report["variants"]
    rows = base["rows"]
    # every number is the one the plain commands give
    bare = World.load(obstacles=False)
    kb = Kernel(bare)
    for m in ("0", "0.25", "0.5", "0.75", "1"):
        r = kb.evaluate(MotorProgram.single_pd(WORLD), float(m))[0]
        assert rows["single_pd_no_obstacles"][m]["outcome"] == r.outcome
        assert rows["single_pd_no_obstacles"][m]["cost"] == pytest.approx(r.cost, rel=1e-12)
    assert rows["single_pd_arena"]["outcome"] == "contact:striped_obstacle"
    prog = imitation_program(WORLD)
    assert rows["imitation"]["switch_times"] == prog.switch_times.tolist()
    assert rows["imitation"]["outcome"] == "goal"
    cap, first = capacity(WORLD, prog, limit=3.0)
    assert rows["imitation_program_capacity"]["capacity"] == cap
    assert rows["imitation_program_capacity"]["first_failure"] == first
    cap, first = capacity(bare, MotorProgram.single_pd(WORLD), limit=2.0)
    assert rows["single_pd_capacity"]["capacity"] == cap
    assert base["gaps"]["single_pd_arena"] == 0.0
    assert base["gaps"]["imitation_program_capacity"] == pytest.approx(abs(cap_or_zero(
        rows["imitation_program_capacity"]["capacity"]) - 2.0))


def cap_or_zero(c: float | None) -> float:
    return 0.0 if c is None else c


def test_calibrate_variants_are_world_replacements() -> None:
    from dataclasses import fields

    from weightlift_ros.experiments.calibration import variants

    vs = variants(WORLD)
    assert vs[0].name == "baseline" and vs[0].world == WORLD
    names = [v.name for v in vs]
    assert len(names) == len(set(names))
    for v in vs[1:]:
        changed = [f.name for f in fields(World) if getattr(v.world, f.name) != getattr(WORLD, f.name)]
        assert changed, v.name                                   # a real change ...
        assert v.world.arm.link_masses == WORLD.arm.link_masses  # ... never of the arm's physics
        assert v.world.arm.dt_ns == WORLD.arm.dt_ns and v.world.task == WORLD.task


@pytest.mark.parametrize(("argv", "words"), [
    (["calibrate", "--only", "nonsense"], ["--only", "nonsense", "baseline"]),
    (["calibrate", "--out", "FILE"], ["--out", "not a folder"]),
])
def test_calibrate_bad_input(argv: list[str], words: list[str], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "FILE"
    f.write_text("x")
    argv = [str(f) if a == "FILE" else a for a in argv]
    code, out, err = run(argv, capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert all(w in err for w in words)
    assert [p.name for p in tmp_path.iterdir()] == ["FILE"]


def _options_without_help(parser: argparse.ArgumentParser, path: str) -> list[str]:
    missing = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                missing += _options_without_help(sub, f"{path} {name}")
        elif not action.help and not isinstance(action, argparse._HelpAction):
            missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}")
    return missing


def test_every_option_has_help() -> None:
    assert _options_without_help(cli.build_parser(), "weightlift") == []


def test_version_is_the_packages(capsys: pytest.CaptureFixture[str]) -> None:
    import xml.etree.ElementTree as ET

    import weightlift_ros

    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.strip() == f"weightlift {weightlift_ros.__version__}"
    # package.xml repeats the version (setup.py reads weightlift_ros.__version__)
    assert ET.parse(REPO / "package.xml").getroot().findtext("version") == weightlift_ros.__version__
