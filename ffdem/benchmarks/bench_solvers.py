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
    iterative and explicit solvers (docs/theory.md §12.5).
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
from collections.abc import Sequence
from pathlib import Path

# The pieces live in scenes, runner and tables; they are re-exported here
# because this module is the benchmark's entry point (``ffdem bench``).
from .runner import CaseSpec, Planned, _case_file, plan_cases, run_case, run_planned, run_suite
from .scenes import (
    AMG_TOLS,
    EXPLICIT_MAX_BLOCKS,
    SCENES,
    SIZES,
    TARGET_ITERATIONS,
    build_scene,
    scene_shape,
)
from .tables import figures, markdown_table, summarize

__all__ = [
    "AMG_TOLS",
    "SCENES",
    "SIZES",
    "TARGET_ITERATIONS",
    "CaseSpec",
    "Planned",
    "build_scene",
    "figures",
    "main",
    "markdown_table",
    "plan_cases",
    "run_case",
    "run_planned",
    "run_suite",
    "scene_shape",
    "summarize",
]

log = logging.getLogger("ffdem.benchmarks.bench_solvers")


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
    explicit = args.explicit and not args.no_explicit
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
