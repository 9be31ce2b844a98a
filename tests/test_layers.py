"""The project's import graph: no cycles, no import from a higher layer.

Every ``import`` counts, those inside functions too (a lazy import is still a tie).
Layers, bottom up: ``lopal`` (the method); the environments (``lopal_envs`` but its
studies, videos, dataset export and CLIs); the studies (``lopal_envs.experiments``),
videos, dataset export and ``lopal_baselines``; the command lines on top (nothing that
is not a CLI imports one).
"""

import ast
from pathlib import Path

ROOT = Path(__file__).parents[1]
PACKAGES = ("lopal", "lopal_envs", "lopal_baselines")
STUDIES = ("lopal_envs.experiments", "lopal_envs.video", "lopal_envs.datasets",
           "lopal_baselines")


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages."""
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _imports(name: str, path: Path, known: set) -> set[str]:
    """The project modules that module ``name`` imports (itself and its parents aside)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parts + ([base] if base else []))
            targets += [base] + [f"{base}.{a.name}" for a in node.names]
    out = set()
    for target in targets:
        while target and target not in known:  # a name inside a module: the module
            target = target.rpartition(".")[0]
        if target and target != name and not name.startswith(target + "."):
            out.add(target)
    if path.name == "__init__.py":  # a package's face for its own modules is no tie
        out = {t for t in out if not t.startswith(name + ".")}
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, set(modules)) for name, path in modules.items()}


def _is_cli(module: str) -> bool:
    return ".cli" in module or module.endswith((".train", ".cli"))


def _layer(module: str) -> int:
    if module == "lopal" or module.startswith("lopal."):
        return 0
    if _is_cli(module):
        return 3
    if module.startswith(STUDIES):
        return 2
    return 1


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, found = {}, {}, set(), [], []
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
                    found.append(sorted(component))
    return found


def test_the_graph_sees_function_level_and_relative_imports():
    graph = _graph()
    assert "lopal_envs.pipe.render" in graph["lopal_envs.pipe.env"]  # module level
    assert "lopal_envs.car.render" in graph["lopal_envs.car.env"]  # inside a method
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_no_module_imports_from_a_layer_above_its_own():
    upward = sorted(f"{a} -> {b}" for a, targets in _graph().items() for b in targets
                    if _layer(b) > _layer(a))
    assert upward == []
