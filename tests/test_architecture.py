"""The shape of the package: no import cycle between the modules of ``rc_offline/``.

Every ``import`` counts, at module level and inside functions alike: an import deferred into
a function still runs, so a cycle hidden that way is still a cycle (defer an import to save
start-up time, never to dodge a cycle). Only ``if TYPE_CHECKING:`` blocks are left out:
they never run. Nodes are rc_offline modules (a package is its ``__init__``); third-party
imports are not nodes. ``from rc_offline.x import y`` is an edge to ``rc_offline.x.y``
when that is a module, else to ``rc_offline.x``.
"""

from __future__ import annotations

import ast
import itertools
from collections.abc import Iterable, Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "rc_offline"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(nodes: Iterable[ast.AST]) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement under ``nodes`` that can run: all but TYPE_CHECKING blocks."""
    for node in nodes:
        if isinstance(node, ast.If) and _is_type_checking(node):
            yield from _imports(node.orelse)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        else:
            yield from _imports(ast.iter_child_nodes(node))


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool,
             known: dict[str, Path]) -> list[str]:
    """The rc_offline modules one import statement imports."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = node.module or ""
        if node.level:  # relative: from the module's package, one level up per extra dot
            package = module.split(".") if is_package else module.split(".")[:-1]
            package = package[:len(package) - (node.level - 1)]
            base = ".".join(package + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                 for a in node.names]
    found = []
    for name in names:
        while name and name not in known:  # `import rc_offline.x.y` of a name in a module
            name = name.rpartition(".")[0]
        if name:
            found.append(name)
    return found


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module: line of the first such import}."""
    known = _modules()
    graph: dict[str, dict[str, int]] = {m: {} for m in known}
    for module, path in known.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in _imports(tree.body):
            for target in _targets(node, module, path.name == "__init__.py", known):
                if target != module:
                    graph[module].setdefault(target, node.lineno)
    return graph


def find_cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle as [a, b, ..., a], or None (depth-first search, white/grey/black)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_no_import_cycle_between_rc_offline_modules():
    graph = import_graph()
    cycle = find_cycle(graph)
    if cycle is not None:
        steps = [f"{a} -> {b} (line {graph[a][b]})" for a, b in itertools.pairwise(cycle)]
        raise AssertionError("import cycle: " + "; ".join(steps) + ". Move the piece to the "
                             "layer it belongs to, or hand it down as a value "
                             "(docs/ARCHITECTURE.md)")


def test_the_walk_sees_function_level_imports_and_skips_type_checking():
    """The guard itself: a cycle through a function-level import is found, one through an
    ``if TYPE_CHECKING:`` import is not."""
    graph = import_graph()
    assert "rc_offline.transfer.rundir" in graph["rc_offline.data.commands"]  # in a function
    assert "rc_offline.cards" not in graph["rc_offline.base_models.mjspec"]  # TYPE_CHECKING
    assert find_cycle({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": 1}, "b": {}}) is None


def test_cards_are_data_and_import_no_mujoco():
    """Loading the card layer costs no MuJoCo import (~0.3 s); a base-model card's check
    against its base's XML imports it on demand."""
    from conftest import run_python

    code = ("import sys, rc_offline.cards as c\nassert 'mujoco' not in sys.modules\n"
            "c.load_robot('arm1'); c.load_task('hopper-forward')\n"
            "assert 'mujoco' not in sys.modules\n"
            "c.load_robot('hopper-v5'); assert 'mujoco' in sys.modules\n")
    done = run_python(code)
    assert done.returncode == 0, done.stderr
