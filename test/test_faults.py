"""The fault table (issue 10; docs/faults.md): what the graph and the CLI do when something goes
wrong, each case run for real and reporting a figure (``FAULT name: figure`` on stdout; run with
``-s`` to see them; bench/faults.py runs the long cases - SIGKILL of each node at random moments,
SIGKILL during bag writes - and prints the whole table).

Fast and ROS-free: disk full (a small tmpfs, root only), an unwritable output folder, bad CLI
input, damaged bags. ROS (``-m ros``): bad commands, bad parameters, the watchdog's held torque,
the learner node's unwritable output. Slow: disk full under the whole graph.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from test.ros_graph_client import GraphClient
from test.support.procs import REPO, Processes
from weightlift_ros.app.bagtools import evaluate
from weightlift_ros.app.cli import main as cli_main
from weightlift_ros.model.world import World
from weightlift_ros.rosio import bag_writer, contract
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.learn import learn_run
from weightlift_ros.run.records import RunFolder, check_writable
from weightlift_ros.search.schedule import ShapingSchedule

WORLD = World.load()
WEIGHTLIFT = [sys.executable, "-m", "weightlift_ros.app.cli"]
IS_ROOT = os.geteuid() == 0
NEEDS_ROOT = pytest.mark.skipif(not IS_ROOT, reason="mounting a small tmpfs needs root "
                                "(`id -u` is not 0); the disk-full case cannot be made here")
# One payload, 3 timing + 5 PD trials.
TINY = """\
learner:
  ros__parameters:
    seed: 3
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: {max_payload}
      timing_trials: 3
      pd_trials: 5
"""


def figure(case: str, text: str) -> None:
    """The case's measured figure, in the table's words (docs/faults.md)."""
    print(f"FAULT {case}: {text}")


@contextlib.contextmanager
def tmpfs(path: Path, size: str, readonly: bool = False) -> Iterator[Path]:
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if readonly else "")
    subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def assert_one_line(stderr: str, *words: str, progress: bool = False) -> str:
    """The error is one line (a node's ROS ``[INFO]`` log lines before it are not errors, nor
    with ``progress`` `weightlift learn`'s progress lines)."""
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith("[INFO]")
             and not (progress and line.startswith("run "))]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# --- the output cannot be written ---------------------------------------------------------------
@NEEDS_ROOT
@pytest.mark.slow
def test_disk_full_ends_learn_in_one_line_and_the_run_resumes_equal(tmp_path: Path) -> None:
    """`weightlift learn` on a 24 KiB disk: one line and exit 4, every trial on disk readable, and
    after space is freed the same command finishes with the records of an uninterrupted run."""
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY.format(max_payload=0.5))          # 24 trials, ~45 KiB of records
    mnt = tmp_path / "small"
    argv = [*WEIGHTLIFT, "learn", "--schedule", str(schedule), "--out", str(mnt / "out")]
    with tmpfs(mnt, "24k"):
        r = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert r.returncode == ExitCode.OUTPUT, r.stdout + r.stderr
        assert_one_line(r.stderr, "cannot write the output: disk full", progress=True)
        kept = RunFolder(mnt / "out", 0).records()
        figure("disk full (weightlift learn)", f"exit {r.returncode} after {len(kept)} trials "
                                               f"kept on a 24 KiB disk, 1 error line")
        subprocess.run(["mount", "-o", "remount,size=4m", str(mnt)], check=True)
        r = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        resumed = RunFolder(mnt / "out", 0).records()
    ref = learn_run(WORLD, ShapingSchedule.load(str(schedule)), seed=3, run=0, out=tmp_path / "ref")
    expect = RunFolder(tmp_path / "ref", 0).records()
    assert ref["trials"] == len(expect) == len(resumed) > len(kept)
    for a, b in zip(resumed, expect, strict=True):
        assert (a.trial, a.outcome, a.cost, a.x) == (b.trial, b.outcome, b.cost, b.x)
    figure("disk full, then resumed", f"{len(resumed)} trials equal to the uninterrupted run")


def _not_a_folder(tmp_path: Path) -> Path:
    """An output path below a regular file: unwritable for root too (ENOTDIR)."""
    f = tmp_path / "a_file"
    f.write_text("")
    return f / "out"


@pytest.mark.parametrize("kind", ["below a file", "read-only"])
def test_an_unwritable_output_folder_is_refused_before_anything_starts(
        tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    """In this process (the command's own code path, no subprocess): `weightlift graph` returns
    before it starts any node, `weightlift learn` before its first trial."""
    if kind == "read-only" and not IS_ROOT:
        pytest.skip("a read-only mount needs root (`id -u` is not 0)")
    with (tmpfs(tmp_path / "ro", "64k", readonly=True) if kind == "read-only"
          else contextlib.nullcontext(tmp_path)) as base:
        out = base / "out" if kind == "read-only" else _not_a_folder(tmp_path)
        t0 = time.monotonic()
        code = cli_main(["graph", "--out", str(out)])
        wall = time.monotonic() - t0
        r = capsys.readouterr()
        assert code == ExitCode.OUTPUT, r.out + r.err
        line = assert_one_line(r.err, "--out: cannot write the output", str(out.parent.name))
        assert "started" not in r.out                    # no node was started
        assert cli_main(["learn", "--out", str(out), "--max-payload", "0"]) == ExitCode.OUTPUT
        assert_one_line(capsys.readouterr().err, "cannot write the output", progress=True)
    figure(f"unwritable output folder ({kind})", f"`weightlift graph` refused in {wall * 1e3:.0f} "
                                                 f"ms, exit {code}, no node started: {line}")


def test_the_early_output_check_makes_nothing(tmp_path: Path) -> None:
    """`weightlift graph` checks --out before its domain probe without making it (a graph refused
    later, e.g. for a busy namespace, leaves no folder behind), and makes it after."""
    out = tmp_path / "a" / "b" / "out"
    check_writable(out, make=False)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(NotADirectoryError) as e:
        check_writable(_not_a_folder(tmp_path) / "deeper", make=False)
    assert e.value.filename == str(tmp_path / "a_file")
    check_writable(out)
    assert out.is_dir() and list(out.iterdir()) == []


# --- bad CLI input ------------------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "words"), [
    (["graph", "--run", "1000"], ["--run", "[0, 999]"]),
    (["graph", "--timeout", "-1"], ["--timeout"]),
    (["graph", "--mode", "fast"], ["--mode"]),
    (["graph", "--config", "nope.yaml"], ["nope.yaml"]),
    (["graph", "--schedule", "nope.yaml"], ["nope.yaml"]),
    (["graph", "--noise", "0.01,x"], ["--noise"]),
    (["learn", "--seed", "-1"], ["--seed"]),
    (["learn", "--max-payload", "nan"], ["--max-payload"]),
    (["evaluate", "/nonexistent/bag"], ["/nonexistent/bag"]),
])
def test_bad_cli_input_is_one_line_and_exit_2(tmp_path: Path, argv: list[str], words: list[str],
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = ["--out", str(tmp_path / "o")] if argv[0] in ("graph", "learn") else []
    with pytest.raises(SystemExit) as e:
        cli_main([*argv, *out])
    err = capsys.readouterr().err
    assert e.value.code == ExitCode.BAD_INPUT, err
    # argparse prints its usage above the error; the error itself is one line.
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "Traceback" not in err, err
    assert all(w in errors[0] for w in words), errors[0]
    assert not (tmp_path / "o").exists()                 # nothing written
    figure(f"bad CLI input {' '.join(argv)}", f"exit {e.value.code}: {errors[0]}")


# --- damaged bags (the bags helper's whole-bag validation) -------------------------------------
def _a_real_bag(tmp_path: Path) -> Path:
    from test.support.messages import CUSTOM, synthetic_messages
    from weightlift_ros.engine.imitation import imitation_program

    msgs, r, _ = synthetic_messages(imitation_program(WORLD), 0.5)
    assert r.outcome == "goal"
    return bag_writer.write_bag(tmp_path / "trial_00000", msgs, custom_data=CUSTOM)


def _summary_offset(data: bytes) -> int:
    """The first byte of the summary section (the footer's summary_start)."""
    import struct

    footer = len(data) - 8 - (1 + 8 + 8 + 8 + 4)      # magic, then the footer record
    assert data[footer] == 0x02
    (start,) = struct.unpack_from("<Q", data, footer + 9)
    assert 0 < start < footer
    return int(start)


def test_a_flipped_byte_in_the_summary_is_refused_by_evaluate(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _a_real_bag(tmp_path)
    assert evaluate(bag, WORLD.task)["outcome"] == "goal"          # undamaged: read
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    at = _summary_offset(bytes(data)) + 20                           # inside the schema's copy
    data[at] ^= 0x5A
    mcap.write_bytes(bytes(data))
    try:
        code = cli_main(["evaluate", str(bag)])
    except SystemExit as e:
        code = int(e.code or 0)
    err = capsys.readouterr().err
    figure("damaged bag (summary byte)", f"evaluate exit {code}")
    assert code == ExitCode.BAD_INPUT, err
    assert_one_line(err, "summary")


def test_a_damaged_metadata_yaml_is_one_line(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    bag = _a_real_bag(tmp_path)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [9\n  x: {\n")
    with pytest.raises(SystemExit) as e:
        cli_main(["evaluate", str(bag)])
    err = capsys.readouterr().err
    figure("damaged metadata.yaml", f"evaluate exit {e.value.code}, "
                                    f"{len(err.strip().splitlines())} error line(s)")
    assert e.value.code == ExitCode.BAD_INPUT
    assert_one_line(err, "metadata.yaml")


# --- the nodes (ROS) ----------------------------------------------------------------------------
def start_sim(processes: Processes, ros_domain: int, *params: str) -> GraphClient:
    args = [a for p in params for a in ("-p", p)]
    processes.start_module("simulator", "weightlift_ros.nodes.simulator", "--ros-args", *args)
    client = GraphClient(ros_domain)
    client.wait_for(lambda: client.raw(contract.JOINT_STATES), 60, "the first sample")
    return client


def driver_status(client: GraphClient, cond: object, timeout: float = 10.0) -> dict[str, str]:
    n0 = len(client.statuses())
    return client.wait_for(lambda: next((s for s in client.statuses()[n0:]
                                         if cond(s)), None),  # type: ignore[operator]
                           timeout, "a matching driver status", 0.05)


@pytest.mark.ros
def test_bad_commands_are_rejected_and_counted_and_a_second_publisher_is_seen(
        processes: Processes, ros_domain: int) -> None:
    c = start_sim(processes, ros_domain, "mode:=lockstep")
    second = GraphClient(ros_domain, "second_commander")
    try:
        c.reset()
        bad: list[list[float]] = [[1.0, 2.0], [float("nan"), 0.0, 0.0], [0.0, float("inf"), 0.0],
                                  [1.0, 2.0, 3.0, 4.0]]
        for cmd in bad:
            c.send_command(cmd)
        c.send_command([1.0, 2.0, 3.0])
        s = driver_status(c, lambda s: s["rejected_commands"] == str(len(bad))
                          and s["command_publishers"] == "2")
        assert s["commands"] == "1"
        assert processes.procs[0][1].poll() is None                 # alive
        figure("bad commands (wrong length, NaN, inf)",
               f"{s['rejected_commands']} of {len(bad) + 1} rejected and counted, the driver "
               f"alive; {s['command_publishers']} command publishers counted in its status")
    finally:
        second.close()
        c.close()


@pytest.mark.ros
def test_out_of_range_parameters_are_refused_and_the_old_value_kept(
        processes: Processes, ros_domain: int) -> None:
    c = start_sim(processes, ros_domain, "mode:=lockstep")
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    try:
        c.wait_for(lambda: c.node.count_publishers(contract.COMMANDS) >= 1, 60, "the controller")
        cases = [("arm_simulator", "payload_mass", 1e3), ("arm_simulator", "watchdog_timeout", 0.0),
                 ("arm_simulator", "noise_q_std", -1.0), ("motor_program", "kp", -1.0),
                 ("motor_program", "torque_limit", 1e6)]
        before = {(n, p): c.get_params(n, [p])[p] for n, p, _ in cases}
        refused = 0
        for node, name, value in cases:
            [(ok, reason)] = c.set_params(node, {name: value})
            refused += not ok
            assert not ok and name in reason, (node, name, reason)
        after = {(n, p): c.get_params(n, [p])[p] for n, p, _ in cases}
        assert after == before
        figure("bad parameters (out of range)",
               f"{refused} of {len(cases)} refused with the name in the reason, 0 values changed")
    finally:
        c.close()


@pytest.mark.ros
def test_the_watchdog_zeroes_a_held_command_at_its_timeout(processes: Processes,
                                                           ros_domain: int) -> None:
    """The torque a dead controller leaves is held for the timeout, then zeroed: the held time
    measured from this process's last command to the first zero-torque sample it receives."""
    timeout = 0.05
    c = start_sim(processes, ros_domain, "mode:=realtime", f"watchdog_timeout:={timeout}")
    try:
        c.reset()
        held_ms = []
        for k in range(3):
            c.clear()
            value = [10.0 + k, 0.0, 0.0]
            for _ in range(20):
                time.sleep(0.005)
                c.send_command(value)
            last_sent = time.monotonic_ns()

            def zeroed(value: list[float] = value) -> int | None:
                s = c.samples()     # first: `got`, taken after, is at least as long
                got = c.raw(contract.JOINT_STATES)[:len(s.stamps)]
                i = np.flatnonzero(np.all(s.effort == value, axis=1))
                if len(i) == 0:
                    return None
                z = [j for j in range(int(i[-1]) + 1, len(got)) if not np.any(s.effort[j])]
                return got[z[0]][0] if z else None

            t_zero = c.wait_for(zeroed, 10, "the watchdog's zero torque", 0.02)
            held_ms.append((t_zero - last_sent) * 1e-6)
        # The driver cannot zero before `timeout` after the command reached it, and the
        # command left this process before that: a lower bound that no load can break.
        assert min(held_ms) >= timeout * 1e3
        trips = driver_status(c, lambda s: int(s["watchdog_trips"]) >= 3)["watchdog_trips"]
        figure("watchdog (controller silent)", f"timeout {timeout * 1e3:g} ms: torque held "
               f"{', '.join(f'{h:.0f}' for h in held_ms)} ms after the last command, then zero; "
               f"{trips} trips counted (load {os.getloadavg()[0]:.1f})")
    finally:
        c.close()


def _learner(ros_env: dict[str, str], tmp_path: Path, output_dir: Path) -> subprocess.CompletedProcess[str]:
    f = tmp_path / "learner.yaml"
    f.write_text(f"learner:\n  ros__parameters:\n    output_dir: {output_dir}\n"
                 f"    startup_timeout: 5.0\n")
    argv = [sys.executable, "-c", "import sys; from weightlift_ros.nodes.learner import main; "
            "sys.exit(main())", "--ros-args", "--params-file", str(REPO / "config" /
                                                                   "graph_lockstep.yaml"),
            "--params-file", str(f)]
    return subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=120)


@pytest.mark.ros
def test_the_learner_refuses_an_unwritable_output_dir_in_one_line(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    out = _not_a_folder(tmp_path)
    r = _learner(ros_env, tmp_path, out)
    assert r.returncode == ExitCode.OUTPUT, r.stdout + r.stderr
    assert_one_line(r.stderr, "learner: error: cannot write the output", "a path component is a file")
    figure("unwritable output_dir (learner node)", f"exit {r.returncode} before waiting for the graph")


@pytest.mark.timeout(600)   # a graph run
@NEEDS_ROOT
@pytest.mark.ros
@pytest.mark.slow
def test_disk_full_under_the_graph_ends_in_one_line_and_leaves_no_half_bag(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    """The whole graph recording bags onto a 1 MiB disk: `weightlift graph` exits 4 with the
    learner's one line (no "done"), no `.partial` is left, every trial on disk is readable and
    `weightlift evaluate` agrees with it."""
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY.format(max_payload=0.0))
    with tmpfs(tmp_path / "small", "1m") as mnt:
        out = mnt / "out"
        r = subprocess.run([*WEIGHTLIFT, "graph", "--schedule", str(schedule), "--out", str(out),
                            "--check", "0", "--quiet"], capture_output=True, text=True,
                           timeout=600, env=ros_env, cwd=tmp_path)
        assert r.returncode == ExitCode.OUTPUT, r.stdout[-3000:] + r.stderr[-3000:]
        assert "Traceback" not in r.stdout + r.stderr
        ends = [ln for ln in r.stdout.splitlines() if ln.startswith("graph: the learner could not")]
        assert len(ends) == 1 and "disk full" in ends[0], r.stdout[-3000:]
        last = ends[0]
        assert "graph: done" not in r.stdout
        folder = RunFolder(out, 0)
        bags = folder.path / "bags"
        assert not list(bags.glob(".*.partial"))
        recs = folder.records()
        for rec in recs:
            assert evaluate(folder.bag_path(rec.trial), WORLD.task)["agrees"] is True
    figure("disk full (the graph, recording)", f"exit {r.returncode} after {len(recs)} trials on "
           f"a 1 MiB disk, each bag agreeing, 0 .partial left: {last[:160]}")


def test_a_refused_schedule_is_refused_before_any_node_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    schedule = tmp_path / "bad.yaml"
    schedule.write_text("learner:\n  ros__parameters:\n    schedule:\n      pd_trials: 0\n")
    with pytest.raises(SystemExit) as e:
        cli_main(["graph", "--schedule", str(schedule), "--out", str(tmp_path / "out")])
    r = capsys.readouterr()
    assert e.value.code == ExitCode.BAD_INPUT
    line = assert_one_line(r.err, "schedule.pd_trials", "[1, ")
    assert "started" not in r.out
    figure("a schedule out of range", f"`weightlift graph` exit {e.value.code}, no node started: "
                                      f"{line}")


@pytest.mark.timeout(600)   # a graph run
@pytest.mark.ros
@pytest.mark.slow
def test_a_parameter_the_learner_refuses_ends_the_graph_with_exit_2_and_its_line(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    """A learner parameter that only the learner checks (``record``, in a --config file):
    `weightlift graph` passes the learner's one line on and exits 2 (bad input), not 1 and not
    `done`."""
    import yaml

    config = yaml.safe_load((REPO / "config" / "graph_lockstep.yaml").read_text())
    config.setdefault("learner", {}).setdefault("ros__parameters", {})["record"] = ["/nope"]
    config_file = tmp_path / "graph.yaml"
    config_file.write_text(yaml.safe_dump(config))
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY.format(max_payload=0.0))
    t0 = time.monotonic()
    r = subprocess.run([*WEIGHTLIFT, "graph", "--config", str(config_file), "--schedule",
                        str(schedule), "--out", str(tmp_path / "out"), "--check", "0", "--quiet"],
                       capture_output=True, text=True, timeout=600, env=ros_env, cwd=tmp_path)
    wall = time.monotonic() - t0
    assert r.returncode == ExitCode.BAD_INPUT, r.stdout[-3000:] + r.stderr[-2000:]
    ends = [ln for ln in r.stdout.splitlines() if ln.startswith("graph: the learner refused")]
    assert len(ends) == 1 and "record" in ends[0] and "/nope" in ends[0], r.stdout[-3000:]
    assert "graph: done" not in r.stdout and "Traceback" not in r.stdout + r.stderr
    figure("a learner parameter refused", f"`weightlift graph` exit {r.returncode} after "
           f"{wall:.0f} s: {ends[0][:140]}")
