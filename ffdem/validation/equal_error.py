"""Cost at equal error: a model's wall time against the FE peer's at the same error.

Physics
-------
None of its own: it compares two ladders of the seed case (deformable blocks
and the finite-element peer, :mod:`ffdem.validation.fe_peer`), each row an
error (%) and the wall time (s) of one run. For every block row the FE wall
time at the block row's error is interpolated along the FE ladder, linearly
in log error against log time between the two FE rows that bracket it (the
two nearest ends when none does: then it is *extrapolated* and flagged), and
the ratio ``time_blocks / time_FE`` at equal error is reported. The FE ladder
is taken in order of n; a row whose error is not below that of every smaller
n is left out, so that the error falls along it (the wall times may carry a
loaded machine's noise and are not required to grow).

Only ratios from one run mean anything on a shared machine: both ladders
must be measured in the same process, back to back (``python -m
ffdem.validation.fe_peer --compare``, or the families of ``make validate``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import ffdem


@dataclass(frozen=True)
class EqualError:
    """FE wall time at a block model's error.

    Attributes
    ----------
    n : int
        The block row's size.
    error : float
        Its error, %.
    wall : float
        Its wall time, s.
    fe_wall : float
        The FE wall time at the same error (log–log interpolation), s.
    ratio : float
        ``wall / fe_wall``.
    extrapolated : bool
        The error lies outside the FE ladder's range.
    """

    n: int
    error: float
    wall: float
    fe_wall: float
    ratio: float
    extrapolated: bool


def _monotone(err: np.ndarray, wall: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows (in ladder order) whose error is below that of every earlier row."""
    keep = [0]
    for i in range(1, len(err)):
        if err[i] < err[keep[-1]]:
            keep.append(i)
    return err[keep], wall[keep]


def fe_time_at(
    error: float, fe_errors: Sequence[float], fe_walls: Sequence[float]
) -> tuple[float, bool]:
    """FE wall time (s) at ``error`` (%), and whether it was extrapolated.

    ``fe_errors`` and ``fe_walls`` are the FE ladder's rows in order of increasing n.

    Raises
    ------
    ffdem.InputError
        Fewer than two usable FE rows, or a non-positive error or time.
    """
    err, wall = np.asarray(fe_errors, dtype=float), np.asarray(fe_walls, dtype=float)
    if err.shape != wall.shape or err.ndim != 1:
        raise ffdem.InputError("FE errors and wall times must be two 1-D sequences of one length")
    if not (error > 0 and np.all(err > 0) and np.all(wall > 0)):
        raise ffdem.InputError("errors and wall times must be positive for a log–log interpolation")
    e, t = _monotone(err, wall)
    if len(e) < 2:
        raise ffdem.InputError("the FE ladder needs two rows whose error falls with n")
    le, lt = np.log(e), np.log(t)  # le decreasing
    inside = e[-1] <= error <= e[0]
    if inside:
        k = int(np.clip(np.searchsorted(-le, -np.log(error)), 1, len(e) - 1))
    else:
        k = 1 if error > e[0] else len(e) - 1
    slope = (lt[k] - lt[k - 1]) / (le[k] - le[k - 1])
    return float(np.exp(lt[k - 1] + slope * (np.log(error) - le[k - 1]))), not inside


def compare(
    block_rows: Sequence[dict[str, float]],
    fe_rows: Sequence[dict[str, float]],
    key: str,
    fe_key: str | None = None,
) -> list[EqualError]:
    """Ratio of wall times at equal error for every block row.

    Parameters
    ----------
    block_rows, fe_rows : sequences of dict
        Rows with ``n``, ``wall`` (s) and the error ``key`` (%).
    key : str
        The block rows' error, e.g. ``"displacement"`` or ``"sigma_z_recovered"``.
    fe_key : str, optional
        The FE rows' error (default ``key``).
    """
    fk = key if fe_key is None else fe_key
    fe_rows = sorted(fe_rows, key=lambda r: r["n"])
    fe_e = [r[fk] for r in fe_rows]
    fe_t = [r["wall"] for r in fe_rows]
    out = []
    for r in block_rows:
        t_fe, extra = fe_time_at(r[key], fe_e, fe_t)
        out.append(EqualError(int(r["n"]), r[key], r["wall"], t_fe, r["wall"] / t_fe, extra))
    return out


def table(results: Sequence[EqualError], what: str) -> list[str]:
    """Markdown rows (no header) for :func:`compare`'s results, labelled ``what``."""
    return [
        f"| {what} | {e.n} | {e.error:.2f} % | {e.wall:.2f} | {e.fe_wall:.2f}"
        f"{' (extrapolated)' if e.extrapolated else ''} | {e.ratio:.1f} |"
        for e in results
    ]


#: Header of :func:`table`.
HEAD = [
    "| error | blocks n | block error | block wall (s) | FE wall at that error (s, log–log) "
    "| time ratio blocks / FE |",
    "|---|---|---|---|---|---|",
]

#: What the ratio means, for the report and the command line.
NOTE = (
    "Wall times of both ladders come from the same run on this machine; on a shared, loaded"
    " machine only these ratios, not the absolute times, carry over. The FE time is"
    " interpolated linearly in log error against log time between the two FE sizes that"
    " bracket the block error (extrapolated, and marked so, outside the FE ladder)."
)
