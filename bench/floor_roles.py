"""The two (or three) processes of ``bench/bench_floor.py``: a *ping* process that plays the
simulator (writes a JointState-sized sample, waits for the answer, notes the round trip, writes
the next one), a *pong* process that plays the controller (answers every new sample with an
effort command) and optionally a *listen* process that plays the bench's listener (a third reader
of every sample). Each is started as ``python bench/floor_roles.py ROLE PATH ...``.

The paths (how a process gets a message from DDS to its Python code and back):

- ``socket``: no ROS at all - a Unix datagram socket per process, the kernel's floor for two
  Python processes waking each other;
- ``zenoh``: no ROS either - eclipse-zenoh (what rmw_zenoh is built on) peer to peer over a Unix
  socket, answered in zenoh's callback threads (``pip install eclipse-zenoh==1.10.2``; not a
  project dependency);
- ``public``: rclpy's public API - the subscription's callback run by a ``SingleThreadedExecutor``
  (serialized messages, answered inside the callback; the project's fallback adds a hand-off);
- ``hot``: the project's hot path, :class:`weightlift_ros.nodes.hot.HotSubscriptions` on its rcl
  wait set in a dedicated thread, an executor spinning in the main thread, raw CDR both ways;
- ``callback``: no wait set - ``rcl_subscription_set_on_new_message_callback`` (through ctypes on
  the subscription's rcl pointer; rclpy 7.1.6 does not expose it in Python) calls into Python from
  the DDS receive thread, which takes the message and writes the answer itself: one thread
  hand-off fewer per message per process; ``callback-ts`` the same with the DDS thread's Python
  thread state kept between calls.

``--writes 2`` adds a ``/clock`` write after every sample, as the simulator does; the listener, if
any, then reads ``/clock`` too.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.model.world import World
from weightlift_ros.rosio import cdr, contract

JOINT_NAMES = World.load().arm.joint_names      # the arm's three joints: the real sample size
RESEND_NS = 100_000_000     # a sample unanswered this long is written again (start-up, matching)
WARMUP_S = 0.5


class Pinger:
    """The simulator's side of the ping-pong: sample k out, its answer (data[0] == k) back, the
    round trip noted (not for a sample that had to be written twice), sample k + 1 out."""

    def __init__(self, send: Callable[[int], None], seconds: float) -> None:
        self.send = send
        self.k = 0
        self.resent = False
        self.rtt = np.zeros(int(seconds * 40_000) + 1000, dtype=np.int64)
        self.n = 0
        self.t_sent = 0
        self.t_measure = 0          # set at the first answer: measuring starts WARMUP_S after it
        self.t_end = 0
        self.seconds = seconds
        self.done = threading.Event()

    def kick(self) -> None:
        """Write the current sample again if it has waited RESEND_NS (never while measuring)."""
        if not self.done.is_set() and time.monotonic_ns() - self.t_sent >= RESEND_NS:
            self.resent = self.t_sent != 0
            self.t_sent = time.monotonic_ns()
            self.send(self.k)

    def on_answer(self, k: int) -> None:
        now = time.monotonic_ns()
        if k != self.k or self.done.is_set():
            return
        if self.t_measure == 0:
            self.t_measure = now + int(WARMUP_S * 1e9)
            self.t_end = self.t_measure + int(self.seconds * 1e9)
        elif now >= self.t_measure and not self.resent and self.n < self.rtt.size:
            self.rtt[self.n] = now - self.t_sent
            self.n += 1
        if now >= self.t_end:
            self.done.set()
            return
        self.k += 1
        self.resent = False
        self.t_sent = time.monotonic_ns()
        self.send(self.k)

    def result(self) -> dict[str, float]:
        us = self.rtt[: self.n] * 1e-3
        return {"n": float(self.n), "median_us": float(np.median(us)),
                "p90_us": float(np.percentile(us, 90)), "mean_us": float(us.mean())}


class Ponger:
    """The controller's side: every sample newer than the last answered gets one command whose
    data[0] is the sample's stamp."""

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self.send = send
        self.reader = cdr.JointStateReader(JOINT_NAMES)
        self.command = cdr.CommandWriter()
        self.last = -1

    def on_sample(self, b: bytes) -> None:
        stamp = self.reader.read(b)
        if stamp <= self.last:
            return
        self.last = stamp
        self.command.data[0] = float(stamp)
        self.command.data[1:] = self.reader.q[1:]
        self.send(self.command.serialized())


def _sample_writer() -> Callable[[int], bytes]:
    w = cdr.JointStateWriter(JOINT_NAMES)
    w.position[:] = (0.1, 0.2, 0.3)

    def sample(k: int) -> bytes:
        w.set_stamp(k)
        return w.serialized()

    return sample


# --- the socket path ------------------------------------------------------------------------
def socket_role(role: str, sock_dir: Path, seconds: float) -> dict[str, float] | None:
    me, peer = (sock_dir / "ping", sock_dir / "pong") if role == "ping" else (
        sock_dir / "pong", sock_dir / "ping")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(me))
    s.settimeout(RESEND_NS * 1e-9)
    sample = _sample_writer()

    def sendto(b: bytes) -> None:
        try:
            s.sendto(b, str(peer))
        except (FileNotFoundError, ConnectionRefusedError):
            pass                                # the peer is not bound yet: the resend follows

    if role == "pong":
        pong = Ponger(sendto)
        while True:
            try:
                pong.on_sample(s.recv(4096))
            except TimeoutError:
                continue
    ping = Pinger(lambda k: sendto(sample(k)), seconds)
    ping.kick()
    while not ping.done.is_set():
        try:
            ping.on_answer(int(cdr.read_command(s.recv(4096))[0]))
        except TimeoutError:
            ping.kick()
    return ping.result()


# --- the zenoh path -------------------------------------------------------------------------
def zenoh_role(role: str, sock_dir: Path, seconds: float) -> dict[str, float] | None:
    """The same ping-pong over a zenoh session (eclipse-zenoh, what rmw_zenoh is built on; not
    an RMW here): peer to peer over a Unix socket, subscribers' callbacks run by zenoh's threads
    answer at once, as the ``callback`` path."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    where = json.dumps([f"unixsock-stream/{sock_dir / 'zenoh.sock'}"])
    conf.insert_json5("listen/endpoints" if role == "pong" else "connect/endpoints", where)
    session = zenoh.open(conf)
    block = zenoh.CongestionControl.BLOCK
    if role == "pong":
        pub = session.declare_publisher("floor/commands", congestion_control=block)
        pong = Ponger(pub.put)
        session.declare_subscriber("floor/joint_states",
                                   lambda s: pong.on_sample(s.payload.to_bytes()))
        threading.Event().wait()
    js = session.declare_publisher("floor/joint_states", congestion_control=block)
    sample = _sample_writer()
    ping = Pinger(lambda k: js.put(sample(k)), seconds)
    session.declare_subscriber("floor/commands", lambda s: ping.on_answer(
        int(cdr.read_command(s.payload.to_bytes())[0])))
    ping.kick()
    while not ping.done.wait(RESEND_NS * 1e-9):
        ping.kick()
    return ping.result()


# --- the ROS paths --------------------------------------------------------------------------
def _rcl_lib() -> ctypes.CDLL:
    """librcl as this process loaded it (rclpy's wheel ships it)."""
    for line in Path("/proc/self/maps").read_text().splitlines():
        if line.endswith("/librcl.so"):
            return ctypes.CDLL(line.split()[-1])
    raise RuntimeError("librcl.so is not loaded")


EVENT_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_size_t)


def on_new_message(sub: Any, fn: Callable[[], None], keep_tstate: bool = False) -> Callable[[], None]:
    """Have the DDS receive thread call ``fn`` (with the GIL) whenever ``sub`` has a new message;
    returns the function that unsets it (call it before the subscription is destroyed).

    ctypes gives a foreign thread a new Python thread state for every call and deletes it after;
    ``keep_tstate`` takes one more reference on the first call (``PyGILState_Ensure``, never
    released), so the DDS thread keeps its thread state, as a C extension would."""
    rcl = _rcl_lib()
    setter = rcl.rcl_subscription_set_on_new_message_callback
    setter.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    setter.restype = ctypes.c_int
    kept: set[int] = set()

    def trampoline(_user: int | None, _n: int) -> None:
        if keep_tstate and threading.get_ident() not in kept:
            ctypes.pythonapi.PyGILState_Ensure()
            kept.add(threading.get_ident())
        try:
            fn()
        except Exception as e:  # noqa: BLE001 - a raise would be lost in the DDS thread
            print(f"on_new_message: {type(e).__name__}: {e}", file=sys.stderr, flush=True)

    cb = EVENT_CALLBACK(trampoline)
    if (rc := setter(sub.handle.pointer, ctypes.cast(cb, ctypes.c_void_p), None)) != 0:
        raise RuntimeError(f"rcl_subscription_set_on_new_message_callback returned {rc}")

    def unset() -> None:
        setter(sub.handle.pointer, None, None)
        _keep.remove(cb)

    _keep.append(cb)            # the C side holds only a raw pointer to it
    return unset


_keep: list[Any] = []


def ros_role(role: str, path: str, seconds: float, writes: int, readers: int) -> dict[str, float] | None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from weightlift_ros.nodes import hot, qos

    rclpy.init()
    node = rclpy.create_node(f"floor_{role}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    # (the listener takes from a wait set on every path, as bench_ros's listener does)
    group = hot.HotCallbackGroup() if path != "public" or role == "listen" else None
    sample = _sample_writer()
    clock = cdr.ClockWriter()

    def raw_sub(msg_type: Any, topic: str, profile: Any, fn: Callable[[bytes], None]) -> Any:
        return node.create_subscription(msg_type, topic, fn, profile, raw=True,
                                        callback_group=group)

    if role == "listen":         # a third reader of every sample (and /clock), as bench_ros's
        subs = [raw_sub(JointState, contract.JOINT_STATES, qos.JOINT_STATES_QOS, lambda _b: None)]
        if writes > 1:
            subs.append(raw_sub(Clock, contract.CLOCK, qos.CLOCK_QOS, lambda _b: None))
        if group is not None:
            hs = hot.HotSubscriptions(node, subs, group)

            def drain() -> None:
                while True:
                    hs.wait(-1)
                    for i in range(len(subs)):
                        while hs.take(i) is not None:
                            pass

            threading.Thread(target=drain, daemon=True).start()
        executor.spin()
        return None

    if role == "pong":
        pub = node.create_publisher(Float64MultiArray, contract.COMMANDS, qos.COMMANDS_QOS)
        pong = Ponger(pub.handle.publish_raw)
        sub = raw_sub(JointState, contract.JOINT_STATES, qos.JOINT_STATES_QOS, pong.on_sample)
    else:
        js_pub = node.create_publisher(JointState, contract.JOINT_STATES, qos.JOINT_STATES_QOS)
        clock_pub = node.create_publisher(Clock, contract.CLOCK, qos.CLOCK_QOS)
        publish_js, publish_clock = js_pub.handle.publish_raw, clock_pub.handle.publish_raw

        def send(k: int) -> None:
            publish_js(sample(k))
            if writes > 1:
                publish_clock(clock.serialized(k))

        ping = Pinger(send, seconds)
        sub = raw_sub(Float64MultiArray, contract.COMMANDS, qos.COMMANDS_QOS,
                      lambda b: ping.on_answer(int(cdr.read_command(b)[0])))
        end = time.monotonic() + 30.0
        while js_pub.get_subscription_count() < 1 + readers or sub.get_publisher_count() < 1:
            if time.monotonic() > end:
                raise RuntimeError("the other processes did not match within 30 s")
            time.sleep(0.05)

    handle, msg_type = sub.handle, sub.msg_type
    on_message = pong.on_sample if role == "pong" else sub.callback

    def take_all() -> None:
        while (got := handle.take_message(msg_type, True)) is not None:
            on_message(got[0])

    if path == "public":
        if role == "pong":
            executor.spin()
            return None
        node.create_timer(RESEND_NS * 1e-9, ping.kick)
        ping.kick()
        while not ping.done.is_set():
            executor.spin_once(timeout_sec=0.1)
        return ping.result()
    if path == "hot":
        assert group is not None
        hs = hot.HotSubscriptions(node, [sub], group)
        stop = threading.Event()

        def loop() -> None:
            while not stop.is_set():
                hs.wait(RESEND_NS)
                got = False
                while (b := hs.take(0)) is not None:
                    got = True
                    on_message(b)
                if not got and role == "ping":
                    ping.kick()

        t = threading.Thread(target=loop, daemon=True)
        t.start()
        if role == "pong":
            executor.spin()
            return None
        threading.Thread(target=executor.spin, daemon=True).start()
        ping.kick()
        ping.done.wait()
        return ping.result()
    # callback: the DDS receive thread serves the message; this thread only resends at start-up
    unset = on_new_message(sub, take_all, keep_tstate=path == "callback-ts")
    if role == "pong":
        executor.spin()
        return None
    threading.Thread(target=executor.spin, daemon=True).start()
    ping.kick()
    while not ping.done.wait(RESEND_NS * 1e-9):
        ping.kick()
    unset()
    return ping.result()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=("ping", "pong", "listen"))
    ap.add_argument("path", choices=("socket", "zenoh", "public", "hot", "callback", "callback-ts"))
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--writes", type=int, default=1, choices=(1, 2))
    ap.add_argument("--readers", type=int, default=0, choices=(0, 1))
    ap.add_argument("--sock-dir", type=Path)
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    signal.signal(signal.SIGINT, lambda *_: os._exit(0))
    if args.path in ("socket", "zenoh"):
        if args.role == "listen" or args.sock_dir is None:
            sys.exit(f"error: the {args.path} path has ping and pong only, and needs --sock-dir")
        out = (socket_role if args.path == "socket" else zenoh_role)(args.role, args.sock_dir,
                                                                     args.seconds)
    else:
        out = ros_role(args.role, args.path, args.seconds, args.writes, args.readers)
    if out is not None:
        print(json.dumps(out), flush=True)
    os._exit(0)                 # no orderly rclpy shutdown: the DDS threads may still call in


if __name__ == "__main__":
    main()
