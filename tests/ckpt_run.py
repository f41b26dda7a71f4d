"""Subprocess of tests/analyses/test_checkpoint.py: a path-dependent Newton run that checkpoints.

``python ckpt_run.py OUT.npy CHECKPOINT [RESUME]`` solves :func:`layer` with
``checkpoint=CHECKPOINT`` (and ``resume=RESUME``) and saves the final DOFs and
the λ of every step to OUT.npy / OUT.lam.npy. Each step sleeps a little in
the callback so that the parent can kill it mid-run.
"""

from __future__ import annotations

import sys
import time

import numpy as np

import ffdem

STEPS = 12


def layer() -> ffdem.Model:
    """Mohr–Coulomb blocks sheared on their base: slip history makes the path matter."""
    s = ffdem.box_grid((3, 2, 2), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=1e9, friction_angle=30, cohesion=2e4, tensile_strength=1e6)
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (5e4, 1e4, -1e5))
    return m


def run(checkpoint=None, resume=None, pause: float = 0.0) -> ffdem.Result:
    def slow(*_: object) -> None:
        time.sleep(pause)

    return ffdem.solve(layer(), steps=STEPS, tangent="full", checkpoint=checkpoint,
                       resume=resume, callback=slow)  # fmt: skip


if __name__ == "__main__":
    out, ck = sys.argv[1], sys.argv[2]
    resume = sys.argv[3] if len(sys.argv) > 3 else None
    r = run(ck, resume, pause=0.0 if resume else 0.15)
    np.save(out, r.dofs)
    np.save(out + ".lam.npy", np.array([h["load_factor"] for h in r.history]))
