"""The choice between the numba and numpy back ends of the assembly and point loops.

Both :mod:`.kinematics` (the point kernels) and :mod:`.lean` (the BSR assembly)
pick their back end here. It sits below both so that neither imports the other
for it: ``lean`` builds on ``kinematics`` (``skew``), and the choice living in
``lean`` made ``kinematics`` import ``lean`` back, inside functions.
"""

from __future__ import annotations

import os
from functools import cache
from types import ModuleType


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
    (``pip install ffdem[fast]``) and importing it takes a while.
    """
    try:
        from . import _numba_kernels
    except ImportError:
        return None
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
