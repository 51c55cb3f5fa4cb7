"""The layout is the architecture: no import cycle, the pure core never reaches the edges.

Walks every module of station/ and drivers/, every import statement (module level and inside
functions, since a cycle hidden in a function is still a cycle), and checks

  - the import graph between the project's modules has no cycle;
  - each package imports only the packages its layer may (docs/architecture.md, "Who may import whom");
  - the core (model, estimation, simulation and the shared value modules) imports no file, serial,
    terminal or viewer library and calls no file or terminal function.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# package -> the project packages it may import (besides itself). "station.<leaf>" names the shared
# value modules at the top of the package.
VALUES = {"station", "station._runtime", "station._aot", "station.constants", "station.errors", "station.params", "station.frames",
          "station.series", "station.rig"}
ALLOWED: dict[str, set[str]] = {
    "values": VALUES,
    "station.swings": VALUES,
    "station.model": VALUES,
    "station.simulation": VALUES | {"station.model"},
    "station.estimation": VALUES | {"station.model", "station.swings"},
    "station.report": VALUES | {"station.estimation"},
    "station.diagnosis": VALUES | {"station.model", "station.estimation", "station.simulation"},
    "station.aircraft": VALUES | {"station.estimation", "station.model", "station.swings"},
    "station.io": VALUES | {"station.model", "station.simulation", "station.estimation", "station.swings",
                            "station.diagnosis", "station.io", "station.aircraft"},
    "station.viz": VALUES | {"station.io", "station.report", "station.estimation", "station.diagnosis"},
    "station.live": VALUES | {"station.io", "station.viz", "station.report", "station.estimation",
                              "station.swings", "station.simulation", "station.diagnosis", "drivers"},
    "station.cli": VALUES | {"station.io", "station.viz", "station.report", "station.estimation",
                             "station.swings", "station.simulation", "station.live", "station.model",
                             "station.diagnosis", "station.aircraft", "drivers"},
    "drivers": set(),
    "station.drivers": {"drivers"},   # the drivers/ folder re-exported under an unambiguous name
    # station._runtime: numba's kernel cache (reads the sources' bytes), BLAS threads; station._aot: the
    # kernels' ahead-of-time twins (builds and loads an extension module in that cache)
    "infrastructure": set(),
}
CORE = ("values", "station.swings", "station.model", "station.simulation", "station.estimation",
        "station.report", "station.diagnosis", "station.aircraft")
# libraries that do file, device, terminal or viewer I/O: the edges' business
IO_LIBRARIES = {"mcap", "rerun", "serial", "click", "tomllib", "pymavlink", "socket", "subprocess",
                "shutil", "tempfile", "sys", "pathlib"}
IO_CALLS = {"open", "print", "input", "read_text", "read_bytes", "write_text", "write_bytes"}
# development-time tool, never imported at run time: it writes generated.py
DEV_TOOLS = {"station.model.derive"}


def _modules() -> dict[str, Path]:
    out = {}
    for root in ("station", "drivers"):
        for path in sorted((REPO / root).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _imports(name: str) -> list[tuple[str, int]]:
    """(imported module or package, line) for every import in the module, relative ones resolved."""
    tree = ast.parse(MODULES[name].read_text(), str(MODULES[name]))
    package = name if _is_package(name) else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            # `from pkg import sub` imports the submodule pkg.sub when there is one
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES]
            out += [(s, node.lineno) for s in subs] or [(mod, node.lineno)]
    return out


def _project(mod: str) -> str | None:
    """The project module an import names (the longest known prefix), or None for a library."""
    parts = mod.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in MODULES:
            return cand
    return None


def _layer(name: str) -> str:
    if name == "drivers" or name.startswith("drivers."):
        return "drivers"
    if name in ("station._runtime", "station._aot"):
        return "infrastructure"
    if name in VALUES:
        return "values"
    parts = name.split(".")
    return ".".join(parts[:2])


def graph() -> dict[str, set[str]]:
    g = {}
    for name in MODULES:
        g[name] = {p for mod, _ in _imports(name) if (p := _project(mod)) is not None and p != name}
    return g


def test_every_module_belongs_to_a_layer():
    unknown = sorted(n for n in MODULES if _layer(n) not in ALLOWED)
    assert not unknown, f"modules outside every layer of docs/architecture.md: {unknown}"


def test_no_import_cycle():
    g = graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(g[n]):
            if state.get(m) == 1:
                cycle = stack[stack.index(m):] + [m]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_follow_the_layers(name):
    layer = _layer(name)
    allowed = ALLOWED[layer] | {layer}
    bad = []
    for mod, line in _imports(name):
        target = _project(mod)
        if target is None:
            continue
        tl = _layer(target)
        if tl == layer or tl in allowed or target in allowed:
            continue
        bad.append(f"line {line}: {mod} ({tl})")
    assert not bad, f"{name} ({layer}) may import only {sorted(allowed)}; found " + "; ".join(bad)


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _layer(n) in CORE and n not in DEV_TOOLS))
def test_the_core_does_no_io(name):
    tree = ast.parse(MODULES[name].read_text())
    bad = []
    for mod, line in _imports(name):
        if _project(mod) is None and mod.split(".")[0] in IO_LIBRARIES:
            bad.append(f"line {line}: imports {mod}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            called = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if called in IO_CALLS:
                bad.append(f"line {node.lineno}: calls {called}()")
    assert not bad, f"{name} is core (pure: arrays and dataclasses in and out); found " + "; ".join(bad)


def test_the_checks_can_fail():
    """The walker sees function-level and relative imports (the cycle once hidden in model/)."""
    imports = dict((m, line) for m, line in _imports("station.estimation.fitting"))
    assert "station.model" in imports and "station.estimation.solver" in imports
    assert _layer("station.io.recording") == "station.io"
    assert "station.io" not in ALLOWED["station.estimation"]
