"""The package's shape: no import cycle between modules (issue 26, item 4).

Every ``import`` of every module is counted, those inside functions too (an import put
off to call time is still a dependency, and a cycle through one is only a cycle that
happens later): the modules of ``hopper_rt``, ``drivers`` and ``replay`` with the imports
between them must form no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hopper_rt", "drivers", "replay")


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of ``modules`` that module ``name`` imports."""
    def known(dotted: str) -> str | None:
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {known(alias.name) for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            for alias in node.names:  # `from pkg import module` imports the module
                full = f"{base}.{alias.name}"
                found.add(full if full in modules else known(base))
    return {m for m in found if m is not None and m != name}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


def test_no_module_imports_itself_through_others():
    """Before: mcaplog.chunks <-> mcaplog.scan (DamagedChunk), calibration.procedure <->
    calibration.transient (HopSession and a private _Fault)."""
    modules = _modules()
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    assert len(graph) > 100  # the walk found the package
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_every_public_class_name_is_unique():
    """Before: two classes named Sink (the loop's protocol, the writer's file side) and
    two named SteadyPoint (the calibration's, the sim fidelity's); a protocol message
    class was named plain Error."""
    seen: dict[str, list[str]] = {}
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                seen.setdefault(node.name, []).append(name)
    assert {k: v for k, v in seen.items() if len(v) > 1} == {}
    assert "Error" not in seen


# --- layers point down --------------------------------------------------------------------

#: Each module's layer, by the longest prefix listed; a module may import its own layer
#: and those below (docs/architecture.md, "Layers"). Backends are a layer of their own
#: that sees only the foundations and the device interface.
LAYERS: dict[str, int] = {
    # 0 foundations: errors, inputs and outputs, config, records, geometry
    "hopper_rt": 0, "hopper_rt.errors": 0, "hopper_rt.inputs": 0, "hopper_rt.atomic": 0,
    "hopper_rt.stdout": 0, "hopper_rt.held_signals": 0, "hopper_rt.kinematics": 0,
    "hopper_rt.config": 0, "hopper_rt.records": 0, "hopper_rt.environment": 0,
    "hopper_rt.provenance": 0, "hopper_rt.derived": 0, "hopper_rt.realtime": 0,
    # ... and the backends' own config tables, leaves of declarations (Config holds them)
    "drivers.sim.settings": 0, "drivers.serial.settings": 0,
    # 1 the device interface: one Backend, its records, capabilities, the registry
    "drivers": 1,
    # 2 the controller and what it is judged by, free of I/O
    "hopper_rt.control": 2, "hopper_rt.demand": 2, "hopper_rt.yardstick": 2,
    "hopper_rt.metrics": 2, "hopper_rt.section3": 2, "hopper_rt.scenario": 2,
    "hopper_rt.instrument": 2,
    # 3 the backends
    "drivers.mock": 3, "drivers.sim": 3, "drivers.serial": 3,
    # 4 the tick and the log
    "hopper_rt.loop": 4, "hopper_rt.mcaplog": 4, "hopper_rt.plots": 4,
    # 5 one session: log, backend, controller, loop
    "hopper_rt.session": 5,
    # 6 the commands' work
    "hopper_rt.run": 6, "hopper_rt.calibration": 6, "hopper_rt.sweep": 6, "replay": 6,
    "hopper_rt.executor": 6, "hopper_rt.identify": 6,
    # 7 the command line and the benchmarks
    "hopper_rt.cli": 7, "hopper_rt.__main__": 7, "hopper_rt.bench": 7,
}
BACKENDS = ("drivers.mock", "drivers.sim", "drivers.serial")


def _layer(module: str) -> tuple[str, int]:
    prefix = module
    while prefix not in LAYERS:
        prefix = prefix.rpartition(".")[0]
        assert prefix, f"{module}: in no layer of LAYERS (add it)"
    return prefix, LAYERS[prefix]


def _upward_imports() -> list[str]:
    modules = _modules()
    wrong = []
    for name, path in sorted(modules.items()):
        home, layer = _layer(name)
        for dep in sorted(_imports(name, path, modules)):
            _, dep_layer = _layer(dep)
            if dep_layer > layer:
                wrong.append(f"{name} (layer {layer}) imports {dep} (layer {dep_layer})")
            elif home in BACKENDS and dep_layer == 2:
                wrong.append(f"backend {name} imports the controller's {dep}")
    return wrong


def test_layers_point_down():
    """Before: drivers/sim/fidelity.py took the leg's kinematics from the controller, and
    the controller, estimator and safety sat beside the commands instead of in control/."""
    assert _upward_imports() == []


def test_the_layer_rule_sees_an_upward_import(monkeypatch):
    real = _imports

    def with_one_more(name, path, modules):
        found = real(name, path, modules)
        return found | {"hopper_rt.session"} if name == "hopper_rt.loop" else found

    monkeypatch.setattr(f"{__name__}._imports", with_one_more)
    assert _upward_imports() == [
        "hopper_rt.loop (layer 4) imports hopper_rt.session (layer 5)"]


def test_every_package_of_the_tree_is_in_the_wheel():
    """pyproject lists its packages by name: a new package left off the list is missing
    from a plain (non-editable) install, as hopper_rt.identify was from CI's first run
    (ModuleNotFoundError), while an editable install hid it."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(p.parent.relative_to(root).parts)
             for top in ("hopper_rt", "drivers", "replay")
             for p in (root / top).rglob("__init__.py")}
    assert found - listed == set()
