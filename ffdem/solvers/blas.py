"""Which BLAS does CHOLMOD run on?

Debian's default ``libblas.so.3`` is the reference BLAS, which made the seed
case's factorisation 18× slower than OpenBLAS (docs/theory.md §12.4). The shared objects
mapped into this process tell which implementation the dynamic linker chose.
"""

from __future__ import annotations

import os
import re


def loaded_blas_libraries() -> list[str]:
    """Paths of BLAS-like shared objects mapped into this process (Linux only)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "/" in line}
    except OSError:
        return []
    pat = re.compile(r"(blas|openblas|mkl_|blis|atlas)", re.IGNORECASE)
    return sorted(p for p in paths if pat.search(os.path.basename(p)))


def system_blas_kind() -> str:
    """``"reference"``, ``"openblas"``, ``"mkl"``, ``"blis"``, ``"atlas"`` or ``"unknown"``.

    Looks at the system BLAS that SuiteSparse links (``libblas.so.3`` through
    Debian's alternatives), ignoring the private copies that NumPy and SciPy
    wheels bundle.
    """
    libs = [p for p in loaded_blas_libraries() if ".libs/" not in p and "site-packages" not in p]
    names = " ".join(libs).lower()
    for kind in ("openblas", "mkl", "blis", "atlas"):
        if kind in names:
            return kind
    if any(re.search(r"/blas/libblas\.so", p) for p in libs):
        return "reference"
    if any("libblas.so" in p for p in libs):
        return "reference"
    return "unknown"
