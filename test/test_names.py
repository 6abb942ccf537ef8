"""The contract's names (no ROS): canonical, relative as a node creates them, resolved in a
namespace; a bad namespace is one line naming the rule; parameter files renamed for a namespace."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from weightlift_ros.app.cli import main as cli_main
from weightlift_ros.app.graph_params import namespaced_file
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError


def test_every_name_is_canonical_and_moves_with_the_namespace() -> None:
    for name in contract.TOPICS:
        assert name.startswith("/") and not contract.relative(name).startswith("/")
        assert contract.resolve(name) == name
        assert contract.resolve(name, "arm1") == "/arm1" + name
        assert contract.resolve(name, "/lab/arm2/") == "/lab/arm2" + name
    assert contract.relative(contract.RESET) == "arm_simulator/reset"
    assert contract.parameter_service(contract.CONTROLLER_NODE, "set_parameters_atomically") == \
        "motor_program/set_parameters_atomically"
    assert contract.full_node_name(contract.LEARNER_NODE, "/arm1") == "/arm1/learner"
    assert contract.full_node_name(contract.LEARNER_NODE) == "/learner"
    with pytest.raises(ContractError, match="not a canonical name"):
        contract.relative("joint_states")


@pytest.mark.parametrize("text", ["1arm", "arm-1", "arm 1", "/a//b", "~arm"])
def test_a_bad_namespace_is_refused(text: str) -> None:
    with pytest.raises(ContractError, match="namespace"):
        contract.namespace(text)


def test_graph_refuses_a_bad_namespace_in_one_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    # in this process: the command's own code path, refused while parsing its arguments
    with pytest.raises(SystemExit) as e:
        cli_main(["graph", "--namespace", "arm-1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--namespace" in err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_a_parameter_file_renamed_for_a_namespace_gives_each_node_its_values(
        tmp_path: Path) -> None:
    src = Path(__file__).resolve().parent.parent / "config" / "graph_lockstep.yaml"
    moved = namespaced_file(src, "/arm1", tmp_path)
    doc = yaml.safe_load(moved.read_text())
    assert "/**" in doc and "/arm1/learner" in doc and "learner" not in doc
    assert doc["/arm1/learner"] == yaml.safe_load(src.read_text())["learner"]
    assert namespaced_file(src, "/", tmp_path) == src
