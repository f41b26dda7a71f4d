"""The Boussinesq validation report: run the cases, write figures, report.md, metrics.json.

``ffdem validate boussinesq`` (and ``make validate``) call :func:`main_from_args`. Every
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import ffdem
from ffdem.solvers.base import LinearSolver
from ffdem.solvers.registry import methods, new_solver

from . import figures
from .boussinesq import BCS, Case, Run, progress, run
from .equal_error import report_data as equal_error_data
from .fe_peer import FECase, FERun
from .text import family_rates, markdown, rates
from .text import ladder as ladder_rows

log = logging.getLogger("ffdem.validation.report")

#: Block counts per side of the convergence ladder.
LADDER = (7, 11, 15, 21, 25, 35, 45)
#: Solvers of the speed table (both ship with every installation).
CANDIDATE_SOLVERS = ("direct", "amg")
#: Model families of the report beside the faithful rigid blocks: constant-strain
#: (deformable) blocks and the finite-element peer (docs/validation.md).
FAMILIES = ("deformable", "fe")


@dataclass(frozen=True)
class Plan:
    """What one report runs.

    Attributes
    ----------
    n : int
        Blocks per side of the main cases (figures, error table).
    nus : tuple of float
        Poisson's ratios of the main cases and of the convergence ladder.
    bcs : tuple of str
        Boundary conditions of the main cases; the ladder uses ``"traction"``.
    solver : str
        ``method`` of the main cases.
    ladder : tuple of int
        Sizes of the convergence and speed runs (traction BCs).
    ladder_solvers : tuple of str
        Methods of the speed table: each runs the ν = 0 ladder.
    direct_max_n : int
        Largest ladder size run with ``"direct"``: its flops grow as about n⁶
        (docs/theory.md §12.4), so the largest sizes are left to iterative solvers.
    budget : float or None
        Seconds: ladder sizes above ``n`` run only while their predicted time
        (from the largest run of the same method, scaled as n³ for AMG and n⁶
        for direct) fits in what remains; None runs them all.
    families : tuple of str
        Families run beside the rigid blocks on the traction ladder, for every
        ν: ``"deformable"`` (constant-strain blocks, sizes up to ``n``) and
        ``"fe"`` (the scikit-fem peer, a direct solve: ladder sizes up to
        ``direct_max_n``; skipped with a note when scikit-fem is missing).
        Nothing runs for them without a ladder.
    fe_elements : tuple of str
        Elements of the FE peer (``"hex1"``, ``"tet1"``).
    family_budget : float or None
        Seconds for those families, counted from their first run: a size runs
        only while its predicted time (from the family's largest run so far with
        the same linear solver, scaled as n³ for AMG and n⁶ for direct
        factorisations) fits in what remains; None runs them all.
    """

    n: int = 35
    nus: tuple[float, ...] = (0.3, 0.0)
    bcs: tuple[str, ...] = BCS
    solver: str = "auto"
    ladder: tuple[int, ...] = LADDER
    ladder_solvers: tuple[str, ...] = CANDIDATE_SOLVERS
    direct_max_n: int = 35
    budget: float | None = None
    families: tuple[str, ...] = FAMILIES
    fe_elements: tuple[str, ...] = ("hex1",)
    family_budget: float | None = None

    def allowed(self, method: str, n: int) -> bool:
        return not (method == "direct" and n > self.direct_max_n)

    def cases(self) -> list[tuple[Case, str, str]]:
        """(case, method, role) triples, in run order.

        Roles: ``"main"`` (every ν and bc at ``n``, method ``solver``),
        ``"speed"`` (ν = 0 ladder, once per ladder solver) and ``"convergence"``
        (ν ≠ 0 ladder up to ``n``, with the first ladder solver allowed; any
        earlier run of the same case serves). The ν variants of one pattern
        follow each other, and sizes above ``n`` come last (see ``budget``).
        """
        out = [(Case(self.n, nu, bc), self.solver, "main") for bc in self.bcs for nu in self.nus]
        small = [n for n in self.ladder if n <= self.n]
        large = sorted(n for n in self.ladder if n > self.n)
        for n in small + large:
            methods = [s for s in self.ladder_solvers if self.allowed(s, n)]
            for s in methods:
                for nu in self.nus:
                    if nu == 0.0:
                        out.append((Case(n, 0.0, "traction"), s, "speed"))
                    elif s == methods[0] and n <= self.n:
                        out.append((Case(n, nu, "traction"), s, "convergence"))
        return out

    def family_cases(self) -> list[tuple[str, int, float]]:
        """(family, n, ν) of the deformable and FE runs, by increasing n (see ``families``).

        ``family`` is ``"deformable"`` or ``"fe-<element>"``.
        """
        out = []
        for n in sorted(self.ladder):
            for nu in self.nus:
                if "deformable" in self.families and n <= self.n:
                    out.append(("deformable", n, nu))
                if "fe" in self.families and self.allowed("direct", n):  # a direct solve
                    out += [(f"fe-{el}", n, nu) for el in self.fe_elements]
        return out


def _new_solver(method: str) -> LinearSolver | None:
    """A solver to share between the ν variants of one pattern (None: let solve choose).

    AMG gets solve's default tol 1e-8; its aggregates are reused per pattern.
    """
    return new_solver(method, tol=1e-8)


def _used_solver(r: Run) -> LinearSolver | None:
    """The solver that ``method="auto"`` built and cached on the run's model."""
    name = r.result.info.get("backend")
    cached = r.model.solver_cache.values()  # the model's solver cache (ffdem.solve keeps one)
    return next((s for s in cached if isinstance(s, LinearSolver) and s.name == name), None)


@dataclass
class Suite:
    """The runs of a plan as (role, run) pairs, and the ladder sizes left out (with why).

    Deformable-block runs have the role ``"deformable"``; the FE peer's runs
    are in ``fe``, and the family runs left out in ``skipped_families``.
    """

    runs: list[tuple[str, Run]]
    skipped: list[dict[str, Any]]
    fe: list[FERun] = field(default_factory=list)
    skipped_families: list[dict[str, Any]] = field(default_factory=list)


def run_suite(plan: Plan) -> Suite:
    """Run every case of the plan, sharing solver set-up between ν variants.

    The ν variants of one (n, bc) share one solver object: CHOLMOD's analysis,
    or AMG's aggregates, is done once per pattern. A case already run with
    the same method (``"auto"`` counts as the method it resolved to) is not
    run again; a ``"convergence"`` case reuses a run of any method. Models
    drop their cached solvers once measured, so that one factor at a time
    stays in memory.
    """
    runs: list[tuple[str, Run]] = []
    skipped: list[dict[str, Any]] = []
    shared: dict[str, LinearSolver] = {}
    group: tuple[int, str] | None = None
    resolved: dict[tuple[int, str], str] = {}
    t0 = time.perf_counter()
    for case, method, role in progress(plan.cases(), "boussinesq"):
        key = (case.n, case.bc)
        eff = resolved.get(key, method) if method == "auto" else method
        same = [
            r
            for _, r in runs
            if r.case == case
            and (role == "convergence" or eff in (r.solver, r.result.info.get("method")))
        ]
        if same:
            # A speed row is named by its method; a convergence row keeps the run's own name.
            name = same[0].solver if role == "convergence" else method
            runs.append((role, replace(same[0], solver=name)))
            continue
        if plan.budget is not None and case.n > plan.n:
            prior = [r for _, r in runs if r.result.info.get("method") == eff]
            if prior:
                ref = max(prior, key=lambda r: r.case.n)
                power = 6 if eff == "direct" else 3
                predicted = ref.wall * (case.n / ref.case.n) ** power
                left = plan.budget - (time.perf_counter() - t0)
                if predicted > left:
                    skipped.append(
                        {
                            "n": case.n,
                            "nu": case.nu,
                            "solver": method,
                            "predicted_s": predicted,
                            "left_s": left,
                        }
                    )
                    log.info(
                        "%s (%s) skipped: predicted %.0f s, %.0f s left of the budget",
                        case.label,
                        method,
                        predicted,
                        left,
                    )
                    continue
        if key != group:
            shared.clear()  # one pattern's solvers in memory at a time
            group = key
        linear = shared.get(eff)
        if linear is None and eff != "auto":
            linear = _new_solver(eff)
            if linear is not None:
                shared[eff] = linear
        r = run(case, method, linear)
        used = r.result.info.get("method")
        if method == "auto" and isinstance(used, str):
            resolved[key] = used
            if linear is None:
                found = _used_solver(r)
                if found is not None:
                    shared[used] = found
        r.model.solver_cache.clear()
        runs.append((role, r))
    suite = Suite(runs, skipped)
    run_families(plan, suite)
    return suite


def _have_skfem() -> bool:
    try:
        import skfem  # noqa: F401
    except ImportError:
        return False
    return True


def run_families(plan: Plan, suite: Suite) -> None:
    """Run the deformable-block and FE-peer cases of the plan into ``suite``.

    Every deformable case builds its own solver in its own model's
    ``solver_cache`` (keyed by method, options and tol): no rigid-block
    factor or AMG hierarchy, whose matrices have another size and pattern, is
    handed to it, and each cache is dropped once the case is measured. The
    FE peer factorises its own matrix.
    """
    t0 = time.perf_counter()
    todo = plan.family_cases()
    if any(f.startswith("fe-") for f, _, _ in todo) and not _have_skfem():
        suite.skipped_families.append({"family": "fe", "reason": "scikit-fem is not installed"})
        log.info("FE peer skipped: scikit-fem is not installed (pip install 'ffdem[validation]')")
        todo = [c for c in todo if not c[0].startswith("fe-")]
    walls: dict[tuple[str, str], tuple[int, float]] = {}  # (family, method): largest n, wall
    for family, n, nu in progress(todo, "families"):
        key = (family, _family_method(family, n))
        if plan.family_budget is not None and key in walls:
            n_ref, wall = walls[key]
            predicted = wall * (n / n_ref) ** (3 if key[1] == "amg" else 6)
            left = plan.family_budget - (time.perf_counter() - t0)
            if predicted > left:
                suite.skipped_families.append(
                    {"family": family, "n": n, "nu": nu, "predicted_s": predicted, "left_s": left}
                )
                log.info("%s %d³ ν=%g skipped: predicted %.0f s, %.0f s left", family, n, nu,
                         predicted, left)  # fmt: skip
                continue
        if family == "deformable":
            r = run(Case(n, nu, "traction", deformable=True), "auto")
            r.model.solver_cache.clear()
            suite.runs.append(("deformable", r))
            wall = r.wall
        else:
            from .fe_peer import run as fe_run

            fr = fe_run(FECase(n=n, nu=nu, element=family[3:]))
            suite.fe.append(fr)
            wall = fr.wall
        if key not in walls or n >= walls[key][0]:
            walls[key] = (n, wall)


#: The deformable family is solved by AMG above this many blocks, directly below: the
#: report names its method, so its rows do not move with ``method="auto"``'s estimate.
DEFORMABLE_AMG_ABOVE = 8000


def _family_method(family: str, n: int) -> str:
    """The linear solver a family's run at n uses: AMG for large deformable models."""
    if family == "deformable" and n**3 > DEFORMABLE_AMG_ABOVE:
        return "amg"
    return "direct"


def write(suite: Suite, plan: Plan, out: Path, wall: float, command: str) -> Path:
    """Figures, ``metrics.json`` and ``report.md`` for the runs; returns the report path.

    Earlier PNGs, ``report.md`` and ``metrics.json`` in ``out`` are removed first,
    so that the directory holds this run's report only. ``wall`` is the time of
    the runs (s); the figures' time is added.
    """
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("*.png"), out / "report.md", out / "metrics.json"]:
        old.unlink(missing_ok=True)
    runs = suite.runs
    records = [_record(role, r) for role, r in runs]
    records += [{"role": "fe", **f.record()} for f in suite.fe]
    mains = [r for role, r in runs if role == "main"]
    trac = [r for r in mains if r.case.bc == "traction"]
    disp = [r for r in mains if r.case.bc == "displacement"]
    order = plan.ladder_solvers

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
    conv = [r for nu in plan.nus for r in ladder_rows(records, nu, order)]
    if len({r["n"] for r in conv}) > 1:
        figs.append(figures.convergence(conv, out))
    if any(r["role"] == "speed" for r in records):
        figs.append(figures.speed(records, out))
    t_fig = time.perf_counter() - t

    env = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "ffdem": ffdem.__version__,
        "blas": next((r.result.info["blas"] for _, r in runs if "blas" in r.result.info), None),
        "command": command,
        "wall_time_runs": wall,
        "wall_time_figures": t_fig,
        "wall_time_total": wall + t_fig,
        "load_average_at_end": list(os.getloadavg()),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    plan_d = _plan_dict(plan)
    rate_d = {
        f"{nu:g}": {
            region: rates(ladder_rows(records, nu, order), region)
            for region in ("errors", "errors_fixed")
        }
        for nu in plan.nus
    }
    payload = {
        "environment": env,
        "plan": plan_d,
        "rates": rate_d,
        "skipped": suite.skipped,
        "cases": records,
    }
    fam = family_rates(records, plan.nus)
    if fam:
        payload["family_rates"] = fam
    eq = equal_error_data(records, plan.nus)
    if eq:
        payload["equal_error"] = eq
    if suite.skipped_families:
        payload["skipped_families"] = suite.skipped_families
    (out / "metrics.json").write_text(json.dumps(payload, indent=1, allow_nan=False))
    path = out / "report.md"
    path.write_text(markdown(records, plan_d, figs, env, suite.skipped, suite.skipped_families))
    return path


def _record(role: str, r: Run) -> dict[str, Any]:
    """The metrics entry of a block run; deformable ones name their family."""
    rec = {"role": role, **r.record()}
    if role == "deformable":
        rec["family"] = "deformable"
    return rec


def _plan_dict(plan: Plan) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in plan.__dict__.items()}


def ladder_arg(text: str) -> str:
    """``--ladder``: comma-separated odd sizes ≥ 3, or 'none' (argparse type: exit 2 on error)."""
    if text.strip().lower() in ("", "none"):
        return text
    for v in text.split(","):
        try:
            n = int(v)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{v.strip()!r} in {text!r} is not a block count; give comma-separated odd "
                "integers such as 7,11,15, or 'none'"
            ) from None
        if n < 3 or n % 2 == 0:
            raise argparse.ArgumentTypeError(f"block counts must be odd and ≥ 3, got {n}")
    return text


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
        type=ladder_arg,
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
        "--budget",
        type=float,
        default=None,
        help="seconds: ladder sizes above --n run only while their predicted time fits "
        "(default: no limit; make validate uses 130)",
    )
    parser.add_argument(
        "--families",
        default=",".join(FAMILIES),
        help="comma-separated families run on the traction ladder beside the rigid blocks, "
        f"or 'none' (default: {','.join(FAMILIES)}; fe needs scikit-fem)",
    )
    parser.add_argument(
        "--fe-elements",
        default="hex1",
        help="comma-separated elements of the FE peer: hex1, tet1 (default: hex1)",
    )
    parser.add_argument(
        "--family-budget",
        type=float,
        default=None,
        help="seconds for the deformable and FE runs: a size runs only while its predicted "
        "time fits (default: no limit)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("validation/report"),
        help="output directory (default: validation/report)",
    )


def _families(text: str) -> tuple[str, ...]:
    """``--families``: names from :data:`FAMILIES`, or 'none'."""
    if text.strip().lower() in ("", "none"):
        return ()
    out = tuple(f.strip() for f in text.split(",") if f.strip())
    for f in out:
        if f not in FAMILIES:
            raise ffdem.InputError(f"unknown family {f!r}; use some of {FAMILIES} or 'none'")
    return out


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
        CANDIDATE_SOLVERS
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
        budget=args.budget,
        families=_families(args.families),
        fe_elements=tuple(e.strip() for e in args.fe_elements.split(",") if e.strip()),
        family_budget=args.family_budget,
    )
    # Fail fast on bad input, before minutes of runs.
    for case, method, _ in plan.cases():
        if case.n % 2 == 0 or case.n < 3:
            raise ffdem.InputError(f"block counts must be odd and ≥ 3, got {case.n}")
        if not -1.0 < case.nu <= 0.5:
            raise ffdem.InputError(f"Poisson's ratio must lie in (-1, 0.5], got {case.nu}")
        if method not in methods():
            raise ffdem.InputError(f"unknown solver {method!r}; use one of {methods()}")
    for family, n, nu in plan.family_cases():
        if family.startswith("fe-"):
            FECase(n=n, nu=nu, element=family[3:]).check()
    t = time.perf_counter()
    suite = run_suite(plan)
    path = write(suite, plan, args.out, time.perf_counter() - t, command)
    log.info("report written to %s in %.1f s", path, time.perf_counter() - t)
    print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ffdem.validation.report", description=__doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    return main_from_args(args, "python -m ffdem.validation.report " + " ".join(argv or []))


if __name__ == "__main__":
    raise SystemExit(main())
