"""Figures of a model's results, on matplotlib (docs/output.md).

- :func:`pushover`: the load factor λ against a block DOF or the motion of a
  monitored point, over the steps of a solve (3DEC's ``history``);
- :func:`section`: the contacts cut by a plane, coloured by the state of
  their points (stick, slip, open), over the block outlines;
- :func:`convergence`: the Newton residual of every iteration of every step.

matplotlib is imported inside the functions, so ``import ffdem`` works
without it (``pip install 'ffdem[report]'`` installs it). Each function draws
into ``ax`` when given one, else into a new figure, and returns the axes.
The numbers behind each figure come from :func:`pushover_curve` and
:func:`section_segments`, which need no matplotlib.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .analyses.result import Result
from .errors import InputError
from .geometry.faces import FaceSet, FloatArray
from .io.fields import block_motion, point_results
from .model import Model

#: Colours of the point states 0 stick, 1 slip, 2 open.
STATE_COLOURS = ("#2c7bb6", "#fdae61", "#d7191c")
STATE_NAMES = ("stick", "slip", "open")
DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")


def _results(steps: Any) -> list[Result]:
    """A list of Results from a list, a single Result or a StepRecorder."""
    if hasattr(steps, "results") and not isinstance(steps, Result):
        steps = steps.results
    if isinstance(steps, Result):
        steps = [steps]
    if not isinstance(steps, Sequence) or not steps:
        raise InputError("steps must be a non-empty list of ffdem.Result (or a StepRecorder)")
    for i, r in enumerate(steps):
        if not isinstance(r, Result):
            raise InputError(f"steps[{i}] is a {type(r).__name__}, not an ffdem.Result")
    return list(steps)


def pushover_curve(
    steps: Any,
    block: int,
    dof: str = "ux",
    point: Sequence[float] | None = None,
    model: Model | None = None,
    origin: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """The (displacement, λ) points of a push-over curve.

    Parameters
    ----------
    steps : list of Result, or a StepRecorder
        States along the solve, in order (one Result per load step).
    block : int
        The monitored block.
    dof : {"ux", "uy", "uz", "rx", "ry", "rz"}
        Its DOF (m or rad); with ``point``, the component ``x``, ``y`` or ``z``
        of that point's displacement.
    point : (3,) float, optional, m
        A point that moves with ``block`` (needs ``model``, for the centroid):
        its displacement ``u + θ × (p − x_c)`` (plus ``ε (p − x_c)`` for a
        deformable block).
    model : Model, optional
    origin : bool
        Start the curve at (0, 0), the unloaded state.

    Returns
    -------
    (displacement (k,), load_factor (k,))
    """
    results = _results(steps)
    if dof not in DOFS:
        raise InputError(f"dof must be one of {DOFS}, got {dof!r}")
    n = len(results[0].displacement)
    if not isinstance(block, int | np.integer) or not 0 <= int(block) < n:
        raise InputError(f"block must be a block index in [0, {n}), got {block!r}")
    b = int(block)
    if point is not None:
        if not isinstance(model, Model):
            raise InputError("point needs model= (the block centroids)")
        if dof[0] != "u":
            raise InputError(f"with point, dof is a displacement component, got {dof!r}")
        p = np.asarray(point, dtype=float).reshape(1, 3)
        idx = np.array([b])
        value = [
            block_motion(r, model.system.centroids, idx, p)[0, DOFS.index(dof)] for r in results
        ]
    else:
        value = [float(r.dofs[b, DOFS.index(dof)]) for r in results]
    lam = [float(r.load_factor) for r in results]
    if origin:
        value, lam = [0.0, *value], [0.0, *lam]
    return np.asarray(value, dtype=float), np.asarray(lam, dtype=float)


def _axes(ax: Any, **subplot: Any) -> Any:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(**subplot)
    return ax


def pushover(
    steps: Any,
    block: int,
    dof: str = "ux",
    point: Sequence[float] | None = None,
    model: Model | None = None,
    ax: Any = None,
    label: str | None = None,
) -> Any:
    """Plot λ against a block DOF or a monitored point (see :func:`pushover_curve`).

    Returns
    -------
    matplotlib.axes.Axes
    """
    x, lam = pushover_curve(steps, block, dof, point, model)
    ax = _axes(ax, figsize=(5, 3.5))
    unit = "rad" if dof[0] == "r" else "mm"
    scale = 1.0 if dof[0] == "r" else 1e3
    where = f"point {tuple(point)}" if point is not None else f"block {block}"
    ax.plot(x * scale, lam, "o-", ms=3, label=label or f"{dof} of {where}")
    ax.set_xlabel(f"{dof} of {where} [{unit}]")
    ax.set_ylabel("load factor λ")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    return ax


def convergence(result: Result, ax: Any = None) -> Any:
    """Plot the Newton force-residual ratio of every iteration, step after step.

    Parameters
    ----------
    result : Result
        A nonlinear solve (its ``history`` holds each step's ``residuals``).

    Returns
    -------
    matplotlib.axes.Axes
    """
    if not isinstance(result, Result):
        raise InputError(f"result must be an ffdem.Result, got {type(result).__name__}")
    steps = [h for h in result.history if "residuals" in h]
    if not steps:
        raise InputError("result.history has no Newton residuals (an elastic or explicit solve?)")
    ax = _axes(ax, figsize=(6, 3.5))
    start = 0
    for h in steps:
        res = np.asarray(h["residuals"], dtype=float)
        it = start + np.arange(len(res))
        ax.semilogy(it, np.maximum(res, 1e-300), "o-", ms=3, color="C0")
        ax.annotate(
            f"λ={h.get('load_factor', float('nan')):.2f}",
            (it[-1], res[-1]),
            fontsize=7,
            textcoords="offset points",
            xytext=(0, -10),
            ha="center",
        )
        start += len(res)
    ax.set_xlabel("Newton iteration (all steps; each step starts at its first residual)")
    ax.set_ylabel("force residual ratio")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def _plane_basis(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """In-plane unit vectors (e1, e2): e2 up (z projected) and e1 = n × e2 on a
    steep plane, as an elevation seen with the normal pointing away; x and y on a
    flat one, as a plan."""
    n = normal / np.linalg.norm(normal)
    if abs(n[2]) < 0.9:
        e2 = np.array([0.0, 0.0, 1.0]) - n[2] * n
        e2 /= np.linalg.norm(e2)
        return np.cross(n, e2), e2
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _cut(faces: FaceSet, origin: FloatArray, n: FloatArray) -> tuple[np.ndarray, FloatArray]:
    """Faces crossed by the plane and the segment (2, 3) each leaves on it."""
    d = (np.asarray(faces.vertex_coords) - origin) @ n
    ids, segs = [], []
    off = faces.vertex_offsets
    for f in range(faces.n_faces):
        df = d[off[f] : off[f + 1]]
        if df.min() >= 0 or df.max() <= 0:  # on one side (or touching: no segment)
            continue
        v = faces.vertex_coords[off[f] : off[f + 1]]
        nxt = np.roll(np.arange(len(v)), -1)
        cross = np.flatnonzero((df > 0) != (df[nxt] > 0))
        t = df[cross] / (df[cross] - df[nxt][cross])
        pts = v[cross] + t[:, None] * (v[nxt][cross] - v[cross])
        if len(pts) >= 2:
            ids.append(f)
            segs.append(pts[:2])
    return np.asarray(ids, dtype=np.int64), np.asarray(segs).reshape(-1, 2, 3)


def section_segments(
    model: Model,
    result: Result | None,
    origin: Sequence[float],
    normal: Sequence[float],
    pieces: int = 8,
) -> dict[str, Any]:
    """The contact and boundary faces cut by a plane, with point states.

    Each cut contact leaves a segment on the plane, split into ``pieces``;
    each piece takes the state of the face's quadrature point nearest to it.

    Returns
    -------
    dict
        ``contacts`` (k,) the cut contacts; ``pieces`` (k·pieces, 2, 2) their
        pieces in plane coordinates (m); ``state`` (k·pieces,) int;
        ``boundary`` (b, 2, 2) the cut boundary faces (block outlines); ``axes``
        the in-plane unit vectors (e1, e2).
    """
    system = model.system
    o = np.asarray(origin, dtype=float).reshape(3)
    n = np.asarray(normal, dtype=float).reshape(3)
    if not np.linalg.norm(n) > 0:
        raise InputError(f"normal must be a non-zero vector, got {normal!r}")
    n = n / np.linalg.norm(n)
    e1, e2 = _plane_basis(n)
    c = system.contacts
    ids, segs = _cut(c, o, n)
    t = (np.arange(pieces) + 0.5) / pieces
    mids = segs[:, :1] + t[None, :, None] * (segs[:, 1:] - segs[:, :1])  # (k, pieces, 3)
    ends = segs[:, :1] + np.linspace(0, 1, pieces + 1)[None, :, None] * (segs[:, 1:] - segs[:, :1])
    state = np.zeros((len(ids), pieces), dtype=np.int64)
    pstate = None if result is None else point_results(model, result).state
    for k, f in enumerate(ids):
        if pstate is None:
            state[k] = 0 if result is None else result.contact_state[f]
            continue
        qp = np.arange(c.qp_offsets[f], c.qp_offsets[f + 1])
        near = np.linalg.norm(mids[k][:, None] - c.qp_points[qp][None], axis=2).argmin(axis=1)
        state[k] = pstate[qp[near]]
    pieces_3d = np.stack([ends[:, :-1], ends[:, 1:]], axis=2).reshape(-1, 2, 3)
    _, bsegs = _cut(system.boundary, o, n)

    def flat(p: FloatArray) -> FloatArray:
        q = p - o
        return np.stack([q @ e1, q @ e2], axis=-1)

    return {
        "contacts": ids,
        "pieces": flat(pieces_3d),
        "state": state.ravel(),
        "boundary": flat(bsegs),
        "axes": (e1, e2),
    }


def section(
    model: Model,
    result: Result | None,
    origin: Sequence[float],
    normal: Sequence[float],
    ax: Any = None,
) -> Any:
    """Draw the contacts cut by a plane, coloured by point state, over the block outlines.

    Parameters
    ----------
    model : Model
    result : Result or None
        Without a result, every contact is drawn as stick.
    origin : (3,) float, m
        A point of the plane.
    normal : (3,) float
        Its normal; the figure's axes are the in-plane directions (e1, e2)
        returned in ``section_segments(...)["axes"]``.

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    seg = section_segments(model, result, origin, normal)
    ax = _axes(ax, figsize=(6, 4))
    ax.add_collection(LineCollection(seg["boundary"], colors="0.6", linewidths=0.8))
    colours = [STATE_COLOURS[s] for s in seg["state"]]
    ax.add_collection(LineCollection(seg["pieces"], colors=colours, linewidths=2.5))
    allp = np.concatenate([seg["boundary"].reshape(-1, 2), seg["pieces"].reshape(-1, 2)])
    if len(allp):
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = 0.05 * max(float(np.max(hi - lo)), 1e-12)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    e1, e2 = seg["axes"]
    ax.set_xlabel(f"along {np.round(e1, 3).tolist()} [m]")
    ax.set_ylabel(f"along {np.round(e2, 3).tolist()} [m]")
    handles = [Line2D([], [], color=col, lw=2.5) for col in STATE_COLOURS]
    ax.legend(handles, STATE_NAMES, loc="upper right", fontsize=8)
    return ax
