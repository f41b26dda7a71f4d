"""The ψ = 0 push-overs of the hard set by dynamic relaxation: where do they collapse?

Question: the hard set's ψ = 0 push-over rows (the jointed slope, the window
wall) are checked against ``[non-associative LP, associative LP]``. The
non-associative LP is not a bound (docs/limit_analysis.md), so the lower end
of that check may be wrong. Dynamic relaxation (the explicit driver's
integrator, :func:`ffdem.solvers.explicit.relax`, with the same joint law but
none of Newton's code: no frozen normal bounds, no step control, no LP)
measures the collapse load of the same scene along the same load path: the
weight relaxed, then the lateral load ``k g`` raised in relaxed stages to a
common base ``k0``; from that state the load is ramped to each trial ``k``
and held. The trial *stands* when the unbalanced-force ratio falls below
``--tol`` with the monitored displacement settled; it *runs away* when the
monitored block's displacement has grown by ``--runaway`` (m, some 10× the
displacement Newton converges at near collapse), or when its displacement rate
over the last quarter of the hold is no lower than over the first (creep that
does not decay); it is *settling* (stands) when that rate fell below 1/10 of
the first quarter's. A trial above the associative LP (a proven upper bound)
shows what a collapse looks like in this integrator: with Cundall's local
damping α = 0.8 the jointed slope's collapse is a steady creep of some
10⁻⁷ m a step, not an accelerating run.

What it decided (2026-12-25; docs/nonlinear.md, "ψ = 0 push-overs by dynamic
relaxation"): the window wall stands at k = 0.634 and runs away at 0.636, where
Newton's last converged state is 0.635661 (the non-associative LP, 0.602, lies
below loads that stood); the jointed slope stands at 0.475, creeps ever more
slowly at 0.48 (undecided after 100 s simulated) and runs away from 0.4825 on,
inside Newton's frozen-bound bracket [0.4795, 0.4874] and below the
non-associative LP 0.492 (its band 0.491–0.496 too). The hard set's ψ = 0
references of these two scenes became those brackets
(``ffdem.validation.hardset_scenes.SLOPE_PSI0_MEASURED``, ``WALL_PSI0_MEASURED``).

    python -m experiments.psi0_explicit --scene wall --k 0.60 0.62 0.63 0.634 0.636 0.64 0.66 0.70
    python -m experiments.psi0_explicit --scene slope --k 0.47 0.48 0.4825 0.485 0.49 0.52 \
        --hold 250000
    python -m experiments.psi0_explicit --scene slope --k 0.475 0.48 --hold 1000000

Fourth session: the ψ = 0 walls B and C of ``experiments/unseen_scenes.py``
(``--scene wall-b``, ``wall-c``) stand at 0.58 and 0.61 and run away at 0.5825
and 0.615, where Newton stops uncertified at 0.58105 (wall B) and certifies
[0.6102, 0.6202] (wall C, whose non-associative LP, 0.6155, is too high).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.analyses.common import prepare
from ffdem.analyses.dofs import engine_dofs
from ffdem.analyses.explicit import Options, _Relaxation, unbalanced_ratios
from ffdem.solvers.explicit import relax
from ffdem.validation.hardset_scenes import Family, jointed_slope, window_wall

from . import unseen_scenes

SCENES = {
    "slope": lambda: jointed_slope(0.0),
    "wall": lambda: window_wall(0.0),
    # The ψ = 0 walls of experiments/unseen_scenes.py that Newton cannot decide.
    "wall-b": lambda: unseen_scenes.wall_b(0.0),
    "wall-c": lambda: unseen_scenes.wall_c(0.0),
}
#: Base lateral factor reached in relaxed stages before the trials, per scene.
BASE = {"slope": 0.40, "wall": 0.56, "wall-b": 0.52, "wall-c": 0.56}


class Run:
    """One relaxation of a family under ``weight + k lateral``, ``k`` set by the caller."""

    def __init__(self, fam: Family, damping: float) -> None:
        total = fam.model()
        fam.weight(total)
        fam.lateral(total, 1.0)
        dead, live = fam.model(), fam.model()
        fam.weight(dead)
        fam.lateral(live, 1.0)
        self.dead = engine_dofs(prepare(dead)).loads
        self.live = engine_dofs(prepare(live)).loads
        self.setup = prepare(total)
        opts = Options.from_keywords(total, {"damping": damping, "progress": False})
        self.r = _Relaxation(self.setup, opts, 1e-6, 1, time.perf_counter())
        self.monitor = fam.monitor
        # (start step, ramp steps, s at start, s at end) for the weight s_w and the lateral k
        self.w = (0, 1, 0.0, 0.0)
        self.k = (0, 1, 0.0, 0.0)

    @staticmethod
    def _ramp(p: tuple[int, int, float, float], step: int) -> float:
        s0, n, a, b = p
        f = min(max((step - s0 + 1) / n, 0.0), 1.0)
        return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * f))

    def external(self, step: int) -> np.ndarray:
        return self._ramp(self.w, step) * self.dead + self._ramp(self.k, step) * self.live

    def unbalanced(self, q: np.ndarray, step: int) -> np.ndarray:
        F = self.external(step) - self.r.forces.internal(self.r.blocks(q), commit=True)
        return F.reshape(-1, 6)

    def measure(self) -> dict[str, float]:
        """Ratios, monitored displacement and the largest speed of the current state."""
        r, st = self.r, self.r.state
        q = r.blocks(st.dofs)
        ext = self.external(st.step)
        F_int, tau = r.forces.check(q)
        F = ext - F_int
        F[r.constrained] = 0.0
        setup = dataclasses.replace(self.setup, loads=ext)
        local, mean = unbalanced_ratios(setup, F, tau, 1.0, r.forces.elastic_scale(q))
        b, d = self.monitor
        return {
            "step": st.step,
            "u": float(q[b, d]),
            "vmax": float(np.abs(st.velocity[:, :3]).max()),
            "local": local,
            "mean": mean,
        }

    def advance(self, n: int) -> None:
        r = self.r
        relax(r.state, self.unbalanced, r.inv_t, r.inv_r, r.rows_constrained, r.dt,
              r.opts.damping, n, None)  # fmt: skip

    def set_ramp(self, which: str, target: float, n: int) -> None:
        cur = self._ramp(getattr(self, which), self.r.state.step)
        setattr(self, which, (self.r.state.step, n, cur, target))

    def relax_to(self, tol: float, cap: int, chunk: int = 200) -> dict[str, float]:
        """Advance until the mean ratio ≤ tol after the ramps (or ``cap`` steps)."""
        start = self.r.state.step
        while True:
            self.advance(chunk)
            m = self.measure()
            ramped = m["step"] >= self.w[0] + self.w[1] and m["step"] >= self.k[0] + self.k[1]
            if (ramped and m["mean"] <= tol) or m["step"] - start >= cap:
                return m

    def snapshot(self) -> Any:
        st = self.r.state
        return (st.dofs.copy(), st.velocity.copy(), st.step, copy.deepcopy(self.r.forces.history),
                self.w, self.k)  # fmt: skip

    def restore(self, snap: Any) -> None:
        st = self.r.state
        st.dofs[...], st.velocity[...] = snap[0], snap[1]
        st.step = snap[2]
        self.r.forces.history = copy.deepcopy(snap[3])
        self.w, self.k = snap[4], snap[5]


def trial(run: Run, k: float, a: argparse.Namespace, u0: float) -> dict[str, Any]:
    """Ramp from the base to ``k``, hold; stands / runs away / undecided, with its trace."""
    run.set_ramp("k", k, a.ramp)
    trace = []
    t0 = time.perf_counter()
    end = run.r.state.step + a.ramp + a.hold
    verdict = "undecided"
    while run.r.state.step < end:
        run.advance(a.chunk)
        m = run.measure()
        trace.append(m)
        held = m["step"] >= run.k[0] + run.k[1]
        if abs(m["u"] - u0) > a.runaway:
            verdict = "runs away"
            break
        if held and m["mean"] <= a.tol:
            verdict = "stands"
            break
    rates = _rates(trace, run.k[0] + run.k[1])
    if verdict == "undecided" and rates is not None:
        first, last = rates
        if last < SETTLING * first:
            verdict = "stands (settling)"
        elif last >= first:
            verdict = "runs away (creep not decaying)"
    return {"k": k, "verdict": verdict, "rates": rates, "time": time.perf_counter() - t0,
            "trace": trace}  # fmt: skip


#: A held trial whose displacement rate in the last quarter of the hold is below this
#: fraction of that in the first quarter is settling (it stands).
SETTLING = 0.1


def _rates(trace: list[dict[str, Any]], held: int) -> tuple[float, float] | None:
    """Mean monitored displacement rates (m/step) over the first and last quarter of the
    hold, or None when the hold was too short to tell."""
    h = [m for m in trace if m["step"] >= held]
    if len(h) < 8:
        return None
    q = len(h) // 4

    def rate(a: dict[str, Any], b: dict[str, Any]) -> float:
        return abs(b["u"] - a["u"]) / (b["step"] - a["step"])

    return rate(h[0], h[q]), rate(h[-q - 1], h[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--scene", choices=sorted(SCENES), default="slope")
    p.add_argument("--k", type=float, nargs="+", default=[0.47, 0.48, 0.49, 0.50])
    p.add_argument("--base", type=float, default=None, help="common start k0 (default per scene)")
    p.add_argument("--stages", type=int, default=8, help="relaxed stages from 0 to the base")
    p.add_argument("--ramp", type=int, default=4000, help="time steps of a trial's ramp")
    p.add_argument("--hold", type=int, default=60000, help="time steps held after the ramp")
    p.add_argument("--chunk", type=int, default=500, help="steps between measurements")
    p.add_argument("--tol", type=float, default=1e-6, help="mean ratio of a standing trial")
    p.add_argument("--runaway", type=float, default=0.02, help="m of monitored displacement")
    p.add_argument("--damping", type=float, default=0.8)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    fam = SCENES[a.scene]()
    run = Run(fam, a.damping)
    t0 = time.perf_counter()
    run.set_ramp("w", 1.0, a.ramp)
    m = run.relax_to(a.tol, 20 * a.ramp)
    print(f"weight: step {m['step']}, u {m['u']:.3e} m, mean {m['mean']:.1e}, dt {run.r.dt:.2e} s")
    base = BASE[a.scene] if a.base is None else a.base
    for i in range(1, a.stages + 1):
        run.set_ramp("k", base * i / a.stages, a.ramp)
        m = run.relax_to(a.tol, 20 * a.ramp)
        k = base * i / a.stages
        print(f"k = {k:.4f}: step {m['step']}, u {m['u']:.3e} m, mean {m['mean']:.1e}")
    print(f"base reached in {time.perf_counter() - t0:.1f} s")
    snap, u0 = run.snapshot(), m["u"]
    out = []
    for k in a.k:
        run.restore(snap)
        t = trial(run, k, a, u0)
        last = t["trace"][-1]
        r = t["rates"]
        rates = "" if r is None else f" rate {r[0]:.2e} -> {r[1]:.2e} m/step,"
        n = last["step"] - snap[2]
        print(f"k = {k:.4f}: {t['verdict']} after {n} steps ({t['time']:.1f} s):"
              f"{rates} u {last['u']:.3e} m, vmax {last['vmax']:.2e} m/s, mean ratio "
              f"{last['mean']:.1e}", flush=True)  # fmt: skip
        out.append(t)
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"scene": a.scene, "base": base, "dt": run.r.dt,
                                      "trials": out}, indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
