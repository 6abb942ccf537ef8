"""The layout's rules (docs/architecture.md), checked on the source: no import cycle between
modules (imports inside functions count too), no ROS package (any the ROS wheels or package.xml
provide) outside ``nodes/``, no node importing the command line, each layer importing only the
layers above it in the architecture's table, and that table naming every module there is."""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from weightlift_ros.rosio import contract

REPO = Path(__file__).resolve().parent.parent
PKG = REPO / "weightlift_ros"


def layer_table() -> dict[str, list[str]]:
    """docs/architecture.md's layer table: each layer (``model``, or ``jit`` for ``jit.py``) with
    the modules its row names, in the table's order."""
    text = (REPO / "docs" / "architecture.md").read_text()
    rows = text.split("| layer | modules | job |\n|---|---|---|\n", 1)[1].split("\n\n", 1)[0]
    table = {}
    for row in rows.splitlines():
        layer, names = (c.strip() for c in row.strip("|").split("|")[:2])
        table[layer.strip("`").removesuffix("/").removesuffix(".py")] = re.findall(r"`(\w+)`", names)
    return table


# A layer may import itself and the layers before it in the table.
LAYERS = list(layer_table())
# The experiments are sub-commands of the command line: they take its argument types and error
# line from app.args (which imports no experiment, so no module cycle).
ALLOWED_UPWARD = {("experiments", "app.args")}


def modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def imports(name: str, path: Path) -> set[str]:
    """The package's modules ``name`` imports, anywhere in the file."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            mod = node.module
            if mod.startswith("weightlift_ros"):
                base = mod.removeprefix("weightlift_ros").lstrip(".")
                found.add(base)
                for a in node.names:                      # from weightlift_ros.x import module
                    found.add(f"{base}.{a.name}" if base else a.name)
        elif isinstance(node, ast.Import):
            found |= {a.name.removeprefix("weightlift_ros.") for a in node.names
                      if a.name.startswith("weightlift_ros")}
    return found


@functools.cache
def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: {m for m in imports(name, p) if m in mods and m != name}
            for name, p in mods.items()}


def test_no_import_cycle() -> None:
    g = graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(g[n]):
            if m.startswith(n + ".") or (n.startswith(m + ".") and g.get(m) == set()):
                continue
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(m):], m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n)


def layer(name: str) -> int:
    top = name.split(".")[0] or "__init__"
    return LAYERS.index(top) if top in LAYERS else -1


def test_each_layer_imports_only_the_layers_below() -> None:
    bad = []
    for name, deps in graph().items():
        if layer(name) < 0:
            continue                                      # the package root and the re-export
        for d in deps:
            if layer(d) > layer(name) and (name.split(".")[0], d) not in ALLOWED_UPWARD:
                bad.append(f"{name} imports {d}")
    assert not bad, bad


@functools.cache
def ros_packages() -> frozenset[str]:
    """Every Python package a ROS install provides that the project could import: the top-level
    packages of the installed ROS wheels (distributions ``ros-<distro>-*``), the ROS packages
    package.xml depends on, and the message packages of every type in the ROS contract (tf2_msgs
    has no PyPI wheel, yet a real install has it)."""
    wheels = {top for top, dists in importlib.metadata.packages_distributions().items()
              if any(d.lower().startswith("ros-") for d in dists)}
    xml = ET.parse(REPO / "package.xml").getroot()
    depends = {e.text.strip() for e in xml.iter() if e.tag.endswith("depend") and e.text}
    declared = {d for d in depends if d.isidentifier()}         # ROS keys, not python3-* / pip keys
    types = [t.msgtype for t in contract.TOPICS.values()]
    messages = {t.split("/")[0] for t in types}
    return frozenset(wheels | declared | messages)


def test_the_ros_packages_come_from_the_wheels_and_package_xml() -> None:
    ros = ros_packages()
    # the ones a hand-written list missed, and the wheels' Python side of rclpy itself
    assert {"rclpy", "builtin_interfaces", "geometry_msgs", "tf2_msgs", "lifecycle_msgs",
            "rcl_interfaces", "ament_index_python"} <= ros, sorted(ros)
    # nothing of the core's own dependencies
    assert not ros & {"numpy", "yaml", "mcap", "mcap_ros2", "rosbags", "numba", "mujoco"}, sorted(ros)


# The ament resource index is a file lookup (no middleware, no rclpy): model/config.py asks it
# where an installed package's config folder is, as a ROS install finds any package's share.
CORE_MAY_IMPORT = {"ament_index_python"}


def test_ros_only_in_the_nodes_and_nodes_never_import_the_command_line() -> None:
    ros_names = ros_packages() - CORE_MAY_IMPORT
    for name, path in modules().items():
        text = path.read_text()
        tree = ast.parse(text)
        roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                 for a in n.names}
        roots |= {n.module.split(".")[0] for n in ast.walk(tree)
                  if isinstance(n, ast.ImportFrom) and n.module and not n.level}
        ros = roots & ros_names
        if not name.startswith("nodes"):
            assert not ros, f"{name} imports {sorted(ros)}"
        else:
            assert not any(d.startswith("app") for d in imports(name, path)), name


def test_the_architecture_table_names_every_module() -> None:
    """docs/architecture.md is current: each module in its layer's row, no row naming a module
    that is not there; a top-level module (``jit.py``) is a row of its own."""
    table = layer_table()
    have: dict[str, list[str]] = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG).parts
        if p.name == "__init__.py":
            continue
        if len(parts) == 1:
            have[p.stem] = []
        else:
            have.setdefault(parts[0], []).append(p.stem)
    missing = {layer: sorted(set(mods) - set(table.get(layer, ())))
               for layer, mods in have.items()}
    assert not any(missing.values()) and set(have) <= set(table), (
        f"docs/architecture.md's layer table lacks {({k: v for k, v in missing.items() if v})} "
        f"(layers: {sorted(set(have) - set(table))})")
    stale = {layer: sorted(set(mods) - set(have.get(layer, ()))) for layer, mods in table.items()}
    assert not any(stale.values()) and set(table) <= set(have), f"stale in the table: {stale}"
