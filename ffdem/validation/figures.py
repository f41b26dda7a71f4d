"""Figures of the Boussinesq validation, after the seed paper's Figures 3–8 and beyond.

Every function takes solved :class:`~validation.boussinesq.Run` objects, draws
one PNG into ``out`` and returns its file name. Fields are read on the block
centroids and compared with the analytic field at the same points; the
figures that follow the paper show displacements relative to the z = 0 plane
(:func:`~validation.boussinesq.z0_datum`), as the paper does.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.errors import InputError

from .boussinesq import FIXED_RADIUS, Run, analytic, fitted_rate, rigid_fit, z0_datum
from .equal_error import fe_time_at


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    _plt().close(fig)
    return name


def _grid(run: Run) -> tuple[int, np.ndarray]:
    """n and the (k, j, i) → block index array of the run's box grid."""
    n = run.case.n
    return n, np.arange(n**3).reshape(n, n, n)


def _depths(run: Run, wanted: Sequence[float]) -> list[int]:
    """Layer indices k whose centroid depth is nearest each wanted depth (m, 70 m cube)."""
    c = run.case
    depth = c.size - (np.arange(c.n) + 0.5) * c.h
    return [int(np.argmin(np.abs(depth - d * c.size / 70.0))) for d in wanted]


def _title(run: Run) -> str:
    return f"ν = {run.case.nu:g}"


def vectors(runs: Sequence[Run], out: Path) -> str:
    """Displacement vectors (u_x, u_z) on the section y = L/2, ffdem beside Boussinesq.

    Relative to the z = 0 plane, as the paper; blocks within 2h of the load are
    left out (the point-load singularity would set the arrow scale alone).
    """
    plt = _plt()
    fig, axes = plt.subplots(len(runs), 2, figsize=(10, 4.6 * len(runs)), squeeze=False)
    for row, run in zip(axes, runs, strict=True):
        c = run.case
        n, ids = _grid(run)
        step = 1 if n <= 21 else 2
        sec = ids[::step, n // 2, ::step].ravel()
        x = run.model.system.centroids
        keep = np.linalg.norm(x[sec] - c.load_point, axis=1) > 2 * c.h
        sec = sec[keep]
        u_f = z0_datum(c, run.result.displacement)[sec]
        u_a = z0_datum(c, analytic(c, x)[0])[sec]
        scale = 25 * np.abs(u_a).max() / c.size * n / step
        for ax, u, who in zip(row, (u_f, u_a), ("ffdem", "Boussinesq"), strict=True):
            ax.quiver(x[sec, 0], x[sec, 2], u[:, 0], u[:, 2], angles="xy", scale=scale, width=0.003)
            ax.plot(*c.load_point[[0, 2]], "rv", ms=8)
            ax.set(xlabel="x (m)", ylabel="z (m)", aspect="equal", title=f"{who}, {_title(run)}")
            ax.set_xlim(0, c.size)
            ax.set_ylim(0, c.size * 1.04)
    fig.suptitle(f"Displacement on the section y = {runs[0].case.size / 2:g} m (rel. to z = 0)")
    return _save(fig, out, "vectors.png")


def w_depth(runs: Sequence[Run], out: Path, extra: Sequence[Run] = ()) -> str:
    """Settlement relative to z = 0 on the vertical axis under the load (paper's Fig. 4)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        c = run.case
        n, ids = _grid(run)
        col = ids[:, n // 2, n // 2]
        x = run.model.system.centroids
        depth = c.size - x[col, 2]
        w_a = z0_datum(c, analytic(c, x)[0])[col, 2]
        ax.plot(depth, -w_a * 1e3, "k-", label="Boussinesq")
        ax.plot(depth, -z0_datum(c, run.result.displacement)[col, 2] * 1e3, "o", ms=3, label=c.bc)
        for other in extra:
            if other.case.nu == c.nu:
                uo = z0_datum(other.case, other.result.displacement)[col, 2]
                ax.plot(depth, -uo * 1e3, "s", ms=3, mfc="none", label=other.case.bc)
        ax.set(xlabel="depth below the load (m)", ylabel="settlement rel. to z = 0 (mm)")
        ax.set(title=_title(run))
        ax.legend()
    fig.suptitle(f"Vertical displacement under the load, {runs[0].case.n}³ blocks")
    return _save(fig, out, "w_depth.png")


def w_lines(runs: Sequence[Run], out: Path, depths: Sequence[float] = (10, 20, 40)) -> str:
    """Settlement relative to z = 0 along horizontal lines y = L/2 at three depths."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        c = run.case
        n, ids = _grid(run)
        x = run.model.system.centroids
        w_f = z0_datum(c, run.result.displacement)[:, 2]
        w_a = z0_datum(c, analytic(c, x)[0])[:, 2]
        for k, color in zip(_depths(run, depths), ("C0", "C1", "C2"), strict=True):
            line = ids[k, n // 2, :]
            lab = f"depth {c.size - x[line[0], 2]:.0f} m"
            ax.plot(x[line, 0], -w_a[line] * 1e3, "-", color=color, label=f"Boussinesq, {lab}")
            ax.plot(x[line, 0], -w_f[line] * 1e3, "o", ms=3, color=color, label=f"ffdem, {lab}")
        ax.set(xlabel="x (m)", ylabel="settlement rel. to z = 0 (mm)", title=_title(run))
        ax.legend(fontsize=7)
    fig.suptitle("Vertical displacement along horizontal lines through the load axis")
    return _save(fig, out, "w_lines.png")


def sigma_z(runs: Sequence[Run], out: Path, depths: Sequence[float] = (10, 20, 40)) -> str:
    """−σ_z against depth under the load (top) and against x at three depths (bottom)."""
    plt = _plt()
    fig, axes = plt.subplots(2, len(runs), figsize=(5 * len(runs), 8), squeeze=False)
    for j, run in enumerate(runs):
        c = run.case
        n, ids = _grid(run)
        x = run.model.system.centroids
        s_f = -run.result.stress[:, 2, 2]
        s_a = -analytic(c, x)[1][:, 2, 2]
        col = ids[:, n // 2, n // 2]
        ax = axes[0, j]
        ax.semilogy(c.size - x[col, 2], s_a[col], "k-", label="Boussinesq")
        ax.semilogy(c.size - x[col, 2], s_f[col], "o", ms=3, label="ffdem")
        ax.set(xlabel="depth below the load (m)", ylabel="−σ_z (Pa)", title=_title(run))
        ax.legend()
        ax = axes[1, j]
        for k, color in zip(_depths(run, depths), ("C0", "C1", "C2"), strict=True):
            line = ids[k, n // 2, :]
            r = x[line, 0] - c.load_point[0]
            lab = f"depth {c.size - x[line[0], 2]:.0f} m"
            ax.plot(r, s_a[line], "-", color=color, label=f"Boussinesq, {lab}")
            ax.plot(r, s_f[line], "o", ms=3, color=color, label=f"ffdem, {lab}")
        ax.set(xlabel="horizontal distance from the load axis (m)", ylabel="−σ_z (Pa)")
        ax.legend(fontsize=7)
    fig.suptitle(f"Vertical normal stress, {runs[0].case.n}³ blocks (compression up)")
    return _save(fig, out, "sigma_z.png")


def sigma_maps(runs: Sequence[Run], out: Path) -> str:
    """σ_z on the section y = L/2: ffdem | Boussinesq | relative error (%)."""
    from matplotlib.colors import LogNorm

    plt = _plt()
    fig, axes = plt.subplots(len(runs), 3, figsize=(14, 4.2 * len(runs)), squeeze=False)
    for row, run in zip(axes, runs, strict=True):
        c = run.case
        n, ids = _grid(run)
        sec = ids[:, n // 2, :]  # (k, i): z rows, x columns
        x = run.model.system.centroids
        s_f = -run.result.stress[sec, 2, 2]
        s_a = -analytic(c, x[sec.ravel()])[1][:, 2, 2].reshape(sec.shape)
        ext = (0.0, c.size, 0.0, c.size)
        # The 2nd percentile: the map's colours span the section, not the load's peak alone.
        norm = LogNorm(vmin=float(np.percentile(s_a[s_a > 0], 2)), vmax=float(s_a.max()))
        for ax, s, who in zip(row[:2], (s_f, s_a), ("ffdem", "Boussinesq"), strict=True):
            im = ax.imshow(np.clip(s, norm.vmin, None), origin="lower", extent=ext, norm=norm)
            ax.set(title=f"−σ_z (Pa), {who}, {_title(run)}", xlabel="x (m)", ylabel="z (m)")
            fig.colorbar(im, ax=ax, shrink=0.8)
        err = 100 * (s_f - s_a) / np.abs(s_a)
        im = row[2].imshow(err, origin="lower", extent=ext, cmap="RdBu_r", vmin=-25, vmax=25)
        row[2].set(title="(ffdem − Boussinesq) / |Boussinesq| (%)", xlabel="x (m)")
        fig.colorbar(im, ax=row[2], shrink=0.8)
    return _save(fig, out, "sigma_maps.png")


def lateral(runs: Sequence[Run], out: Path, depth: float = 16.0) -> str:
    """u_x along y = L/2 at one depth, after the rigid fit: the missing Poisson effect."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        c = run.case
        n, ids = _grid(run)
        x = run.model.system.centroids
        inner = np.linalg.norm(x - c.load_point, axis=1) >= 5 * c.h
        u_a = analytic(c, x)[0]
        u_f = rigid_fit(
            x[inner], run.result.displacement[inner], u_a[inner], x, run.result.displacement
        )
        line = ids[_depths(run, [depth])[0], n // 2, :]
        ax.plot(x[line, 0], u_a[line, 0] * 1e6, "k-", label="Boussinesq")
        ax.plot(x[line, 0], u_f[line, 0] * 1e6, "o", ms=3, label="ffdem (rigid fit)")
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set(xlabel="x (m)", ylabel="u_x (µm)", title=_title(run))
        ax.legend()
    fig.suptitle(f"Horizontal displacement at depth {runs[0].case.size - x[line[0], 2]:.0f} m")
    return _save(fig, out, "lateral.png")


def convergence(records: Sequence[dict[str, Any]], out: Path) -> str:
    """Interior errors against block size, with the fitted observed order in the legend.

    ``records`` are ``metrics.json`` entries of the traction ladder of one solver.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), squeeze=False)
    nus = sorted({r["nu"] for r in records})
    for ax, region, what in zip(
        axes[0], ("errors", "errors_fixed"), ("R ≥ 5h", f"R ≥ {FIXED_RADIUS:g} m"), strict=True
    ):
        for nu, mk in zip(nus, ("o", "s", "^"), strict=False):
            rec = sorted((r for r in records if r["nu"] == nu), key=lambda r: r["h"])
            h = np.array([r["h"] for r in rec])
            for key, color in (("displacement", "C0"), ("w", "C1"), ("sigma_z", "C2")):
                e = np.array([r[region][key]["l2"] for r in rec])
                p = fitted_rate(h, e) if len(h) > 1 else float("nan")
                ax.loglog(
                    h,
                    e,
                    mk + ("-" if nu == 0 else ":"),
                    color=color,
                    ms=4,
                    label=f"{key}, ν = {nu:g} (order {p:.2f})",
                )
        ax.set(xlabel="block size h (m)", ylabel="relative L2 error", title=what)
        ax.legend(fontsize=7)
    return _save(fig, out, "convergence.png")


def speed(records: Sequence[dict[str, Any]], out: Path) -> str:
    """Interior displacement error against wall time, one panel per ν, one line per family.

    ``records`` are all ``metrics.json`` entries: rigid blocks per method (the
    ``speed`` rows, and the ``convergence`` rows at ν ≠ 0), deformable blocks
    and the FE peer (their ``family``).
    """
    plt = _plt()
    nus = sorted({r["nu"] for r in records if r["role"] in ("speed", "convergence")})
    fig, axes = plt.subplots(1, len(nus), figsize=(6 * len(nus), 4.5), squeeze=False)
    for ax, nu in zip(axes[0], nus, strict=True):
        series: dict[str, list[dict[str, Any]]] = {}
        for r in records:
            if r["nu"] != nu:
                continue
            if r["role"] in ("speed", "convergence"):
                series.setdefault(f"rigid, {r['method']}", []).append(r)
            elif "family" in r:
                series.setdefault(r["family"], []).append(r)
        for label in sorted(series):
            rec = sorted(series[label], key=lambda r: r["n"])
            t = [r["wall_time"] for r in rec]
            e = [r["errors"]["displacement"]["l2"] for r in rec]
            style = "o-" if label.startswith("rigid") else ("s--" if "deform" in label else "^:")
            ax.loglog(t, e, style, label=label)
            for r, ti, ei in zip(rec, t, e, strict=True):
                ax.annotate(
                    f"{r['n']}³", (ti, ei), fontsize=7, xytext=(3, 3), textcoords="offset points"
                )
        _equal_error_mark(ax, series)
        ax.set(xlabel="wall time (s)", ylabel="displacement error (R ≥ 5h)", title=f"ν = {nu:g}")
        ax.legend(fontsize=8)
    return _save(fig, out, "speed.png")


def _equal_error_mark(ax: Any, series: dict[str, list[dict[str, Any]]]) -> None:
    """Mark the FE-hex1 time at the largest deformable run's error (log–log interpolated)."""
    blocks, fe = series.get("deformable"), series.get("fe-hex1")
    if not blocks or not fe or len(fe) < 2:
        return
    b = max(blocks, key=lambda r: r["n"])
    fe = sorted(fe, key=lambda r: r["n"])
    e = b["errors"]["displacement"]["l2"]
    try:
        t_fe, extra = fe_time_at(
            e, [r["errors"]["displacement"]["l2"] for r in fe], [r["wall_time"] for r in fe]
        )
    except InputError:
        return
    ratio = b["wall_time"] / t_fe
    ax.plot([t_fe, b["wall_time"]], [e, e], "k:", lw=0.8)
    ax.plot([t_fe], [e], "kx")
    note = " (extrap.)" if extra else ""
    ax.annotate(
        f"FE, equal error{note}: ratio {ratio:.1f}",
        (t_fe, e),
        fontsize=7,
        xytext=(3, -10),
        textcoords="offset points",
    )
