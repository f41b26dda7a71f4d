"""Running the solver benchmark cases: one case per child process, peak RSS, records.

A :class:`CaseSpec` (scene, size, method, tol) is planned by
:func:`plan_cases`, run in a fresh ``python -m ffdem.benchmarks.bench_solvers
--case ...`` child by :func:`run_planned` (so that its peak RSS is its own) and
measured there by :func:`run_case`; records are plain JSON dicts.
"""

from __future__ import annotations

import json
import logging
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

from .scenes import (
    AMG_TOLS,
    EXPLICIT_MAX_BLOCKS,
    EXPLICIT_TOL,
    REF_AMG_TOL,
    SCENE_LARGE,
    SCENE_SIZES,
    SIZES,
    build_scene,
    scene_shape,
)

log = logging.getLogger("ffdem.benchmarks.runner")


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


#: Keywords of :func:`ffdem.solve` per benchmarked method (the tol is the case's).
SOLVE_KEYWORDS: dict[str, dict[str, Any]] = {
    # 300 CG iterations is 20× the target: a solve that needs more has failed.
    "amg": {"maxiter": 300},
    "explicit": {"density_scaling": True, "max_steps": 500_000},
    "direct": {},
}
#: Smallest tol a method is asked for (direct: :data:`DIRECT_ACCEPT`, see there).
TOL_FLOOR: dict[str, float] = {"direct": DIRECT_ACCEPT}


def _solve(model: ffdem.Model, spec: CaseSpec) -> ffdem.Result:
    if spec.method not in SOLVE_KEYWORDS:
        raise ffdem.InputError(f"unknown method {spec.method!r}; use one of {list(SOLVE_KEYWORDS)}")
    tol = max(spec.tol, TOL_FLOOR.get(spec.method, 0.0))
    return ffdem.solve(model, method=spec.method, tol=tol, **SOLVE_KEYWORDS[spec.method])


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


def _cpu_since(before: Any) -> dict[str, float]:
    """User and system CPU seconds of this process since ``before`` (a ``getrusage``)."""
    now = resource.getrusage(resource.RUSAGE_SELF)
    return {"user_s": now.ru_utime - before.ru_utime, "system_s": now.ru_stime - before.ru_stime}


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
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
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
                # CPU seconds of the solve in user and kernel mode: on a virtual
                # machine the kernel's share is mostly first touches of new memory.
                **_cpu_since(cpu0),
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
        "n_dofs_total": 6 * int(np.prod(scene_shape(spec.scene, blocks))),
        "threads": thread_info(),
        "blas_under_cholmod": system_blas_kind(),
        "cpu_count": os.cpu_count(),
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg()[0],
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    # Peak memory per DOF of the model (6 per block): this child ran one case only.
    rec["peak_rss_per_dof"] = rec["peak_rss"] / rec["n_dofs_total"]
    rec["rss_model_per_dof"] = rss_model / rec["n_dofs_total"]
    if result is None:
        return rec
    for key in ("assembly", "solve", "setup", "iterate", "total", "iterations", "residual"):
        rec[key] = statistics.median(r[key] for r in runs)
    for key in ("user_s", "system_s"):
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
