"""Joint water in every driver: closed forms of uplift, thrust, buoyancy and staging.

Why: the water is a dead load on the blocks and the springs carry the effective
traction, so each driver must give the effective normal force of Terzaghi
(N' = N − U) and the collapse loads of the textbook cases: a block on an incline
with uplift, a gravity dam under a full reservoir (thrust γ h²/2, uplift γ h B/2),
and Hoek–Bray's plane failure with a water-filled tension crack. The lower-bound
program is exact (1e-6); Newton and dynamic relaxation are held to the issue's
1e-3. The cases and their closed forms are in ffdem/validation/water.py.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.validation import water as vw

GW = 9810.0


@pytest.mark.parametrize(
    "case",
    [vw.incline(), vw.incline(c=2e3, uplift=0.4), vw.dam(), vw.dam(vw.Dam(reservoir=8.0, c=1e5)),
     vw.hoek_bray()],
    ids=["incline", "incline-cohesion", "dam-full", "dam-partial-cohesion", "hoek-bray"],
)  # fmt: skip
def test_limit_analysis_holds_the_water_as_dead_load(case) -> None:
    """λ of the live force with gravity and water held: the closed form to 1e-6."""
    r = vw.run_limit(case)
    assert abs(r["error"]) < 1e-6


def test_water_on_the_live_model_is_still_dead() -> None:
    """The same λ whether the water is set on the live model or on the dead one: λ
    scales only the loads that are not water."""
    case = vw.incline()
    live = case.live()
    live.set_water(pressure=case.closed["U"] / 2.0, contacts=[0])
    dead = case.dead()
    dead.set_water(pressure=0.0)  # gravity only: the water travels with the live model
    assert dead.water is None
    r = ffdem.limit_analysis(live, dead)
    assert r.load_factor == pytest.approx(case.exact, rel=1e-6)


def test_water_alone_is_no_live_load() -> None:
    """A model whose only load is its water has nothing for λ to scale: named."""
    m = vw.incline().live()
    m.clear_loads()
    m.set_water(pressure=1e3, contacts=[0])
    with pytest.raises(ffdem.InputError, match="water"):
        ffdem.limit_analysis(m)


def test_hoek_bray_factor_of_safety() -> None:
    """With tan φ and c divided by the closed-form F, the slope is at the limit: the live
    load factor is 0 (λ P / W below 1e-8)."""
    out = vw.hoek_bray_factor()
    assert out["F"] > 1.0 and abs(out["margin"]) < 1e-8


@pytest.mark.parametrize(
    "case",
    [vw.incline(c=2e3, uplift=0.4), vw.dam(), vw.hoek_bray(), vw.dam(deformable=True)],
    ids=["incline", "dam", "hoek-bray", "dam-deformable"],
)
def test_newton_staged_collapse_and_effective_normal_force(case) -> None:
    """Dead loads and water first, then the live force to collapse (initial=): the
    effective normal force is N − U to 1e-9 and the collapse λ the closed form to 1e-3."""
    r = vw.run_newton(case)
    assert r["collapse"] and abs(r["error"]) < vw.TOL
    assert abs(r["normal_error"]) < 1e-9


def test_explicit_settles_below_and_slides_above() -> None:
    """Dynamic relaxation: equilibrium at (1 − 1e-3) λ with N' = W cos α − U (1e-6),
    none at (1 + 1e-3) λ."""
    r = vw.run_explicit(vw.incline(c=2e3, uplift=0.4))
    assert r["below_converged"] and not r["above_converged"]
    assert abs(r["normal_error"]) < 1e-6


def test_filling_the_reservoir_stage_by_stage() -> None:
    """set_water(level=h2) after a solve at h1, then solve(initial=): the ramp from the
    earlier loads collapses at the closed-form λ* (1e-3)."""
    r = vw.filling()
    assert r["status"] == "ConvergenceError" and abs(r["error"]) < vw.TOL


def _stack(law: ffdem.JointLaw) -> ffdem.Model:
    m = ffdem.Model(ffdem.box_grid((1, 1, 3), 1.0), law)
    m.fix([0])
    m.add_gravity(2500.0)
    return m


def test_linear_solve_carries_the_effective_stress() -> None:
    """A stack of cubes under a table at z = 2.5: each joint's springs carry the weight
    above less its buoyancy (σ'_n = σ_n + p), and the total stress is the weight above."""
    m = _stack(ffdem.Elastic(1e9, 1e9))
    m.set_water(level=2.5)
    r = ffdem.solve(m)
    W = 2500.0 * 9.81
    buoy = GW * np.array([1.5, 0.5])  # wet volume above each joint
    assert r.contact_normal_stress == pytest.approx(-(np.array([2, 1]) * W - buoy), rel=1e-9)
    p = GW * np.array([1.5, 0.5])  # the pressure at each joint
    total = r.contact_normal_stress - p
    assert total == pytest.approx(-np.array([2, 1]) * W, rel=1e-9)


def test_raising_the_table_as_a_stage_matches_a_direct_solve() -> None:
    """Joints that stay elastic: the path does not matter, so the table raised in a stage
    (initial=) ends where the model solved at the final table from zero ends."""
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=40.0, cohesion=1e5)
    m = _stack(law)
    m.add_force([2], (2e3, 0.0, 0.0))
    m.set_water(level=1.2)
    r1 = ffdem.solve(m, steps=2)
    m.set_water(level=2.8)
    r2 = ffdem.solve(m, steps=2, initial=r1)
    direct = ffdem.solve(m, steps=2)
    assert r2.displacement == pytest.approx(direct.displacement, rel=1e-7, abs=1e-15)
    assert r2.contact_normal_stress == pytest.approx(direct.contact_normal_stress, rel=1e-8)


def test_submerged_deformable_block_is_compressed_by_the_pressure() -> None:
    """A constant-strain block held by its rigid DOFs under water: its stress is
    −p(x_c) I (the divergence theorem on the water's dyads), to 1e-10."""
    s = ffdem.cut_blocks(((0, 0, 0), (2, 1.5, 1)), [])
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.set_deformable(E=3e10, nu=0.25)
    m.fix([0])
    m.set_water(level=5.0)
    r = ffdem.solve(m)
    pc = GW * (5.0 - s.centroids[0, 2])
    assert np.abs(r.stress[0] + pc * np.eye(3)).max() < 1e-10 * pc
