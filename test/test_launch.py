"""``ros2 launch weightlift_ros weightlift.launch.py`` under the upstream Jazzy ``ros2`` CLI and
``launch``/``launch_ros``: the arguments it shows, a tiny schedule run to its end (exit code 0), a
failing learner ending the launch with 1, and Ctrl-C stopping every node.

Opt-in: those are not among the PyPI wheels. ``shared/tools/ros2cli/build.sh DEST ...`` builds
them into a scratch venv; ``WEIGHTLIFT_ROS2_ENV=DEST`` (the folder of its ``ACTIVATE.sh``) runs
these tests, which build a copy of the package with that environment's colcon, as a user would.
Without it they are skipped with that reason (CI cannot fetch the upstream sources).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from test.support.install import copy_sources
from weightlift_ros.nodes.dds_profile import PROFILES_ENV

ENV_VAR = "WEIGHTLIFT_ROS2_ENV"
ROS2_ENV = os.environ.get(ENV_VAR, "")
PACKAGE = "weightlift_ros"
LAUNCH = ["ros2", "launch", PACKAGE, "weightlift.launch.py"]
ARGUMENTS = ("mode", "driver", "schedule", "output_dir", "namespace", "bare", "rsp")

pytestmark = [
    pytest.mark.ros, pytest.mark.slow,
    pytest.mark.timeout(900),       # a colcon build (600 s budget) before the first, launches of a graph
    pytest.mark.skipif(not ROS2_ENV, reason=f"{ENV_VAR} is not set: it names the folder of the "
                       "ACTIVATE.sh that shared/tools/ros2cli/build.sh builds (the upstream ros2 "
                       "CLI and launch)"),
]

# The tiniest schedule: the imitation trial, then 2 timing and 2 PD trials at 0 kg.
TINY = """learner:
  ros__parameters:
    schedule:
      max_payload: 0.0
      timing_trials: 2
      pd_trials: 2
"""


def _clean_env(env: dict[str, str]) -> dict[str, str]:
    """The test's ROS environment (its own domain, localhost only) without this venv's paths:
    ACTIVATE.sh sets up the upstream environment and the install. Nor this checkout's Fast DDS
    profile, which test/conftest.py sets for the suite's own processes: each
    node of the install picks its own, as under a user's launch - given another file, the
    adapter kept it, lost its 10 ms heartbeat and waited out 5 s for every reset's
    acknowledgements."""
    out = {k: v for k, v in env.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "AMENT_PREFIX_PATH", "WEIGHTLIFT_CONFIG_DIR",
                        PROFILES_ENV)}
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return out


def _in_env(install: Path | None, argv: list[str]) -> list[str]:
    activate = Path(ROS2_ENV) / "ACTIVATE.sh"
    prefix = shlex.quote(str(install)) if install else "-"
    return ["bash", "-c", f". {shlex.quote(str(activate))} {prefix} && exec {shlex.join(argv)}"]


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not (Path(ROS2_ENV) / "ACTIVATE.sh").is_file():
        pytest.fail(f"{ENV_VAR}={ROS2_ENV}: no ACTIVATE.sh there")
    ws = tmp_path_factory.mktemp("launch_ws")
    copy_sources(ws / "src" / PACKAGE)
    r = subprocess.run(_in_env(None, ["colcon", "build", "--packages-select", PACKAGE]), cwd=ws,
                       env=_clean_env(dict(os.environ)), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / "install"


def _group_alive(pgid: int) -> list[str]:
    out = subprocess.run(["ps", "-eo", "pgid=,pid=,args="], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if line.split()[0] == str(pgid)]


def _no_process_left(pgid: int) -> None:
    """Every process the launch started has ended (an orphaned node keeps the group id)."""
    deadline = time.monotonic() + 30
    while (left := _group_alive(pgid)) and time.monotonic() < deadline:
        time.sleep(0.2)
    if left:
        os.killpg(pgid, signal.SIGKILL)
    assert not left, left


def _launch(install: Path, env: dict[str, str], cwd: Path, *args: str,
            timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``ros2 launch`` to its end, in a process group of its own that must be empty after it."""
    argv = _in_env(install, [*LAUNCH, *args])
    p = subprocess.Popen(argv, cwd=cwd, env=_clean_env(env), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    _no_process_left(p.pid)
    return subprocess.CompletedProcess(argv, p.returncode, out, err)


def test_show_args_lists_every_argument(install: Path, ros_env: dict[str, str],
                                        tmp_path: Path) -> None:
    r = _launch(install, ros_env, tmp_path, "--show-args", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ARGUMENTS:
        assert f"'{name}':" in r.stdout, name
    assert "(default: 'lockstep')" in r.stdout and "(default: 'learning_short.yaml')" in r.stdout
    assert "robot_state_publisher" in r.stdout and "(default: 'false')" in r.stdout


def test_a_tiny_schedule_runs_to_its_end(install: Path, ros_env: dict[str, str],
                                         tmp_path: Path) -> None:
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY)
    r = _launch(install, ros_env, tmp_path, "mode:=lockstep", f"schedule:={schedule}",
                "output_dir:=out")
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    run = tmp_path / "out" / "run_000"          # relative to the folder ros2 launch ran in
    records = [json.loads(line) for line in (run / "trials.jsonl").read_text().splitlines()]
    assert [(rec["phase"], rec["payload"]) for rec in records] == \
        [("timing", 0.0)] * 2 + [("pd", 0.0)] * 2
    summary = json.loads((run / "summary.json").read_text())
    assert summary["trials"] == 4
    assert (run / "bags" / "imitation" / "metadata.yaml").is_file()
    # our handler's Shutdown, triggered by the learner's exit (launch logs it this way)
    assert re.search(r"process\[learner-\d+\] was required: shutting down", log), log
    assert "process has finished cleanly" in log


@pytest.mark.parametrize("driver", ["core", "mujoco"])
def test_a_bare_arm_with_its_adapter_runs_a_tiny_schedule(install: Path, ros_env: dict[str, str],
                                                          tmp_path: Path, driver: str) -> None:
    """``bare:=true``: the driver (either) as ``bare_arm`` (the ros2_control topics only) and
    ``driver_adapter`` as the driver; every reset a homing move, every record and bag as usual."""
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY)
    r = _launch(install, ros_env, tmp_path, "bare:=true", f"driver:={driver}",
                f"schedule:={schedule}", "output_dir:=out")
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    assert "(bare, with driver_adapter)" in log and "adapter up (lockstep)" in log
    run = tmp_path / "out" / "run_000"
    records = [json.loads(line) for line in (run / "trials.jsonl").read_text().splitlines()]
    assert len(records) == 4 and all(rec["lost_messages"] == 0 for rec in records)
    # a homed start, not the exact one: every trial after the first starts a little off it
    assert all(rec["t0_ns"] > 0 for rec in records)


def test_a_failing_learner_fails_the_launch(install: Path, ros_env: dict[str, str],
                                           tmp_path: Path) -> None:
    schedule = tmp_path / "bad.yaml"
    schedule.write_text(TINY.replace("timing_trials: 2", "timing_trials: -2"))
    r = _launch(install, ros_env, tmp_path, f"schedule:={schedule}", "output_dir:=out",
                timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "learner exited with code 2" in r.stdout + r.stderr
    r = _launch(install, ros_env, tmp_path, "schedule:=no_such_schedule.yaml", timeout=120)
    assert r.returncode == 1 and "schedule: config file not found" in r.stdout + r.stderr


def test_rsp_without_robot_state_publisher_starts_nothing(install: Path, ros_env: dict[str, str],
                                                          tmp_path: Path) -> None:
    """Where robot_state_publisher is missing (the PyPI wheels), rsp:=true is refused before any
    node starts (_launch: no process left behind)."""
    have = subprocess.run(_in_env(install, ["ros2", "pkg", "prefix", "robot_state_publisher"]),
                          env=_clean_env(ros_env), capture_output=True, text=True, timeout=120)
    if have.returncode == 0:
        pytest.skip("robot_state_publisher is installed here")
    r = _launch(install, ros_env, tmp_path, "rsp:=true", timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "rsp:=true: robot_state_publisher is not installed" in r.stdout + r.stderr
    assert "process started" not in r.stdout + r.stderr


@pytest.fixture
def launched(install: Path, ros_env: dict[str, str],
             tmp_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    """The default launch (the short schedule, minutes), in a process group of its own."""
    log = open(tmp_path / "launch.log", "wb")
    p = subprocess.Popen(_in_env(install, [*LAUNCH, "output_dir:=out"]), cwd=tmp_path,
                         env=_clean_env(ros_env), stdout=log, stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        yield p
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        log.close()


def test_ctrl_c_stops_every_node(launched: subprocess.Popen[bytes], tmp_path: Path) -> None:
    trials = tmp_path / "out" / "run_000" / "trials.jsonl"
    deadline = time.monotonic() + 300
    while not (trials.is_file() and trials.read_text().strip()):
        assert launched.poll() is None, (tmp_path / "launch.log").read_text()
        assert time.monotonic() < deadline, "no trial within 300 s"
        time.sleep(0.5)
    # what a terminal's Ctrl-C does: SIGINT to the whole foreground process group
    os.killpg(launched.pid, signal.SIGINT)
    assert launched.wait(timeout=120) == 0, (tmp_path / "launch.log").read_text()
    _no_process_left(launched.pid)
    log = (tmp_path / "launch.log").read_text()
    assert log.count("process has finished cleanly") == 3, log
    assert "interrupted; finished trials are in" in log


def test_a_namespaced_launch_moves_every_name(install: Path, ros_env: dict[str, str],
                                              tmp_path: Path) -> None:
    """``namespace:=arm1``: ``ros2 topic list`` shows every name of the contract below /arm1 and
    none at the root, and the tiny schedule runs to its end there."""
    from weightlift_ros.rosio import contract

    # every name of the contract but /tf and /tf_static, which only the bags carry (docs/bags.md)
    names = [n for n in contract.TOPICS if n not in (contract.TF, contract.TF_STATIC)]
    schedule = tmp_path / "tiny.yaml"
    # long enough (40 trials) for a few `ros2 topic list` (3-5 s each) to see the graph still up
    schedule.write_text(TINY.replace("timing_trials: 2", "timing_trials: 20")
                        .replace("pd_trials: 2", "pd_trials: 20"))
    log = open(tmp_path / "launch.log", "wb")
    p = subprocess.Popen(_in_env(install, [*LAUNCH, "namespace:=arm1", f"schedule:={schedule}",
                                           "output_dir:=out"]),
                         cwd=tmp_path, env=_clean_env(ros_env), stdout=log,
                         stderr=subprocess.STDOUT, start_new_session=True)
    try:
        trials = tmp_path / "out" / "run_000" / "trials.jsonl"
        deadline = time.monotonic() + 300
        while not (trials.is_file() and trials.read_text().strip()) and p.poll() is None:
            assert time.monotonic() < deadline, "no trial within 300 s"
            time.sleep(0.2)
        # a listing can be taken before discovery has met every node (one once lacked the
        # controller's /arm1/motor_program/trial_start): list again while the launch runs,
        # until every name asserted below is there
        expected = {contract.resolve(name, "/arm1") for name in names}
        expected |= {"/arm1/clock", "/arm1/learner/trials"}
        listed: list[str] = []
        while p.poll() is None and not expected <= set(listed):
            listed = subprocess.run(_in_env(install, ["ros2", "topic", "list", "--no-daemon"]),
                                    env=_clean_env(ros_env), capture_output=True, text=True,
                                    timeout=120).stdout.split()
        assert p.wait(timeout=600) == 0, (tmp_path / "launch.log").read_text()
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        log.close()
    _no_process_left(p.pid)
    for name in names:
        assert contract.resolve(name, "/arm1") in listed, (name, listed)
        assert name not in listed, (name, listed)
    assert "/arm1/learner/trials" in listed and "/arm1/clock" in listed
    assert len((tmp_path / "out" / "run_000" / "trials.jsonl").read_text().splitlines()) == 40
