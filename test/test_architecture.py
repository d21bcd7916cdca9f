"""The package's layers, read from the source: imports run one way, no cycles, no ROS in the core.

Layers, bottom to top (coop_dynamics/__init__.py describes them): errors, model, dynamics, load,
control, io, cli, nodes. A module may import its own layer and the layers below it, never above;
and no two modules import each other, directly or through others (function-local imports count:
a lazy import still ties the modules together). Only ``nodes`` and ``msg_adapters`` touch ROS.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["errors", "model", "dynamics", "load", "control", "io", "cli", "nodes"]
ROS_MODULES = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs", "trajectory_msgs",
               "diagnostic_msgs", "std_srvs", "builtin_interfaces", "rosgraph_msgs", "rcl_interfaces",
               "msg_adapters", "coop_dynamics_interfaces")
#: longest module (lines); a module over it holds more than one idea
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("coop_dynamics", "msg_adapters"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports (absolute names; relative imports resolved), anywhere in the file."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)  # `from pkg import module`
    return found


def _internal(name: str) -> dict[str, set[str]]:
    return {m for m in _imports(name, MODULES[name]) if m in MODULES and m != name}


GRAPH = {name: _internal(name) for name in MODULES}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] == "msg_adapters":
        return LAYERS.index("nodes")
    if len(parts) == 1:  # coop_dynamics/__init__: re-exports the public API, above everything but nodes
        return LAYERS.index("cli")
    layer = parts[1]
    if layer in ("__main__",):
        return LAYERS.index("cli")
    return LAYERS.index(layer) if layer in LAYERS else None


def test_every_module_belongs_to_a_layer():
    assert len(MODULES) > 30
    unknown = [m for m in MODULES if _layer(m) is None]
    assert not unknown, f"modules outside the layers {LAYERS}: {unknown} (add the layer or move the module)"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_down_the_layers(module):
    mine = _layer(module)
    upward = sorted(m for m in GRAPH[module] if m != "coop_dynamics" and _layer(m) > mine)
    assert not upward, f"{module} (layer {LAYERS[mine]}) imports the layer above it: {upward}"


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH[v]):
            if w == "coop_dynamics":  # the package root only re-exports; its own imports are checked above
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    assert _cycles() == []


def test_the_cycle_finder_finds_a_cycle():
    """The check above can fail: a planted cycle a -> b -> a is found."""
    saved = dict(GRAPH)
    try:
        GRAPH["coop_dynamics.model.system"] = saved["coop_dynamics.model.system"] | {"coop_dynamics.load.capacity"}
        assert any("coop_dynamics.model.system" in c and "coop_dynamics.load.capacity" in c for c in _cycles())
    finally:
        GRAPH.clear()
        GRAPH.update(saved)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) < LAYERS.index("nodes")))
def test_the_core_imports_no_ros(module):
    ros = sorted(m for m in _imports(module, MODULES[module]) if m.split(".")[0] in ROS_MODULES)
    assert not ros, f"{module} imports ROS ({ros}); ROS glue belongs in coop_dynamics.nodes or msg_adapters"


def test_msg_adapters_do_not_import_the_package():
    """msg_adapters converts messages to numpy and back; it knows nothing of the physics."""
    for module in (m for m in MODULES if m.startswith("msg_adapters")):
        assert not [m for m in GRAPH[module] if m.startswith("coop_dynamics")], module


def test_the_package_imports_no_test_support():
    """Test support lives outside the package (testing/: the process harness, domain ids; test/): nothing installed
    imports it."""
    support = ("testing", "launch_utils", "core_fixtures", "fakes", "oracles", "conftest")
    found = {m: sorted(i for i in _imports(m, MODULES[m]) if i.split(".")[0] in support) for m in MODULES}
    assert not {m: names for m, names in found.items() if names}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_hold_one_idea(module):
    lines = len(MODULES[module].read_text().splitlines())
    assert lines <= MAX_LINES, f"{module}: {lines} lines (> {MAX_LINES}); split it by idea"
