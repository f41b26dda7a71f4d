"""Where the deformable seed case's σ_z error comes from: four diagnostics.

Physics
-------
The deformable seed case (:mod:`ffdem.validation.deformable`: the Boussinesq
cube, point load on the free top face, traction boundary conditions, ν = 0.3,
constant-strain blocks with the continuum calibration) misses σ_z ≤ 3 % at
35³. Its error is the relative L2 error of σ_z over the block centroids at
R ≥ 5h from the load (the metric of :func:`ffdem.validation.boussinesq.measure_fields`).
These diagnostics split it into what the *comparison* costs and what the
*solution* gets wrong, each with no ffdem solve or with one:

1. **Sampling**: the exact cube average of the Boussinesq stress over every
   block (Gauss–Legendre, ``order³`` points), compared at the centroid with the
   metric. A block model can at best return the block average, so this is the
   error floor of any per-block stress.
2. **Read-out of exact tractions**: the face-traction read-out
   ``σ_b = (1/V) sym Σ_f (x_f − x_b) ⊗ ∫_f σ n dA`` (docs/theory.md §13) fed
   with the exact face resultants (Gauss–Legendre, ``order²`` points per face):
   the error of the read-out formula alone.
3. **Smoothing**: the solved raw stress ``C : ε`` and the read-out
   ``Result.recovered_stress``, each averaged over the 3 × 3 × 3 neighbourhood
   of every block (equal volumes on the grid; the neighbours that exist at
   the cube's edges), which is what a linear least-squares patch fit returns
   at an interior centroid of a regular grid.
4. **Tractions on the load axis**: the solved mean normal traction of the
   horizontal faces on the vertical through the load, against the exact face
   average of σ_zz there, at every depth: is the error in the read-out or in
   the tractions the solve produced?

The bonding factor α's share is measured by
``python -m ffdem.validation.deformable --n 15 --alphas 2.52 2.625 3 4``.

Run ``python -m ffdem.validation.stress_diagnostics [--n 35] [--method amg]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

import ffdem

from .boussinesq import Case, analytic, measure_fields, run

#: Unit vectors of the six faces of an axis-aligned cube.
_NORMALS = np.vstack([np.eye(3), -np.eye(3)])


def _gauss(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre points on [−½, ½] and weights summing to 1."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * x, 0.5 * w


def _sigma_z_error(case: Case, x: np.ndarray, stress: np.ndarray) -> float:
    """Relative L2 error of σ_z over R ≥ 5h (the validation metric), with the exact u."""
    u, _ = analytic(case, x)
    return float(measure_fields(case, x, u, stress)["errors"]["sigma_z"]["l2"])


def _stress(case: Case, points: np.ndarray) -> np.ndarray:
    """Boussinesq stress (k, 3, 3), Pa, with points rounded above the free surface put on it."""
    p = points.copy()
    p[:, 2] = np.minimum(p[:, 2], case.size)  # top faces: z = size up to round-off
    return analytic(case, p)[1]


def cube_averages(case: Case, x: np.ndarray, order: int = 4) -> np.ndarray:
    """Exact Boussinesq stress averaged over the cubes of side h centred at x, (N, 3, 3), Pa."""
    g, w = _gauss(order)
    out = np.zeros((len(x), 3, 3))
    for i, a in enumerate(g):
        for j, b in enumerate(g):
            for k, c in enumerate(g):
                s = _stress(case, x + case.h * np.array([a, b, c]))
                out += (w[i] * w[j] * w[k]) * s
    return out


def readout_of_exact(case: Case, x: np.ndarray, order: int = 4) -> np.ndarray:
    """The face-traction read-out of the exact face resultants, (N, 3, 3), Pa.

    For every cube, ``(1/h³) sym Σ_f (h/2 n_f) ⊗ F_f`` with
    ``F_f = h² ∫ σ n_f`` (mean over the face by Gauss–Legendre, ``order²``).
    """
    g, w = _gauss(order)
    h = case.h
    out = np.zeros((len(x), 3, 3))
    for n in _NORMALS:
        axis = int(np.argmax(np.abs(n)))
        t1, t2 = [d for d in range(3) if d != axis]
        mean = np.zeros((len(x), 3))
        for i, a in enumerate(g):
            for j, b in enumerate(g):
                off = 0.5 * h * n
                off[t1], off[t2] = h * a, h * b
                s = _stress(case, x + off)
                mean += (w[i] * w[j]) * np.einsum("nij,j->ni", s, n)
        out += np.einsum("i,nj->nij", 0.5 * h * n, mean * h**2)
    out /= h**3
    return 0.5 * (out + np.transpose(out, (0, 2, 1)))


def neighbour_average(n: int, stress: np.ndarray) -> np.ndarray:
    """Mean over the 3 × 3 × 3 neighbourhood of every block of an n³ box grid, (N, 3, 3).

    ``box_grid`` numbers blocks with x fastest, then y, then z (checked by the
    caller against the centroids).
    """
    s = stress.reshape(n, n, n, 9)  # (z, y, x, 9)
    total = np.zeros_like(s)
    count = np.zeros((n, n, n, 1))
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                dst = tuple(slice(max(0, -d), n - max(0, d)) for d in (dz, dy, dx))
                src = tuple(slice(max(0, d), n - max(0, -d)) for d in (dz, dy, dx))
                total[dst] += s[src]
                count[dst] += 1.0
    return (total / count).reshape(-1, 3, 3)


def axis_tractions(case: Case, model: ffdem.Model, result: ffdem.Result, order: int = 4) -> list:
    """Solved mean normal traction of the horizontal faces on the load axis against exact.

    Returns one ``(depth/h, solved σ_zz, exact face mean of σ_zz, ratio)`` per face,
    Pa, compression negative.
    """
    c = model.system.contacts
    cen = c.centroids
    on_axis = (np.abs(c.normals[:, 2]) > 0.5) & np.all(
        np.abs(cen[:, :2] - case.load_point[:2]) < 0.5 * case.h, axis=1
    )
    idx = np.flatnonzero(on_axis)
    normal = result.contact_normal_stress  # mean normal traction, tension positive
    g, w = _gauss(order)
    rows = []
    for m in idx[np.argsort(-cen[idx, 2])]:
        exact = 0.0
        for i, a in enumerate(g):
            for j, b in enumerate(g):
                p = cen[m] + case.h * np.array([a, b, 0.0])
                exact += w[i] * w[j] * float(_stress(case, p[None])[0, 2, 2])
        depth = (case.size - cen[m, 2]) / case.h
        # contact_mean_tractions is tension positive along the contact normal; σ_zz
        # on a horizontal face is the normal traction whatever the normal's sign.
        rows.append((float(depth), float(normal[m]), exact, float(normal[m] / exact)))
    return rows


def diagnose(n: int = 35, method: str = "amg", order: int = 4) -> dict[str, Any]:
    """All four diagnostics at n³ (one deformable solve with ``method``)."""
    case = Case(n=n, nu=0.3, deformable=True)
    solved = run(case, method)
    model, result = solved.model, solved.result
    x = model.system.centroids
    grid = np.arange(n) + 0.5
    expect = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), -1)[..., ::-1] * case.h
    if not np.allclose(x, expect.reshape(-1, 3)):
        raise RuntimeError("box_grid block order is not x fastest, then y, then z")
    assert result.recovered_stress is not None  # every deformable solve sets it
    axis = axis_tractions(case, model, result, order)
    five = min(axis, key=lambda r: abs(r[0] - 5.0))
    return {
        "n": n,
        "method": method,
        "solved_raw": _sigma_z_error(case, x, result.stress),
        "solved_recovered": _sigma_z_error(case, x, result.recovered_stress),
        "sampling": _sigma_z_error(case, x, cube_averages(case, x, order)),
        "readout_of_exact": _sigma_z_error(case, x, readout_of_exact(case, x, order)),
        "smoothed_raw": _sigma_z_error(case, x, neighbour_average(n, result.stress)),
        "smoothed_recovered": _sigma_z_error(
            case, x, neighbour_average(n, result.recovered_stress)
        ),
        "axis_tractions": axis,
        "axis_ratio_at_5h": five[3],
    }


def report(d: dict[str, Any]) -> str:
    """The diagnostics as text."""
    lines = [
        f"deformable seed case {d['n']}³ (ν = 0.3, {d['method']}): σ_z error over R ≥ 5h",
        f"  solved, raw C:ε              {100 * d['solved_raw']:6.2f} %",
        f"  solved, read-out             {100 * d['solved_recovered']:6.2f} %",
        f"  exact cube averages          {100 * d['sampling']:6.2f} %",
        f"  read-out of exact tractions  {100 * d['readout_of_exact']:6.2f} %",
        f"  27-block average, raw        {100 * d['smoothed_raw']:6.2f} %",
        f"  27-block average, read-out   {100 * d['smoothed_recovered']:6.2f} %",
        "  load axis: depth/h, solved σ_zz (Pa), exact face mean (Pa), ratio",
    ]
    lines += [f"    {a:5.1f} {b:12.1f} {c:12.1f} {r:7.4f}" for a, b, c, r in d["axis_tractions"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the diagnostics and print them (``--out DIR`` also writes JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=35)
    p.add_argument("--method", default="amg", choices=("direct", "amg", "auto"))
    p.add_argument("--order", type=int, default=4, help="Gauss points per direction")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    d = diagnose(args.n, args.method, args.order)
    print(report(d))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "stress_diagnostics.json").write_text(json.dumps(d, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
