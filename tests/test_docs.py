"""The ``python`` examples of README.md and docs/*.md run as written, each on its own.

Every fenced code block whose info string starts with the word ``python`` is executed
alone: in a fresh namespace (a module of its own, nothing defined by another block) and
a fresh temporary working directory, so that a reader can copy any one block into a
notebook or a script and run it. There is one test per block. A block must not use
pytest (a reader has no ``pytest.raises``): an example of an error catches it, e.g.
``try: ... except ffdem.InputError as err: print(err)``.

A block fenced as ```` ```python no-run ```` is shown to the reader but not executed;
use it for fragments that cannot run on their own (long runs, placeholders). Blocks in
other languages (``bash``, ``text``, ...) are ignored. A failing block fails its test
with the file, the block index (0-based, counting the executed blocks and the skipped
ones) and the line where the block starts.

Blocks that do not run alone yet are listed in :data:`EXEMPT`, each with the reason;
nothing else is skipped. An exempt block still runs, after the runnable blocks before it
in its file (in one namespace, as the docs were once written), and its test fails as
soon as the exemption is no longer needed, so that the list only shrinks.
"""

from __future__ import annotations

import ast
import os
import re
import sys
import textwrap
import traceback
import types
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NO_RUN = "no-run"
_OPEN = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})(?P<info>.*)$")

#: Blocks that do not (yet) run alone: (file, a piece of code that occurs in exactly one
#: runnable block of that file) -> why. Matching on code, not an index, keeps an entry on
#: its block when blocks are added before it. Each entry must match exactly one block, and
#: an entry whose block runs alone without pytest fails its test (remove the entry).
EXEMPT: dict[tuple[str, str], str] = {}


@dataclass(frozen=True)
class Block:
    """A fenced ``python`` block: its index in the file, first code line and source."""

    index: int
    line: int
    code: str
    run: bool


def doc_files() -> list[Path]:
    """README.md and docs/*.md, those that exist."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    return [f for f in files if f.is_file()]


def python_blocks(text: str) -> list[Block]:
    """The ``python`` fenced blocks of a Markdown text, in order.

    Fences follow CommonMark: three or more backticks or tildes, closed by a fence of
    the same character at least as long. Indented fences (in lists) are dedented.
    """
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = _OPEN.match(lines[i])
        if m is None or (m["fence"][0] == "`" and "`" in m["info"]):
            i += 1
            continue
        fence, words = m["fence"], m["info"].split()
        close = re.compile(rf"^[ \t]*{re.escape(fence[0])}{{{len(fence)},}}[ \t]*$")
        j = i + 1
        while j < len(lines) and not close.match(lines[j]):
            j += 1
        if words and words[0].lower() == "python":
            code = textwrap.dedent("\n".join(lines[i + 1 : j]))
            blocks.append(Block(len(blocks), i + 2, code, NO_RUN not in words[1:]))
        i = j + 1
    return blocks


def uses_pytest(code: str) -> bool:
    """Whether the code imports pytest or names it."""
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import) and any(
            a.name.split(".")[0] == "pytest" for a in node.names
        ):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "pytest":
            return True
        if isinstance(node, ast.Name) and node.id == "pytest":
            return True
    return False


def exec_blocks(label: str, blocks: list[Block]) -> None:
    """Execute the blocks in order in one new namespace; fail naming the block.

    The namespace is a real module (registered while the blocks run), so that
    dataclasses and pickle work in the examples.
    """
    module = types.ModuleType("__docs__")
    saved = sys.modules.get(module.__name__)
    sys.modules[module.__name__] = module
    try:
        for b in blocks:
            where = f"{label} block {b.index} (line {b.line})"
            try:
                exec(compile(b.code, where, "exec"), module.__dict__)
            except Exception as exc:
                tb = traceback.format_exc(limit=-3)
                pytest.fail(f"{where} raised {type(exc).__name__}: {exc}\n{tb}", pytrace=False)
    finally:
        if saved is None:
            del sys.modules[module.__name__]
        else:
            sys.modules[module.__name__] = saved


def run_alone(label: str, block: Block) -> None:
    """Run one block as a reader would: no pytest, a fresh namespace."""
    if uses_pytest(block.code):
        pytest.fail(
            f"{label} block {block.index} (line {block.line}) uses pytest; a reader has no "
            "pytest.raises: catch the error (try/except ffdem.InputError) and assert on "
            "its message",
            pytrace=False,
        )
    exec_blocks(label, [block])


def exemption(label: str, block: Block) -> str | None:
    """The reason in :data:`EXEMPT` for this block, or None."""
    for (file, snippet), why in EXEMPT.items():
        if file == label and snippet in block.code:
            return why
    return None


def _runs_alone(label: str, block: Block) -> bool:
    if uses_pytest(block.code):
        return False
    try:
        exec_blocks(label, [block])
    except pytest.fail.Exception:
        return False
    return True


def _cases() -> list:
    cases = []
    for path in doc_files():
        label = str(path.relative_to(ROOT))
        blocks = python_blocks(path.read_text(encoding="utf-8"))
        for b in blocks:
            if b.run:
                cases.append(pytest.param(label, b, blocks, id=f"{label}:{b.index}@{b.line}"))
    return cases


@pytest.mark.parametrize(("label", "block", "blocks"), _cases())
def test_doc_example_runs_alone(
    label: str, block: Block, blocks: list[Block], tmp_path: Path, monkeypatch
) -> None:
    """The block runs by itself, without pytest (or, if exempt, after the blocks before it)."""
    monkeypatch.chdir(tmp_path)
    why = exemption(label, block)
    if why is None:
        run_alone(label, block)
        return
    alone = tmp_path / "alone"
    alone.mkdir(exist_ok=True)
    os.chdir(alone)
    if _runs_alone(label, block):
        pytest.fail(
            f"{label} block {block.index} (line {block.line}) runs alone now: remove its "
            f"entry from EXEMPT in tests/test_docs.py (it said: {why})",
            pytrace=False,
        )
    os.chdir(tmp_path)
    exec_blocks(label, [b for b in blocks[: block.index + 1] if b.run])


def test_every_exemption_names_one_block() -> None:
    # Why: an exemption that matches no block (the block was rewritten) or several would
    # exempt silently; each must name exactly one runnable block, with a reason.
    for (file, snippet), why in EXEMPT.items():
        assert why.strip(), (file, snippet)
        path = ROOT / file
        assert path.is_file(), f"EXEMPT names {file}, which does not exist"
        hits = [b for b in python_blocks(path.read_text(encoding="utf-8")) if b.run]
        hits = [b for b in hits if snippet in b.code]
        assert len(hits) == 1, (
            f"EXEMPT entry ({file!r}, {snippet!r}) matches {len(hits)} runnable blocks; "
            "it must match exactly one (remove or update the entry)"
        )


def test_parser_and_failure_report() -> None:
    """The parser finds python blocks only, honours no-run, and a failing block fails."""
    text = textwrap.dedent(
        """\
        Intro.

        ```python
        x = 1
        ```

        ```bash
        echo not python
        ```

        - item

          ````python
          ```
          y = x + 1
          ````

        ~~~python no-run
        raise RuntimeError("skipped")
        ~~~

        ```python
        assert y == 2
        raise KeyError("boom")
        ```
        """
    )
    blocks = python_blocks(text)
    assert [b.run for b in blocks] == [True, True, False, True]
    assert blocks[1].code == "```\ny = x + 1"
    assert blocks[0].line == 4
    with pytest.raises(SyntaxError):
        compile(blocks[1].code, "b1", "exec")
    fixed = [blocks[0], Block(1, 0, "y = x + 1", True), blocks[3]]
    with pytest.raises(pytest.fail.Exception, match=r"doc\.md block 3 \(line 23\) raised KeyError"):
        exec_blocks("doc.md", fixed)
    exec_blocks("doc.md", fixed[:2])  # one namespace when run together
    assert python_blocks("# README\n\nNo code here.\n") == []
    dc = "from dataclasses import dataclass\n@dataclass\nclass P:\n    x: int\nassert P(1).x == 1"
    run_alone("dc.md", Block(0, 1, dc, True))


def test_a_block_runs_alone_without_pytest() -> None:
    # Why: 13 examples needed pytest.raises and 4 needed the block before; a reader who
    # copies one block into a notebook has neither.
    with pytest.raises(pytest.fail.Exception, match=r"a\.md block 1 \(line 9\) raised NameError"):
        run_alone("a.md", Block(1, 9, "assert x == 1", True))  # x of an earlier block
    for code in ("import pytest", "import pytest as pt", "from pytest import raises", "pytest"):
        assert uses_pytest(code), code
        with pytest.raises(pytest.fail.Exception, match=r"a\.md block 0 .* uses pytest"):
            run_alone("a.md", Block(0, 1, code, True))
    assert not uses_pytest("import ffdem\npytest_like = 1\nprint('pytest')")
    shown = Block(0, 1, "try:\n    int('x')\nexcept ValueError as err:\n    print(err)", True)
    run_alone("a.md", shown)


def test_an_exempt_block_runs_after_its_file_and_a_stale_exemption_fails(
    tmp_path: Path, monkeypatch
) -> None:
    # Why: an exemption must not hide a broken block, nor outlive its reason.
    first, second = Block(0, 1, "x = 1", True), Block(1, 5, "assert x == 1", True)
    monkeypatch.setitem(EXEMPT, ("a.md", "assert x == 1"), "needs x of block 0")
    test_doc_example_runs_alone("a.md", second, [first, second], tmp_path, monkeypatch)
    broken = Block(1, 5, "assert x == 2", True)
    monkeypatch.setitem(EXEMPT, ("a.md", "assert x == 2"), "needs x of block 0")
    with pytest.raises(pytest.fail.Exception, match=r"a\.md block 1 \(line 5\) raised"):
        test_doc_example_runs_alone("a.md", broken, [first, broken], tmp_path, monkeypatch)
    monkeypatch.setitem(EXEMPT, ("a.md", "x = 1"), "was needed once")
    with pytest.raises(pytest.fail.Exception, match="runs alone now: remove its entry"):
        test_doc_example_runs_alone("a.md", first, [first], tmp_path, monkeypatch)
