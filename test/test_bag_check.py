"""Bags checked whole (issue 10): every CRC, the summary against the data, the chunk index and
metadata.yaml; damage in each section refused in one line by ``weightlift evaluate``, ``replay``
and ``weightlift bags check``; Statistics with a count for every channel; a ``close()`` that fails
on a full file system leaves no ``.partial``."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml

from test.support.messages import CUSTOM, WORLD, Messages, synthetic_messages
from weightlift_ros.app.bagtools import check_rows
from weightlift_ros.app.cli import main as cli_main
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.nodes import recorder
from weightlift_ros.nodes import replay as replay_node
from weightlift_ros.rosio import bag_check, bag_reader, bag_writer, contract
from weightlift_ros.rosio.errors import BagError

OP_CHUNK, OP_MESSAGE_INDEX, OP_SCHEMA, OP_STATISTICS, OP_DATA_END, OP_FOOTER = 6, 7, 3, 11, 15, 2
MAGIC = 8


@pytest.fixture(scope="module")
def trial() -> Messages:
    msgs, _, _ = synthetic_messages(imitation_program(WORLD), 0.5)
    scene, _ = recorder.BagScene(WORLD).messages(msgs, contract.RECORDED, 0.5,
                                                 int(CUSTOM["weightlift_ros.not_before_ns"]), None)
    return [*scene, *msgs]


@pytest.fixture(scope="module")
def sound(trial: Messages, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return bag_writer.write_bag(tmp_path_factory.mktemp("sound") / "trial_00000", trial,
                                custom_data=CUSTOM)


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length of the whole record) of the file's top-level records."""
    out, at = [], MAGIC
    while at < len(data) - MAGIC:
        op, n = struct.unpack_from("<BQ", data, at)
        out.append((op, at, 9 + n))
        at += 9 + n
    return out


def damaged(src: Path, tmp: Path, name: str, at: int | None = None,
            metadata: str | None = None) -> Path:
    """A copy of the bag ``src`` with the byte at ``at`` of its MCAP file flipped, or with
    ``metadata`` as its metadata.yaml."""
    d = tmp / name / src.name
    d.mkdir(parents=True)
    (d / "metadata.yaml").write_text(metadata if metadata is not None else
                                     (src / "metadata.yaml").read_text())
    b = bytearray((src / f"{src.name}_0.mcap").read_bytes())
    if at is not None:
        b[at] ^= 0x5A
    (d / f"{src.name}_0.mcap").write_bytes(bytes(b))
    return d


def test_a_sound_bag_passes_and_independent_readers_agree(sound: Path) -> None:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    found = bag_reader.Bag.open(sound).check()
    with open(sound / "trial_00000_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)       # the indexed (seeking) reader
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
    with open(sound / "trial_00000_0.mcap", "rb") as f:
        assert list(StreamReader(f, validate_crcs=True).records)
    assert n == sum(found.counts.values()) == summary.statistics.message_count
    # a count for every channel (0 included), and a channel for every recorded topic
    assert set(summary.statistics.channel_message_counts) == set(summary.channels)
    assert {c.topic for c in summary.channels.values()} == set(contract.RECORDED)
    bag_reader.Bag.open(sound).check(rosbag2=True)


def test_every_recorded_topic_is_a_channel_from_the_start(trial: Messages, tmp_path: Path) -> None:
    """The imitation bag has no /learner/trials record, a trial without an event no /diagnostics:
    as rosbag2 writes a bag, both are channels with their schemas before the first message, 0 is
    their Statistics count, and metadata.yaml, the embedded rosbag2 metadata and the MCAP summary
    list the same topics with the same counts - as the mcap package's reader and rosbags' own MCAP
    reader see them."""
    from mcap.reader import make_reader
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from rosbags.rosbag2.storage_mcap import McapReader

    msgs = [m for m in trial if m[0] not in (contract.TRIALS, contract.DIAGNOSTICS)]
    path = bag_writer.write_bag(tmp_path / "imitation", msgs, custom_data=CUSTOM)
    bag = bag_reader.Bag.open(path)
    found = bag.check(rosbag2=True)
    assert bag.counts[contract.TRIALS] == bag.counts[contract.DIAGNOSTICS] == 0
    assert bag.counts == found.counts and set(bag.counts) == set(contract.RECORDED)
    embedded = yaml.safe_load(found.metadata["rosbag2"]["serialized_metadata"])
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in embedded["topics_with_message_count"]} == bag.counts
    mcap = path / "imitation_0.mcap"
    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[ch].topic: k
              for ch, k in summary.statistics.channel_message_counts.items()}
    assert counts == bag.counts                         # 0 is a count
    assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} \
        == bag.topics
    with open(mcap, "rb") as f:
        kinds = [type(r) for r in StreamReader(f).records if isinstance(r, (Schema, Channel, Message))]
    first = kinds.index(Message)
    assert kinds[:first].count(Channel) == len(contract.RECORDED)      # all before the first message
    assert kinds[:first].count(Schema) == len(set(bag.topics.values()))
    r = McapReader(mcap)
    r.open()
    try:
        assert {c.topic for c in r.channels.values()} == set(contract.RECORDED)
        assert r.statistics is not None and sorted(r.statistics.channel_message_counts) == \
            sorted(r.channels)
    finally:
        r.close()


OLD = Path(__file__).resolve().parent / "fixtures" / "main_35b9592" / "trial_00000"


def test_a_bag_written_before_reads_and_evaluates(capsys: pytest.CaptureFixture[str]) -> None:
    """A trial bag as the learner wrote them before (commit 35b9592: a channel with a topic's
    first message, so the goal trial's /diagnostics has none): sound, read and evaluated as
    before; ``bags check`` says it is not laid out as rosbag2 lays a bag out, and why."""
    from rosbags.rosbag2.storage_mcap import McapReader

    bag = bag_reader.Bag.open(OLD)
    found = bag.check()
    assert bag.counts[contract.DIAGNOSTICS] == 0 and contract.DIAGNOSTICS not in found.counts
    assert sum(1 for _ in bag.messages()) == sum(bag.counts.values())
    r = McapReader(OLD / "trial_00000_0.mcap")
    r.open()
    try:
        assert contract.DIAGNOSTICS not in {c.topic for c in r.channels.values()}
    finally:
        r.close()
    with pytest.raises(BagError, match=r"metadata.yaml lists /diagnostics, the MCAP file has no "
                                       r"channel for it$"):
        bag.check(rosbag2=True)
    assert cli_main(["evaluate", str(OLD), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "goal" and out["agrees"] is True
    assert cli_main(["bags", "check", str(OLD)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("NOT ROSBAG2 ") and "/diagnostics" in lines[0]
    assert lines[-1].endswith("0 sound, 0 damaged, 1 readable but not as rosbag2 writes a bag "
                              "(they still read and evaluate)")


def test_an_embedded_metadata_that_differs_is_named(trial: Messages, tmp_path: Path) -> None:
    """The rosbag2 metadata record inside the MCAP must list metadata.yaml's topics and counts."""
    w = bag_writer.BagWriter(tmp_path / "trial_00000", custom_data=CUSTOM)
    add = w._mcap.add_metadata

    def other_counts(name: str, data: dict[str, str]) -> None:
        text = data["serialized_metadata"].replace("message_count: 1\n", "message_count: 3\n", 1)
        add(name, {**data, "serialized_metadata": text})

    w._mcap.add_metadata = other_counts                # type: ignore[method-assign]
    for topic, t, data in sorted(trial, key=lambda m: m[1]):
        w.write(topic, t, data)
    bag = bag_reader.Bag.open(w.close())
    bag.check()                                        # sound
    with pytest.raises(BagError, match="the embedded metadata's topics and counts"):
        bag.check(rosbag2=True)
    (row,) = check_rows(bag.path)
    assert row["damage"] is None and "embedded metadata" in row["rosbag2"]


def test_a_channel_without_a_count_is_refused(tmp_path: Path) -> None:
    """What the writer did before (and what the mcap package's Writer does with a channel that
    gets no message): Statistics without that channel's count."""
    from mcap.writer import Writer

    d = tmp_path / "old"
    d.mkdir()
    with open(d / "old_0.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        schema = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        used = w.register_channel("/a", "cdr", schema)
        w.register_channel("/b", "cdr", schema)
        w.add_message(used, log_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", publish_time=1)
        w.finish()
    with pytest.raises(BagError, match=r"Statistics has no count for channel 2$"):
        bag_check.check_mcap(d / "old_0.mcap")


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as e:
        cli_main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def section_damage(sound: Path) -> dict[str, tuple[int | None, str | None, str]]:
    """Each section's damage: (byte to flip, metadata.yaml text, what the one line names)."""
    data = (sound / "trial_00000_0.mcap").read_bytes()
    recs = records(data)
    chunk = next((at, n) for op, at, n in recs if op == OP_CHUNK)
    index = next((at, n) for op, at, n in recs if op == OP_MESSAGE_INDEX)
    data_end = next(at for op, at, _ in recs if op == OP_DATA_END)
    summary_schema = next(at for op, at, _ in recs if op == OP_SCHEMA and at > data_end)
    stats = next(at for op, at, _ in recs if op == OP_STATISTICS)
    footer = next(at for op, at, _ in recs if op == OP_FOOTER)
    meta = (sound / "metadata.yaml").read_text()
    count_line = next(line for line in meta.splitlines() if "message_count: " in line
                      and line.startswith("  message_count"))
    return {
        "data chunk (compressed bytes)": (chunk[0] + chunk[1] // 2, None, "chunk at byte"),
        "data chunk (its CRC field)": (chunk[0] + 9 + 24 + 1, None, "chunk CRC mismatch"),
        "message index": (index[0] + index[1] - 3, None, "data section CRC mismatch"),
        "summary (a schema's copy)": (summary_schema + 40, None, "summary CRC mismatch"),
        "summary (Statistics)": (stats + 12, None, "summary CRC mismatch"),
        "footer (summary start)": (footer + 9, None, "summary start"),
        "footer (its CRC)": (footer + 9 + 16, None, "summary CRC mismatch"),
        "end magic": (len(data) - 2, None, "no trailing magic"),
        "metadata.yaml (not YAML)": (None, meta.replace("storage_identifier: mcap",
                                                        "storage_identifier: [mcap"), "not YAML"),
        "metadata.yaml (a count)": (None, meta.replace(count_line, "  message_count: 7"),
                                    "message_count/starting_time/duration"),
        "metadata.yaml (a topic's count)": (None, meta.replace("message_count: 1\n",
                                                               "message_count: 2\n", 1),
                                            "messages, the MCAP file"),
    }


def test_check_names_the_damage_in_each_section(sound: Path, tmp_path: Path) -> None:
    for i, (section, (at, meta, names)) in enumerate(section_damage(sound).items()):
        d = damaged(sound, tmp_path, f"d{i}", at, meta)
        with pytest.raises(BagError, match=names) as e:
            bag_reader.Bag.open(d).check()
        assert "\n" not in str(e.value), section


@pytest.mark.slow
def test_damage_in_each_section_is_refused_in_one_line(sound: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    assert cli_main(["evaluate", str(sound)]) == 0
    capsys.readouterr()
    figures = []
    for i, (section, (at, meta, names)) in enumerate(section_damage(sound).items()):
        d = damaged(sound, tmp_path, f"d{i}", at, meta)
        with pytest.raises(BagError, match=names) as e:
            bag_reader.Bag.open(d).check()
        assert "\n" not in str(e.value)
        err = one_line_error(capsys, ["evaluate", str(d)])
        assert names in err, (section, err)
        # replay refuses it before anything is published (exit 2, one line)
        assert replay_node.main([str(d)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and names in err, (section, err)
        # the mcap package's own readers on the same file (validating what they can)
        independent = "reads it" if at is not None else "do not read metadata.yaml"
        if at is not None:
            try:
                with open(d / "trial_00000_0.mcap", "rb") as f:
                    list(StreamReader(f, validate_crcs=True).records)
                with open(d / "trial_00000_0.mcap", "rb") as f:
                    list(make_reader(f, validate_crcs=True).iter_messages())
            except (McapError, ValueError, struct.error, EOFError, Exception) as x:  # noqa: BLE001
                independent = f"refuses it ({type(x).__name__})"
        figures.append(f"{section}: refused ({names}); mcap's readers {independent}")
    print("\n".join(figures))
    # a schema's copy in the summary: the mcap package reads it without a word - the damage
    # issue 10 found; only the summary CRC sees it
    assert "summary (a schema's copy): refused (summary CRC mismatch); mcap's readers reads it" \
        in figures


def test_bags_check_covers_a_run_folder(sound: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "out" / "run_000"
    (run / "bags").mkdir(parents=True)
    for k in range(3):
        dst = run / "bags" / f"trial_{k:05d}"
        dst.mkdir()
        for f in sound.iterdir():
            name = f.name.replace("trial_00000", dst.name)
            text = f.read_bytes()
            if f.name == "metadata.yaml":
                text = text.replace(b"trial_00000_0.mcap", f"{dst.name}_0.mcap".encode())
            (dst / name).write_bytes(text)
    assert cli_main(["bags", "check", str(tmp_path / "out")]) == 0
    assert "3 bags checked whole" in capsys.readouterr().out
    mcap = run / "bags" / "trial_00001" / "trial_00001_0.mcap"
    b = bytearray(mcap.read_bytes())
    footer = next(at for op, at, _ in records(bytes(b)) if op == OP_FOOTER)
    b[footer + 9 + 16] ^= 1
    mcap.write_bytes(bytes(b))
    assert cli_main(["bags", "check", str(run), "--json"]) == 1
    rows = json.loads(capsys.readouterr().out)
    assert [r["damage"] is not None for r in rows] == [False, True, False]
    assert cli_main(["bags", "check", str(run)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("DAMAGED ") and "trial_00001" in out[0] and "summary CRC" in out[0]
    assert out[-1].endswith("2 sound, 1 damaged")
    err = one_line_error(capsys, ["bags", "check", str(tmp_path / "nothing")])
    assert "not a folder" in err
    assert "expected PATH" in one_line_error(capsys, ["bags", "check"])
    assert "expected RUN_DIR" in one_line_error(capsys, ["bags", str(run), str(run)])


FULL_DISK = r"""
import os, resource, signal, sys
sys.path.insert(0, {repo!r})
import numpy as np
from test.support.messages import joint_state
from weightlift_ros.rosio import bag_writer, contract
out = {out!r}
rng = np.random.default_rng(0)
def messages(n):
    return [(contract.JOINT_STATES, k, joint_state(k, *rng.normal(size=(3, 3)))) for k in range(n)]
bag_writer.write_bag(out + "/trial_00000", messages(10))
# A file may not grow past 64 KiB from here on: what a full disk does to the next write.
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (65536, resource.RLIM_INFINITY))
w = bag_writer.BagWriter(out + "/trial_00001")
for topic, t, data in messages(5000):     # < 1 MiB: held in the open chunk until close()
    w.write(topic, t, data)
try:
    w.close()
except OSError as e:
    print("close:", e.strerror)
"""


@pytest.mark.slow
def test_close_that_fails_leaves_no_partial(tmp_path: Path) -> None:
    repo = str(Path(__file__).resolve().parent.parent)
    p = subprocess.run([sys.executable, "-c", FULL_DISK.format(repo=repo, out=str(tmp_path))],
                       capture_output=True, text=True, cwd=repo, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("close: File too large"), p.stdout
    assert sorted(x.name for x in tmp_path.iterdir()) == ["trial_00000"]   # no .partial
    bag = bag_reader.Bag.open(tmp_path / "trial_00000")
    bag.check()
    assert len(list(bag.messages())) == 10


def test_metadata_yaml_damage_is_one_line(sound: Path, tmp_path: Path) -> None:
    for text, names in (("rosbag2_bagfile_information: [1, 2", "not YAML (expected ',' or ']'"),
                        ("- a\n- b\n", "no rosbag2_bagfile_information map"),
                        ("\xff\xfe", "not rosbag2 metadata"),
                        ("rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n",
                         "expected one MCAP file")):
        d = damaged(sound, tmp_path, f"m{abs(zlib.crc32(text.encode()))}", None, text)
        with pytest.raises(BagError) as e:
            bag_reader.Bag.open(d)
        assert names in str(e.value) and "\n" not in str(e.value), str(e.value)


JS = Path(__file__).resolve().parent / "js"


def foxglove_reader() -> dict[str, str] | None:
    """The environment in which node finds @mcap/core and fzstd (test/js/README.md), or None."""
    modules = Path(os.environ.get("WEIGHTLIFT_MCAP_JS", JS / "node_modules"))
    if shutil.which("node") is None or not (modules / "@mcap" / "core").is_dir():
        return None
    return {**os.environ, "NODE_PATH": str(modules)}


@pytest.mark.slow
def test_foxglove_reader_sees_the_summary_damage_too(sound: Path, tmp_path: Path) -> None:
    """An independent reader, Foxglove's own @mcap/core: it reads the sound bag whole and refuses
    the summary damage that the mcap package's readers let through - as Bag.check does."""
    env = foxglove_reader()
    if env is None:
        pytest.skip("node with @mcap/core and fzstd not installed (npm install --prefix test/js)")

    def read(d: Path) -> dict[str, object]:
        p = subprocess.run(["node", str(JS / "mcap_check.js"), str(d / f"{d.name}_0.mcap")],
                           env=env, capture_output=True, text=True, timeout=60)
        out: dict[str, object] = json.loads(p.stdout.strip().splitlines()[-1])
        return out

    ok = read(sound)
    assert ok["ok"] is True
    assert ok["messages"] == sum(bag_reader.Bag.open(sound).check().counts.values())
    for section, (at, meta, _) in section_damage(sound).items():
        if at is None:
            continue
        d = damaged(sound, tmp_path, section.replace(" ", "_").replace("'", ""), at, meta)
        got = read(d)
        print(f"{section}: @mcap/core {'reads it' if got['ok'] else got['error']}")
        assert got["ok"] is False, section           # it refuses every one, as Bag.check does
        if section.startswith(("summary", "footer")):
            assert "Incorrect summary CRC" in str(got["error"]), got


@pytest.mark.slow
def test_foxglove_reader_sees_every_topic(trial: Messages, tmp_path: Path) -> None:
    """@mcap/core, through the summary as Foxglove reads a bag: every topic metadata.yaml lists
    is a channel with its Statistics count, 0 included; in a bag written before, /diagnostics
    was not there."""
    env = foxglove_reader()
    if env is None:
        pytest.skip("node with @mcap/core and fzstd not installed (npm install --prefix test/js)")

    def read(mcap: Path) -> dict[str, object]:
        p = subprocess.run(["node", str(JS / "mcap_check.js"), str(mcap)], env=env,
                           capture_output=True, text=True, timeout=60)
        out: dict[str, object] = json.loads(p.stdout.strip().splitlines()[-1])
        return out

    msgs = [m for m in trial if m[0] not in (contract.TRIALS, contract.DIAGNOSTICS)]
    path = bag_writer.write_bag(tmp_path / "imitation", msgs, custom_data=CUSTOM)
    got = read(path / "imitation_0.mcap")
    assert got["ok"] is True and got["counts"] == bag_reader.Bag.open(path).counts, got
    old = read(OLD / "trial_00000_0.mcap")
    assert old["ok"] is True and contract.DIAGNOSTICS not in old["counts"]   # type: ignore[operator]
