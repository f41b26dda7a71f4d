"""Dry-stack masonry walls: running bond and stack bond, with openings.

A wall is a set of box bricks laid in courses along x (length), one brick
thick along y and rising in z. Joints are mortar-free: bricks touch over their
faces and the joint law (given later to :class:`ffdem.Model`) stands for the
dry or mortared interface. In running bond the courses are offset by half a
brick, so a brick rests on two bricks below: its bed faces meet the faces
below only partly (non-conforming contacts, found by
:func:`ffdem.from_polyhedra`). See ``docs/geometry.md``, "Masonry walls".
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem, from_polyhedra
from ..geometry.cutting import box_region

_BONDS = ("running", "stack")


def _positive_int(value: Any, name: str) -> int:
    try:
        n = operator.index(value)
    except TypeError as exc:
        raise InputError(f"{name} must be a positive integer, got {value!r}") from exc
    if n < 1:
        raise InputError(f"{name} must be a positive integer, got {n}")
    return n


def _course_intervals(
    n_bricks: int, length: float, course: int, bond: str
) -> list[tuple[float, float]]:
    """x-intervals of the bricks of one course (m, from the wall's left end)."""
    edges = [i * length for i in range(n_bricks + 1)]
    if bond == "running" and course % 2 == 1:
        # Half bricks at both ends keep the wall's ends straight.
        half = 0.5 * length
        edges = [0.0] + [half + i * length for i in range(n_bricks)] + [n_bricks * length]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _check_openings(
    openings: Sequence[Sequence[float]], L: float, H: float, h: float
) -> list[tuple[float, float, float, float]]:
    out = []
    for k, op in enumerate(openings):
        try:
            x0, z0, x1, z1 = (float(v) for v in op)
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"opening {k} must be (x_min, z_min, x_max, z_max), got {op!r}"
            ) from exc
        if not (np.isfinite([x0, z0, x1, z1]).all() and x0 < x1 and z0 < z1):
            raise InputError(f"opening {k} must have x_min < x_max and z_min < z_max, got {op!r}")
        tol = 1e-9 * max(L, H)
        if x0 < -tol or x1 > L + tol or z0 < -tol or z1 > H + tol:
            raise InputError(f"opening {k} {op!r} leaves the wall (0..{L:g} × 0..{H:g} m)")
        for z in (z0, z1):
            if abs(z / h - round(z / h)) > 1e-9:
                raise InputError(
                    f"opening {k}: z = {z:g} m is not on a bed joint (a multiple of the "
                    f"brick height {h:g} m)"
                )
        out.append((x0, z0, x1, z1))
    return out


def _subtract(
    intervals: list[tuple[float, float]], cut: tuple[float, float], tol: float
) -> list[tuple[float, float]]:
    """Remove ``cut`` from each interval; pieces shorter than ``tol`` are dropped."""
    out = []
    for a, b in intervals:
        for lo, hi in ((a, min(b, cut[0])), (max(a, cut[1]), b)):
            if hi - lo > tol:
                out.append((lo, hi))
    return out


def wall(
    n_courses: int,
    n_bricks: int,
    brick: Sequence[float] = (0.24, 0.115, 0.07),
    *,
    bond: str = "running",
    openings: Sequence[Sequence[float]] = (),
    base: bool = True,
    base_height: float | None = None,
    origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> BlockSystem:
    """A dry-stack masonry wall of box bricks.

    Parameters
    ----------
    n_courses : int
        Number of courses (rows of bricks), bottom to top.
    n_bricks : int
        Full bricks per course; the wall is ``n_bricks × brick length`` long.
    brick : (length, thickness, height) float, m
        Brick size: along the wall (x), through it (y) and up (z).
    bond : ``"running"`` or ``"stack"``
        Running bond offsets every second course (1, 3, …) by half a brick and
        ends it with a half brick at each end, so the wall has straight ends.
        Stack bond lays every course like the first (continuous head joints).
    openings : sequence of (x_min, z_min, x_max, z_max), m
        Rectangular openings (doors, windows) in wall coordinates (x from the
        left end, z from the bottom of the first course). Their top and bottom
        must lie on bed joints; bricks that reach into an opening are cut
        back to its vertical sides (pieces shorter than 1e-9 brick lengths
        are dropped).
    base : bool
        Add one base block under the whole wall (default True), for supports.
    base_height : float, m, optional
        Height of the base block (default: one brick height).
    origin : (3,) float, m
        Lower-left-front corner of the first course.

    Returns
    -------
    BlockSystem
        Blocks course by course, left to right, then the base block last.
        ``cell_data["course"]`` is each block's course (-1 for the base);
        ``cell_sets["base"]`` (if any), ``cell_sets["top"]`` (the blocks of
        the top course) and ``cell_sets["bricks"]`` (all but the base).
        ``contact_data["bed_joint"]`` is True for bed joints (horizontal,
        the base joint included) and False for head joints (vertical), so the
        two can get their own laws.

    Raises
    ------
    InputError
        For non-positive counts or sizes, an unknown bond, or an opening that
        is malformed, leaves the wall or does not sit on bed joints.
    """
    nc = _positive_int(n_courses, "n_courses")
    nb = _positive_int(n_bricks, "n_bricks")
    size = np.asarray(brick, dtype=np.float64)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise InputError(f"brick must be (length, thickness, height) > 0, got {brick!r}")
    if bond not in _BONDS:
        raise InputError(f"bond must be one of {_BONDS}, got {bond!r}")
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise InputError(f"origin must be 3 finite numbers, got {origin!r}")
    bl, t, h = (float(v) for v in size)
    hb = h if base_height is None else float(base_height)
    if not (np.isfinite(hb) and hb > 0):
        raise InputError(f"base_height must be positive, got {base_height!r}")
    L, H = nb * bl, nc * h
    holes = _check_openings(openings, L, H, h)

    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    course: list[int] = []
    for c in range(nc):
        z0 = c * h
        pieces = _course_intervals(nb, bl, c, bond)
        for x0, zlo, x1, zhi in holes:
            if zlo < z0 + 0.5 * h < zhi:
                pieces = _subtract(pieces, (x0, x1), 1e-9 * bl)
        for a, b in pieces:
            boxes.append((o + [a, 0.0, z0], o + [b, t, z0 + h]))
            course.append(c)
    if not boxes:
        raise InputError("the openings leave no bricks")
    if base:
        boxes.append((o + [0.0, 0.0, -hb], o + [L, t, 0.0]))
        course.append(-1)
    verts, faces = [], []
    for i, (lo, hi) in enumerate(boxes):
        v, f = box_region(lo, hi)
        verts.append(v)
        faces.append([[8 * i + j for j in face] for face in f])
    system = from_polyhedra(np.vstack(verts), faces)
    course_arr = np.array(course, dtype=np.int64)
    cell_sets = dict(system.cell_sets)
    cell_sets["bricks"] = np.flatnonzero(course_arr >= 0)
    top = int(course_arr.max())
    cell_sets["top"] = np.flatnonzero(course_arr == top)
    if base:
        cell_sets["base"] = np.array([len(boxes) - 1])
    cell_data = dict(system.cell_data)
    cell_data["course"] = course_arr
    # Bricks are axis-aligned boxes: a contact is a bed joint iff its normal is vertical.
    contact_data = dict(system.contact_data)
    contact_data["bed_joint"] = np.abs(system.contacts.normals[:, 2]) > 0.5
    return replace(system, cell_data=cell_data, cell_sets=cell_sets, contact_data=contact_data)
