"""Imports go downward only (docs/architecture.md, "Layers").

Why: the layers are what lets a law, a solver or an analysis be added in one
place. An upward import (a solver reaching into an analysis, say) is how the
``solvers/petsc.py → analyses/petsc_solve.py → analyses/newton.py →
solvers/petsc.py`` cycle came about; function-level imports hid it from the
linters. This test reads every module's syntax tree, so it sees imports inside
functions and under ``TYPE_CHECKING`` too, and fails on any import of a higher
layer, or of a module that no layer claims (a new package must be given one
here).

To place a new module: a module inside an existing package (e.g.
``ffdem/analyses/limit.py``, ``ffdem/io/pvd.py``) takes its package's layer
without any change here; a new top-level module or package (e.g.
``ffdem/plot.py``) needs one line in :data:`LAYERS`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "ffdem"

#: Layer of every top-level module or package of ffdem, bottom (0) to top.
#: A module may import its own layer and the ones below it.
LAYERS: dict[str, int] = {
    "ffdem.errors": 0,
    "ffdem.keywords": 0,
    "ffdem.analytic": 0,  # standalone closed forms: errors only (see ONLY)
    "ffdem.geometry": 1,
    "ffdem.masonry": 1,  # a generator: geometry and errors only (see ONLY)
    "ffdem.laws": 2,
    "ffdem.model": 3,
    "ffdem.assembly": 4,
    "ffdem.parallel": 5,
    "ffdem.solvers": 6,
    "ffdem.analyses": 7,
    "ffdem.io": 8,
    "ffdem.validation": 9,
    "ffdem.benchmarks": 9,
    "ffdem.plot": 9,
    "ffdem.cli": 9,
    "ffdem.__main__": 9,
    "ffdem": 9,  # the package's __init__: the public facade over everything
}
#: Modules restricted to a list of what they may import (beyond themselves).
ONLY: dict[str, set[str]] = {
    "ffdem.masonry": {"ffdem.geometry", "ffdem.errors", "ffdem.keywords"},
    "ffdem.analytic": {"ffdem.errors"},
    # The bottom layer: errors.py imports nothing of ffdem, keywords.py only errors.
    "ffdem.errors": set(),
    "ffdem.keywords": {"ffdem.errors"},
}
#: Same-layer pairs that must not import each other (importer, imported).
FORBIDDEN = {("ffdem.geometry", "ffdem.masonry")}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def top_level(module: str) -> str:
    """``ffdem.x`` for ``ffdem.x.y.z`` (``ffdem`` for the package itself)."""
    parts = module.split(".")
    return ".".join(parts[:2])


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every ffdem import in the file, at any depth."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "ffdem"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "ffdem":
                continue
            if node.module is None or mod == "ffdem":
                # ``from . import x`` / ``from ffdem import x``: x may be a submodule.
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return out


def layer_of(module: str) -> int | None:
    top = top_level(module)
    if top in LAYERS:
        return LAYERS[top]
    # ``from ffdem import solve``: a name of the facade, not a module.
    if module.count(".") == 1 and not (ROOT / f"{module.split('.')[1]}.py").exists():
        return LAYERS["ffdem"]
    return None


def violations() -> list[str]:
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        me = module_name(path)
        mine = top_level(me)
        if mine not in LAYERS:
            bad.append(f"{me}: no layer claims {mine} (add it to LAYERS in tests/test_layers.py)")
            continue
        for line, mod in imported_modules(path):
            target = top_level(mod)
            where = f"{path.relative_to(ROOT.parent)}:{line} imports {mod}"
            if target == mine:
                continue
            lv = layer_of(mod)
            if lv is None:
                bad.append(f"{where}: no layer claims {target}")
            elif mine in ONLY and target not in ONLY[mine]:
                bad.append(f"{where}: {mine} may import only {sorted(ONLY[mine])}")
            elif lv > LAYERS[mine] or (mine, target) in FORBIDDEN:
                bad.append(f"{where}: upward (layer {LAYERS[mine]} → {lv})")
    return bad


def test_imports_go_downward_only() -> None:
    bad = violations()
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    "source, importer, expected",
    [
        ("def f():\n    from ..analyses import newton\n", "solvers/x.py", "upward"),
        ("import ffdem.cli\n", "assembly/x.py", "upward"),
        ("from ffdem.solvers import registry\n", "analyses/x.py", None),
        ("from ..solvers import registry\n", "masonry/x.py", "may import only"),
        ("import ffdem.geometry\n", "analytic.py", "may import only"),
        ("import ffdem.errors\n", "analytic.py", None),
        ("from ..masonry import wall\n", "geometry/x.py", "upward"),
    ],
)
def test_the_check_catches_an_upward_import(
    tmp_path: Path, monkeypatch, source: str, importer: str, expected: str | None
) -> None:
    """The test must be able to fail: a planted upward import (one inside a function
    too) is reported, a downward one is not."""
    root = tmp_path / "ffdem"
    target = root / importer
    target.parent.mkdir(parents=True, exist_ok=True)
    for d in [root, *target.parents]:
        if d.is_relative_to(root):
            (d / "__init__.py").touch()
    target.write_text(source)
    monkeypatch.setattr(__import__(__name__), "ROOT", root)
    bad = violations()
    if expected is None:
        assert not bad
    else:
        assert len(bad) == 1 and expected in bad[0]
