"""Bad input raises InputError (or MechanismError) naming the offending item."""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem import InputError, MechanismError


@pytest.fixture
def model() -> ffdem.Model:
    return ffdem.Model(ffdem.box_grid((3, 2, 2), 1.0), ffdem.Elastic(1e9, 1e9))


@pytest.mark.parametrize(
    ("kn", "ks", "name"),
    [(0.0, 1.0, "kn"), (-1.0, 1.0, "kn"), (1.0, np.nan, "ks"), (1.0, np.inf, "ks"), ("a", 1, "kn")],
)
def test_non_positive_or_non_finite_stiffness(kn, ks, name) -> None:
    """Springs must be positive and finite; the message names the parameter."""
    with pytest.raises(InputError, match=name):
        ffdem.Elastic(kn, ks)
    with pytest.raises(InputError, match=name):
        ffdem.NoTension(kn, ks)


def test_from_continuum_checks_and_values() -> None:
    """kn = E/h and ks = 2G/h; bad E, ν or h are named."""
    law = ffdem.Elastic.from_continuum(2.6e9, 0.3, 2.0)
    assert law.kn == pytest.approx(1.3e9)
    assert law.ks == pytest.approx(2 * 1e9 / 2.0)
    for args, name in (((0, 0.3, 1), "E"), ((1e9, 0.5, 1), "nu"), ((1e9, 0.3, -1), "spacing")):
        with pytest.raises(InputError, match=name):
            ffdem.Elastic.from_continuum(*args)


def test_mohr_coulomb_parameters_checked() -> None:
    """Friction angle range and residual strengths above the peak are rejected."""
    with pytest.raises(InputError, match="friction_angle"):
        ffdem.MohrCoulomb(1e9, 1e9, friction_angle=95)
    with pytest.raises(InputError, match="residual_cohesion"):
        ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e5, residual_cohesion=2e5)


def test_mask_of_wrong_length(model) -> None:
    """A boolean mask must have one entry per block (or face, or contact)."""
    with pytest.raises(InputError, match="block mask has shape \\(5,\\).*length 12"):
        model.fix(np.ones(5, dtype=bool))
    with pytest.raises(InputError, match="boundary face mask"):
        model.add_traction(np.ones(3, dtype=bool), (0, 0, 1.0))
    with pytest.raises(InputError, match="contact mask"):
        model.set_law(np.ones(2, dtype=bool), ffdem.Elastic(1, 1))


def test_index_out_of_range(model) -> None:
    """Indices past the number of blocks are named."""
    with pytest.raises(InputError, match="block index 12 is out of range"):
        model.add_force([0, 12], (0, 0, 1.0))
    with pytest.raises(InputError, match="integer indices"):
        model.fix([0.5])


def test_integer_zero_one_array_is_not_taken_as_indices(model) -> None:
    """An int 0/1 array of length N is a mask given with the wrong dtype: refuse it."""
    mask = (model.system.centroids[:, 2] > 1.0).astype(int)
    with pytest.raises(InputError, match="integer array of 0s and 1s"):
        model.fix(mask)
    model.fix(mask.astype(bool))  # the boolean mask is fine


def test_shape_errors_are_input_errors(model) -> None:
    """Wrong-length density or spacing arrays are named, not numpy broadcast errors."""
    with pytest.raises(InputError, match="density must be a scalar or have shape \\(12,\\)"):
        model.add_gravity(np.ones(5))
    with pytest.raises(InputError, match="spacing must be a number or 3 numbers"):
        ffdem.box_grid((2, 2, 2), (1.0, 2.0))


def test_overflowing_loads_are_refused(model) -> None:
    """Loads that overflow to inf are reported instead of returning NaN fields."""
    model.fix([0])
    model.add_force([5, 5], np.array([[1e308, 0, 0], [1e308, 0, 0]]))
    with pytest.raises(InputError, match="load on block 5 is not finite"):
        ffdem.solve(model)


def test_unknown_dof_name(model) -> None:
    """DOF names are ux uy uz rx ry rz (or the groups); others are named in the error."""
    with pytest.raises(InputError, match="unknown DOF name 'uw'"):
        model.fix([0], dofs=["ux", "uw"])
    with pytest.raises(InputError, match="unknown DOF name 'xyz'"):
        model.fix([0], dofs="xyz")


def test_block_both_fixed_and_prescribed(model) -> None:
    """A DOF cannot be fixed and prescribed at once, in either order."""
    model.fix([1], dofs="translation")
    with pytest.raises(InputError, match="block 1 DOF ux is fixed"):
        model.prescribe([1], (0.1, 0, 0))
    model.prescribe([2], (0.1, 0, 0))
    with pytest.raises(InputError, match="block 2 DOF uy is already prescribed"):
        model.fix([2], dofs=["uy"])
    # Rotations of a block with prescribed translations may be fixed.
    model.fix([2], dofs="rotation")


def test_bad_load_values(model) -> None:
    """Loads of the wrong shape or with NaN are rejected."""
    with pytest.raises(InputError, match="force must have shape"):
        model.add_force([0, 1], np.ones((3, 3)))
    with pytest.raises(InputError, match="force has non-finite"):
        model.add_force([0], (np.nan, 0, 0))
    with pytest.raises(InputError, match="traction must have shape"):
        model.add_traction([0], lambda p: np.ones((len(p), 2)))
    with pytest.raises(InputError, match="density of block 3"):
        model.add_gravity(np.array([1.0, 1, 1, -1, 1, 1, 1, 1, 1, 1, 1, 1]))


def test_unequilibrated_load_on_floating_model(model) -> None:
    """No supports and a net load: the error names the net force and moment."""
    model.add_force([5], (0.0, 0.0, -1000.0))
    with pytest.raises(InputError, match=r"net force \[ *0\. +0\. +-1000\.\] N, net moment"):
        ffdem.solve(model)


def test_isolated_block_is_a_mechanism() -> None:
    """A block with no contacts and no support is named."""
    import meshio

    g = ffdem.box_grid((3, 1, 1), 1.0)
    cells = g.mesh_cells[0][1]
    pts = np.vstack([g.mesh_points, g.mesh_points[cells[0]] + [0, 0, 5.0]])
    extra = np.arange(len(g.mesh_points), len(pts))[None]
    s = ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", np.vstack([cells, extra]))]))
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    with pytest.raises(MechanismError, match="block 3 has no contacts") as exc:
        ffdem.solve(m)
    assert list(exc.value.blocks) == [3]


def test_partial_support_mechanism_names_modes(model) -> None:
    """Supports that leave rigid modes free are reported with the modes."""
    model.fix(np.arange(12), dofs=["uz"])
    with pytest.raises(MechanismError, match="translation along x, y and rotation about z") as exc:
        ffdem.solve(model)
    assert len(exc.value.blocks) == 12
    fresh = ffdem.Model(model.system, ffdem.Elastic(1e9, 1e9))
    fresh.fix([0, 11], dofs="translation")  # a hinge axis through two block centroids
    with pytest.raises(MechanismError, match=r"rotation about the axis direction\(s\) \[-?0\.816"):
        ffdem.solve(fresh)


def test_solve_arguments(model) -> None:
    """Unknown methods and options are rejected by name."""
    model.fix([0])
    with pytest.raises(InputError, match="unknown method 'magic'"):
        ffdem.solve(model, method="magic")
    with pytest.raises(InputError, match="unknown solve options \\['colour'\\]"):
        ffdem.solve(model, colour="red")
    with pytest.raises(InputError, match="unknown backend 'mumps'"):
        ffdem.solve(model, backend="mumps")
    with pytest.raises(InputError, match="unknown ordering 'bogus'"):
        ffdem.solve(model, ordering="bogus")
    with pytest.raises(InputError, match="tol"):
        ffdem.solve(model, tol="x")
    with pytest.raises(InputError, match="steps"):
        ffdem.solve(model, steps=True)


def test_box_grid_arguments() -> None:
    """Non-positive spacing or shape, and NaN origin, are rejected."""
    with pytest.raises(InputError, match="spacing"):
        ffdem.box_grid((2, 2, 2), 0.0)
    with pytest.raises(InputError, match="shape"):
        ffdem.box_grid((2, 0, 2), 1.0)
    with pytest.raises(InputError, match="shape must be three integers"):
        ffdem.box_grid((2.7, 1, 1), 1.0)
    with pytest.raises(InputError, match="origin"):
        ffdem.box_grid((2, 2, 2), 1.0, origin=(0, np.nan, 0))


# Issue "Reliability" item 12: value types. Each bad value must be an InputError that
# names the argument, not NumPy's ValueError/TypeError from deep inside the model.
@pytest.mark.parametrize(
    "call, name",
    [
        (lambda m: m.add_force([0], "abc"), "force"),
        (lambda m: m.add_force([0, 1], [[1, 2, 3], [1, 2]]), "force"),
        (lambda m: m.add_force([0], [1j, 0, 0]), "force"),
        (lambda m: m.add_force([0], [1, 0, 0], point="x"), "point"),
        (lambda m: m.prescribe([0], "abc"), "displacement"),
        (lambda m: m.prescribe([0], [1j, 0, 0]), "displacement"),
        (lambda m: m.prescribe([0], [0, 0, 0], rotation="a"), "rotation"),
        (lambda m: m.fix([0], dofs=None), "dofs"),
        (lambda m: m.fix([0], dofs=3), "dofs"),
        (lambda m: m.add_gravity("a"), "density"),
        (lambda m: m.add_gravity(2000.0, g="abc"), "g"),
        (lambda m: m.add_traction([0], "a"), "traction"),
        (lambda m: m.add_traction([0], lambda p: "x"), "traction"),
    ],
)
def test_value_types_are_input_errors_naming_the_argument(model, call, name) -> None:
    with pytest.raises(ffdem.InputError, match=name):
        call(model)


def test_overflowing_penalty_stiffness_is_refused(model) -> None:
    # kn = 1e308 was accepted and then crashed AMG and the explicit time step.
    with pytest.raises(ffdem.InputError, match="stiffness entries"):
        ffdem.Model(model.system, ffdem.Elastic(1e308, 1e308))
    with pytest.raises(ffdem.InputError, match="penalty"):
        model.set_law([0], ffdem.Elastic(1e200, 1e3))
    ffdem.Model(model.system, ffdem.Elastic(1e16, 1e16))  # a stiff but sound penalty
