"""A trial bag shows the arm: ``/robot_description``, ``/tf_static``, ``/tf`` and ``/arm/markers``
derived from the recorded joint states (nodes/recorder.py BagScene), read back with rosbags and
with mcap_ros2; every transform is the core's forward kinematics of the recorded q; the picture is
drawn from the bag's own /tf."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message

from test.support.messages import CUSTOM, T0, WORLD, Messages, synthetic_messages
from test.support.scene import (
    TOL,
    check_tree,
    forward_kinematics,
    samples_of,
)
from weightlift_ros.app import bagpicture
from weightlift_ros.app.cli import main as cli_main
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.nodes import recorder
from weightlift_ros.nodes.markers import ArmMarkers
from weightlift_ros.rosio import bag_reader, bag_writer, contract, tf, typestore
from weightlift_ros.rosio.frames import rotation_quaternion
from weightlift_ros.rosio.urdf import robot_description

PAYLOAD = 0.5
UNSCENED = tuple(t for t in contract.RECORDED if t not in contract.SCENE)


def scene_bag(path: Path, msgs: Messages, topics: tuple[str, ...] = contract.RECORDED,
              description: bytes | None = None, payload: float = PAYLOAD) -> tuple[Path, str]:
    scene, source = recorder.BagScene(WORLD).messages(msgs, topics, payload, T0, description)
    return bag_writer.write_bag(path, [*scene, *msgs], topics, CUSTOM), source


@pytest.fixture(scope="module")
def trial() -> Messages:
    msgs, r, _ = synthetic_messages(imitation_program(WORLD), PAYLOAD)
    assert r.outcome == "goal"
    return msgs


@pytest.fixture(scope="module")
def bag(trial: Messages, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return scene_bag(tmp_path_factory.mktemp("scene") / "trial_00000", trial)[0]


def test_tf_is_forward_kinematics_of_the_recorded_q_read_with_rosbags(bag: Path,
                                                                      trial: Messages) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    q_at = samples_of(trial)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        assert {c.topic for c in r.connections} == set(contract.RECORDED)
        by_topic: dict[str, list[Any]] = {}
        for c, _, raw in r.messages():
            by_topic.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))

    def transforms(msg: Any) -> list[tf.Transform]:
        return [tf.Transform(t.header.frame_id, t.child_frame_id,
                             (t.transform.translation.x, t.transform.translation.y,
                              t.transform.translation.z),
                             (t.transform.rotation.x, t.transform.rotation.y,
                              t.transform.rotation.z, t.transform.rotation.w))
                for t in msg.transforms]

    (static_msg,) = by_topic[contract.TF_STATIC]
    static = {t.child: t for t in transforms(static_msg)}
    assert set(static) == {contract.PAYLOAD_FRAME}
    stamps = []
    for msg in by_topic[contract.TF]:
        stamp = typestore.stamp_ns(msg.transforms[0].header.stamp)
        assert {typestore.stamp_ns(t.header.stamp) for t in msg.transforms} == {stamp}
        assert [t.child_frame_id for t in msg.transforms] == list(contract.LINK_FRAMES)
        check_tree(static, transforms(msg), q_at[stamp])
        stamps.append(stamp)
    # decimated to 50 Hz of sample time, from the first sample to the last
    assert stamps[0] == T0 and stamps[-1] == max(q_at)
    steps = np.diff(stamps)
    assert np.all(steps[:-1] == recorder.TF_PERIOD_NS) and 0 < steps[-1] <= recorder.TF_PERIOD_NS
    (description,) = by_topic[contract.ROBOT_DESCRIPTION]
    assert description.data == robot_description(WORLD, PAYLOAD)
    markers = by_topic[contract.MARKERS]
    assert len(markers) == math.ceil((stamps[-1] - T0) / recorder.MARKER_PERIOD_NS) + 1
    for m in markers:
        stamp = typestore.stamp_ns(m.markers[0].header.stamp)
        arm = next(x for x in m.markers if x.ns == "arm")
        fk = forward_kinematics(q_at[stamp])
        for p, frame in zip(arm.points, ("link1", "link2", "link3", "payload"), strict=True):
            assert max(abs(a - b) for a, b in zip((p.x, p.y, p.z), fk[frame][0],
                                                   strict=True)) < TOL


def test_tf_read_with_mcap_ros2_equals(bag: Path, trial: Messages) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    q_at = samples_of(trial)
    static: dict[str, tf.Transform] = {}
    n = 0
    with open(bag / "trial_00000_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=[contract.TF_STATIC, contract.TF]):
            got = [tf.Transform(t.header.frame_id, t.child_frame_id,
                                (t.transform.translation.x, t.transform.translation.y,
                                 t.transform.translation.z),
                                (t.transform.rotation.x, t.transform.rotation.y,
                                 t.transform.rotation.z, t.transform.rotation.w))
                   for t in msg.transforms]
            if channel.topic == contract.TF_STATIC:
                static = {t.child: t for t in got}
            else:
                stamp = msg.transforms[0].header.stamp
                check_tree(static, got, q_at[stamp.sec * 10**9 + stamp.nanosec])
                n += 1
    assert n > 100


def test_latched_topics_are_offered_transient_local(bag: Path) -> None:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
           for t in info["topics_with_message_count"]}
    for topic in (contract.TF_STATIC, contract.ROBOT_DESCRIPTION, contract.MARKERS):
        assert qos[topic]["durability"] == "transient_local" and qos[topic]["depth"] == 1
    assert qos[contract.TF]["durability"] == "volatile"
    assert qos[contract.TF]["reliability"] == "reliable"
    from mcap.reader import make_reader

    with open(bag / "trial_00000_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert "transient_local" in by_topic[contract.TF_STATIC].metadata["offered_qos_profiles"]


def test_scene_size_increase_within_15_percent(bag: Path, trial: Messages, tmp_path: Path) -> None:
    """The scene's share of a bag (docs/bags.md, "Size"): a goal trial of ~2 750 samples."""
    plain = bag_writer.write_bag(tmp_path / "plain", trial, UNSCENED, CUSTOM)
    increase = bag_reader.Bag.open(bag).size_bytes() / bag_reader.Bag.open(plain).size_bytes() - 1
    print(f"scene adds {increase:.1%}")
    assert 0.0 < increase <= 0.15


def test_description_is_the_drivers_when_it_is_for_this_payload(trial: Messages,
                                                                tmp_path: Path) -> None:
    scene = recorder.BagScene(WORLD)
    mine = robot_description(WORLD, PAYLOAD).replace("Generated by", "Published by a driver,")

    def cdr_string(text: str) -> bytes:
        T = typestore.typestore().types
        return typestore.encode("std_msgs/msg/String", T["std_msgs/msg/String"](data=text))

    assert scene.description(cdr_string(mine), PAYLOAD) == (mine, "driver")
    # one for another payload (a stale one) or none at all: generated from the learner's World
    other = cdr_string(robot_description(WORLD, 0.25))
    assert scene.description(other, PAYLOAD) == (robot_description(WORLD, PAYLOAD), "learner")
    assert scene.description(None, PAYLOAD)[1] == "learner"
    path, source = scene_bag(tmp_path / "t", trial, description=cdr_string(mine))
    assert source == "driver"
    (m,) = bag_reader.Bag.open(path).messages([contract.ROBOT_DESCRIPTION])
    assert typestore.decode("std_msgs/msg/String", m.data).data == mine


def test_tf_cdr_equals_rosbags_serialisation() -> None:
    rng = np.random.default_rng(3)
    chain = tf.Chain.from_urdf(robot_description(WORLD, 1.0))
    for _ in range(20):
        q = rng.normal(size=3) * 3
        moving = chain.transforms(dict(zip(WORLD.arm.joint_names, q, strict=True)))
        stamp = int(rng.integers(0, 2**31 * 10**9))
        assert tf.tf_cdr(moving, stamp) == tf.tf_message(moving, stamp)
    assert tf.tf_cdr(chain.static(), 0) == tf.tf_message(chain.static(), 0)
    assert tf.tf_cdr([], 5) == tf.tf_message([], 5)


def test_serialized_markers_equal_rclpys() -> None:
    """rclpy leaves CDR padding bytes as they were in memory, so the comparison is of the values
    (both re-serialised by rosbags, which writes zero padding)."""
    msgtype = contract.TOPICS[contract.MARKERS].msgtype

    def canonical(b: bytes) -> bytes:
        return typestore.encode(msgtype, typestore.decode(msgtype, b))

    fast, reference = ArmMarkers(WORLD), ArmMarkers(WORLD)
    rng = np.random.default_rng(4)
    for payload in (0.0, 0.5, 0.5, 2.0):
        for _ in range(5):
            q, stamp = rng.normal(size=3), int(rng.integers(0, 2**31 * 10**9))
            assert canonical(fast.serialized(q, payload, stamp)) == canonical(
                bytes(serialize_message(reference.message(q, payload, stamp))))


def test_decimation() -> None:
    assert recorder.decimated([5, 5, 5, 10, 20, 25, 30, 31], 5, 10) == [0, 4, 6, 7]
    assert recorder.decimated([1, 2, 3], 10, 10) == []
    assert recorder.decimated([0, 3, 7], 0, 10) == [0, 2]


@pytest.mark.slow
def test_picture_is_drawn_from_the_bags_own_tf(bag: Path, trial: Messages, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "arm.png"
    assert cli_main(["bags", "picture", str(bag), "--out", str(out)]) == 0
    assert "poses of" in capsys.readouterr().out
    png = out.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    poses = bagpicture.poses_from_bag(bag)
    q_at = samples_of(trial)
    for stamp, points in zip(poses.stamps, poses.points, strict=True):
        fk = forward_kinematics(q_at[stamp])
        assert np.max(np.abs(points - np.array([fk[f][0] for f in bagpicture.ARM_FRAMES]))) < TOL
    assert {name for name, _, _ in poses.arena} == set(WORLD.arena.names)

    # The same bag with its /tf turned (the shoulder 0.3 rad further): drawn differently.
    turned = []
    for topic, t, data in bag_reader_messages(bag):
        if topic == contract.TF:
            ((stamp, first), *rest) = tf.read_tf(data)
            rot = tf.quaternion_multiply(first.rotation, rotation_quaternion(0.3))
            data = tf.tf_cdr([tf.Transform(first.parent, first.child, first.translation, rot),
                              *(x for _, x in rest)], stamp)
        turned.append((topic, t, data))
    other = bag_writer.write_bag(tmp_path / "turned", turned, contract.RECORDED, CUSTOM)
    moved = bagpicture.poses_from_bag(other)
    assert np.max(np.abs(moved.points[:, 1:] - poses.points[:, 1:])) > 0.05
    np.testing.assert_allclose(moved.points[:, 0], poses.points[:, 0])   # the shoulder stays
    out2 = tmp_path / "turned.png"
    assert cli_main(["bags", "picture", str(other), "--out", str(out2)]) == 0
    assert out2.read_bytes() != png


def test_picture_refuses_a_bag_without_tf(trial: Messages, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    plain = bag_writer.write_bag(tmp_path / "plain", trial, UNSCENED, CUSTOM)
    with pytest.raises(SystemExit) as e:
        cli_main(["bags", "picture", str(plain), "--out", str(tmp_path / "x.png")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no /tf recorded" in err


def bag_reader_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in bag_reader.Bag.open(bag).messages()]


@pytest.mark.ros
def test_replay_plays_the_recorded_scene(bag: Path, ros_env: dict[str, str]) -> None:
    """The bag's own /arm/markers are played (none drawn over them); /tf and /tf_static, whose
    tf2_msgs the PyPI wheels lack, are named as not played instead of failing the replay."""
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sys; from weightlift_ros.nodes.replay import "
                        "main; sys.exit(main())", str(bag), "--rate", "20", "--json"],
                       env=ros_env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    recorded = bag_reader.Bag.open(bag).counts
    assert counts[contract.MARKERS] == recorded[contract.MARKERS]
    assert counts[contract.ROBOT_DESCRIPTION] == 1
    assert contract.TF not in counts and contract.TF_STATIC not in counts
    assert "not played: /tf_static, /tf (no Python messages of tf2_msgs/msg/TFMessage" in r.stderr
