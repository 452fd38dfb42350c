"""sim/ is a DAG of modules: no import circle, and no import of a sibling hidden in a function."""

import ast
import graphlib
from pathlib import Path

import ardemo.sim

SIM = Path(ardemo.sim.__file__).parent


def _sibling_imports(tree: ast.AST):
    """(module, inside a function) for every ``from .x import ...`` / ``from . import x``."""
    out = []

    def visit(node, in_func):
        for child in ast.iter_child_nodes(node):
            f = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom) and child.level == 1:
                names = [child.module.split(".")[0]] if child.module else [a.name for a in child.names]
                out.extend((n, f) for n in names)
            visit(child, f)

    visit(tree, False)
    return out


def test_sim_modules_form_a_dag_with_every_arrow_at_module_level():
    graph, hidden = {}, []
    for path in sorted(SIM.glob("*.py")):
        imports = _sibling_imports(ast.parse(path.read_text()))
        hidden += [f"{path.stem} -> {m}" for m, in_func in imports if in_func]
        graph[path.stem] = {m for m, _ in imports} - {path.stem}
    assert len(graph) >= 9 and graph["video"] >= {"replay", "render"}  # the walk saw the real files
    assert hidden == []
    order = list(graphlib.TopologicalSorter(graph).static_order())  # raises CycleError on a circle
    assert order.index("criteria") < order.index("replay") < order.index("video") < order.index("batch")
