"""The configuration files (ROS 2 parameter-file format) and their validation."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from weightlift_ros.model.config import config_dir, flatten, load_parameters, resolve
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import Arena, ArmModel, ProgramDefaults, World

REPO = Path(__file__).resolve().parent.parent


def test_defaults_are_spec() -> None:
    w = World.load()
    assert w.arm.joint_names == ("shoulder", "elbow", "wrist")
    assert w.arm.link_lengths == (1.0, 1.0, 1.0) and w.arm.link_masses == (1.0, 1.0, 1.0)
    assert w.arm.torque_limit == 50.0 and w.arm.joint_limit == pytest.approx(math.radians(150))
    assert w.arm.limited_joints == (False, True, True)
    assert w.arm.dt_ns == 1_000_000 and w.arm.integrator in ("explicit", "semi_implicit")
    assert w.program.kp == 1000.0 and w.program.kv == 250.0
    np.testing.assert_allclose(w.program.via_point, np.radians([-150, -120, -90]))
    assert w.arena.names == ("support_structure", "striped_obstacle")
    assert w.arena.rects[0] == (1.0, 1.3, -3.4, -0.5)
    assert w.arena.rects[1] == (-3.2, -2.0, -0.5, 0.5)
    assert World.load(obstacles=False).arena.rects == ()


def test_config_dir_is_the_checkout() -> None:
    assert config_dir() == REPO / "config"
    assert resolve("arm.yaml") == REPO / "config" / "arm.yaml"
    with pytest.raises(ConfigError, match=r"config file not found: nope\.yaml"):
        resolve("nope.yaml")


def test_config_dir_from_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for f in ("arm.yaml", "arena.yaml"):
        shutil.copy(REPO / "config" / f, tmp_path / f)
    other = "explicit" if World.load().arm.integrator == "semi_implicit" else "semi_implicit"
    text = re.sub(r"integrator: \w+", f"integrator: {other}", (tmp_path / "arm.yaml").read_text())
    (tmp_path / "arm.yaml").write_text(text)
    monkeypatch.setenv("WEIGHTLIFT_CONFIG_DIR", str(tmp_path))
    assert config_dir() == tmp_path
    assert World.load().arm.integrator == other


def test_ros_parameter_file_sections(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    a: 1\n    b.c: 2\n    d: {e: 3, f: 4}\n"
                 "learner:\n  ros__parameters:\n    a: 10\n    d.e: 30\n"
                 "/other:\n  ros__parameters:\n    a: 99\n")
    assert load_parameters(f) == {"a": 1, "b": {"c": 2}, "d": {"e": 3, "f": 4}}
    assert load_parameters(f, "learner") == {"a": 10, "b": {"c": 2}, "d": {"e": 30, "f": 4}}
    assert load_parameters(f, "other")["a"] == 99
    assert flatten(load_parameters(f, "learner")) == {"a": 10, "b.c": 2, "d.e": 30, "d.f": 4}


def test_bad_parameter_files(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a map"):
        load_parameters(f)
    f.write_text("/**:\n  params: {}\n")
    with pytest.raises(ConfigError, match="has no ros__parameters map"):
        load_parameters(f)


def _arm_params() -> dict[str, Any]:
    return load_parameters("arm.yaml")


@pytest.mark.parametrize(("key", "value", "message"), [
    ("integrator", "rk4", r"arm\.integrator: expected one of"),
    ("dt", 0.0, r"arm\.dt: 0\.0 is outside the allowed range"),
    ("link_lengths", [1.0, 1.0], r"arm\.link_lengths: expected a list of 3 numbers"),
    ("link_masses", [1.0, -1.0, 1.0], r"every value must be > 0"),
    ("link_masses", [1.0, float("nan"), 1.0], r"arm\.link_masses: every value must be finite"),
    ("gravity", "9.81", r"arm\.gravity: expected a number"),
    ("limited_joints", [True, 1, 0], r"arm\.limited_joints: expected 3 booleans"),
])
def test_arm_validation_names_the_field(key: str, value: object, message: str) -> None:
    p = _arm_params()
    p["arm"][key] = value
    with pytest.raises(ConfigError, match=message):
        ArmModel.from_params(p)


def test_program_and_arena_validation() -> None:
    p = _arm_params()
    p["motor_program"]["convergence_threshold_deg"] = -1.0
    with pytest.raises(ConfigError, match=r"motor_program\.convergence_threshold_deg"):
        ProgramDefaults.from_params(p)
    a = load_parameters("arena.yaml")
    a["arena"]["striped_obstacle"] = [-2.0, -3.2, -0.5, 0.5]
    with pytest.raises(ConfigError, match=r"arena\.striped_obstacle: need x_min < x_max"):
        Arena.from_params(a)
    a = load_parameters("arena.yaml")
    a["arena"]["link_radius"] = 0.5
    with pytest.raises(ConfigError, match=r"arena\.link_radius: 0\.5 is outside the allowed range"):
        Arena.from_params(a)
    a = load_parameters("arena.yaml")
    a["arena"]["obstacles"] = ["support_structure", "wall"]
    with pytest.raises(ConfigError, match=r"arena\.wall: missing"):
        Arena.from_params(a)


def test_every_value_comes_from_the_config_file_and_a_missing_one_is_named(tmp_path: Path) -> None:
    """No value has a second home in code: a key left out of arm.yaml is an error naming the file
    and the key, not a silent default."""
    text = (config_dir() / "arm.yaml").read_text()
    assert "      gravity: 9.81" in text
    f = tmp_path / "arm.yaml"
    f.write_text(text.replace("      gravity: 9.81", ""))
    with pytest.raises(ConfigError, match=r"arm\.yaml: arm\.gravity: missing"):
        World.load(str(f))


def test_packed_layouts() -> None:
    w = World.load()
    m = w.arm.packed()
    assert m.shape == (12,) and m[6] == 9.81 and m[7] == 50.0
    a = w.arena.packed()
    assert a.shape == (3, 4) and a[0, 0] == w.arena.link_radius and a[0, 2] == 2
    np.testing.assert_array_equal(a[1], w.arena.rects[0])
