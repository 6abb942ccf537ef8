"""The learner in the real three-process lockstep graph, end to end: a tiny schedule learned over
service calls, every trial's bag written and read back by rosbags and by mcap, ``weightlift
evaluate`` agreeing with the live records, the run resumed after SIGKILL with no trial lost or
repeated - and the whole run identical to the in-process run with the same seed. Then the
``weightlift graph`` launcher: Ctrl-C stops every node cleanly, a second call resumes and finishes.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from test.support.graph import (
    GRAPH_CONFIG,
    ONE_PAYLOAD,
    ONE_PAYLOAD_TRIALS,
    TINY,
    TRIALS,
    WORLD,
    check_run,
    n_records,
    node_cmd,
    wait_for,
)
from test.support.procs import Processes
from test.support.scene import assert_scene_is_the_recorded_arm
from weightlift_ros.app.bagtools import evaluate
from weightlift_ros.engine.imitation import imitate, imitation_program
from weightlift_ros.rosio import bag_reader, contract, typestore
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.run.records import RunFolder

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def read_back_with_both_readers(path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    b = bag_reader.Bag.open(path)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in b.info["topics_with_message_count"]}
    seen: dict[str, int] = dict.fromkeys(counts, 0)
    q_rosbags = []
    with AnyReader([path], default_typestore=typestore.typestore()) as reader:
        for c, _, raw in reader.messages():
            seen[c.topic] += 1
            if c.topic == contract.JOINT_STATES:
                m: Any = reader.deserialize(raw, c.msgtype)
                q_rosbags.append(list(m.position))
    assert seen == counts
    q_mcap = []
    with open(b.mcap_path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _, channel, _, decoded in r.iter_decoded_messages():
            if channel.topic == contract.JOINT_STATES:
                q_mcap.append(list(decoded.position))
            if channel.topic == contract.TRIALS:
                assert {kv.key for kv in decoded.values} >= {"run", "trial", "payload", "phase",
                                                             "sigma", "cost", "outcome", "gains"}
    assert q_mcap == q_rosbags and len(q_mcap) == counts[contract.JOINT_STATES] > 100


@pytest.mark.timeout(600)   # a graph run, twice
def test_learner_graph_records_resumes_after_sigkill_and_matches_in_process(
        processes: Processes, tmp_path: Path) -> None:
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(TINY)
    out = tmp_path / "bags"
    folder = RunFolder(out, 0)
    cfg = str(GRAPH_CONFIG)
    processes.start("simulator", node_cmd("weightlift_ros.nodes.simulator", "--params-file", cfg))
    processes.start("controller", node_cmd("weightlift_ros.nodes.controller", "--params-file", cfg))
    # Last file wins over the graph file's learner section (a -p override would not).
    mine = tmp_path / "learner.yaml"
    mine.write_text(f"learner:\n  ros__parameters:\n    output_dir: {out}\n    trial_retries: 6\n")
    learner_args = ["--params-file", cfg, "--params-file", str(schedule), "--params-file", str(mine)]
    first = processes.start("learner", node_cmd("weightlift_ros.nodes.learner", *learner_args))
    wait_for(lambda: n_records(folder) >= 6, 180, "6 finished trials", processes)
    first.send_signal(signal.SIGKILL)           # mid-run, most likely mid-trial
    first.wait(10)
    killed_at = n_records(folder)
    assert killed_at < TRIALS
    second = processes.start("learner2", node_cmd("weightlift_ros.nodes.learner", *learner_args))
    wait_for(lambda: second.poll() is not None, 240, "the resumed learner to finish", processes)
    assert second.returncode == 0, processes.log("learner2")
    log = processes.log("learner2")
    assert f"resuming run 0 at trial {killed_at}" in log
    assert "learned: max payload" in log
    check_run(folder, schedule)
    # The imitation trial ran over the graph once (the resumed learner took the initial program
    # from config.json); its switch times are the in-process ones to the last digit.
    assert "imitation trial over the graph: goal" in processes.log("learner")
    assert "imitation trial over the graph" not in log and "the imitation trial is not repeated" in log
    info = json.loads((folder.path / "imitation.json").read_text())
    assert info["outcome"] == "goal" and info["switch_times"] == imitate(WORLD).switch_times
    config = json.loads(folder.config_file.read_text())
    assert config["initial_program"] == imitation_program(WORLD).to_json()
    judged = evaluate(folder.imitation_bag_path, WORLD.task)
    assert judged["agrees"] is True and judged["trial"] == "imitation"
    assert judged["outcome"] == "goal" and judged["cost"] == info["cost"]
    for t in (0, killed_at, TRIALS - 1):
        read_back_with_both_readers(folder.bag_path(t))
        text = assert_scene_is_the_recorded_arm(folder.bag_path(t))
        assert text == robot_description(WORLD, folder.records()[t].payload)
    assert "bags: /robot_description as the driver published it" in log    # not generated
    # replay --verify against the graph's (idle, lockstep) simulator reproduces a recorded trial
    replay = node_cmd("weightlift_ros.nodes.replay")[:3]
    r = subprocess.run([*replay, str(folder.bag_path(killed_at)), "--verify", "--no-spawn", "--json"],
                       env=processes.env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    v = json.loads(r.stdout.strip().splitlines()[-1])
    assert v["max_deviation"] <= 1e-12 and v["steps"] > 100


def _children_gone(pids: list[int], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(Path(f"/proc/{p}").exists() and "zombie" not in
                   Path(f"/proc/{p}/status").read_text(errors="ignore").lower() for p in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.timeout(600)   # a graph run, twice
def test_graph_command_ctrl_c_then_resume(ros_env: dict[str, str], tmp_path: Path) -> None:
    schedule = tmp_path / "one_payload.yaml"
    schedule.write_text(ONE_PAYLOAD)
    out = tmp_path / "bags"
    folder = RunFolder(out, 0)
    argv = [str(Path(sys.executable).parent / "weightlift"), "graph", "--schedule", str(schedule),
            "--out", str(out), "--progress", "1", "--check", "3", "--json"]
    log1 = tmp_path / "graph1.log"
    with open(log1, "wb") as f:
        p = subprocess.Popen([*argv, "--no-plots"], env=ros_env, stdout=f, stderr=subprocess.STDOUT,
                             start_new_session=True, cwd=tmp_path)
    try:
        wait_for(lambda: n_records(folder) >= 3, 180, "3 trials through `weightlift graph`")
        os.killpg(p.pid, signal.SIGINT)             # Ctrl-C at the terminal
        assert p.wait(60) == 130
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    text = log1.read_text()
    pids = [int(m) for m in re.findall(r"\(pid=(\d+)\)", text)]
    assert len(pids) == 3, text
    assert _children_gone(pids, 5), "a node outlived `weightlift graph`"
    assert "[learner]" in text and "graph: stopping the nodes" in text
    info = json.loads(text.strip().splitlines()[-1])
    assert info["interrupted"] is True and info["trials"] == n_records(folder) < ONE_PAYLOAD_TRIALS
    assert all(c["agrees"] for c in info["checks"])
    # Run again: it resumes and finishes the schedule.
    r = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["trials"] == ONE_PAYLOAD_TRIALS and info["finished"] is True
    assert info["interrupted"] is False
    assert info["max_payload"] == 0.0 and info["bags"] == str(folder.path / "bags")
    assert len(info["checks"]) == 3 and all(c["agrees"] for c in info["checks"])
    assert "graph: done after" in r.stdout and "max payload 0 kg" in r.stdout
    assert "figures: 3 PNG in " in r.stderr, r.stderr[-2000:]     # stderr beside --json
    assert "figures:" not in text                                 # the first run's --no-plots
    assert [rec.trial for rec in folder.records()] == list(range(ONE_PAYLOAD_TRIALS))


@pytest.mark.parametrize(("params", "field"), [
    ("schedule:\n      pd_trials: 0", "schedule.pd_trials"),
    ("record: [/nope]", "record"),
    ("schedule:\n      max_payload: 2", "schedule.max_payload"),
    ("noise_q_std: 2.0", "noise_q_std"),
    ("imitation: demo", "imitation"),
])
def test_learner_refuses_bad_parameters(ros_env: dict[str, str], tmp_path: Path, params: str,
                                        field: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(f"learner:\n  ros__parameters:\n    {params}\n")
    r = subprocess.run(node_cmd("weightlift_ros.nodes.learner", "--params-file", str(f),
                                "-p", f"output_dir:={tmp_path / 'out'}"),
                       env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    err = [line for line in r.stderr.splitlines() if line.startswith("learner: error:")]
    assert len(err) == 1 and field in err[0]
    assert not (tmp_path / "out").exists()          # nothing written


def test_graph_refuses_a_missing_config(ros_env: dict[str, str], tmp_path: Path) -> None:
    r = subprocess.run([str(Path(sys.executable).parent / "weightlift"), "graph", "--config",
                        "nope.yaml", "--out", str(tmp_path / "out")],
                       env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "nope.yaml" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
