"""What a residual check can ask of a solve in double precision (docs/reliability.md).

Evaluating ``b − A x`` in floating point makes an error of about
``ε·(|A||x|)_i`` in row i, whatever solver produced x: no solution can be
certified below the *residual floor*

    floor = ε ‖|A| |x|‖₂ / ‖b‖₂ .

Where the stiffness contrast makes ``‖|A||x|‖ ≫ ‖b‖`` (a long chain of
springs, a soft layer that moves far under loads that stiff rows carry), the
floor exceeds a tight ``tol``; a solve is then judged converged at
:data:`FLOOR_FACTOR` times its floor instead of being refused (CHOLMOD and
SuperLU left 0.1–0.3 × the floor on chains of 50 to 400 blocks; iterative
refinement did not lower it), and reports both in ``info``. The benchmark suite uses the same number
(:func:`ffdem.benchmarks.runner.residual_floor`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: A residual within this multiple of the floor is as good as double precision certifies.
FLOOR_FACTOR = 4.0

EPS = float(np.finfo(float).eps)


def residual_floor(A: Any, x: np.ndarray, b: np.ndarray) -> float:
    """``ε ‖|A||x|‖ / ‖b‖`` (0 for b = 0): the smallest certifiable relative residual.

    Parameters
    ----------
    A : (n, n) sparse matrix
    x, b : (n,) float
    """
    nb = float(np.linalg.norm(b))
    if nb == 0 or not np.all(np.isfinite(x)):
        return 0.0
    return EPS * float(np.linalg.norm(abs(A) @ np.abs(x))) / nb


def attainable(tol: float, floor: float) -> float:
    """The relative residual a solve is held to: ``max(tol, FLOOR_FACTOR · floor)``."""
    return max(float(tol), FLOOR_FACTOR * float(floor))


__all__ = ["EPS", "FLOOR_FACTOR", "attainable", "residual_floor"]
