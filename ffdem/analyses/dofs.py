"""The DOF arrays of a solve on its model's layout: constraints, loads, prescribed values.

:func:`~ffdem.analyses.common.prepare` plans the supports on the rigid six
DOFs of every block (a rigid motion strains nothing, so mechanisms and the
floating-model pin are found there). :func:`engine_dofs` extends that plan to
the model's :class:`~ffdem.kinds.DofLayout`: the DOFs a block's kind lacks
and the further DOFs the user fixed are constrained, the loads gain their
kind-specific part (the strain loads of the load dyads), and an in-situ state
subtracts its internal force F₀. For a rigid-only model every array is the
setup's own, unchanged: the one constraint treatment of every driver.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..assembly.insitu import check_initial_equilibrium, external_forces, initial_forces
from ..geometry.faces import FloatArray
from ..kinds import DofLayout
from ..laws.continuum import voigt_to_tensor
from ..model import Model
from .common import Setup
from .result import Result


@dataclass(frozen=True, eq=False)
class EngineDofs:
    """A solve's DOF arrays on the model's layout.

    Attributes
    ----------
    layout : DofLayout
    constrained : (N, nd) bool
        Fixed, prescribed, pinned (floating model), lacking or user-fixed DOFs.
    loads : (N, nd) float
        External loads at λ = 1 (less F₀ of an in-situ state).
    prescribed : (N, nd) float
        Prescribed values at λ = 1 (0 elsewhere).
    """

    layout: DofLayout
    constrained: np.ndarray
    loads: FloatArray
    prescribed: FloatArray

    @property
    def free_mask(self) -> np.ndarray:
        """(nd N,) bool: the DOFs the solve determines."""
        return ~self.constrained.ravel()

    @property
    def nd(self) -> int:
        """DOFs per block."""
        return self.layout.n_dofs


def engine_dofs(setup: Setup) -> EngineDofs:
    """The DOF arrays of ``setup`` on its model's layout (see the module notes).

    Raises
    ------
    InputError
        An in-situ state not in equilibrium with its loads and supports.
    """
    model = setup.model
    layout = model.layout()
    if layout.rigid:
        return EngineDofs(layout, setup.plan.constrained, setup.loads, setup.prescribed)
    n = model.system.n_blocks
    cons = ~layout.has
    cons[:, :6] |= setup.plan.constrained
    for name, mask in model.extra_fixed.items():
        if name in layout.names:
            cons[:, layout.names.index(name)] |= mask
    loads = layout.load_vector(setup.loads, model.load_dyads)
    if model.initial_stress is not None:  # start from the in-situ state: K Δq = F − F₀
        loads = loads - insitu_forces(setup, layout, cons)
    q = np.zeros((n, layout.n_dofs))
    q[:, :6] = setup.prescribed
    return EngineDofs(layout, cons, loads, q)


def insitu_forces(setup: Setup, layout: DofLayout, cons: np.ndarray) -> FloatArray:
    """Internal force F₀ (N, 12) of the model's in-situ state, checked for equilibrium.

    The state must balance the loads the model had when ``set_initial_stress``
    was called on every DOF that is not constrained (``cons``, (N, 12)).

    Raises
    ------
    InputError
        An unbalanced state, naming the net force and the worst block.
    """
    model = setup.model
    st = model.initial_stress
    assert st is not None and layout.n_dofs == 12
    F0 = initial_forces(model.system, st.tractions, st.block_stress, model.deformable)
    F = external_forces(st.loads, st.load_dyads)
    scale = max(float(np.abs(F).max(initial=0.0)), float(np.abs(F0).max(initial=0.0)))
    check_initial_equilibrium(F - F0, ~cons, scale, st.tol)
    return F0


def block_elasticity(model: Model) -> FloatArray:
    """Elasticity matrices (N, 6, 6), Pa: isotropic C of constant-strain blocks, 0 elsewhere."""
    return model.layout().strain_C(model.system)


def with_strain(model: Model, res: Result, e: FloatArray) -> Result:
    """The result with its strain field, and ``σ₀ + C : ε`` as stress of deformable blocks."""
    sig_v = np.einsum("nij,nj->ni", block_elasticity(model), e)
    d = model.deformable
    stress = res.stress.copy()
    stress[d] = voigt_to_tensor(sig_v[d], engineering=False)
    if model.initial_stress is not None:
        stress[d] += model.initial_stress.block_stress[d]
    strain = voigt_to_tensor(e, engineering=True)
    strain[~d] = 0.0
    return replace(res, stress=stress, strain=strain)


def with_kind_fields(
    model: Model, res: Result, dofs: FloatArray, layout: DofLayout | None = None
) -> Result:
    """The result with the kinds' fields of block DOFs ``dofs`` (N, nd): their further
    DOFs (``kind_dofs``), and for constant-strain blocks the strain and ``C : ε`` stress.

    ``layout`` defaults to the model's (a distributed piece passes the one all ranks share).
    """
    layout = model.layout() if layout is None else layout
    if layout.rigid:
        return res
    _, further = layout.split(dofs)
    res = replace(res, kind_dofs=np.array(further))
    if layout.path == "constant_strain":
        res = with_strain(model, res, further)
    return res


def initial_dofs(layout: DofLayout, initial: Result) -> FloatArray:
    """Block DOFs (N, nd) of an earlier result, as a staged solve on ``layout`` starts from."""
    out = np.array(layout.embed(np.asarray(initial.dofs, dtype=float)))
    if not layout.rigid and initial.kind_dofs is not None:
        _, further = layout.split(out)
        if initial.kind_dofs.shape != further.shape:
            raise ValueError("initial has another DOF layout")
        further[:] = initial.kind_dofs
    return out


__all__ = [
    "EngineDofs",
    "block_elasticity",
    "engine_dofs",
    "initial_dofs",
    "insitu_forces",
    "with_kind_fields",
    "with_strain",
]
