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
from dataclasses import asdict, dataclass, fields
from typing import Any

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
        raise ffdem.InputError(
            "FE errors and wall times must be two 1-D sequences of one length, "
            f"got shapes {err.shape} and {wall.shape}"
        )
    if not error > 0:
        raise ffdem.InputError(f"the block error must be positive (log–log), got {error!r}")
    for what, arr in (("error", err), ("wall time", wall)):
        bad = np.flatnonzero(~(arr > 0))
        if len(bad):
            i = int(bad[0])
            raise ffdem.InputError(
                f"FE row {i} has {what} {float(arr[i])!r}: it must be positive (log–log)"
            )
    e, t = _monotone(err, wall)
    if len(e) < 2:
        raise ffdem.InputError(
            f"the FE ladder needs two rows whose error falls with n; of {len(err)} rows "
            f"(errors {err.tolist()} %) only {len(e)} do"
        )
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


#: The compared errors: (block key, FE key, label). The FE peer has one σ_z, so
#: both block read-outs of σ_z (raw ``C : ε`` and ``Result.recovered_stress``)
#: are set against it.
MEASURES = (
    ("displacement", "displacement", "displacement"),
    ("sigma_z", "sigma_z", "σ_z (raw C : ε)"),
    ("sigma_z_recovered", "sigma_z", "σ_z (recovered)"),
)


def ladder_rows(
    records: Sequence[dict[str, Any]], family: str, nu: float
) -> list[dict[str, float]]:
    """One family's rows at ν from ``make validate`` records, in order of n.

    Each row has ``n``, ``wall`` (s) and the errors (%, L2 over R ≥ 5h) under
    the block keys of :data:`MEASURES` that the record has.
    """
    rows = []
    mine = (r for r in records if r.get("family") == family and r["nu"] == nu)
    for r in sorted(mine, key=lambda r: r["n"]):
        row = {
            "n": r["n"],
            "wall": r["wall_time"],
            "displacement": 100 * float(r["errors"]["displacement"]["l2"]),
            "sigma_z": 100 * float(r["errors"]["sigma_z"]["l2"]),
        }
        if "errors_recovered" in r:
            row["sigma_z_recovered"] = 100 * float(r["errors_recovered"]["sigma_z"]["l2"])
        rows.append(row)
    return rows


def report_data(records: Sequence[dict[str, Any]], nus: Sequence[float]) -> list[dict[str, Any]]:
    """Deformable-block against FE-hex1 wall time at equal error, per ν (``metrics.json``).

    One entry per ν, error measure and deformable size: ``nu``, ``measure``
    (a block key of :data:`MEASURES`) and the fields of :class:`EqualError`.
    Empty without both ladders.
    """
    out: list[dict[str, Any]] = []
    for nu in nus:
        blocks = ladder_rows(records, "deformable", nu)
        fe = ladder_rows(records, "fe-hex1", nu)
        if not blocks or len(fe) < 2:
            continue
        for key, fe_key, _ in MEASURES:
            rows = [r for r in blocks if key in r]
            try:
                res = compare(rows, fe, key, fe_key)
            except ffdem.InputError:  # fewer than two FE rows whose error falls
                continue
            out += [{"nu": nu, "measure": key, **asdict(e)} for e in res]
    return out


def section(records: Sequence[dict[str, Any]], nus: Sequence[float]) -> list[str]:
    """Markdown of the wall-time ratios at equal error, deformable blocks against FE hex1."""
    data = report_data(records, nus)
    if not data:
        return []
    out = [
        "### Deformable blocks against the FE peer at equal error",
        "",
        "For every deformable-block size, the FE-hex1 wall time at the same error (R ≥ 5h),"
        " interpolated along the FE ladder of this run, and the ratio of the two wall times"
        " (the issue's target: within 2×). " + NOTE,
        "",
    ]
    names = [f.name for f in fields(EqualError)]
    for nu in nus:
        rows = [d for d in data if d["nu"] == nu]
        if not rows:
            continue
        out += [f"ν = {nu:g}:", "", *HEAD]
        for key, _, what in MEASURES:
            res = [EqualError(**{k: d[k] for k in names}) for d in rows if d["measure"] == key]
            out += table(res, what)
        out += [""]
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
