"""``weightlift graph``: the three-node graph - ``simulator``, ``controller`` and ``learner`` as
separate processes, each with ``--ros-args --params-file`` - run through a learning session.

It shows the nodes' output and a progress line, stops every process cleanly on Ctrl-C (SIGINT to
each process group, a grace period, then SIGKILL), leaves the bags, prints what was learned and
then checks a few bags with the ``weightlift evaluate`` judgement. Running it again with the same
``--out`` and ``--run`` resumes the run where it stopped.

ROS traffic stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). One graph per
domain and namespace: the domain is ``$ROS_DOMAIN_ID`` if set - refused if a node of the graph
already runs there in the namespace - else the first domain from one derived from the process id
on where no node at all is seen. ``--namespace NAME`` moves every node, topic and service below
``/NAME`` (docs/interfaces.md).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from weightlift_ros.app.args import fail, float_arg, int_arg, noise_arg
from weightlift_ros.app.graph_domain import domain_for, ros_env
from weightlift_ros.app.graph_ending import INTERRUPTED, NODE_DIED, TIMEOUT, ending, error_line
from weightlift_ros.app.graph_nodes import DRIVERS, NODES, Graph, node_argv
from weightlift_ros.app.graph_params import namespaced_file, overrides_file
from weightlift_ros.app.graph_report import (
    RUN_RANGE,
    check_bags,
    check_line,
    last_line,
    learned,
    pick_run,
    placements,
    progress_line,
    skipped_line,
)
from weightlift_ros.model.config import load_parameters, resolve
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.records import RunFolder, check_writable, output_error

DEFAULT_SCHEDULE = "learning_short.yaml"


def config_for(mode: str) -> str:
    return f"graph_{mode}.yaml"


@dataclass
class NodeSettings:
    """What this command sets on the nodes beyond their parameter files."""
    drivers: list[str]                  # what drives the arm: the simulator (and --bare's adapter)
    bare_mode: str
    sim_params: dict[str, Any]
    learner_params: dict[str, Any]


@dataclass
class Session:
    """The nodes' session: why it was stopped early (the first reason counts), which node died
    and how, the nodes' exit codes."""
    t0: float = field(default_factory=time.monotonic)
    stopped: list[str] = field(default_factory=list)
    stopping: threading.Event = field(default_factory=threading.Event)
    died: str = ""
    codes: dict[str, int] = field(default_factory=dict)
    wall: float = 0.0

    def stop_for(self, reason: str) -> None:
        self.stopped.append(reason)
        self.stopping.set()


def cmd_graph(args: argparse.Namespace) -> int:
    # Every refusal that needs no ROS comes first: a bad --out or --schedule costs no domain probe.
    config, schedule = parameter_files(args)
    if not writable(args.out, make=False):
        return ExitCode.OUTPUT
    folder, skipped = choose_run(args, schedule)
    env = ros_env()
    env["ROS_DOMAIN_ID"] = str(domain_for(env, args.namespace))  # before anything is made
    if not writable(args.out, make=True):
        return ExitCode.OUTPUT
    graph = Graph(env, quiet=args.quiet)
    if skipped:
        graph.say(skipped_line(Path(args.out), skipped, folder))
    settings = node_settings(args, config)
    with tempfile.TemporaryDirectory(prefix="weightlift_graph_") as tmp:
        session = run_session(graph, args, settings, config, schedule, folder, Path(tmp))
    return report(graph, args, folder, session)


def writable(out: str, make: bool) -> bool:
    """Whether ``--out`` can be written (made if ``make``); if not, says why in one line."""
    try:
        check_writable(Path(out), make=make)
    except OSError as e:
        print(f"weightlift: error: --out: {output_error(e)}", file=sys.stderr)
        return False
    return True


def parameter_files(args: argparse.Namespace) -> tuple[Path, Path]:
    """The graph's parameter file and the learner's schedule file, refused (exit 2) before
    anything starts if they cannot be used."""
    try:
        return resolve(args.config or config_for(args.mode or "lockstep")), resolve(args.schedule)
    except ConfigError as e:
        fail(f"--config/--schedule: {e}")


def choose_run(args: argparse.Namespace, schedule: Path) -> tuple[RunFolder, list[int]]:
    """The run folder: ``--run``'s, or the first free one or one this run resumes, with the
    folders of other runs it passed over (to be said)."""
    out = Path(args.out)
    skipped: list[int] = []
    if args.run is None:
        try:
            args.run, skipped = pick_run(out, str(schedule), args.seed)
        except ConfigError as e:
            fail(str(e) if str(e).startswith("--run") else f"--schedule: {e}")
    return RunFolder(out, args.run), skipped


def node_settings(args: argparse.Namespace, config: Path) -> NodeSettings:
    sim_params: dict[str, Any] = {}
    if args.mode is not None:
        sim_params["mode"] = args.mode
    learner_params: dict[str, Any] = {"output_dir": str(Path(args.out).resolve()), "run": args.run}
    if args.seed is not None:
        learner_params["seed"] = args.seed
    if args.noise is not None:
        learner_params.update(noise_q_std=float(args.noise[0]), noise_qd_std=float(args.noise[1]))
    if args.noise_seed is not None:
        learner_params["noise_seed"] = args.noise_seed
    if args.no_record:
        learner_params["record"] = False
    drivers = ["simulator"]
    bare_mode = "lockstep"
    if args.bare:
        try:
            bare_mode = str(args.mode or load_parameters(config, contract.DRIVER_NODE).get(
                contract.MODE, bare_mode))
        except ConfigError as e:
            fail(f"--config: {e}")
        drivers.append("driver_adapter")
        # the bare arm and its adapter in the config's mode (the adapter reads it as arm_simulator)
        sim_params.update({"mode": bare_mode, contract.BARE: True})
        learner_params.setdefault("service_timeout", 120.0)    # a reset homes the arm first
    return NodeSettings(drivers, bare_mode, sim_params, learner_params)


def run_session(graph: Graph, args: argparse.Namespace, settings: NodeSettings, config: Path,
                schedule: Path, folder: RunFolder, tmp: Path) -> Session:
    """Start the nodes, watch them until the learner ends or the run is stopped (Ctrl-C,
    SIGTERM, ``--timeout``, a node that died), then stop them all."""
    ns = args.namespace
    config = namespaced_file(config, ns, tmp / "files")
    schedule = namespaced_file(schedule, ns, tmp / "files")
    graph.say(f"graph: ROS_DOMAIN_ID={graph.env['ROS_DOMAIN_ID']} (localhost only), namespace "
              f"{ns}, driver {DRIVERS[args.driver]}, config {config}, schedule {schedule}, "
              f"output {folder.path}")
    session = Session()

    def on_signal(_signum: int, _frame: object) -> None:
        session.stop_for(INTERRUPTED)

    old = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    session.t0 = time.monotonic()
    try:
        start_nodes(graph, args, settings, config, schedule, tmp)
        watch(graph, args, settings, folder, session)
        if session.stopping.is_set():
            graph.say("graph: stopping the nodes")
        # The learner first (it ends its trial and stops the controller), then the rest.
        session.codes = graph.stop(["learner"])
        session.codes.update(graph.stop(["controller", *reversed(settings.drivers)]))
    finally:
        graph.stop()
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    session.wall = time.monotonic() - session.t0
    return session


def start_nodes(graph: Graph, args: argparse.Namespace, settings: NodeSettings, config: Path,
                schedule: Path, tmp: Path) -> None:
    ns = args.namespace

    def own(name: str, params: dict[str, Any], node: str | None = None) -> Path | None:
        """The file of this command's settings for ``name`` (passed last, so that it wins)."""
        return overrides_file(tmp, name, node or NODES[name][1], params, ns)

    if args.bare:
        # The bare arm under its own name; the adapter is the driver the others talk to.
        graph.start("simulator", [*node_argv(DRIVERS[args.driver], [own(
            "simulator", settings.sim_params, contract.BARE_ARM_NODE)], ns),
            "-r", f"__node:={contract.BARE_ARM_NODE}"])
        graph.start("driver_adapter", node_argv("driver_adapter", [config, own(
            "driver_adapter", {"mode": settings.bare_mode,
                               contract.OPERATOR_NODE: contract.BARE_ARM_NODE})], ns))
    else:
        graph.start("simulator", node_argv(DRIVERS[args.driver], [
            config, own("simulator", settings.sim_params)], ns))
    graph.start("controller", node_argv("controller", [config], ns))
    graph.start("learner", node_argv("learner", [
        config, schedule, own("learner", settings.learner_params)], ns))
    if args.view:
        graph.start("view", node_argv("view", [own(
            "view", {} if args.view_port is None else {"port": args.view_port})], ns))
        port = (args.view_port if args.view_port is not None
                else load_parameters("nodes.yaml", "view")["port"])
        graph.say(f"graph: live view: open Foxglove, connect to ws://localhost:{port}")


def watch(graph: Graph, args: argparse.Namespace, settings: NodeSettings, folder: RunFolder,
          session: Session) -> None:
    """Until the learner ends or the session is stopped: a driver or the controller that died
    stops it, so does ``--timeout``; a progress line every ``--progress`` s."""
    next_progress = time.monotonic() + args.progress
    while graph.alive("learner") and not session.stopping.is_set():
        for name in (*settings.drivers, "controller"):
            if not graph.alive(name) and not session.stopped:
                session.died = f"the {name} died ({graph.children[name].status()})"
                graph.say(f"graph: {session.died}")
                session.stop_for(NODE_DIED)
        if args.timeout and time.monotonic() - session.t0 > args.timeout:
            graph.say(f"graph: --timeout {args.timeout:g} s reached")
            session.stop_for(TIMEOUT)
        if time.monotonic() >= next_progress:
            line = progress_line(folder, session.t0)
            if line:
                graph.say(line)
            next_progress = time.monotonic() + args.progress
        time.sleep(0.1)


def report(graph: Graph, args: argparse.Namespace, folder: RunFolder, session: Session) -> int:
    """What was learned, the bag checks, the last line, the figures, ``--json``; the exit code."""
    info = learned(folder)
    info.update(wall_time=session.wall, exit_codes=session.codes,
                interrupted=session.stopping.is_set(),
                ros_domain_id=int(graph.env["ROS_DOMAIN_ID"]), namespace=args.namespace)
    checks = check_bags(folder, args.arm, args.check)
    learner_lines = graph.children["learner"].lines if "learner" in graph.children else []
    if "driver_adapter" in graph.children:
        info["operator_placements"] = placements(graph.children["driver_adapter"].lines)
    word, code = ending(session.stopped[0] if session.stopped else None,
                        session.codes.get("learner"), info["finished"],
                        any(c["agrees"] is False for c in checks), session.died,
                        error_line(learner_lines))
    graph.say(last_line(word, session.wall, info))
    if info.get("operator_placements"):
        graph.say(f"graph: the operator's stand-in put the arm back at the start "
                  f"{info['operator_placements']} times, where homing could not (a real arm: "
                  f"a person; docs/real_arm.md)")
    for c in checks:
        graph.say(check_line(c))
    info["checks"] = [{k: c.get(k) for k in ("bag", "outcome", "cost", "agrees")} for c in checks]
    info["exit_code"] = int(code)
    if not args.no_plots:
        from weightlift_ros.experiments.run_plots import announce  # a plotting error only warns

        announce(folder.path, sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(info))
    return code


def namespace_arg(text: str) -> str:
    try:
        return contract.namespace(text)
    except ContractError as e:
        raise argparse.ArgumentTypeError(f"--{e}") from None


def register(sub: Any) -> None:
    from weightlift_ros.model.units import SEED_RANGE, VIEW_PORT_RANGE

    p = sub.add_parser("graph", help="run the simulator, controller and learner nodes as a graph")
    p.add_argument("--config", default=None,
                   help="graph parameter file (default: graph_<mode>.yaml, i.e. graph_lockstep.yaml)")
    p.add_argument("--schedule", default=DEFAULT_SCHEDULE,
                   help=f"learner schedule parameter file (default: {DEFAULT_SCHEDULE}; the paper's: "
                        f"learning.yaml)")
    p.add_argument("--mode", choices=contract.MODES, default=None,
                   help="simulator mode (overrides the config's; picks graph_<mode>.yaml without --config)")
    p.add_argument("--namespace", type=namespace_arg, default=contract.ROOT, metavar="NAME",
                   help="ROS namespace of the whole graph (nodes, topics, services: /NAME/...); "
                        "two graphs share a ROS domain under two namespaces (default: none)")
    p.add_argument("--bare", action="store_true",
                   help="the driver (--driver) as a bare ros2_control arm (node bare_arm) made "
                        "whole by driver_adapter, which homes it on each reset")
    p.add_argument("--driver", choices=list(DRIVERS), default="core",
                   help="the arm driver: core (the simulator) or mujoco (mujoco_driver, the same "
                        "node on MuJoCo's physics); default core")
    p.add_argument("--out", default="bags", help="output folder (default: bags)")
    p.add_argument("--run", type=int_arg("--run", *RUN_RANGE), default=None,
                   help="run index in [0, 999]: the run folder OUT/run_NNN (default: the first "
                        "that is free or holds this schedule's and seed's run, which resumes)")
    p.add_argument("--seed", type=int_arg("--seed", *SEED_RANGE), default=None,
                   help="seed of the search (default: the schedule file's seed)")
    p.add_argument("--noise", type=noise_arg, default=None, metavar="Q_STD[,QD_STD]",
                   help="sensor noise std on measured q (rad) and qd (rad/s), set on the driver")
    p.add_argument("--noise-seed", type=int_arg("--noise-seed", *SEED_RANGE), default=None,
                   help="trial k's driver noise seed is this + k (default: config/nodes.yaml's)")
    p.add_argument("--no-record", action="store_true", help="write no bags")
    p.add_argument("--arm", default="arm.yaml", help="arm/task file for the bag checks")
    p.add_argument("--check", type=int_arg("--check", 0, 1000), default=3,
                   help="bags to check with `weightlift evaluate` afterwards (default 3)")
    p.add_argument("--no-plots", action="store_true",
                   help="draw no figures at the end (weightlift plot draws them later)")
    p.add_argument("--progress", type=float_arg("--progress", 0.1, 3600.0), default=10.0,
                   help="s between progress lines")
    p.add_argument("--timeout", type=float_arg("--timeout", 0.0, 1e6), default=0.0,
                   help="stop after this many s (0: never)")
    p.add_argument("--view", action="store_true",
                   help="also start the live view for Foxglove (weightlift view) on 127.0.0.1")
    p.add_argument("--view-port", type=int_arg("--view-port", *VIEW_PORT_RANGE), default=None,
                   help="its WebSocket port (default: config/nodes.yaml's, 8765)")
    p.add_argument("--quiet", action="store_true", help="do not show the nodes' output")
    p.add_argument("--json", action="store_true", help="print the result as JSON at the end")
    p.set_defaults(func=cmd_graph)
