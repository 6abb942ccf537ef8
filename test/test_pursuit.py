"""``weightlift experiment pursuit`` (CMA-ES adaptation diagnostic) and ``chatter``, small."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from weightlift_ros.app.cli import main


def test_pursuit(tmp_path: Path) -> None:
    assert main(["experiment", "pursuit", "--evals", "40", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "pursuit.json").read_text())["results"]
    assert m["best_cost"] <= m["first_cost"] and m["coupling_start"] == 0.0
    with open(tmp_path / "pursuit_groups.csv") as f:
        groups = [r["group"] for r in csv.DictReader(f)]
    assert groups == ["targets", "W1 row 1 (shoulder)", "W1 rows 2-3", "W2..Wn"]


def test_chatter_without_capacities(tmp_path: Path) -> None:
    assert main(["experiment", "chatter", "--substeps-list", "1,5", "--no-capacities",
                 "--out", str(tmp_path)]) == 0
    with open(tmp_path / "chatter.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["substeps"] for r in rows] == ["1", "5"]
    assert float(rows[0]["imitation_cost"]) > 1.3 * float(rows[1]["imitation_cost"])
    assert (tmp_path / "chatter.png").stat().st_size > 1000
