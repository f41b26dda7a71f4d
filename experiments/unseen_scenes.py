"""Collapse searches on scenes that no rule of the Newton solve was tuned on.

Question: do the collapse-search rules (the early ends of failed steps, the end
of a non-associative search at its first undecided step, docs/nonlinear.md
"Bounded effort in failed steps") hold on scenes that none of them was measured
on? Each family here differs from the hard set's in its geometry, joint sets or
friction; each is solved as the hard set solves its own
(:func:`ffdem.validation.hardset.run_case`: from zero at ½ k_c, staged, a
push-over to 1.25 k_c, and a collapse on a step end), with the same pass rules:
a ψ = φ collapse bracket must hold the associative LP within 1e-3; a ψ = 0
bracket must lie inside [non-associative LP, associative LP] within 1e-3 (the
non-associative LP is no bound, docs/limit_analysis.md, so a ψ = 0 row that
fails only its lower end is flagged, not proof of an error; its upper end
must lie below the associative LP, a proven bound, in any case). For the two
ψ = 0 walls that Newton could not decide that way, the collapse was measured
by dynamic relaxation (``python -m experiments.psi0_explicit --scene wall-b``
and ``wall-c``) and Newton's bracket must overlap it, as in the hard set.

Families: a 12 m jointed slope cut by sets dipping 65° and 12° (φ = 42°); an
8-course wall of 0.3 m bricks with an off-grid window (φ = 32°), and the same
with a wider window over which one lintel brick rests on nothing; a 10-course
wall with two windows (φ = 35°); a 16-voussoir arch at t/R = 0.16 (φ = 30°,
a hinge mechanism, ψ = φ and 0); deformable variants of the slope, the
two-window wall and the arch.

    python -m experiments.unseen_scenes [--only TEXT] [--out DIR]

What it decided is in docs/nonlinear.md ("Bounded effort in failed steps").
"""

from __future__ import annotations

import argparse
import json
from functools import cache
from pathlib import Path

import numpy as np

import ffdem
from ffdem.masonry import arch
from ffdem.masonry import wall as masonry_wall
from ffdem.validation import hardset as hs
from ffdem.validation.hardset_scenes import Family, _body, _lateral, wall_family, window_wall
from ffdem.validation.scenes import RHO, G, _mc, section_prism


@cache
def slope_b(psi: float, deformable: bool = False) -> Family:
    """A 12 m × 2 m prism, face at about 35°, cut by sets dipping 65°, 12° and 90°.

    The blocks within 1 m of the base and of the back face are fixed (the rock
    behind and below). Without the back boundary the wedges on the 65° set slid
    out of the free back face under their weight, and the LP of the push-over
    gave a positive λ for a lateral load that held them in (now an error,
    docs/limit_analysis.md).
    """
    verts, faces = section_prism([(0, 0), (12, 0), (12, 4), (5, 9), (0, 9)], 2.0)
    sets = [ffdem.JointSet(65, 270, 2.2), ffdem.JointSet(12, 90, 1.3), ffdem.JointSet(90, 0, 1.5)]
    s = ffdem.cut_blocks((verts, faces), sets)
    x = s.centroids
    law = ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=42.0, dilation_angle=psi)
    return Family(
        f"slope B ({s.n_blocks} blocks)",
        s,
        law,
        np.flatnonzero((x[:, 2] < 1.0) | (x[:, 0] < 1.0)),  # base and back boundary
        _body(RHO, (0.0, 0.0, -G)),
        _lateral(RHO),
        (int(np.argmax(x[:, 0] + x[:, 2])), 0),
        deformable=deformable,
        psi_zero=psi == 0.0,
    )


#: Collapse brackets (k stood, k ran away) of the ψ = 0 walls measured by dynamic
#: relaxation (``python -m experiments.psi0_explicit --scene wall-b`` / ``wall-c``):
#: their non-associative LP is no bound, so these are the rows' references.
WALL_B_PSI0_MEASURED = (0.58, 0.5825)
WALL_C_PSI0_MEASURED = (0.61, 0.615)


def _wall(
    name: str, s: ffdem.BlockSystem, phi: float, psi: float, deformable: bool = False,
    measured: tuple[float, float] | None = None,
) -> Family:  # fmt: skip
    measured = measured if psi == 0.0 and not deformable else None
    return wall_family(f"{name} ({s.n_blocks} blocks)", s, _mc(phi, psi=psi), deformable,
                       measured)  # fmt: skip


@cache
def wall_b(psi: float) -> Family:
    """8 courses of five 0.3 × 0.15 × 0.1 m bricks, a window at x 0.5–0.8, z 0.2–0.6."""
    s = masonry_wall(8, 5, (0.3, 0.15, 0.1), bond="running", openings=[(0.5, 0.2, 0.8, 0.6)])
    return _wall("wall B", s, 32.0, psi, measured=WALL_B_PSI0_MEASURED)


@cache
def wall_d(psi: float) -> Family:
    """Wall B with a 0.4 m window at x 0.55–0.95: one lintel brick (x 0.6–0.9) rests
    on nothing, held by its head joints' shear alone (with ψ = 0, by no normal force)."""
    s = masonry_wall(8, 5, (0.3, 0.15, 0.1), bond="running", openings=[(0.55, 0.2, 0.95, 0.6)])
    return _wall("wall D", s, 32.0, psi)


@cache
def wall_c(psi: float, deformable: bool = False) -> Family:
    """10 courses of six 0.4 × 0.2 × 0.1 m bricks, two 0.3 × 0.4 m windows."""
    wins = [(0.45, 0.3, 0.75, 0.7), (1.55, 0.3, 1.85, 0.7)]
    s = masonry_wall(10, 6, (0.4, 0.2, 0.1), bond="running", openings=wins)
    return _wall("wall C", s, 35.0, psi, deformable, WALL_C_PSI0_MEASURED)


@cache
def arch_e(psi: float, deformable: bool = False) -> Family:
    """A 16-voussoir arch (R = 1 m, depth 0.5 m) at t/R = 0.16, φ = 30°: a hinge mechanism."""
    s = arch(16, 1.0, 0.16, 0.5, abutment_height=0.2)
    vous = s.cell_sets["voussoirs"]
    rho = np.zeros(s.n_blocks)
    rho[vous] = RHO
    return Family(
        f"arch E ({s.n_blocks} blocks)",
        s,
        _mc(30.0, psi=psi),
        s.cell_sets["abutments"],
        _body(rho, (0.0, 0.0, -G)),
        _lateral(rho),
        (int(vous[len(vous) // 2]), 0),
        deformable=deformable,
        psi_zero=psi == 0.0,
    )


def cases() -> list[hs.Case]:
    out = []
    for label, fam in (("slope B", slope_b), ("wall B", wall_b), ("wall C", wall_c)):
        phi = {"slope B": 42.0, "wall B": 32.0, "wall C": 35.0}[label]
        assoc, zero = (lambda f=fam, p=phi: f(p)), (lambda f=fam: f(0.0))
        out += [
            hs.Case(f"{label}, k = ½ k_c, from zero", assoc, "zero"),
            hs.Case(f"{label}, k = ½ k_c, staged", assoc, "staged"),
            hs.Case(f"{label}, push-over, ψ = φ", assoc, "pushover"),
            hs.Case(f"{label}, collapse on a step end", assoc, "step-end"),
            hs.Case(f"{label}, ψ = 0, k = ½ k_c, from zero", zero, "zero"),
            hs.Case(f"{label}, push-over, ψ = 0", zero, "pushover"),
        ]
    out += [
        hs.Case("arch E, k = ½ k_c, from zero", lambda: arch_e(30.0), "zero"),
        hs.Case("arch E, push-over, ψ = φ", lambda: arch_e(30.0), "pushover"),
        hs.Case("arch E, push-over, ψ = 0", lambda: arch_e(0.0), "pushover"),
        hs.Case("arch E, collapse on a step end, ψ = 0", lambda: arch_e(0.0), "step-end"),
        hs.Case("arch E, deformable, push-over", lambda: arch_e(30.0, True), "pushover"),
        hs.Case("slope B, deformable, push-over", lambda: slope_b(42.0, True), "pushover"),
        hs.Case("wall C, deformable, push-over", lambda: wall_c(35.0, True), "pushover"),
        # The hard set's ψ = 0 window wall with deformable blocks: its undecided stop is
        # relaxed with density-scaled masses (ffdem/analyses/dynamic_check.py).
        hs.Case(
            "window wall, deformable, push-over, ψ = 0", lambda: window_wall(0.0, True), "pushover"
        ),  # fmt: skip
        hs.Case("wall D, push-over, ψ = φ", lambda: wall_d(32.0), "pushover"),
        hs.Case(
            "wall D, ψ = 0, weight from zero", lambda: wall_d(0.0), "zero", 0.0, expect="collapse"
        ),  # fmt: skip
    ]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--only", help="run only the cases whose name contains this text")
    p.add_argument("--out", type=Path, help="write the rows as JSON here")
    a = p.parse_args(argv)
    rows = []
    for case in cases():
        if a.only and a.only not in case.name:
            continue
        r = hs.run_case(case, timeout=600.0)
        inc = r["incremental"]
        rows.append(r)
        share = (
            inc["failed_step_time"] / inc["solve_time"]
            if inc.get("solve_time") and inc.get("failed_step_time") is not None
            else 0.0
        )
        print(
            f"{case.name}: {'PASS' if r['ok'] else 'FAIL'}; "
            f"LP {r['lp_associative']['load_factor']:.6g}"
            f" / non-assoc. {r['lp_non_associative']['load_factor']:.6g}; {inc['status']}, "
            f"bracket {inc.get('bracket')}, certified {r['certified']}, {inc['time']:.2f} s, "
            f"failed share {share:.0%}",
            flush=True,
        )
        for v in [inc.get("dynamic_check"), *inc.get("dynamic_resumes", [])]:
            if v is not None:  # the relaxation of an undecided stop (dynamic_check.py)
                print(f"    dynamic relaxation at λ = {v['load_factor']:.6g}: {v['verdict']} "
                      f"after {v['steps']} time steps ({v['time']:.1f} s)", flush=True)  # fmt: skip
        if not r["ok"]:
            print("   ", inc["message"][:400], flush=True)
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "unseen.json").write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
