"""The choice between the numba and numpy back ends of the assembly and point loops.

Both :mod:`.kinematics` (the point kernels) and :mod:`.lean` (the BSR assembly)
pick their back end here. It sits below both so that neither imports the other
for it: ``lean`` builds on ``kinematics`` (``skew``), and the choice living in
``lean`` made ``kinematics`` import ``lean`` back, inside functions.
"""

from __future__ import annotations

import logging
import os
import sys
from functools import cache
from types import ModuleType
from typing import Any, TextIO

_log = logging.getLogger(__name__)

#: Said once per process when numba's on-disk cache holds no compiled kernels.
COMPILE_NOTICE = (
    "ffdem: compiling the numba kernels (first run after an install or upgrade: "
    "10-30 s; later runs load them from numba's cache)"
)


def _cache_is_warm(module: ModuleType) -> bool:
    """Whether numba's on-disk cache holds fresh machine code for ``module``'s kernels.

    True when the index file of any ``cache=True`` dispatcher of the module is
    fresh (numba's own check: same numba version, same source stamp); a kernel
    that is only ever inlined has none, and one used by a later kind of run
    compiles in a moment. The cache API is numba's private one: when it cannot
    be read this says True (nothing is announced), never raises.
    """
    seen = False
    for obj in vars(module).values():
        index: Any = getattr(getattr(obj, "_cache", None), "_cache_file", None)
        if index is None or not hasattr(index, "_load_index"):
            continue
        seen = True
        try:
            if index._load_index():
                return True
        except Exception:  # a private API: any failure means "unknown"
            return True
    return not seen


def announce_compile(module: ModuleType, stream: TextIO | None = None) -> bool:
    """Say, before the first call compiles them, that the numba kernels are not cached.

    Logs :data:`COMPILE_NOTICE` at INFO on ``ffdem.assembly._backend``, and writes
    it as one line to ``stream`` (default ``sys.stderr``) when that stream is a
    terminal and the log record would not be shown anyway. Pipes, files, notebooks
    and test runs (stderr captured) get only the log record.

    Returns
    -------
    bool
        Whether the kernels are to be compiled (the cache is cold).
    """
    if _cache_is_warm(module):
        return False
    _log.info(COMPILE_NOTICE)
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if not _log.isEnabledFor(logging.INFO) and callable(isatty) and isatty():
        print(COMPILE_NOTICE, file=stream, flush=True)
    return True


@cache
def numba_kernels() -> ModuleType | None:
    """The numba kernels, :mod:`._numba_kernels` (compiled or loaded from numba's cache).

    Returns
    -------
    module or None
        None when numba cannot be imported.

    Notes
    -----
    Imported on first call, not at module level: numba is optional
    (``pip install ffdem[fast]``) and importing it takes a while. The first run
    after an install compiles the kernels (seconds): :func:`announce_compile`
    says so, once.
    """
    try:
        from . import _numba_kernels
    except ImportError:
        return None
    announce_compile(_numba_kernels)
    return _numba_kernels


def numba_available() -> bool:
    """Whether the numba kernels can be used (numba importable, ``FFDEM_NO_NUMBA`` unset)."""
    if os.environ.get("FFDEM_NO_NUMBA", "").strip() not in ("", "0"):
        return False
    return numba_kernels() is not None


def resolve_backend(use_numba: bool | None) -> bool:
    """``use_numba`` or, when None, :func:`numba_available`; True without numba raises.

    Parameters
    ----------
    use_numba : bool or None
        The caller's request: True (numba, which must be installed), False
        (numpy) or None (numba when available and not disabled).

    Returns
    -------
    bool
        Whether to run the numba kernels.

    Raises
    ------
    ImportError
        ``use_numba=True`` and numba is not installed.
    """
    if use_numba is None:
        return numba_available()
    if use_numba and numba_kernels() is None:
        raise ImportError("use_numba=True but numba is not installed (pip install ffdem[fast])")
    return bool(use_numba)
