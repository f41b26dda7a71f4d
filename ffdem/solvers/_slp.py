"""``njit`` with LLVM's SLP vectoriser switched on, for ffdem's block kernels.

numba compiles with LLVM's loop vectoriser but, since numba 0.57, not with
its superword-level-parallelism (SLP) vectoriser: numba turned it off by
default after miscompilations were reported in LLVM at the time. The block
kernels of the AMG set-up and the V-cycle hold a row of a 6 × 6 block in six
scalar accumulators, which only the SLP vectoriser packs into vector
registers; the loop vectoriser does not touch loops of six. Packed or not,
each lane does the same multiply and add in the same order (no reassociation,
no fused multiply-add: the kernels are not compiled with fast-math), so the
results are the same bits. With it the Galerkin products take 0.6–0.7 of
the time, from 35³ to 10⁶ blocks, measured against a plain copy in the same
run (docs/performance.md, "SLP vectorisation and leaner set-up kernels").

numba reads the switch (``numba.core.config.SLP_VECTORIZE``) when it
optimises a module, so :func:`njit_slp` sets it only around the compilation
of the functions it decorates; everything else numba compiles in the process
keeps numba's default. Each kernel compiled this way has a bit-for-bit or
round-off gold test against its numpy/scipy twin (tests/solvers/test_amg_setup.py,
tests/solvers/test_vcycle.py), which is the guard against a miscompilation. Set the
environment variable ``FFDEM_NUMBA_SLP=0`` (before ffdem is imported) to
compile them without it; they are then not cached, since numba's cache key
does not tell the two compilations apart.
"""

# mypy: ignore-errors

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any

from numba import njit
from numba.core import config


def slp_enabled() -> bool:
    """Whether ffdem's kernels are compiled with the SLP vectoriser (``FFDEM_NUMBA_SLP``)."""
    return os.environ.get("FFDEM_NUMBA_SLP", "1").strip().lower() not in ("0", "false", "no", "off")


@contextlib.contextmanager
def _slp_on() -> Iterator[None]:
    if not hasattr(config, "SLP_VECTORIZE"):  # a numba without the switch: its default
        yield
        return
    old = config.SLP_VECTORIZE
    config.SLP_VECTORIZE = 1
    try:
        yield
    finally:
        config.SLP_VECTORIZE = old


def njit_slp(**options: Any) -> Callable[[Callable], Any]:
    """``numba.njit(**options)`` whose compilations run with the SLP vectoriser on.

    The dispatcher's ``compile`` (which numba calls for every new signature,
    from Python or from another jitted function, and which also loads a
    cached compilation) is wrapped, so the switch is on exactly while this
    function is compiled. With ``cache=True`` the cache then holds the
    vectorised code.
    """

    def decorate(func: Callable) -> Any:
        if not slp_enabled():
            # numba's own compilation, and not from the cache, which may hold
            # the vectorised code (its key does not include the switch)
            return njit(**{**options, "cache": False})(func)
        dispatcher = njit(**options)(func)
        compile_ = dispatcher.compile

        def compile(sig: Any) -> Any:
            with _slp_on():
                return compile_(sig)

        dispatcher.compile = compile
        return dispatcher

    return decorate
