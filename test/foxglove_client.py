"""A Foxglove WebSocket protocol client for the tests (github.com/foxglove/ws-protocol, spec v1:
subprotocol ``foxglove.websocket.v1``, which the foxglove-sdk server names ``foxglove.sdk.v1`` -
the same protocol renamed; this client offers both, as current Foxglove and Lichtblick do).
It takes the server's advertisements, subscribes to every channel and decodes each binary
Message Data frame (opcode 1: subscription id u32, log time u64, payload) with its channel's
encoding - JSON, protobuf through the FileDescriptorSet the server advertised, or CDR through the
ros2msg definition it advertised (rosbags' parser and deserializer). Independent of the SDK that
serves: only ``websockets``, ``protobuf`` and ``rosbags``. ``subprotocols`` picks what it offers:
by default both names; one alone is what an older (``foxglove.websocket.v1``) or a current
(``foxglove.sdk.v1``) client offers."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from websockets.typing import Subprotocol

LEGACY, CURRENT = Subprotocol("foxglove.websocket.v1"), Subprotocol("foxglove.sdk.v1")
SUBPROTOCOLS = [CURRENT, LEGACY]
MESSAGE_DATA = 0x01


@dataclass
class Received:
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)      # topic -> advertisement
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  # topic -> (log time, decoded)
    server_info: dict[str, Any] | None = None
    subprotocol: str | None = None


def _decoder(channel: dict[str, Any]) -> Callable[[bytes], Any]:
    if channel["encoding"] == "json":
        return lambda b: json.loads(b)
    if channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg":
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        return lambda b: store.deserialize_cdr(b, channel["schemaName"])
    if channel["encoding"] != "protobuf":
        raise AssertionError(f"unexpected encoding {channel['encoding']!r} on {channel['topic']}")
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))
    return lambda b: MessageToDict(cls.FromString(b), preserving_proto_field_name=True)


async def _collect(url: str, enough: Callable[[Received], bool], within: float,
                   subprotocols: list[Subprotocol]) -> Received:
    got = Received()
    decoders: dict[int, tuple[str, Callable[[bytes], Any]]] = {}
    next_sub = 1
    deadline = time.monotonic() + within
    async with websockets.connect(url, subprotocols=subprotocols, max_size=None) as ws:
        got.subprotocol = ws.subprotocol
        while time.monotonic() < deadline and not enough(got):
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=max(0.05, deadline - time.monotonic()))
            except (TimeoutError, websockets.ConnectionClosed):
                break           # no more frames in time, or the server closed
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    got.server_info = msg
                elif msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        got.channels[ch["topic"]] = ch
                        got.messages.setdefault(ch["topic"], [])
                        decoders[next_sub] = (ch["topic"], _decoder(ch))
                        subs.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            topic, decode = decoders[sub]
            got.messages[topic].append((log_time, decode(bytes(frame[13:]))))
    return got


def collect(url: str, enough: Callable[[Received], bool], within: float = 60.0,
            subprotocols: list[Subprotocol] = SUBPROTOCOLS) -> Received:
    """Connect, subscribe to everything, and gather until ``enough`` or ``within`` s."""
    return asyncio.run(_collect(url, enough, within, subprotocols))


def connect_when_up(url: str, enough: Callable[[Received], bool], within: float = 60.0,
                    subprotocols: list[Subprotocol] = SUBPROTOCOLS) -> Received:
    """:func:`collect`, retrying the connection until the server listens."""
    deadline = time.monotonic() + within
    while True:
        try:
            return collect(url, enough, max(1.0, deadline - time.monotonic()), subprotocols)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
