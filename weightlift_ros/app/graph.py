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
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from weightlift_ros.app.args import fail, float_arg, int_arg, noise_arg
from weightlift_ros.model.config import load_parameters, resolve
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError
from weightlift_ros.run.records import RunFolder, check_writable, output_error

MODES = ("lockstep", "realtime")
RUN_RANGE = (0, 999)
DEFAULT_SCHEDULE = "learning_short.yaml"
# node executable -> (module with main(), ROS node name)
NODES = {exe: (f"weightlift_ros.nodes.{exe}", contract.EXECUTABLES[exe])
         for exe in ("simulator", "mujoco_driver", "controller", "learner", "driver_adapter")}
NODES["view"] = ("weightlift_ros.nodes.view", "view")      # with --view: Foxglove's live view
# --driver: the executable that drives the arm (the core's physics, or MuJoCo's)
DRIVERS = {"core": "simulator", "mujoco": "mujoco_driver"}
GRACE = 10.0        # s between SIGINT and SIGKILL
PROBE_MODULE = "weightlift_ros.nodes.presence"
PROBE_DOMAINS = 5   # domains looked at together when picking one
PROBE_WAIT = 2.0    # s of discovery per look, longer while the node list still grows
# FastDDS maps domain d to UDP ports 7400 + 250 d + ...: 232 is the highest that fits
DOMAIN_RANGE = (0, 232)


def config_for(mode: str) -> str:
    return f"graph_{mode}.yaml"


def ros_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The nodes' environment; ``ROS_DOMAIN_ID`` as given (empty: not yet chosen)."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def seen_nodes(env: Mapping[str, str], domains: Sequence[int]) -> dict[int, list[tuple[str, str]]]:
    """(namespace, name) of the nodes seen in each domain, by the presence probe (a process of
    the node layer: this one has no rclpy)."""
    r = subprocess.run([sys.executable, "-m", PROBE_MODULE, *map(str, domains),
                        "--wait", str(PROBE_WAIT)], env=dict(env), capture_output=True,
                       text=True, timeout=60)
    if r.returncode != 0:
        fail(f"could not look at ROS domains {list(domains)}: {r.stderr.strip()[-300:]}")
    return {int(d): [(s, n) for s, n in v] for d, v in json.loads(r.stdout).items()}


def domain_for(env: Mapping[str, str], ns: str) -> int:
    """The domain to run in: ``ROS_DOMAIN_ID`` if given and no node of the graph runs there in
    ``ns``; else the first of ``10 + pid % 90`` on where no node at all is seen."""
    given = env.get("ROS_DOMAIN_ID", "")
    if given:
        try:
            d = int(given)
        except ValueError:
            fail(f"ROS_DOMAIN_ID: {given!r} is not an integer in [{DOMAIN_RANGE[0]}, "
                 f"{DOMAIN_RANGE[1]}]")
        if not DOMAIN_RANGE[0] <= d <= DOMAIN_RANGE[1]:
            fail(f"ROS_DOMAIN_ID: {d} is outside [{DOMAIN_RANGE[0]}, {DOMAIN_RANGE[1]}]")
        ours = [f"{s.rstrip('/')}/{n}" for s, n in seen_nodes(env, [d])[d]
                if s == ns and n in NODE_NAMES]
        if ours:
            fail(f"ROS_DOMAIN_ID={d}, namespace {ns} already has {', '.join(ours)} (another "
                 f"graph): pick another domain (ROS_DOMAIN_ID=N, or unset it to pick a free one) "
                 f"or another --namespace")
        return d
    start = 10 + os.getpid() % 90
    for first in range(start, DOMAIN_RANGE[1] - PROBE_DOMAINS, PROBE_DOMAINS):
        seen = seen_nodes(env, range(first, first + PROBE_DOMAINS))
        free = [d for d in sorted(seen) if not seen[d]]
        if free:
            return free[0]
    fail(f"no free ROS domain in [{start}, {DOMAIN_RANGE[1]}]: set ROS_DOMAIN_ID and --namespace")


def namespaced_file(src: Path, ns: str, folder: Path) -> Path:
    """``src`` with its node sections named for namespace ``ns`` (``/arm1/learner``): a section
    named ``learner`` applies to ``/learner`` only, not to ``/arm1/learner``. ``/**`` stays."""
    if ns == contract.ROOT:
        return src
    doc = yaml.safe_load(src.read_text()) or {}
    if not isinstance(doc, dict):
        fail(f"{src}: not a ROS parameter file (top level must be a map)")
    out = {k if k.startswith("/**") else contract.full_node_name(k.strip("/"), ns): v
           for k, v in doc.items()}
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"{len(list(folder.iterdir())):02d}_{src.name}"
    f.write_text(yaml.safe_dump(out, sort_keys=False))
    return f


def overrides_file(folder: Path, name: str, params: dict[str, Any],
                   ns: str = contract.ROOT, node: str | None = None) -> Path | None:
    """A parameter file with this command's settings for node ``name``, passed last: a ``-p``
    override counts as ``/**`` and loses against a node's own section in a params file, a later
    params file wins."""
    if not params:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"{name}.yaml"
    f.write_text(yaml.safe_dump({contract.full_node_name(node or NODES[name][1], ns):
                                 {"ros__parameters": params}}, sort_keys=False))
    return f


def node_argv(name: str, params_files: Sequence[Path | None], ns: str = contract.ROOT
              ) -> list[str]:
    module = NODES[name][0]
    argv = [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())",
            "--ros-args"]
    if ns != contract.ROOT:
        argv += ["-r", f"__ns:={ns}"]
    for f in params_files:
        if f is not None:
            argv += ["--params-file", str(f)]
    return argv


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    pump: threading.Thread | None = None
    lines: list[str] = field(default_factory=list)


class Graph:
    """The node processes, their output on ``out`` (each line prefixed by the node's name)."""

    def __init__(self, env: dict[str, str], out: IO[str] = sys.stdout, quiet: bool = False) -> None:
        self.env = env
        self.out = out
        self.quiet = quiet
        self.procs: dict[str, Proc] = {}
        self._lock = threading.Lock()

    def start(self, name: str, argv: list[str]) -> Proc:
        p = subprocess.Popen(argv, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        proc = Proc(name, p)
        self.say(f"graph: started {name} (pid={p.pid})")
        proc.pump = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        proc.pump.start()
        self.procs[name] = proc
        return proc

    def _pump(self, proc: Proc) -> None:
        assert proc.popen.stdout is not None
        for raw in proc.popen.stdout:
            line = raw.decode(errors="replace").rstrip()
            proc.lines.append(line)
            if not self.quiet:
                self.say(f"[{proc.name}] {line}")

    def say(self, text: str) -> None:
        with self._lock:
            print(text, file=self.out, flush=True)

    def alive(self, name: str) -> bool:
        return self.procs[name].popen.poll() is None

    def stop(self, names: Sequence[str] | None = None, grace: float = GRACE) -> dict[str, int]:
        """SIGINT to each process group, wait up to ``grace`` s, then SIGKILL what is left."""
        procs = [self.procs[n] for n in (names or list(self.procs)) if n in self.procs]
        for p in procs:
            if p.popen.poll() is None:
                try:
                    os.killpg(p.popen.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        codes = {}
        for p in procs:
            try:
                codes[p.name] = p.popen.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"graph: {p.name} did not stop within {grace:g} s; killing it")
                try:
                    os.killpg(p.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                codes[p.name] = p.popen.wait()
            if p.pump is not None:
                p.pump.join(timeout=2.0)
        return codes


# Why a graph run ended early, and the exit code of each way it can end (docs/running.md).
INTERRUPTED, TIMEOUT, NODE_DIED = "interrupted", "timeout", "node died"
EXIT_DONE, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_NODE_DIED, EXIT_OUTPUT = 0, 1, 2, 3, 4
EXIT_TIMEOUT, EXIT_INTERRUPTED = 124, 130


def exit_status(code: int) -> str:
    """A process's exit code in words: ``exit code 1`` or ``killed by SIGKILL``."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"
LEARNER_NODE_VANISHED = 3      # the learner's code for a driver or controller that vanished
LEARNER_NOT_ALONE = 5          # ... for another graph in its domain and namespace
NODE_NAMES = tuple(contract.EXECUTABLES[exe] for exe in ("simulator", "controller", "learner"))


def ending(stopped: str | None, learner_code: int | None, finished: bool,
           disagrees: bool, died: str = "", why: str = "") -> tuple[str, int]:
    """The last line's first words and the exit code: ``done`` (0) only for a schedule that ended
    with every checked bag agreeing; Ctrl-C 130, ``--timeout`` 124, a node that died 3 (``died``
    says which and how: ``the simulator died (killed by SIGKILL)``), the learner refusing its
    input 2, its output unwritable (disk full) 4, a failed learner, a disagreeing bag or an
    unfinished schedule 1. ``why``: the learner's own error line, appended to a failure."""
    because = f": {why}" if why else ""
    if stopped == INTERRUPTED:
        return "interrupted", EXIT_INTERRUPTED
    if stopped == TIMEOUT:
        return "stopped at --timeout", EXIT_TIMEOUT
    if stopped == NODE_DIED:
        return f"stopped: {died or 'a node died'}", EXIT_NODE_DIED
    if learner_code is not None and learner_code < 0:
        return f"stopped: the learner died ({exit_status(learner_code)})", EXIT_NODE_DIED
    if learner_code == EXIT_BAD_INPUT:
        return f"the learner refused its input{because}", EXIT_BAD_INPUT
    if learner_code == EXIT_OUTPUT:
        return f"the learner could not write its output{because}", EXIT_OUTPUT
    if learner_code == LEARNER_NODE_VANISHED:
        return f"stopped: a node vanished{because}", EXIT_NODE_DIED
    if learner_code == LEARNER_NOT_ALONE:
        return f"the learner found another graph here{because}", EXIT_BAD_INPUT
    if learner_code:
        return f"the learner failed ({exit_status(learner_code)}){because}", EXIT_FAILED
    if disagrees:
        return "done, but a bag DISAGREES with the live run", EXIT_FAILED
    if not finished:
        return "stopped before the schedule ended", EXIT_FAILED
    return "done", EXIT_DONE


def error_line(lines: Sequence[str]) -> str:
    """The learner's last error line (its own ``learner: error:`` or a ROS ``[ERROR]`` log), its
    cause only; empty if it printed none."""
    for line in reversed(lines):
        if line.startswith("learner: error: "):
            return line.removeprefix("learner: error: ")
        if "[ERROR]" in line:
            return line.rsplit("]: ", 1)[-1]
    return ""


def pick_run(out: Path, schedule_file: str, seed: int | None) -> tuple[int, list[int]]:
    """The run index when ``--run`` is not given, and the indices it passed over: the first
    OUT/run_NNN that is free or holds a run of this schedule and seed (which the learner then
    resumes). A folder of another schedule or seed would be refused by the learner, so the
    README's short and full rows can run one after the other into the same ``--out``."""
    from weightlift_ros.search.schedule import ShapingSchedule, schedule_file_parameters

    wanted = json.loads(json.dumps(ShapingSchedule.load(schedule_file).as_dict()))
    if seed is None:
        seed = int(schedule_file_parameters(schedule_file)["seed"])
    skipped: list[int] = []
    for run in range(RUN_RANGE[1] + 1):
        saved = RunFolder(out, run).saved_config()
        if saved is None or (saved.get("schedule") == wanted and saved.get("seed") == seed):
            return run, skipped
        skipped.append(run)
    raise ConfigError(f"--run: every run folder {out}/run_000 ... run_{RUN_RANGE[1]:03d} holds "
                      f"another run; choose another --out")


def progress_line(folder: RunFolder, t0: float) -> str | None:
    recs = folder.records()
    if not recs:
        return None
    last = recs[-1]
    lifted = [r.payload for r in recs if r.outcome == "goal"]
    dt = time.monotonic() - t0
    return (f"graph: {len(recs)} trials, payload {last.payload:.2f} kg ({last.phase}), "
            f"best cost {last.best_cost:.2f} Nm*s, heaviest lift {max(lifted):.2f} kg, "
            if lifted else
            f"graph: {len(recs)} trials, payload {last.payload:.2f} kg ({last.phase}), "
            f"no lift yet, ") + f"{dt:.0f} s"


def learned(folder: RunFolder) -> dict[str, Any]:
    """What the run learned, from its records (and its summary when it finished)."""
    recs = folder.records()
    summary_file = folder.path / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else None
    lifted = [r for r in recs if r.outcome == "goal"]
    max_payload = max((r.payload for r in lifted), default=None)
    best = min((r.cost for r in lifted if r.payload == max_payload), default=None)
    return {"trials": len(recs), "max_payload": max_payload, "best_cost_at_max_payload": best,
            "finished": summary is not None,
            "end_reason": summary.get("end_reason") if summary else None,
            "bags": str(folder.path / "bags"), "run_folder": str(folder.path)}


def check_bags(folder: RunFolder, arm: str, count: int) -> list[dict[str, Any]]:
    """``weightlift evaluate`` on ``count`` bags spread over the run (first, last, between)."""
    from weightlift_ros.app.bagtools import evaluate
    from weightlift_ros.model.world import World

    recs = folder.records()
    have = [r.trial for r in recs if (folder.bag_path(r.trial) / "metadata.yaml").exists()]
    if not have or count <= 0:
        return []
    picks = sorted({have[round(i * (len(have) - 1) / max(1, count - 1))] for i in range(count)})
    task = World.load(arm).task
    return [evaluate(folder.bag_path(t), task) for t in picks]


def cmd_graph(args: argparse.Namespace) -> int:

    mode = args.mode
    if args.bare and args.driver != "core":
        fail("--bare: the core driver only (the adapter's homing move goes straight to the start "
             "posture, and on MuJoCo's arm the obstacles stop it; docs/interfaces.md, \"A bare "
             "arm and its adapter\")")
    try:
        config = resolve(args.config or config_for(mode or "lockstep"))
        schedule = resolve(args.schedule)
    except ConfigError as e:
        fail(f"--config/--schedule: {e}")
    out = Path(args.out)
    ns = args.namespace
    env = ros_env()
    env["ROS_DOMAIN_ID"] = str(domain_for(env, ns))     # before anything is made or started
    try:
        check_writable(out)
    except OSError as e:
        print(f"weightlift: error: --out: {output_error(e)}", file=sys.stderr)
        return EXIT_OUTPUT
    skipped: list[int] = []
    if args.run is None:
        try:
            args.run, skipped = pick_run(out, str(schedule), args.seed)
        except ConfigError as e:
            fail(str(e) if str(e).startswith("--run") else f"--schedule: {e}")
    graph = Graph(env, quiet=args.quiet)
    folder = RunFolder(out, args.run)
    if skipped:
        graph.say(f"graph: {', '.join(str(RunFolder(out, r).path) for r in skipped)} "
                  f"{'holds a run' if len(skipped) == 1 else 'hold runs'} of another schedule or "
                  f"seed; this run is {folder.path} (--run N picks a folder)")
    sim_params: dict[str, Any] = {}
    if mode is not None:
        sim_params["mode"] = mode
    learner_params: dict[str, Any] = {"output_dir": str(out.resolve()), "run": args.run}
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
            bare_mode = str(mode or load_parameters(config, contract.DRIVER_NODE).get(
                contract.MODE, bare_mode))
        except ConfigError as e:
            fail(f"--config: {e}")
        drivers.append("driver_adapter")
        # the bare arm and its adapter in the config's mode (the adapter reads it as arm_simulator)
        sim_params.update({"mode": bare_mode, contract.BARE: True})
        learner_params.setdefault("service_timeout", 120.0)    # a reset homes the arm first
    tmp = tempfile.TemporaryDirectory(prefix="weightlift_graph_")
    overrides = Path(tmp.name)
    config = namespaced_file(config, ns, overrides / "files")
    schedule = namespaced_file(schedule, ns, overrides / "files")
    graph.say(f"graph: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} (localhost only), namespace {ns}, "
              f"driver {DRIVERS[args.driver]}, config {config}, schedule {schedule}, "
              f"output {folder.path}")
    interrupted = threading.Event()
    stopped: list[str] = []             # why the run was stopped early, the first reason
    died = ""                           # the node that died, and how

    def stop_for(reason: str) -> None:
        stopped.append(reason)
        interrupted.set()

    def on_sigint(_signum: int, _frame: object) -> None:
        stop_for(INTERRUPTED)

    old = signal.signal(signal.SIGINT, on_sigint)
    old_term = signal.signal(signal.SIGTERM, on_sigint)
    t0 = time.monotonic()
    codes: dict[str, int] = {}
    try:
        if args.bare:
            # The bare arm under its own name; the adapter is the driver the others talk to.
            graph.start("simulator", [*node_argv(DRIVERS[args.driver], [overrides_file(
                overrides, "simulator", sim_params, ns, contract.BARE_ARM_NODE)], ns),
                "-r", f"__node:={contract.BARE_ARM_NODE}"])
            graph.start("driver_adapter", node_argv("driver_adapter", [config, overrides_file(
                overrides, "driver_adapter", {"mode": bare_mode,
                                              "payload_node": contract.BARE_ARM_NODE}, ns)], ns))
        else:
            graph.start("simulator", node_argv(DRIVERS[args.driver], [
                config, overrides_file(overrides, "simulator", sim_params, ns)], ns))
        graph.start("controller", node_argv("controller", [config], ns))
        graph.start("learner", node_argv("learner", [
            config, schedule, overrides_file(overrides, "learner", learner_params, ns)], ns))
        if args.view:
            graph.start("view", node_argv("view", [overrides_file(
                overrides, "view", {} if args.view_port is None else {"port": args.view_port},
                ns)], ns))
            port = (args.view_port if args.view_port is not None
                    else load_parameters("nodes.yaml", "view")["port"])
            graph.say(f"graph: live view: open Foxglove, connect to ws://localhost:{port}")
        next_progress = time.monotonic() + args.progress
        while graph.alive("learner") and not interrupted.is_set():
            for name in (*drivers, "controller"):
                if not graph.alive(name) and not stopped:
                    died = f"the {name} died ({exit_status(graph.procs[name].popen.returncode)})"
                    graph.say(f"graph: {died}")
                    stop_for(NODE_DIED)
            if args.timeout and time.monotonic() - t0 > args.timeout:
                graph.say(f"graph: --timeout {args.timeout:g} s reached")
                stop_for(TIMEOUT)
            if time.monotonic() >= next_progress:
                line = progress_line(folder, t0)
                if line:
                    graph.say(line)
                next_progress = time.monotonic() + args.progress
            time.sleep(0.1)
        if interrupted.is_set():
            graph.say("graph: stopping the nodes")
        # The learner first (it ends its trial and stops the controller), then the rest.
        codes = graph.stop(["learner"])
        codes.update(graph.stop(["controller", *reversed(drivers)]))
    finally:
        graph.stop()
        tmp.cleanup()
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - t0
    info = learned(folder)
    info.update(wall_time=wall, exit_codes=codes, interrupted=interrupted.is_set(),
                ros_domain_id=int(env["ROS_DOMAIN_ID"]), namespace=ns)
    checks = check_bags(folder, args.arm, args.check)
    word, code = ending(stopped[0] if stopped else None, codes.get("learner"), info["finished"],
                        any(c["agrees"] is False for c in checks), died,
                        error_line(graph.procs["learner"].lines) if "learner" in graph.procs else "")
    mp = info["max_payload"]
    graph.say(f"graph: {word} after {wall:.1f} s: {info['trials']} trials, max payload "
              f"{'none' if mp is None else f'{mp:g} kg'}"
              + (f", best cost there {info['best_cost_at_max_payload']:.3f} Nm*s"
                 if info["best_cost_at_max_payload"] is not None else "")
              + (f" ({info['end_reason']})" if info["end_reason"] else "")
              + f"; bags in {info['bags']}")
    for c in checks:
        graph.say(f"graph: evaluate {c['bag']}: {c['outcome']}, cost {c['cost']:.9f} - "
                  + ("agrees with the live run" if c["agrees"] else
                     "no record to compare" if c["agrees"] is None else "DISAGREES with the live run"))
    info["checks"] = [{k: c.get(k) for k in ("bag", "outcome", "cost", "agrees")} for c in checks]
    info["exit_code"] = code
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
    p.add_argument("--mode", choices=MODES, default=None,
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
