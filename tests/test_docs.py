"""The ``python`` examples of README.md and docs/*.md run as written.

Every fenced code block whose info string starts with the word ``python`` is executed.
The blocks of one file run in order in one shared namespace (a later block may use the
names an earlier one defined), in a fresh temporary working directory, so files that the
examples write do not litter the checkout. There is one test per Markdown file.

A block fenced as ```` ```python no-run ```` is shown to the reader but not executed;
use it for fragments that cannot run on their own (long runs, placeholders). Blocks in
other languages (``bash``, ``text``, ...) are ignored. An exception in a block fails the
test with the file, the block index (0-based, counting the executed blocks and the
skipped ones) and the line where the block starts.
"""

from __future__ import annotations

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


def run_blocks(label: str, blocks: list[Block]) -> int:
    """Execute the runnable blocks in one namespace; fail naming the file and block.

    Returns the number of blocks executed.
    """
    module = types.ModuleType("__docs__")  # a real module, so dataclasses and pickle work
    saved = sys.modules.get(module.__name__)
    sys.modules[module.__name__] = module
    done = 0
    try:
        for b in blocks:
            if not b.run:
                continue
            where = f"{label} block {b.index} (line {b.line})"
            try:
                exec(compile(b.code, where, "exec"), module.__dict__)
            except Exception as exc:
                tb = traceback.format_exc(limit=-3)
                pytest.fail(f"{where} raised {type(exc).__name__}: {exc}\n{tb}", pytrace=False)
            done += 1
    finally:
        if saved is None:
            del sys.modules[module.__name__]
        else:
            sys.modules[module.__name__] = saved
    return done


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_doc_examples_run(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every runnable ``python`` block of the file executes without error."""
    blocks = python_blocks(path.read_text(encoding="utf-8"))
    if not any(b.run for b in blocks):
        pytest.skip(f"{path.name} has no runnable python blocks")
    monkeypatch.chdir(tmp_path)
    run_blocks(str(path.relative_to(ROOT)), blocks)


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
    fixed = [blocks[0], Block(1, 0, "y = x + 1", True), blocks[2], blocks[3]]
    with pytest.raises(pytest.fail.Exception, match=r"doc\.md block 3 \(line 23\) raised KeyError"):
        run_blocks("doc.md", fixed)
    assert run_blocks("doc.md", fixed[:3]) == 2
    assert python_blocks("# README\n\nNo code here.\n") == []
    dc = "from dataclasses import dataclass\n@dataclass\nclass P:\n    x: int\nassert P(1).x == 1"
    assert run_blocks("dc.md", [Block(0, 1, dc, True)]) == 1
