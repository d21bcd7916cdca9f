"""The package's layers, read from the source: imports run one way, no cycles, no ROS in the core.

Layers, bottom to top (coop_dynamics/__init__.py describes them): errors, model, dynamics, load,
control, io, cli, nodes. A module may import its own layer and the layers below it, never above;
and no two modules import each other, directly or through others (function-local imports count:
a lazy import still ties the modules together). Only ``nodes`` and ``msg_adapters`` touch ROS.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["errors", "model", "dynamics", "load", "control", "io", "cli", "nodes"]
ROS_MODULES = (
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "nav_msgs",
    "trajectory_msgs",
    "diagnostic_msgs",
    "std_srvs",
    "builtin_interfaces",
    "rosgraph_msgs",
    "rcl_interfaces",
    "msg_adapters",
    "coop_dynamics_interfaces",
)
#: longest source file (lines, after `ruff format`; C included), issue 23: a file over it holds more than one idea
MAX_LINES = 700
#: longest node module (coop_dynamics.nodes.*): a node is ROS glue over ROS-free logic (issue 23)
MAX_NODE_LINES = 350
#: every source file of the repository under the cap (the package, its kernel, tests, benchmarks, scripts)
SOURCE_GLOBS = (
    "coop_dynamics/**/*.py",
    "coop_dynamics/**/*.c",
    "coop_dynamics/**/*.h",
    "msg_adapters/**/*.py",
    "testing/**/*.py",
    "test/**/*.py",
    "benchmarks/**/*.py",
    "scripts/**/*.py",
    "launch/**/*.py",
    "setup.py",
)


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
    cap = MAX_NODE_LINES if module.startswith("coop_dynamics.nodes.") else MAX_LINES
    assert lines <= cap, f"{module}: {lines} lines (> {cap}); split it by idea"


def test_no_source_file_over_the_cap():
    files = {p for pattern in SOURCE_GLOBS for p in ROOT.glob(pattern)}
    assert len(files) > 200  # the globs find the tree (a moved folder would make this test pass vacuously)
    long = {str(p.relative_to(ROOT)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines (split by idea): {long}"


#: where compiled-or-numpy is decided: the backend (coop_dynamics/dynamics/backend.py) and the kernel it wraps
BACKEND_MODULES = ("coop_dynamics.dynamics.backend", "coop_dynamics.dynamics.kernel")
#: names that hold a kernel workspace or model (or the calls that return one, None without the kernel)
_KERNEL_NAME = re.compile(r"(^|_)(ws|workspace|kernel|model)$|workspace")
_KERNEL_CALLS = ("workspace_for", "model_for", "compiled_model")


def _kernel_none_tests(source: str, filename: str = "<source>") -> list[int]:
    """Lines of ``source`` that test a kernel workspace or model against None (``x is None``, ``x is not None``)."""
    lines = []
    for node in ast.walk(ast.parse(source, filename)):
        if not isinstance(node, ast.Compare) or not all(isinstance(op, (ast.Is, ast.IsNot)) for op in node.ops):
            continue
        operands = [node.left, *node.comparators]
        if not any(isinstance(o, ast.Constant) and o.value is None for o in operands):
            continue
        for o in operands:
            func = o.func if isinstance(o, ast.Call) else None
            name = (
                o.id
                if isinstance(o, ast.Name)
                else o.attr
                if isinstance(o, ast.Attribute)
                else func.id
                if isinstance(func, ast.Name)
                else func.attr
                if isinstance(func, ast.Attribute)
                else None
            )
            if name is not None and (name in _KERNEL_CALLS or (func is None and _KERNEL_NAME.search(name))):
                lines.append(node.lineno)
                break
    return sorted(lines)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m not in BACKEND_MODULES))
def test_only_the_backend_chooses_compiled_or_numpy(module):
    """Issue 23 item 3: the backend is chosen once per system (dynamics/backend.py's backend_for); a caller asks
    it and never tests for a kernel workspace itself (``if ws is not None``: a second place that chooses)."""
    found = _kernel_none_tests(MODULES[module].read_text(), str(MODULES[module]))
    assert not found, (
        f"{module} tests a kernel workspace/model against None at lines {found}: ask "
        "coop_dynamics.dynamics.backend.backend_for(system) instead"
    )


def test_the_backend_guard_finds_a_workspace_test():
    """The check above can fail: planted dispatches are found, ordinary None tests are not."""
    planted = (
        "ws = workspace_for(system)\nif ws is not None:\n    pass\n"
        "if self._ws is None:\n    pass\n"
        "if workspace_for(system) is None:\n    pass\n"
        "x = 1 if integ.kernel is not None else 2\n"
        "model = model_for(system)\nif model is None:\n    pass\n"
    )
    assert _kernel_none_tests(planted) == [2, 4, 6, 8, 10]
    assert _kernel_none_tests("if on_rows is not None:\n    pass\nif news is None:\n    pass\n") == []
