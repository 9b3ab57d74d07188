"""The import graph of ``src/anyimagenav``, read from the source with ``ast`` (nothing imported).

Three rules, the same as ``docs/architecture.md``:

1. No cycles between modules. Every ``import`` counts, also one inside a function
   (a lazy import still ties the two modules together); only imports under
   ``if TYPE_CHECKING:`` are not edges (they never run).
2. Lower layers never import higher ones: :data:`LAYERS` is the table, from the
   ground up. A module may import its own layer and any layer of a lower rank;
   layers of the same rank stand beside each other and never import each other.
3. ``import anyimagenav.agent`` loads no evaluation, simulator, picture or
   application code, through any chain of module-level imports.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ARCHITECTURE_PAGE = SRC.parent / "docs" / "architecture.md"
ROOT = "anyimagenav"

Graph = Mapping[str, frozenset[str]]


@dataclass(frozen=True)
class Layer:
    """One row of the layer table."""

    name: str
    rank: int
    """0 is the ground; a module may import layers of a lower rank (and its own layer)."""
    modules: tuple[str, ...]
    """Packages (with everything under them) or single modules; the root package matches alone."""


LAYERS: tuple[Layer, ...] = (
    Layer(
        "vocabulary",
        0,
        (
            ROOT,
            f"{ROOT}.errors",
            f"{ROOT}.types",
            f"{ROOT}.actions",
            f"{ROOT}._validate",
            f"{ROOT}._optional",
            f"{ROOT}.overrides",
        ),
    ),
    Layer("geometry", 1, (f"{ROOT}.geometry",)),
    Layer("backends", 2, (f"{ROOT}.backends", f"{ROOT}.testing")),
    Layer(
        "components",
        3,
        (f"{ROOT}.mapping", f"{ROOT}.exploration", f"{ROOT}.planning", f"{ROOT}.localization"),
    ),
    Layer("navigation", 4, (f"{ROOT}.navigation",)),
    Layer("agent", 5, (f"{ROOT}.agent",)),
    Layer("sim", 5, (f"{ROOT}.sim",)),
    Layer("eval", 6, (f"{ROOT}.eval",)),
    Layer("viz", 6, (f"{ROOT}.viz",)),
    Layer("apps", 7, (f"{ROOT}.apps",)),
    Layer("cli", 8, (f"{ROOT}.cli",)),
)
"""DESIGN.md section 7 as a table, from the ground up (docs/architecture.md draws it)."""

AGENT_NEVER_LOADS = (f"{ROOT}.eval", f"{ROOT}.sim", f"{ROOT}.viz", f"{ROOT}.apps", f"{ROOT}.cli")
"""What ``import anyimagenav.agent`` must not load, directly or through anything it imports."""

KNOWN_SIM_CYCLES: dict[str, frozenset[str]] = {}
"""The only cycles tolerated, by name: a cycle passes if all its modules lie in one entry."""


# --- reading the graph ------------------------------------------------------------------


def module_name(path: Path, src: Path) -> str:
    """``src/anyimagenav/eval/episode.py`` -> ``anyimagenav.eval.episode``."""
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, *, module_level_only: bool) -> Iterable[ast.Import | ast.ImportFrom]:
    """Import statements that run, skipping ``if TYPE_CHECKING:`` bodies (their ``else`` runs)."""

    def walk(node: ast.AST) -> Iterable[ast.Import | ast.ImportFrom]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    yield from walk(ast.Module(body=[sub], type_ignores=[]))
            elif module_level_only and isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)
            ):
                continue
            else:
                yield from walk(child)

    return walk(tree)


def _targets(
    node: ast.Import | ast.ImportFrom, here: str, is_package: bool, modules: Iterable[str]
) -> Iterable[str]:
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield alias.name
        return
    base = node.module or ""
    if node.level:
        package = here if is_package else here.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        # "from pkg import submodule" imports the submodule; "from pkg import name", pkg.
        yield sub if sub in modules else base


def build_graph(src: Path = SRC, *, module_level_only: bool = False) -> dict[str, frozenset[str]]:
    """Module -> the project modules it imports, from the source text alone.

    ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to
    ``pkg`` (as grimp and import-linter read it; that importing ``pkg.name`` also runs
    ``pkg/__init__.py`` is :func:`loaded_by`'s business). With ``module_level_only``,
    imports inside functions are left out (what importing the module runs).
    """
    files = {module_name(p, src): p for p in sorted(src.glob(f"{ROOT}/**/*.py"))}
    graph: dict[str, frozenset[str]] = {}
    for mod, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        edges: set[str] = set()
        for node in _imports(tree, module_level_only=module_level_only):
            for target in _targets(node, mod, path.name == "__init__.py", files):
                if target in files and target != mod:
                    edges.add(target)
        graph[mod] = frozenset(edges)
    return graph


# --- the three rules --------------------------------------------------------------------


def find_cycles(graph: Graph) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found, key=sorted)


def layer_of(module: str, layers: Iterable[Layer] = LAYERS) -> Layer | None:
    """The layer whose entry names ``module`` most precisely (the root package only alone)."""
    best: tuple[int, Layer] | None = None
    for layer in layers:
        for entry in layer.modules:
            hit = module == entry or (entry != ROOT and module.startswith(entry + "."))
            if hit and (best is None or len(entry) > best[0]):
                best = (len(entry), layer)
    return None if best is None else best[1]


def upward_edges(graph: Graph, layers: Iterable[Layer] = LAYERS) -> list[tuple[str, str]]:
    """Imports from a layer into a higher one or into a layer beside it (same rank)."""
    layers = tuple(layers)
    bad: list[tuple[str, str]] = []
    for src_mod, targets in sorted(graph.items()):
        a = layer_of(src_mod, layers)
        for dst in sorted(targets):
            b = layer_of(dst, layers)
            if a is None or b is None or a == b:
                continue
            if b.rank >= a.rank:
                bad.append((src_mod, dst))
    return bad


def loaded_by(graph: Graph, start: str) -> set[str]:
    """Everything importing ``start`` runs: module-level edges, and each module's packages."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        todo.extend(graph.get(mod, ()))
        parent = mod.rpartition(".")[0]
        if parent:
            todo.append(parent)  # importing pkg.mod runs pkg/__init__.py first
    return seen


def _within(module: str, packages: Iterable[str]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _allowed(cycle: frozenset[str]) -> bool:
    return any(cycle <= known for known in KNOWN_SIM_CYCLES.values())


# --- the house --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def graph() -> dict[str, frozenset[str]]:
    g = build_graph()
    assert f"{ROOT}.agent.agent" in g and f"{ROOT}.eval.episode" in g  # the source was read
    return g


def test_no_cycles_between_modules(graph: Graph) -> None:
    cycles = [sorted(c) for c in find_cycles(graph) if not _allowed(c)]
    assert not cycles, f"import cycles (lazy imports count): {cycles}"


def test_the_known_sim_cycles_still_exist_so_the_allow_list_stays_honest(graph: Graph) -> None:
    # The allow-list is empty since sim/ was split; an entry added later must name a
    # cycle that exists, or be removed.
    cycles = find_cycles(graph)
    stale = [name for name, known in KNOWN_SIM_CYCLES.items() if not any(c & known for c in cycles)]
    assert not stale, f"no cycle left in {stale}: remove the entry from KNOWN_SIM_CYCLES"


def test_every_module_has_a_layer(graph: Graph) -> None:
    homeless = sorted(m for m in graph if layer_of(m) is None)
    assert not homeless, f"modules missing from LAYERS (docs/architecture.md too): {homeless}"


def test_lower_layers_never_import_higher_ones(graph: Graph) -> None:
    bad = [
        f"{a} ({layer_of(a).name}) -> {b} ({layer_of(b).name})"  # type: ignore[union-attr]
        for a, b in upward_edges(graph)
    ]
    assert not bad, "imports that run up or sideways:\n" + "\n".join(bad)


def test_importing_the_agent_loads_no_eval_sim_viz_apps_or_cli() -> None:
    module_level = build_graph(module_level_only=True)
    loaded = loaded_by(module_level, f"{ROOT}.agent")
    assert f"{ROOT}.agent.agent" in loaded and f"{ROOT}.planning.safe_fmm" in loaded
    bad = sorted(m for m in loaded if _within(m, AGENT_NEVER_LOADS))
    assert not bad, f"import anyimagenav.agent loads {bad}"


def test_importing_the_agent_in_a_fresh_interpreter_agrees() -> None:
    # The same rule, run for real (it also sees importlib and __import__, which ast cannot).
    code = (
        "import json, sys; import anyimagenav.agent; "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('anyimagenav'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    loaded = json.loads(out.stdout)
    assert f"{ROOT}.agent.agent" in loaded
    assert [m for m in loaded if _within(m, AGENT_NEVER_LOADS)] == []


def test_the_architecture_page_shows_the_same_table() -> None:
    rows = re.findall(
        r"^\| (\d+) \| (\w+) \| ((?:`[\w.]+`(?:, )?)+) \|", ARCHITECTURE_PAGE.read_text(), re.M
    )
    page = {(int(rank), name, tuple(re.findall(r"`([\w.]+)`", mods))) for rank, name, mods in rows}
    assert page == {(layer.rank, layer.name, layer.modules) for layer in LAYERS}


# --- the checks can fail ----------------------------------------------------------------


def test_a_synthetic_cycle_is_found() -> None:
    g = {
        "a": frozenset({"b"}),
        "b": frozenset({"c"}),
        "c": frozenset({"a", "d"}),
        "d": frozenset(),
        "e": frozenset({"f"}),
        "f": frozenset({"e"}),
    }
    assert find_cycles(g) == [frozenset({"a", "b", "c"}), frozenset({"e", "f"})]
    assert find_cycles({"a": frozenset({"b"}), "b": frozenset()}) == []


def test_lazy_imports_are_edges_and_type_checking_imports_are_not(tmp_path: Path) -> None:
    pkg = tmp_path / ROOT
    (pkg / "agent").mkdir(parents=True)
    (pkg / "eval").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "agent" / "__init__.py").write_text("from anyimagenav.agent.core import Agent\n")
    (pkg / "agent" / "core.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from anyimagenav.eval.report import Report\n"
        "class Agent:\n"
        "    def score(self):\n"
        "        from anyimagenav.eval import report\n"
        "        return report\n"
    )
    (pkg / "eval" / "__init__.py").write_text("")
    (pkg / "eval" / "report.py").write_text("from ..agent.core import Agent\n")
    g = build_graph(tmp_path)
    assert g[f"{ROOT}.agent.core"] == {f"{ROOT}.eval.report"}  # the lazy one
    assert g[f"{ROOT}.eval.report"] == {f"{ROOT}.agent.core"}  # relative import resolved
    assert find_cycles(g) == [frozenset({f"{ROOT}.agent.core", f"{ROOT}.eval.report"})]
    # At module level (what import runs) the agent does not reach eval: TYPE_CHECKING and
    # the function's import do not run.
    module_level = build_graph(tmp_path, module_level_only=True)
    assert module_level[f"{ROOT}.agent.core"] == frozenset()
    assert not any(m.startswith(f"{ROOT}.eval") for m in loaded_by(module_level, f"{ROOT}.agent"))
    # eval (rank 6) importing the agent (rank 5) is fine; the lazy agent -> eval edge runs up.
    assert upward_edges(g) == [(f"{ROOT}.agent.core", f"{ROOT}.eval.report")]


def test_layers_beside_each_other_may_not_import_each_other() -> None:
    g = {
        f"{ROOT}.agent.x": frozenset({f"{ROOT}.sim.base", f"{ROOT}.mapping.grid"}),
        f"{ROOT}.viz.bev": frozenset({f"{ROOT}.eval.report", f"{ROOT}.sim.base"}),
        f"{ROOT}.types": frozenset({f"{ROOT}.errors"}),
        f"{ROOT}.errors": frozenset({ROOT}),
        ROOT: frozenset({f"{ROOT}.types"}),
    }
    assert upward_edges(g) == [
        (f"{ROOT}.agent.x", f"{ROOT}.sim.base"),
        (f"{ROOT}.viz.bev", f"{ROOT}.eval.report"),
    ]
    assert layer_of(ROOT).name == "vocabulary"  # type: ignore[union-attr]
    assert layer_of(f"{ROOT}.anything_new") is None  # the root does not swallow new modules
