"""The floors of smplx_jax import only the floors below them (house style: arrows point one way).

Each module's imports are read with ``ast`` (lazy imports inside functions included), so the check needs no import
of the package. Cross-floor imports must also go through the other floor's public ``__init__``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "smplx_jax"
ANYTHING = None
ALLOWED = {
    "model": set(),
    "cameras": {"model"},
    "landmarks": {"model", "cameras"},
    "solvers": {"_records"},
    "fitting": {"model", "cameras", "landmarks", "solvers", "_records"},
    "io": {"model", "cameras", "landmarks"},
    "detect": {"io", "landmarks", "_progress", "_children"},
    "evaluation": {"model", "cameras", "landmarks", "io"},
    "viz": {"model", "cameras", "landmarks"},
    "batch": {"io", "fitting", "_progress", "_children"},
    "cli": ANYTHING,
}
"""Floor -> the other parts of smplx_jax its modules may import (ANYTHING: no restriction)."""
LEAF_MODULES = {"_progress", "_records", "_children"}
"""Top-level modules that sit beside the floors and import nothing of smplx_jax."""


def _modules(floor: str) -> list[Path]:
    return sorted((PACKAGE / floor).rglob("*.py"))


def _module_name(path: Path) -> list[str]:
    """``smplx_jax/io/_npz.py`` -> ["smplx_jax", "io", "_npz"] (a package's ``__init__`` is the package)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path):
    """(line, absolute dotted target) of every import of smplx_jax in a module; ``from X import name`` yields
    ``X.name`` so that importing a submodule by name counts."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module.split(".") if node.module else []
            if node.level:
                base = package[: len(package) - node.level + 1] + base
            for alias in node.names:
                yield node.lineno, ".".join(base + [alias.name])


def _part(target: str) -> str | None:
    """The part of smplx_jax a dotted import target lies in (a floor or a top-level module), None if not ours.

    ``smplx_jax.X`` with X neither a floor nor a module is a name from the package's own ``__init__``: "smplx_jax".
    """
    parts = target.split(".")
    if parts[0] != "smplx_jax":
        return None
    if len(parts) == 1:
        return "smplx_jax"
    if (PACKAGE / parts[1]).is_dir() or (PACKAGE / f"{parts[1]}.py").is_file():
        return parts[1]
    return "smplx_jax"


def _checked_floors() -> list[str]:
    return [floor for floor in ALLOWED if (PACKAGE / floor).is_dir()]


def test_every_module_is_in_a_floor():
    """A new flat module or subpackage would escape the arrows: it must be added to ALLOWED or LEAF_MODULES."""
    known = set(ALLOWED) | LEAF_MODULES | {"__init__", "data", "__pycache__"}
    stray = sorted(p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
                   if (p.suffix == ".py" or p.is_dir()) and (p.stem if p.is_file() else p.name) not in known)
    assert not stray, f"smplx_jax/: {', '.join(stray)} not in a floor; move them into one or list them above"


@pytest.mark.parametrize("floor", _checked_floors())
def test_floor_imports_only_the_floors_below(floor):
    allowed = ALLOWED[floor]
    if allowed is ANYTHING:
        pytest.skip(f"{floor} may import every floor")
    wrong = []
    for path in _modules(floor):
        for line, target in _imports(path):
            part = _part(target)
            if part is not None and part != floor and part not in allowed:
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {target} ({part})")
    assert not wrong, (f"{floor}/ may import only {sorted(allowed) or 'nothing else of smplx_jax'}; found:\n"
                       + "\n".join(wrong))


@pytest.mark.parametrize("module", sorted(LEAF_MODULES))
def test_leaf_modules_import_nothing_of_ours(module):
    path = PACKAGE / f"{module}.py"
    wrong = [f"line {line}: {target}" for line, target in _imports(path) if _part(target) is not None]
    assert not wrong, f"smplx_jax/{module}.py must import nothing of smplx_jax; found {wrong}"


@pytest.mark.parametrize("floor", _checked_floors())
def test_other_floors_are_imported_through_their_public_names(floor):
    """``from smplx_jax.io import atomic_write``, not ``from smplx_jax.io._atomic import atomic_write``."""
    if ALLOWED[floor] is ANYTHING:
        pytest.skip(f"{floor} may import anything")
    wrong = []
    for path in _modules(floor):
        for line, target in _imports(path):
            parts = target.split(".")
            if _part(target) in ALLOWED and parts[1] != floor and len(parts) > 2 and parts[2].startswith("_"):
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}")
    assert not wrong, "import other floors through their __init__ (add the name there if it is public):\n" + "\n".join(
        wrong)
