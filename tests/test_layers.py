"""Imports go downward only (docs/architecture.md, "Layers").

Why: the layers are what lets a law, a solver or an analysis be added in one
place. An upward import (a solver reaching into an analysis, say) is how the
``solvers/petsc.py → analyses/petsc/replicated.py → analyses/newton.py →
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
    "ffdem.npz": 0,  # .npz header checks: errors only
    "ffdem.analytic": 0,  # standalone closed forms: errors only (see ONLY)
    "ffdem.geometry": 1,
    "ffdem.masonry": 1,  # a generator: geometry and errors only (see ONLY)
    "ffdem.laws": 2,
    "ffdem.assembly": 3,
    "ffdem.kinds": 4,  # block kinds: their kernels come from assembly
    "ffdem.model": 5,
    "ffdem.parallel": 6,
    "ffdem.solvers": 7,
    "ffdem.analyses": 8,
    "ffdem.io": 9,
    "ffdem.validation": 10,
    "ffdem.benchmarks": 10,
    "ffdem.plot": 10,
    "ffdem.cli": 10,
    "ffdem.__main__": 10,
    "ffdem": 10,  # the package's __init__: the public facade over everything
}
#: Modules restricted to a list of what they may import (beyond themselves).
ONLY: dict[str, set[str]] = {
    "ffdem.masonry": {"ffdem.geometry", "ffdem.errors", "ffdem.keywords"},
    "ffdem.analytic": {"ffdem.errors"},
    # The bottom layer: errors.py imports nothing of ffdem, keywords.py only errors.
    "ffdem.errors": set(),
    "ffdem.keywords": {"ffdem.errors"},
    "ffdem.npz": {"ffdem.errors"},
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


# ----------------------------------------------------------------------------- import cycles
#
# Why: two modules that import each other (even if one of the imports sits inside a
# function, where it runs late enough not to fail) cannot be understood, tested or
# moved one without the other, and the import order decides whether a module-level
# name exists yet. The layer check above does not see them: both ends of a cycle
# usually lie in one layer.

#: Import cycles allowed: none. (The engine change removed the last two; keep it empty.)
KNOWN_CYCLES: frozenset[tuple[str, ...]] = frozenset()


def module_files(root: Path) -> dict[str, Path]:
    """Every module of the package at ``root`` by dotted name (a package by its own name)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module → the package's modules it imports, at module level or inside functions.

    ``from x import y`` counts as an import of the submodule ``x.y`` where there is
    one, else of ``x``; a name below a module (``import x.y.z`` of a function z)
    counts as its module. Imports of a package (its ``__init__``) are left out, as
    ``../shared/tools/cycles.py`` leaves them: an ``__init__`` is the package's
    facade, re-exporting its submodules, and following it would tie every module
    that imports ``from ..pkg import Name`` to all of pkg's submodules.
    """
    files = module_files(root)
    packages = {m for m, p in files.items() if p.name == "__init__.py"}

    def resolve(name: str) -> str | None:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in files}
    for me, path in files.items():
        here = me if me in packages else me.rpartition(".")[0]
        wanted: list[str] = []
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                wanted += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[: len(here.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                wanted += [
                    f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod for a in node.names
                ]
        for name in wanted:
            target = resolve(name)
            if target is not None and target != me and target not in packages:
                graph[me].add(target)
    return graph


def import_cycles(root: Path | None = None) -> list[tuple[str, ...]]:
    """The import cycles of the package at ``root``: its strongly connected components
    of more than one module, each as its modules sorted by name, sorted.

    Two modules are in one component when each reaches the other; with some 150
    modules a search from every module is fast enough and plainly right.
    """
    graph = import_graph(ROOT if root is None else root)

    def reachable(start: str) -> set[str]:
        seen: set[str] = set()
        todo = [start]
        while todo:
            for nxt in graph[todo.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    reach = {m: reachable(m) for m in graph}
    components = {
        tuple(sorted({m} | {n for n in reach[m] if m in reach[n]})) for m in graph if m in reach[m]
    }
    return sorted(components)


def test_no_import_cycles() -> None:
    new = [c for c in import_cycles() if c not in KNOWN_CYCLES]
    assert not new, "import cycles (function-level imports included):\n" + "\n".join(
        " <-> ".join(c) for c in new
    )


@pytest.mark.parametrize(
    "a_source, b_source, expected",
    [
        # Both at module level, relative.
        ("from . import b\n", "from .a import f\n", [("ffdem.pkg.a", "ffdem.pkg.b")]),
        # One end inside a function, as the cycles this test was written against.
        (
            "from .b import g\n",
            "def g():\n    from .a import f\n    return f\n",
            [("ffdem.pkg.a", "ffdem.pkg.b")],
        ),
        # Absolute imports, the submodule named as a name of its package.
        ("import ffdem.pkg.b\n", "from ffdem.pkg import a\n", [("ffdem.pkg.a", "ffdem.pkg.b")]),
        # Across packages through a third module: one component of three.
        (
            "from ..other import c\n",
            "from . import a\n",
            [("ffdem.other.c", "ffdem.pkg.a", "ffdem.pkg.b")],
        ),
        # One direction only: no cycle.
        ("from . import b\n", "import numpy\n", []),
    ],
)
def test_the_check_catches_a_planted_cycle(
    tmp_path: Path, a_source: str, b_source: str, expected: list[tuple[str, ...]]
) -> None:
    """The test must be able to fail: two temporary modules that import each other (one
    import inside a function too) are reported as a cycle; a one-way import is not."""
    root = tmp_path / "ffdem"
    for pkg in (root, root / "pkg", root / "other"):
        pkg.mkdir(exist_ok=True)
        (pkg / "__init__.py").touch()
    (root / "pkg" / "a.py").write_text(a_source)
    (root / "pkg" / "b.py").write_text(b_source)
    (root / "other" / "c.py").write_text("from ..pkg.b import x\n")
    assert import_cycles(root) == expected
