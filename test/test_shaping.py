"""Shaping: the payload schedule, its two phases, the ending rules, the records, and resuming."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from test.support.programs import imitation
from weightlift_ros.model.config import load_parameters
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.learn import kernel_evaluator, learn_run
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.errors import RecordError
from weightlift_ros.search.schedule import PD, TIMING, ShapingSchedule
from weightlift_ros.search.shaping import ShapingRun, TrialRequest
from weightlift_ros.search.srs import SRSSettings
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.judge import TrialResult

WORLD = World.load()
PROGRAM = imitation()
PAPER = ShapingSchedule.load()
SMALL = replace(PAPER, timing=replace(PAPER.timing, trials=3), pd=replace(PAPER.pd, trials=5))


def result(success: bool, cost: float = 100.0) -> TrialResult:
    if success:
        return TrialResult("goal", cost, 2.0, cost, 2000)
    return TrialResult("timeout", 500.0, 5.0, 321.0, 5000)


def drive(run: ShapingRun, outcome: Callable[[TrialRequest], TrialResult],
          limit: int = 10_000) -> list[TrialRecord]:
    """Tell the run the outcomes ``outcome(request) -> TrialResult`` until it ends."""
    records: list[TrialRecord] = []
    for _ in range(limit):
        req = run.ask()
        if req is None:
            return records
        records.append(run.tell(req, outcome(req)))
    raise AssertionError("the run did not end")


def test_paper_schedule_file() -> None:
    s = ShapingSchedule.load("learning.yaml")
    assert (s.payload_start, s.payload_step) == (0.0, 0.25)
    assert (s.timing.trials, s.pd.trials, s.trials_per_payload) == (50, 200, 250)
    assert s.timing.srs == SRSSettings(sigma=0.10, sigma_min=0.01, gamma=0.95, alpha=0.3, beta=0.0)
    assert s.pd.srs == SRSSettings(sigma=0.05, sigma_min=0.01, gamma=0.99, alpha=0.3, beta=0.0)
    assert s == ShapingSchedule.load()


def test_a_schedule_file_overrides_the_paper_s_and_a_missing_value_is_named(tmp_path: Path) -> None:
    short = ShapingSchedule.load("learning_short.yaml")
    assert (short.max_payload, short.timing.trials, short.pd.trials) == (1.5, 8, 24)
    assert short.timing.srs == PAPER.timing.srs and short.pd.srs == PAPER.pd.srs   # not repeated
    with pytest.raises(ConfigError, match=r"schedule\.payload_step: missing"):
        ShapingSchedule.from_params({"schedule": {"payload_start": 0.0}})


@pytest.mark.parametrize(("path", "value", "field"), [
    (("schedule", "pd_trials"), 0, "schedule.pd_trials"),
    (("schedule", "payload_step"), -0.25, "schedule.payload_step"),
    (("srs", "alpha"), 2.0, "srs.alpha"),
    (("srs", "timing", "gamma"), "fast", "srs.timing.gamma"),
    (("optimizer",), "sgd", "optimizer"),
])
def test_schedule_validation_names_the_field(path: tuple[str, ...], value: object, field: str) -> None:
    p = load_parameters("learning.yaml", "learner")
    d = p
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        ShapingSchedule.from_params(p)


def test_phases_budgets_and_payload_steps() -> None:
    run = ShapingRun(replace(SMALL, max_payload=0.5), PROGRAM, seed=3)
    recs = drive(run, lambda req: result(True, 100.0 - req.trial * 0.1))
    # 3 payloads x (3 timing + 5 PD), the initial evaluation counted in each phase's budget
    assert len(recs) == 24
    assert [r.trial for r in recs] == list(range(24))
    per = [(r.payload, r.phase, r.phase_trial) for r in recs[:8]]
    assert per == [(0.0, TIMING, 0), (0.0, TIMING, 1), (0.0, TIMING, 2),
                   (0.0, PD, 0), (0.0, PD, 1), (0.0, PD, 2), (0.0, PD, 3), (0.0, PD, 4)]
    assert [r.payload for r in recs[::8]] == [0.0, 0.25, 0.5]
    assert all(len(r.x) == (2 if r.phase == TIMING else 24) for r in recs)
    # each phase starts at sigma0 and decays from there
    assert recs[0].sigma == 0.10 and recs[1].sigma == 0.10
    assert recs[2].sigma == pytest.approx(0.095)
    assert recs[3].sigma == 0.05 and recs[5].sigma == pytest.approx(0.0495)
    assert run.finished and run.max_payload == 0.5 and "cap" in run.end_reason


def test_each_phase_starts_from_the_best_so_far() -> None:
    run = ShapingRun(SMALL, PROGRAM, seed=11)
    reqs: list[TrialRequest] = []

    def outcome(req: TrialRequest) -> TrialResult:
        reqs.append(req)
        # costs: the second test point of every phase is the best
        return result(True, 50.0 if req.phase_trial == 2 else 100.0 + req.trial)

    drive(replace_cap(run, 0.25), outcome)
    t0, pd0, t1 = reqs[0], reqs[3], reqs[8]
    np.testing.assert_array_equal(t0.x, PROGRAM.timing_vector())
    # the PD phase starts from the program with the timing phase's best switching times
    np.testing.assert_array_equal(pd0.program.switch_times, reqs[2].x)
    np.testing.assert_array_equal(pd0.x, PROGRAM.pd_vector())
    # the next payload's timing phase starts from the PD phase's best, re-evaluated
    best_pd = reqs[5]
    np.testing.assert_array_equal(t1.x, reqs[2].x)
    np.testing.assert_array_equal(t1.program.pd_vector(), best_pd.x)
    assert t1.payload == 0.25 and t1.phase_trial == 0


def replace_cap(run: ShapingRun, cap: float) -> ShapingRun:
    run.schedule = replace(run.schedule, max_payload=cap)
    return run


def test_first_payload_without_success_ends_the_run() -> None:
    run = ShapingRun(SMALL, PROGRAM, seed=1)
    # lifts up to 0.5 kg; at 0.75 kg nothing succeeds
    recs = drive(run, lambda req: result(req.payload <= 0.5))
    assert run.finished
    assert run.max_payload == 0.5
    assert run.end_reason == "no success at 0.75 kg"
    assert len(recs) == 4 * 8
    assert run.summary()["max_payload"] == 0.5


def test_one_success_in_a_payload_is_enough() -> None:
    # at 0.25 kg only the last PD trial succeeds: the payload counts as lifted
    def outcome(req: TrialRequest) -> TrialResult:
        if req.payload == 0.0:
            return result(True)
        return result(req.payload == 0.25 and req.phase == PD and req.phase_trial == 4)

    run = ShapingRun(SMALL, PROGRAM, seed=1)
    drive(run, outcome)
    assert run.max_payload == 0.25
    assert run.end_reason == "no success at 0.5 kg"


def test_nothing_lifted() -> None:
    run = ShapingRun(SMALL, PROGRAM, seed=1)
    recs = drive(run, lambda req: result(False))
    assert len(recs) == 8 and run.max_payload is None
    assert run.summary()["max_payload"] is None


def test_record_fields() -> None:
    run = ShapingRun(SMALL, PROGRAM, seed=1, run=4)
    req = run.ask()
    assert req is not None
    rec = run.tell(req, result(True, 42.0))
    # the trials.jsonl line: these keys in this order (docs/output.md)
    assert list(rec.to_json()) == ["run", "trial", "payload", "phase", "phase_trial", "sigma",
                                   "outcome", "cost", "duration", "effort", "steps", "best_cost",
                                   "coupling", "x", "program"]
    assert (rec.run, rec.trial, rec.cost) == (4, 0, 42.0)
    assert (rec.best_cost, rec.coupling) == (42.0, 0.0)
    MotorProgram.from_json(rec.program)


def test_a_record_reads_back_equal_from_each_encoding() -> None:
    """trials.jsonl (JSON) and /learner/trials (string key/values): one record, decoded equal."""
    recs = drive(ShapingRun(SMALL, PROGRAM, seed=3),
                 lambda q: result(q.payload < 0.3, 100.0 + float(np.sum(q.x)) / 3))
    graph = recs[5].with_graph(t0_ns=123_000_000, samples=2501, lost_messages=0, noise_seed=None,
                               mode="lockstep", wall_time=0.25)
    for rec in (recs[0], recs[-1], graph):
        line = json.loads(json.dumps(rec.to_json()))
        assert TrialRecord.from_json(line) == rec
        kv = rec.key_values()
        assert all(isinstance(v, str) for v in kv.values())
        assert TrialRecord.from_key_values(kv) == rec
    assert "noise_seed" in graph.to_json() and "mode" not in recs[0].to_json()
    assert graph.key_values()["outcome"] == graph.outcome           # strings as they are
    assert graph.key_values()["cost"] == repr(graph.cost)           # floats exact
    with pytest.raises(RecordError, match="missing"):
        TrialRecord.from_json({"run": 0})


def test_ask_tell_misuse() -> None:
    run = ShapingRun(SMALL, PROGRAM, seed=1)
    req = run.ask()
    with pytest.raises(RuntimeError, match=r"tell\(\) the pending trial"):
        run.ask()
    assert req is not None
    other = replace(req)
    with pytest.raises(RuntimeError, match="must answer the last ask"):
        run.tell(other, result(True))
    run.tell(req, result(True))
    with pytest.raises(RuntimeError):
        run.tell(req, result(True))


def test_same_seed_same_run_different_seed_differs() -> None:
    def xs(seed: int) -> list[list[float]]:
        return [r.x for r in drive(ShapingRun(SMALL, PROGRAM, seed), lambda q: result(q.payload < 0.3))]
    assert xs(5) == xs(5)
    assert xs(5) != xs(6)


def test_replay_equals_uninterrupted() -> None:
    def outcome(req: TrialRequest) -> TrialResult:
        return result(req.payload <= 0.5, 100.0 + float(np.sum(req.x)))

    full = ShapingRun(SMALL, PROGRAM, seed=9)
    recs = drive(full, outcome)
    for cut in (0, 1, 3, 8, 13, len(recs) - 1):
        resumed = ShapingRun(SMALL, PROGRAM, seed=9)
        resumed.replay(recs[:cut])
        rest = drive(resumed, outcome)
        assert recs[:cut] + rest == recs
        assert resumed.summary() == full.summary()


def test_replay_refuses_a_foreign_record() -> None:
    recs = drive(ShapingRun(SMALL, PROGRAM, seed=9), lambda q: result(True))
    with pytest.raises(RuntimeError, match="does not match"):
        ShapingRun(SMALL, PROGRAM, seed=10).replay(recs[:5])


# --- run folders ----------------------------------------------------------------------------------
def test_run_folder_drops_a_torn_last_line(tmp_path: Path) -> None:
    f = RunFolder(tmp_path, 2)
    f.create({"a": 1})
    assert f.path == tmp_path / "run_002"
    recs = drive(ShapingRun(SMALL, PROGRAM, seed=1), lambda q: result(True))[:4]
    for r in recs[:3]:
        f.append(r)
    with open(f.trials_file, "a", encoding="utf-8") as h:
        h.write('{"trial": 3, "cost": 12')              # a crash mid-write
    assert f.records() == recs[:3]
    f.truncate_to(f.records())
    f.append(recs[3])
    assert [r.trial for r in f.records()] == [0, 1, 2, 3]
    assert f.bag_path(7) == tmp_path / "run_002" / "bags" / "trial_00007"


def test_run_folder_refuses_another_configuration(tmp_path: Path) -> None:
    f = RunFolder(tmp_path, 0)
    f.create({"seed": 1, "schedule": {"pd": 200}})
    f.create({"seed": 1, "schedule": {"pd": 200}})       # same: fine (resume)
    with pytest.raises(ValueError, match="another configuration"):
        f.create({"seed": 2, "schedule": {"pd": 200}})
    assert json.loads((f.path / "config.json").read_text()) == {"seed": 1, "schedule": {"pd": 200}}


SHORT = ShapingSchedule.load("learning_short.yaml")


def test_learn_run_resumes_after_a_crash_identically(tmp_path: Path) -> None:
    """A real in-process run (compiled kernel, short schedule) killed mid-way, with a torn last line,
    then rerun on the same folder: trials.jsonl and the summary equal an uninterrupted run's."""
    schedule = replace(SHORT, max_payload=0.5)
    whole = learn_run(WORLD, schedule, seed=4, out=tmp_path / "whole", program=PROGRAM)
    evaluate = kernel_evaluator(WORLD)
    calls = {"n": 0}

    class Crash(Exception):
        pass

    def dying(req: TrialRequest) -> TrialResult:
        calls["n"] += 1
        if calls["n"] > 37:
            raise Crash
        return evaluate(req)

    with pytest.raises(Crash):
        learn_run(WORLD, schedule, seed=4, out=tmp_path / "cut", evaluator=dying, program=PROGRAM)
    folder = RunFolder(tmp_path / "cut", 0)
    assert len(folder.records()) == 37
    assert not (folder.path / "summary.json").exists()
    with open(folder.trials_file, "a", encoding="utf-8") as h:
        h.write('{"run": 0, "trial": 37, "pay')
    resumed = learn_run(WORLD, schedule, seed=4, out=tmp_path / "cut", program=PROGRAM)
    a = (tmp_path / "whole" / "run_000" / "trials.jsonl").read_text()
    b = folder.trials_file.read_text()
    assert a == b
    for summary in (whole, resumed):    # what differs by design: this invocation's share
        summary.pop("wall_time")
        summary.pop("trials_this_session")
    assert whole == resumed
    assert json.loads((folder.path / "summary.json").read_text())["max_payload"] == whole["max_payload"]


def test_learn_run_refuses_a_folder_of_another_run(tmp_path: Path) -> None:
    schedule = replace(SHORT, max_payload=0.0)
    learn_run(WORLD, schedule, seed=4, out=tmp_path, program=PROGRAM)
    with pytest.raises(ValueError, match="another configuration"):
        learn_run(WORLD, schedule, seed=5, out=tmp_path, program=PROGRAM)
