"""Block kinds as data: the registry, the layout, and kinds the drivers have never seen.

Each test says why it would fail. The toy kinds are registered here, inside the
tests, and solved through ``ffdem.solve`` with no driver edited: that is the
promise of :mod:`ffdem.kinds` (docs/architecture.md, "Where to add a block kind").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import ffdem
from ffdem.assembly import deformable as dfm
from ffdem.kinds import (
    RIGID_DOFS,
    ConstantStrain,
    DofLayout,
    Rigid,
    register_kind,
    registered_kinds,
)
from ffdem.laws.continuum import isotropic_C


@register_kind
@dataclass(frozen=True)
class TwinStrain:
    """ConstantStrain under another name: the drivers take the generic kernels for it."""

    E: float
    nu: float
    name: ClassVar[str] = "test_twin_strain"
    n_dofs: ClassVar[int] = 12
    dof_names: ClassVar[tuple[str, ...]] = ConstantStrain.dof_names
    dof_groups: ClassVar[dict[str, tuple[str, ...]]] = {"strain": ConstantStrain.dof_names[6:]}

    def point_map(self, r: np.ndarray) -> np.ndarray:
        return dfm.block_B(r)

    def stiffness(self, volumes: np.ndarray) -> np.ndarray:
        out = np.zeros((len(volumes), 12, 12))
        out[:, 6:, 6:] = volumes[:, None, None] * isotropic_C(self.E, self.nu)
        return out

    def load_vector(self, forces: np.ndarray, dyads: np.ndarray) -> np.ndarray:
        return np.concatenate([forces, dfm.strain_loads(dyads)], axis=1)

    def mass(self, mass: np.ndarray, inertia: np.ndarray, volumes: np.ndarray) -> np.ndarray:
        return np.ones((len(mass), 12))


@register_kind
@dataclass(frozen=True)
class NormalStrain:
    """A 9-DOF kind: rigid motion plus the three normal strains (no shear), modulus E."""

    E: float
    name: ClassVar[str] = "test_normal_strain"
    n_dofs: ClassVar[int] = 9
    dof_names: ClassVar[tuple[str, ...]] = (*RIGID_DOFS, "exx", "eyy", "ezz")
    dof_groups: ClassVar[dict[str, tuple[str, ...]]] = {}

    def point_map(self, r: np.ndarray) -> np.ndarray:
        return dfm.block_B(r)[:, :, :9]  # E(r) columns of εxx, εyy, εzz

    def stiffness(self, volumes: np.ndarray) -> np.ndarray:
        out = np.zeros((len(volumes), 9, 9))
        out[:, [6, 7, 8], [6, 7, 8]] = volumes[:, None] * self.E
        return out

    def load_vector(self, forces: np.ndarray, dyads: np.ndarray) -> np.ndarray:
        return np.concatenate([forces, dfm.strain_loads(dyads)[:, :3]], axis=1)

    def mass(self, mass: np.ndarray, inertia: np.ndarray, volumes: np.ndarray) -> np.ndarray:
        return np.ones((len(mass), 9))


def _column(kind: object | None, law: object, n: int = 4) -> ffdem.Model:
    """A column of n 1 m blocks, base fixed, a top traction (1 MPa down, 0.1 MPa along x)."""
    s = ffdem.box_grid((1, 1, n), 1.0)
    m = ffdem.Model(s, law)
    if kind is not None:
        m.set_kind(s.centroids[:, 2] > 1.0, kind)
    m.fix([0])
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (1e5, 0.0, -1e6))
    return m


def test_registry_has_the_two_kinds_and_refuses_bad_ones() -> None:
    """Rigid and ConstantStrain are registered; a class without the protocol, or whose
    DOFs do not start with the rigid six, is refused by name (else a kind could silently
    break the supports, which act on the first six DOFs of every block)."""
    kinds = registered_kinds()
    assert kinds["rigid"] is Rigid and kinds["constant_strain"] is ConstantStrain

    class NoMap:
        name = "test_no_map"
        n_dofs = 6
        dof_names = RIGID_DOFS

    with pytest.raises(ffdem.InputError, match="point_map"):
        register_kind(NoMap)

    @dataclass(frozen=True)
    class Shuffled(TwinStrain):
        name: ClassVar[str] = "test_shuffled"
        dof_names: ClassVar[tuple[str, ...]] = ("uy", "ux", *ConstantStrain.dof_names[2:])

    with pytest.raises(ffdem.InputError, match="starting with"):
        register_kind(Shuffled)
    s = ffdem.box_grid((2, 1, 1), 1.0)
    with pytest.raises(ffdem.InputError, match="registered block kind"):
        ffdem.Model(s, ffdem.Elastic(1e9, 1e9)).set_kind([0], object())


def test_layout_paths_and_lacking_dofs() -> None:
    """The layout takes the block size of the largest kind, the fast kernels where it
    can, and marks the DOFs a block's kind lacks (they are constrained to zero)."""
    s = ffdem.box_grid((3, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    assert m.layout().path == "rigid" and m.layout().n_dofs == 6
    m.set_deformable([1], E=1e9, nu=0.2)
    lay = m.layout()
    assert lay.path == "constant_strain" and lay.n_dofs == 12
    assert lay.has[1].all() and not lay.has[0, 6:].any() and lay.has[0, :6].all()
    m.set_kind([2], NormalStrain(1e9))
    lay = m.layout()
    assert lay.path == "generic" and lay.n_dofs == 12  # the union of the names
    assert lay.has[2, :9].all() and not lay.has[2, 9:].any()
    assert isinstance(lay, DofLayout)


def test_a_kind_no_block_has_adds_no_columns() -> None:
    """A kind listed by the model but given to no block (a rank's piece of a distributed
    model whose deformable blocks are all elsewhere) must not break the layout: it
    raised deep in the MPI solve on one rank while the others waited."""
    s = ffdem.box_grid((2, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.set_deformable(np.zeros(2, dtype=bool), E=1e9, nu=0.2)
    assert m.layout().rigid
    wide = DofLayout.build(tuple(m.kinds), m.kind_index, wide=True)
    assert wide.path == "constant_strain" and not wide.has[:, 6:].any()


def test_fix_names_the_kind_that_lacks_a_dof() -> None:
    """``fix(blocks, "exx")`` on blocks that have no such DOF used to be a silent no-op."""
    s = ffdem.box_grid((2, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    with pytest.raises(ffdem.InputError, match="none of the selected blocks has it"):
        m.fix([0], "exx")
    m.set_deformable([1], E=1e9, nu=0.2)
    m.fix([0, 1], "strain")  # block 1 has them: held at zero there
    assert m.strain_fixed[1].all()


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_a_kind_registered_here_solves_as_its_builtin_twin(method: str) -> None:
    """TwinStrain is ConstantStrain's mathematics through the generic layout kernels
    (point maps, contact matrices Σ w Bᵀ D B, the kind's stiffness and loads); the
    answers must agree with the 12-DOF fast path to rounding, or the generic kernels
    (which any new kind uses) are wrong."""
    law = ffdem.Elastic(2e10, 8e9)
    ref = ffdem.solve(_column(ConstantStrain(3e9, 0.25), law), method=method, tol=1e-12)
    new_model = _column(TwinStrain(3e9, 0.25), law)
    assert new_model.layout().path == "generic"
    new = ffdem.solve(new_model, method=method, tol=1e-12)
    scale = np.abs(ref.displacement).max()
    np.testing.assert_allclose(new.displacement, ref.displacement, atol=1e-9 * scale)
    np.testing.assert_allclose(
        new.kind_dofs, ref.kind_dofs, atol=1e-9 * np.abs(ref.kind_dofs).max()
    )
    np.testing.assert_allclose(
        new.contact_normal_stress, ref.contact_normal_stress, rtol=1e-9, atol=1.0
    )


def test_a_nine_dof_kind_passes_the_uniaxial_patch_test() -> None:
    """NormalStrain blocks stacked under a uniform top pressure σ, with rigid joints
    (k → large), strain by σ / E in z and by nothing laterally (no Poisson coupling in
    this kind): the block stiffness V E and the strain loads of the tractions must be
    right for the 9-DOF layout, which no driver knows."""
    s = ffdem.box_grid((1, 1, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e14, 1e14))
    E, sig = 5e9, -2e6
    m.set_kind(s.centroids[:, 2] > 1.0, NormalStrain(E))
    m.fix([0])
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (0.0, 0.0, sig))
    # The lateral faces are free, the base joint's reaction σ on the z faces only.
    r = ffdem.solve(m, method="direct", tol=1e-12)
    assert m.layout().n_dofs == 9 and r.kind_dofs is not None
    np.testing.assert_allclose(r.kind_dofs[1:, 2], sig / E, rtol=1e-6)  # εzz
    assert np.abs(r.kind_dofs[1:, :2]).max() < 1e-6 * abs(sig / E)


def test_a_registered_kind_runs_newton_with_a_nonlinear_law() -> None:
    """The Newton driver on the generic layout: a Mohr–Coulomb column that stays
    elastic gives the linear answer of the same model (strength far above the load)."""
    mc = ffdem.MohrCoulomb(kn=2e10, ks=8e9, friction_angle=40.0, cohesion=1e9,
                           tensile_strength=1e9)  # fmt: skip
    lin = ffdem.solve(_column(NormalStrain(4e9), ffdem.Elastic(2e10, 8e9)), method="direct",
                      tol=1e-12)  # fmt: skip
    non = ffdem.solve(_column(NormalStrain(4e9), mc), steps=2, tol=1e-10)
    assert non.converged and non.point_state is not None
    np.testing.assert_allclose(non.displacement, lin.displacement,
                               atol=1e-7 * np.abs(lin.displacement).max())  # fmt: skip
