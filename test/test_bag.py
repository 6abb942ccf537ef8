"""The trial bag layer: rosbag2 v9 layout, MCAP with zstd chunks and CRCs, read back by rosbags and
by mcap, crash safety, and ``weightlift evaluate`` against in-process trials."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from test.support.messages import (
    CUSTOM,
    DT,
    T0,
    WORLD,
    command,
    joint_state,
    record_of,
    synthetic_messages,
)
from weightlift_ros.app.cli import main as cli_main
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.nodes import qos
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import bag_reader, bag_writer, cdr, contract, errors, stream, typestore
from weightlift_ros.run.records import RunFolder
from weightlift_ros.sim.judge import TrialResult

Fixture = tuple[Path, TrialResult, Any]


@pytest.fixture(scope="module")
def imitation() -> MotorProgram:
    return imitation_program(WORLD)


@pytest.fixture(scope="module")
def goal_bag(tmp_path_factory: pytest.TempPathFactory, imitation: MotorProgram) -> Fixture:
    msgs, r, tr = synthetic_messages(imitation, 0.5)
    assert r.outcome == "goal"
    path = bag_writer.write_bag(tmp_path_factory.mktemp("bags") / "trial_00000", msgs, custom_data=CUSTOM)
    return path, r, tr


@pytest.fixture(scope="module")
def contact_bag(tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    msgs, r, tr = synthetic_messages(MotorProgram.single_pd(WORLD), 0.0)
    assert r.outcome.startswith("contact:"), r      # the direct path sweeps through the obstacle
    path = bag_writer.write_bag(tmp_path_factory.mktemp("bags") / "trial_00001", msgs, custom_data=CUSTOM)
    return path, r, tr


# --- layout ---------------------------------------------------------------------------------
def test_folder_layout_and_metadata_v9(goal_bag: Fixture) -> None:
    path, _, tr = goal_bag
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "trial_00000_0.mcap"]
    assert not list(path.parent.glob(".*.partial"))
    doc = yaml.safe_load((path / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    # The key order rosbag2 Jazzy's yaml-cpp encoder writes.
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time",
                          "message_count", "topics_with_message_count", "compression_format",
                          "compression_mode", "relative_file_paths", "files", "custom_data",
                          "ros_distro"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["trial_00000_0.mcap"]
    n_samples = len(tr.t)
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == (n_samples - 1) * DT
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {contract.JOINT_STATES: n_samples + 2, contract.COMMANDS: n_samples - 1,
                      contract.DIAGNOSTICS: 0, contract.TRIAL_START: 1, contract.TRIALS: 1,
                      **dict.fromkeys(contract.SCENE, 0)}    # no scene in this one
    assert info["message_count"] == sum(counts.values())
    assert info["files"] == [{"path": "trial_00000_0.mcap",
                              "starting_time": {"nanoseconds_since_epoch": T0},
                              "duration": {"nanoseconds": (n_samples - 1) * DT},
                              "message_count": info["message_count"]}]
    assert info["custom_data"] == CUSTOM
    for t in info["topics_with_message_count"]:
        meta = t["topic_metadata"]
        spec = contract.TOPICS[meta["name"]]
        assert list(meta) == ["name", "type", "serialization_format", "offered_qos_profiles",
                              "type_description_hash"]
        assert meta["type"] == spec.msgtype and meta["serialization_format"] == "cdr"
        assert meta["type_description_hash"].startswith("RIHS01_")
        (qos,) = meta["offered_qos_profiles"]
        assert qos["history"] == "keep_last" and qos["depth"] == spec.depth
        assert qos["reliability"] == ("reliable" if spec.reliable else "best_effort")
        assert qos["durability"] == ("transient_local" if spec.transient_local else "volatile")


def test_metadata_matches_rosbags_writer_layout(tmp_path: Path) -> None:
    """rosbags' own v9 writer (which mirrors rosbag2) produces the same keys at every level."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    ts = typestore.typestore()
    ref = tmp_path / "ref"
    w = Writer(ref, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    w.open()
    w.set_custom_data("k", "v")
    c = w.add_connection(contract.JOINT_STATES, "sensor_msgs/msg/JointState", typestore=ts)
    w.write(c, T0, joint_state(T0, np.zeros(3), np.zeros(3), np.zeros(3)))
    w.close()
    ours = bag_writer.write_bag(tmp_path / "ours", [(contract.JOINT_STATES, T0, joint_state(
        T0, np.zeros(3), np.zeros(3), np.zeros(3)))], [contract.JOINT_STATES], {"k": "v"})

    a = yaml.safe_load((ref / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    b = yaml.safe_load((ours / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert set(a) == set(b)
    assert set(a["files"][0]) == set(b["files"][0])
    assert set(a["topics_with_message_count"][0]) == set(b["topics_with_message_count"][0])
    assert a["custom_data"] == b["custom_data"] and a["version"] == b["version"] == 9
    ta = a["topics_with_message_count"][0]["topic_metadata"]
    tb = b["topics_with_message_count"][0]["topic_metadata"]
    assert set(ta) == set(tb)
    assert ta["type_description_hash"] == tb["type_description_hash"]


# --- reading back -----------------------------------------------------------------------------
def test_read_back_with_rosbags(goal_bag: Fixture,
                                contact_bag: Fixture) -> None:
    from rosbags.highlevel import AnyReader

    for path, r, tr in (goal_bag, contact_bag):
        with AnyReader([path], default_typestore=typestore.typestore()) as reader:
            conns = {c.topic: c for c in reader.connections}
            # rosbags takes the topics from metadata.yaml, which lists every recorded topic
            assert set(conns) == set(contract.RECORDED)
            assert conns[contract.JOINT_STATES].msgtype == "sensor_msgs/msg/JointState"
            pos: list[Any] = []
            stamps: list[int] = []
            events: list[tuple[int, str]] = []
            for c, t, raw in reader.messages():
                m: Any = reader.deserialize(raw, c.msgtype)
                if c.topic == contract.JOINT_STATES:
                    s = typestore.stamp_ns(m.header.stamp)
                    assert t == s
                    if not stamps or s > stamps[-1]:
                        stamps.append(s)
                        pos.append(m.position)
                elif c.topic == contract.DIAGNOSTICS:
                    events += contract.events_in(m.status)
        np.testing.assert_array_equal(np.array(pos), tr.q)
        assert stamps == [T0 + k * DT for k in range(len(tr.t))]
        assert [e for _, e in events] == ([] if r.success else [r.outcome])


def test_read_back_with_mcap_ros2(goal_bag: Fixture) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, _, tr = goal_bag
    with open(path / "trial_00000_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        for c in summary.channels.values():
            assert set(c.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert yaml.safe_load(c.metadata["offered_qos_profiles"])[0]["history"] == "keep_last"
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        q, effort, cmds = [], [], []
        for _schema, channel, msg, decoded in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == contract.JOINT_STATES:
                q.append(decoded.position)
                effort.append(decoded.effort)
                assert msg.log_time == decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
            elif channel.topic == contract.COMMANDS:
                cmds.append(decoded.data)
        rosbag2_meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(q) == len(tr.t) + 2
    np.testing.assert_array_equal(np.array(q[2:]), tr.q)
    np.testing.assert_array_equal(np.array(effort[2:]), tr.tau)
    # command k was applied over step k (unsaturated here: the program saturates at 50 Nm too)
    np.testing.assert_array_equal(np.array(cmds), tr.tau[1:])
    # rosbag2 keeps a copy of metadata.yaml inside the MCAP
    inner = yaml.safe_load(rosbag2_meta["rosbag2"]["serialized_metadata"])
    assert inner == yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


# --- CRCs -----------------------------------------------------------------------------------
def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length) of every top-level record after the magic."""
    out, i = [], 8
    while i < len(data) - 8:
        op, n = struct.unpack_from("<BQ", data, i)
        out.append((op, i, 9 + n))
        i += 9 + n
        if op == 0x02:          # footer
            break
    return out


def test_chunk_and_data_section_crcs_are_written(goal_bag: Fixture) -> None:
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader

    path = goal_bag[0] / "trial_00000_0.mcap"
    with open(path, "rb") as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    (end,) = [r for r in records if isinstance(r, DataEnd)]
    assert chunks and all(c.compression == "zstd" for c in chunks)
    import zstandard

    for c in chunks:
        raw = zstandard.ZstdDecompressor().decompress(c.data, max_output_size=c.uncompressed_size)
        assert c.uncompressed_crc != 0 and c.uncompressed_crc == zlib.crc32(raw)
    data = path.read_bytes()
    recs = _records(data)
    data_end = next(off for op, off, _ in recs if op == 0x0F)
    assert end.data_section_crc != 0 and end.data_section_crc == zlib.crc32(data[:data_end])


def test_corruption_is_detected(goal_bag: Fixture, tmp_path: Path) -> None:
    from mcap.stream_reader import CRCValidationError, StreamReader

    src = goal_bag[0]
    data = (src / "trial_00000_0.mcap").read_bytes()
    recs = _records(data)
    chunk = next((off, n) for op, off, n in recs if op == 0x06)
    index = next((off, n) for op, off, n in recs if op == 0x07)

    def corrupted(at: int, name: str) -> Path:
        d = tmp_path / name / "trial_00000"
        d.mkdir(parents=True)
        (d / "metadata.yaml").write_bytes((src / "metadata.yaml").read_bytes())
        b = bytearray(data)
        b[at] ^= 0x5A
        (d / "trial_00000_0.mcap").write_bytes(bytes(b))
        return d

    # A byte in a message index (outside every chunk): only the data-section CRC can see it.
    d = corrupted(index[0] + index[1] - 3, "index")
    with open(d / "trial_00000_0.mcap", "rb") as f, pytest.raises(CRCValidationError):
        list(StreamReader(f, validate_crcs=True).records)
    with pytest.raises(errors.BagError, match="CRCValidationError"):
        list(bag_reader.Bag.open(d).messages())
    # The same file without validation reads "fine": the CRC is what catches it.
    with open(d / "trial_00000_0.mcap", "rb") as f:
        assert list(StreamReader(f, validate_crcs=False).records)
    # A byte inside the compressed chunk: the reader refuses it (zstd or the chunk CRC).
    d = corrupted(chunk[0] + chunk[1] // 2, "chunk")
    with pytest.raises(errors.BagError):
        list(bag_reader.Bag.open(d).messages())
    assert cli_main(["evaluate", str(goal_bag[0])]) == 0
    with pytest.raises(SystemExit) as e:
        cli_main(["evaluate", str(d)])
    assert e.value.code == 2


# --- crash safety -------------------------------------------------------------------------------
CRASH_SCRIPT = r"""
import sys, time, numpy as np
sys.path.insert(0, {repo!r})
from test.support.messages import joint_state
from weightlift_ros.rosio import bag_writer, contract
out = {out!r}
z = np.zeros(3)
bag_writer.write_bag(out + "/trial_00000", [(contract.JOINT_STATES, 0, joint_state(0, z, z, z))])
w = bag_writer.BagWriter(out + "/trial_00001")
for k in range(20000):
    w.write(contract.JOINT_STATES, k, joint_state(k, np.ones(3), np.ones(3), np.ones(3)))
print("writing", flush=True)
time.sleep(60)
"""


@pytest.mark.slow
def test_crash_mid_trial_leaves_no_half_bag(tmp_path: Path) -> None:
    repo = str(Path(__file__).resolve().parent.parent)
    p = subprocess.Popen([sys.executable, "-c", CRASH_SCRIPT.format(repo=repo, out=str(tmp_path))],
                         stdout=subprocess.PIPE, cwd=repo)
    try:
        assert p.stdout is not None
        assert p.stdout.readline().strip() == b"writing"
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    assert not (tmp_path / "trial_00001").exists()          # no bag where a finished one belongs
    assert (tmp_path / ".trial_00001.partial").is_dir()       # the torn one is set apart
    # the earlier bag is whole
    msgs = list(bag_reader.Bag.open(tmp_path / "trial_00000").messages())
    assert len(msgs) == 1 and msgs[0].topic == contract.JOINT_STATES
    assert bag_writer.remove_partials(tmp_path) == [tmp_path / ".trial_00001.partial"]
    assert not (tmp_path / ".trial_00001.partial").exists()


def test_rewriting_a_trial_replaces_its_bag(tmp_path: Path) -> None:
    zero = np.zeros(3)
    p = tmp_path / "trial_00003"
    bag_writer.write_bag(p, [(contract.JOINT_STATES, 1, joint_state(1, zero, zero, zero))])
    bag_writer.write_bag(p, [(contract.JOINT_STATES, 2, joint_state(2, zero, zero, zero)),
                      (contract.JOINT_STATES, 3, joint_state(3, zero, zero, zero))])
    assert [m.log_time_ns for m in bag_reader.Bag.open(p).messages()] == [2, 3]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["trial_00003"]


def test_unknown_topic_is_refused(tmp_path: Path) -> None:
    with pytest.raises(errors.BagError, match="unknown topic"):
        bag_writer.BagWriter(tmp_path / "x", ["/nope"])


# --- judging ----------------------------------------------------------------------------------
def test_stream_judgement_equals_in_process_trial(goal_bag: Fixture,
                                                  contact_bag: Fixture) -> None:
    for path, r, _ in (goal_bag, contact_bag):
        out = stream.evaluate_bag(path, WORLD.task)
        assert out["outcome"] == r.outcome
        assert abs(out["cost"] - r.cost) <= 1e-9
        assert abs(out["effort"] - r.effort) <= 1e-9
        assert out["steps"] == r.steps            # the re-sent sample 0 is not a step
        assert out["recorded"] == {"outcome": r.outcome, "cost": r.cost}


def test_evaluate_cli(goal_bag: Fixture, contact_bag: Fixture,
                      capsys: pytest.CaptureFixture[str]) -> None:
    for path, r, _ in (goal_bag, contact_bag):
        assert cli_main(["evaluate", str(path), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["outcome"] == r.outcome and abs(out["cost"] - r.cost) <= 1e-9
        assert out["agrees"] is True
        assert cli_main(["evaluate", str(path)]) == 0
        text = capsys.readouterr().out
        assert r.outcome in text and "agrees" in text and "DISAGREES" not in text


def test_evaluate_reports_a_disagreeing_record(tmp_path: Path, imitation: MotorProgram,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    msgs, r, _ = synthetic_messages(imitation, 0.5, record_cost=123.0)
    folder = RunFolder(tmp_path, 0)
    folder.create({"x": 1})
    folder.append(record_of(imitation, 0.5, r, r.cost))
    p = bag_writer.write_bag(folder.bag_path(0), msgs, custom_data=CUSTOM)
    assert cli_main(["evaluate", str(p), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["agrees"] is False
    assert out["recorded"]["cost"] == 123.0
    assert out["trials_jsonl"] == {"outcome": r.outcome, "cost": r.cost}
    assert cli_main(["bags", str(folder.path), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["trial"] == 0 and row["outcome"] == r.outcome and row["bag"] == str(p)
    assert row["bytes"] == sum(f.stat().st_size for f in p.iterdir())


def test_evaluate_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        cli_main(["evaluate", str(tmp_path / "missing")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "BAG" in err[0] and "metadata.yaml" in err[0]
    zero = np.zeros(3)
    p = bag_writer.write_bag(tmp_path / "trial_00000", [(contract.COMMANDS, 1, command(zero))],
                             [contract.COMMANDS])
    with pytest.raises(SystemExit) as e:
        cli_main(["evaluate", str(p)])
    assert e.value.code == 2
    assert "/joint_states" in capsys.readouterr().err


def test_topic_qos_is_the_contracts() -> None:

    for name, profile in ((contract.JOINT_STATES, qos.JOINT_STATES_QOS),
                          (contract.COMMANDS, qos.COMMANDS_QOS),
                          (contract.DIAGNOSTICS, qos.DIAGNOSTICS_QOS),
                          (contract.TRIAL_START, qos.TRIAL_START_QOS),
                          (contract.TRIALS, qos.TRIALS_QOS), (contract.CLOCK, qos.CLOCK_QOS),
                          (contract.ROBOT_DESCRIPTION, qos.ROBOT_DESCRIPTION_QOS)):
        spec = contract.TOPICS[name]
        assert profile.depth == spec.depth, name
        assert (profile.reliability.name == "RELIABLE") == spec.reliable, name
        assert (profile.durability.name == "TRANSIENT_LOCAL") == spec.transient_local, name


@pytest.mark.ros
def test_type_hashes_are_the_ones_rclpy_announces(ros_domain: int) -> None:
    import importlib
    import importlib.util

    import rclpy

    rclpy.init()
    try:
        node = rclpy.create_node("hash_probe")
        pubs = {}
        for i, spec in enumerate(contract.TOPICS.values()):
            pkg, _, name = spec.msgtype.split("/")
            if importlib.util.find_spec(pkg) is None:
                # tf2_msgs has no PyPI wheel: its hash is rosbags' computation, the same one
                # checked here against rclpy for every other type (an installed package that
                # fails to import fails this test)
                continue
            module = importlib.import_module(f"{pkg}.msg")
            cls = getattr(module, name)
            pubs[spec.msgtype] = (f"/hash_probe_{i}", node.create_publisher(cls, f"/hash_probe_{i}", 1))
        deadline = time.monotonic() + 10
        for msgtype, (topic, _) in pubs.items():
            info: list[Any] = []
            while not info and time.monotonic() < deadline:
                info = node.get_publishers_info_by_topic(topic)
                time.sleep(0.02)
            assert str(info[0].topic_type_hash) == typestore.message_definition(msgtype)[1], msgtype
        node.destroy_node()
    finally:
        rclpy.shutdown()


@settings(max_examples=60, deadline=None)
@given(frame=st.text(max_size=9), names=st.lists(st.text(max_size=7), max_size=4),
       n=st.integers(0, 4), sec=st.integers(0, 2**31 - 1), nsec=st.integers(0, 10**9 - 1),
       data=st.data())
def test_fast_joint_state_decoder_equals_rosbags(frame: str, names: list[str], n: int, sec: int,
                                                 nsec: int, data: st.DataObject) -> None:
    T = typestore.typestore().types
    floats = st.floats(allow_nan=False, width=64)
    arrays = [np.array(data.draw(st.lists(floats, min_size=k, max_size=k)), dtype=np.float64)
              for k in (n, data.draw(st.integers(0, 4)), n)]
    m = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                        frame_id=frame),
        name=names, position=arrays[0], velocity=arrays[1], effort=arrays[2])
    raw = typestore.encode("sensor_msgs/msg/JointState", m)
    layout = cdr.JointStateLayout.of(raw)
    assert cdr.read_header_stamp(raw) == sec * 10**9 + nsec
    assert layout.names == tuple(names)
    for got, want in zip(layout.arrays(raw), arrays, strict=True):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(errors.CdrError, match="truncated"):
        cdr.JointStateLayout.of(raw[: len(raw) - 1 - 8 * len(arrays[2])] if len(arrays[2]) else raw[:10])
