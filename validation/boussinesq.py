"""The seed paper's case: a point load on an elastic cube of rigid blocks.

Physics
-------
Guo & Li (2002): a 70 m × 70 m × 70 m cube of 2 m blocks (35³ = 42,875)
with a vertical point load P = 100 kN at the centre of its free top face. On
the other five faces the tractions ``σ·n`` of the Boussinesq half-space
solution are applied, so the exact continuum answer inside the cube is the
Boussinesq field. The model has no supports: it is floating, its loads are
self-equilibrated (to quadrature accuracy) and the displacement is defined up
to a rigid motion.

Springs come from ``Elastic.from_continuum(E, ν, h)``: the lattice has the
continuum's E and G but an effective Poisson ratio of 0 (DESIGN §3). With
ν = 0 the lattice and the continuum agree and the error is discretisation
only; with ν = 0.3 (the paper's case) the lateral displacement is far too
small, which is the paper's finding.

Errors are relative L2 norms over the block centroids with R > 5h from the
load (interior), after a least-squares rigid-motion fit of the displacement:
``displacement`` (all components), ``w`` (vertical), ``sigma_z`` and the full
``stress`` tensor (Love–Weber block stress with boundary tractions and the
point load included). ``outward`` is the mean outward (radial) displacement in
the compressed zone under the load (depth 12–25 m, radius 4–20 m), where the
continuum moves outwards through Poisson's effect and the lattice cannot.

Run ``python -m validation.boussinesq`` (or ``make validate``) for the
paper's case; ``--n 15 --nu 0`` for a quick one. The report (markdown,
figures, VTU) goes to ``out/boussinesq``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import ffdem
from ffdem.analytic import boussinesq

log = logging.getLogger("validation.boussinesq")


@dataclass
class Case:
    """Parameters of the seed case."""

    n: int = 35
    size: float = 70.0
    P: float = 1.0e5
    G: float = 3.0e7
    nu: float = 0.3

    @property
    def h(self) -> float:
        return self.size / self.n

    @property
    def E(self) -> float:
        return 2.0 * self.G * (1.0 + self.nu)

    @property
    def load_point(self) -> np.ndarray:
        return np.array([self.size / 2, self.size / 2, self.size])


def build_model(case: Case) -> ffdem.Model:
    """The floating cube with Boussinesq tractions on five faces and the point load."""
    if case.n % 2 == 0:
        raise ffdem.InputError(f"n must be odd so that the load acts on a block face, got {case.n}")
    system = ffdem.box_grid((case.n,) * 3, case.h)
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(case.E, case.nu, case.h))
    bnd = system.boundary
    sides = bnd.normals[:, 2] < 0.5  # every face but the free top

    def traction(points: np.ndarray) -> np.ndarray:
        _, sig = boussinesq(points, case.load_point, case.P, case.G, case.nu)
        # Each quadrature point belongs to one face; its outward normal is known.
        return np.einsum("qij,qj->qi", sig, normals_at(points))

    def normals_at(points: np.ndarray) -> np.ndarray:
        n = np.zeros_like(points)
        lo = np.isclose(points, 0.0, atol=1e-9 * case.size)
        hi = np.isclose(points, case.size, atol=1e-9 * case.size)
        n[lo] = -1.0
        n[hi] = 1.0
        return n

    model.add_traction(sides, traction)
    top = np.flatnonzero(
        np.all(np.abs(system.centroids[:, :2] - case.load_point[:2]) < case.h / 2, axis=1)
        & (system.centroids[:, 2] > case.size - case.h)
    )
    model.add_force(top, (0.0, 0.0, -case.P), point=case.load_point)
    return model


def _rigid_basis(x: np.ndarray, center: np.ndarray) -> np.ndarray:
    xb = x - center
    A = np.zeros((3 * len(x), 6))
    A[:, :3] = np.tile(np.eye(3), (len(x), 1))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        A[:, 3 + j] = np.cross(e, xb).ravel()
    return A


def rigid_fit(
    x: np.ndarray,
    u: np.ndarray,
    target: np.ndarray,
    x_out: np.ndarray | None = None,
    u_out: np.ndarray | None = None,
) -> np.ndarray:
    """u plus the rigid motion T + R × (x − x̄) that best matches target (least squares).

    With ``x_out, u_out`` the fitted motion is applied to those points instead.
    """
    center = x.mean(axis=0)
    coef, *_ = np.linalg.lstsq(_rigid_basis(x, center), (target - u).ravel(), rcond=None)
    if x_out is None or u_out is None:
        x_out, u_out = x, u
    return u_out + (_rigid_basis(x_out, center) @ coef).reshape(-1, 3)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def errors(case: Case, system: ffdem.BlockSystem, result: ffdem.Result) -> dict[str, float]:
    """Interior relative L2 errors (R > 5h) against Boussinesq, after a rigid fit."""
    x = system.centroids
    R = np.linalg.norm(x - case.load_point, axis=1)
    inner = R > 5 * case.h
    u_a, s_a = boussinesq(x[inner], case.load_point, case.P, case.G, case.nu)
    # One rigid fit on the interior, applied to every block.
    u_all = rigid_fit(x[inner], result.displacement[inner], u_a, x, result.displacement)
    u = u_all[inner]
    s = result.stress[inner]
    # The compressed zone under the load (depth 12–25 m, radius 4–20 m of the 70 m cube),
    # where the continuum moves outwards through Poisson's effect; same rigid fit.
    d = x - case.load_point
    r = np.hypot(d[:, 0], d[:, 1])
    scale = case.size / 70.0
    zone = (-d[:, 2] > 12 * scale) & (-d[:, 2] < 25 * scale) & (r > 4 * scale) & (r < 20 * scale)
    rhat = d[zone, :2] / r[zone, None]
    uz_a, _ = boussinesq(x[zone], case.load_point, case.P, case.G, case.nu)
    uz = u_all[zone]
    return {
        "displacement": _rel(u, u_a),
        "w": _rel(u[:, 2], u_a[:, 2]),
        "sigma_z": _rel(s[:, 2, 2], s_a[:, 2, 2]),
        "stress": _rel(s, s_a),
        "lateral": _rel(u[:, :2], u_a[:, :2]),
        "outward": float(np.mean(np.sum(uz[:, :2] * rhat, axis=1))),
        "outward_analytic": float(np.mean(np.sum(uz_a[:, :2] * rhat, axis=1))),
    }


def run(case: Case, method: str = "auto") -> tuple[ffdem.Model, ffdem.Result, dict[str, float]]:
    """Build, solve and measure one case."""
    t = time.perf_counter()
    model = build_model(case)
    t_build = time.perf_counter() - t
    result = ffdem.solve(model, method=method)
    result.timings["scene"] = t_build
    err = errors(case, model.system, result)
    log.info("n=%d nu=%g: %s", case.n, case.nu, {k: f"{v:.4g}" for k, v in err.items()})
    return model, result, err


def _figures(case: Case, model: ffdem.Model, result: ffdem.Result, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = model.system
    x = s.centroids
    axis = np.all(np.abs(x[:, :2] - case.load_point[:2]) < case.h / 2, axis=1)
    depth = case.size - x[axis, 2]
    u_a, s_a = boussinesq(x[axis], case.load_point, case.P, case.G, case.nu)
    # As in the paper: displacement relative to the point on the z = 0 plane.
    base = np.argmin(x[axis, 2])
    w = result.displacement[axis, 2] - result.displacement[axis, 2][base]
    w_a = u_a[:, 2] - u_a[base, 2]
    names = []

    def two_panels(
        xs: np.ndarray, left: tuple, right: tuple, labels: list, title: str, name: str
    ) -> None:
        """Analytic lines and ffdem dots: left and right are (analytic, ffdem) pairs."""
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for a, (ana, num), (xl, yl, log) in zip(ax, (left, right), labels, strict=True):
            plot = a.semilogy if log else a.plot
            plot(xs, ana, "k-", label="Boussinesq")
            plot(xs, num, "o", ms=3, label="ffdem")
            a.set(xlabel=xl, ylabel=yl)
            a.legend()
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        names.append(name)

    two_panels(
        depth,
        (-w_a * 1e3, -w * 1e3),
        (-s_a[:, 2, 2], -result.stress[axis, 2, 2]),
        [
            ("depth below load (m)", "settlement rel. to z=0 (mm)", False),
            ("depth below load (m)", "−σ_z (Pa)", True),
        ],
        f"Vertical axis under the load, {case.n}³ blocks, ν = {case.nu}",
        "axis.png",
    )
    z_mid = x[:, 2].max() - 5 * case.h
    row = (np.abs(x[:, 1] - case.load_point[1]) < case.h / 2) & (np.abs(x[:, 2] - z_mid) < 1e-9)
    xr = x[row]
    u_a, s_a = boussinesq(xr, case.load_point, case.P, case.G, case.nu)
    two_panels(
        xr[:, 0],
        (u_a[:, 0] * 1e3, result.displacement[row, 0] * 1e3),
        (-s_a[:, 2, 2], -result.stress[row, 2, 2]),
        [("x (m)", "u_x (mm)", False), ("x (m)", "−σ_z (Pa)", False)],
        f"Horizontal line at depth {case.size - z_mid:.0f} m through the load axis",
        "line.png",
    )
    return names


def write_report(
    case: Case,
    model: ffdem.Model,
    result: ffdem.Result,
    err: dict[str, float],
    out: Path,
    extra: list[tuple[Case, dict[str, float]]] | None = None,
) -> Path:
    """Markdown report with the error table, timings, figures and VTU files."""
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(case, model, result, out)
    ffdem.write_vtu(out / "blocks.vtu", model, result)
    rows = [(case, err)] + list(extra or [])
    lines = [
        "# Boussinesq validation (seed case)",
        "",
        "Generated by `python -m validation.boussinesq`; see its docstring for the physics.",
        "Interior relative L2 errors (R > 5h) after a least-squares rigid-motion fit.",
        "",
        "| blocks | ν | displacement | w | σ_z | stress tensor | lateral u "
        "| outward u under load (ffdem / Boussinesq, m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, e in rows:
        lines.append(
            f"| {c.n}³ | {c.nu:g} | {100 * e['displacement']:.2f} % | {100 * e['w']:.2f} % | "
            f"{100 * e['sigma_z']:.2f} % | {100 * e['stress']:.2f} % | {100 * e['lateral']:.1f} % "
            f"| {e['outward']:.2e} / {e['outward_analytic']:.2e} |"
        )
    lines += [
        "",
        f"Solve of the main case ({case.n}³ blocks, {model.system.n_dofs} DOFs, "
        f"backend {result.info['backend']}, BLAS {result.info.get('blas', 'n/a')}):",
        "",
        "| stage | seconds |",
        "|---|---|",
    ]
    for k, v in result.timings.items():
        lines.append(f"| {k} | {v:.2f} |")
    lines += [
        "",
        *[f"![{f}]({f})" for f in figs],
        "",
        "ParaView: `blocks.vtu`, `blocks_contacts.vtu`.",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "errors.json").write_text(
        json.dumps([{"case": asdict(c), "errors": e} for c, e in rows], indent=2)
    )
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=35, help="blocks per side (odd)")
    parser.add_argument("--nu", type=float, default=0.3, help="Poisson's ratio of the continuum")
    parser.add_argument("--out", type=Path, default=Path("out/boussinesq"))
    parser.add_argument(
        "--compare-nu0", action="store_true", help="also run ν = 0 (lattice-exact physics)"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    case = Case(n=args.n, nu=args.nu)
    model, result, err = run(case)
    extra = []
    if args.compare_nu0 and case.nu != 0:
        c0 = Case(n=args.n, nu=0.0)
        extra.append((c0, run(c0)[2]))
    path = write_report(case, model, result, err, args.out, extra)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
