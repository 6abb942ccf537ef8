"""The hot path's fastest delivery: a hot subscription's messages served in DDS's own receive
thread, the one that took them off the wire, with no thread hand-off before the node's code runs
(docs/ros_performance.md, "The floor of a lockstep step": 171 against 231 us per round trip).

rcl offers this as ``rcl_subscription_set_on_new_message_callback`` (what rclcpp's
``EventsExecutor`` uses); rclpy 7.1.6 has no Python binding for it, so this module calls librcl
through ctypes on the subscription's rcl pointer - the only place in the package that does. The
callback runs a Python function in a thread Python did not start; ctypes would create and delete a
Python thread state for every call (as slow as the hand-off it saves), so the first call in each
such thread takes one ``PyGILState_Ensure`` that is never released: the thread keeps its state.

:class:`ReceivePath` is built as a probe (:class:`~weightlift_ros.nodes.hot.HotSubscriptions`
falls back to its rcl wait set if the build raises) and then serves the same ``wait``/``take``/
``wake`` interface, where ``wait`` ends only on ``wake()`` or its timeout: the messages go to the
function given to :meth:`ReceivePath.deliver`.

Two rules keep it free of deadlocks. Fast DDS calls the callback holding the reader's mutex, and
the callback needs the GIL; so (1) every take goes through ``rcl_take_serialized_message`` by
ctypes, which releases the GIL (rclpy's ``take_message`` keeps it: a step thread taking while the
DDS thread waits for the GIL would wait for that mutex forever), and (2) the delivered function
never blocks: nodes/hot.py's ``HotThread`` only tries its lock and otherwise leaves the work to
the step thread. A callback rmw makes while the setter runs (messages already waiting) runs in
the setting thread under rmw's callback mutex, where a take could deadlock against a DDS thread;
it only wakes the waiter.
"""

from __future__ import annotations

import ctypes
import sys
import threading
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rclpy.subscription import Subscription

# rcl_event_callback_t: void (*)(const void * user_data, size_t number_of_events)
_EVENT_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_size_t)
RET_OK, RET_TAKE_FAILED = 0, 401          # RCL_RET_OK, RCL_RET_SUBSCRIPTION_TAKE_FAILED
BUFFER = 4096                              # first capacity of a take buffer (rmw grows it)
MESSAGE_INFO_SIZE = 256                    # rmw_message_info_t is 64 bytes in Jazzy: room to spare


class _Allocator(ctypes.Structure):       # rcutils_allocator_t
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Bytes(ctypes.Structure):           # rcutils_uint8_array_t (= rcl_serialized_message_t)
    _fields_ = [("buffer", ctypes.c_void_p), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


def loaded(name: str) -> ctypes.CDLL:
    """A library as rclpy loaded it into this process (rclpy's wheel ships its own)."""
    for line in Path("/proc/self/maps").read_text().splitlines():
        if line.endswith(f"/{name}"):
            return ctypes.CDLL(line.split()[-1])        # CDLL: every call releases the GIL
    raise OSError(f"{name} is not loaded in this process")


class ReceivePath:
    """``subs``' messages handed to a function in the DDS receive thread (:meth:`deliver`).
    Building it probes: librcl's setter and take are found, a take is done and a callback set
    and unset on every subscription (an RMW without the feature answers RMW_RET_UNSUPPORTED).
    Messages a probe take finds are kept and handed out first."""

    def __init__(self, subs: Sequence[Subscription]) -> None:
        self._pointers = [int(s.handle.pointer) for s in subs]
        rcl, rcutils = loaded("librcl.so"), loaded("librcutils.so")
        setter = rcl.rcl_subscription_set_on_new_message_callback
        setter.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        setter.restype = ctypes.c_int
        self._setter = setter
        take = rcl.rcl_take_serialized_message
        take.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        take.restype = ctypes.c_int
        self._take = take
        default = rcutils.rcutils_get_default_allocator
        default.restype = _Allocator
        init = rcutils.rcutils_uint8_array_init
        init.argtypes = [ctypes.POINTER(_Bytes), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        init.restype = ctypes.c_int
        allocator = default()
        # One buffer per subscription, reused (a take allocates only the bytes it returns), kept
        # for the process's life: a subscription's is 4 KiB.
        self._buffers: list[_Bytes] = []
        for _ in subs:
            buf = _Bytes()
            if init(ctypes.byref(buf), BUFFER, ctypes.byref(allocator)) != 0:
                raise MemoryError("rcutils_uint8_array_init failed")
            self._buffers.append(buf)
        self._refs = [ctypes.byref(b) for b in self._buffers]
        self._info = ctypes.create_string_buffer(MESSAGE_INFO_SIZE)
        self._event = threading.Event()
        self._callback: Any = None          # the ctypes callback while set (C holds a raw pointer)
        self.early: list[deque[bytes]] = [deque() for _ in subs]
        probe = _EVENT_CALLBACK(lambda _user, _n: None)
        for p in self._pointers:
            self._set(p, probe)
            self._set(p, None)
        for i, early in enumerate(self.early):      # last: a failed probe must lose nothing
            while (b := self._take_raw(i)) is not None:
                early.append(b)

    def _set(self, pointer: int, callback: Any) -> None:
        fn = None if callback is None else ctypes.cast(callback, ctypes.c_void_p)
        if (rc := self._setter(pointer, fn, None)) != RET_OK:
            raise RuntimeError(f"rcl_subscription_set_on_new_message_callback returned {rc}")

    def _take_raw(self, i: int) -> bytes | None:
        rc = self._take(self._pointers[i], self._refs[i], self._info, None)
        if rc == RET_TAKE_FAILED:
            return None
        if rc != RET_OK:
            raise RuntimeError(f"rcl_take_serialized_message returned {rc}")
        b = self._buffers[i]
        return ctypes.string_at(b.buffer, b.buffer_length)

    # --- the interface of nodes/hot.py's paths --------------------------------------------
    def wait(self, timeout_ns: int) -> None:
        self._event.wait(None if timeout_ns < 0 else timeout_ns * 1e-9)
        self._event.clear()     # before the waiter looks: a wake() from now on is not lost

    def take(self, i: int) -> bytes | None:
        early = self.early[i]
        return early.popleft() if early else self._take_raw(i)

    def wake(self) -> None:
        self._event.set()

    # --- delivery -------------------------------------------------------------------------
    def deliver(self, fn: Callable[[], None]) -> None:
        """From now on, ``fn()`` runs (holding the GIL) in the DDS thread whenever a message
        arrives on any of the subscriptions; it takes them itself. The waiter is woken for what
        arrived before. ``fn`` must not raise (what it raises is printed and dropped: there is
        no caller to hand it to)."""
        self.stop_delivery()
        dds: set[int] = set()           # the threads Python did not start that called in
        python: set[int] = set()

        def trampoline(_user: int | None, _n: int) -> None:
            ident = threading.get_ident()
            if ident not in dds:
                if ident in python or any(t.ident == ident for t in threading.enumerate()):
                    python.add(ident)   # the setter's own call: messages already waiting
                    self.wake()
                    return
                dds.add(ident)
                ctypes.pythonapi.PyGILState_Ensure()   # never released: the state is kept
            try:
                fn()
            except BaseException as e:  # noqa: BLE001 - it must not unwind into Fast DDS
                print(f"DDS-thread delivery: {type(e).__name__}: {e}", file=sys.stderr, flush=True)

        self._callback = _EVENT_CALLBACK(trampoline)
        for p in self._pointers:
            self._set(p, self._callback)
        self.wake()

    def stop_delivery(self) -> None:
        """No more calls from the DDS thread once this returns (rmw sets and calls the callback
        under one mutex; the ctypes call releases the GIL, so a call under way can finish)."""
        if self._callback is None:
            return
        for p in self._pointers:
            self._set(p, None)
        self._callback = None
