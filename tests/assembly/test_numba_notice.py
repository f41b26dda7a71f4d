"""The first run compiles the numba kernels for seconds: it says so once, quietly in pipes."""

from __future__ import annotations

import io
import logging
import os
import subprocess
import sys
import types

import pytest

from ffdem.assembly import _backend


class _Index:
    def __init__(self, entries: dict) -> None:
        self.entries = entries

    def _load_index(self) -> dict:
        return self.entries


def _kernels(*indexes: dict) -> types.ModuleType:
    """A module of fake numba dispatchers whose cache indexes hold ``indexes``."""
    mod = types.ModuleType("fake_kernels")
    for k, entries in enumerate(indexes):
        cache = types.SimpleNamespace(_cache_file=_Index(entries))
        setattr(mod, f"kernel{k}", types.SimpleNamespace(_cache=cache))
    mod.helper = len  # not a dispatcher
    return mod


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_cold_cache_is_announced_on_a_terminal_and_logged(caplog) -> None:
    # Why: the first run compiled the kernels for 8-21 s with no word.
    cold, warm = _kernels({}, {}), _kernels({}, {"sig": 1})  # one fresh kernel is enough
    tty, pipe = _Tty(), io.StringIO()
    with caplog.at_level(logging.WARNING, logger=_backend.__name__):
        assert _backend.announce_compile(cold, tty)
        assert _backend.announce_compile(cold, pipe)
        assert not _backend.announce_compile(warm, tty)
    assert tty.getvalue() == _backend.COMPILE_NOTICE + "\n"  # one line, on the terminal only
    assert pipe.getvalue() == ""
    tty = _Tty()
    with caplog.at_level(logging.INFO, logger=_backend.__name__):
        assert _backend.announce_compile(cold, tty)
    assert tty.getvalue() == ""  # logging shows it already: not twice
    assert [r.getMessage() for r in caplog.records] == [_backend.COMPILE_NOTICE]
    assert caplog.records[0].levelno == logging.INFO
    assert not _backend.announce_compile(types.ModuleType("no_kernels"), _Tty())


def test_unreadable_cache_index_says_nothing() -> None:
    class Broken:
        def _load_index(self) -> dict:
            raise OSError("numba changed its cache layout")

    mod = types.ModuleType("broken")
    mod.k = types.SimpleNamespace(_cache=types.SimpleNamespace(_cache_file=Broken()))
    tty = _Tty()
    assert not _backend.announce_compile(mod, tty) and tty.getvalue() == ""


def test_first_load_without_cache_logs_once_and_keeps_a_pipe_quiet(tmp_path) -> None:
    # numba's real cache: an empty NUMBA_CACHE_DIR is a first run after an install.
    pytest.importorskip("numba")
    code = (
        "import logging, sys\n"
        "from ffdem.assembly import _backend\n"
        "if sys.argv[1] == 'log':\n"
        "    logging.basicConfig(level=logging.INFO, format='%(levelname)s %(message)s')\n"
        "_backend.numba_kernels(); _backend.numba_kernels()\n"
        "print(_backend._cache_is_warm(_backend.numba_kernels()))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    env.pop("FFDEM_NO_NUMBA", None)
    for mode in ("quiet", "log"):
        out = subprocess.run(
            [sys.executable, "-c", code, mode], capture_output=True, text=True, env=env
        )
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "False"  # nothing compiled yet: still cold
        expected = f"INFO {_backend.COMPILE_NOTICE}\n" if mode == "log" else ""
        assert out.stderr == expected  # a pipe: no note; the log record once
