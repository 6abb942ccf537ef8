"""The layout's rules (docs/architecture.md), checked on the source: no import cycle between
modules (imports inside functions count too), rclpy only in ``nodes/``, no node importing the
command line, and each layer importing only the layers below it."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "weightlift_ros"
# A layer may import itself and the layers before it in this list.
LAYERS = ["jit", "model", "sim", "policy", "engine", "search", "run", "rosio", "driver", "mjsim",
          "experiments", "envs", "app", "nodes"]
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


def test_rclpy_only_in_the_nodes_and_nodes_never_import_the_command_line() -> None:
    for name, path in modules().items():
        text = path.read_text()
        tree = ast.parse(text)
        roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                 for a in n.names}
        roots |= {n.module.split(".")[0] for n in ast.walk(tree)
                  if isinstance(n, ast.ImportFrom) and n.module}
        ros = roots & {"rclpy", "sensor_msgs", "std_msgs", "std_srvs", "rcl_interfaces",
                       "diagnostic_msgs", "visualization_msgs", "rosgraph_msgs"}
        if not name.startswith("nodes"):
            assert not ros, f"{name} imports {sorted(ros)}"
        else:
            assert not any(d.startswith("app") for d in imports(name, path)), name
