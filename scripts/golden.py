"""Golden results of ffdem's solve paths: record them once, compare every later change.

Why: the block-kind engine (issue "One engine for every block kind") rewrites the
drivers; its promise is that answers do not move. This script runs 30 scene ×
method combinations (rigid and deformable; direct, AMG, auto, PETSc on 1 and 2
ranks, explicit, Newton with every tangent, non-associative, staged, checkpoint
resume, keep_steps, collapse, in-situ stress, limit analysis) and stores every
array and scalar of each ``Result`` (``.npz``, one per case) plus a SHA-256 of
each field (``hashes.json``).

    python scripts/golden.py record  DIR          # serial cases
    mpiexec -n 2 python scripts/golden.py record DIR --mpi   # the 2-rank PETSc cases
    python scripts/golden.py compare DIR [--mpi]  # bit-identical? else the largest change

``compare`` prints, per case, ``identical`` or each field that moved with its
largest relative change (against the field's largest entry), and exits 1 when
a rigid case moved at all.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ffdem

RHO = 2500.0


# -- scenes ------------------------------------------------------------------------------
def box(shape=(4, 3, 3), kn=1e10, ks=5e9) -> ffdem.Model:
    s = ffdem.box_grid(shape, 1.0)
    m = ffdem.Model(s, ffdem.Elastic(kn, ks))
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    rng = np.random.default_rng(3)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e5)
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (2e4, 0.0, -1e5))
    m.add_gravity(RHO)
    return m


def prescribed_box() -> ffdem.Model:
    s = ffdem.box_grid((3, 3, 4), (1.0, 1.2, 0.8))
    m = ffdem.Model(s, ffdem.Elastic(2e10, 8e9))
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.prescribe(z > z.max() - 1e-9, (1e-4, 0.0, -3e-4), dofs=["ux", "uz"])
    return m


def floating() -> ffdem.Model:
    s = ffdem.box_grid((4, 3, 3), 0.5)
    m = ffdem.Model(s, ffdem.Elastic(1e10, 4e9))
    b = s.boundary
    for sign in (-1.0, 1.0):
        m.add_traction(sign * b.normals[:, 0] > 0.5, (sign * -1e6, 0.0, 0.0))
    return m


def incline(theta=35.0, phi=30.0, psi=None, shape=(1, 1, 2)) -> ffdem.Model:
    s = ffdem.box_grid(shape, (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(
        kn=1e9, ks=1e9, friction_angle=phi, cohesion=2e3, tensile_strength=1e4,
        residual_cohesion=2e3, residual_tensile_strength=1e4,
        **({} if psi is None else {"dilation_angle": psi}),
    )  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix([0])
    t = np.radians(theta)
    rho = np.full(s.n_blocks, RHO)
    rho[0] = 0.0
    m.add_gravity(rho, g=(9.81 * np.sin(t), 0.0, -9.81 * np.cos(t)))
    return m


def column_nt(n=3) -> ffdem.Model:
    s = ffdem.box_grid((1, 1, n + 1), 1.0, face_points=4)
    m = ffdem.Model(s, ffdem.NoTension(kn=1e9, ks=1e9))
    m.fix([0])
    x = s.centroids[n] + np.array([0.25, 0.0, 0.5])
    m.add_force([n], (2e3, 0.0, -1e5), point=x)
    return m


def mc_grid(psi=None, deformable=False) -> ffdem.Model:
    s = ffdem.box_grid((3, 2, 3), 1.0)
    law = ffdem.MohrCoulomb(
        kn=1e9, ks=5e8, friction_angle=35.0, cohesion=1e4, tensile_strength=5e3,
        **({} if psi is None else {"dilation_angle": psi}),
    )  # fmt: skip
    m = ffdem.Model(s, law)
    if deformable:
        m.set_deformable(s.centroids[:, 0] > 1.0, E=5e9, nu=0.25)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.add_gravity(RHO)
    top = z > z.max() - 1e-9
    m.add_force(top, (1.2e4, 0.0, -2e4))
    return m


def insitu(deformable=False) -> ffdem.Model:
    """3 x 3 x 5 column, fixed base layer, laterally held, geostatic state, then a push."""
    nz, E, nu = 5, 3e10, 0.25
    s = ffdem.box_grid((3, 3, nz), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, nu, 1.0))
    upper = s.centroids[:, 2] > 1.0
    if deformable:
        m.set_deformable(upper, E=E, nu=nu)
    m.fix(~upper)
    lateral = ["ux", "uy", "rx", "ry", "rz"] + (
        ["exx", "eyy", "gxy", "gyz", "gxz"] if deformable else []
    )
    m.fix(upper, lateral)
    m.add_gravity(RHO)
    k0 = nu / (1 - nu)

    def sigma(p: np.ndarray) -> np.ndarray:
        sz = RHO * 9.81 * (p[:, 2] - nz)
        out = np.zeros((len(p), 3, 3))
        out[:, 2, 2] = sz
        out[:, 0, 0] = out[:, 1, 1] = k0 * sz
        return out

    m.set_initial_stress(sigma)
    top = int(np.argmax(s.centroids[:, 2]))
    m.add_force([top], (0.0, 0.0, -1e5), point=s.centroids[top] + [0.2, 0.1, 0.5])
    return m


def deformable_elastic() -> ffdem.Model:
    s = ffdem.box_grid((5, 3, 3), (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.set_deformable(s.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.prescribe(z > z.max() - 1e-9, (1e-4, 0.0, -2e-4))
    rng = np.random.default_rng(5)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 2e5)
    m.add_gravity(RHO)
    return m


def calibrated() -> ffdem.Model:
    s = ffdem.box_grid((4, 3, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.25, 1.0))
    m.set_deformable()
    m.fix(s.centroids[:, 2] < 1.0)
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (1e5, 0.0, -1e6))
    return m


def confined() -> ffdem.Model:
    s = ffdem.box_grid((2, 2, 5), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.0, 1.0))
    m.set_deformable(E=3e10, nu=0.25)
    m.fix(np.arange(s.n_blocks), ["ux", "uy", "rx", "ry", "rz", "exx", "eyy", "gxy"])
    m.fix(s.centroids[:, 2] < 1.0, ["uz"])
    m.add_gravity(RHO)
    return m


def staged() -> ffdem.Result:
    dead = mc_grid()
    dead.clear_loads()
    dead.add_gravity(RHO)
    r0 = ffdem.solve(dead, steps=2)
    live = mc_grid()
    return ffdem.solve(live, steps=4, initial=r0)


def resumed() -> ffdem.Result:
    with tempfile.TemporaryDirectory() as d:
        ck = Path(d) / "ck.npz"
        m = mc_grid()
        seen: list[int] = []

        def stop(record: dict, dofs: np.ndarray, tau: np.ndarray) -> None:
            seen.append(1)
            if len(seen) == 2:
                raise KeyboardInterrupt

        try:
            ffdem.solve(m, steps=5, checkpoint=ck, callback=stop)
        except KeyboardInterrupt:
            pass
        return ffdem.solve(mc_grid(), steps=5, checkpoint=ck, resume=ck)


def collapse() -> ffdem.Result:
    m = incline(theta=40.0, phi=30.0)
    m.clear_loads()
    rho = np.array([0.0, RHO])
    m.add_gravity(rho, g=(9.81 * np.sin(np.radians(40.0)), 0, -9.81 * np.cos(np.radians(40.0))))
    try:
        ffdem.solve(m, steps=4)
    except ffdem.ConvergenceError as err:
        r = err.result
        info = dict(r.info)
        info["golden_bracket"] = list(err.bracket)
        info["golden_collapse"] = bool(err.collapse)
        from dataclasses import replace

        return replace(r, info=info)
    raise AssertionError("the incline should collapse")


def limit() -> Any:
    live = mc_grid()
    live.clear_loads()
    z = live.system.centroids[:, 2]
    live.add_force(z > z.max() - 1e-9, (1e4, 0.0, 0.0))
    dead = ffdem.Model(live.system, live.laws[0])
    dead.add_gravity(RHO)
    return ffdem.limit_analysis(live, dead)


# -- cases -------------------------------------------------------------------------------
def S(build: Callable[[], ffdem.Model], **kw: Any) -> Callable[[], Any]:
    return lambda: ffdem.solve(build(), **kw)


RIGID: dict[str, Callable[[], Any]] = {
    "box-direct": S(box, method="direct", tol=1e-10),
    "box-amg": S(box, method="amg", tol=1e-10),
    "box-auto": S(box),
    "prescribed-direct": S(prescribed_box, method="direct"),
    "prescribed-amg": S(prescribed_box, method="amg", tol=1e-10),
    "floating-direct": S(floating, method="direct"),
    "box-explicit": S(lambda: box((2, 2, 3)), method="explicit", tol=1e-6),
    "incline-newton": S(incline, steps=4),
    "incline-full": S(incline, steps=4, tangent="full"),
    "incline-amg": S(incline, method="amg", steps=4),
    "column-nt": S(column_nt, steps=3),
    "column-nt-full": S(column_nt, steps=3, tangent="full"),
    "mc-grid": S(mc_grid, steps=5),
    "mc-grid-keep": S(mc_grid, steps=3, keep_steps=True),
    "mc-psi0-frozen": S(lambda: mc_grid(psi=0.0), steps=4),
    "mc-psi0-residual": S(lambda: mc_grid(psi=0.0), steps=4, non_associative="residual"),
    "mc-explicit": S(lambda: column_nt(2), method="explicit", tol=1e-5),
    "staged": staged,
    "resumed": resumed,
    "collapse": collapse,
    "insitu-rigid": S(insitu, method="direct"),
    "petsc-1-box": S(box, method="petsc", tol=1e-10),
    "petsc-1-newton": S(incline, method="petsc", steps=4),
    "limit": limit,
}
DEFORMABLE: dict[str, Callable[[], Any]] = {
    "def-direct": S(deformable_elastic, method="direct", tol=1e-10),
    "def-amg": S(deformable_elastic, method="amg", tol=1e-10),
    "def-auto": S(deformable_elastic, tol=1e-10),
    "def-calibrated": S(calibrated, method="direct", tol=1e-10),
    "def-confined": S(confined, method="direct", tol=1e-10),
    "def-explicit": S(lambda: confined(), method="explicit", tol=1e-6),
    "def-newton": S(lambda: mc_grid(deformable=True), steps=5),
    "def-insitu": S(lambda: insitu(True), method="direct"),
    "def-petsc-1": S(deformable_elastic, method="petsc", tol=1e-10),
}
MPI: dict[str, Callable[[], Any]] = {
    "petsc-2-box": S(box, method="petsc", tol=1e-10),
    "petsc-2-newton": S(incline, method="petsc", steps=4),
    "petsc-2-def": S(deformable_elastic, method="petsc", tol=1e-10),
}


# -- record and compare ---------------------------------------------------------------------
def flatten(res: Any) -> dict[str, np.ndarray]:
    """Every array and scalar of a Result (or LimitResult) as named arrays."""
    out: dict[str, np.ndarray] = {}
    for name, val in vars(res).items():
        if name in ("timings",):
            continue
        _put(out, name, val)
    return out


def _put(out: dict[str, np.ndarray], name: str, val: Any) -> None:
    if val is None or callable(val):
        return
    if name.endswith("timings") or name.endswith(".time") or name.endswith("_time"):
        return
    if isinstance(val, np.ndarray):
        if val.dtype.kind in "biuf":
            out[name] = val
        return
    if isinstance(val, (bool, int, float, np.number, np.bool_)):
        out[name] = np.asarray(val)
        return
    if isinstance(val, dict):
        for k, v in val.items():
            if k in ("timings", "blas", "time", "auto") or "rss" in k:
                continue
            _put(out, f"{name}.{k}", v)
        return
    if isinstance(val, (list, tuple)):
        if all(isinstance(v, (int, float, np.number)) for v in val) and val:
            out[name] = np.asarray(val, dtype=float)
            return
        for i, v in enumerate(val):
            _put(out, f"{name}[{i}]", v)
        return
    if hasattr(val, "__dict__") or hasattr(val, "__dataclass_fields__"):
        d = vars(val) if hasattr(val, "__dict__") else {}
        if not d and hasattr(val, "__dataclass_fields__"):
            d = {k: getattr(val, k) for k in val.__dataclass_fields__}
        for k, v in d.items():
            _put(out, f"{name}.{k}", v)


def digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes() + str(a.dtype).encode()).hexdigest()


def cases(mpi: bool) -> dict[str, Callable[[], Any]]:
    return MPI if mpi else {**RIGID, **DEFORMABLE}


def record(out: Path, mpi: bool, only: list[str] | None) -> None:
    from ffdem.parallel import is_root

    out.mkdir(parents=True, exist_ok=True)
    hashes: dict[str, dict[str, str]] = {}
    for name, fn in cases(mpi).items():
        if only and name not in only:
            continue
        arrays = flatten(fn())
        if is_root():
            np.savez(out / f"{name}.npz", **arrays)
            hashes[name] = {k: digest(v) for k, v in arrays.items()}
            print(f"{name}: {len(arrays)} fields", flush=True)
    if is_root():
        hp = out / ("hashes-mpi.json" if mpi else "hashes.json")
        old = json.loads(hp.read_text()) if hp.exists() and only else {}
        old.update(hashes)
        hp.write_text(json.dumps(old, indent=1, sort_keys=True))


def compare(gold: Path, mpi: bool, only: list[str] | None) -> int:
    from ffdem.parallel import is_root

    bad = 0
    for name, fn in cases(mpi).items():
        if only and name not in only:
            continue
        new = flatten(fn())
        if not is_root():
            continue
        old = {k: v for k, v in np.load(gold / f"{name}.npz").items() if "rss" not in k}
        moved = []
        for k in sorted(set(old) | set(new)):
            if k not in new or k not in old:
                moved.append(f"{k} {'missing' if k not in new else 'new'}")
                continue
            a, b = old[k], new[k]
            if a.shape != b.shape:
                moved.append(f"{k} shape {a.shape} -> {b.shape}")
            elif digest(a) != digest(b.astype(a.dtype)):
                scale = max(float(np.abs(a).max(initial=0.0)), 1e-300)
                d = float(np.abs(a.astype(float) - b.astype(float)).max(initial=0.0)) / scale
                moved.append(f"{k} {d:.1e}")
        rigid = (name in RIGID or name in MPI) and "def" not in name
        if moved:
            bad += rigid
            print(f"{name}: MOVED {'(rigid)' if rigid else ''}: " + "; ".join(moved[:12]))
        else:
            print(f"{name}: identical")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=["record", "compare"])
    p.add_argument("dir", type=Path)
    p.add_argument("--mpi", action="store_true", help="the 2-rank PETSc cases")
    p.add_argument("--only", nargs="*", help="case names")
    a = p.parse_args(argv)
    if a.mode == "record":
        record(a.dir, a.mpi, a.only)
        return 0
    return compare(a.dir, a.mpi, a.only)


if __name__ == "__main__":
    sys.exit(main())
