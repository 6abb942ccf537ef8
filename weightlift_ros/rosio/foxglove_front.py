"""The live view's public port: a TCP front for the foxglove-sdk server that also lets in clients
offering only the protocol's first name.

The Foxglove WebSocket protocol v1 is one protocol under two WebSocket subprotocol names:
``foxglove.websocket.v1`` (its specification, github.com/foxglove/ws-protocol; offered alone by
Foxglove Studio and Lichtblick before 1.22.1 and by every tool on ``@foxglove/ws-protocol``'s
``FoxgloveClient``) and ``foxglove.sdk.v1`` (what foxglove-sdk, and foxglove_bridge 3.x on it,
accept - and nothing else: foxglove-sdk 0.30.3 answers any other offer with HTTP 400 and has no
option to accept the old name). So the SDK listens on a loopback port of its own and this front
takes the view's port. Per connection it reads the HTTP upgrade request, and only when the client
offers ``foxglove.websocket.v1`` and no ``foxglove.sdk.*`` name it forwards the request offering
``foxglove.sdk.v1`` instead and names ``foxglove.websocket.v1`` in the server's answer. Every other
byte, both ways, is passed on untouched: the SDK's handshake checks, its frames and its refusals
(a client offering neither name still gets the SDK's 400) stay the SDK's own.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading

LEGACY = "foxglove.websocket.v1"
CURRENT = "foxglove.sdk.v1"
_HEADER = b"sec-websocket-protocol"
_END = b"\r\n\r\n"
HEAD_LIMIT = 64 * 1024      # bytes of an HTTP head; a longer one is dropped (the SDK's own bound)


def offered(head: bytes) -> list[str]:
    """The subprotocols a request or response head names (all its Sec-WebSocket-Protocol lines)."""
    out = []
    for line in head.split(b"\r\n")[1:]:
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == _HEADER:
            out += [v.strip().decode("latin-1") for v in value.split(b",") if v.strip()]
    return out


def _with_protocol(head: bytes, protocol: str) -> bytes:
    """``head`` with its Sec-WebSocket-Protocol lines replaced by one naming ``protocol``."""
    lines = head.split(b"\r\n")
    kept = [ln for ln in lines[1:] if ln.partition(b":")[0].strip().lower() != _HEADER]
    return b"\r\n".join([lines[0], b"Sec-WebSocket-Protocol: " + protocol.encode(), *kept])


def legacy_request(head: bytes) -> bytes | None:
    """The request to forward in place of ``head`` (without its final blank line) if it is a
    client that offers only the old name, else None (forwarded as it is)."""
    names = offered(head)
    if LEGACY not in names or any(n.startswith("foxglove.sdk.") for n in names):
        return None
    return _with_protocol(head, CURRENT)


def legacy_response(head: bytes) -> bytes:
    """The server's answer to a rewritten request, naming the protocol the client offered."""
    return _with_protocol(head, LEGACY) if CURRENT in offered(head) else head


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        writer.close()


class Front:
    """Listens on ``host:port`` (0: any free port; taken: OSError here, not later) and relays each
    connection to ``backend_port`` on the same host, in a thread of its own until :meth:`close`."""

    def __init__(self, host: str, port: int, backend_port: int) -> None:
        self._host, self._backend = host, backend_port
        sock = socket.create_server((host, port))
        self.port: int = sock.getsockname()[1]
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._stopped: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, args=(sock,), daemon=True,
                                        name="foxglove-front")
        self._thread.start()
        self._ready.wait()

    def _run(self, sock: socket.socket) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._main(sock))
        self._loop.close()

    async def _main(self, sock: socket.socket) -> None:
        self._stopped = asyncio.Event()
        server = await asyncio.start_server(self._serve, sock=sock, limit=HEAD_LIMIT)
        self._ready.set()
        await self._stopped.wait()
        server.close()
        for task in asyncio.all_tasks() - {asyncio.current_task()}:
            task.cancel()       # open connections: a closed view serves no one
        await server.wait_closed()

    async def _serve(self, c_reader: asyncio.StreamReader, c_writer: asyncio.StreamWriter) -> None:
        s_writer: asyncio.StreamWriter | None = None
        try:
            head = (await c_reader.readuntil(_END))[:-len(_END)]
            s_reader, s_writer = await asyncio.open_connection(self._host, self._backend,
                                                               limit=HEAD_LIMIT)
            rewritten = legacy_request(head)
            s_writer.write((head if rewritten is None else rewritten) + _END)
            if rewritten is not None:
                answer = (await s_reader.readuntil(_END))[:-len(_END)]
                c_writer.write(legacy_response(answer) + _END)
            await asyncio.gather(_pipe(c_reader, s_writer), _pipe(s_reader, c_writer))
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
            pass        # a client that left mid-handshake, or sent no HTTP head
        finally:
            for w in (c_writer, s_writer):
                if w is not None:
                    w.close()

    def close(self) -> None:
        if self._thread.is_alive():
            stopped = self._stopped
            assert stopped is not None
            with contextlib.suppress(RuntimeError):     # the loop already ended
                self._loop.call_soon_threadsafe(stopped.set)
            self._thread.join(5.0)
