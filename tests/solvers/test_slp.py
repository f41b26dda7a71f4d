"""ffdem's block kernels are compiled with LLVM's SLP vectoriser, and only they are.

Why: the vectoriser is what makes the Galerkin products of the set-up
1.4–1.7× faster (docs/performance.md, "SLP vectorisation and leaner set-up kernels");
numba keeps it off by default, so ffdem switches it on around the
compilation of its own kernels only, and must put numba's switch back.
The kernels' results under it are checked against their twins (bit for
bit, or to round-off where a twin sums in another order) in
tests/solvers/test_amg_setup.py and tests/solvers/test_vcycle.py.
"""

from __future__ import annotations

import platform

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from numba.core import config  # noqa: E402

from ffdem.solvers import _slp  # noqa: E402


def _four_lanes(a, b, c):
    # c[i] += a[i] @ b with the row of c in four scalars: the block kernels' pattern
    for i in range(a.shape[0]):
        c0, c1, c2, c3 = c[i, 0], c[i, 1], c[i, 2], c[i, 3]
        for z in range(4):
            v = a[i, z]
            c0 += v * b[z, 0]
            c1 += v * b[z, 1]
            c2 += v * b[z, 2]
            c3 += v * b[z, 3]
        c[i, 0], c[i, 1], c[i, 2], c[i, 3] = c0, c1, c2, c3


@pytest.mark.skipif(platform.machine() != "x86_64", reason="checks x86 packed instructions")
def test_njit_slp_packs_and_restores_numbas_switch(monkeypatch) -> None:
    monkeypatch.delenv("FFDEM_NUMBA_SLP", raising=False)
    before = config.SLP_VECTORIZE
    packed = _slp.njit_slp()(_four_lanes)
    plain = numba.njit(_four_lanes)
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((9, 4)), rng.standard_normal((4, 4))
    c1, c2 = np.zeros((9, 4)), np.zeros((9, 4))
    packed(a, b, c1)
    plain(a, b, c2)
    assert np.array_equal(c1, c2)  # the same bits either way
    assert config.SLP_VECTORIZE == before  # numba's default is back
    asm_packed = packed.inspect_asm(packed.signatures[0])
    asm_plain = plain.inspect_asm(plain.signatures[0])
    assert "mulpd" in asm_packed  # packed doubles (vmulpd with AVX)
    if before == 0:
        assert "mulpd" not in asm_plain  # numba's default does not pack this loop


def test_ffdem_numba_slp_0_gives_numbas_own_njit(monkeypatch) -> None:
    monkeypatch.setenv("FFDEM_NUMBA_SLP", "0")
    assert not _slp.slp_enabled()
    d = _slp.njit_slp()(_four_lanes)
    assert "compile" not in vars(d)  # the dispatcher is left as numba made it
    monkeypatch.setenv("FFDEM_NUMBA_SLP", "1")
    assert _slp.slp_enabled()
