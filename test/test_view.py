"""The live view for Foxglove (``weightlift view``): a WebSocket client on loopback that speaks the
Foxglove protocol (test/foxglove_client.py, no Foxglove code) subscribes to what a real view
serves - of a trial bag played back (``weightlift view``, ``replay --view``), and of a real lockstep
graph - and decodes it: the scene's arm is the core's geometry of the very samples sent, the joint
states are decimated to 50 Hz of sample time, the learner's trial records arrive whole, and the
bag's scene (``/robot_description``, ``/tf_static``, ``/tf``, ``/arm/markers``, the ROS types) is
served too, live as from a bag. Each serving is seen by a client offering only one of the two
subprotocol names. The shipped layout names only what a recorded bag has."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.typing import Subprotocol

from test.foxglove_client import CURRENT, LEGACY, SUBPROTOCOLS, Received, collect, connect_when_up
from test.support.messages import CUSTOM, T0, synthetic_messages
from test.support.procs import Processes
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.model.world import World
from weightlift_ros.nodes import recorder
from weightlift_ros.rosio import bag_writer, contract, tf
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.foxglove_scene import LAYOUT, SCENE
from weightlift_ros.rosio.frames import to_world
from weightlift_ros.rosio.urdf import payload_diameter, robot_description
from weightlift_ros.sim.geometry import joint_points

REPO = Path(__file__).resolve().parent.parent


def rest_of_output(p: subprocess.Popen[str]) -> str:
    """What a stopped process wrote after the lines already read. Not ``communicate(timeout=)``:
    it reads the pipe's file descriptor and so loses what ``readline`` left in the buffer."""
    p.wait(timeout=30)
    assert p.stdout is not None
    return p.stdout.read()
WORLD = World.load()
PERIOD_NS = 20_000_000          # config/nodes.yaml: view.rate_hz 50
JS, TRIALS = contract.JOINT_STATES, contract.TRIALS
LAYOUT_FILE = REPO / "config" / LAYOUT


def stamp(msg: dict[str, Any]) -> int:
    t = msg["timestamp"]
    return int(t["sec"]) * 1_000_000_000 + int(t["nsec"])


def arm_points(scene: dict[str, Any]) -> list[tuple[float, float, float]]:
    arm = next(e for e in scene["entities"] if e["id"] == "arm")
    return [(p.get("x", 0.0), p.get("y", 0.0), p.get("z", 0.0)) for p in arm["lines"][0]["points"]]


def expected_points(q: list[float]) -> list[tuple[float, float, float]]:
    x1, y1, x2, y2, x3, y3 = joint_points(WORLD.arm.packed(), np.array(q))
    return [to_world(x, y) for x, y in ((0.0, 0.0), (x1, y1), (x2, y2), (x3, y3))]


def check_channels(got: Received) -> None:
    assert got.subprotocol in SUBPROTOCOLS
    assert got.server_info is not None and got.server_info["name"] == "weightlift_ros"
    assert got.channels[SCENE]["encoding"] == "protobuf"
    assert got.channels[SCENE]["schemaName"] == "foxglove.SceneUpdate"
    assert got.channels[JS]["encoding"] == "json" and got.channels[TRIALS]["encoding"] == "json"
    # the bag's own types, as CDR; every topic the layout names is served
    for t in contract.SCENE:
        assert got.channels[t]["encoding"] == "cdr", t
        assert got.channels[t]["schemaName"] == contract.TOPICS[t].msgtype, t
    assert layout_names()[0] <= set(got.channels)


def check_tf_follows_samples(got: Received, q_at: Callable[[int], Any] | None = None) -> None:
    """Each /tf is the description's chain at its sample's q (``q_at``, default: the sample
    sent at that stamp): the arm the URDF layer draws."""
    (_, urdf), *_ = got.messages[contract.ROBOT_DESCRIPTION]
    chain = tf.Chain.from_urdf(urdf.data)
    sent = {stamp(m): m["position"] for _, m in got.messages[JS]}
    samples = q_at or sent.__getitem__
    assert got.messages[contract.TF_STATIC] and got.messages[contract.TF]
    checked = 0
    for _, msg in got.messages[contract.TF]:
        ts = msg.transforms
        at = ts[0].header.stamp.sec * 1_000_000_000 + ts[0].header.stamp.nanosec
        if q_at is None and at not in sent:
            continue        # live: its sample went out just before this client subscribed to it
        checked += 1
        want = chain.transforms(dict(zip(WORLD.arm.joint_names, samples(at), strict=True)))
        assert [(t.header.frame_id, t.child_frame_id) for t in ts] == [(w.parent, w.child)
                                                                       for w in want]
        for t, w in zip(ts, want, strict=True):
            r = t.transform.rotation
            assert np.allclose([r.x, r.y, r.z, r.w], w.rotation, rtol=0, atol=1e-12)
    assert checked >= min(10, len(got.messages[contract.TF]) - 1)


def layout_names() -> tuple[set[str], set[str]]:
    """(topics, frames) the shipped layout names."""
    layout = json.loads(LAYOUT_FILE.read_text())
    topics: set[str] = set()
    frames: set[str] = set()
    for panel, cfg in layout["configById"].items():
        kind = panel.split("!")[0]
        if kind == "3D":
            topics |= set(cfg["topics"])
            frames |= {cfg["followTf"], *(k.removeprefix("frame:") for k in cfg["transforms"]),
                       *(layer["frameId"] for layer in cfg["layers"].values())}
        elif kind == "Plot":
            topics |= {p["value"].split(".")[0] for p in cfg["paths"]}
        elif kind == "RawMessages":
            topics.add(cfg["topicPath"].split(".")[0])
        else:
            raise AssertionError(f"a panel this test does not know: {panel}")
    return topics, frames


def check_scene_follows_samples(got: Received) -> None:
    """Each scene update draws the sample sent with the same log time, with the arena."""
    samples = {t: m for t, m in got.messages[JS]}
    scenes = got.messages[SCENE]
    assert scenes
    for t, scene in scenes:
        q = samples[t]["position"]
        assert np.allclose(arm_points(scene), expected_points(q), rtol=0, atol=1e-12)
    arena = next(e for e in scenes[-1][1]["entities"] if e["id"] == "arena")
    assert len(arena["cubes"]) == len(WORLD.arena.rects)
    assert [t["text"] for t in arena["texts"]] == list(WORLD.arena.names)
    assert all(e["frame_id"] == contract.WORLD_FRAME for e in scenes[-1][1]["entities"])


def check_decimated(stamps: list[int]) -> None:
    assert stamps == sorted(stamps)
    assert all(b - a >= PERIOD_NS for a, b in itertools.pairwise(stamps))


# --- a bag played back (no ROS) -----------------------------------------------------------------
@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any, Any]:
    msgs, r, tr = synthetic_messages(imitation_program(WORLD), 0.5)
    assert r.outcome == "goal"
    # with its scene, as the learner's recorder writes a trial bag
    scene, _ = recorder.BagScene(WORLD).messages(msgs, contract.RECORDED, 0.5, T0, None)
    path = bag_writer.write_bag(tmp_path_factory.mktemp("view") / "trial_00000", [*scene, *msgs],
                                contract.RECORDED, CUSTOM)
    return path, r, tr


def test_the_layout_names_only_what_a_recorded_bag_has(bag: tuple[Path, Any, Any]) -> None:
    from rosbags.highlevel import AnyReader

    topics, frames = layout_names()
    # the panels: the arm in 3D (description, TF, markers), q and tau, the trial records
    assert topics == {contract.ROBOT_DESCRIPTION, contract.TF, contract.TF_STATIC,
                      contract.MARKERS, JS, TRIALS}
    b = Bag.open(bag[0])
    for t in topics:
        assert b.counts.get(t, 0) > 0, t
    seen: set[str] = set()
    with AnyReader([bag[0]]) as reader:
        for conn, _, raw in reader.messages([c for c in reader.connections
                                             if c.topic in (contract.TF, contract.TF_STATIC,
                                                            contract.MARKERS)]):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == contract.MARKERS:
                seen |= {m.header.frame_id for m in msg.markers}
            else:
                seen |= {f for t in msg.transforms for f in (t.header.frame_id, t.child_frame_id)}
    assert contract.WORLD_FRAME in frames and frames <= seen, frames - seen
    layout = json.loads(LAYOUT_FILE.read_text())
    assert layout["configById"]["3D!weightlift"]["followTf"] == contract.WORLD_FRAME
    # the plots: q and tau of every joint, fields of the recorded sensor_msgs/JointState
    plotted = [p["value"] for k, c in layout["configById"].items() if k.startswith("Plot!")
               for p in c["paths"]]
    n = len(WORLD.arm.joint_names)
    assert sorted(plotted) == sorted(f"{JS}.{f}[{i}]" for f in ("position", "effort")
                                     for i in range(n))
    # every panel is placed
    placed = re.findall(r'"((?:3D|Plot|RawMessages)![^"]+)"', json.dumps(layout["layout"]))
    assert sorted(placed) == sorted(layout["configById"])


@pytest.mark.parametrize("subprotocol", [LEGACY, CURRENT])
def test_a_bag_played_to_a_foxglove_client(bag: tuple[Path, Any, Any], subprotocol: str) -> None:
    path, result, tr = bag
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "weightlift_ros.app.cli", "view", str(path),
                          "--port", "0", "--speed", "20"], env=env, cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    try:
        assert p.stdout is not None
        first = p.stdout.readline()
        m = re.search(r"serving (ws://127\.0\.0\.1:\d+) \(open Foxglove", first)
        assert m, first
        got = collect(m.group(1), played_whole(path), within=120,
                      subprotocols=[Subprotocol(subprotocol)])
    finally:
        os.killpg(p.pid, signal.SIGINT)
        out = rest_of_output(p)
    assert p.returncode == 0, out
    assert f"view: layout: {LAYOUT_FILE}" in out
    assert got.subprotocol == subprotocol
    check_channels(got)
    check_played_bag(got, path, result, tr)


def played_whole(path: Path) -> Callable[[Received], bool]:
    """Enough of a bag played: its trial record and every message of its scene (a scene message
    may share the record's log time and come after it)."""
    counts = Bag.open(path).counts

    def enough(got: Received) -> bool:
        return bool(got.messages.get(TRIALS)) and all(
            len(got.messages.get(t, [])) >= counts[t] for t in contract.SCENE)
    return enough


def check_played_bag(got: Received, path: Path, result: Any, tr: Any) -> None:
    """What a client got of ``path`` played whole: its samples decimated, its scene as recorded."""
    # the bag's samples at 1 ms from T0, decimated to 50 Hz of sample time: every 20th, exactly
    n = len(tr.t)
    js = got.messages[JS]
    assert len(js) == (n - 1) // 20 + 1
    t0 = stamp(js[0][1])
    for k, (log_time, msg) in enumerate(js):
        assert stamp(msg) == log_time == t0 + k * PERIOD_NS
        assert msg["name"] == list(WORLD.arm.joint_names)
        assert msg["position"] == tr.q[20 * k].tolist()
        assert msg["velocity"] == tr.qd[20 * k].tolist()
    check_decimated([stamp(m) for _, m in js])
    check_scene_follows_samples(got)
    ball = next(e for e in got.messages[SCENE][-1][1]["entities"] if e["id"] == "arm")["spheres"][0]
    assert math.isclose(ball["size"]["x"], payload_diameter(0.5), rel_tol=0, abs_tol=1e-12)
    (_, record), = got.messages[TRIALS]
    assert record["outcome"] == "goal" and record["cost"] == result.cost and record["payload"] == 0.5
    # the bag's scene as it recorded it: each topic's messages, in order, at their log times
    b = Bag.open(path)
    for t in contract.SCENE:
        recorded = [m.log_time_ns for m in b.messages([t])]
        assert [at for at, _ in got.messages[t]][-len(recorded):] == recorded, t
    check_tf_follows_samples(got, lambda at: tr.q[(at - T0) // 1_000_000].tolist())


@pytest.mark.ros
def test_replay_view_plays_the_bag_to_a_foxglove_client(bag: tuple[Path, Any, Any],
                                                        ros_env: dict[str, str]) -> None:
    path, result, tr = bag
    env = dict(ros_env, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "weightlift_ros.nodes.replay", str(path), "--view",
                          "--view-port", "0", "--rate", "4", "--wait-for-subscribers", "120"],
                         env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    try:
        assert p.stdout is not None
        lines: list[str] = []
        while not (m := re.search(r"serving (ws://127\.0\.0\.1:\d+) \(open Foxglove",
                                  lines[-1] if lines else "")):
            lines.append(p.stdout.readline())
            assert lines[-1], "".join(lines)
        got = collect(m.group(1), played_whole(path), within=120, subprotocols=[LEGACY])
    finally:
        os.killpg(p.pid, signal.SIGINT)
        out = rest_of_output(p)
    out = "".join(lines) + out
    assert p.returncode == 0, out
    assert f"replay: layout: {LAYOUT_FILE}" in out and "replayed " in out
    check_channels(got)
    check_played_bag(got, path, result, tr)


def foxglove_client_js() -> dict[str, str] | None:
    """The environment in which node finds @foxglove/ws-protocol and ws (test/js/README.md)."""
    modules = Path(os.environ.get("WEIGHTLIFT_MCAP_JS", REPO / "test" / "js" / "node_modules"))
    if shutil.which("node") is None or not (modules / "@foxglove" / "ws-protocol").is_dir():
        return None
    return {**os.environ, "NODE_PATH": str(modules)}


def test_foxglove_s_own_client_sees_the_bag(bag: tuple[Path, Any, Any]) -> None:
    """Opt-in: @foxglove/ws-protocol's FoxgloveClient (0.8.0), which offers only
    foxglove.websocket.v1, gets every channel of ``weightlift view BAG`` and its messages, and
    Foxglove's own ROS 2 deserializer reads the CDR ones."""
    node_env = foxglove_client_js()
    if node_env is None:
        pytest.skip("node or test/js/node_modules/@foxglove/ws-protocol missing (test/js/README.md)")
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "weightlift_ros.app.cli", "view", str(bag[0]),
                          "--port", "0", "--speed", "4", "--loop"], env=env, cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    try:
        assert p.stdout is not None
        first = p.stdout.readline()
        m = re.search(r"serving (ws://127\.0\.0\.1:\d+) \(open Foxglove", first)
        assert m, first
        topics = sorted(layout_names()[0] | {SCENE})
        r = subprocess.run(["node", str(REPO / "test" / "js" / "foxglove_client_check.js"),
                            m.group(1), "3", "120", *topics], env=node_env, capture_output=True,
                           text=True, timeout=180)
    finally:
        os.killpg(p.pid, signal.SIGINT)
        p.communicate(timeout=30)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["ok"] and got["errors"] == [], got
    assert got["subprotocol"] == LEGACY and got["server"]["name"] == "weightlift_ros"
    for t in contract.SCENE:
        assert got["channels"][t] == {"encoding": "cdr", "schemaName": contract.TOPICS[t].msgtype}
    # decoded as Foxglove decodes them (@foxglove/rosmsg2-serialization over the advertised text)
    last = got["last"]
    assert last[contract.ROBOT_DESCRIPTION]["data"] == robot_description(WORLD, 0.5)
    assert [(t["header"]["frame_id"], t["child_frame_id"]) for t in last[contract.TF]["transforms"]] \
        == list(zip((contract.WORLD_FRAME, *contract.LINK_FRAMES[:2]), contract.LINK_FRAMES,
                     strict=True))
    assert {m["header"]["frame_id"] for m in last[contract.MARKERS]["markers"]} == {contract.WORLD_FRAME}
    assert last[JS]["name"] == list(WORLD.arm.joint_names)


def test_replay_view_refuses_a_port_out_of_range_and_verify(capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    from weightlift_ros.nodes.replay import parse_args

    for argv, what in ((["b", "--view", "--view-port", "70000"], "--view-port"),
                       (["b", "--view", "--verify"], "--verify")):
        with pytest.raises(SystemExit) as e:
            parse_args(argv)
        assert e.value.code == 2 and what in capsys.readouterr().err
    assert parse_args(["b", "--view", "--view-port", "0"]).view_port == 0


def test_the_view_refuses_a_port_out_of_range(capsys: pytest.CaptureFixture[str]) -> None:
    from weightlift_ros.app.cli import main

    with pytest.raises(SystemExit) as e:
        main(["view", "x", "--port", "70000"])
    assert e.value.code == 2
    assert "--port" in capsys.readouterr().err


def test_the_view_refuses_a_missing_bag_before_serving(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from weightlift_ros.app.cli import main

    with pytest.raises(SystemExit) as e:
        main(["view", str(tmp_path / "nope"), "--port", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and "metadata.yaml" in err[0]


# --- the live graph ------------------------------------------------------------------------------
@pytest.mark.ros
def test_a_live_lockstep_graph_seen_by_a_foxglove_client(processes: Processes,
                                                          ros_domain: int) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    from test.ros_graph_client import GraphClient, run_graph_trial
    from weightlift_ros.nodes import qos
    from weightlift_ros.nodes.learner import trial_status
    from weightlift_ros.search.trial_record import TrialRecord

    processes.start_module("simulator", "weightlift_ros.nodes.simulator", "--ros-args",
                           "-p", "mode:=lockstep")
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    processes.start("view", [sys.executable, "-m", "weightlift_ros.app.cli", "view", "--port",
                             "0"])
    client = GraphClient(ros_domain)
    try:
        url = client.wait_for(lambda: (m := re.search(r"serving (ws://127\.0\.0\.1:\d+)",
                                                      processes.log("view"))) and m.group(1),
                              60, "the view's address")
        done = threading.Event()
        box: list[Received] = []

        def watch() -> None:
            # an older client: it offers only the protocol's first name
            box.append(connect_when_up(url, lambda g: done.is_set() and bool(g.messages.get(TRIALS)),
                                       within=240, subprotocols=[LEGACY]))

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        client.wait_for(lambda: processes.log("view").count("\n") >= 1, 30, "the view's log")
        time.sleep(1.0)     # the client subscribes; only what comes after is asked of it
        client.wait_for(lambda: client.statuses(), 30, "a driver status")
        result, stream = run_graph_trial(client, WORLD.task, 0.5)
        # a driver status (1 Hz) names the payload, then the learner's record of this trial
        n_status = len(client.statuses())
        client.wait_for(lambda: len(client.statuses()) > n_status, 30, "a status after the trial")
        record = TrialRecord.of(0, 0, 0.5, "timing", 0, 0.1, result, result.cost,
                                imitation_program(WORLD).timing_vector(), imitation_program(WORLD))
        pub = client.node.create_publisher(DiagnosticStatus, contract.TRIALS, qos.TRIALS_QOS)
        done.set()          # before the record: its frame may be the last one the view sends
        pub.publish(trial_status(record))
        watcher.join(240)
        assert box, "the Foxglove client got nothing"
        got = box[0]
    finally:
        client.close()
    check_channels(got)
    js = got.messages[JS]
    check_decimated([stamp(m) for _, m in js])
    # the trial's samples, as the view sent them, are the graph's own
    recorded = {s: q for s, q in zip(stream.stamps, stream.q, strict=True)}
    in_trial = [(stamp(m), m["position"]) for _, m in js if stamp(m) in recorded]
    # ~140 could be sent (2.8 s at 50 Hz); the view takes samples best effort and drops what a
    # loaded machine cannot deliver in time, so only "many" is asked, not a count
    assert len(in_trial) >= 10
    for s, q in in_trial:
        assert q == recorded[s].tolist()
    check_scene_follows_samples(got)
    assert got.subprotocol == LEGACY
    # the live scene as a bag has it: the driver's description, TF of the samples sent, markers
    check_tf_follows_samples(got)
    assert got.messages[contract.MARKERS]
    assert all(m.header.frame_id == contract.WORLD_FRAME for _, msg in got.messages[contract.MARKERS]
               for m in msg.markers)
    # The payload's sphere is checked from a bag (test above): live, the view learns the payload
    # from the driver's once-a-second status, which a lockstep trial of 0.6 s may end before.
    records = [m for _, m in got.messages[TRIALS]]
    assert records[-1]["cost"] == result.cost and records[-1]["outcome"] == result.outcome


@pytest.mark.timeout(600)   # a graph run
@pytest.mark.ros
@pytest.mark.slow           # a whole (tiny) learning run: 1-4 min
def test_weightlift_graph_with_view_serves_the_learners_records(ros_env: dict[str, str],
                                                                 tmp_path: Path) -> None:
    from test.support.graph import SHORT
    from test.support.graph import SHORT_TRIALS as N_TRIALS
    from weightlift_ros.run.records import RunFolder

    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(SHORT)
    out = tmp_path / "bags"
    log = tmp_path / "graph.log"
    argv = [sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--schedule", str(schedule),
            "--out", str(out), "--view", "--view-port", "0", "--check", "1", "--no-plots"]
    with open(log, "wb") as f:
        # this checkout's package, whatever the folder the graph runs in
        p = subprocess.Popen(argv, env=dict(ros_env, PYTHONPATH=str(REPO)), stdout=f,
                             stderr=subprocess.STDOUT, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (m := re.search(r"serving (ws://127\.0\.0\.1:\d+)", log.read_text())):
            assert time.monotonic() < deadline and p.poll() is None, log.read_text()[-3000:]
            time.sleep(0.2)
        last = N_TRIALS - 1
        got = connect_when_up(m.group(1), lambda g: any(r["trial"] == last for _, r in
                                                        g.messages.get(TRIALS, [])), within=400,
                              subprotocols=[CURRENT])
        code = p.wait(120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    text = log.read_text()
    assert code == 0, text[-3000:]
    assert "graph: live view: open Foxglove, connect to ws://localhost:0" in text
    check_channels(got)
    check_decimated([stamp(m) for _, m in got.messages[JS]])
    check_scene_follows_samples(got)
    check_tf_follows_samples(got)
    # the records the view served are the learner's own, as its trials.jsonl has them
    records = {r.trial: r for r in RunFolder(out, 0).records()}
    served = [r for _, r in got.messages[TRIALS]]
    assert served and served[-1]["trial"] == last
    for r in served:
        mine = records[r["trial"]]
        assert (r["outcome"], r["cost"], r["payload"], r["x"]) == (mine.outcome, mine.cost,
                                                                  mine.payload, mine.x)
