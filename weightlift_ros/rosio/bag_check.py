"""Checking a trial bag whole: every byte of its MCAP file (:func:`check_mcap`), metadata.yaml
against that file (:func:`check_bag`), and the three lists of its topics as rosbag2 keeps them
(:func:`check_rosbag2`). Each finds the first problem and names it in one line (a
:class:`BagError`); nothing here reads messages for their content (that is ``bag_reader``)."""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from weightlift_ros.rosio.errors import BagError

# the metadata record in which rosbag2's MCAP storage keeps a copy of metadata.yaml
ROSBAG2_RECORD = "rosbag2"


def yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error in one line: the problem and where (PyYAML's text spans several lines)."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or type(e).__name__
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}" if mark else str(problem)


# --- the MCAP file, every byte ----------------------------------------------------------------
_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")      # channel id, sequence, log time, publish time


_INDEX_HEAD = struct.Struct("<HI")          # channel id, bytes of (log time, offset) pairs


@dataclass(frozen=True)
class _MessageIndex:
    channel_id: int
    records: list[tuple[int, int]]


@dataclass(frozen=True)
class _Message:
    channel_id: int
    log_time: int


def _record_types() -> dict[int, Any]:
    from mcap import records as r
    from mcap.opcode import Opcode as O
    return {O.HEADER: r.Header, O.FOOTER: r.Footer, O.SCHEMA: r.Schema, O.CHANNEL: r.Channel,
            O.MESSAGE: r.Message, O.CHUNK: r.Chunk, O.MESSAGE_INDEX: r.MessageIndex,
            O.CHUNK_INDEX: r.ChunkIndex, O.ATTACHMENT: r.Attachment,
            O.ATTACHMENT_INDEX: r.AttachmentIndex, O.STATISTICS: r.Statistics,
            O.METADATA: r.Metadata, O.METADATA_INDEX: r.MetadataIndex,
            O.SUMMARY_OFFSET: r.SummaryOffset, O.DATA_END: r.DataEnd}


@dataclass(frozen=True)
class _Record:
    offset: int         # of its opcode byte in the file (or in the chunk's records)
    end: int            # just past its body
    opcode: int
    record: Any


def _records(data: bytes, start: int, end: int, where: str) -> list[_Record]:
    """The records laid end to end in ``data[start:end]``, each parsed by mcap's record class."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode

    types = _record_types()
    out = []
    at = start
    while at < end:
        if end - at < _RECORD_HEAD.size:
            raise BagError(f"{where}: a record is cut off at byte {at}")
        opcode, length = _RECORD_HEAD.unpack_from(data, at)
        body = at + _RECORD_HEAD.size
        if length > end - body:
            raise BagError(f"{where}: the record at byte {at} (opcode 0x{opcode:02x}) claims "
                           f"{length} bytes, {end - body} are left")
        cls = types.get(opcode)
        rec: Any = None
        if opcode == Opcode.MESSAGE:
            # the bulk of a bag: read the two fields checked here, without mcap's record object
            if length < _MESSAGE_HEAD.size:
                raise BagError(f"{where}: the Message record at byte {at} is malformed "
                               f"({length} bytes)")
            channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, body)
            rec = _Message(channel_id, log_time)
        elif opcode == Opcode.MESSAGE_INDEX:
            # thousands of (log time, offset) pairs: read as one array
            channel_id, n = _INDEX_HEAD.unpack_from(data, body) if length >= 6 else (0, -1)
            if n < 0 or n % 16 or 6 + n != length:
                raise BagError(f"{where}: the MessageIndex record at byte {at} is malformed")
            pairs = np.frombuffer(data, "<u8", n // 8, body + 6).reshape(-1, 2)
            rec = _MessageIndex(channel_id, [tuple(p) for p in pairs.tolist()])
        elif cls is not None:
            stream = ReadDataStream(io.BytesIO(data[body:body + length]))
            try:
                rec = cls.read(stream)
            except Exception as e:  # noqa: BLE001 - struct, unicode, end of data: "malformed"
                raise BagError(f"{where}: the {cls.__name__} record at byte {at} is malformed "
                               f"({type(e).__name__})") from None
            if stream.count != length:
                raise BagError(f"{where}: the {cls.__name__} record at byte {at} is "
                               f"{stream.count} bytes, its header says {length}")
        out.append(_Record(at, body + length, opcode, rec))
        at = body + length
    return out


@dataclass
class McapCheck:
    """What :func:`check_mcap` found in a file that passed: the message count of every channel's
    topic (0 for a channel without messages), each channel's schema name, the time range, the
    number of chunks, and the metadata records (name -> its key/value map)."""

    counts: dict[str, int]
    start_ns: int | None
    end_ns: int | None
    chunks: int
    schemas: dict[str, str]
    metadata: dict[str, dict[str, str]]


def check_mcap(path: Path) -> McapCheck:
    """Check an MCAP file whole, every byte: both magics, every record's framing, each chunk's
    CRC and records, the data section's CRC, the summary's CRC, and the summary against the data
    - its schemas and channels the data's, Statistics (every count, the time range, a count for
    every channel), one chunk index per chunk (offset, length, times, sizes, its message indexes'
    offsets and entries), the summary offsets, the metadata index. The first damage found is a
    :class:`BagError` of one line naming it."""
    import zstandard
    from mcap.opcode import Opcode as O

    where = str(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise BagError(f"{where}: unreadable ({e.strerror})") from None
    n = len(data)
    if n < 2 * len(_MAGIC) or data[:len(_MAGIC)] != _MAGIC:
        raise BagError(f"{where}: not an MCAP file (no leading magic)")
    if data[-len(_MAGIC):] != _MAGIC:
        raise BagError(f"{where}: truncated or damaged end (no trailing magic)")
    recs = _records(data, len(_MAGIC), n - len(_MAGIC), where)
    if not recs or recs[0].opcode != O.HEADER:
        raise BagError(f"{where}: no Header record first")
    if recs[-1].opcode != O.FOOTER:
        raise BagError(f"{where}: no Footer record last")
    footer = recs[-1].record
    ends = [i for i, r in enumerate(recs) if r.opcode == O.DATA_END]
    if len(ends) != 1:
        raise BagError(f"{where}: {len(ends)} DataEnd records (expected one)")
    data_end = recs[ends[0]]

    # the data section: chunks (first: a damaged one is named as such), their messages, and
    # what indexes them
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    counts: dict[int, int] = {}
    chunks: list[tuple[_Record, dict[int, list[tuple[int, int]]]]] = []
    message_indexes: dict[int, _Record] = {}
    metadata: dict[int, _Record] = {}
    t_min: int | None = None
    t_max: int | None = None

    def defined(r: Any, table: dict[int, Any], what: str, at: str) -> None:
        old = table.setdefault(r.id, r)
        if old != r:
            raise BagError(f"{where}: {what} {r.id} is defined twice, differently ({at})")

    for r in recs[1:ends[0]]:
        if r.opcode == O.CHUNK:
            c = r.record
            at = f"chunk at byte {r.offset}"
            if c.compression == "zstd":
                try:
                    raw = zstandard.ZstdDecompressor().decompress(
                        c.data, max_output_size=c.uncompressed_size)
                except zstandard.ZstdError as e:
                    raise BagError(f"{where}: {at}: does not decompress ({e})") from None
            elif c.compression == "":
                raw = c.data
            else:
                raise BagError(f"{where}: {at}: unsupported compression {c.compression!r}")
            if len(raw) != c.uncompressed_size:
                raise BagError(f"{where}: {at}: {len(raw)} bytes uncompressed, the chunk says "
                               f"{c.uncompressed_size}")
            if c.uncompressed_crc not in (0, zlib.crc32(raw)):
                raise BagError(f"{where}: {at}: chunk CRC mismatch (the chunk says "
                               f"0x{c.uncompressed_crc:08x}, its records are 0x{zlib.crc32(raw):08x})")
            entries: dict[int, list[tuple[int, int]]] = {}
            lo = hi = None
            for inner in _records(raw, 0, len(raw), f"{where}: {at}"):
                m = inner.record
                if inner.opcode == O.SCHEMA:
                    defined(m, schemas, "schema", at)
                elif inner.opcode == O.CHANNEL:
                    if m.schema_id != 0 and m.schema_id not in schemas:
                        raise BagError(f"{where}: {at}: channel {m.id} names schema "
                                       f"{m.schema_id}, not defined before it")
                    defined(m, channels, "channel", at)
                elif inner.opcode == O.MESSAGE:
                    if m.channel_id not in channels:
                        raise BagError(f"{where}: {at}: a message on channel {m.channel_id}, "
                                       f"not defined before it")
                    counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
                    entries.setdefault(m.channel_id, []).append((m.log_time, inner.offset))
                    lo = m.log_time if lo is None else min(lo, m.log_time)
                    hi = m.log_time if hi is None else max(hi, m.log_time)
            if entries and (lo, hi) != (c.message_start_time, c.message_end_time):
                raise BagError(f"{where}: {at}: its time range [{c.message_start_time}, "
                               f"{c.message_end_time}] is not its messages' [{lo}, {hi}]")
            if lo is not None:
                t_min = lo if t_min is None else min(t_min, lo)
                t_max = hi if t_max is None else max(t_max, hi)   # type: ignore[type-var]
            chunks.append((r, entries))
        elif r.opcode == O.MESSAGE_INDEX:
            message_indexes[r.offset] = r
        elif r.opcode == O.METADATA:
            metadata[r.offset] = r
        elif r.opcode == O.SCHEMA:
            defined(r.record, schemas, "schema", f"byte {r.offset}")
        elif r.opcode == O.CHANNEL:
            defined(r.record, channels, "channel", f"byte {r.offset}")
        elif r.opcode == O.MESSAGE:
            raise BagError(f"{where}: a message outside any chunk at byte {r.offset}")

    # the data section's CRC: any byte outside the chunks (a message index, say) - a chunk's own
    # damage is named above, by its CRC
    crc = zlib.crc32(data[:data_end.offset])
    if data_end.record.data_section_crc not in (0, crc):
        raise BagError(f"{where}: data section CRC mismatch (DataEnd says "
                       f"0x{data_end.record.data_section_crc:08x}, the data is 0x{crc:08x})")
    summary = recs[ends[0] + 1:-1]
    summary_start = summary[0].offset if summary else 0
    if footer.summary_start != summary_start:
        raise BagError(f"{where}: the footer's summary start {footer.summary_start} is not the "
                       f"summary's offset {summary_start}")
    footer_crc = zlib.crc32(data[summary_start if summary else recs[-1].offset:recs[-1].end - 4])
    if footer.summary_crc not in (0, footer_crc):
        raise BagError(f"{where}: summary CRC mismatch (the footer says "
                       f"0x{footer.summary_crc:08x}, the summary is 0x{footer_crc:08x})")

    # the summary against the data
    def summary_of(opcode: int) -> list[_Record]:
        return [r for r in summary if r.opcode == opcode]

    for what, opcode, table in (("schema", O.SCHEMA, schemas), ("channel", O.CHANNEL, channels)):
        copies = {r.record.id: r.record for r in summary_of(opcode)}
        if copies.keys() != table.keys():
            raise BagError(f"{where}: the summary's {what}s {sorted(copies)} are not the data's "
                           f"{sorted(table)}")
        for i, rec in copies.items():
            if rec != table[i]:
                raise BagError(f"{where}: the summary's copy of {what} {i} differs from the data's")
    stats = summary_of(O.STATISTICS)
    if len(stats) != 1:
        raise BagError(f"{where}: {len(stats)} Statistics records in the summary (expected one)")
    s = stats[0].record
    for ch in channels:
        if ch not in s.channel_message_counts:
            raise BagError(f"{where}: Statistics has no count for channel {ch}")
    expected = {"message_count": sum(counts.values()), "schema_count": len(schemas),
                "channel_count": len(channels), "chunk_count": len(chunks),
                "metadata_count": len(metadata), "attachment_count": 0,
                "message_start_time": t_min or 0, "message_end_time": t_max or 0}
    for key, value in expected.items():
        if getattr(s, key) != value:
            raise BagError(f"{where}: Statistics {key} is {getattr(s, key)}, the data has {value}")
    for ch, k in s.channel_message_counts.items():
        if counts.get(ch, 0) != k or ch not in channels:
            raise BagError(f"{where}: Statistics counts {k} messages on channel {ch}, the data "
                           f"has {counts.get(ch, 0)}")
    indexes = summary_of(O.CHUNK_INDEX)
    if len(indexes) != len(chunks):
        raise BagError(f"{where}: {len(indexes)} chunk indexes for {len(chunks)} chunks")
    for ix_rec, (chunk_rec, entries) in zip(indexes, chunks, strict=True):
        ix, c = ix_rec.record, chunk_rec.record
        at = f"the chunk index at byte {ix_rec.offset}"
        if (ix.chunk_start_offset, ix.chunk_length) != (chunk_rec.offset,
                                                         chunk_rec.end - chunk_rec.offset):
            raise BagError(f"{where}: {at} points at bytes {ix.chunk_start_offset}+"
                           f"{ix.chunk_length}, the chunk is at {chunk_rec.offset}+"
                           f"{chunk_rec.end - chunk_rec.offset}")
        if (ix.message_start_time, ix.message_end_time, ix.compression, ix.compressed_size,
                ix.uncompressed_size) != (c.message_start_time, c.message_end_time, c.compression,
                                          len(c.data), c.uncompressed_size):
            raise BagError(f"{where}: {at} differs from its chunk's times, compression or sizes")
        if ix.message_index_offsets.keys() != entries.keys():
            raise BagError(f"{where}: {at} indexes channels {sorted(ix.message_index_offsets)}, "
                           f"its chunk has {sorted(entries)}")
        mi_end = chunk_rec.end
        for ch, off in ix.message_index_offsets.items():
            mi = message_indexes.get(off)
            if mi is None or mi.record.channel_id != ch or sorted(mi.record.records) != sorted(entries[ch]):
                raise BagError(f"{where}: the message index of channel {ch} for the chunk at byte "
                               f"{chunk_rec.offset} does not match its messages")
            mi_end = max(mi_end, mi.end)
        if ix.message_index_length != mi_end - chunk_rec.end:
            raise BagError(f"{where}: {at}: message index length {ix.message_index_length}, "
                           f"the indexes take {mi_end - chunk_rec.end}")
    for mx_rec in summary_of(O.METADATA_INDEX):
        mx = mx_rec.record
        m = metadata.get(mx.offset)
        if m is None or m.end - m.offset != mx.length or m.record.name != mx.name:
            raise BagError(f"{where}: the metadata index {mx.name!r} does not point at its record")
    if len(summary_of(O.METADATA_INDEX)) != len(metadata):
        raise BagError(f"{where}: {len(metadata)} metadata records, "
                       f"{len(summary_of(O.METADATA_INDEX))} indexed")
    offsets = summary_of(O.SUMMARY_OFFSET)
    first_offset = offsets[0].offset if offsets else 0
    if footer.summary_offset_start != first_offset:
        raise BagError(f"{where}: the footer's summary offset start {footer.summary_offset_start} "
                       f"is not the summary offsets' {first_offset}")
    for so_rec in offsets:
        so = so_rec.record
        group = [r for r in summary if r.opcode == so.group_opcode]
        span = (group[0].offset, group[-1].end - group[0].offset) if group else None
        if span != (so.group_start, so.group_length) and (group or so.group_length != 0):
            raise BagError(f"{where}: the summary offset of opcode 0x{so.group_opcode:02x} points "
                           f"at {so.group_start}+{so.group_length}, the group is at {span}")
    per_topic: dict[str, int] = {}
    for ch, c in channels.items():
        per_topic[c.topic] = per_topic.get(c.topic, 0) + counts.get(ch, 0)
    names = {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "")
             for c in channels.values()}
    return McapCheck(per_topic, t_min, t_max, len(chunks), names,
                     {m.record.name: dict(m.record.metadata) for m in metadata.values()})


# --- metadata.yaml against the file -----------------------------------------------------------
def check_bag(folder: Path, info: Mapping[str, Any]) -> McapCheck:
    """The bag at ``folder`` (its metadata.yaml read as ``info``) checked whole: its MCAP file by
    :func:`check_mcap`, then metadata.yaml against that file - its topics, their counts and the
    time range. A bag written before every topic got a channel at the start (a topic without
    messages had none) passes: it is sound, only not laid out as rosbag2 lays a bag out
    (:func:`check_rosbag2`)."""
    meta = folder / "metadata.yaml"
    mcap_path = folder / info["relative_file_paths"][0]
    if not mcap_path.is_file():
        raise BagError(f"{meta}: names {info['relative_file_paths'][0]}, not in the folder")
    found = check_mcap(mcap_path)
    listed = topic_counts(info)
    for name, n in listed.items():
        if found.counts.get(name, 0) != n:
            raise BagError(f"{meta}: {name} has {n} messages, the MCAP file "
                           f"{found.counts.get(name, 0)}")
    extra = sorted(set(found.counts) - set(listed))
    if extra:
        raise BagError(f"{meta}: does not list {', '.join(extra)}, which the MCAP file holds")
    total = sum(found.counts.values())
    start = found.start_ns or 0
    duration = (found.end_ns or 0) - start
    try:
        said = (int(info["message_count"]), int(info["starting_time"]["nanoseconds_since_epoch"]),
                int(info["duration"]["nanoseconds"]))
    except (KeyError, TypeError, ValueError):
        raise BagError(f"{meta}: message_count, starting_time or duration missing or not a "
                       f"number") from None
    if said != (total, start, duration):
        raise BagError(f"{meta}: message_count/starting_time/duration {said} are not the MCAP "
                       f"file's {(total, start, duration)}")
    return found


def topic_counts(info: Mapping[str, Any]) -> dict[str, int]:
    """name -> message_count of a ``rosbag2_bagfile_information`` map's topics."""
    return {t["topic_metadata"]["name"]: int(t["message_count"])
            for t in info["topics_with_message_count"]}


def topic_types(info: Mapping[str, Any]) -> dict[str, str]:
    return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
            for t in info["topics_with_message_count"]}


# --- the topics in all three places -----------------------------------------------------------
def check_rosbag2(folder: Path, info: Mapping[str, Any], found: McapCheck) -> None:
    """A sound bag (``found`` by :func:`check_bag`) as rosbag2 writes one: every topic that
    metadata.yaml lists is a channel of the MCAP file, with a schema of the topic's type, and a
    count in its Statistics (0 is a count; :func:`check_mcap` holds every channel to one); the
    copy of metadata.yaml that rosbag2 embeds (the ``rosbag2`` metadata record) lists the same
    topics with the same counts. Tools that read a bag through its summary (Foxglove's
    ``@mcap/core``, rosbag2's own reader) see exactly the topics metadata.yaml names."""
    where = f"{folder}: not as rosbag2 writes a bag"
    listed = topic_counts(info)
    missing = [t for t in listed if t not in found.counts]
    if missing:
        raise BagError(f"{where}: metadata.yaml lists {', '.join(missing)}, the MCAP file has no "
                       f"channel for {'them' if len(missing) > 1 else 'it'}")
    for name, msgtype in topic_types(info).items():
        if found.schemas[name] != msgtype:
            raise BagError(f"{where}: the channel {name} has schema {found.schemas[name]!r}, "
                           f"metadata.yaml says {msgtype}")
    record = found.metadata.get(ROSBAG2_RECORD)
    if record is None or "serialized_metadata" not in record:
        raise BagError(f"{where}: no {ROSBAG2_RECORD!r} metadata record with serialized_metadata")
    try:
        embedded = yaml.safe_load(record["serialized_metadata"])
        embedded_counts = topic_counts(embedded)
    except yaml.YAMLError as e:
        raise BagError(f"{where}: the embedded metadata is not YAML ({yaml_problem(e)})") from None
    except (KeyError, TypeError, ValueError):
        raise BagError(f"{where}: the embedded metadata has no topics_with_message_count "
                       f"list") from None
    if embedded_counts != listed:
        raise BagError(f"{where}: the embedded metadata's topics and counts {embedded_counts} "
                       f"are not metadata.yaml's {listed}")

