"""The one JointState decoder (:class:`cdr.JointStateReader` on :class:`cdr.JointStateLayout`),
the command reader and the hot writers against rosbags' and rclpy's (de)serialisation: reordered
joint names, zero efforts, every truncation of a valid message, big-endian refused, and the
judged stream's use of the decoder (copies per sample, an error on a wrong number of values)."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from weightlift_ros.model.world import World
from weightlift_ros.rosio import cdr, contract, errors, stream, typestore

# the arm's joints, as config/arm.yaml names them
JOINT_NAMES = World.load().arm.joint_names

JS = "sensor_msgs/msg/JointState"
F64 = "std_msgs/msg/Float64MultiArray"
NAMES = JOINT_NAMES


def joint_state(names: Any, q: Any, qd: Any, effort: Any, ns: int = 1_234_567_890_123,
                frame_id: str = "", little_endian: bool = True) -> bytes:
    """A JointState serialized by rosbags (the oracle)."""
    T = typestore.typestore().types
    m = T[JS](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame_id),
        name=list(names), position=np.asarray(q, dtype=np.float64),
        velocity=np.asarray(qd, dtype=np.float64), effort=np.asarray(effort, dtype=np.float64))
    return bytes(typestore.typestore().serialize_cdr(m, JS, little_endian=little_endian))


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
triple = st.lists(finite, min_size=3, max_size=3)


@settings(max_examples=60, deadline=None)
@given(perm=st.permutations(range(3)), q=triple, qd=triple, effort=st.one_of(st.just([]), triple),
       frame=st.text(max_size=9), ns=st.integers(0, 2**31 * 10**9 - 1))
def test_reader_equals_rosbags_with_names_in_any_order(perm: list[int], q: list[float],
                                                       qd: list[float], effort: list[float],
                                                       frame: str, ns: int) -> None:
    names = [NAMES[i] for i in perm]
    raw = joint_state(names, q, qd, effort, ns, frame)
    want = typestore.decode(JS, raw)
    reader = cdr.JointStateReader(JOINT_NAMES)
    assert reader.read(raw) == ns
    # The reader's joint j is the message's joint named NAMES[j].
    for got, field in ((reader.q, want.position), (reader.qd, want.velocity),
                       (reader.effort, want.effort if len(effort) else np.zeros(3))):
        np.testing.assert_array_equal(got, [field[list(want.name).index(n)] for n in NAMES]
                                      if len(field) else field)
    # A second read of the same layout takes the cached path and gives the same.
    before = reader.q.copy(), reader.qd.copy(), reader.effort.copy()
    assert reader.read(raw) == ns
    for got, was in zip((reader.q, reader.qd, reader.effort), before, strict=True):
        np.testing.assert_array_equal(got, was)


def test_reader_follows_a_change_of_layout() -> None:
    reader = cdr.JointStateReader(JOINT_NAMES)
    a = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9])
    b = joint_state(("wrist", "shoulder", "elbow"), [3, 1, 2], [6, 4, 5], [])
    c = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9], frame_id="base")
    for raw, effort in ((a, [7, 8, 9]), (b, [0, 0, 0]), (a, [7, 8, 9]), (c, [7, 8, 9])):
        reader.read(raw)
        np.testing.assert_array_equal(reader.q, [1, 2, 3])
        np.testing.assert_array_equal(reader.qd, [4, 5, 6])
        np.testing.assert_array_equal(reader.effort, effort)


def test_reader_with_no_names_keeps_the_message_order() -> None:
    raw = joint_state(("j2", "j0", "j1"), [1, 2, 3], [4, 5, 6], [7, 8, 9])
    reader = cdr.JointStateReader(None)
    reader.read(raw)
    np.testing.assert_array_equal(reader.q, [1, 2, 3])
    with pytest.raises(errors.CdrError, match=r"joints \['shoulder', 'elbow', 'wrist'\].*got names "
                                              r"\['j2', 'j0', 'j1'\]"):
        cdr.JointStateReader(JOINT_NAMES).read(raw)


@pytest.mark.parametrize(("names", "q", "qd", "effort", "match"), [
    (("shoulder", "elbow"), [1, 2], [3, 4], [], r"got names \['shoulder', 'elbow'\], 2 positions"),
    (("shoulder", "elbow", "elbow"), [1, 2, 3], [1, 2, 3], [], "got names"),
    (NAMES, [1, 2, 3], [1, 2], [], "2 velocities"),
    (NAMES, [1, 2, 3], [1, 2, 3], [1], "1 efforts"),
])
def test_reader_refuses_the_wrong_number_of_values(names: Any, q: Any, qd: Any, effort: Any,
                                                   match: str) -> None:
    with pytest.raises(errors.CdrError, match=match):
        cdr.JointStateReader(JOINT_NAMES).read(joint_state(names, q, qd, effort))


def test_required_efforts() -> None:
    raw = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [])
    cdr.JointStateReader(JOINT_NAMES).read(raw)
    with pytest.raises(errors.CdrError, match=r"and 3 efforts, got .* 0 efforts"):
        cdr.JointStateReader(JOINT_NAMES, require_effort=True).read(raw)


def test_every_truncation_is_a_cdr_error_naming_the_field() -> None:
    raw = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9], frame_id="base_link")
    assert cdr.JointStateLayout.of(raw).offsets[2] + 24 == len(raw)
    reader = cdr.JointStateReader(JOINT_NAMES)
    reader.read(raw)                                   # a cached layout does not hide a cut
    fields = set()
    for k in range(len(raw)):
        for decode in (cdr.JointStateLayout.of, reader.read):
            with pytest.raises(errors.CdrError, match="truncated") as e:
                decode(raw[:k])
            fields.add(str(e.value).split(":")[0])
    assert {"JointState header.stamp", "JointState header.frame_id", "JointState name",
            "JointState position", "JointState velocity", "JointState effort"} <= fields


def test_big_endian_is_refused() -> None:
    raw = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9], little_endian=False)
    assert typestore.decode(JS, raw).position.tolist() == [1, 2, 3]      # a valid message
    for decode in (cdr.JointStateLayout.of, cdr.JointStateReader(JOINT_NAMES).read, cdr.read_command):
        with pytest.raises(errors.CdrError, match="big-endian CDR is not supported"):
            decode(raw)
    with pytest.raises(errors.CdrError, match="unknown encapsulation 0x0101"):
        cdr.JointStateReader(JOINT_NAMES).read(b"\x01\x01" + raw[2:])


def test_a_big_endian_sample_of_the_cached_length_is_not_read_as_little_endian() -> None:
    le = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9])
    be = joint_state(NAMES, [1, 2, 3], [4, 5, 6], [7, 8, 9], little_endian=False)
    assert len(le) == len(be)
    reader = cdr.JointStateReader(JOINT_NAMES)
    reader.read(le)
    with pytest.raises(errors.CdrError, match="big-endian"):
        reader.read(be)


def command(data: Any, dims: Any = (), little_endian: bool = True) -> bytes:
    T = typestore.typestore().types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[T["std_msgs/msg/MultiArrayDimension"](
        label=lab, size=s, stride=s) for lab, s in dims], data_offset=0)
    return bytes(typestore.typestore().serialize_cdr(T[F64](
        layout=layout, data=np.asarray(data, dtype=np.float64)), F64, little_endian=little_endian))


@pytest.mark.parametrize(("data", "dims"), [([1.5, -2.0, 3.25], ()), ([1.5, -2.0, 3.25], [("joints", 3)]),
                                            ([], ()), ([1.0] * 5, [("a", 5), ("bcdefg", 1)])])
def test_read_command_equals_rosbags(data: list[float], dims: Any) -> None:
    raw = command(data, dims)
    np.testing.assert_array_equal(cdr.read_command(raw), typestore.decode(F64, raw).data)
    for k in range(len(raw)):
        with pytest.raises(errors.CdrError, match="truncated"):
            cdr.read_command(raw[:k])


def test_writers_decode_with_rosbags() -> None:
    names = ("wrist", "elbow", "shoulder")
    w = cdr.JointStateWriter(names, frame_id="arm")
    w.position[:] = [1, 2, 3]
    w.velocity[:] = [4, 5, 6]
    w.effort[:] = [7, 8, 9]
    w.set_stamp(5_000_000_123)
    m = typestore.decode(JS, w.serialized())
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (5, 123, "arm")
    assert list(m.name) == list(names)
    assert [m.position.tolist(), m.velocity.tolist(), m.effort.tolist()] == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    reader = cdr.JointStateReader(names)
    assert reader.read(w.serialized()) == 5_000_000_123
    np.testing.assert_array_equal(reader.effort, [7, 8, 9])
    c = cdr.CommandWriter()
    c.data[:] = [0.5, -1.0, 2.0]
    assert typestore.decode(F64, c.serialized()).data.tolist() == [0.5, -1.0, 2.0]
    clock = typestore.decode("rosgraph_msgs/msg/Clock", cdr.ClockWriter().serialized(3_000_000_007))
    assert (clock.clock.sec, clock.clock.nanosec) == (3, 7)


def test_rclpy_serialisation_is_read_alike() -> None:
    """rclpy's serialiser (what a foreign rclpy driver publishes; it leaves the padding bytes
    uninitialised) and deserialiser agree with the reader and the writers."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    reader = cdr.JointStateReader(JOINT_NAMES)
    for names, effort in itertools.product(itertools.permutations(NAMES), ([], [7.0, 8.0, 9.0])):
        m = JointState(name=list(names), position=[1.0, 2.0, 3.0], velocity=[4.0, 5.0, 6.0],
                       effort=effort)
        m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
        m.header.frame_id = "f"
        assert reader.read(serialize_message(m)) == 12_000_000_345
        order = [names.index(n) for n in NAMES]
        np.testing.assert_array_equal(reader.q, np.array([1.0, 2.0, 3.0])[order])
        np.testing.assert_array_equal(reader.effort, np.array(effort)[order] if effort else np.zeros(3))
    w = cdr.JointStateWriter(JOINT_NAMES)
    w.position[:] = [1, 2, 3]
    w.set_stamp(7)
    back = deserialize_message(w.serialized(), JointState)
    assert list(back.name) == list(NAMES) and list(back.position) == [1, 2, 3]
    assert back.header.stamp.nanosec == 7
    cmd = serialize_message(Float64MultiArray(data=[1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(cdr.read_command(cmd), [1.0, 2.0, 3.0])


def test_trial_stream_keeps_a_copy_per_sample_and_refuses_wrong_counts() -> None:
    ts = stream.TrialStream()
    for k in range(3):
        ts.add(contract.JOINT_STATES, joint_state(NAMES, [k, k, k], [k, k, k], [k, k, k], ns=1000 + k))
    _, q, _, _ = ts.arrays()
    np.testing.assert_array_equal(q[:, 0], [0, 1, 2])
    with pytest.raises(errors.BagError, match=r"/joint_states at 2000 ns: .*0 efforts"):
        ts.add(contract.JOINT_STATES, joint_state(NAMES, [1, 2, 3], [1, 2, 3], [], ns=2000))
    with pytest.raises(errors.BagError, match=r"/joint_states: JointState header\.stamp: truncated"):
        ts.add(contract.JOINT_STATES, b"\x00\x01\x00\x00\x00")
    ordered = stream.TrialStream(joint_names=NAMES)
    ordered.add(contract.JOINT_STATES, joint_state(("elbow", "wrist", "shoulder"), [2, 3, 1], [0, 0, 0],
                                                   [0, 0, 0]))
    np.testing.assert_array_equal(ordered.arrays()[1], [[1, 2, 3]])


def test_bag_error_is_not_a_value_error() -> None:
    assert not issubclass(errors.BagError, ValueError)
