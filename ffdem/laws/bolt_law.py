"""Rock bolts and cables: their parameters and the return mapping of their springs.

A bolt acts through springs (docs/reinforcement.md). A fully grouted bolt
has one at every joint it crosses (3DEC's "local reinforcement"), an
end-anchored bolt one between the two blocks that hold its anchors. Each
spring sees the relative displacement ``Δu`` of its second block against its
first at its point(s), split along the bolt's axis ``e`` (oriented from the
first block's side to the second's) into

    δ_a = Δu · e            (elongation),        δ_s = Δu − δ_a e   (shear, ⊥ e),

and carries, elastic–perfectly-plastic with the plastic displacements
``g_a``, ``g_s`` as history,

    N = k_a (δ_a − g_a)  clipped to [−C_y, T_y]     (axial force, tension positive),
    V = k_s (δ_s − g_s)  with |V| ≤ S_y              (shear force, radial return).

A pretension P is the initial ``g_a = −P / k_a``: the spring carries N = P
at zero relative displacement. Both parts are associative (the plastic
displacement is along the force), so the spring has the convex energy
``φ = ε·f − ½ fᵀ k⁻¹ f`` (ε = δ − g, f the returned force) of the joints'
potential, and its force is the gradient of φ (docs/theory.md, "Incremental
potential").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry.faces import FloatArray
from .constitutive import History

#: Kinds of bolt.
KINDS = ("grouted", "end_anchored")
#: Young's modulus of steel, Pa: the default of :meth:`Bolt.make`.
STEEL_E = 200e9
#: The stiffness length of a grouted bolt's spring, in bar diameters (see Bolt.make).
GROUTED_LENGTH_DIAMETERS = 10.0
#: Spring states (bit flags): elastic, shear at capacity, axial at capacity.
ELASTIC, SHEAR_YIELD, AXIAL_YIELD = 0, 1, 2


def _number(name: str, value: Any, *, positive: bool = False) -> float:
    """A finite real ≥ 0 (> 0 with ``positive``), else an InputError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise InputError(f"add_bolt: {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        need = "> 0" if positive else ">= 0"
        raise InputError(f"add_bolt: {name} must be finite and {need}, got {value!r}")
    return v


def _point(name: str, value: Any) -> tuple[float, float, float]:
    """A finite (3,) point as a tuple, else an InputError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"add_bolt: {name} must be 3 numbers, got {value!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"add_bolt: {name} must be 3 finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class Bolt:
    """One reinforcement element, as a model holds it (:meth:`ffdem.Model.add_bolt`).

    Build it with :meth:`make` (defaults, checks); the fields are the resolved values.

    Attributes
    ----------
    start, end : (float, float, float), m
    kind : {"grouted", "end_anchored"}
    tension : float, N
        T_y, the axial force at which the steel yields in tension.
    compression : float, N
        C_y, the same in compression (0: the bolt carries no compression).
    shear : float, N
        S_y, the shear (dowel) capacity at a crossing (0 for an end-anchored bolt).
    axial_stiffness, shear_stiffness : float, N/m
        k_a, k_s of each spring.
    pretension : float, N
        P, the axial force at installation (0 ≤ P < T_y).
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    kind: str
    tension: float
    compression: float
    shear: float
    axial_stiffness: float
    shear_stiffness: float
    pretension: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _point("start", self.start))
        object.__setattr__(self, "end", _point("end", self.end))
        if self.kind not in KINDS:
            raise InputError(f"add_bolt: kind must be one of {KINDS}, got {self.kind!r}")
        for name in ("tension", "axial_stiffness"):
            object.__setattr__(self, name, _number(name, getattr(self, name), positive=True))
        for name in ("compression", "shear", "shear_stiffness", "pretension"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        if self.kind == "end_anchored" and (self.shear or self.shear_stiffness):
            raise InputError(
                "add_bolt: an end-anchored bolt has no shear spring (it acts only along its "
                "axis between its anchors); leave shear_capacity and shear_stiffness unset"
            )
        if not self.pretension < self.tension:
            raise InputError(
                f"add_bolt: pretension {self.pretension:g} N must lie below the tensile "
                f"capacity {self.tension:g} N"
            )

    @classmethod
    def make(
        cls,
        start: Any,
        end: Any,
        *,
        capacity: Any,
        kind: str = "grouted",
        shear_capacity: Any = None,
        compression_capacity: Any = None,
        stiffness: Any = None,
        shear_stiffness: Any = None,
        area: Any = None,
        E: Any = STEEL_E,
        pretension: Any = 0.0,
    ) -> Bolt:
        """A bolt with the defaults of :meth:`ffdem.Model.add_bolt` resolved.

        The axial stiffness is ``stiffness`` if given, else ``E · area / L``:
        L is the free length ``|end − start|`` of an end-anchored bolt and
        :data:`GROUTED_LENGTH_DIAMETERS` bar diameters (``d = √(4 A / π)``) for a
        grouted bolt, whose bar stretches over a short length either side of an
        opening joint. The shear stiffness of a grouted bolt defaults to its
        axial one; its shear capacity to ``T_y / √3`` (von Mises shear yield of
        the bar's section), its compression capacity to ``T_y``. An
        end-anchored bolt has no shear spring and, by default, no compression
        capacity (a tendon over a free length slackens).
        """
        if kind not in KINDS:
            raise InputError(f"add_bolt: kind must be one of {KINDS}, got {kind!r}")
        T = _number("capacity", capacity, positive=True)
        grouted = kind == "grouted"
        if stiffness is None:
            if area is None:
                raise InputError(
                    "add_bolt: give the bar's area (m², with E, default steel's 200 GPa) or "
                    "its axial stiffness (N/m)"
                )
            A = _number("area", area, positive=True)
            Y = _number("E", E, positive=True)
            p0, p1 = _point("start", start), _point("end", end)
            if grouted:
                length = GROUTED_LENGTH_DIAMETERS * math.sqrt(4.0 * A / math.pi)
            else:
                length = math.dist(p0, p1)
                if length == 0.0:
                    raise InputError("add_bolt: the bolt has zero length (start = end)")
            ka = Y * A / length
        else:
            if area is not None:
                raise InputError("add_bolt: give area or stiffness, not both")
            ka = _number("stiffness", stiffness, positive=True)
        if grouted:
            ks = ka if shear_stiffness is None else shear_stiffness
            sy = T / math.sqrt(3.0) if shear_capacity is None else shear_capacity
            cy = T if compression_capacity is None else compression_capacity
        else:
            ks = 0.0 if shear_stiffness is None else shear_stiffness
            sy = 0.0 if shear_capacity is None else shear_capacity
            cy = 0.0 if compression_capacity is None else compression_capacity
        return cls(start, end, kind, T, cy, sy, ka, ks, pretension)

    def record(self) -> dict[str, Any]:
        """The bolt as JSON (for ``Model.save``): every field (floats round-trip exactly)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_record(cls, rec: Any, where: str) -> Bolt:
        """The bolt of a :meth:`record`, checked again."""
        if not isinstance(rec, dict):
            raise InputError(f"{where}: not a bolt record ({rec!r})")
        try:
            return cls(**rec)
        except (TypeError, ValueError) as exc:  # InputError is a ValueError
            raise InputError(f"{where}: {exc}") from exc

    def describe(self) -> str:
        """A short text for ``Model.summary``."""
        pre = f", P={self.pretension:g} N" if self.pretension else ""
        return f"{self.kind} T_y={self.tension:g} N S_y={self.shear:g} N{pre}"


@dataclass(frozen=True)
class BoltLaw:
    """Parameters of every bolt spring, arrays of shape (S,).

    Attributes
    ----------
    ka, ks : N/m
    tension, compression, shear : N
        T_y, C_y, S_y.
    """

    ka: FloatArray
    ks: FloatArray
    tension: FloatArray
    compression: FloatArray
    shear: FloatArray

    @property
    def n_springs(self) -> int:
        return len(self.ka)


@dataclass(frozen=True)
class BoltHistory:
    """Committed history of every bolt spring.

    Attributes
    ----------
    axial : (S,) float, m
        Plastic elongation g_a (with the pretension's −P/k_a).
    shear : (S, 3) float, m
        Plastic shear displacement g_s (global frame, ⊥ the axis).
    yielded : (S,) bool
        The spring has reached a capacity at some committed state.
    """

    axial: FloatArray
    shear: FloatArray
    yielded: np.ndarray


@dataclass(frozen=True)
class BoltedHistory(History):
    """The joints' :class:`~ffdem.laws.constitutive.History` with the bolts' beside it.

    A solve of a model with bolts carries this one object wherever it carries
    the joints' history, so that the bolts' history is committed exactly when
    the joints' is (a converged step) and travels with it (``Result.point_history``).
    """

    bolts: BoltHistory | None = None


@dataclass(frozen=True)
class BoltResponse:
    """What :func:`evaluate` returns, per spring.

    Attributes
    ----------
    axial : (S,) float, N
        N, tension positive.
    shear : (S, 3) float, N
        V, the shear force vector (⊥ the axis) in the global frame.
    tangent : (S, 3, 3) float, N/m
        ``∂(N e + V) / ∂Δu``.
    state : (S,) int
        Bit flags :data:`SHEAR_YIELD`, :data:`AXIAL_YIELD` (0: elastic).
    energy : (S,) float, J
        ``φ`` of each spring (the step's potential).
    history : BoltHistory
        History after this evaluation (commit it once the step converges).
    """

    axial: FloatArray
    shear: FloatArray
    tangent: FloatArray
    state: np.ndarray
    energy: FloatArray
    history: BoltHistory


def initial_history(law: BoltLaw, pretension: FloatArray, axial: FloatArray,
                    shear: FloatArray) -> BoltHistory:  # fmt: skip
    """The history of springs installed at relative displacements (axial (S,), shear (S, 3)).

    A bolt installed in a displaced state measures its elongation from there:
    its springs start with ``g = δ`` at installation, less ``P / k_a`` axially.
    """
    return BoltHistory(
        axial=np.asarray(axial, dtype=float) - np.asarray(pretension, dtype=float) / law.ka,
        shear=np.array(shear, dtype=float),
        yielded=np.zeros(law.n_springs, dtype=bool),
    )


def evaluate(law: BoltLaw, e: FloatArray, du: FloatArray, history: BoltHistory) -> BoltResponse:
    """Return mapping of every spring at relative displacements ``du`` (S, 3), m.

    ``e`` (S, 3) are the unit axes. See the module notes for the law.
    """
    da = np.einsum("sd,sd->s", du, e)
    ds = du - da[:, None] * e
    # Axial: the interval [−C_y, T_y].
    ea = da - history.axial
    Ntr = law.ka * ea
    N = np.clip(Ntr, -law.compression, law.tension)
    ax_yield = N != Ntr
    g_a = np.where(ax_yield, da - N / law.ka, history.axial)
    ka_t = np.where(ax_yield, 0.0, law.ka)
    # Shear: the disc |V| ≤ S_y, radial return.
    es = ds - history.shear
    Vtr = law.ks[:, None] * es
    vtr = np.linalg.norm(Vtr, axis=1)
    sh_yield = vtr > law.shear
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(sh_yield, law.shear / np.where(vtr > 0, vtr, 1.0), 1.0)
        m = np.where(vtr[:, None] > 0, Vtr / np.where(vtr > 0, vtr, 1.0)[:, None], 0.0)
        ks_safe = np.where(law.ks > 0, law.ks, 1.0)
    V = ratio[:, None] * Vtr
    g_s = np.where(sh_yield[:, None], ds - V / ks_safe[:, None], history.shear)
    eye = np.eye(3)
    P = eye - e[:, :, None] * e[:, None, :]
    Cs = (law.ks * ratio)[:, None, None] * (
        P - np.where(sh_yield, 1.0, 0.0)[:, None, None] * (m[:, :, None] * m[:, None, :])
    )
    C = ka_t[:, None, None] * (e[:, :, None] * e[:, None, :]) + Cs
    with np.errstate(divide="ignore", invalid="ignore"):
        comp_s = np.where(law.ks > 0, np.sum(V * V, axis=1) / ks_safe, 0.0)
    energy = ea * N - 0.5 * N * N / law.ka + np.sum(es * V, axis=1) - 0.5 * comp_s
    state = np.where(ax_yield, AXIAL_YIELD, 0) | np.where(sh_yield, SHEAR_YIELD, 0)
    # replace(): a subclass (the drivers' keyed history) keeps its keys.
    hist = replace(history, axial=g_a, shear=g_s, yielded=history.yielded | (state != 0))
    return BoltResponse(N, V, C, state.astype(np.int64), energy, hist)


def with_bolts(history: History, bolts: BoltHistory | None) -> BoltedHistory:
    """``history`` (the joints') carrying the bolts' history ``bolts``."""
    if isinstance(history, BoltedHistory):
        return replace(history, bolts=bolts)
    return BoltedHistory(failed=history.failed, plastic=history.plastic, bolts=bolts)


__all__ = [
    "AXIAL_YIELD",
    "ELASTIC",
    "KINDS",
    "SHEAR_YIELD",
    "STEEL_E",
    "Bolt",
    "BoltHistory",
    "BoltLaw",
    "BoltResponse",
    "BoltedHistory",
    "evaluate",
    "initial_history",
    "with_bolts",
]
