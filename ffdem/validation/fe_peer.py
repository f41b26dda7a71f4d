"""A finite-element peer of the seed case: scikit-fem on the same cube, loads and metric.

Physics
-------
The Boussinesq cube of :mod:`ffdem.validation.boussinesq`: a 70 m cube of
isotropic linear elastic material (G = 3·10⁷ Pa, Poisson's ratio ν), a
vertical point load P = 100 kN at the centre of its free top face, and on the
five other faces (x = 0, x = 70, y = 0, y = 70, z = 0) the tractions σ·n of
the Boussinesq half-space solution. It is discretised by standard
displacement finite elements: a regular n × n × n grid of trilinear hexahedra
(``"hex1"``, scikit-fem's ``ElementHex1``), or the same grid with each cube
split into six linear tetrahedra (``"tet1"``, ``ElementTetP1``).

- The side tractions are the analytic ``σ(x)·n`` integrated on the boundary
  facets with a facet basis (Gauss rule of order 4); the point load goes to
  the nodes through the basis functions at the load point (a facet centre
  for odd n, a node for even n).
- The model has no supports (floating, traction only). The load vector is
  projected onto the loads that the six rigid modes do not see (net force and
  moment zero, the quadrature's small imbalance removed), and six DOFs are
  pinned (3-2-1 at three corners of the base), which removes the rigid modes
  and nothing else. The solution is then shifted by the rigid motion that
  makes its mean translation and mean rotation over the cube zero, as the
  block models' floating solve does, so that the z = 0 datum sees the same
  convention.
- Results are taken per cube of the grid, at the n³ points where the block
  models have their centroids: the displacement at the cube centre, and the
  cube's mean stress (``C : ε`` averaged over the element, or the cube's six
  tetrahedra). The errors are :func:`ffdem.validation.boussinesq.measure_fields`,
  the block cases' own metric (R ≥ 5h and R ≥ 20 m, rigid fit, z = 0 datum).

The cube grid is regular, so every element of one shape has the same
stiffness: :func:`stiffness` asks scikit-fem for one element matrix per
distinct shape and scatters it (:func:`reference_stiffness`, scikit-fem's own
full assembly, is its gold reference in the tests). The linear solve is the
library's direct solver (CHOLMOD, SuperLU without it).

Run ``python -m ffdem.validation.fe_peer --n 11 15 21 [--nu 0.3] [--element hex1]``;
it prints one row per size and the fitted orders over R ≥ 20 m. Needs the
``validation`` extra (``pip install 'ffdem[validation]'``: scikit-fem).

``--compare --block-n 11 15 21 35`` also runs the deformable-block ladder
(:func:`ffdem.validation.deformable.ladder`, ``method="auto"``: AMG above
8000 blocks) in the same process and prints, for every block size, the FE wall
time interpolated at the block model's displacement and σ_z errors and the
ratio ``time_blocks / time_FE`` (:mod:`ffdem.validation.equal_error`).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

import ffdem
from ffdem.solvers.direct import direct_solver

from .boussinesq import Case, analytic, fitted_rate, measure_fields

#: Element families of the peer.
ELEMENTS = ("hex1", "tet1")
#: Quadrature order of the stiffness: exact for both elements on the affine cube grid
#: (2 × 2 × 2 Gauss points for the hexahedra).
INTORDER = 2


def _skfem() -> Any:
    try:
        import skfem
    except ImportError as exc:  # pragma: no cover - scikit-fem is in the validation extra
        raise ffdem.InputError(
            "the finite-element peer needs scikit-fem: pip install 'ffdem[validation]'"
        ) from exc
    return skfem


@dataclass(frozen=True)
class FECase:
    """One finite-element run of the seed case.

    Attributes
    ----------
    n : int
        Cubes per side of the grid (≥ 2); the evaluation points are the n³
        cube centres, the centroids of the n³-block models.
    nu : float
        Poisson's ratio.
    element : {"hex1", "tet1"}
        Trilinear hexahedra, or six linear tetrahedra per cube.
    size, P, G : float
        Cube side (m), point load (N, down) and shear modulus (Pa), as :class:`Case`.
    """

    n: int = 35
    nu: float = 0.3
    element: str = "hex1"
    size: float = 70.0
    P: float = 1.0e5
    G: float = 3.0e7

    @property
    def case(self) -> Case:
        """The block-model case with the same cube, load and evaluation points."""
        return Case(n=self.n, nu=self.nu, bc="traction", size=self.size, P=self.P, G=self.G)

    @property
    def label(self) -> str:
        return f"{self.n}³ ν={self.nu:g} traction FE {self.element}"

    def check(self) -> None:
        """Raise :class:`ffdem.InputError` for a bad size, ratio or element."""
        if self.n < 2:
            raise ffdem.InputError(f"the FE grid needs n >= 2 cubes per side, got {self.n}")
        if not -1.0 < self.nu < 0.5:
            raise ffdem.InputError(f"Poisson's ratio must lie in (-1, 0.5), got {self.nu}")
        if self.element not in ELEMENTS:
            raise ffdem.InputError(f"unknown element {self.element!r}; use one of {ELEMENTS}")


def make_basis(fc: FECase) -> Any:
    """The scikit-fem vector basis on the n³ grid (hexahedra or tetrahedra).

    Its quadrature serves the read-out (:func:`cube_fields`) only: one point at
    the centre of each hexahedron, where the gradient of a trilinear field on a
    box equals its element mean (the stiffness has its own, exact, rule).
    """
    fc.check()
    skfem = _skfem()
    x = np.linspace(0.0, fc.size, fc.n + 1)
    if fc.element == "hex1":
        mesh = skfem.MeshHex.init_tensor(x, x, x)
        elem = skfem.ElementVector(skfem.ElementHex1())
        centre = (np.full((3, 1), 0.5), np.ones(1))  # reference cube [0, 1]³
        return skfem.Basis(mesh, elem, quadrature=centre)
    mesh = skfem.MeshTet.init_tensor(x, x, x)
    elem = skfem.ElementVector(skfem.ElementTetP1())
    return skfem.Basis(mesh, elem, intorder=INTORDER)


def _lame(fc: FECase) -> tuple[float, float]:
    E = 2.0 * fc.G * (1.0 + fc.nu)
    return E * fc.nu / ((1.0 + fc.nu) * (1.0 - 2.0 * fc.nu)), fc.G


def _form(fc: FECase) -> Any:
    from skfem.models.elasticity import linear_elasticity

    return linear_elasticity(*_lame(fc))


def reference_stiffness(fc: FECase, basis: Any) -> sp.csr_matrix:
    """scikit-fem's own assembly of the stiffness (3M, 3M): gold reference of :func:`stiffness`."""
    skfem = _skfem()
    full = skfem.Basis(basis.mesh, basis.elem, intorder=INTORDER)
    return _form(fc).assemble(full).tocsr()


def stiffness(fc: FECase, basis: Any) -> sp.csr_matrix:
    """The stiffness (3M, 3M), N/m, from one scikit-fem element matrix per element shape.

    Elements whose nodes sit at the same offsets from their first node (to
    1e-9 h) have the same matrix; scikit-fem assembles it on one element of
    each such group, and the matrices are scattered to every element.
    """
    skfem = _skfem()
    mesh = basis.mesh
    h = fc.size / fc.n
    rel = mesh.p[:, mesh.t] - mesh.p[:, mesh.t[0]][:, None, :]  # (3, nodes, elements)
    sig = np.round(rel.transpose(2, 1, 0).reshape(mesh.t.shape[1], -1) / h, 6)
    shapes, group = np.unique(sig, axis=0, return_inverse=True)
    group = group.ravel()
    dofs = basis.element_dofs  # (local, elements)
    nloc = dofs.shape[0]
    rows, cols, vals = [], [], []
    form = _form(fc)
    for g in range(len(shapes)):
        members = np.flatnonzero(group == g)
        e0 = int(members[0])
        one = skfem.Basis(mesh, basis.elem, elements=np.array([e0]), intorder=INTORDER)
        Kg = form.assemble(one).tocsr()
        loc = dofs[:, e0]
        Ke = Kg[loc][:, loc].toarray()
        d = dofs[:, members]  # (local, members)
        rows.append(np.repeat(d, nloc, axis=0).ravel())
        cols.append(np.tile(d, (nloc, 1)).ravel())
        vals.append(np.repeat(Ke.reshape(-1, 1), len(members), axis=1).ravel())
    ndof = basis.N
    K = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(ndof, ndof)
    )
    return K.tocsr()


def traction_load(fc: FECase, basis: Any) -> np.ndarray:
    """(3M,) nodal forces, N, of the Boussinesq tractions σ·n on the five non-loaded faces."""
    skfem = _skfem()
    from skfem.helpers import dot

    mesh = basis.mesh
    case = fc.case
    tol = 1e-9 * fc.size
    facets = mesh.facets_satisfying(lambda x: x[2] < fc.size - tol, boundaries_only=True)
    fb = skfem.FacetBasis(mesh, basis.elem, facets=facets, intorder=4)

    @skfem.LinearForm
    def load(v: Any, w: Any) -> Any:
        shape = w.x.shape  # (3, facets, points)
        pts = np.asarray(w.x).reshape(3, -1).T
        nrm = np.asarray(w.n).reshape(3, -1).T
        _, sig = analytic(case, pts)
        t = np.einsum("qij,qj->iq", sig, nrm).reshape(shape)
        return dot(t, v)

    return np.asarray(load.assemble(fb))


def point_load(fc: FECase, basis: Any) -> np.ndarray:
    """(3M,) nodal forces, N, of P downwards at the top centre, through the basis functions."""
    mesh = basis.mesh
    h = fc.size / fc.n
    x0 = fc.case.load_point
    pe = mesh.p[:, mesh.t]  # (3, nodes, elements)
    tol = 1e-9 * h  # elements whose bounding box holds the point (invF clips to the element)
    lo, hi = pe.min(axis=1).T, pe.max(axis=1).T
    near = np.flatnonzero(np.all((lo <= x0 + tol) & (hi >= x0 - tol), axis=1))
    P = _probe(basis, x0[None, :], near, np.zeros(len(near), dtype=int))
    f = np.zeros(basis.N)
    f[basis.nodal_dofs[2]] = -fc.P * P.toarray().ravel()
    return f


def rigid_modes(basis: Any) -> np.ndarray:
    """(3M, 6) nodal translations and small rotations about the mesh's centre."""
    p = basis.mesh.p
    xb = (p - p.mean(axis=1, keepdims=True)).T
    R = np.zeros((basis.N, 6))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        R[basis.nodal_dofs[j], j] = 1.0
        rot = np.cross(e, xb)  # (M, 3)
        for i in range(3):
            R[basis.nodal_dofs[i], 3 + j] = rot[:, i]
    return R


def pinned_dofs(fc: FECase, basis: Any) -> np.ndarray:
    """Six DOFs (3-2-1 at corners (0,0,0), (L,0,0), (0,L,0)) that remove the rigid modes only."""
    p = basis.mesh.p
    L = fc.size

    def node(x: float, y: float) -> int:
        return int(np.argmin(np.linalg.norm(p.T - np.array([x, y, 0.0]), axis=1)))

    a, b, c = node(0.0, 0.0), node(L, 0.0), node(0.0, L)
    nd = basis.nodal_dofs
    return np.array([nd[0, a], nd[1, a], nd[2, a], nd[1, b], nd[2, b], nd[2, c]])


def _cube_of_elements(fc: FECase, mesh: Any) -> np.ndarray:
    """(elements,) index, in ``box_grid`` order, of the grid cube holding each element."""
    n, h = fc.n, fc.size / fc.n
    ijk = np.floor(mesh.p[:, mesh.t].mean(axis=1) / h).astype(int)  # (3, elements)
    return np.asarray(ijk[0] + n * ijk[1] + n * n * ijk[2])


def _probe(basis: Any, x: np.ndarray, cand: np.ndarray, owner: np.ndarray) -> sp.csr_matrix:
    """(k, M) nodal basis values at the points x (k, 3): scikit-fem's ``probes`` with the
    elements searched among the candidates ``cand`` (c,), each a candidate for point
    ``owner`` (c,) (scikit-fem's own element search is quadratic in memory on hexahedra).
    Candidates must hold their point on hexahedra: scikit-fem's inverse map clips to the
    element and does not converge for a point outside it.
    The lowest-numbered candidate holding a point is used (the field is continuous)."""
    mesh, mapping = basis.mesh, basis.mapping
    X = mapping.invF(x[owner].T[:, :, None], tind=cand)[:, :, 0]  # (3, c) reference coords
    tol = 1e-9
    if mesh.t.shape[0] == 4:  # tetrahedra: barycentric coordinates
        inside = np.all(X >= -tol, axis=0) & (X.sum(axis=0) <= 1 + tol)
    else:
        inside = np.all((X >= -tol) & (X <= 1 + tol), axis=0)
    good = np.flatnonzero(inside)
    pick = np.full(len(x), -1)
    order = good[np.argsort(-cand[good], kind="stable")]
    pick[owner[order]] = order  # assigned last: the lowest-numbered candidate
    if np.any(pick < 0):
        raise ffdem.SolverError("a probe point lies in none of its candidate elements")
    tind = cand[pick]
    pts = X[:, pick][:, :, None]
    scalar = basis.elem.elem
    nloc = mesh.t.shape[0]  # nodal elements: one basis function per element node
    phis = np.array([scalar.gbasis(mapping, pts, k, tind=tind)[0] for k in range(nloc)])
    rows = np.tile(np.arange(len(x)), nloc)
    cols = mesh.t[:, tind].ravel()
    return sp.coo_matrix((phis.ravel(), (rows, cols)), shape=(len(x), mesh.p.shape[1])).tocsr()


def cube_fields(fc: FECase, basis: Any, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per cube of the grid, in ``box_grid`` order: centre x (n³, 3), displacement there
    (n³, 3), mean stress (n³, 3, 3) and mean rotation vector ½ curl u (n³, 3)."""
    n, h = fc.n, fc.size / fc.n
    c = (np.arange(n) + 0.5) * h
    zz, yy, xx = np.meshgrid(c, c, c, indexing="ij")  # box_grid order: x fastest, z slowest
    x = np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()])
    cube = _cube_of_elements(fc, basis.mesh)
    P = _probe(basis, x, np.arange(len(cube)), cube)
    nd = basis.nodal_dofs
    disp = np.column_stack([P @ u[nd[i]] for i in range(3)])
    grad = np.asarray(basis.interpolate(u).grad)  # (3, 3, elements, points): ∂u_i/∂x_j
    dx = np.asarray(basis.dx)  # (elements, points)
    g = np.einsum("ijeq,eq->eij", grad, dx)  # volume-weighted element sums
    G = np.zeros((n**3, 3, 3))
    np.add.at(G, cube, g)
    G /= np.bincount(cube, weights=dx.sum(axis=1), minlength=n**3)[:, None, None]
    eps = 0.5 * (G + G.transpose(0, 2, 1))
    lam, mu = _lame(fc)
    stress = 2 * mu * eps + lam * np.trace(eps, axis1=1, axis2=2)[:, None, None] * np.eye(3)
    w = 0.5 * (G - G.transpose(0, 2, 1))
    rot = np.column_stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]])
    return x, disp, stress, rot


@dataclass
class FERun:
    """One solved FE case: its metrics, DOFs, cube fields, wall and CPU time (s)."""

    fe: FECase
    metrics: dict[str, Any]
    n_dofs: int
    n_free: int
    x: np.ndarray
    displacement: np.ndarray
    stress: np.ndarray
    wall: float
    cpu: float
    timings: dict[str, float] = field(default_factory=dict)
    imbalance: float = 0.0

    def record(self) -> dict[str, Any]:
        """The JSON-ready metrics of this run (a ``metrics.json`` entry)."""
        fe = self.fe
        return {
            "family": f"fe-{fe.element}",
            "n": fe.n,
            "nu": fe.nu,
            "bc": "traction",
            "solver": "direct",
            "method": "fe",
            "element": fe.element,
            "h": fe.size / fe.n,
            "n_dofs": self.n_dofs,
            "n_free_dofs": self.n_free,
            "load_imbalance": self.imbalance,
            **self.metrics,
            "wall_time": self.wall,
            "cpu_time": self.cpu,
            "timings": dict(self.timings),
        }


def run(fc: FECase) -> FERun:
    """Build, solve and measure one FE case (``wall`` counts all three).

    Raises
    ------
    ffdem.InputError
        For a bad case (:meth:`FECase.check`), or scikit-fem missing.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    basis = make_basis(fc)
    K = stiffness(fc, basis)
    f = traction_load(fc, basis) + point_load(fc, basis)
    R = rigid_modes(basis)
    coef = np.linalg.solve(R.T @ R, R.T @ f)
    imbalance = float(np.linalg.norm(R @ coef) / np.linalg.norm(f))
    f = f - R @ coef  # balanced: zero net force and moment
    free = np.setdiff1d(np.arange(basis.N), pinned_dofs(fc, basis))
    t_build = time.perf_counter() - t0
    t = time.perf_counter()
    solver = direct_solver("auto")
    solver.factorize(K[free][:, free].tocsr())
    u = np.zeros(basis.N)
    u[free] = solver.solve(f[free])
    t_solve = time.perf_counter() - t
    t = time.perf_counter()
    x, disp, stress, rot = cube_fields(fc, basis, u)
    # The block models' floating convention: zero mean translation and mean rotation.
    xbar = x.mean(axis=0)
    disp = disp - np.cross(rot.mean(axis=0), x - xbar)
    disp = disp - disp.mean(axis=0)
    metrics = measure_fields(fc.case, x, disp, stress)
    t_meas = time.perf_counter() - t
    timings = {"scene": t_build, "solve": t_solve, "measure": t_meas}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return FERun(
        fc, metrics, int(basis.N), int(len(free)), x, disp, stress, wall, cpu, timings, imbalance
    )


def ladder(sizes: list[int], nu: float = 0.3, element: str = "hex1") -> dict[str, Any]:
    """Run the FE case at each size; rows (errors in %) and the fitted orders over R ≥ 20 m."""
    rows = []
    for n in sizes:
        r = run(FECase(n=n, nu=nu, element=element))
        e, f = r.metrics["errors"], r.metrics["errors_fixed"]
        rows.append(
            {
                "n": n,
                "h": r.fe.size / n,
                "n_dofs": r.n_dofs,
                "n_free": r.n_free,
                "displacement": 100 * e["displacement"]["l2"],
                "displacement_z0": 100 * e["displacement_z0"]["l2"],
                "sigma_z": 100 * e["sigma_z"]["l2"],
                "fixed_displacement": 100 * f["displacement"]["l2"],
                "fixed_sigma_z": 100 * f["sigma_z"]["l2"],
                "wall": r.wall,
            }
        )
    order = None
    if len(rows) >= 2:
        h = np.array([r["h"] for r in rows])
        order = {
            k: fitted_rate(h, np.array([r[f"fixed_{k}"] for r in rows]))
            for k in ("displacement", "sigma_z")
        }
    return {"nu": nu, "element": element, "rows": rows, "order": order}


def main(argv: list[str] | None = None) -> int:
    """Run the ladder and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[11, 15, 21])
    p.add_argument("--nu", type=float, default=0.3)
    p.add_argument("--element", choices=ELEMENTS, default="hex1")
    p.add_argument("--compare", action="store_true", help="deformable blocks at equal error")
    p.add_argument("--block-n", type=int, nargs="+", default=[11, 15, 21])
    args = p.parse_args(argv)
    out = ladder(args.n, args.nu, args.element)
    _print(out)
    if args.compare:
        compare_blocks(out, args.block_n, args.nu)
    return 0


def compare_blocks(fe: dict[str, Any], sizes: list[int], nu: float) -> list[str]:
    """Run the deformable ladder now and print the wall-time ratios at equal error.

    Returns the printed lines (markdown table rows under :data:`equal_error.HEAD`).
    """
    from . import equal_error
    from .deformable import ladder as block_ladder

    blocks = block_ladder(sizes, nu, "auto")["rows"]
    print("deformable blocks: n  method  displacement %  sigma_z %  recovered %  wall s")
    for r in blocks:
        print(
            f"{r['n']:3d} {r['method']:>6} {r['displacement']:8.3f} {r['sigma_z']:7.3f} "
            f"{r['sigma_z_recovered']:7.3f} {r['wall']:8.2f}"
        )
    lines = list(equal_error.HEAD)
    for key, fe_key, what in equal_error.MEASURES:
        lines += equal_error.table(equal_error.compare(blocks, fe["rows"], key, fe_key), what)
    print("\n".join(lines))
    print(equal_error.NOTE)
    return lines


def _print(out: dict[str, Any]) -> None:
    print("n  free DOFs  displacement %  z0 %  sigma_z %  | R>=20m: displ. %  sigma_z %")
    for r in out["rows"]:
        print(
            f"{r['n']:3d} {r['n_free']:8d} {r['displacement']:8.3f} {r['displacement_z0']:8.3f} "
            f"{r['sigma_z']:7.3f} | {r['fixed_displacement']:7.3f} {r['fixed_sigma_z']:7.3f}"
            f"  ({r['wall']:.1f} s)"
        )
    if out["order"]:
        print("observed order (R >= 20 m):", {k: round(v, 2) for k, v in out["order"].items()})


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
