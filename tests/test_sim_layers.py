"""sim/ has no import cycles and no module of it imports the layers above it."""

from __future__ import annotations

import ast
from pathlib import Path

import anyimagenav.sim

SIM = Path(anyimagenav.sim.__file__).parent
ABOVE = ("anyimagenav.agent", "anyimagenav.eval", "anyimagenav.viz", "anyimagenav.apps")


def _imports(path: Path) -> set[str]:
    """Every anyimagenav module ``path`` imports, at any depth (TYPE_CHECKING included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("anyimagenav")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "anyimagenav.sim":
                out |= {f"anyimagenav.sim.{a.name}" for a in node.names}
            elif node.module.startswith("anyimagenav"):
                out.add(node.module)
    return out


def _graph() -> dict[str, set[str]]:
    mods = {f"anyimagenav.sim.{p.stem}": p for p in SIM.glob("*.py") if p.stem != "__init__"}
    return {m: {i for i in _imports(p) if i in mods} for m, p in mods.items()}


def test_sim_modules_import_no_cycle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(n) :], n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_sim_imports_nothing_above_it():
    bad = {p.name: sorted(i for i in _imports(p) if i.startswith(ABOVE)) for p in SIM.glob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_graph_sees_imports_inside_functions():
    # The cycle test is only as good as the graph: render.py imports these lazily.
    assert {"anyimagenav.sim.episode_gen", "anyimagenav.sim.mesh_sim"} <= _graph()[
        "anyimagenav.sim.render"
    ]
