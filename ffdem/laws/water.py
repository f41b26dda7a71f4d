"""Water pressure fields: the pore pressure ``p(x) ≥ 0`` (Pa) at points.

``Model.set_water`` takes one of two descriptions of the water
(docs/water.md):

- a **water table** ``level``: a height z_w (m) or a callable ``z_w(x, y)``
  for a sloping phreatic surface. The pressure is hydrostatic below it,
  ``p = γ_w max(0, z_w(x, y) − z)``, with γ_w the unit weight of water
  (N/m³) and z the third coordinate (gravity along −z);
- a **pressure field** ``pressure``: a callable ``f(points (q, 3)) -> (q,)``
  in Pa, or one non-negative number (the same pressure everywhere).

A :class:`WaterField` checks its description when it is made and every
value it returns, so that a NaN level, a negative unit weight or a callable
that returns the wrong shape or a negative pressure is an
:class:`~ffdem.InputError` naming it, raised by ``set_water`` before any
load changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry.faces import FloatArray

#: Unit weight of fresh water, γ_w = ρ_w g = 1000 kg/m³ × 9.81 m/s², N/m³.
UNIT_WEIGHT = 9810.0


def _number(value: Any, what: str) -> float:
    """A real finite number (not bool), else an InputError naming ``what``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )
    if not ok:
        raise InputError(f"{what} must be a number, got {value!r}")
    x = float(value)
    if not np.isfinite(x):
        raise InputError(f"{what} must be finite, got {value!r}")
    return x


def _values(raw: Any, q: int, what: str, scalar_ok: bool) -> FloatArray:
    """A callable's result as finite float64 (q,), else an InputError naming ``what``."""
    if isinstance(raw, (str, bytes)) or raw is None:
        raise InputError(f"{what} must be numbers, got {raw!r}")
    try:
        arr = np.asarray(raw)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InputError(f"{what} must be a regular array of numbers: {exc}") from exc
    if arr.dtype.kind not in "biuf":
        got = "complex values" if arr.dtype.kind == "c" else f"an array of {arr.dtype}"
        raise InputError(f"{what} must be real numbers, got {got}")
    arr = np.asarray(arr, dtype=np.float64)
    if arr.shape == () and scalar_ok:
        arr = np.full(q, float(arr))
    if arr.shape != (q,):
        raise InputError(f"{what} must have shape ({q},) for {q} points, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InputError(f"{what} is not finite at point {bad}: {arr[bad]}")
    return arr


@dataclass(frozen=True, eq=False)
class WaterField:
    """One description of the water: a table ``level`` or a ``pressure`` field.

    Build it with :meth:`make`, which checks the arguments.

    Attributes
    ----------
    level : float, callable ``z_w(x (q,), y (q,)) -> (q,)`` or None
        Height of the water table, m.
    pressure : callable ``f(points (q, 3)) -> (q,)``, float or None
        Pore pressure, Pa.
    unit_weight : float
        γ_w, N/m³ (> 0).
    """

    level: float | Callable[[FloatArray, FloatArray], Any] | None
    pressure: float | Callable[[FloatArray], Any] | None
    unit_weight: float

    @classmethod
    def make(cls, level: Any, pressure: Any, unit_weight: Any) -> WaterField:
        """The field of ``set_water``'s arguments, checked.

        Raises
        ------
        InputError
            Both or neither of ``level`` and ``pressure``; a unit weight that is
            not a positive finite number; a level that is not a finite number
            or a callable; a pressure that is not a callable or a finite
            number ≥ 0.
        """
        gamma = _number(unit_weight, "set_water: unit_weight")
        if gamma <= 0.0:
            raise InputError(
                f"set_water: unit_weight must be > 0 (N/m³; water is {UNIT_WEIGHT:g}), "
                f"got {unit_weight!r}"
            )
        if (level is None) == (pressure is None):
            raise InputError(
                "set_water needs exactly one of level (a water table: a height in m or a "
                "callable z_w(x, y)) and pressure (a callable f(points) -> Pa), got "
                + ("both" if level is not None else "neither")
                + "; to remove the water give pressure=0"
            )
        if level is not None and not callable(level):
            level = _number(level, "set_water: level")
        if pressure is not None and not callable(pressure):
            pressure = _number(pressure, "set_water: pressure")
            if pressure < 0.0:
                raise InputError(f"set_water: pressure must be >= 0 Pa, got {pressure!r}")
        return cls(level, pressure, gamma)

    @property
    def is_table(self) -> bool:
        """True for a water table (hydrostatic pressure below ``level``)."""
        return self.level is not None

    def depth(self, points: FloatArray) -> FloatArray:
        """Depth below the table ``z_w(x, y) − z`` at points (q, 3), m (negative above it)."""
        q = len(points)
        if callable(self.level):
            raw = self.level(points[:, 0].copy(), points[:, 1].copy())
            zw = _values(raw, q, "set_water: level (the callable's result)", scalar_ok=True)
        else:
            assert self.level is not None
            zw = np.full(q, float(self.level))
        return np.asarray(zw - points[:, 2])

    def pressure_at(self, points: FloatArray) -> FloatArray:
        """Pore pressure at points (q, 3), Pa, ≥ 0."""
        q = len(points)
        if self.is_table:
            return np.asarray(self.unit_weight * np.maximum(self.depth(points), 0.0))
        if callable(self.pressure):
            p = _values(
                self.pressure(points.copy()),
                q,
                "set_water: pressure (the callable's result)",
                scalar_ok=False,
            )
            if np.any(p < 0.0):
                bad = int(np.flatnonzero(p < 0.0)[0])
                raise InputError(
                    f"set_water: pressure (the callable's result) is negative at point {bad} "
                    f"{points[bad].tolist()}: {p[bad]} Pa (pore pressure is >= 0; suction "
                    "is not modelled)"
                )
            return p
        assert self.pressure is not None
        return np.full(q, float(self.pressure))

    def describe(self) -> str:
        """A short text, e.g. ``"table at z = 12 m (γ_w 9810 N/m³)"``."""
        if self.is_table:
            where = "z_w(x, y) (a callable)" if callable(self.level) else f"z = {self.level:g} m"
            return f"table at {where} (γ_w {self.unit_weight:g} N/m³)"
        if callable(self.pressure):
            return "pressure field (a callable)"
        return f"uniform pressure {self.pressure:g} Pa"


__all__ = ["UNIT_WEIGHT", "WaterField"]
