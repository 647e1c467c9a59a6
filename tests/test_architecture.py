"""The shape of the package (ARCHITECTURE.md): no import cycle, small modules, short functions.

The layer contracts themselves are import-linter's (`lint-imports`, run by `make test`); these checks read the source
with `ast`, so they also see imports inside functions, which the layers allow but a cycle must not use.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "aam_mujoco"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
HOT_PATHS: set[str] = set()  # none now: the per-physics-step controller (hold, thrusts) fits the limit
MAX_DOCSTRING_LINES = 15     # a module docstring says what the module does and where to look (derivations: docs/)
TOP_LEVEL = {"__init__.py", "_version.py"}   # everything else lives in a package of its layer


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, node: ast.ImportFrom | ast.Import, known: dict[str, Path]) -> set[str]:
    """The aam_mujoco modules an import statement names (a `from pkg import name` names pkg.name if it is a module)."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in known}
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    names = {f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in known}
    return names | ({target} if target in known and len(names) < len(node.names) else set())


def _graph() -> dict[str, set[str]]:
    known = _modules()
    graph = {}
    for module, path in known.items():
        tree = ast.parse(path.read_text())
        deps: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _resolve(module, path.name == "__init__.py", node, known)
        graph[module] = deps - {module}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle_between_modules_even_inside_functions() -> None:
    graph = _graph()
    assert "aam_mujoco.flight.runner" in graph["aam_mujoco.twin.guided_run"]      # the scanner sees imports
    assert _cycle(graph) is None, f"import cycle: {' -> '.join(_cycle(graph))}"


def test_no_module_over_the_size_limit() -> None:
    big = {m: n for m, p in _modules().items() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert big == {}


def test_no_function_over_the_length_limit_except_the_hot_paths() -> None:
    long = {}
    for module, path in _modules().items():
        tree = ast.parse(path.read_text())
        for parent in ast.walk(tree):
            for node in ast.iter_child_nodes(parent):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    prefix = f"{module}.{parent.name}" if isinstance(parent, ast.ClassDef) else module
                    name = f"{prefix}.{node.name}"
                    length = node.end_lineno - node.lineno + 1
                    if length > MAX_FUNCTION_LINES and name not in HOT_PATHS:
                        long[name] = length
    assert long == {}


def _docstring_lines(path: Path) -> int | None:
    doc = ast.get_docstring(ast.parse(path.read_text()))
    return None if doc is None else len(doc.strip().splitlines())


def test_docstring_line_count_counts_the_text_between_the_quotes(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text('"""One.\n\nTwo,\n    three.\n"""\nx = 1\n')
    (tmp_path / "b.py").write_text("x = 1\n")
    assert _docstring_lines(tmp_path / "a.py") == 4 and _docstring_lines(tmp_path / "b.py") is None


def test_every_module_has_a_short_docstring() -> None:
    lines = {m: _docstring_lines(p) for m, p in _modules().items()}
    assert [m for m, n in lines.items() if n is None] == []
    long = {m: n for m, n in lines.items() if n > MAX_DOCSTRING_LINES}
    assert long == {}, "move the text to a docs/ page and link it from the docstring"


def test_the_package_has_no_module_at_its_top_level_but_init_and_version() -> None:
    top = {p.name for p in PACKAGE.iterdir() if p.suffix == ".py" or (p.is_dir() and not (p / "__init__.py").exists()
                                                                     and p.name != "__pycache__")}
    assert top == TOP_LEVEL
