"""The package's layers (docs/architecture.md): imports point down only, with no circle, lazy imports
(inside functions) counted like the others. Read from the source with ``ast``; nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "evstereo"

#: Each part of the package and its layer: a part may import its own layer and those below.
LAYERS = {
    "basics": 0,
    "events": 1,
    "data": 2,
    "synthetic": 3,
    "models": 4,
    "losses": 4,
    "metrics": 4,
    "baselines": 4,
    "proxy": 4,
    "guidance": 4,
    "experiment": 5,
    "inference": 6,
    "training": 6,
    "apps": 7,
    "stream": 8,
    "commands": 8,
    "cli": 9,
    "__main__": 10,
}
#: Single-module parts of the package root that are layers of their own; every other root module
#: (config, io_utils, locking, calibration, ...) is a basic.
ROOT_PARTS = {"baselines", "proxy", "guidance", "stream", "cli", "__main__"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py")}


def imported_modules(name: str, source: str | None = None) -> set[str]:
    """The package modules that module ``name`` (its file, or ``source``) imports anywhere: at the
    top level or inside functions."""
    path = MODULES.get(name, PACKAGE / "_.py")
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source)):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            submodules = [f"{base}.{alias.name}" for alias in node.names]
            targets = [m if m in MODULES else base for m in submodules]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def part_of(name: str) -> str:
    parts = name.split(".")
    if len(parts) == 1:
        return "basics"
    if len(parts) == 2 and parts[1] not in ROOT_PARTS and MODULES[name].name != "__init__.py":
        return "basics"
    return parts[1]


GRAPH = {name: imported_modules(name) for name in MODULES}


def test_every_part_of_the_package_has_a_layer():
    assert {part_of(name) for name in MODULES} <= set(LAYERS)


def test_imports_point_down_only():
    upward = [
        f"{name} ({part_of(name)}) imports {target} ({part_of(target)})"
        for name, targets in GRAPH.items()
        for target in targets
        if LAYERS[part_of(target)] > LAYERS[part_of(name)]
    ]
    assert not upward, "\n".join(upward)


def test_models_import_nothing_above_them():
    above = [
        f"{name} imports {target}"
        for name, targets in GRAPH.items()
        if part_of(name) == "models"
        for target in targets
        if part_of(target) not in ("basics", "models")
    ]
    assert not above, "\n".join(above)


def test_no_import_circle():
    """No module reaches itself through its imports (a package's ``__init__`` counts as a module)."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = "open"
        stack.append(name)
        for target in sorted(GRAPH[name]):
            if state.get(target) == "open":
                return stack[stack.index(target) :] + [target]
            if target not in state and (circle := visit(target)):
                return circle
        state[name] = "done"
        stack.pop()
        return None

    for name in sorted(GRAPH):
        if name not in state and (circle := visit(name)):
            pytest.fail("import circle: " + " -> ".join(circle))


def test_the_checker_sees_lazy_and_relative_imports():
    source = "def f():\n    from evstereo.cli import main\n    from ..config import ConfigError\n"
    assert imported_modules("evstereo.models.example", source) == {"evstereo.cli", "evstereo.config"}


def _numba_decorators(tree: ast.Module) -> set[str]:
    """Module-level names bound to ``numba.njit(...)`` / ``numba.jit(...)`` (``_jit = numba.njit(cache=True)``)."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            target = node.value.func
            if isinstance(target, ast.Attribute) and target.attr in ("njit", "jit"):
                names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _is_numba_kernel(node: ast.FunctionDef, aliases: set[str]) -> bool:
    """Compiled by numba (``@numba.njit(...)`` or an alias of it): nopython code takes arrays and
    numbers, not the option objects that keep other functions' signatures short."""
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        if isinstance(target, ast.Attribute) and target.attr in ("njit", "jit"):
            return True
        if isinstance(target, ast.Name) and target.id in aliases:
            return True
    return False


def test_no_function_takes_more_than_ten_parameters():
    long = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text())
        aliases = _numba_decorators(tree)
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or _is_numba_kernel(
                node, aliases
            ):
                continue
            args = node.args
            names = [a.arg for a in (*args.posonlyargs, *args.args, *args.kwonlyargs)]
            names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
            count = len(names) - (names[:1] in (["self"], ["cls"]))
            if count > 10:
                long.append(f"{name}.{node.name}: {count} parameters")
    assert not long, "\n".join(long)
