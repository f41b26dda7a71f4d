"""Implicit against explicit: time to reach a displacement error, measured in one run.

Physics
-------
The seed paper relaxes ``M q̈ + C q̇ = F_ext − F_int(q)`` explicitly to rest;
ffdem solves the same static equilibrium ``K q = F`` implicitly (CHOLMOD, or
AMG-preconditioned CG). Both answer the same question, so the fair comparison
is the wall time each needs to get the block displacements within a relative
error ε of the exact static answer,

    e = ‖u − u_ref‖₂ / ‖u_ref‖₂       (all block translations, rigid motion removed),

with ``u_ref`` the direct solution (exact up to rounding; its relative
residual is printed). The explicit error is sampled during the run (the
sampling time is excluded) until it is ten times below the smallest level;
its time to ε is the time from which the sampled error stays ≤ ε. That is an
oracle stop: a real run that stops on the unbalanced-force ratio cannot know
when it is there. AMG is
run at several CG tolerances and its time to ε is the fastest run that
reached ε. Direct reaches every ε at its one solve time.

Scenes
------
- ``seed``: the Boussinesq cube of ``validation.boussinesq`` (ν = 0.3,
  floating, n³ blocks; 35³ is the paper's size, behind ``--seed``).
- ``cantilever``: a slender beam of L/h = ``--length`` blocks with a 2 × 2
  cross-section, fixed at one end, loaded by its own weight. It bends, so its
  lowest frequency falls as (h/L)² and dynamic relaxation needs a number of
  steps that grows as (L/h)² (docs/theory.md §12.5), while a direct solve of a few
  hundred blocks costs milliseconds.

Both explicit variants run: physical masses (ρ = 2500 kg/m³, full inertia
tensors) and density scaling (the same critical step for every DOF). Every
solver works on a fresh ``Model`` of a block system whose sparsity pattern
was built by a warm-up solve, so no method pays for it and none reuses
another's factor or hierarchy.

Run ``python -m ffdem.validation.implicit_vs_explicit`` (about 2 minutes on a
2-core machine); ``--seed`` adds the 35³ scene (many minutes). The table goes
to stdout, ``out/implicit_vs_explicit/{results.json, time_to_error.png}``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses import remove_mean_rigid_motion
from ffdem.validation.boussinesq import Case, build_model
from ffdem.validation.hardcases import _twin

log = logging.getLogger("ffdem.validation.implicit_vs_explicit")

LEVELS = (1e-2, 1e-4, 1e-6)
#: Fraction of the samples at the end of a capped explicit run that must lie below ε.
TAIL = 0.2
AMG_TOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)


class _Reached(Exception):
    """Raised by the sampling callback once the explicit run is below the last level."""


def cantilever(length: int, h: float = 1.0) -> ffdem.Model:
    """A 2 × 2 × ``length`` block beam along x, fixed at x = 0, under gravity."""
    system = ffdem.box_grid((length, 2, 2), h)
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(3e10, 0.2, h))
    model.fix(system.centroids[:, 0] < h)
    model.add_gravity(2500.0)
    return model


def fresh(model: ffdem.Model) -> ffdem.Model:
    """A copy of the model's laws, supports and loads on the same block system."""
    m = _twin(model)
    m.add_loads_from(model)
    return m


def rel_error(system: ffdem.BlockSystem, dofs: np.ndarray, u_ref: np.ndarray, floating: bool):
    q = remove_mean_rigid_motion(system, dofs) if floating else dofs
    return float(np.linalg.norm(q[:, :3] - u_ref) / np.linalg.norm(u_ref))


def run_explicit(
    model: ffdem.Model, u_ref: np.ndarray, floating: bool, scaled: bool, max_steps: int, every: int
) -> dict[str, Any]:
    """Explicit run sampled at every ratio check, until e ≤ min(LEVELS)/10 or max_steps."""
    samples: list[tuple[int, float, float, float]] = []
    system = model.system

    def sample(d: dict[str, Any]) -> None:
        e = rel_error(system, d["dofs"], u_ref, floating)
        samples.append((d["step"], d["time"], e, d["ratio_local"]))
        if e <= min(LEVELS) / 10:
            raise _Reached

    m = fresh(model)
    capped = False
    try:
        ffdem.solve(
            m,
            method="explicit",
            tol=1e-15,
            ratio="mean",
            density_scaling=scaled,
            callback=sample,
            check_every=every,
            max_steps=max_steps,
            progress=False,
        )
    except _Reached:
        pass
    except ffdem.ConvergenceError:
        capped = True
    return {
        "steps": [s[0] for s in samples],
        "time": [s[1] for s in samples],
        "error": [s[2] for s in samples],
        "ratio_local": [s[3] for s in samples],
        "capped": capped,
    }


def time_to(times: list[float], errors: list[float], eps: float) -> float | None:
    """Time from which the error stays ≤ eps up to the end of the run, or None.

    A damped run's error oscillates; a first dip below eps would flatter it.
    """
    above = [i for i, e in enumerate(errors) if e > eps]
    i = above[-1] + 1 if above else 0
    return times[i] if i < len(times) else None


VARIANTS = {"physical": ("explicit", False), "scaled": ("explicit_scaled", True)}


def run_scene(
    name: str,
    model: ffdem.Model,
    max_steps: int,
    every: int,
    use_amg: bool,
    variants: tuple[str, ...] = tuple(VARIANTS),
) -> dict[str, Any]:
    system = model.system
    floating = not model.constrained.any()
    ffdem.solve(fresh(model), method="direct")  # warm-up: builds the cached pattern
    t = time.perf_counter()
    ref = ffdem.solve(fresh(model), method="direct")
    t_direct = time.perf_counter() - t
    u_ref = ref.displacement
    out: dict[str, Any] = {
        "scene": name,
        "blocks": system.n_blocks,
        "dofs": system.n_dofs,
        "direct": {"time": t_direct, "residual": ref.info.get("residual")},
    }
    log.info("%s: %d blocks, direct %.3f s", name, system.n_blocks, t_direct)
    if use_amg:
        ffdem.solve(fresh(model), method="amg")  # warm-up: first-call costs of pyamg
        amg = []
        for tol in AMG_TOLS:
            t = time.perf_counter()
            r = ffdem.solve(fresh(model), method="amg", tol=tol)
            dt = time.perf_counter() - t
            amg.append({"tol": tol, "time": dt, "error": rel_error(system, r.dofs, u_ref, False)})
        out["amg"] = amg
    for key, scaled in (VARIANTS[v] for v in variants):
        t = time.perf_counter()
        out[key] = run_explicit(model, u_ref, floating, scaled, max_steps, every)
        log.info(
            "%s %s: %d steps sampled, %.1f s wall",
            name,
            key,
            out[key]["steps"][-1],
            time.perf_counter() - t,
        )
    out["levels"] = levels(out)
    return out


def levels(res: dict[str, Any]) -> dict[str, dict[str, float | None]]:
    """Time to each error level of every method in a scene's results.

    A capped explicit run must have stayed below ε over its last :data:`TAIL` of
    samples for ε to count as reached: its error oscillates, and a dip at the cap is
    not a settled answer.
    """
    out: dict[str, dict[str, float | None]] = {}
    for eps in LEVELS:
        row: dict[str, float | None] = {"direct": res["direct"]["time"]}
        if "amg" in res:
            hits = [a["time"] for a in res["amg"] if a["error"] <= eps]
            row["amg"] = min(hits) if hits else None
        for key in ("explicit", "explicit_scaled"):
            if key not in res:
                continue
            run = res[key]
            tail = run["error"][-max(1, int(TAIL * len(run["error"]))) :]
            settled = not run["capped"] or max(tail) <= eps
            row[key] = time_to(run["time"], run["error"], eps) if settled else None
        out[f"{eps:g}"] = row
    return out


def _fmt(t: float | None, capped_at: float | None = None) -> str:
    if t is None:
        return f"> {capped_at:.3g}" if capped_at is not None else "—"
    return f"{t:.3g}"


def table(results: list[dict[str, Any]]) -> str:
    """Markdown table: times to each error level and the explicit/implicit ratios."""
    lines = [
        "| scene | blocks | error | direct (s) | AMG (s) | explicit (s) | explicit, "
        "density-scaled (s) | best explicit / direct | best explicit / AMG |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        for eps, row in res["levels"].items():
            keys = [k for k in ("explicit", "explicit_scaled") if k in res]
            ex_cap = {k: res[k]["time"][-1] for k in keys}
            explicit = [row[k] for k in keys if row[k] is not None]
            best = min(explicit) if explicit else min(ex_cap.values())
            bound = "" if explicit else "> "

            def ratio(implicit: float | None, best: float = best, bound: str = bound) -> str:
                return "—" if implicit is None else f"{bound}{best / implicit:.3g}"

            lines.append(
                f"| {res['scene']} | {res['blocks']} | {eps} | {_fmt(row['direct'])} | "
                f"{_fmt(row.get('amg'))} | {_fmt(row.get('explicit'), ex_cap.get('explicit'))} | "
                f"{_fmt(row.get('explicit_scaled'), ex_cap.get('explicit_scaled'))} | "
                f"{ratio(row['direct'])} | {ratio(row.get('amg'))} |"
            )
    return "\n".join(lines)


def figure(results: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.2), squeeze=False)
    for ax, res in zip(axes[0], results, strict=True):
        for key, label in (("explicit", "explicit"), ("explicit_scaled", "explicit, scaled")):
            if key not in res:
                continue
            e = np.maximum(res[key]["error"], 1e-17)
            ax.loglog(np.maximum(res[key]["time"], 1e-4), e, label=label)
        if "amg" in res:
            ax.loglog(
                [a["time"] for a in res["amg"]],
                [max(a["error"], 1e-17) for a in res["amg"]],
                "s-",
                label="AMG (tol 1e-2 … 1e-10)",
            )
        ax.axvline(res["direct"]["time"], color="k", ls="--", label="direct (reference)")
        for eps in LEVELS:
            ax.axhline(eps, color="0.8", lw=0.8)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("relative displacement error")
        ax.set_title(f"{res['scene']} ({res['blocks']} blocks)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=11, help="blocks per side of the seed scene")
    parser.add_argument("--seed", action="store_true", help="add the paper's 35³ seed scene")
    parser.add_argument("--length", type=int, default=32, help="cantilever length in blocks")
    parser.add_argument("--max-steps", type=int, default=100_000, help="explicit step cap")
    parser.add_argument("--every", type=int, default=20, help="explicit steps between samples")
    parser.add_argument("--no-amg", action="store_true", help="skip method='amg'")
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=sorted(VARIANTS),
        default=sorted(VARIANTS),
        help="explicit variants: physical masses, density scaling",
    )
    parser.add_argument("--out", type=Path, default=Path("out/implicit_vs_explicit"))
    parser.add_argument(
        "--table-from", type=Path, help="reprint the table of a results.json and exit"
    )
    args = parser.parse_args(argv)
    if args.table_from is not None:
        saved = json.loads(args.table_from.read_text())
        for res in saved:
            res["levels"] = levels(res)
        print(table(saved))
        return 0
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    log.setLevel(logging.INFO)
    use_amg = not args.no_amg
    scenes: list[tuple[str, Callable[[], ffdem.Model]]] = [
        (f"seed {args.n}³", lambda: build_model(Case(n=args.n))),
        (f"cantilever L/h={args.length}", lambda: cantilever(args.length)),
    ]
    if args.seed and args.n != 35:
        scenes.insert(1, ("seed 35³", lambda: build_model(Case(n=35))))
    results = [
        run_scene(name, make(), args.max_steps, args.every, use_amg, tuple(args.variants))
        for name, make in scenes
    ]
    text = table(results)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    figure(results, args.out / "time_to_error.png")
    print(f"wrote {args.out / 'results.json'} and {args.out / 'time_to_error.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
