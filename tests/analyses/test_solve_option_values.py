"""Solve options with bad values: InputError naming the option, never a hang (issue 16, 6 and 12).

The values below once looped forever (``max_step=0``, ``max_step`` below
``min_step``), ran λ backwards (``max_step < 0``), were accepted silently
(NaN, a bogus AMG strength, ``line_search='no'`` taken as true), reported a
false collapse (``energy_tol=-1``) or raised TypeError / ValueError /
PETSc.Error. Each solve runs under an alarm, so a regression fails instead of
hanging the suite.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

import numpy as np
import pytest

import ffdem
from ffdem import InputError

#: Seconds a case may take before it counts as a hang (the solves here take < 1 s).
HANG = 30


@contextlib.contextmanager
def within(seconds: int = HANG) -> Iterator[None]:
    """Fail (TimeoutError) instead of hanging when the body runs past ``seconds``."""

    def on_alarm(*_: object) -> None:
        raise TimeoutError(f"still running after {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def column(nonlinear: bool = True, n: int = 3) -> ffdem.Model:
    """A clamped column of n unit blocks under a lateral and vertical top load."""
    law = ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e4) if nonlinear else ffdem.Elastic(1e9, 1e9)
    m = ffdem.Model(ffdem.box_grid((1, 1, n), 1.0), law)
    m.fix([0])
    m.add_force([n - 1], (1e3, 0, -1e4))
    return m


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"max_step": 0}, "max_step"),
        ({"max_step": 0.0}, "max_step"),
        ({"max_step": 1e-9}, "max_step"),  # below min_step: ~1e9 steps
        ({"max_step": 1e-3, "min_step": 1e-2}, "max_step"),
    ],
)
def test_max_step_that_would_hang_is_refused(options, name) -> None:
    """max_step = 0 never advanced λ; max_step < min_step never finished."""
    with within(), pytest.raises(InputError, match=name):
        ffdem.solve(column(), steps=3, **options)


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"maxiter": None}, "maxiter"),
        ({"maxiter": "abc"}, "maxiter"),
        ({"maxiter": 0}, "maxiter"),
        ({"maxiter": 2.5}, "maxiter"),
        ({"equilibrium_tol": "x"}, "equilibrium_tol"),
        ({"equilibrium_tol": np.nan}, "equilibrium_tol"),
        ({"max_step": "a"}, "max_step"),
        ({"max_step": -0.1}, "max_step"),  # ran λ backwards
        ({"max_step": np.nan}, "max_step"),  # was accepted silently
        ({"max_step": np.inf}, "max_step"),
        ({"energy_tol": -1}, "energy_tol"),  # reported "collapse at λ = 0"
        ({"energy_tol": 0}, "energy_tol"),
        ({"energy_tol": "x"}, "energy_tol"),
        ({"checkpoint": 123}, "checkpoint"),
        ({"resume": 1.5}, "resume"),
        ({"line_search": "no"}, "line_search"),  # a non-empty string is truthy
        ({"line_search": 1}, "line_search"),
        ({"min_step": 1 + 0j}, "min_step"),
        ({"krylov_tol": "1e-8"}, "krylov_tol"),
    ],
)
def test_newton_option_values_are_checked(options, name) -> None:
    """Each bad value is an InputError naming its option, before any work."""
    with within(), pytest.raises(InputError, match=name):
        ffdem.solve(column(), steps=3, **options)


@pytest.mark.parametrize(
    "options",
    [{"min_step": np.float32(1e-3)}, {"max_step": np.float64(0.5)},
     {"line_search": np.bool_(False)}, {"energy_tol": np.float32(1e-8)},
     {"maxiter": np.int32(40)}],
)  # fmt: skip
def test_numpy_scalars_are_valid_option_values(options) -> None:
    """A valid np.float32(1e-3) min_step was refused; numpy scalars are numbers."""
    with within():
        r = ffdem.solve(column(), steps=3, **options)
    assert r.converged and r.load_factor == 1.0


@pytest.mark.parametrize(
    ("method", "options", "name"),
    [
        ("amg", {"amg": None}, "amg"),
        ("amg", {"amg": {"strength": "bogus"}}, "strength"),  # was accepted silently
        ("amg", {"amg": {"strength": ("bogus", {})}}, "strength"),
        ("amg", {"amg": {"presmoother": "nonsense"}}, "presmoother"),
        ("amg", {"amg": {"max_coarse": 0}}, "max_coarse"),
        ("amg", {"amg": {"max_levels": "3"}}, "max_levels"),
        ("amg", {"amg": {"filter_weak_fraction": 2.0}}, "filter_weak_fraction"),
        ("amg", {"amg": {"reuse_aggregates": "yes"}}, "reuse_aggregates"),
        ("amg", {"amg": {"setup": "quick"}}, "setup"),
        ("amg", {"maxiter": None}, "maxiter"),
        ("direct", {"backend": 3}, "backend"),
        ("direct", {"ordering": "bogus"}, "ordering"),
    ],
)
def test_solver_option_values_are_checked(method, options, name) -> None:
    """Solver options are checked by their dataclass (registry) before any work."""
    for nonlinear in (False, True):
        with within(), pytest.raises(InputError, match=name):
            ffdem.solve(column(nonlinear), method, steps=2, **options)


def test_valid_amg_method_options_still_accepted() -> None:
    """The value checks accept pyamg's own spellings (pair, per-level list)."""
    amg = {"strength": [("symmetric", {"theta": 0.0})], "presmoother": "gauss_seidel",
           "postsmoother": ("gauss_seidel", {"sweep": "symmetric"}), "max_coarse": 10}  # fmt: skip
    r = ffdem.solve(column(False, 4), "amg", amg=amg)
    ref = ffdem.solve(column(False, 4), "direct")
    assert np.allclose(r.dofs, ref.dofs, rtol=1e-6, atol=1e-12 * np.abs(ref.dofs).max())


@pytest.mark.parametrize("petsc_options", [{"ksp_type": "bogus"}, "-pc_type bogus",
                                           {"ksp_rtol": "abc"}])  # fmt: skip
def test_bogus_petsc_option_value_is_input_error(petsc_options) -> None:
    """PETSc refusing an option value was a bare PETSc.Error; now InputError naming it."""
    pytest.importorskip("petsc4py")
    with within(), pytest.raises(InputError, match="petsc_options"):
        ffdem.solve(column(False), "petsc", petsc_options=petsc_options)
