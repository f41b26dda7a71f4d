"""Masonry arch generator: semicircular or pointed arches of hexahedral voussoirs.

The arch lies in the x–z plane (z up) with its depth along y, centred on
``x = 0`` with the springings on ``z = 0``. Voussoirs are hexahedra with
radial joints; neighbours share their joint vertices, so the mesh is
conforming and every joint becomes one quadrilateral contact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem, from_meshio


def _profile(
    n: int, span_radius: float, thickness: float, shape: str, point_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Joint end points (n + 1, 2) in x–z: intrados and extrados, left to right."""
    R, t = span_radius, thickness
    if shape == "semicircular":
        ang = np.linspace(np.pi, 0.0, n + 1)
        d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        return (R - t / 2) * d, (R + t / 2) * d
    rho = point_radius
    half = n // 2
    alpha = np.arccos(1.0 - R / rho)  # angle of the apex seen from the right centre
    ang = np.linspace(0.0, alpha, half + 1)  # right half, springing to crown
    ctr = np.array([R - rho, 0.0])
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    inner = ctr + (rho - t / 2) * d
    outer = ctr + (rho + t / 2) * d
    # The crown joint is the vertical plane x = 0 (where both arcs meet it).
    for arr, r in ((inner, rho - t / 2), (outer, rho + t / 2)):
        arr[-1] = (0.0, np.sqrt(r**2 - (rho - R) ** 2))
    # Left springing to the apex (mirrored), then the apex to the right springing.
    return (
        np.vstack([inner * (-1, 1), inner[::-1][1:]]),
        np.vstack([outer * (-1, 1), outer[::-1][1:]]),
    )


def arch(
    n_voussoirs: int = 16,
    radius: float = 1.0,
    thickness: float = 0.15,
    depth: float = 0.5,
    *,
    shape: str = "semicircular",
    point_radius: float | None = None,
    abutment_height: float | None = None,
) -> BlockSystem:
    """A masonry arch of hexahedral voussoirs with radial joints.

    Parameters
    ----------
    n_voussoirs : int
        Number of voussoirs (≥ 2; even for a pointed arch, so that a joint
        sits at the apex).
    radius : float, m
        Half span measured on the centre line: the radius R of the centre line
        of a semicircular arch (so ``thickness / radius`` is the t/R of the
        minimum-thickness literature).
    thickness : float, m
        Radial thickness t (< 2 R).
    depth : float, m
        Out-of-plane width (along y, from 0 to ``depth``).
    shape : {"semicircular", "pointed"}
        A pointed arch is two circular arcs of radius ``point_radius`` whose
        centres lie on the springing line, meeting at the apex on ``x = 0``.
    point_radius : float, m, optional
        Radius of the arcs of a pointed arch (> R; default 2 R, the
        equilateral arch on the centre line).
    abutment_height : float, m, optional
        Adds one block under each springing, ``abutment_height`` tall, with the
        springing joint as its top face.

    Returns
    -------
    BlockSystem
        Voussoirs are blocks ``0 … n − 1`` from the left springing (x < 0) to
        the right; abutments (if any) are ``n`` (left) and ``n + 1`` (right).
        ``cell_sets``: ``"voussoirs"``, ``"springings"`` (the two end
        voussoirs) and, with abutments, ``"abutments"``.

    Raises
    ------
    InputError
        For a bad count, shape or dimension.
    """
    import meshio

    n = _count(n_voussoirs)
    R, t, w = (
        _length(k, v) for k, v in (("radius", radius), ("thickness", thickness), ("depth", depth))
    )
    if t >= 2 * R:
        raise InputError(f"thickness {t} must be below twice the radius {R}")
    if shape not in ("semicircular", "pointed"):
        raise InputError(f"unknown arch shape {shape!r}; use 'semicircular' or 'pointed'")
    rho = 2.0 * R if point_radius is None else _length("point_radius", point_radius)
    if shape == "pointed":
        if n % 2:
            raise InputError(f"a pointed arch needs an even number of voussoirs, got {n}")
        if rho <= R + t / 2:
            raise InputError(f"point_radius {rho} must exceed radius + thickness / 2")
    inner, outer = _profile(n, R, t, shape, rho)
    # Points: for each joint j the four corners (inner, outer) × (y = 0, y = w).
    pts = []
    for j in range(n + 1):
        for p in (inner[j], outer[j]):
            pts.append((p[0], 0.0, p[1]))
            pts.append((p[0], w, p[1]))
    P = np.array(pts)
    cells = []
    for i in range(n):
        a, b = 4 * i, 4 * (i + 1)  # joint i corners: in0, in1, out0, out1
        # Hexahedron: bottom quad on joint i, top quad on joint i+1, outward order.
        cells.append([a, a + 2, a + 3, a + 1, b, b + 2, b + 3, b + 1])
    cells_arr = np.array(cells, dtype=np.int64)
    # meshio's hexahedron needs a right-handed order: fix inverted cells.
    vol = _signed_volumes(P, cells_arr)
    cells_arr[vol < 0] = cells_arr[vol < 0][:, [0, 3, 2, 1, 4, 7, 6, 5]]
    sets: dict[str, Any] = {"voussoirs": np.arange(n), "springings": np.array([0, n - 1])}
    if abutment_height is not None:
        hgt = _length("abutment_height", abutment_height)
        extra: list[np.ndarray] = []
        for j in (0, n):
            base = 4 * j
            low = P[base : base + 4] - np.array([0.0, 0.0, hgt])
            first = len(P) + 4 * len(extra)
            extra.append(low)
            cells_arr = np.vstack(
                [
                    cells_arr,
                    [[first, first + 2, first + 3, first + 1, base, base + 2, base + 3, base + 1]],
                ]
            )
        P = np.vstack([P, *extra])
        vol = _signed_volumes(P, cells_arr)
        cells_arr[vol < 0] = cells_arr[vol < 0][:, [0, 3, 2, 1, 4, 7, 6, 5]]
        sets["abutments"] = np.array([n, n + 1])
    mesh = meshio.Mesh(P, [("hexahedron", cells_arr)])
    system = from_meshio(mesh)
    merged = dict(system.cell_sets)
    merged.update({k: np.asarray(v, dtype=np.int64) for k, v in sets.items()})
    return _with_sets(system, merged)


def _with_sets(system: BlockSystem, sets: dict[str, Any]) -> BlockSystem:
    from dataclasses import replace
    from types import MappingProxyType

    return replace(system, cell_sets=MappingProxyType(sets))


def _signed_volumes(P: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Sign of a hexahedron's orientation from its bottom face and first top vertex."""
    a, b, d, e = P[cells[:, 0]], P[cells[:, 1]], P[cells[:, 3]], P[cells[:, 4]]
    return np.einsum("ij,ij->i", np.cross(b - a, d - a), e - a)


def _count(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise InputError(f"n_voussoirs must be an integer ≥ 2, got {n!r}")
    return int(n)


def _length(name: str, v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {v!r}") from exc
    if not np.isfinite(x) or x <= 0:
        raise InputError(f"{name} must be positive and finite, got {v!r}")
    return x
