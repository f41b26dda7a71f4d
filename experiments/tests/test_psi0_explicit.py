"""The ψ = 0 push-overs by dynamic relaxation (experiments/psi0_explicit.py) at a tiny size.

Why: docs/nonlinear.md and the hard set's ψ = 0 references quote its brackets, so
the command must keep working, and its verdicts must follow the displacement
history: the window wall (ψ = 0) at half its measured collapse load relaxes to
equilibrium, and above the associative LP (0.689, a proven upper bound for every
ψ ≤ φ) it must run away.
"""

from __future__ import annotations

import json

from experiments import psi0_explicit


def test_window_wall_stands_low_and_runs_away_above_the_associative_lp(tmp_path) -> None:
    out = tmp_path / "wall.json"
    args = ["--scene", "wall", "--base", "0.3", "--stages", "1", "--ramp", "500"]
    args += ["--hold", "8000", "--k", "0.32", "0.8", "--json", str(out)]
    assert psi0_explicit.main(args) == 0
    trials = json.loads(out.read_text())["trials"]
    assert [t["k"] for t in trials] == [0.32, 0.8]
    assert trials[0]["verdict"] == "stands"
    assert trials[1]["verdict"].startswith("runs away")
