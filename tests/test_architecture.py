"""The tree shows the architecture: imports point down the layers and never in a circle.

Every import statement of ``cfd`` and ``coupling`` counts, those inside functions too (a
function-level import hides a cycle from the interpreter, not from a reader). The layers
are those of the ``coupling`` package docstring; ``cfd`` knows nothing of particles.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cfd", "coupling")

# coupling sub-package -> layer; a module may import from its own layer or below
LAYERS = {"config": 0, "engine": 1, "kernels": 1, "coupler": 2, "driver": 3, "tools": 4}
# same layer, but neither may import the other
APART = {("engine", "kernels"), ("kernels", "engine")}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """Project modules imported anywhere in the file (absolute or relative)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # "from pkg import mod" imports the module pkg.mod when there is one
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def graph() -> dict[str, set[str]]:
    modules = project_modules()
    known = set(modules)
    return {name: imports_of(path, name, known) for name, path in modules.items()}


def layer_of(module: str) -> tuple[str, int] | None:
    parts = module.split(".")
    if parts[0] != "coupling" or len(parts) < 2 or parts[1] not in LAYERS:
        return None
    return parts[1], LAYERS[parts[1]]


def test_cfd_knows_nothing_of_the_coupling_side():
    offenders = {(m, t) for m, targets in graph().items() if m.startswith("cfd")
                 for t in targets if not t.startswith("cfd")}
    assert not offenders, f"cfd imports from outside cfd: {sorted(offenders)}"


def test_imports_point_down_the_layers():
    upward = []
    for module, targets in graph().items():
        source = layer_of(module)
        if source is None:
            continue
        for t in targets:
            target = layer_of(t)
            if t.startswith("coupling") and target is None and t not in ("coupling",):
                upward.append((module, t, "imports the package entry point"))
            elif target is not None and (target[1] > source[1] or (source[0], target[0]) in APART):
                upward.append((module, t, f"layer {source} -> {target}"))
    assert not upward, "imports against the layers:\n" + "\n".join(map(str, upward))


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_no_import_cycles():
    # a package's __init__ re-exporting its own modules is not a cycle of the design
    edges = {m: {t for t in ts if not (m.startswith(t + ".") and project_modules()[t].name == "__init__.py")}
             for m, ts in graph().items()}
    cycle = find_cycle(edges)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checks_catch_what_they_are_for():
    """The graph walk itself: a cycle and an upward import in a made-up graph are found."""
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert layer_of("coupling.kernels.drag") == ("kernels", 1)
    assert layer_of("coupling.tools.cli")[1] > layer_of("coupling.driver.run")[1]
    # the real graph is read: the coupler imports the kernels, the cli the common module
    g = graph()
    assert "coupling.kernels.exchange" in g["coupling.coupler.coupler"]
    assert "coupling.tools.common" in g["coupling.tools.cli"]
