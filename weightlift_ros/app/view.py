"""``weightlift view [BAG ...]``: the live view for Foxglove (:mod:`weightlift_ros.rosio.foxglove_scene`)
on ws://127.0.0.1:PORT - of trial bags played back (no ROS needed), or without a bag of the graph
running in this ROS domain (the ``view`` node, :mod:`weightlift_ros.nodes.view`). Ends on Ctrl-C
(exit code 0: that is how a viewer is closed)."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
from typing import Any

from weightlift_ros.app.args import float_arg, int_arg
from weightlift_ros.model.config import load_parameters
from weightlift_ros.model.units import VIEW_PORT_RANGE, VIEW_RATE_RANGE

SPEED_RANGE = (0.01, 1000.0)
SUBSCRIBE_GRACE = 0.5   # s from a client's first subscription to the start of playback
NODE = "view"       # its section in config/nodes.yaml (nodes/view.py's node name)
NODE_MODULE = "weightlift_ros.nodes.view"


def cmd_view(args: argparse.Namespace) -> int:
    given = {k: v for k, v in (("port", args.port), ("rate_hz", args.rate), ("arm_file", args.arm),
                               ("arena_file", args.arena)) if v is not None}
    if not args.bags:
        # the node in a process of its own, as `weightlift graph` starts its nodes (app/ does not
        # import nodes/), and like them on this machine only
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        node = subprocess.Popen([sys.executable, "-m", NODE_MODULE, "--ros-args",
                              *(a for k, v in given.items() for a in ("-p", f"{k}:={v}"))], env=env)
        try:
            return node.wait()
        except KeyboardInterrupt:       # Ctrl-C reached the node too; let it close its server
            return node.wait()
    from weightlift_ros.model.world import World
    from weightlift_ros.rosio import foxglove_scene as fs
    from weightlift_ros.rosio.bag_reader import Bag

    for b in args.bags:         # a bad path is refused now, not when a viewer connects
        Bag.open(b)
    p = {**load_parameters("nodes.yaml", NODE), **given}
    world = World.load(p["arm_file"], p["arena_file"])
    stop = threading.Event()
    old = signal.signal(signal.SIGINT, lambda *_: stop.set())
    old_term = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        try:
            view = fs.View(world, int(p["port"]), float(p["rate_hz"]))
        except RuntimeError as e:      # the port is taken
            raise ValueError(f"--port: {e}") from None
        try:
            print(f"view: serving {view.url} (open Foxglove, connect to "
                  f"ws://localhost:{view.port}); playing when a client subscribes", flush=True)
            print(f"view: {fs.layout_hint()}", flush=True)
            while not stop.is_set() and not view.subscribed.wait(0.1):
                pass
            # a viewer subscribes its panels' topics one after the other: let them all in
            stop.wait(SUBSCRIBE_GRACE)
            while not stop.is_set():
                sent = fs.play_bags(view, args.bags, args.speed, stop)
                print(f"view: sent {sent} samples", flush=True)
                if not args.loop:
                    break
            stop.wait()     # keep serving the last picture until Ctrl-C
        finally:
            view.close()
    finally:
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("view", help="serve the arm, joint states and trial records to Foxglove "
                                    "(ws://localhost:8765): of bags, or of the running graph")
    p.add_argument("bags", nargs="*", metavar="BAG",
                   help="trial bags to play (default: the live graph in this ROS domain)")
    p.add_argument("--port", type=int_arg("--port", *VIEW_PORT_RANGE), default=None,
                   help="WebSocket port on 127.0.0.1 (default: config/nodes.yaml's, 8765, "
                        "Foxglove's; 0: any free port)")
    p.add_argument("--rate", type=float_arg("--rate", *VIEW_RATE_RANGE), default=None,
                   help="joint states and scene updates per second of sample time (default: "
                        "config/nodes.yaml's, 50)")
    p.add_argument("--speed", type=float_arg("--speed", *SPEED_RANGE), default=1.0,
                   help="bag playback speed, times the recorded pace (default 1)")
    p.add_argument("--loop", action="store_true", help="play the bags again and again")
    p.add_argument("--arm", default=None, help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--arena", default=None,
                   help="arena parameter file (default: config/arena.yaml)")
    p.set_defaults(func=cmd_view)
