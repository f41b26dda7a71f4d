"""The Boussinesq validation report: run the cases, write figures, report.md, metrics.json.

``ffdem validate boussinesq`` (and ``make validate``) call :func:`main`. Every
number and every sentence of ``report.md`` is produced here from the runs of
that invocation; the directory is emptied of earlier report files first.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import ffdem
from ffdem.solvers.base import LinearSolver
from ffdem.solvers.direct import HAVE_CHOLMOD, CholmodSolver

from . import figures
from .boussinesq import BCS, Case, Run, progress, run
from .text import ladder as ladder_rows
from .text import markdown, rates

log = logging.getLogger("validation.report")

#: Block counts per side of the convergence ladder.
LADDER = (7, 11, 15, 21, 25, 35, 45)
#: Solvers tried for the speed table (those that raise NotImplementedError are skipped).
CANDIDATE_SOLVERS = ("direct", "amg")


@dataclass(frozen=True)
class Plan:
    """What one report runs.

    Attributes
    ----------
    n : int
        Blocks per side of the main cases (figures, error table).
    nus : tuple of float
        Poisson's ratios (each runs at ``n`` and on the ladder).
    bcs : tuple of str
        Boundary conditions of the main cases; the ladder uses ``"traction"``.
    solver : str
        ``method`` of the main cases.
    ladder : tuple of int
        Sizes of the convergence and speed runs (traction BCs).
    ladder_solvers : tuple of str
        Methods of the ladder runs.
    direct_max_n : int
        Largest ladder size run with ``"direct"``: its cost grows as about n⁶
        (DESIGN §6), so the largest sizes are left to iterative solvers.
    """

    n: int = 35
    nus: tuple[float, ...] = (0.3, 0.0)
    bcs: tuple[str, ...] = BCS
    solver: str = "auto"
    ladder: tuple[int, ...] = LADDER
    ladder_solvers: tuple[str, ...] = CANDIDATE_SOLVERS
    direct_max_n: int = 35

    def cases(self) -> list[tuple[Case, str, str]]:
        """(case, method, role) triples, role ``"main"`` or ``"ladder"``.

        They are grouped so that the ν variants of one pattern follow each other.
        """
        out = [(Case(self.n, nu, bc), self.solver, "main") for bc in self.bcs for nu in self.nus]
        for n in self.ladder:
            for s in self.ladder_solvers:
                if s == "direct" and n > self.direct_max_n:
                    continue
                out += [(Case(n, nu, "traction"), s, "ladder") for nu in self.nus]
        return out


def available_solvers(candidates: tuple[str, ...] = CANDIDATE_SOLVERS) -> tuple[str, ...]:
    """The methods of :func:`ffdem.solve` that run on this installation (a tiny model each)."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    ok = []
    for method in candidates:
        m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
        m.fix(s.centroids[:, 2] < 1.0)
        m.add_force(s.centroids[:, 2] > 1.0, (0.0, 0.0, -1.0))
        try:
            ffdem.solve(m, method=method)
        except NotImplementedError:
            continue
        ok.append(method)
    return tuple(ok)


def run_suite(plan: Plan) -> list[tuple[str, Run]]:
    """Run every case of the plan as (role, run) pairs, sharing CHOLMOD analyses.

    A ladder case equal to an earlier case whose method resolved to the ladder
    method (``"auto"`` → ``"direct"``, say) reuses that run instead of solving
    it again; its record then carries the ladder method's name.
    """
    runs: list[tuple[str, Run]] = []
    shared: dict[tuple[int, str], LinearSolver] = {}
    for case, method, role in progress(plan.cases(), "boussinesq"):
        same = [
            r
            for _, r in runs
            if r.case == case and method in (r.solver, r.result.info.get("method"))
        ]
        if same:
            runs.append((role, replace(same[0], solver=method)))
            continue
        linear = None
        if method in ("auto", "direct") and HAVE_CHOLMOD:
            # One analysis per pattern: the ν variants of one (n, bc) share it.
            key = (case.n, case.bc)
            if key not in shared:
                shared.clear()  # one factor in memory at a time
                shared[key] = CholmodSolver()
            linear = shared[key]
        runs.append((role, run(case, method, linear)))
    return runs


def write(runs: list[tuple[str, Run]], plan: Plan, out: Path, wall: float, command: str) -> Path:
    """Figures, ``metrics.json`` and ``report.md`` for the runs; returns the report path.

    Earlier PNGs, ``report.md`` and ``metrics.json`` in ``out`` are removed first,
    so that the directory holds this run's report only.
    """
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("*.png"), out / "report.md", out / "metrics.json"]:
        old.unlink(missing_ok=True)
    records = [{"role": role, **r.record()} for role, r in runs]
    mains = [r for role, r in runs if role == "main"]
    trac = [r for r in mains if r.case.bc == "traction"]
    disp = [r for r in mains if r.case.bc == "displacement"]

    t = time.perf_counter()
    figs = []
    if trac:
        figs += [
            figures.vectors(trac, out),
            figures.w_depth(trac, out, disp),
            figures.w_lines(trac, out),
            figures.sigma_z(trac, out),
            figures.sigma_maps(trac, out),
            figures.lateral(trac, out),
        ]
    ladder_solver = _ladder_solver(records, plan)
    lad = [r for r in records if r["role"] == "ladder" and r["solver"] == ladder_solver]
    if len({r["n"] for r in lad}) > 1:
        figs.append(figures.convergence(lad, out))
    speed_rows = [r for r in records if r["role"] == "ladder" and r["nu"] == 0.0]
    if speed_rows:
        figs.append(figures.speed(speed_rows, out))
    t_fig = time.perf_counter() - t

    env = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "ffdem": ffdem.__version__,
        "blas": next((r.result.info["blas"] for _, r in runs if "blas" in r.result.info), None),
        "command": command,
        "wall_time_total": wall + t_fig,
        "wall_time_figures": t_fig,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    plan_d = _plan_dict(plan)
    payload = {
        "environment": env,
        "plan": plan_d,
        "rates": _all_rates(records, plan),
        "cases": records,
    }
    (out / "metrics.json").write_text(json.dumps(payload, indent=1, allow_nan=False))
    text = markdown(records, plan_d, figs, env, ladder_solver)
    path = out / "report.md"
    path.write_text(text)
    return path


def _all_rates(records: list[dict[str, Any]], plan: Plan) -> dict[str, Any]:
    """Fitted orders ``[solver][f"{nu:g}"][region][quantity]`` of the traction ladder."""
    out: dict[str, Any] = {}
    for s in plan.ladder_solvers:
        for nu in plan.nus:
            rows = ladder_rows(records, s, nu)
            if len(rows) > 1:
                out.setdefault(s, {})[f"{nu:g}"] = {
                    region: rates(rows, region) for region in ("errors", "errors_fixed")
                }
    return out


def _plan_dict(plan: Plan) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in plan.__dict__.items()}


def _ladder_solver(records: list[dict[str, Any]], plan: Plan) -> str | None:
    """The ladder solver with the most sizes (the convergence plot's)."""
    best, count = None, 0
    for s in plan.ladder_solvers:
        k = len({r["n"] for r in records if r["role"] == "ladder" and r["solver"] == s})
        if k > count:
            best, count = s, k
    return best


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``ffdem validate boussinesq``."""
    parser.add_argument(
        "--n", type=int, default=None, help="blocks per side of the main cases (odd; default 35)"
    )
    parser.add_argument(
        "--nu",
        type=float,
        nargs="+",
        default=None,
        help="Poisson's ratios (default: 0.3, the paper's, and 0)",
    )
    parser.add_argument(
        "--bc",
        choices=BCS,
        nargs="+",
        default=None,
        help="boundary conditions of the main cases (default: both)",
    )
    parser.add_argument(
        "--solver", default="auto", help="ffdem.solve method of the main cases (default: auto)"
    )
    parser.add_argument(
        "--ladder",
        default=None,
        help="comma-separated sizes of the convergence and speed runs, or 'none' (default: "
        f"{','.join(map(str, LADDER))} when none of --n, --nu, --bc is given, else none)",
    )
    parser.add_argument(
        "--ladder-solvers",
        default=None,
        help="comma-separated methods of the ladder runs "
        "(default: every available one of direct, amg)",
    )
    parser.add_argument(
        "--direct-max-n",
        type=int,
        default=35,
        help="largest ladder size run with the direct solver (default: 35)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("validation/report"),
        help="output directory (default: validation/report)",
    )


def main_from_args(args: argparse.Namespace, command: str) -> int:
    """Run the plan that ``args`` describe and write the report; prints its path."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("ffdem").setLevel(logging.WARNING)  # one line per case is enough
    single = any(v is not None for v in (args.n, args.nu, args.bc))
    ladder: tuple[int, ...]
    if args.ladder is None:
        ladder = () if single else LADDER
    elif args.ladder.strip().lower() in ("", "none"):
        ladder = ()
    else:
        ladder = tuple(int(v) for v in args.ladder.split(","))
    solvers = (
        available_solvers()
        if args.ladder_solvers is None
        else tuple(s.strip() for s in args.ladder_solvers.split(",") if s.strip())
    )
    plan = Plan(
        n=35 if args.n is None else args.n,
        nus=(0.3, 0.0) if args.nu is None else tuple(args.nu),
        bcs=BCS if args.bc is None else tuple(args.bc),
        solver=args.solver,
        ladder=ladder,
        ladder_solvers=solvers,
        direct_max_n=args.direct_max_n,
    )
    for case, _, _ in plan.cases():  # fail fast on bad input, before the long runs
        if case.n % 2 == 0 or case.n < 3:
            raise ffdem.InputError(f"block counts must be odd and ≥ 3, got {case.n}")
    t = time.perf_counter()
    runs = run_suite(plan)
    path = write(runs, plan, args.out, time.perf_counter() - t, command)
    log.info("report written to %s in %.1f s", path, time.perf_counter() - t)
    print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m validation.report", description=__doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    return main_from_args(args, "python -m validation.report " + " ".join(argv or []))


if __name__ == "__main__":
    raise SystemExit(main())
