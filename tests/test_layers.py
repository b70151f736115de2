"""The import rule of docs/architecture.md: layers point one way and no imports go round in a circle.

Every module of `absorber_ros`, `plant_node` and `controller_node` is parsed (ast, so imports inside
functions count, and so does ``importlib.import_module`` with a literal or ``f"{__name__}.x"``
name). A module may import its own layer and the layers below it, never one above; no two units
(the entries of `LAYERS`) and no two modules may import each other, directly or round a cycle.

`KNOWN_VIOLATIONS` is a ratchet: it must equal what is found. A new violation fails; so does a
fixed one, until its entry is deleted here.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("absorber_ros", "plant_node", "controller_node")

LAYERS: tuple[tuple[str, ...], ...] = (
    # core (ROS-free)
    ("absorber_ros", "absorber_ros.errors", "absorber_ros.summary", "absorber_ros.trace", "absorber_ros.lifeline",
     "absorber_ros.assembly", "absorber_ros.paths", "absorber_ros.forcelaw", "absorber_ros.signals"),
    ("absorber_ros.params", "absorber_ros.scenario_file"),
    ("absorber_ros.physics",),
    ("absorber_ros.topics",),
    ("absorber_ros.recording",),
    ("absorber_ros.oracle", "absorber_ros.metrics"),
    ("absorber_ros.control",),
    ("absorber_ros.impact_run", "absorber_ros.passive_run"),
    ("absorber_ros.sim", "absorber_ros.tuning", "absorber_ros.session", "absorber_ros.safety",
     "absorber_ros.provenance"),
    ("absorber_ros.analysis",),
    ("absorber_ros.live", "absorber_ros.layouts"),
    ("absorber_ros.campaign",),
    # ROS adapters
    ("absorber_ros.ros",),
    # nodes / CLI
    ("plant_node", "controller_node"),
    ("absorber_ros.launcher", "absorber_ros.run_recording"),
    ("absorber_ros.commands",),
    ("absorber_ros.cli", "absorber_ros.__main__"),
)
"""Lowest first. Each entry is a unit: a module, or a package with everything under it. The package
root ``absorber_ros`` (its ``__init__``) is a unit of its own. docs/architecture.md shows the same."""

KNOWN_VIOLATIONS: frozenset[str] = frozenset()
"""Violations tolerated for now: none. Add one only with a reason, and delete it when it is fixed."""


# ---------------------------------------------------------------- the import graph
def module_files() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = p
    return out


def _resolve_from(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _dynamic_target(mod: str, call: ast.Call) -> str | None:
    """``importlib.import_module("a.b")`` or ``import_module(f"{__name__}.b")``; None if not one."""
    f = call.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
    if name != "import_module" or not call.args:
        return None
    arg = call.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and len(arg.values) == 2:
        head, tail = arg.values
        if (isinstance(head, ast.FormattedValue) and isinstance(head.value, ast.Name)
                and head.value.id == "__name__" and isinstance(tail, ast.Constant)):
            return mod + str(tail.value)
    return None


def imports_of(mod: str, path: Path, known: Iterable[str]) -> set[str]:
    """The project modules `mod` imports, anywhere in its source."""
    known = set(known)
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()

    def add(target: str) -> None:
        if target.split(".")[0] not in PACKAGES:
            return
        while target and target not in known:  # `import a.b.c` of a name inside a module
            target = target.rpartition(".")[0]
        if target and target != mod:
            out.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_from(mod, is_pkg, node)
            for a in node.names:
                sub = f"{base}.{a.name}"
                add(sub if sub in known else base)
        elif isinstance(node, ast.Call):
            target = _dynamic_target(mod, node)
            if target:
                add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    return {m: imports_of(m, p, files) for m, p in files.items()}


# ---------------------------------------------------------------- layers and cycles
def unit_of(mod: str) -> str:
    """The `LAYERS` entry `mod` belongs to (the longest matching one)."""
    best = ""
    for layer in LAYERS:
        for unit in layer:
            inside = mod == unit or (unit not in PACKAGES[:1] and mod.startswith(unit + "."))
            if inside and len(unit) > len(best):
                best = unit
    assert best, f"module {mod} has no layer: add it (or its package) to LAYERS and docs/architecture.md"
    return best


LEVEL = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm; components with more than one node, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def cycle_edges(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """The edges that lie on a cycle (both ends in one strongly connected component)."""
    comp = {v: i for i, c in enumerate(strongly_connected(graph)) for v in c}
    return {(a, b) for a, deps in graph.items() for b in deps if a in comp and comp[a] == comp.get(b)}


def violations(graph: dict[str, set[str]]) -> set[str]:
    """'up: mod -> dep' (into a higher layer), 'unit cycle: A -> B' (an import between units on a cycle),
    'module cycle: a -> b' (an import on a cycle of modules of one unit)."""
    found: set[str] = set()
    units: dict[str, set[str]] = defaultdict(set)
    for mod, deps in graph.items():
        u = unit_of(mod)
        for dep in deps:
            d = unit_of(dep)
            if LEVEL[d] > LEVEL[u]:
                found.add(f"up: {mod} -> {dep}")
            if d != u:
                units[u].add(d)
    found |= {f"unit cycle: {a} -> {b}" for a, b in cycle_edges(units)}
    found |= {f"module cycle: {a} -> {b}" for a, b in cycle_edges(graph) if unit_of(a) == unit_of(b)}
    return found


# ---------------------------------------------------------------- the tests
def test_every_module_has_a_layer_and_every_layer_entry_exists() -> None:
    graph = import_graph()
    for mod in graph:
        unit_of(mod)
    for layer in LAYERS:
        for unit in layer:
            assert unit in graph, f"LAYERS names {unit}, which is not a module or package any more"


def test_imports_point_down_and_do_not_go_round() -> None:
    found = violations(import_graph())
    new = sorted(found - KNOWN_VIOLATIONS)
    fixed = sorted(KNOWN_VIOLATIONS - found)
    msg = []
    if new:
        msg.append("new layer violations (see docs/architecture.md for what may import what):\n  " + "\n  ".join(new))
    if fixed:
        msg.append("no longer found (fixed?): delete these entries from KNOWN_VIOLATIONS in tests/test_layers.py:\n  "
                   + "\n  ".join(fixed))
    assert not msg, "\n".join(msg)


def test_layers_in_docs_are_the_same_as_here() -> None:
    """docs/architecture.md lists the layers, lowest first, one line each, in a block this test reads."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    start, end = "<!-- layers: begin -->", "<!-- layers: end -->"
    assert start in text and end in text, "docs/architecture.md lost its layer list markers"
    block = text.split(start, 1)[1].split(end, 1)[0]
    rows = [ln.strip() for ln in block.strip().strip("`").strip().splitlines() if ln.strip()]
    documented = [tuple(u.strip() for u in r.split(":", 1)[1].split(",")) for r in rows]
    assert documented == list(LAYERS), "docs/architecture.md's layer list differs from LAYERS in tests/test_layers.py"


# ---------------------------------------------------------------- the checker checks itself
def test_checker_finds_an_upward_import_and_cycles() -> None:
    graph = {
        "absorber_ros.params": {"absorber_ros.sim"},  # up
        "absorber_ros.sim": {"absorber_ros.params"},
        "absorber_ros.physics.a": {"absorber_ros.physics.b"},
        "absorber_ros.physics.b": {"absorber_ros.physics.a"},  # module cycle inside one unit
        "absorber_ros.oracle": {"absorber_ros.metrics"},
        "absorber_ros.metrics": {"absorber_ros.oracle"},  # unit cycle inside one layer
    }
    found = violations(graph)
    assert found == {
        "up: absorber_ros.params -> absorber_ros.sim",
        "unit cycle: absorber_ros.params -> absorber_ros.sim",
        "unit cycle: absorber_ros.sim -> absorber_ros.params",
        "module cycle: absorber_ros.physics.a -> absorber_ros.physics.b",
        "module cycle: absorber_ros.physics.b -> absorber_ros.physics.a",
        "unit cycle: absorber_ros.oracle -> absorber_ros.metrics",
        "unit cycle: absorber_ros.metrics -> absorber_ros.oracle",
    }
    assert violations({"absorber_ros.sim": {"absorber_ros.params", "absorber_ros.physics.plant"}}) == set()


def test_parser_sees_function_level_relative_and_dynamic_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text(
        "import importlib\n"
        "from .metrics import json_clean\n"
        "from . import sim\n"
        "def f():\n"
        "    from .control.base import ControllerConfig\n"
        "    import absorber_ros.physics.plant\n"
        "    importlib.import_module(f'{__name__}.strategies')\n"
        "    importlib.import_module('absorber_ros.tuning')\n"
        "import numpy\n"
    )
    known = {"absorber_ros", "absorber_ros.metrics", "absorber_ros.sim", "absorber_ros.control",
             "absorber_ros.control.base", "absorber_ros.physics", "absorber_ros.physics.plant",
             "absorber_ros.cli.strategies", "absorber_ros.tuning", "absorber_ros.cli"}
    got = imports_of("absorber_ros.cli", src, known)
    assert got == {"absorber_ros.metrics", "absorber_ros.sim", "absorber_ros.control.base",
                   "absorber_ros.physics.plant", "absorber_ros.cli.strategies", "absorber_ros.tuning"}


def test_private_rclpy_only_in_the_guarded_module() -> None:
    """Issue 12: rclpy's private API (`_rclpy_pybind11`, `implementation_singleton`) only in ros/fastwait.py."""
    guarded = ROOT / "absorber_ros" / "ros" / "fastwait.py"
    private = ("_rclpy_pybind11", "implementation_singleton", "rclpy._")
    offenders = [str(p.relative_to(ROOT)) for p in module_files().values()
                 if p != guarded and any(w in p.read_text() for w in private)]
    assert offenders == []
