"""The installed layout: ``colcon build`` (colcon-core, colcon-ros and colcon-python-setup-py from
PyPI) of a copy of the package, checked through ``ament_index_python`` the way ``ros2 run`` and
``ros2 launch`` find things on a real install."""

from __future__ import annotations

import ast
import os
import py_compile
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from test.support.install import copy_sources
from weightlift_ros.rosio import contract

pytestmark = [pytest.mark.slow,   # processes, pools or a build: not in make test-fast
              pytest.mark.timeout(600)]   # the first test also waits for the colcon build (300 s budget)

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "weightlift_ros"
EXECUTABLES = ("simulator", "mujoco_driver", "driver_adapter", "controller", "learner", "replay")
NODE_NAMES = {"simulator": "arm_simulator", "controller": "motor_program", "learner": "learner"}
COLCON = Path(sys.executable).parent / "colcon"


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not COLCON.exists():
        pytest.fail(f"{COLCON} missing: install requirements-dev.txt (colcon-core, colcon-ros)")
    ws = tmp_path_factory.mktemp("ws")
    copy_sources(ws / "src" / PACKAGE)
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    r = subprocess.run(
        [str(COLCON), "--log-base", str(ws / "log"), "build", "--base-paths", str(ws / "src"),
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
        cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / "install"


def _ament_env(install: Path) -> dict[str, str]:
    env = dict(os.environ)
    prefix = install / PACKAGE
    env["AMENT_PREFIX_PATH"] = str(prefix)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = str(site)
    env.pop("WEIGHTLIFT_CONFIG_DIR", None)
    env["NUMBA_DISABLE_JIT"] = "1"          # a quick run of the installed copy, no compile
    return env


def _index_probe(install: Path, code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], env=_ament_env(install), capture_output=True,
                       text=True, timeout=60, cwd=install)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_package_is_indexed_with_share_and_executables(install: Path) -> None:
    out = _index_probe(install, (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory,"
        " get_packages_with_prefixes\n"
        f"print(get_package_prefix('{PACKAGE}'))\n"
        f"print(get_package_share_directory('{PACKAGE}'))\n"
        f"print('{PACKAGE}' in get_packages_with_prefixes())\n"))
    prefix, share, listed = out.splitlines()
    assert Path(prefix) == install / PACKAGE and listed == "True"
    share_dir = Path(share)
    assert (share_dir / "package.xml").is_file()
    configs = {p.name for p in (share_dir / "config").glob("*.yaml")}
    assert {"arm.yaml", "arena.yaml", "learning.yaml", "learning_short.yaml",
            "graph_lockstep.yaml", "graph_realtime.yaml"} <= configs
    assert configs == {p.name for p in (REPO / "config").glob("*.yaml")}
    # the Foxglove/Lichtblick layout `weightlift view` and `replay` name
    assert (share_dir / "config" / "foxglove_layout.json").is_file()
    assert (share_dir / "launch" / "weightlift.launch.py").is_file()
    lib = Path(prefix) / "lib" / PACKAGE
    for exe in EXECUTABLES:
        f = lib / exe
        assert f.is_file(), f"{f} missing"
        assert os.access(f, os.X_OK), f"{f} is not executable"


def test_installed_executables_run(install: Path) -> None:
    env = _ament_env(install)
    lib = install / PACKAGE / "lib" / PACKAGE
    r = subprocess.run([str(lib / "replay"), "--help"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "--verify" in r.stdout, r.stderr
    # The installed CLI finds config/ through the ament index (not the source checkout).
    r = subprocess.run([str(lib / "weightlift"), "trial", "--policy", "imitation", "--json"],
                       env=env, capture_output=True, text=True, timeout=120, cwd=install)
    assert r.returncode == 0, r.stderr
    assert '"outcome": "goal"' in r.stdout
    r = subprocess.run([sys.executable, "-c", "import weightlift_ros, sys; print(weightlift_ros.__file__)"],
                       env=env, capture_output=True, text=True, timeout=60, cwd=install)
    assert str(install) in r.stdout


def _launch_calls(path: Path) -> list[dict[str, object]]:
    """The keyword arguments of every ``Node(...)`` call in a launch file: literals, and names
    from the package's contract module."""
    tree = ast.parse(path.read_text())
    constants = {}                       # module-level NAME = "literal"
    for st in tree.body:
        if isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name):
            try:
                constants[st.targets[0].id] = ast.literal_eval(st.value)
            except ValueError:
                pass
    calls = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Node":
            kw: dict[str, object] = {}
            for k in node.keywords:
                if k.arg is None:
                    continue
                if isinstance(k.value, ast.Name) and k.value.id in constants:
                    kw[k.arg] = constants[k.value.id]
                    continue
                if (isinstance(k.value, ast.Attribute) and isinstance(k.value.value, ast.Name)
                        and k.value.value.id == "contract"):
                    kw[k.arg] = getattr(contract, k.value.attr)     # the package's own names
                    continue
                try:
                    kw[k.arg] = ast.literal_eval(k.value)
                except ValueError:
                    kw[k.arg] = None
            calls.append(kw)
    return calls


def test_launch_file_names_what_is_installed(install: Path, tmp_path: Path) -> None:
    share = install / PACKAGE / "share" / PACKAGE
    launch = share / "launch" / "weightlift.launch.py"
    py_compile.compile(str(launch), cfile=str(tmp_path / "launch.pyc"), doraise=True)
    every = _launch_calls(launch)
    # besides ours, only the optional robot_state_publisher (launch argument rsp)
    assert [c["package"] for c in every if c["package"] != PACKAGE] == ["robot_state_publisher"]
    calls = [c for c in every if c["package"] == PACKAGE]
    # the driver's executable is the launch argument driver:='s entry of DRIVERS
    drivers = next(ast.literal_eval(st.value) for st in ast.parse(launch.read_text()).body
                   if isinstance(st, ast.Assign) and getattr(st.targets[0], "id", "") == "DRIVERS")
    assert drivers == {"core": "simulator", "mujoco": "mujoco_driver"}
    driver_calls = [c for c in calls if c["executable"] is None]
    # bare:=true starts the driver as bare_arm and driver_adapter as the driver, else the driver
    assert [c["name"] for c in driver_calls] == [contract.BARE_ARM_NODE, contract.DRIVER_NODE]
    assert {c["executable"] for c in calls} - {None} == \
        set(NODE_NAMES) - {"simulator"} | {"driver_adapter"}
    for c in calls:
        assert c["package"] == "weightlift_ros"
        for exe in drivers.values() if c["executable"] is None else [str(c["executable"])]:
            if c["name"] != contract.BARE_ARM_NODE:
                assert c["name"] == contract.EXECUTABLES[exe]
            assert (install / PACKAGE / "lib" / PACKAGE / exe).is_file()
    text = launch.read_text()
    assert "get_package_share_directory" in text and "LaunchDescription" in text
    for arg in ("mode", "driver", "schedule", "output_dir", "namespace", "bare", "rsp"):
        assert f'DeclareLaunchArgument("{arg}"' in text
    # The files its defaults resolve to are installed, and name the nodes it starts.
    for mode in ("lockstep", "realtime"):
        doc = yaml.safe_load((share / "config" / f"graph_{mode}.yaml").read_text())
        assert doc["arm_simulator"]["ros__parameters"]["mode"] == mode
        assert set(doc) <= {"/**", *NODE_NAMES.values()}
    assert (share / "config" / "learning_short.yaml").is_file()
    urdf = Path("urdf") / "weightlifter.urdf"
    assert (share / urdf).read_text() == (REPO / urdf).read_text()
