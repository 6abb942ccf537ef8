"""The learner node (node ``learner``): the core's learning loop (:func:`weightlift_ros.run.learn.
learn_run`), each evaluation a real trial over the graph through nothing but the driver contract
(docs/interfaces.md):

1. set the driver's ``payload_mass`` and sensor noise, ``~/reset`` it (its answer names sample 0),
2. set the policy on the controller, start the recording, ``~/start_trial``,
3. judge live from ``/joint_states``, the driver's ``/diagnostics`` events and t = 0 from
   ``/motor_program/trial_start``, until decided,
4. ``~/stop``; the final judgement is the core's over exactly the recorded messages (the reading
   ``weightlift evaluate`` makes of the bag),
5. (the loop's ``on_trial``) write the trial's bag, publish ``/learner/trials``; the loop then
   appends the record to ``trials.jsonl``.

The initial motor program comes from the imitation trial (paper §3.2). With ``imitation: graph``
(the default) it is a trial over the graph like the others, at 0 kg and without sensor noise:
the controller's ``~/start_imitation`` switches on convergence and its ``~/stop`` answer names the
switching times t*_i; the trial is recorded to ``bags/imitation`` and summed up in
``imitation.json``. On a lockstep graph its times equal the in-process
:func:`weightlift_ros.engine.imitation.imitation_program` to the last digit; on a real arm they are
the arm's own. ``imitation: in_process`` computes them on the core model instead. A resumed run
takes the initial program from its ``config.json`` and does not repeat the demonstration.

Resume, progress and records are the learning loop's: the same ``output_dir`` and ``run`` replay
``trials.jsonl`` and continue at the first unfinished trial.

The learning loop runs in the main thread and waits on service futures; the executor spins in a
thread of its own, so no service call can deadlock it.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.model.config import nest
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.nodes import dds_profile, learner_params, presence, qos
from weightlift_ros.nodes.clients import Caller, ControllerClient, DriverClient
from weightlift_ros.nodes.defaults import graph_world
from weightlift_ros.nodes.errors import (
    CallError,
    GraphClash,
    Interrupted,
    LearnerError,
    NodeVanished,
    Unrepeatable,
)
from weightlift_ros.nodes.graph_trial import GraphTrial, GraphTrials
from weightlift_ros.nodes.recorder import Recorder, warm_up
from weightlift_ros.policy.imitation import imitation_switch_times, untimed_program
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import bag_writer, contract
from weightlift_ros.rosio.errors import BagError
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.learn import Progress, learn_run, run_config
from weightlift_ros.run.records import RunFolder, check_writable, is_output_error, output_error
from weightlift_ros.search.schedule import SCHEDULE_PARAMETERS, ShapingSchedule
from weightlift_ros.search.shaping import TrialRequest
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

IMITATION_MODES = ("graph", "in_process")


def trial_status(record: TrialRecord) -> DiagnosticStatus:
    """A trial's ``/learner/trials`` message: its record as key/values (docs/bags.md)."""
    return DiagnosticStatus(
        level=DiagnosticStatus.OK if record.success else DiagnosticStatus.WARN,
        name=record.status_name(), message=record.status_message(), hardware_id="",
        values=[KeyValue(key=k, value=v) for k, v in record.key_values().items()])


# --- the node ---------------------------------------------------------------------------------
class Learner(Node):
    def __init__(self, stop: threading.Event | None = None) -> None:
        self.joined = time.monotonic()      # when this process joined the domain
        super().__init__(contract.LEARNER_NODE)
        self.stop_event = stop or threading.Event()
        learner_params.declare(self)
        self.world = graph_world(self.p("arm_file"), self.p("arena_file"))
        self.schedule = ShapingSchedule.from_params(self._schedule_params())
        self.record = learner_params.record_topics(self.get_parameter("record").value)
        self.noise = SensorNoise(self.p("noise_q_std"), self.p("noise_qd_std"),
                                 self.p("noise_seed")).validate()
        self.folder = RunFolder(self.p("output_dir"), self.p("run"))
        if self.p("imitation") not in IMITATION_MODES:
            raise ConfigError(f"imitation: {self.p('imitation')!r} is not one of "
                              f"{', '.join(IMITATION_MODES)}")
        self.recorder = Recorder(self, self.record, self.world)
        self.trials_pub = self.create_publisher(DiagnosticStatus,
                                                contract.private(contract.TRIALS_TOPIC), qos.TRIALS_QOS)
        self.liveliness = presence.Liveliness(self)
        self.caller = Caller(self, self.p("service_timeout"), self.stop_event,
                             self.liveliness.vanished)
        self.driver = DriverClient(self, self.caller)
        self.controller = ControllerClient(self, self.caller)
        self.trials = GraphTrials(self.world, self.record, self.driver, self.controller,
                                  self.recorder, self.stop_event, self.p, self.get_logger())
        self.trials.clash = lambda: presence.lasting_clash(self)
        self.trials.vanished = self.liveliness.vanished
        self.trials.recover = self.recover
        self._imitation_pending = False
        self.last: GraphTrial | None = None

    @property
    def mode(self) -> str:
        return self.trials.mode

    # parameters
    def p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _schedule_params(self) -> dict[str, Any]:
        flat = {k: self.p(k) for k in SCHEDULE_PARAMETERS}
        flat["optimizer"] = self.p("optimizer")
        return nest(flat)

    def close(self) -> None:
        self.recorder.close()

    def trial_noise(self, trial: int) -> SensorNoise:
        return self.noise.of_trial(trial)

    # the graph
    def wait_for_graph(self, imitation: bool) -> None:
        """The driver's and controller's services (``~/start_imitation`` too if ``imitation``)
        and the streams' publishers."""
        within = self.p("startup_timeout")
        deadline = time.monotonic() + within
        clients = [*self.driver.services, *self.controller.services]
        if imitation:
            clients.append(self.controller.imitation_cli)
        imitation_cli = self.controller.imitation_cli
        self.caller.wait_for_services(clients, within, lambda c: (
            " (a controller without the imitation trial? imitation: in_process computes it on "
            "the model)" if c is imitation_cli else " (is the graph running?)"))
        # A service being up does not mean the topics are matched: wait until every recorded
        # stream has its publisher, or the first trial's bag would miss its beginning.
        # (/diagnostics and the trial start may have no publisher yet: sent only on events, or
        # transient local.)
        needed = (contract.JOINT_STATES, contract.COMMANDS)
        while missing := self.recorder.publishers_missing(needed):
            if self.stop_event.is_set():
                raise Interrupted
            if time.monotonic() > deadline:
                raise LearnerError(f"no publisher on {', '.join(missing)} within {within:g} s")
            time.sleep(0.05)
        # another graph already running here is in the node list only after a while
        presence.after_joining(self.joined)
        if (other := presence.lasting_clash(self)) is not None:
            raise GraphClash(f"not starting: {other}")

    def prepare(self) -> None:
        """Before the first trial (and after a vanished node came back): a controller still armed
        by a learner that died mid-trial would drive the next trial's first samples - stop it, and
        let any command in flight arrive before the first reset."""
        self.controller.stop()
        time.sleep(max(self.p("settle_time"), 0.05))

    def recover(self, e: NodeVanished) -> None:
        """After a driver or controller vanished: wait up to ``vanished_wait`` s for it to come
        back (a driver restarted after an e-stop), then for the graph as at the start; else stop
        the run with the one line that names it."""
        log = self.get_logger()
        limit = self.p("vanished_wait")
        if limit <= 0:
            raise e
        log.error(f"{e}; waiting up to {limit:g} s for it to come back (vanished_wait)")
        deadline = time.monotonic() + limit
        while self.liveliness.vanished() is not None:
            if self.stop_event.is_set():
                raise Interrupted
            if time.monotonic() > deadline:
                raise NodeVanished(f"{e}; not back within {limit:g} s (vanished_wait)")
            time.sleep(0.1)
        # The killed process's node stays in the node list until its DDS participant lease ends
        # (5 s, config/fastdds.xml): until then it looks like a second graph.
        said = False
        while (other := presence.clash(self)) is not None:
            if self.stop_event.is_set():
                raise Interrupted
            if time.monotonic() > deadline:
                raise GraphClash(f"after {e}: {other}")
            if not said:
                log.info("the node is back; waiting for the vanished process to leave the node "
                         "list (its DDS participant lease)")
                said = True
            time.sleep(0.2)
        self.wait_for_graph(imitation=self._imitation_pending)
        log.info("the graph is back")
        self.prepare()

    # the learning loop's evaluator and on_trial hook
    def evaluate(self, req: TrialRequest) -> TrialResult:
        def run() -> GraphTrial:
            return self.trials.run(f"trial {req.trial}", req.payload, self.trial_noise(req.trial),
                                   req.program)

        self.last = self.trials.with_retries(f"trial {req.trial}", run)
        return self.last.result

    def on_trial(self, req: TrialRequest, record: TrialRecord) -> TrialRecord:
        t = self.last
        assert t is not None
        rec = t.recording
        record = record.with_graph(
            t0_ns=rec.stream.t0_ns, samples=rec.samples_since_start(), lost_messages=rec.missing,
            noise_seed=t.noise.seed if self.noise.enabled else None, mode=self.mode,
            wall_time=t.wall_time)
        status = trial_status(record)
        if self.record:
            msgs = self.recorder.bag_messages(rec, req.payload)
            if contract.TRIALS in self.record:
                msgs.append((contract.TRIALS, rec.clock_ns, bytes(serialize_message(status))))
            bag_writer.write_bag(self.folder.bag_path(req.trial), msgs, self.record,
                                 self._bag_info(req.trial, req.payload, req.phase, t).custom_data())
        self.trials_pub.publish(status)
        if self.p("verbose"):
            self.get_logger().info(f"trial {req.trial}: {req.payload:g} kg {req.phase} -> "
                                   f"{record.outcome}, cost {record.cost:.3f}")
        if rec.missing:
            self.get_logger().warning(f"trial {req.trial}: judged with {rec.missing} messages "
                                      f"lost in transport")
        return record

    def _bag_info(self, trial: int | str, payload: float, phase: str,
                  t: GraphTrial) -> contract.BagInfo:
        """What a trial's bag says of itself (``weightlift evaluate`` and ``replay`` read it)."""
        return contract.BagInfo(
            run=self.p("run"), trial=trial, payload=payload, phase=phase, mode=self.mode,
            noise_q_std=t.noise.q_std, noise_qd_std=t.noise.qd_std, noise_seed=t.noise.seed,
            not_before_ns=t.recording.stream.not_before_ns, t0_ns=t.recording.stream.t0_ns,
            namespace=self.get_namespace())

    # the imitation trial
    def imitation_over_graph(self) -> MotorProgram:
        """The imitation trial as a trial over the graph (0 kg, no sensor noise); the initial
        motor program from the switching times the controller reports. On a realtime graph a
        demonstration that did not converge at every controller (the arm can stall) is tried
        again; a lockstep one would only repeat itself."""
        untimed = untimed_program(self.world)
        stages = untimed.n_controllers

        def run() -> tuple[GraphTrial, list[float]]:
            t = self.trials.run("the imitation trial", 0.0, SensorNoise(), untimed, imitation=True)
            if t.stop is None or t.stop.switch_times is None:
                raise Unrepeatable("imitation: the controller's stop answer names no switch times")
            times = imitation_switch_times(t.stop.switch_times, stages, t.result)
            self._save_imitation(t, times)
            if not (t.result.success and len(times) == stages):
                error = Unrepeatable if self.mode == "lockstep" else LearnerError
                raise error(f"the imitation trial did not converge at every controller "
                            f"(outcome {t.result.outcome}, switch times {times})")
            return t, times

        t, times = self.trials.with_retries("the imitation trial", run)
        self.get_logger().info(f"imitation trial over the graph: {t.result.outcome}, switch times "
                               f"{[round(x, 4) for x in times]} s, cost {t.result.cost:.3f} Nm*s")
        return MotorProgram.initial(self.world, times)

    def _save_imitation(self, t: GraphTrial, times: list[float]) -> None:
        info = {"evaluator": "ros_graph", "mode": self.mode, "outcome": t.result.outcome,
                "cost": t.result.cost, "duration": t.result.duration, "switch_times": times,
                "t0_ns": t.recording.stream.t0_ns, "lost_messages": t.recording.missing}
        if self.record:
            bag_writer.write_bag(self.folder.imitation_bag_path,
                                 self.recorder.bag_messages(t.recording, 0.0),
                                 self.record,
                                 self._bag_info("imitation", 0.0, "imitation", t).custom_data())
        self.folder.write_imitation(info)

    def _initial_program(self) -> MotorProgram | None:
        """A resumed run's initial program (from its config.json), the in-process imitation's, or
        None: the imitation trial is still to run over the graph."""
        saved = self.folder.saved_config()
        if saved is not None and "initial_program" in saved:
            self.get_logger().info(f"initial motor program from {self.folder.config_file} (the "
                                   f"imitation trial is not repeated on resume)")
            return MotorProgram.from_json(saved["initial_program"])
        if self.p("imitation") == "in_process":
            # What an earlier, unfinished start over the graph left is not this run's.
            self.folder.remove_imitation()
            return imitation_program(self.world)
        return None

    # the run
    def learn(self) -> dict[str, Any]:
        log = self.get_logger()
        # An output that cannot be written is refused now, not after the imitation trial.
        check_writable(self.folder.path)
        program = self._initial_program()
        noise = self.noise if self.noise.enabled else None
        config_extra = {"evaluator": "ros_graph"}
        if program is not None:
            # A folder made with another configuration is refused before waiting for the graph.
            self.folder.create({**run_config(self.world, self.schedule, self.p("seed"), program,
                                             noise), **config_extra})
        warm_up(self.world.task)
        self.wait_for_graph(imitation=program is None)
        self.trials.mode = self.driver.mode()
        log.info(f"run {self.p('run')}: driver mode {self.mode}, recording "
                 f"{', '.join(self.record) if self.record else 'nothing'}, "
                 f"output {self.folder.path}")
        self.prepare()
        if program is None:
            self._imitation_pending = True
            program = self.imitation_over_graph()
            self._imitation_pending = False
        summary = learn_run(
            self.world, self.schedule, self.p("seed"), self.p("run"), self.folder.root,
            evaluator=self.evaluate, program=program, noise=noise,
            progress=Progress(log.info), on_trial=self.on_trial,
            should_stop=self.stop_event.is_set, max_trials=self.p("max_trials"),
            config_extra=config_extra, summary_extra={"mode": self.mode},
            before_resume=lambda f: bag_writer.remove_partials(f.path / "bags"))
        if summary["finished"]:
            log.info(f"learned: max payload {summary['max_payload']} kg after {summary['trials']} "
                     f"trials ({summary['end_reason']}), best cost {summary['best_cost']:.3f} Nm*s "
                     f"at the last payload, {summary['wall_time']:.1f} s in this session; bags in "
                     f"{self.folder.path / 'bags'}")
        return summary


def main(args: list[str] | None = None) -> int:
    dds_profile.use_profile()
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node: Learner | None = None
    executor = SingleThreadedExecutor()
    spinner: threading.Thread | None = None
    code = ExitCode.DONE
    try:
        try:
            node = Learner(stop)
            executor.add_node(node)
            spinner = threading.Thread(target=executor.spin, name="learner-executor", daemon=True)
            spinner.start()
            node.learn()
        except (ConfigError, ValueError, ParameterException) as e:
            print(f"learner: error: {e}", file=sys.stderr)
            code = ExitCode.BAD_INPUT
    except Interrupted:
        pass
    except NodeVanished as e:
        if node is not None:
            node.get_logger().error(str(e))
        code = ExitCode.NODE_GONE
    except GraphClash as e:
        if node is not None:
            node.get_logger().error(str(e))
        code = ExitCode.NOT_ALONE
    except (LearnerError, CallError, BagError) as e:
        if node is not None:
            node.get_logger().error(str(e))
        code = ExitCode.FAILED
    except OSError as e:
        # Disk full or an unwritable folder: one line, no traceback; what the writer left aside
        # goes, every finished trial (its record and bag) stays readable. Any other OSError is
        # unexpected and keeps its traceback.
        if not is_output_error(e):
            raise
        print(f"learner: error: {output_error(e)}", file=sys.stderr, flush=True)
        if node is not None:
            try:
                bag_writer.remove_partials(node.folder.path / "bags")
            except OSError:
                pass                    # removed at the next start (before_resume)
        code = ExitCode.OUTPUT
    finally:
        if node is not None and stop.is_set():
            node.get_logger().info("interrupted; finished trials are in "
                                   f"{node.folder.trials_file}")
        executor.shutdown(timeout_sec=1.0)
        if spinner is not None:
            spinner.join(timeout=2.0)
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())

