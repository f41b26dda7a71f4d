"""Figures of a model's results, on matplotlib (docs/output.md).

- :func:`pushover`: the load factor λ against a block DOF or the motion of a
  monitored point, over the steps of a solve (3DEC's ``history``);
- :func:`section`: the contacts cut by a plane, coloured by the state of
  their points (stick, slip, open), over the block outlines;
- :func:`convergence`: the Newton residual of every iteration of every step;
- :func:`safety`: the trials of a factor-of-safety search and its mechanism.

matplotlib is imported inside the functions, so ``import ffdem`` works
without it (``pip install 'ffdem[report]'`` installs it). Each function draws
into ``ax`` when given one, else into a new figure (constrained layout, so no
label is clipped; the section's size follows the section's extent), and
returns the axes. Blocks are named by their centroid, in metres, where the
model is known. The numbers behind each figure come from :func:`pushover_curve`
and :func:`section_segments`, which need no matplotlib.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .analyses.result import Result
from .analyses.safety import SafetyResult
from .errors import InputError
from .geometry.faces import FaceSet, FloatArray
from .io.fields import block_motion, point_results
from .model import Model

#: Colours of the point states 0 stick, 1 slip, 2 open.
STATE_COLOURS = ("#2c7bb6", "#fdae61", "#d7191c")
STATE_NAMES = ("stick", "slip", "open")
DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")
#: How the figures name each DOF.
DOF_NAMES = {
    "ux": "displacement x",
    "uy": "displacement y",
    "uz": "displacement z",
    "rx": "rotation about x",
    "ry": "rotation about y",
    "rz": "rotation about z",
}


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
    initial: Result | None = None,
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
        Start the curve at λ = 0: at displacement 0 (the unloaded state), or at
        ``initial``'s.
    initial : Result, optional
        The state the solve started from (its ``initial=``, e.g. the model
        settled under its self-weight before a lateral load): the curve starts
        at its displacement, since a staged solve's displacements include it.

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
    if initial is not None and not isinstance(initial, Result):
        raise InputError(f"initial must be an ffdem.Result, got {type(initial).__name__}")
    j = DOFS.index(dof)
    if point is not None:
        if not isinstance(model, Model):
            raise InputError("point needs model= (the block centroids)")
        if dof[0] != "u":
            raise InputError(f"with point, dof is a displacement component, got {dof!r}")
        p = np.asarray(point, dtype=float).reshape(1, 3)
        idx = np.array([b])

        def read(r: Result) -> float:
            return float(block_motion(r, model.system.centroids, idx, p)[0, j])

    else:

        def read(r: Result) -> float:
            return float(r.dofs[b, j])

    value = [read(r) for r in results]
    lam = [float(r.load_factor) for r in results]
    if origin:
        value, lam = [0.0 if initial is None else read(initial), *value], [0.0, *lam]
    return np.asarray(value, dtype=float), np.asarray(lam, dtype=float)


def _axes(ax: Any, **subplot: Any) -> Any:
    """``ax``, or the axes of a new figure with constrained layout."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(layout="constrained", **subplot)
    return ax


def _model_of(steps: Any, model: Model | None) -> Model | None:
    """``model``, or the model of a StepRecorder."""
    if model is not None:
        return model
    found = getattr(steps, "model", None)
    return found if isinstance(found, Model) else None


def _fmt(x: float) -> str:
    """A coordinate in metres, short: 1.2, 0.0575, -3."""
    return f"{x:.3g}" if x != 0 else "0"


def block_name(model: Model | None, block: int) -> str:
    """A block named by its centroid, ``block at (x, y, z) m``; by index without a model."""
    if model is None:
        return f"block {block}"
    c = model.system.centroids[int(block)]
    return f"block at ({', '.join(_fmt(float(v)) for v in c)}) m"


def pushover(
    steps: Any,
    block: int,
    dof: str = "ux",
    point: Sequence[float] | None = None,
    model: Model | None = None,
    ax: Any = None,
    label: str | None = None,
    initial: Result | None = None,
) -> Any:
    """Plot λ against a block DOF or a monitored point (see :func:`pushover_curve`).

    The monitored block is named by its centroid when the model is known
    (``model=``, or ``steps`` is a StepRecorder). The highest λ reached is
    marked. A legend is drawn when ``label`` is given (several curves on one
    ``ax``).

    Returns
    -------
    matplotlib.axes.Axes
    """
    x, lam = pushover_curve(steps, block, dof, point, model, initial=initial)
    ax = _axes(ax, figsize=(6, 4))
    small = float(np.abs(x).max()) < 1e-4  # under 0.1 mm (0.1 mrad): µm (µrad) ticks
    unit = ("µrad" if small else "mrad") if dof[0] == "r" else ("µm" if small else "mm")
    scale = 1e6 if small else 1e3
    named = _model_of(steps, model)
    if point is not None:
        at = ", ".join(_fmt(float(v)) for v in point)
        where = f"point ({at}) m on the {block_name(named, block)}"
    else:
        where = block_name(named, block)
    (line,) = ax.plot(x * scale, lam, "o-", ms=3, label=label)
    k = int(np.argmax(lam))
    right = x[k] - x.min() > 0.5 * (x.max() - x.min())  # the label on the inner side
    ax.annotate(
        f"λ = {lam[k]:.3g}",
        (x[k] * scale, lam[k]),
        textcoords="offset points",
        xytext=(-6, 6) if right else (6, 6),
        ha="right" if right else "left",
        va="bottom",
        fontsize=9,
        color=line.get_color(),
    )
    ax.set_xlabel(f"{DOF_NAMES[dof]} [{unit}]\nof the {where}")
    ax.set_ylabel("load factor λ [–]")
    ax.set_ylim(bottom=min(0.0, float(lam.min())), top=1.08 * float(lam.max()) + 1e-12)
    ax.grid(True, alpha=0.3)
    if label is not None:
        ax.legend(loc="lower right")
    return ax


def _key_steps(x: np.ndarray, labels: list[str], width: float) -> list[int]:
    """Steps worth a λ label at positions ``x`` for labels ``width`` wide (same units).

    The first step, then each one whose label differs from the last one kept and
    that starts a label width after it; the last step always (it replaces the one
    kept before it when they would overlap), so that no two labels overlap.
    """
    if not labels:
        return []
    keep = [0]
    for i in range(1, len(labels)):
        if labels[i] != labels[keep[-1]] and x[i] - x[keep[-1]] >= width:
            keep.append(i)
    last = len(labels) - 1
    if keep[-1] != last and labels[last] != labels[keep[-1]]:
        if x[last] - x[keep[-1]] < width:
            keep[-1] = last  # the final λ matters more than the one before it
        else:
            keep.append(last)
    return keep


def convergence(result: Result, ax: Any = None) -> Any:
    """Plot the Newton force-residual ratio of every iteration, step after step.

    Each load step is a separate curve, between faint vertical lines at the
    step starts; the load factor λ of the key steps (the first, the last, and
    where λ changes, spaced so that the labels do not overlap) is written along
    the top of the axes.

    Parameters
    ----------
    result : Result
        A nonlinear solve (its ``history`` holds each step's ``residuals``).

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.transforms as mtransforms

    if not isinstance(result, Result):
        raise InputError(f"result must be an ffdem.Result, got {type(result).__name__}")
    steps = [h for h in result.history if "residuals" in h and len(h["residuals"])]
    if not steps:
        raise InputError("result.history has no Newton residuals (an elastic or explicit solve?)")
    ax = _axes(ax, figsize=(7, 4))
    res_all = np.concatenate([np.asarray(h["residuals"], dtype=float) for h in steps])
    positive = res_all[res_all > 0]
    floor = float(positive.min()) / 10 if len(positive) else 1e-300
    starts = np.cumsum([0] + [len(h["residuals"]) for h in steps[:-1]])
    total = int(starts[-1] + len(steps[-1]["residuals"]))
    for h, start in zip(steps, starts, strict=True):
        res = np.asarray(h["residuals"], dtype=float)
        it = start + np.arange(len(res))
        ax.semilogy(it, np.maximum(res, floor), "o-", ms=3, color="C0")
        if start > 0:
            ax.axvline(start - 0.5, color="0.85", lw=0.8, zorder=0)
    labels = [f"λ={h.get('load_factor', float('nan')):.3g}" for h in steps]
    lo, hi = -0.8, total - 0.2
    # A label's width in iterations: 0.6 em a character at 8 pt, plus a margin, over
    # the axes width (that of the figure's subplot before the layout trims it).
    axes_in = ax.get_position().width * ax.figure.get_figwidth()
    chars = max(len(s) for s in labels)
    width = (chars * 0.6 * 8 / 72 + 0.12) / max(axes_in, 1e-3) * (hi - lo)
    x = np.minimum(starts - 0.3, hi - width)  # the last label stays inside the axes
    top = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    for i in _key_steps(x, labels, width):
        ax.text(x[i], 0.98, labels[i], transform=top, fontsize=8, va="top", color="0.25")
    ax.set_ylim(top=float(res_all.max()) * 300)  # room for the λ labels above the curves
    ax.set_xlim(lo, hi)
    ax.set_xlabel(f"Newton iteration, all {len(steps)} load steps in turn")
    ax.set_ylabel("force-residual ratio [–]")
    ax.grid(True, which="major", alpha=0.3)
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


def _axis_name(e: FloatArray) -> tuple[str, float]:
    """The name of an in-plane direction and its sign: ``("y", -1.0)`` for −y (drawn as
    y on a reversed axis, so that the ticks read model coordinates), the vector otherwise."""
    for k, name in enumerate("xyz"):
        if abs(abs(e[k]) - 1.0) < 1e-9:
            return name, float(np.sign(e[k]))
    return "along (" + ", ".join(f"{v:.3g}" for v in e) + ")", 1.0


def _plane_name(o: FloatArray, n: FloatArray) -> str:
    """``y = 0.0575 m`` for a plane normal to a coordinate axis, else point and normal."""
    u = n / np.linalg.norm(n)
    for k, name in enumerate("xyz"):
        if abs(abs(u[k]) - 1.0) < 1e-9:
            return f"{name} = {_fmt(float(o[k]))} m"
    pt = ", ".join(_fmt(float(v)) for v in o)
    return f"through ({pt}) m, normal ({', '.join(f'{v:.3g}' for v in u)})"


def section_figsize(extent: Sequence[float], width: float = 8.0) -> tuple[float, float]:
    """A figure size (in) for a section of ``extent`` = (width, height) m, equal aspect.

    The axes take the section's shape, at most ``width`` less the labels wide
    and 5 in high, plus room for the tick and axis labels, the title and the
    legend: above a wide section (a wall seen from the front), to the right of
    a tall one.
    """
    w, h = (max(float(v), 1e-12) for v in extent)
    labels_w, labels_h, legend_w = 1.1, 1.1, 1.3  # ticks, axis labels, title, legend (in)
    side = 0.0 if w >= h else legend_w
    k = min((width - labels_w - side) / w, 5.0 / h)
    return max(4.5, k * w + labels_w + side), max(2.2, k * h + labels_h)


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
        returned in ``section_segments(...)["axes"]``, in model coordinates
        (``p · e1``, ``p · e2``: the plane coordinates of
        :func:`section_segments` shifted by the origin's), so a section normal
        to y reads x and z.

    Notes
    -----
    A new figure is sized from the section's extent (:func:`section_figsize`),
    with equal aspect, and the legend and the title sit outside the axes: above
    a wide section, to the right of a tall one.

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    seg = section_segments(model, result, origin, normal)
    o = np.asarray(origin, dtype=float).reshape(3)
    e1, e2 = seg["axes"]
    (name1, sign1), (name2, sign2) = _axis_name(e1), _axis_name(e2)
    # Model coordinates along ±e1, ±e2; a reversed axis keeps the view of the plane.
    sign = np.array([sign1, sign2])
    shift = np.array([o @ e1, o @ e2])
    bnd, pcs = (seg["boundary"] + shift) * sign, (seg["pieces"] + shift) * sign
    allp = np.concatenate([bnd.reshape(-1, 2), pcs.reshape(-1, 2)])
    lo, hi = (allp.min(axis=0), allp.max(axis=0)) if len(allp) else (np.zeros(2), np.ones(2))
    pad = 0.03 * (hi - lo) + 0.01 * max(float((hi - lo).max()), 1e-12)
    extent = hi - lo + 2 * pad
    wide = extent[0] >= extent[1]
    ax = _axes(ax, figsize=section_figsize((float(extent[0]), float(extent[1]))))
    ax.add_collection(LineCollection(bnd, colors="0.55", linewidths=0.8))
    colours = [STATE_COLOURS[s] for s in seg["state"]]
    ax.add_collection(LineCollection(pcs, colors=colours, linewidths=2.2, capstyle="butt"))
    ax.set_xlim(*((lo[0] - pad[0], hi[0] + pad[0])[:: int(sign1)]))
    ax.set_ylim(*((lo[1] - pad[1], hi[1] + pad[1])[:: int(sign2)]))
    ax.set_aspect("equal")
    ax.set_xlabel(f"{name1} [m]")
    ax.set_ylabel(f"{name2} [m]")
    if extent[1] > 2 * extent[0]:  # a narrow axis: fewer ticks, so that their labels fit
        ax.xaxis.set_major_locator(MaxNLocator(4))
    plane = _plane_name(o, np.asarray(normal, dtype=float))
    sep = ", " if wide else "\n"  # a tall section: a narrow title, on two lines
    if result is None:
        title = f"contacts{sep}section {plane}"
    else:
        title = f"contact states at λ = {float(result.load_factor):.3g}{sep}section {plane}"
    ax.set_title(title, loc="left", fontsize=10)
    handles = [Line2D([], [], color=col, lw=2.5) for col in STATE_COLOURS]
    names = list(STATE_NAMES)
    if result is None:
        handles, names = handles[:1], ["contact"]
    if wide:
        ax.legend(
            handles,
            names,
            loc="lower right",
            bbox_to_anchor=(1.0, 1.0),
            ncol=len(names),
            fontsize=8,
            frameon=False,
            borderaxespad=0.2,
            handlelength=1.5,
            columnspacing=1.0,
        )
    else:
        ax.legend(
            handles,
            names,
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            fontsize=8,
            frameon=False,
            borderaxespad=0.0,
        )
    return ax


def safety(result: Any, model: Model | None = None, axes: Any = None) -> Any:
    """Plot the trials of :func:`ffdem.factor_of_safety` and, with the model, its mechanism.

    Left: every trial's load factor λ against its F (LP trials: the collapse
    factor of the model's loads with the strengths divided by F, drawn at the
    top edge where unbounded; incremental trials: 1 when the full loads were
    carried, the collapse load factor when not), marked by outcome (stable,
    collapse, failed) and route, with λ = 1, the bracket and the factor.
    Right (with ``model``): the LP mechanism at the collapsed end, block
    velocities as arrows at the centroids, projected on the vertical plane
    across which the mechanism moves most.

    Parameters
    ----------
    result : SafetyResult
    model : Model, optional
        The model the factor was computed for (its centroids place the arrows).
    axes : sequence of matplotlib Axes, optional
        One (trials only) or two axes to draw into; default a new figure.

    Returns
    -------
    list of matplotlib.axes.Axes
    """
    if not isinstance(result, SafetyResult):
        raise InputError(f"result must be a SafetyResult, got {type(result).__name__}")
    panels = 1 if model is None else 2
    if axes is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(1, panels, figsize=(5.5 * panels, 4), layout="constrained")
        axes = [ax] if panels == 1 else list(ax)
    axes = list(np.atleast_1d(axes))
    _safety_trials(result, axes[0])
    if model is not None and len(axes) > 1:
        _safety_mechanism(result, model, axes[1])
    return axes


def _safety_trials(result: Any, ax: Any) -> None:
    """F against λ of every trial, by outcome and route."""
    lam = np.array([t.load_factor for t in result.trials], dtype=float)
    finite = lam[np.isfinite(lam)]
    top = max(2.0, 1.1 * float(finite.max(initial=1.0)))
    style = {"stable": ("#2c7bb6", "o"), "collapse": ("#d7191c", "X"), "failed": ("0.5", "^")}
    for outcome, (colour, marker) in style.items():
        for route, fill in (("limit", colour), ("incremental", "none")):
            sel = [
                i for i, t in enumerate(result.trials) if t.outcome == outcome and t.route == route
            ]
            if not sel:
                continue
            y = np.where(np.isfinite(lam[sel]), lam[sel], top)
            y = np.where(np.isnan(y), 0.0, y)
            ax.scatter(
                [result.trials[i].factor for i in sel], y, marker=marker, s=36,
                facecolors=fill, edgecolors=colour, label=f"{route}: {outcome}",
            )  # fmt: skip
    lo, hi = result.bracket
    ax.axhline(1.0, color="0.3", lw=0.8, ls="--")
    if np.isfinite(hi) and lo > 0:
        ax.axvspan(lo, hi, color="0.85", zorder=0)
    if np.isfinite(result.factor) and result.factor > 0:
        ax.axvline(result.factor, color="k", lw=1.0)
        ax.annotate(f"F = {result.factor:.4g}", (result.factor, top), textcoords="offset points",
                    xytext=(4, -12), fontsize=9)  # fmt: skip
    ax.set_ylim(0.0, 1.05 * top)
    ax.set_xlabel("strength reduction factor F [–]")
    ax.set_ylabel("load factor λ of the model's loads [–]")
    ax.set_title(f"factor of safety ({result.method}): "
                 + ("certified" if result.certified else "not certified"), fontsize=10)  # fmt: skip
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def _safety_mechanism(result: Any, model: Model, ax: Any) -> None:
    """The mechanism's block velocities at the centroids, in the plane where they are largest."""
    x = model.system.centroids
    v = np.asarray(result.mechanism)[:, :3]
    if v.shape[0] != x.shape[0]:
        raise InputError(
            f"the mechanism has {v.shape[0]} blocks, the model {x.shape[0]}: not its model"
        )
    horizontal = 0 if np.abs(v[:, 0]).sum() >= np.abs(v[:, 1]).sum() else 1
    axis = (horizontal, 2)
    names = ("x", "y", "z")
    ax.scatter(x[:, axis[0]], x[:, axis[1]], s=8, color="0.6")
    moving = np.linalg.norm(v, axis=1) > 1e-6
    span = float(np.ptp(x[:, list(axis)], axis=0).max()) or 1.0
    length = 0.12 * span  # the fastest block's arrow (unit speed), m on the figure
    if moving.any():
        tips = x[:, list(axis)] + length * v[:, list(axis)]
        both = np.concatenate([x[:, list(axis)], tips])
        pad = 0.05 * span
        ax.set_xlim(both[:, 0].min() - pad, both[:, 0].max() + pad)
        ax.set_ylim(both[:, 1].min() - pad, both[:, 1].max() + pad)
        ax.quiver(
            x[moving, axis[0]], x[moving, axis[1]], v[moving, axis[0]], v[moving, axis[1]],
            angles="xy", scale_units="xy", scale=1.0 / length, color="#d7191c", width=0.004,
        )  # fmt: skip
    else:
        ax.text(0.5, 0.5, "no mechanism (no collapsed LP trial)", transform=ax.transAxes,
                ha="center", va="center", fontsize=9)  # fmt: skip
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"{names[axis[0]]} [m]")
    ax.set_ylabel(f"{names[axis[1]]} [m]")
    at = result.info.get("mechanism_factor")
    where = "" if at is None else f" at F = {at:.4g}"
    ax.set_title(f"LP mechanism{where} (block velocities)", fontsize=10)
    ax.grid(True, alpha=0.3)


def history(monitor: Any, names: Sequence[str] | None = None, axes: Any = None) -> Any:
    """Plot the quantities of a :class:`ffdem.Monitor` against the step count, stages marked.

    Parameters
    ----------
    monitor : Monitor
    names : sequence of str, optional
        The quantities to draw (default: every one), one panel each.
    axes : sequence of matplotlib Axes, optional

    Returns
    -------
    list of matplotlib.axes.Axes
    """
    if not hasattr(monitor, "series") or not hasattr(monitor, "stages"):
        raise InputError(f"history() takes a Monitor, got {type(monitor).__name__}")
    names = [q.name for q in monitor.quantities] if names is None else list(names)
    if not names or not monitor.records:
        raise InputError("the monitor has no quantity or no recorded step to draw")
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names)), sharex=True,
                               squeeze=False)  # fmt: skip
        axes = list(axes[:, 0])
    steps = np.array([r["step"] for r in monitor.records])
    for ax, name in zip(axes, names, strict=True):
        ax.plot(steps, monitor.series(name), marker=".", color="C0")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        for k, (stage, first, last) in enumerate(monitor.stages()):
            if k % 2:
                ax.axvspan(first - 0.5, last + 0.5, color="0.92", zorder=0)
            if ax is axes[0] and stage:
                ax.annotate(stage, ((first + last) / 2, 1.0), xycoords=("data", "axes fraction"),
                            ha="center", va="bottom", fontsize=8)  # fmt: skip
    axes[-1].set_xlabel("converged step (all stages)")
    return axes
