"""Solver benchmark suite: direct, AMG (and explicit, where it exists) on hard scenes.

Scenes
------
Every scene is an elastic block lattice of boxes from :func:`ffdem.box_grid`;
``build_scene(scene, blocks)`` makes it at about ``blocks`` blocks.

``seed``
    The seed paper's case (``validation.boussinesq``, ν = 0.3): a cube of n³
    cubic blocks (n odd), a point load on the centre of the free top face and
    Boussinesq tractions on the other five faces. It has no supports, so it is
    *floating*: six rigid-body modes, self-equilibrated loads. At 35³ blocks
    it is the paper's scene; the other sizes form the scaling series (10³,
    10⁴, 10⁵, 4·10⁵, 10⁶ blocks).
``column``
    A slender column of k × k × 20k unit cubes (E = 10 GPa, ν = 0.25), fixed
    at its base, under its weight (ρ = 2500 kg/m³) plus a pseudo-static
    horizontal acceleration of 0.1 g, so that it bends as well as shortens.
    Slender, bending-dominated structures are the classical hard case for
    iterative and explicit solvers (DESIGN §7).
``layered``
    A cube of n³ unit cubes in five horizontal layers of equal thickness whose
    joints alternate stiff (E = 50 GPa) and soft (E = 50 kPa, 10⁶ times softer);
    a contact touching a soft layer is soft. Fixed base, self-weight and a
    1 MPa pressure on the central ninth of the top. The stiffness contrast
    tests whether the aggregates and the rigid-mode near-nullspace still
    represent the smooth error.
``elongated``
    A cube of m × m × 10m flat blocks of 1 × 1 × 0.1 m (10:1), springs
    calibrated per face to one isotropic continuum (E = 1 GPa, ν = 0): a face
    normal to z gets ``kn = E / 0.1``, the others ``kn = E / 1``, so the
    operator couples vertical neighbours 100 times more strongly than
    horizontal ones. Fixed base, self-weight and the 1 MPa central pressure.

Every load is linear elastic; the displacement magnitude does not matter, only
the solvers' agreement with a tight reference.

Measurements
------------
Each case (scene, size, method) runs in a fresh child process
(``python -m ffdem.benchmarks.bench_solvers --case ...``) so that its peak RSS
(``getrusage(RUSAGE_SELF).ru_maxrss``) is its own. In the child, the case is
solved ``--repeat`` times, each on a freshly built model (the sparsity
pattern, the factor analysis and the AMG aggregates are really built every
time); timings are the medians of those repeats. ``assembly`` is the pattern
build plus the stiffness assembly, ``solve`` is factorisation or AMG setup
plus the solve itself (what ``Result.timings`` calls ``factor`` and
``solve``), and ``total`` is ``ffdem.solve`` end to end (post-processing
included). The error is ``‖u − u_ref‖ / ‖u_ref‖`` over the block
displacements, where ``u_ref`` is a direct (CHOLMOD) solve up to
``--direct-max-blocks`` blocks and an AMG solve at ``tol = 1e-12`` above.
The BLAS libraries and their thread counts are read in each child with
threadpoolctl.

Run ``python -m ffdem.benchmarks.bench_solvers`` (``make bench-solvers``); add
``--large`` for 4·10⁵ and 10⁶ blocks. Results go to ``out/bench``: one JSON per
case under ``cases/`` (a case whose JSON exists is skipped unless ``--force``,
so an interrupted run resumes), ``bench_solvers.json``, ``bench_solvers.md``
and the figures ``scaling.png`` and ``seed_speed_error.png``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.validation.boussinesq import Case, build_model

log = logging.getLogger("ffdem.benchmarks.bench_solvers")

SCENES = ("seed", "column", "layered", "elongated")

#: Size labels and their target block counts. "35^3" is the seed paper's size.
SIZES: dict[str, int] = {
    "1e3": 1_000,
    "1e4": 10_000,
    "35^3": 35**3,
    "1e5": 100_000,
    "4e5": 400_000,
    "1e6": 1_000_000,
}
DEFAULT_SIZES = ("1e3", "1e4", "35^3", "1e5")
LARGE_SIZES = ("4e5", "1e6")
#: Sizes run for each scene by default: the seed geometry gets the whole series,
#: the hard scenes a small and a medium size (plus 1e6 with --large).
SCENE_SIZES: dict[str, tuple[str, ...]] = {
    "seed": DEFAULT_SIZES,
    "column": ("1e3", "1e4", "1e5"),
    "layered": ("1e3", "1e4", "1e5"),
    "elongated": ("1e3", "1e4", "1e5"),
}
SCENE_LARGE: dict[str, tuple[str, ...]] = {
    "seed": LARGE_SIZES,
    "column": ("1e6",),
    "layered": ("1e6",),
    "elongated": ("1e6",),
}
AMG_TOLS = (1e-4, 1e-6, 1e-8)
#: Tolerance of the AMG reference where a direct factor is too large.
REF_AMG_TOL = 1e-12
#: Unbalanced-force ratio the explicit solver stops at (where it exists).
EXPLICIT_TOL = 1e-5
#: Largest scene the explicit solver is run on by default: its steps grow with
#: the number of blocks across the scene (cost ~ n^(4/3)); measured at 10³
#: blocks: 5 s for the seed scene (2,030 steps), 109 s for the column (81,820).
EXPLICIT_MAX_BLOCKS = 2_000

#: AMG iteration target of issue 4, at tol 1e-8.
TARGET_ITERATIONS = 15


# --------------------------------------------------------------------- scenes
def _nearest(target: float, candidates: Sequence[int], power: float) -> int:
    """The candidate c whose c**power is nearest to target on a log scale."""
    return min(candidates, key=lambda c: abs(math.log(c**power / target)))


def scene_shape(scene: str, blocks: int) -> tuple[int, int, int]:
    """Grid shape (nx, ny, nz) of ``scene`` with about ``blocks`` blocks."""
    if scene == "seed":
        if blocks == 35**3:
            return (35, 35, 35)
        odd = range(3, 2 * round(blocks ** (1 / 3)) + 3, 2)  # the load needs odd n
        n = _nearest(blocks, list(odd), 3)
        return (n, n, n)
    if scene == "column":
        k = max(2, round((blocks / 20) ** (1 / 3)))
        return (k, k, 20 * k)
    if scene == "layered":
        n = max(5, round(blocks ** (1 / 3)))
        return (n, n, n)
    if scene == "elongated":
        m = max(2, round((blocks / 10) ** (1 / 3)))
        return (m, m, 10 * m)
    raise ffdem.InputError(f"unknown scene {scene!r}; use one of {SCENES}")


def _top_pressure(model: ffdem.Model, pressure: float) -> None:
    """A downward pressure on the top faces over the central ninth of the plan."""
    s = model.system
    bnd = s.boundary
    lo, hi = s.centroids.min(axis=0), s.centroids.max(axis=0)
    span = hi - lo
    mid = (lo + hi) / 2
    top = bnd.normals[:, 2] > 0.5
    central = np.all(np.abs(bnd.centroids[:, :2] - mid[:2]) <= span[:2] / 6 + 1e-9, axis=1)
    faces = np.flatnonzero(top & central)
    if len(faces) == 0:  # tiny grids: the face nearest the centre
        faces = np.flatnonzero(top)
        faces = faces[[np.argmin(np.linalg.norm(bnd.centroids[faces, :2] - mid[:2], axis=1))]]
    model.add_traction(faces, np.array([0.0, 0.0, -pressure]))


def build_scene(scene: str, blocks: int) -> ffdem.Model:
    """The elastic model of ``scene`` (see the module docstring) at about ``blocks`` blocks."""
    shape = scene_shape(scene, blocks)
    if scene == "seed":
        return build_model(Case(n=shape[0], nu=0.3))
    if scene == "column":
        s = ffdem.box_grid(shape, 1.0)
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e10, 0.25, 1.0))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0, g=(0.981, 0.0, -9.81))
        return m
    if scene == "layered":
        s = ffdem.box_grid(shape, 1.0)
        stiff = ffdem.Elastic.from_continuum(5e10, 0.25, 1.0)
        soft = ffdem.Elastic.from_continuum(5e4, 0.25, 1.0)
        m = ffdem.Model(s, stiff)
        layer = np.floor(5 * s.centroids[:, 2] / shape[2]).astype(int)
        soft_block = layer % 2 == 1
        m.set_law(np.any(soft_block[s.contacts.pairs], axis=1), soft)
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0)
        _top_pressure(m, 1e6)
        return m
    if scene == "elongated":
        h = (1.0, 1.0, 0.1)
        s = ffdem.box_grid(shape, h)
        E = 1e9
        m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, 0.0, 1.0))
        vertical = np.abs(s.contacts.normals[:, 2]) > 0.5
        m.set_law(vertical, ffdem.Elastic.from_continuum(E, 0.0, h[2]))
        m.fix(s.cell_sets["boundary-z"])
        m.add_gravity(2500.0)
        _top_pressure(m, 1e6)
        return m
    raise ffdem.InputError(f"unknown scene {scene!r}; use one of {SCENES}")


# ---------------------------------------------------------------------- cases
@dataclass(frozen=True)
class CaseSpec:
    """One benchmark case: a scene at a size, solved by one method at one tolerance."""

    scene: str
    size: str
    method: str  # "direct", "amg" or "explicit"
    tol: float

    @property
    def key(self) -> str:
        """File-name-safe identifier, also the ``--case`` argument."""
        return f"{self.scene}:{self.size}:{self.method}:{self.tol:g}"

    @property
    def filename(self) -> str:
        return self.key.replace(":", "_").replace("^", "") + ".json"

    @classmethod
    def parse(cls, key: str) -> CaseSpec:
        scene, size, method, tol = key.split(":")
        return cls(scene, size, method, float(tol))


#: Acceptance check of direct solves. Backward-stable CHOLMOD leaves a relative
#: residual of about eps·‖K‖‖u‖/‖F‖, which is above 1e-8 on the 10⁶-contrast
#: scene (no double-precision solve reaches 1e-8 there); the achieved
#: residual is recorded and reported instead.
DIRECT_ACCEPT = 1e-5


def explicit_available() -> bool:
    """True when ``ffdem.solve(method="explicit")`` is implemented in this checkout."""
    s = ffdem.box_grid((2, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([1], (1.0, 0.0, 0.0))
    try:
        ffdem.solve(m, method="explicit", tol=1e-3)
    except NotImplementedError:
        return False
    except ffdem.SolverError:
        return True
    return True


def _solve(model: ffdem.Model, spec: CaseSpec) -> ffdem.Result:
    if spec.method == "direct":
        return ffdem.solve(model, method="direct", tol=max(spec.tol, DIRECT_ACCEPT))
    if spec.method == "amg":
        # 300 CG iterations is 20× the target: a solve that needs more has failed.
        return ffdem.solve(model, method="amg", tol=spec.tol, maxiter=300)
    if spec.method == "explicit":
        return ffdem.solve(
            model, method="explicit", tol=spec.tol, density_scaling=True, max_steps=500_000
        )
    raise ffdem.InputError(f"unknown method {spec.method!r}")


def _rss_now() -> int:
    """Resident set size of this process now, bytes."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def thread_info() -> list[dict[str, Any]]:
    """BLAS/OpenMP libraries loaded in this process and their thread counts (threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:  # pragma: no cover - declared dependency
        return [{"error": "threadpoolctl is not installed"}]
    keep = ("user_api", "internal_api", "num_threads", "version", "filepath", "threading_layer")
    return [{k: v for k, v in lib.items() if k in keep} for lib in threadpool_info()]


def residual_floor(model: ffdem.Model, result: ffdem.Result) -> float:
    """``eps·‖|K||u|‖ / ‖F‖`` over the free DOFs: the smallest relative residual
    that double precision can certify for this system and solution.

    Computing ``F − K u`` in floating point makes errors of about
    ``eps·|K||u|`` row by row, whatever solver produced ``u``; where the
    stiffness contrast makes ``‖|K||u|‖ ≫ ‖F‖`` (soft layers moving far under
    loads that stiff rows carry), tolerances below this cannot be met.
    """
    from ffdem.analyses.common import prepare
    from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern

    system = model.system
    setup = prepare(model)
    kn, ks = model.spring_stiffness()
    pattern = stiffness_pattern(system)
    K = pattern.fill(contact_stiffness(system, face_frame_D(system.contacts.normals, kn, ks)))
    free = setup.free_mask
    q = np.abs(result.dofs.ravel())
    Ku = (abs(K) @ q)[free]
    F = setup.loads.ravel()[free]
    return float(np.finfo(float).eps * np.linalg.norm(Ku) / np.linalg.norm(F))


def ref_path(out: Path, scene: str, size: str) -> Path:
    """Where the reference displacement of ``scene`` at ``size`` is kept."""
    return out / "ref" / f"{scene}_{size.replace('^', '')}.npy"


def run_case(
    spec: CaseSpec,
    repeat: int,
    out: Path,
    reference: bool = False,
    blas_threads: int | None = None,
) -> dict[str, Any]:
    """Run one case ``repeat`` times in this process and return its record.

    With ``reference`` the displacement is saved as the scene's reference
    (``out/ref/``) together with the residual floor (:func:`residual_floor`);
    otherwise it is compared with that reference when it exists. An AMG
    reference asks for ``max(tol, floor / 2)`` (direct solves reach about
    0.4 × the floor), the floor estimated from a 1e-4 solve first, and for
    4 times that if CG stalls first: nothing tighter can be certified. A solve that
    fails (no convergence, residual above its tolerance) ends the repeats and
    is recorded with its message. ``blas_threads`` caps every BLAS library's
    threads (threadpoolctl) for the whole case.
    """
    if blas_threads:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=blas_threads):
            return run_case(spec, repeat, out, reference)
    from ffdem.solvers.blas import system_blas_kind

    blocks = SIZES[spec.size]
    floor = None
    if reference and spec.method == "amg":
        model = build_scene(spec.scene, blocks)
        rough = ffdem.solve(model, method="amg", tol=1e-4)
        floor = residual_floor(model, rough)
        spec = CaseSpec(spec.scene, spec.size, "amg", max(spec.tol, floor / 2))
        del model, rough
    runs: list[dict[str, Any]] = []
    failure = None
    rss_model = 0
    result = None
    load0 = os.getloadavg()[0]
    for _ in range(repeat):
        t = time.perf_counter()
        model = build_scene(spec.scene, blocks)
        t_scene = time.perf_counter() - t
        rss_model = max(rss_model, _rss_now())
        try:
            result = _solve(model, spec)
        except ffdem.SolverError as exc:  # ConvergenceError included
            if floor is not None and spec.tol < 2 * floor:  # AMG reference: the floor is rough
                spec = CaseSpec(spec.scene, spec.size, "amg", 4 * spec.tol)
                result = _solve(build_scene(spec.scene, blocks), spec)
            else:
                failure = f"{type(exc).__name__}: {exc}"
                result = None
                break
        tm = result.timings
        runs.append(
            {
                "scene_build": t_scene,
                "assembly": tm.get("build", 0.0) + tm.get("assemble", 0.0),
                "solve": tm.get("factor", 0.0) + tm.get("solve", 0.0),
                "setup": tm.get("factor", 0.0),
                "iterate": tm.get("solve", 0.0),
                "total": tm.get("total", float("nan")),
                "iterations": int(result.iterations),
                "residual": float(result.info.get("residual", float("nan"))),
            }
        )
        del model
    rec: dict[str, Any] = {
        "case": spec.key,
        "scene": spec.scene,
        "size": spec.size,
        "method": spec.method,
        "tol": spec.tol,
        "tol_used": spec.tol,
        "n_blocks": int(np.prod(scene_shape(spec.scene, blocks))),
        "repeat": len(runs),
        "runs": runs,
        "failed": failure,
        "reference": False,
        "rss_model": rss_model,
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "threads": thread_info(),
        "blas_under_cholmod": system_blas_kind(),
        "cpu_count": os.cpu_count(),
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg()[0],
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if result is None:
        return rec
    for key in ("assembly", "solve", "setup", "iterate", "total", "iterations", "residual"):
        rec[key] = statistics.median(r[key] for r in runs)
    for key in ("levels", "operator_complexity", "coarse_size", "n_dofs", "n_free"):
        if key in result.info:
            rec[key] = result.info[key]
    u = result.displacement
    path = ref_path(out, spec.scene, spec.size)
    if reference:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, u)
        if floor is None:
            floor = residual_floor(build_scene(spec.scene, blocks), result)
        rec.update(reference=True, error=0.0, residual_floor=floor)
    elif path.exists():
        u_ref = np.load(path)
        rec["error"] = float(np.linalg.norm(u - u_ref) / np.linalg.norm(u_ref))
    return rec


# --------------------------------------------------------------------- driver
@dataclass(frozen=True)
class Planned:
    """A case to run, how often, and whether it is the reference of its scene and size."""

    spec: CaseSpec
    repeat: int
    reference: bool = False


def plan_cases(
    scenes: Sequence[str],
    sizes: Sequence[str] | None,
    large: bool,
    repeat: int,
    repeat_big: int,
    direct_max_blocks: int,
    explicit: bool,
    explicit_max_blocks: int = EXPLICIT_MAX_BLOCKS,
) -> list[Planned]:
    """Every case of the suite, references first within each scene and size."""
    cases: list[Planned] = []
    for scene in scenes:
        chosen = list(sizes) if sizes else list(SCENE_SIZES[scene])
        if large and not sizes:
            chosen += list(SCENE_LARGE[scene])
        for size in chosen:
            n = int(np.prod(scene_shape(scene, SIZES[size])))
            r = repeat if n <= 150_000 else repeat_big
            if n <= direct_max_blocks:
                cases.append(Planned(CaseSpec(scene, size, "direct", 1e-8), r, reference=True))
            else:
                cases.append(Planned(CaseSpec(scene, size, "amg", REF_AMG_TOL), 1, reference=True))
            cases += [Planned(CaseSpec(scene, size, "amg", t), r) for t in AMG_TOLS]
            if explicit and n <= explicit_max_blocks:
                # One run: its step count is deterministic and it is the slow method.
                cases.append(Planned(CaseSpec(scene, size, "explicit", EXPLICIT_TOL), 1))
    return cases


def _case_file(out: Path, spec: CaseSpec) -> Path:
    return out / "cases" / spec.filename


def _failed_record(p: Any, why: str, **extra: Any) -> dict[str, Any]:
    """The record of a planned case that produced no runs (failed or skipped)."""
    return {
        "case": p.spec.key,
        "scene": p.spec.scene,
        "size": p.spec.size,
        "method": p.spec.method,
        "tol": p.spec.tol,
        "n_blocks": int(np.prod(scene_shape(p.spec.scene, SIZES[p.spec.size]))),
        "failed": why,
        **extra,
        "runs": [],
    }


def run_planned(
    p: Planned,
    out: Path,
    in_process: bool,
    force: bool,
    timeout: float,
    blas_threads: int | None = None,
) -> dict[str, Any]:
    """Run (or load, when its JSON exists and not ``force``) one planned case."""
    path = _case_file(out, p.spec)
    if path.exists() and not force:
        return dict(json.loads(path.read_text()))
    path.parent.mkdir(parents=True, exist_ok=True)
    print(f"running {p.spec.key} x{p.repeat}{' (reference)' if p.reference else ''}", flush=True)
    if in_process:
        rec = run_case(p.spec, p.repeat, out, p.reference, blas_threads)
        rec.update(case=p.spec.key, tol=p.spec.tol)
        path.write_text(json.dumps(rec, indent=2))
        return rec
    cmd = [sys.executable, "-m", "ffdem.benchmarks.bench_solvers", "--case", p.spec.key]
    cmd += ["--repeat", str(p.repeat), "--out", str(out)]
    if p.reference:
        cmd.append("--reference")
    if blas_threads:
        cmd += ["--blas-threads", str(blas_threads)]
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    try:
        proc = subprocess.run(cmd, env=env, timeout=timeout, capture_output=True, text=True)
        rc, tail = proc.returncode, (proc.stderr or "")[-2000:]
    except subprocess.TimeoutExpired:
        rc, tail = -1, f"timed out after {timeout:g} s"
    if rc != 0 or not path.exists():
        why = f"child process exit {rc}: {tail.strip().splitlines()[-1:] or ''}"
        rec = _failed_record(p, why, reference=p.reference)
        path.write_text(json.dumps(rec, indent=2))
        return rec
    return dict(json.loads(path.read_text()))


def run_suite(
    cases: list[Planned],
    out: Path,
    in_process: bool,
    force: bool,
    timeout: float,
    blas_threads: int | None = None,
    run: bool = True,
) -> list[dict[str, Any]]:
    """Run the cases in order (references first); with ``run=False`` only load them.

    An AMG case whose tolerance is below a quarter of its scene's residual
    floor (recorded by the reference) is not run but recorded as skipped:
    no double-precision solve can certify it (the direct solves reached about
    0.4 × the floor estimate).
    """
    records = []
    floors: dict[tuple[str, str], float] = {}
    for p in cases:
        floor = floors.get((p.spec.scene, p.spec.size))
        if p.spec.method == "amg" and floor is not None and p.spec.tol < 0.25 * floor:
            why = f"skipped: tol below the residual floor {floor:.1e} (eps·‖|K||u|‖/‖F‖)"
            rec = _failed_record(p, why, reference=False, skipped=True)
            records.append(rec)
            continue
        if not run and not _case_file(out, p.spec).exists():
            continue
        rec = run_planned(p, out, in_process, force and run, timeout, blas_threads)
        if p.reference and rec.get("residual_floor") is not None:
            floors[(p.spec.scene, p.spec.size)] = float(rec["residual_floor"])
        records.append(rec)
    return records


# -------------------------------------------------------------------- summary
def _fmt(x: Any, spec: str) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _label(rec: dict[str, Any]) -> str:
    m = rec["method"]
    return m if m == "direct" else f"{m} {rec.get('tol_used', rec['tol']):.2g}"


def fit_slope(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def markdown_table(records: list[dict[str, Any]]) -> str:
    """One row per case; the ratio column compares with AMG 1e-8 of the same scene and size."""
    lines = [
        "| scene | blocks | method | runs | assembly (s) | solve (s) | total (s) "
        "| total / AMG 1e-8 | iterations | residual | error vs ref | peak RSS (GiB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rec in records:
        amg8 = next(
            (
                r
                for r in records
                if r["scene"] == rec["scene"]
                and r["size"] == rec["size"]
                and r["method"] == "amg"
                and r["tol"] == 1e-8
                and not r.get("failed")
            ),
            None,
        )
        if rec.get("failed"):
            lines.append(
                f"| {rec['scene']} | {rec['n_blocks']:,} | {_label(rec)} | – | – | – | – | – | – "
                f"| – | failed: {rec['failed'][:90]} | "
                f"{_fmt(rec.get('peak_rss', float('nan')) / 2**30, '.2f')} |"
            )
            continue
        ratio = rec["total"] / amg8["total"] if amg8 else float("nan")
        err = "reference" if rec.get("reference") else _fmt(rec.get("error"), ".1e")
        lines.append(
            f"| {rec['scene']} | {rec['n_blocks']:,} | {_label(rec)} | {rec['repeat']} | "
            f"{rec['assembly']:.2f} | {rec['solve']:.2f} | {rec['total']:.2f} | "
            f"{_fmt(ratio, '.2f')} | {rec['iterations']:g} | {rec['residual']:.1e} | {err} | "
            f"{rec['peak_rss'] / 2**30:.2f} |"
        )
    return "\n".join(lines)


def _ok(rec: dict[str, Any]) -> bool:
    return not rec.get("failed") and "total" in rec


def scaling_slopes(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Time and peak-RSS slopes against blocks, seed geometry, 10⁴ blocks and up, per method."""
    out: dict[str, dict[str, float]] = {}
    for label in sorted({_label(r) for r in records if r["scene"] == "seed"}):
        rs = sorted(
            (
                r
                for r in records
                if r["scene"] == "seed" and _label(r) == label and _ok(r) and r["n_blocks"] >= 9000
            ),
            key=lambda r: r["n_blocks"],
        )
        if len(rs) >= 2:
            n = [r["n_blocks"] for r in rs]
            out[label] = {
                "time": fit_slope(n, [r["total"] for r in rs]),
                "memory": fit_slope(n, [r["peak_rss"] for r in rs]),
                "from": n[0],
                "to": n[-1],
            }
    return out


def targets(records: list[dict[str, Any]], slopes: dict[str, dict[str, float]]) -> list[str]:
    """Issue 4's targets, each with its measured value and PASS/FAIL (or not run)."""
    lines = []
    amg = [r for r in records if r["method"] == "amg" and not r.get("reference")]
    amg8 = [r for r in amg if r["tol"] == 1e-8]
    for scene in sorted({r["scene"] for r in amg}):
        parts, ok = [], True
        for size in sorted({r["size"] for r in amg if r["scene"] == scene}, key=lambda s: SIZES[s]):
            rs = [r for r in amg if r["scene"] == scene and r["size"] == size]
            done = sorted((r for r in rs if _ok(r)), key=lambda r: r["tol"])
            n = rs[0]["n_blocks"]
            if not done:
                parts.append(f"{n:,}: failed")
                ok = False
                continue
            r = done[0]  # the tightest tolerance that ran (1e-8 unless below the floor)
            parts.append(
                f"{n:,}: {r['iterations']:g}" + ("" if r["tol"] == 1e-8 else f" at {r['tol']:g}")
            )
            ok = ok and r["iterations"] <= TARGET_ITERATIONS and r["tol"] == 1e-8
        lines.append(
            f"- AMG iterations ≤ {TARGET_ITERATIONS} at 1e-8, {scene}: {', '.join(parts)} — "
            f"{'PASS' if ok else 'FAIL'}"
        )
    seed = {
        (r["method"], r["tol"]): r for r in records if r["scene"] == "seed" and r["size"] == "35^3"
    }
    for (method, tol), limit, name in (
        (("amg", 1e-8), 5.0, "AMG"),
        (("direct", 1e-8), 15.0, "CHOLMOD"),
    ):
        found = seed.get((method, tol))
        if found and _ok(found):
            r = found
            t = r["assembly"] + r["solve"]
            lines.append(
                f"- seed scene (35³), {name} assembly + solve ≤ {limit:g} s: {t:.1f} s — "
                f"{'PASS' if t <= limit else 'FAIL'}"
            )
        else:
            lines.append(f"- seed scene (35³), {name} assembly + solve ≤ {limit:g} s: not run")
    big = [r for r in amg8 if r["scene"] == "seed" and r["size"] == "1e6"]
    if big and _ok(big[0]):
        r = big[0]
        ok = r["total"] <= 600 and r["peak_rss"] <= 16e9
        lines.append(
            f"- 10⁶ blocks AMG ≤ 10 min and ≤ 16 GB: {r['total']:.0f} s, "
            f"{r['peak_rss'] / 1e9:.1f} GB — {'PASS' if ok else 'FAIL'}"
        )
    else:
        lines.append("- 10⁶ blocks AMG ≤ 10 min and ≤ 16 GB: not run (needs --large)")
    s = slopes.get("amg 1e-08")
    if s:
        ok = s["time"] <= 1.15 and s["to"] >= 9e5
        lines.append(
            f"- AMG 1e-8 time slope {s['from']:,}→{s['to']:,} blocks ≤ 1.15: {s['time']:.2f}"
            f"{'' if s['to'] >= 9e5 else ' (10⁶ not run)'} — "
            f"{'PASS' if ok else ('FAIL' if s['to'] >= 9e5 else 'partial')}"
        )
    return lines


def _scaling_figure(series: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """Log–log time and memory against blocks, one line per method (seed geometry)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, rs in series.items():
        n = np.array([r["n_blocks"] for r in rs], dtype=float)
        for ax, key, scale in ((axes[0], "total", 1.0), (axes[1], "peak_rss", 2.0**-30)):
            y = np.array([r[key] for r in rs]) * scale
            big = n >= 9000
            tag = label
            if big.sum() >= 2:
                tag += f" (slope {fit_slope(n[big], y[big]):.2f})"
            ax.loglog(n, y, "o-", label=tag)
    axes[0].set(xlabel="blocks", ylabel="solve total, median (s)", title="Time, seed geometry")
    axes[1].set(xlabel="blocks", ylabel="peak RSS (GiB)", title="Memory, seed geometry")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(NullFormatter())  # the minor labels overlap
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "scaling.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figures(records: list[dict[str, Any]], out: Path) -> list[Path]:
    """Log–log time and memory against blocks (seed geometry), and speed against error (35³).

    A figure is written only when it has data: without a seed-scene run there
    is no ``scaling.png`` (an empty figure would also make matplotlib warn).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    series = {
        label: sorted(
            (r for r in records if r["scene"] == "seed" and _label(r) == label and _ok(r)),
            key=lambda r: r["n_blocks"],
        )
        for label in sorted({_label(r) for r in records if r["scene"] == "seed"})
    }
    series = {k: v for k, v in series.items() if v}
    if series:
        paths.append(_scaling_figure(series, out))

    seed = [r for r in records if r["scene"] == "seed" and r["size"] == "35^3" and _ok(r)]
    if not seed:
        size = max((r["size"] for r in records if r["scene"] == "seed"), default=None, key=str)
        seed = [r for r in records if r["scene"] == "seed" and r["size"] == size and _ok(r)]
    if seed:
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        floor = 1e-16
        for r in seed:
            e = max(r.get("error", float("nan")), floor)
            ax.loglog(e, r["total"], "o")
            name = _label(r) + (" (reference)" if r.get("reference") else "")
            ax.annotate(name, (e, r["total"]), textcoords="offset points", xytext=(5, 3))
        ax.set(
            xlabel="relative displacement error vs reference",
            ylabel="solve total, median (s)",
            title=f"Seed scene, {seed[0]['n_blocks']:,} blocks",
        )
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        paths.append(out / "seed_speed_error.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def environment_line(records: list[dict[str, Any]]) -> str:
    """BLAS libraries and thread counts, as the children read them with threadpoolctl."""
    rec = next((r for r in records if r.get("threads")), None)
    if rec is None:
        return "threads: not recorded"
    libs = sorted(
        {
            f"{t.get('internal_api', t.get('user_api'))} {t.get('version', '')} "
            f"({Path(str(t.get('filepath', ''))).name}): {t.get('num_threads')} threads"
            for t in rec["threads"]
        }
    )
    return (
        f"{rec['cpu_count']} CPUs; CHOLMOD's BLAS: {rec['blas_under_cholmod']}; "
        f"threadpoolctl: {'; '.join(libs)}"
    )


def summarize(records: list[dict[str, Any]], out: Path, plots: bool) -> str:
    """Write bench_solvers.{json,md} (and the figures) and return the markdown."""
    slopes = scaling_slopes(records)
    loads = [float(r["loadavg_start"]) for r in records if r.get("loadavg_start") is not None]
    md = [
        "# ffdem solver benchmark",
        "",
        f"Environment: {environment_line(records)}.",
        f"Load average at case starts: {min(loads, default=0):.1f}–{max(loads, default=0):.1f}.",
        "",
        markdown_table(records),
        "",
        "Targets (issue 4):",
        "",
        *targets(records, slopes),
    ]
    if slopes:
        md += ["", "Slopes (log–log, seed geometry, ≥ 10⁴ blocks):", ""]
        md += [
            f"- {k}: time {v['time']:.2f}, peak RSS {v['memory']:.2f} "
            f"({v['from']:,}→{v['to']:,} blocks)"
            for k, v in slopes.items()
        ]
    if plots:
        names = [p.name for p in figures(records, out)]
        md += ["", "Figures: " + (", ".join(names) or "none (they plot the seed scene, not run)")]
    text = "\n".join(md) + "\n"
    (out / "bench_solvers.md").write_text(text)
    (out / "bench_solvers.json").write_text(
        json.dumps({"records": records, "slopes": slopes}, indent=2)
    )
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (``ffdem bench``): see the module docstring."""
    parser = argparse.ArgumentParser(
        prog="ffdem bench", description=(__doc__ or "").split("\n\n")[0]
    )
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    parser.add_argument(
        "--sizes", nargs="+", choices=list(SIZES), help="sizes for every scene (default: per scene)"
    )
    parser.add_argument("--large", action="store_true", help="add 4e5 and 1e6 blocks")
    parser.add_argument("--repeat", type=int, default=3, help="runs per case up to 1.5e5 blocks")
    parser.add_argument("--repeat-big", type=int, default=1, help="runs per case above that")
    parser.add_argument(
        "--direct-max-blocks",
        type=int,
        default=50_000,
        help="largest scene solved directly (and used as the reference)",
    )
    parser.add_argument(
        "--explicit",
        action="store_true",
        help="also run method='explicit' (dynamic relaxation; minutes even on small scenes)",
    )
    # Kept so older scripts still run: explicit cases are off unless --explicit.
    parser.add_argument("--no-explicit", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument(
        "--explicit-max-blocks",
        type=int,
        default=EXPLICIT_MAX_BLOCKS,
        help="largest scene solved explicitly (one run per case)",
    )
    parser.add_argument("--out", type=Path, default=Path("out/bench"))
    parser.add_argument("--force", action="store_true", help="rerun cases whose JSON exists")
    parser.add_argument("--in-process", action="store_true", help="no child processes (tests)")
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds per child")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument(
        "--blas-threads",
        type=int,
        help="cap BLAS threads (threadpoolctl); on a busy machine spinning OpenBLAS "
        "threads can slow CHOLMOD down many times",
    )
    parser.add_argument(
        "--summary-only", action="store_true", help="summarize the cases already run, run none"
    )
    parser.add_argument("--case", help=argparse.SUPPRESS)  # child mode: run one case
    parser.add_argument("--reference", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.case:
        spec = CaseSpec.parse(args.case)
        rec = run_case(spec, args.repeat, args.out, args.reference, args.blas_threads)
        rec.update(case=spec.key, tol=spec.tol)
        path = _case_file(args.out, spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(rec, indent=2))
        return 0
    if not args.no_plots and importlib.util.find_spec("matplotlib") is None:
        parser.exit(1, "ffdem bench draws figures with matplotlib, which is not installed: "
                    "pip install 'ffdem[report]', or pass --no-plots\n")  # fmt: skip
    explicit = args.explicit and not args.no_explicit and explicit_available()
    cases = plan_cases(
        args.scenes,
        args.sizes,
        args.large,
        args.repeat,
        args.repeat_big,
        args.direct_max_blocks,
        explicit,
        args.explicit_max_blocks,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    records = run_suite(
        cases,
        args.out,
        args.in_process,
        args.force,
        args.timeout,
        args.blas_threads,
        run=not args.summary_only,
    )
    print(summarize(records, args.out, not args.no_plots))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
