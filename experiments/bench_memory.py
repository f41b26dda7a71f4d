"""Where the memory of an elastic solve goes: peak RSS per stage, per DOF.

One scene of :mod:`ffdem.benchmarks.scenes` is built and solved with
``ffdem.solve(model, method=..., tol=...)`` in this process, while a sampler
thread reads the resident set size (``/proc/self/statm``) every few
milliseconds and files each sample under the stage running at that moment.
The stages are the functions the solve passes through, wrapped for the run
only (:data:`STAGES`): the scene build, the sparsity pattern, the assembly,
the reduced K, the right-hand side, the near-null space, the AMG set-up, CG,
the residual floor, the contact tractions and the post-processing. A stage's
figure is the largest RSS seen while it (and nothing nested in it) ran, so
the stage with the largest figure is where the peak is, and the step from the
stage before it is what that stage adds.

Run ``python -m experiments.bench_memory --scene seed --blocks 1e5``
(``--method amg``, ``--amg '{"hierarchy_dtype": "float32"}'``, ``--json
out.json``; ``--scene-only`` builds the scene and stops). Run one size per
process: ``ru_maxrss``, printed last, is this process's peak. RSS does not
depend on the machine's load; the times printed do.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import os
import resource
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: (module, class or None, function, stage name): what is wrapped during a run.
STAGES: tuple[tuple[str, str | None, str, str], ...] = (
    ("ffdem.analyses.common", None, "prepare", "prepare"),
    ("ffdem.assembly.pattern", "StiffnessPattern", "__init__", "pattern"),
    ("ffdem.assembly.pattern", None, "_reduced_blocks", "reduced pattern"),
    ("ffdem.assembly.pattern", "StiffnessPattern", "assemble_elastic", "assembly"),
    ("ffdem.assembly.pattern", "BlockReducedPattern", "matrix", "K_ff"),
    ("ffdem.analyses.linear", None, "condensed_rhs", "rhs"),
    ("ffdem.analyses.linear", None, "block_near_nullspace", "near-null space"),
    ("ffdem.solvers.amg", "AMGSolver", "factorize", "AMG set-up"),
    ("ffdem.solvers.amg", "AMGSolver", "solve", "CG"),
    ("ffdem.solvers.amg", None, "residual_floor", "residual floor"),
    ("ffdem.kinds.layout", "DofLayout", "elastic_tractions", "tractions"),
    ("ffdem.analyses.linear", None, "finish", "post-processing"),
)

_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_now() -> int:
    """Resident set size of this process now, bytes."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _PAGE


class StageSampler:
    """Largest RSS per stage, sampled by a daemon thread every ``period`` s."""

    def __init__(self, period: float = 0.003) -> None:
        self.stage = "start"
        self.order: list[str] = ["start"]
        self.peaks: dict[str, int] = {}
        self._stop = threading.Event()
        self._period = period
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            time.sleep(self._period)

    def sample(self) -> None:
        r, s = rss_now(), self.stage
        if r > self.peaks.get(s, 0):
            self.peaks[s] = r

    def enter(self, stage: str) -> str:
        """Make ``stage`` the current one; returns the one it replaces."""
        self.sample()  # the end of the stage before
        prev, self.stage = self.stage, stage
        if stage not in self.order:
            self.order.append(stage)
        return prev

    def leave(self, prev: str) -> None:
        self.sample()
        self.stage = prev

    def __enter__(self) -> StageSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.sample()


def _wrap(sampler: StageSampler, f: Callable[..., Any], stage: str) -> Callable[..., Any]:
    @functools.wraps(f)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        prev = sampler.enter(stage)
        try:
            return f(*args, **kwargs)
        finally:
            sampler.leave(prev)

    return wrapped


@contextmanager
def staged(sampler: StageSampler) -> Iterator[None]:
    """Wrap every function of :data:`STAGES` for the duration (restored after)."""
    saved = []
    try:
        for mod_name, cls, name, stage in STAGES:
            owner: Any = importlib.import_module(mod_name)
            if cls is not None:
                owner = getattr(owner, cls)
            f = owner.__dict__[name] if cls is not None else getattr(owner, name)
            saved.append((owner, name, f))
            setattr(owner, name, _wrap(sampler, f, stage))
        yield
    finally:
        for owner, name, f in reversed(saved):
            setattr(owner, name, f)


def measure(
    scene: str, blocks: int, method: str = "amg", tol: float = 1e-8, **options: Any
) -> dict[str, Any]:
    """Build and solve one scene; peak RSS per stage (bytes and bytes per DOF)."""
    import ffdem
    from ffdem.benchmarks.scenes import build_scene

    rss0 = rss_now()
    with StageSampler() as sampler, staged(sampler):
        prev = sampler.enter("scene build")
        t = time.perf_counter()
        model = build_scene(scene, blocks)
        t_scene = time.perf_counter() - t
        sampler.leave(prev)
        sampler.enter("model built")
        time.sleep(0.02)
        sampler.enter("solve (other)")
        t = time.perf_counter()
        result = ffdem.solve(model, method=method, tol=tol, **options)
        t_solve = time.perf_counter() - t
        sampler.enter("after the solve")
        time.sleep(0.02)
    n = model.system.n_dofs
    # ru_maxrss is the kernel's high-water mark, refreshed lazily: a sample may pass it.
    peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, *sampler.peaks.values())
    stages = [
        {"stage": s, "peak_rss": sampler.peaks[s], "per_dof": sampler.peaks[s] / n}
        for s in sampler.order
        if s in sampler.peaks and s != "start"
    ]
    return {
        "scene": scene,
        "blocks": model.system.n_blocks,
        "dofs": n,
        "method": method,
        "options": options,
        "iterations": int(result.iterations),
        "residual": float(result.info.get("residual", float("nan"))),
        "hierarchy_bytes": result.info.get("hierarchy_bytes"),
        "rss_at_start": rss0,
        "stages": stages,
        "peak_rss": peak,
        "peak_rss_per_dof": peak / n,
        "scene_s": t_scene,
        "solve_s": t_solve,
        "loadavg": os.getloadavg()[0],
    }


def measure_scene(scene: str, blocks: int) -> dict[str, Any]:
    """Build one scene only: peak RSS of the build and of the built model, and its time."""
    from ffdem.benchmarks.scenes import build_scene

    with StageSampler() as sampler:
        sampler.enter("scene build")
        t = time.perf_counter()
        model = build_scene(scene, blocks)
        t_scene = time.perf_counter() - t
        sampler.enter("model built")
        time.sleep(0.02)
    n = model.system.n_dofs
    peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, *sampler.peaks.values())
    return {
        "scene": scene,
        "blocks": model.system.n_blocks,
        "dofs": n,
        "stages": [
            {"stage": s, "peak_rss": sampler.peaks[s], "per_dof": sampler.peaks[s] / n}
            for s in ("scene build", "model built")
        ],
        "peak_rss": peak,
        "peak_rss_per_dof": peak / n,
        "scene_s": t_scene,
        "loadavg": os.getloadavg()[0],
    }


def table(rec: dict[str, Any]) -> str:
    """Markdown table of one measurement."""
    lines = ["| stage | peak RSS (GiB) | per DOF (B) |", "|---|---:|---:|"]
    for s in rec["stages"]:
        lines.append(f"| {s['stage']} | {s['peak_rss'] / 2**30:.3f} | {s['per_dof']:,.0f} |")
    lines.append(
        f"| **process peak (ru_maxrss)** | **{rec['peak_rss'] / 2**30:.3f}** | "
        f"**{rec['peak_rss_per_dof']:,.0f}** |"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--scene", default="seed")
    parser.add_argument("--blocks", default="1e4", help="about this many blocks (1e5, 4e5, 1e6)")
    parser.add_argument("--method", default="amg")
    parser.add_argument("--tol", type=float, default=1e-8)
    parser.add_argument(
        "--amg", type=json.loads, help='AMG options as JSON, e.g. {"hierarchy_dtype": "float32"}'
    )
    parser.add_argument("--json", type=Path, help="write the record here")
    parser.add_argument("--scene-only", action="store_true", help="build the scene, no solve")
    args = parser.parse_args(argv)
    if args.scene_only:
        rec = measure_scene(args.scene, int(float(args.blocks)))
        print(
            f"{rec['scene']}, {rec['blocks']:,} blocks ({rec['dofs']:,} DOFs): scene build "
            f"{rec['scene_s']:.1f} s at load {rec['loadavg']:.1f}"
        )
        print(table(rec))
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(rec, indent=1))
        return 0
    options = {"amg": args.amg} if args.amg else {}
    rec = measure(args.scene, int(float(args.blocks)), args.method, args.tol, **options)
    print(
        f"{rec['scene']}, {rec['blocks']:,} blocks ({rec['dofs']:,} DOFs), {rec['method']} "
        f"{json.dumps(options)}: {rec['iterations']} iterations, residual {rec['residual']:.1e}, "
        f"hierarchy {rec['hierarchy_bytes']} B; scene {rec['scene_s']:.1f} s, solve "
        f"{rec['solve_s']:.1f} s at load {rec['loadavg']:.1f}"
    )
    print(table(rec))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
