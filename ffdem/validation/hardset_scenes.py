"""The scenes of the hard set (:mod:`ffdem.validation.hardset`): seven families.

A :class:`Family` is a block system with its joint law and supports, and two
loads: the weight and a lateral load (a body force ``k g`` along +x). The
physics of each family, and the closed forms where they exist, are in the
docstring of :mod:`ffdem.validation.hardset`; each builder's docstring names
its family there. Builders are cached: a family is built once per process,
and its LP answers are cached on it by identity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses.limit import limit_analysis
from ffdem.masonry import arch
from ffdem.masonry import wall as masonry_wall

from .scenes import RHO, G, Scene, _mc, _twin, section_prism

#: Moduli of the deformable variants (a strong rock or concrete), Pa and 1.
E_BLOCK, NU_BLOCK = 20e9, 0.25
#: Incline of the column families, degrees.
BETA = 10.0
#: Collapse brackets (k at which the scene stood, k at which it ran away) of the ψ = 0
#: push-overs measured by dynamic relaxation (``experiments/psi0_explicit.py``, the
#: commands and traces in docs/nonlinear.md, "ψ = 0 push-overs by dynamic relaxation"):
#: the weight relaxed, the lateral load raised in relaxed stages and held at trial
#: values. They replace the non-associative LP, which is no bound, as the reference.
SLOPE_PSI0_MEASURED = (0.475, 0.4825)
WALL_PSI0_MEASURED = (0.634, 0.636)


@dataclass(frozen=True, eq=False)  # compared (and cached) by identity
class Family:
    """Blocks, a joint law, supports, the weight and a lateral load of one scene.

    ``weight(m)`` adds the weight (N); ``lateral(m, k)`` adds ``k`` times the
    lateral load (a body force ``k g`` along +x for the body-force families).
    ``k_c`` is the collapse factor of the lateral load with the weight held:
    the closed form where one exists, else NaN (taken from the LP). ``measured``:
    for a ψ = 0 family whose collapse was measured by dynamic relaxation, the
    bracket ``(k stood, k ran away)`` (:data:`SLOPE_PSI0_MEASURED`), else None.
    """

    name: str
    system: ffdem.BlockSystem
    law: Any
    fixed: np.ndarray
    weight: Callable[[ffdem.Model], None]
    lateral: Callable[[ffdem.Model, float], None]
    monitor: tuple[int, int]
    closed_form: float = np.nan
    deformable: bool = False
    psi_zero: bool = False
    measured: tuple[float, float] | None = None

    def model(self) -> ffdem.Model:
        """The model without loads (supports, law, kinds)."""
        m = ffdem.Model(self.system, self.law)
        m.fix(self.fixed)
        if self.deformable:
            free = np.flatnonzero(~np.isin(np.arange(self.system.n_blocks), self.fixed))
            m.set_deformable(free, E=E_BLOCK, nu=NU_BLOCK)
        return m

    def scene(self, mode: str, k: float) -> Scene:
        """``"zero"``: weight and ``k`` lateral in one vector; ``"staged"``: the weight
        dead, ``k`` lateral live."""
        m = self.model()
        if mode == "zero":
            self.weight(m)
            if k:
                self.lateral(m, k)
            return Scene(m, None, self.monitor)
        self.lateral(m, k)
        dead = _twin(m)
        self.weight(dead)
        return Scene(m, dead, self.monitor)


def _body(rho: Any, g: tuple[float, float, float]) -> Callable[[ffdem.Model], None]:
    return lambda m: m.add_gravity(rho, g=g)


def _lateral(rho: Any, axis: int = 0) -> Callable[[ffdem.Model, float], None]:
    """``k g`` along ``axis`` (0: +x, in the walls' plane; 1: +y, across it)."""
    g = np.zeros(3)
    g[axis] = G
    return lambda m, k: m.add_gravity(rho, g=tuple(k * g))


def slope_system() -> ffdem.BlockSystem:
    """The 92-block jointed slope prism of family 1 (200 contacts)."""
    verts, faces = section_prism([(0, 0), (10, 0), (10, 3), (4, 8), (0, 8)], 2.0)
    sets = [ffdem.JointSet(80, 270, 2.0), ffdem.JointSet(10, 90, 1.0), ffdem.JointSet(90, 0, 1.0)]
    return ffdem.cut_blocks((verts, faces), sets)


@cache
def jointed_slope(psi: float = 40.0, deformable: bool = False) -> Family:
    """Family 1: the jointed slope, φ = 40°, dilation ``psi``; k_c by the LP (0.511)."""
    s = slope_system()
    law = ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=40.0, dilation_angle=psi)
    x = s.centroids
    crest = int(np.argmax(x[:, 0] + x[:, 2]))  # the block at the top of the face
    return Family(
        f"jointed slope ({s.n_blocks} blocks)",
        s,
        law,
        np.flatnonzero(x[:, 2] < 1.0),
        _body(RHO, (0.0, 0.0, -G)),
        _lateral(RHO),
        (crest, 0),
        deformable=deformable,
        psi_zero=psi == 0.0,
        measured=SLOPE_PSI0_MEASURED if psi == 0.0 and not deformable else None,
    )


@cache
def window_wall(
    psi: float = 35.0, deformable: bool = False, window: tuple[float, float] = (0.45, 0.75)
) -> Family:
    """Family 2: the 10-course running-bond wall with a window, φ = 35°; k_c by the LP.

    ``window``: its x range, m (z 0.3–0.7 m). The default 0.3 m window lies off the
    half-brick grid, so every brick of the lintel course rests on the courses below
    over its centroid. On the grid, (0.6, 1.0), one lintel brick spans the window
    exactly and rests on nothing: only the shear of its head joints holds it.
    """
    x0, x1 = window
    s = masonry_wall(10, 4, (0.4, 0.2, 0.1), bond="running", openings=[(x0, 0.3, x1, 0.7)])
    measured = (
        WALL_PSI0_MEASURED if (psi, deformable, window) == (0.0, False, (0.45, 0.75)) else None
    )
    return wall_family(f"running-bond wall with a {x1 - x0:.2g} m window", s, _mc(35.0, psi=psi),
                       deformable, measured)  # fmt: skip


def wall_family(
    name: str, s: ffdem.BlockSystem, law: Any, deformable: bool = False,
    measured: tuple[float, float] | None = None,
) -> Family:  # fmt: skip
    """A ``ffdem.masonry.wall`` system as a family: its bricks weigh (ρ = RHO), its base
    is fixed, the lateral load acts on the bricks, the top course's last brick is
    monitored along x; ψ = 0 where the law's dilation is zero."""
    bricks, top = s.cell_sets["bricks"], s.cell_sets["top"]
    rho = np.zeros(s.n_blocks)
    rho[bricks] = RHO
    return Family(
        name,
        s,
        law,
        s.cell_sets["base"],
        _body(rho, (0.0, 0.0, -G)),
        _lateral(rho),
        (int(top[np.argmax(s.centroids[top, 0])]), 0),
        deformable=deformable,
        psi_zero=bool(np.all(np.asarray(law.dilation_angle) == 0.0)),
        measured=measured,
    )


def _incline(
    name: str, n: int, size: tuple[float, float], phi: float, psi: float, deformable: bool
) -> Family:
    """A column of ``n`` blocks (``size`` = (width, height) m) on the fixed 10° incline."""
    b, h = size
    s = ffdem.box_grid((1, 1, n + 1), (b, b, h), origin=(0.0, 0.0, -h))
    rho = np.full(s.n_blocks, RHO)
    rho[0] = 0.0
    beta = np.radians(BETA)
    mu = np.tan(np.radians(phi))
    slide = np.cos(beta) * mu - np.sin(beta)
    topple = b / (n * h) * np.cos(beta) - np.sin(beta)
    return Family(
        name,
        s,
        _mc(phi, psi=psi),
        np.array([0]),
        _body(rho, (G * np.sin(beta), 0.0, -G * np.cos(beta))),
        _lateral(rho),
        (n, 0),
        closed_form=float(min(slide, topple)),
        deformable=deformable,
        psi_zero=psi == 0.0,
    )


@cache
def sliding_column(psi: float = 30.0, n: int = 10) -> Family:
    """Family 3: ``n`` slabs 1 × 1 × (1/n) m on the incline, φ = 30°: it slides,
    ``k_c = cos β tan φ − sin β`` (0.395)."""
    return _incline(f"{n}-slab column on a 10° incline", n, (1.0, 1.0 / n), 30.0, psi, False)


@cache
def slender_column(deformable: bool = False) -> Family:
    """Family 4: four 0.3 m cubes on the incline, φ = 40°: it topples,
    ``k_c = (b/H) cos β − sin β`` (0.0726)."""
    return _incline("slender column on a 10° incline", 4, (0.3, 0.3), 40.0, 40.0, deformable)


def _arch_system(n: int, tr: float) -> ffdem.BlockSystem:
    return arch(n, 1.0, tr, 0.5, abutment_height=0.2)


ARCH_LAW = _mc(35.0)


def _arch_stands(n: int, tr: float) -> bool:
    """True when the LP arch carries every multiple of its self-weight."""
    s = _arch_system(n, tr)
    m = ffdem.Model(s, ARCH_LAW)
    m.fix(s.cell_sets["abutments"])
    rho = np.zeros(s.n_blocks)
    rho[s.cell_sets["voussoirs"]] = RHO
    m.add_gravity(rho)
    return bool(limit_analysis(m).unbounded)


@cache
def arch_min_thickness(n: int = 24, lo: float = 0.08, hi: float = 0.14, tol: float = 1e-5) -> float:
    """Smallest t/R at which the LP arch (φ = 35°) stands under its weight (bisection).

    Raises
    ------
    ValueError
        When the bracket ``[lo, hi]`` does not hold the minimum.
    """
    if _arch_stands(n, lo) or not _arch_stands(n, hi):
        raise ValueError(f"t_min of the {n}-voussoir arch is not in [{lo}, {hi}]")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _arch_stands(n, mid) else (mid, hi)
    return 0.5 * (lo + hi)


@cache
def near_min_arch(ratio: float, n: int = 24, deformable: bool = False) -> Family:
    """Family 5: the ``n``-voussoir arch at ``ratio`` × its minimum thickness, φ = 35°."""
    tr = ratio * arch_min_thickness(n)
    s = _arch_system(n, tr)
    vous = s.cell_sets["voussoirs"]
    rho = np.zeros(s.n_blocks)
    rho[vous] = RHO
    return Family(
        f"arch of {n} voussoirs, t/R = {ratio:g} t_min = {tr:.5f}",
        s,
        ARCH_LAW,
        s.cell_sets["abutments"],
        _body(rho, (0.0, 0.0, -G)),
        _lateral(rho),
        (int(vous[n // 2]), 0),
        deformable=deformable,
    )


#: Brick density of family 6 (kg/m³).
WALL_4_10_RHO = 2000.0


@cache
def wall_4_10(psi: float = 35.0) -> Family:
    """Family 6: ``ffdem.masonry.wall(4, 10)``, φ = 35°, kn = 10¹⁰, ks = 4·10⁹ Pa/m."""
    s = masonry_wall(4, 10)
    bricks, top = s.cell_sets["bricks"], s.cell_sets["top"]
    rho = np.zeros(s.n_blocks)
    rho[bricks] = WALL_4_10_RHO
    law = ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=35.0, dilation_angle=psi)
    return Family(
        "running-bond wall(4, 10)",
        s,
        law,
        s.cell_sets["base"],
        _body(rho, (0.0, 0.0, -G)),
        _lateral(rho),
        (int(top[np.argmax(s.centroids[top, 0])]), 0),
        psi_zero=psi == 0.0,
    )


@cache
def lintel_wall(psi: float = 32.0) -> Family:
    """Family 7: 8 courses of five 0.3 × 0.15 × 0.1 m bricks, φ = 32°, a 0.4 m window.

    The window (x 0.55–0.95 m, z 0.2–0.6 m) is wider than a brick, so the lintel
    course's brick at x 0.6–0.9 m rests on nothing and hangs by the shear of its
    two head joints; k_c by the LP.
    """
    s = masonry_wall(8, 5, (0.3, 0.15, 0.1), bond="running", openings=[(0.55, 0.2, 0.95, 0.6)])
    name = f"running-bond wall of 0.3 m bricks with a 0.4 m window ({s.n_blocks} blocks)"
    return wall_family(name, s, _mc(32.0, psi=psi))


@cache
def out_of_plane_wall(psi: float = 35.0) -> Family:
    """Family 8: family 6's ``wall(4, 10)`` pushed out of its plane (a body force along
    +y): the whole wall rocks about the far edge of its bed joint on the base, where
    the overturning moment of the lateral load, k W H / 2, meets the restoring one of
    the weight, W b / 2: ``k_c = b / H`` = 0.115 / 0.28 (closed form; friction
    tan 35° = 0.70 keeps it from sliding first). The one family loaded across the
    plane the others are loaded in."""
    fam = wall_4_10(psi)
    s = fam.system
    rho = np.where(np.isin(np.arange(s.n_blocks), s.cell_sets["bricks"]), WALL_4_10_RHO, 0.0)
    thickness, height = 0.115, 0.07  # of masonry.wall's default brick, (0.24, 0.115, 0.07) m
    return replace(
        fam,
        name="wall(4, 10) out of its plane",
        lateral=_lateral(rho, axis=1),
        monitor=(int(s.cell_sets["top"][0]), 1),
        closed_form=thickness / (4 * height),
    )
