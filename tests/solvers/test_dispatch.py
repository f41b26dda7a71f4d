"""The one solver dispatch: ``method`` forms, typed options, misspellings, ``auto``.

Why these must hold: ``method`` is read once (:mod:`ffdem.solvers.registry`),
so every form that names the same solver and options must give the same
numbers; a misspelled option must fail loudly with the name that was meant
instead of being silently ignored; and ``"auto"`` must run the same cost
estimate for a nonlinear model as for an elastic one (docs/architecture.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import loaded_model

import ffdem
from ffdem.analyses.options import NewtonOptions, parse_analysis_options
from ffdem.solvers.amg import AMGSolver
from ffdem.solvers.registry import (
    REGISTRY,
    AMGOptions,
    DirectOptions,
    PetscOptions,
    methods,
    parse_method,
)


def _nonlinear() -> ffdem.Model:
    s = ffdem.box_grid((3, 2, 2), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=1e9, friction_angle=35, cohesion=3e4, tensile_strength=1e6)
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (4e4, 1e4, -1e5))
    return m


@pytest.mark.parametrize(
    "keywords, meant",
    [
        ({"maxitr": 10}, "maxiter"),
        ({"backnd": "cholmod"}, "backend"),
        ({"max_iteration": 5}, "max_iterations"),
        ({"equilibrium_tl": 1e-6}, "equilibrium_tol"),
        ({"krylov_tl": 1e-6}, "krylov_tol"),
    ],
)
def test_misspelled_option_names_the_closest_valid_one(keywords: dict, meant: str) -> None:
    m = loaded_model()
    with pytest.raises(ffdem.InputError, match=f"did you mean '{meant}'"):
        ffdem.solve(m, **keywords)


def test_misspelled_method_and_pair_options_are_suggested() -> None:
    m = loaded_model()
    with pytest.raises(ffdem.InputError, match="unknown method 'direcct'; did you mean 'direct'"):
        ffdem.solve(m, method="direcct")
    with pytest.raises(ffdem.InputError, match="did you mean 'maxiter'"):
        ffdem.solve(m, method=("amg", {"max_iter": 100}))
    with pytest.raises(ffdem.InputError, match="did you mean 'density'"):
        ffdem.solve(m, method="explicit", densty=1.0)
    # No suggestion when nothing is close; the valid names are listed.
    with pytest.raises(ffdem.InputError, match=r"unknown solve options \['colour'\] \(valid:"):
        ffdem.solve(m, colour="red")


def test_method_forms_give_the_same_solve() -> None:
    """A name with flat keywords, a (name, dict) pair, a (name, dataclass) pair and a
    LinearSolver instance all build the same AMG solver: the same numbers, bit for bit."""
    ref = ffdem.solve(loaded_model(), method="amg", maxiter=400)
    pairs = [
        ("amg", {"maxiter": 400}),
        ("amg", AMGOptions(maxiter=400)),
        AMGSolver(tol=1e-8, maxiter=400),
    ]
    for method in pairs:
        r = ffdem.solve(loaded_model(), method=method)
        assert r.info["method"] == "amg"
        np.testing.assert_array_equal(r.dofs, ref.dofs)
    # An instance under "auto" is used, and auto says why.
    r = ffdem.solve(loaded_model(), solver=AMGSolver())
    assert r.info["auto"]["reason"] == "an AMGSolver was passed"
    np.testing.assert_array_equal(r.dofs, ref.dofs)


def test_aliases_map_to_the_one_spelling() -> None:
    spec, rest = parse_method("petsc", {"max_it": 7, "tangent": "full"})
    assert spec.options["petsc"] == PetscOptions(maxiter=7) and rest == {"tangent": "full"}
    spec, _ = parse_method("petsc", {"maxiter": 7})
    assert spec.options["petsc"].maxiter == 7
    assert parse_analysis_options({"max_iterations": 9}).newton == NewtonOptions(maxiter=9)
    assert NewtonOptions.from_keywords({"maxiter": 9}).maxiter == 9
    spec, _ = parse_method("auto", {"backend": "superlu", "maxiter": 50})
    assert spec.options == {
        "direct": DirectOptions(backend="superlu"),
        "amg": AMGOptions(maxiter=50),
    }


def test_options_are_frozen_and_checked() -> None:
    opts = NewtonOptions()
    with pytest.raises(AttributeError):
        opts.maxiter = 3  # type: ignore[misc]
    with pytest.raises(ffdem.InputError, match="unknown tangent"):
        NewtonOptions(tangent="secant")
    with pytest.raises(ffdem.InputError, match="unknown backend 'mumps'"):
        DirectOptions(backend="mumps")
    with pytest.raises(ffdem.InputError, match="unknown AMG options"):
        AMGOptions(amg={"smoother": 1})
    with pytest.raises(ffdem.InputError, match="pair must be"):
        ffdem.solve(loaded_model(), method=("amg",))


def test_registry_lists_every_method() -> None:
    assert set(methods()) == {"auto", "direct", "amg", "petsc", "explicit"}
    assert REGISTRY["amg"].block_rows and not REGISTRY["direct"].block_rows
    assert REGISTRY["petsc"].distributed


def test_auto_runs_the_cost_estimate_for_nonlinear_models(monkeypatch) -> None:
    """Before the registry a nonlinear model under "auto" always got the direct factor;
    now it gets the elastic model's estimate (reported in info["auto"]), and the
    choice it makes is the one the Newton solve uses."""
    r = ffdem.solve(_nonlinear(), steps=2)
    assert r.info["auto"]["method"] == "direct" and "flops" in r.info["auto"]
    assert r.info["method"] == "direct"
    monkeypatch.setenv("FFDEM_AUTO_METHOD", "amg")
    r_amg = ffdem.solve(_nonlinear(), steps=2)
    assert r_amg.info["method"] == "amg"
    np.testing.assert_allclose(r_amg.dofs, r.dofs, rtol=1e-6, atol=1e-12)
