"""Thin semicircular arches: self-weight near the minimum thickness, then lateral collapse.

Physics. A semicircular arch of n voussoirs (centre-line radius R = 1 m, depth
0.5 m, radial joints, no-tension joints with unlimited friction, fixed
abutments; :func:`ffdem.validation.hardcases.arch_scene`) stands under its own
weight when a thrust line fits inside it, i.e. for t/R above a minimum
thickness ratio (about 0.107 for many voussoirs; the lower-bound LP on the same
blocks gives 0.09998 for 8 voussoirs, 0.10708 for 16, 0.10709 for 24 and
0.10744 for 40). Self-weight alone does not change that: the joints have no
strength scale, so a λ-multiple of the weight is carried exactly when the
weight is (the LP load factor is unbounded above the minimum and the problem
infeasible below it). Just above the minimum the incremental problem is an
almost-mechanism (hinges at five joints, a nearly singular tangent) and the
hardest self-weight case for Newton.

After the self-weight, a horizontal body force λ g sways the arch into a
four-hinge mechanism; its collapse multiplier tends to zero as t/R tends to
the minimum (about 0.008 at 1.02 × the minimum). Reference: the LP on the same
blocks (:func:`ffdem.limit_analysis`). The incremental solve ramps
``F_dead + λ s F_live`` with ``s = 1.3 ×`` the LP value, so that the collapse
lies inside the ramp whatever its size (``min_step`` is an absolute bound on
Δλ); its λ is reported in units of the LP's.

Below the minimum the arch must not be reported standing: the self-weight
solve raises :class:`~ffdem.ConvergenceError` with nothing carried.

Run ``python -m ffdem.validation.arches`` (prints a Markdown table;
``--json PATH`` writes the numbers).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import ffdem

from .hardcases import Scene, _twin, arch_min_thickness, arch_scene, limit

#: Voussoir counts of the issue target (8 to 40).
COUNTS = (8, 16, 24, 40)
#: Multiples of the LP minimum thickness at which the arch is solved.
ABOVE = (1.01, 1.02, 1.05)
BELOW = 0.98
#: The live load of the ramp, as a multiple of the LP collapse load factor.
RAMP = 1.3


def self_weight(sc: Scene, **kw: Any) -> dict[str, Any]:
    """Solve the self-weight alone (``ffdem.solve`` defaults and ``kw``)."""
    t0 = time.perf_counter()
    try:
        r = ffdem.solve(sc.live, **kw)
        out: dict[str, Any] = {"stands": True, "load_factor": r.load_factor, "collapse": None}
        out.update(steps=len(r.history), iterations=r.iterations)
    except ffdem.ConvergenceError as exc:
        r = exc.result
        out = {"stands": False, "load_factor": r.load_factor, "collapse": exc.collapse}
        out.update(steps=len(r.history), iterations=r.iterations)
    out["time"] = time.perf_counter() - t0
    return out


def lateral(sc: Scene, la: float, steps: int = 10, **kw: Any) -> dict[str, Any]:
    """Self-weight (dead), then ``F_dead + λ RAMP la F_live``; λ in units of ``la``."""
    t0 = time.perf_counter()
    assert sc.dead is not None
    dead = ffdem.solve(sc.dead, steps=4, **kw)
    total = _twin(sc.live)  # same blocks, laws and supports
    total.add_loads_from(sc.live, RAMP * la)
    total.add_loads_from(sc.dead)
    s = RAMP * la
    try:
        ffdem.solve(total, steps=steps, initial=dead, **kw)
        out: dict[str, Any] = {"load_factor": s, "collapse": None, "bracket": None}
        it = 0
    except ffdem.ConvergenceError as exc:
        r = exc.result
        assert exc.bracket is not None  # the Newton solve always reports one
        lo, hi = exc.bracket
        out = {"load_factor": s * r.load_factor, "collapse": exc.collapse,
               "bracket": (s * lo, s * hi), "steps": len(r.history)}  # fmt: skip
        it = r.iterations
    out["iterations"] = dead.iterations + it
    out["error"] = (out["load_factor"] - la) / la
    out["time"] = time.perf_counter() - t0
    return out


def run(counts: tuple[int, ...] = COUNTS, above: tuple[float, ...] = ABOVE) -> list[dict]:
    """Every count: LP minimum, self-weight above and below it, lateral collapse above."""
    rows = []
    for n in counts:
        tm = arch_min_thickness(n)
        row: dict[str, Any] = {"n": n, "tr_min": tm, "above": [], "below": None}
        for f in above:
            sc, _ = arch_scene(n, f * tm, "lateral")
            la = limit(sc)["load_factor"]
            sw, _ = arch_scene(n, f * tm, "self")
            row["above"].append(
                {
                    "factor": f,
                    "tr": f * tm,
                    "self": self_weight(sw),
                    "la": la,
                    "lateral": lateral(sc, la),
                }  # fmt: skip
            )
        sw, _ = arch_scene(n, BELOW * tm, "self")
        row["below"] = {"factor": BELOW, "tr": BELOW * tm, "self": self_weight(sw)}
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    """The Markdown table of :func:`run` (no timings: they depend on the machine)."""
    head = (
        "| voussoirs | t/R (× LP minimum) | self-weight | iterations | lateral λ, LP "
        "| incremental | error | certified | bracket |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for row in rows:
        for a in row["above"]:
            s, lat = a["self"], a["lateral"]
            br = lat["bracket"]
            lines.append(
                f"| {row['n']} | {a['tr']:.5f} ({a['factor']:g}) "
                f"| {'stands' if s['stands'] else 'fails'} | {s['iterations']} "
                f"| {a['la']:.6f} | {lat['load_factor']:.6f} | {100 * lat['error']:+.3f} % "
                f"| {'yes' if lat['collapse'] else 'no'} "
                f"| {'–' if br is None else f'[{br[0]:.6f}, {br[1]:.6f}]'} |"
            )
        b = row["below"]
        s = b["self"]
        verdict = "stands" if s["stands"] else f"fails (collapse = {s['collapse']})"
        lines.append(
            f"| {row['n']} | {b['tr']:.5f} ({b['factor']:g}) | {verdict} | {s['iterations']} "
            "| – | – | – | – | – |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--counts", type=int, nargs="+", default=list(COUNTS))
    p.add_argument("--json", help="write the numbers to this path")
    args = p.parse_args(argv)
    rows = run(tuple(args.counts))
    print(table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    stands = all(a["self"]["stands"] for r in rows for a in r["above"])
    return 0 if stands and not any(r["below"]["self"]["stands"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
