"""Every `weightlift experiment NAME` end to end with tiny settings (the short schedule, a few
runs): it exits 0, writes its plot, tables and manifest, and the numbers in them are sane."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from weightlift_ros.app.cli import main
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.experiments import common
from weightlift_ros.model.world import World

pytestmark = [pytest.mark.slow]   # processes, pools or a build: not in make test-fast

TINY = ["--schedule", "learning_short.yaml", "--workers", "1", "--no-progress", "--seed", "3"]


def experiment(name: str, out: Path, *args: str) -> dict:
    assert main(["experiment", name, "--out", str(out), *TINY, *args]) == 0
    manifest = json.loads((out / f"{name}.json").read_text())
    assert manifest["experiment"] == name and manifest["wall_time_s"] > 0
    return manifest


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


@pytest.fixture(scope="module")
def reversal_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A reversal solution file for fig2/fig4 tests: the program coached through the shipped
    reversal via points, which moves the way a reversal solution does (q2, q3 > 0)."""
    world = World.load()
    vias = common.reversal_via_points_deg()
    program = common.coached_program(world, vias)
    rec = common.solution_record(world, program, 0.0, condition="test", run=0, seed=0)
    assert rec["shape"]["kind"] == common.REVERSAL
    path = tmp_path_factory.mktemp("rev") / "reversal_solution.json"
    path.write_text(json.dumps(rec))
    return path


def test_detector_tells_standard_from_reversal() -> None:
    world = World.load()
    assert common.shape_of(world, imitation_program(world), 0.0).kind == common.STANDARD
    q = np.zeros((10, 3))
    q[:, 1:] = 0.3
    assert common.classify(q).kind == common.REVERSAL
    q[:4, 2] = -0.2
    assert common.classify(q).kind == common.REVERSAL       # 6 of 10 samples
    q[:6, 2] = -0.2
    assert common.classify(q).kind == common.ELBOW_REVERSAL


def test_fig2(tmp_path: Path, reversal_file: Path) -> None:
    m = experiment("fig2", tmp_path, "--runs", "1", "--learned-payload", "0.5", "--reversal",
                   str(reversal_file))
    png(tmp_path / "fig2.png")
    panels = {r["panel"][:1]: r for r in rows(tmp_path / "fig2_summary.csv")}
    assert set(panels) == {"a", "b", "c", "d"}
    assert panels["a"]["outcome"] == "goal" and panels["b"]["outcome"] == "goal"
    assert math.isclose(float(panels["b"]["cost_Nms"]), 228.6388471106368, abs_tol=1e-6)
    assert float(panels["c"]["payload_kg"]) == 0.5 and panels["c"]["outcome"] == "goal"
    traj = rows(tmp_path / "fig2_b_trajectory.csv")
    assert float(traj[0]["q1_deg"]) == 0.0 and float(traj[-1]["q1_deg"]) < -170
    assert len(m["results"]["panels"]) == 4


def test_fig2_without_reversal_file_omits_panel_d(tmp_path: Path) -> None:
    m = experiment("fig2", tmp_path, "--runs", "1", "--learned-payload", "0.25", "--reversal",
                   str(tmp_path / "none.json"))
    assert len(m["results"]["panels"]) == 3


def test_fig3(tmp_path: Path) -> None:
    m = experiment("fig3", tmp_path, "--runs", "3", "--payloads", "0,0.5", "--trials", "160",
                   "--every", "16")
    png(tmp_path / "fig3.png")
    png(tmp_path / "fig3_effort.png")
    table = rows(tmp_path / "fig3_coupling.csv")
    assert {float(r["payload_kg"]) for r in table} == {0.0, 0.5}
    zero = [r for r in table if float(r["payload_kg"]) == 0.0]
    assert [int(r["trial"]) for r in zero] == list(range(0, 160, 16))
    assert float(zero[0]["C_mean"]) == 0.0            # the imitation program: W1 = W2 = I
    assert all(0.0 <= float(r["C_mean"]) < 2.0 for r in table)
    assert all(r["p_welch_vs_0kg"] == "" for r in zero)
    assert 0.0 <= float([r for r in table if float(r["payload_kg"]) == 0.5][-1]["p_welch_vs_0kg"]) <= 1
    assert set(m["results"]["significance"]) == {"0.5 kg"}


def test_fig4(tmp_path: Path, reversal_file: Path) -> None:
    m = experiment("fig4", tmp_path, "--reversal", str(reversal_file))
    png(tmp_path / "fig4.png")
    png(tmp_path / "fig4_angles.png")
    png(tmp_path / "fig4_overlay.png")
    frames = rows(tmp_path / "fig4_frames.csv")
    steps = m["results"]["trial"]["steps"]
    assert len(frames) == math.ceil(steps / 200) + (1 if steps % 200 else 0)
    assert [round(float(f["t_s"]), 3) for f in frames[:3]] == [0.0, 0.2, 0.4]
    assert set(m["results"]["via_points_deg"]) == {"V1", "V2"}
    assert m["results"]["named_frames"] == {"V1": 3, "V2": 5}      # as in the paper


def test_fig4_needs_a_solution(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["experiment", "fig4", "--out", str(tmp_path), "--reversal", str(tmp_path / "x.json")])
    assert e.value.code == 2 and "--reversal" in capsys.readouterr().err
    assert not (tmp_path / "fig4.json").exists()


def test_fig5(tmp_path: Path) -> None:
    m = experiment("fig5", tmp_path, "--runs", "3", "--max-payload", "0.75")
    png(tmp_path / "fig5.png")
    summary = {r["condition"]: r for r in rows(tmp_path / "fig5_summary.csv")}
    assert set(summary) == {"standard", "extra", "reversal"}
    for s in summary.values():
        assert 0.0 <= float(s["max_payload_mean_kg"]) <= 0.75 and int(s["runs"]) == 3
    runs = rows(tmp_path / "fig5_runs.csv")
    assert len(runs) == 9 and {r["seed"] for r in runs} == {"3", "4", "5"}
    assert len(rows(tmp_path / "fig5_pvalues.csv")) == 3
    vias = m["protocol"]["via_points_deg"]
    assert len(vias["standard"]) == 1 and len(vias["extra"]) == 2 and len(vias["reversal"]) == 2


def test_fig5_rejects_unknown_condition(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["experiment", "fig5", "--out", str(tmp_path), "--conditions", "standard,bogus"])
    assert e.value.code == 2 and "--conditions" in capsys.readouterr().err


def test_reversal(tmp_path: Path) -> None:
    m = experiment("reversal", tmp_path, "--runs", "2", "--max-payload", "0.5",
                   "--conditions", "plain,noise+large-sigma")
    png(tmp_path / "reversal.png")
    summary = {r["condition"]: r for r in rows(tmp_path / "reversal_summary.csv")}
    assert set(summary) == {"plain", "noise+large-sigma"}
    for s in summary.values():
        kinds = sum(int(s[k]) for k in ("reversal", "elbow", "wrist", "standard"))
        assert kinds == 2 and 0.0 <= float(s["reversal_fraction"]) <= 1.0
    table = m["results"]["conditions"]
    assert table["plain"]["noise"] is None and table["noise+large-sigma"]["noise"] == [0.01, 0.05]
    assert table["noise+large-sigma"]["sigma"] == [0.5, 0.25]
    # with a solution found, it is written with its two via points
    if m["results"]["solution"] is not None:
        assert len(json.loads((tmp_path / "reversal_solution.json").read_text())["via_points_deg"]) == 2


def test_optimizers(tmp_path: Path) -> None:
    experiment("optimizers", tmp_path, "--runs", "2", "--max-payload", "0.5")
    png(tmp_path / "optimizers.png")
    png(tmp_path / "optimizers_survival.png")
    summary = {r["optimizer"]: r for r in rows(tmp_path / "optimizers_summary.csv")}
    assert set(summary) == {"srs", "cmaes", "sep-cmaes", "one-plus-one"}
    for s in summary.values():
        assert 0.0 <= float(s["max_payload_mean_kg"]) <= 0.5
        assert s["final_effort_Nms"] == "" or 100 < float(s["final_effort_Nms"]) < 500


def test_existing_results_are_not_overwritten_unasked(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bounds.json").write_text("{}")
    with pytest.raises(SystemExit) as e:
        main(["experiment", "bounds", "--out", str(tmp_path), *TINY])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "already holds bounds's results" in err and "--overwrite" in err
    assert (tmp_path / "bounds.json").read_text() == "{}"
    experiment("bounds", tmp_path, "--overwrite")
