"""Hinges, arches and certified collapse of rigid-block scenes at default settings.

Why these must hold (docs/nonlinear.md, docs/theory.md §2 and §9):

- A rigid block of width b and height h on a no-tension (or frictional, zero
  tension) base topples at λ = b/h under a lateral body force λ g: the
  resultant of the base traction must be able to reach the base's edge. The
  default vertex-inclusive face rule allows it; interior Gauss points cannot
  (λ = b/(√3 h)), which the tests also show, so they can fail.
- A stack of blocks topples as one about the base edge at λ = b/H.
- A semicircular arch of 16 voussoirs with t/R = 0.15 carries its self-weight and
  collapses under a lateral body force at λ ≈ 0.150 (rigid-block limit analysis,
  the lower-bound linear program with contact-vertex forces, reported in the
  issue that introduced these tests).
- The collapse load factor is a property of the model, not of the solver: it must
  agree between linear backends and tolerances to 1e-3, and one scene must raise
  one exception type.
- A stack-bond dry wall (4 × 5 blocks, φ = ψ = 35°, no tension or cohesion) and a
  2 × 2 × 2 tower with frictional cross joints at σ_n ≈ 0 collapse at the
  rigid-block limit-analysis load factor; the references below were computed
  by ``ffdem.limit_analysis`` (lower-bound LP with contact-vertex forces) on
  the same blocks: wall in-plane 0.546959, out-of-plane 0.24 (= t/H), cross
  joints 0.581522, the arch 0.149969 (0.162614 with 8 voussoirs, 0.144609 with 40).
- A block sliding on a φ = 20° base under a lateral body force slides at
  λ = tan 20° = 0.36397, with ψ = φ (certified) and ψ = 0 (not certifiable).

Run ``python tests/analyses/test_hinges.py`` to print the table of docs/nonlinear.md.
"""

from __future__ import annotations

from typing import Any

import meshio
import numpy as np
import pytest

import ffdem

G = 9.81


def _staged(
    system: ffdem.BlockSystem,
    law: Any,
    rho: np.ndarray,
    fixed: list[int],
    g: tuple[float, float, float] = (G, 0.0, 0.0),
    **kw: Any,
) -> ffdem.ConvergenceError:
    """Self-weight first, then a lateral body force λ g on top; the collapse it raises.

    Newton's own search and certificate (``collapse_bound="none"`` unless given):
    these tests compare it with limit-analysis references, which the default
    would use to stop the search (tests/analyses/test_collapse_bound.py).
    """
    kw.setdefault("collapse_bound", "none")
    dead = ffdem.Model(system, law)
    dead.fix(fixed)
    dead.add_gravity(rho)
    settled = ffdem.solve(dead, **kw)
    live = ffdem.Model(system, law)
    live.fix(fixed)
    live.add_gravity(rho, g=(g[0], g[1], g[2] - G))  # dead + live: F(λ) = F0 + λ (F − F0)
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(live, steps=10, initial=settled, **kw)
    return err.value


def _column(n: int, rule: str = "lobatto") -> ffdem.BlockSystem:
    """n blocks of 1 m × 1 m × (3/n) m stacked on a fixed base block: b/H = 1/3."""
    return ffdem.box_grid((1, 1, n + 1), (1.0, 1.0, 3.0 / n), face_rule=rule)


def _topple(n: int = 1, rule: str = "lobatto", **kw: Any) -> ffdem.ConvergenceError:
    rho = np.r_[0.0, np.full(n, 2000.0)]
    return _staged(_column(n, rule), ffdem.NoTension(kn=1e9, ks=1e9), rho, [0], **kw)


def arch_blocks(n: int = 16, t_over_r: float = 0.15, radius: float = 1.0) -> ffdem.BlockSystem:
    """A semicircular arch of n hexahedral voussoirs on two abutment blocks (the last two).

    Test helper only: the voussoir joints are radial planes, 0.5 m deep.
    """
    ri, ro = radius * (1 - t_over_r / 2), radius * (1 + t_over_r / 2)
    th = np.linspace(0.0, np.pi, n + 1)
    pts = [[r * np.cos(a), y, r * np.sin(a)] for a in th for r in (ri, ro) for y in (0.0, 0.5)]

    def v(k: int, r: int, y: int) -> int:
        return 4 * k + 2 * r + y

    cells = [
        [v(k, 0, 1), v(k, 1, 1), v(k + 1, 1, 1), v(k + 1, 0, 1)]
        + [v(k, 0, 0), v(k, 1, 0), v(k + 1, 1, 0), v(k + 1, 0, 0)]
        for k in range(n)
    ]
    base = len(pts)
    for xs in ((ri, ro), (-ro, -ri)):
        pts += [[x, y, z] for z in (-0.3, 0.0) for y in (0.0, 0.5) for x in xs]
    for i in range(2):
        b = base + 8 * i
        cells.append([b, b + 1, b + 3, b + 2, b + 4, b + 5, b + 7, b + 6])
    return ffdem.from_meshio(meshio.Mesh(np.array(pts), [("hexahedron", np.array(cells))]))


def _arch(n: int = 16, **kw: Any) -> ffdem.ConvergenceError:
    s = arch_blocks(n)
    rho = np.full(s.n_blocks, 2000.0)
    rho[-2:] = 0.0
    fixed = [s.n_blocks - 2, s.n_blocks - 1]
    return _staged(s, ffdem.NoTension(kn=1e10, ks=1e10), rho, fixed, **kw)


#: Limit-analysis load factors of these scenes (see the module docstring).
LP_WALL_IN_PLANE, LP_WALL_OUT_OF_PLANE, LP_CROSS, LP_ARCH = 0.546959, 0.24, 0.581522, 0.149969
_FRICTION = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=35, dilation_angle=35)


def _wall(direction: tuple[float, float, float]) -> ffdem.ConvergenceError:
    """4 columns × 5 courses of 0.5 × 0.3 × 0.25 m blocks on a fixed footing course."""
    s = ffdem.box_grid((4, 1, 6), (0.5, 0.3, 0.25))
    rho = np.full(s.n_blocks, 2000.0)
    rho[:4] = 0.0
    return _staged(s, _FRICTION, rho, [0, 1, 2, 3], g=direction)


def _cross() -> ffdem.ConvergenceError:
    """A 2 × 2 × 2 tower of 1 m cubes on fixed footings: vertical cross joints at σ_n ≈ 0."""
    s = ffdem.box_grid((2, 2, 3), 1.0)
    rho = np.full(s.n_blocks, 2500.0)
    rho[:4] = 0.0
    return _staged(s, _FRICTION, rho, [0, 1, 2, 3])


def _slide(psi: float, **kw: Any) -> ffdem.ConvergenceError:
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=20, dilation_angle=psi)
    return _staged(s, law, np.array([0.0, 2500.0]), [0], **kw)


def test_block_topples_at_b_over_h_and_it_is_certified() -> None:
    err = _topple()
    lam = err.result.load_factor
    assert abs(lam - 1 / 3) / (1 / 3) < 5e-3  # issue target: 0.5 %
    assert err.collapse and "collapse" in str(err) and err.bracket[0] == lam
    assert err.bracket[0] <= 1 / 3 <= err.bracket[1]


def test_interior_gauss_points_cannot_hinge() -> None:
    """The old default, for contrast: the resultant stops at the outer Gauss row."""
    lam = _topple(rule="gauss").result.load_factor
    assert abs(lam - 1 / np.sqrt(27)) < 1e-3


def test_stack_of_three_topples_as_one() -> None:
    err = _topple(3)
    assert abs(err.result.load_factor - 1 / 3) / (1 / 3) < 5e-3
    assert err.collapse and err.bracket[0] <= 1 / 3 <= err.bracket[1]


def test_arch_carries_its_weight_and_collapses_at_the_limit_load() -> None:
    err = _arch()
    assert err.result.load_factor > 0.0  # the self-weight stage converged (else no error here)
    assert abs(err.result.load_factor - LP_ARCH) / LP_ARCH < 1e-2  # issue target: 1 %
    assert err.collapse


@pytest.mark.parametrize(("n", "ref"), [(8, 0.162614), (40, 0.144609)])
def test_arch_of_8_to_40_voussoirs(n: int, ref: float) -> None:
    """Fewer and more voussoirs: still carried, still collapsing at the limit load."""
    err = _arch(n)
    assert abs(err.result.load_factor - ref) / ref < 1e-2 and err.collapse


@pytest.mark.parametrize(
    ("direction", "ref"),
    [((G, 0.0, 0.0), LP_WALL_IN_PLANE), ((0.0, G, 0.0), LP_WALL_OUT_OF_PLANE)],
    ids=["in-plane", "out-of-plane"],
)
def test_dry_wall_collapses_at_the_limit_load(direction, ref: float) -> None:
    err = _wall(direction)
    assert abs(err.result.load_factor - ref) / ref < 1e-2 and err.collapse


def test_cross_joints_at_zero_normal_stress() -> None:
    """Vertical joints start at σ_n ≈ 0 with zero tension: Newton must not stall there."""
    err = _cross()
    assert abs(err.result.load_factor - LP_CROSS) / LP_CROSS < 1e-2 and err.collapse


@pytest.mark.parametrize(
    ("needs", "kw"),
    [(None, {"backend": "superlu"}), ("sksparse", {"backend": "cholmod"}),
     ("petsc4py", {"method": "petsc"})],
    ids=["superlu", "cholmod", "petsc"],
)  # fmt: skip
def test_arch_collapse_is_backend_independent(needs: str | None, kw: dict[str, Any]) -> None:
    """Direct backends, PETSc and AMG give the same collapse load (1e-3), the same exception
    type and the same collapse flag."""
    if needs is not None:
        pytest.importorskip(needs)
    ref = _arch(method="amg")
    err = _arch(**kw)
    assert abs(err.result.load_factor - ref.result.load_factor) < 1e-3 * ref.result.load_factor
    assert type(err) is type(ref) and err.collapse == ref.collapse is True


@pytest.mark.parametrize("tol", [1e-6, 1e-10])
def test_collapse_does_not_depend_on_tol(tol: float) -> None:
    ref = _topple(3)
    err = _topple(3, tol=tol)
    assert abs(err.result.load_factor - ref.result.load_factor) < 1e-3 * ref.result.load_factor
    assert type(err) is type(ref) and err.collapse == ref.collapse


def test_sliding_at_tan_phi_associative_and_not() -> None:
    """ψ = φ: certified collapse at tan φ; ψ = 0: the same λ here (no normal coupling on a
    flat base). The default frozen-bound scheme certifies it as the collapse of the
    frozen-normal-bound problem (a proof here: equilibrium fixes the normal tractions)
    and says so; Newton on the true law's residual cannot certify it and says that (its
    undecided stop is left unchecked here: ``dynamic_check="none"``)."""
    exact = np.tan(np.radians(20))
    assoc = _slide(20.0)
    assert abs(assoc.result.load_factor - exact) / exact < 1e-3 and assoc.collapse
    nonassoc = _slide(0.0)
    assert abs(nonassoc.result.load_factor - exact) / exact < 1e-3
    assert nonassoc.collapse is True and "frozen-normal-bound" in str(nonassoc)
    assert nonassoc.bracket[0] <= exact <= nonassoc.bracket[1]
    assert nonassoc.result.load_factor <= assoc.bracket[1]
    residual = _slide(0.0, non_associative="residual", dynamic_check="none")
    assert abs(residual.result.load_factor - exact) / exact < 1e-3
    assert residual.collapse is False and "not a confirmed collapse" in str(residual)


def main() -> None:
    """Print the table of docs/nonlinear.md ("Measured on hard scenes")."""
    rows = [
        ("no-tension block b/h = 1/3", 1 / 3, _topple),
        ("stack of three, b/H = 1/3", 1 / 3, lambda: _topple(3)),
        ("arch 16 voussoirs t/R = 0.15, lateral", LP_ARCH, _arch),
        ("arch 8 voussoirs", 0.162614, lambda: _arch(8)),
        ("arch 40 voussoirs", 0.144609, lambda: _arch(40)),
        ("stack-bond wall, in-plane", LP_WALL_IN_PLANE, lambda: _wall((G, 0.0, 0.0))),
        ("stack-bond wall, out-of-plane", LP_WALL_OUT_OF_PLANE, lambda: _wall((0.0, G, 0.0))),
        ("cross joints at σ_n ≈ 0 (2 × 2 × 2 tower)", LP_CROSS, _cross),
        ("sliding tan 20°, ψ = φ", np.tan(np.radians(20)), lambda: _slide(20.0)),
        ("sliding tan 20°, ψ = 0", np.tan(np.radians(20)), lambda: _slide(0.0)),
    ]
    for name, ref, run in rows:
        err = run()
        r = err.result
        its = sum(h["iterations"] for h in r.history)
        lam = r.load_factor
        print(
            f"| {name} | {ref:.6g} | {lam:.6g} | {100 * (lam - ref) / ref:+.3f} % | "
            f"[{err.bracket[0]:.6g}, {err.bracket[1]:.6g}] | {err.collapse} | "
            f"{len(r.history)} | {its} |"
        )


if __name__ == "__main__":
    main()


def test_potential_gradient_is_minus_the_residual() -> None:
    """The line search relies on ∇Π = −r for associative joints (docs/theory.md §9): check it
    by central differences at a state where points slip, with the history of a committed
    earlier state (so that plastic displacements are non-zero)."""
    from ffdem.analyses import potential
    from ffdem.analyses.common import prepare
    from ffdem.analyses.step import _Problem

    s = ffdem.box_grid((2, 1, 2), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=5e8, friction_angle=30, dilation_angle=30, cohesion=1e3)
    m = ffdem.Model(s, law)
    m.fix([0, 1])
    m.add_force([2, 3], (3e4, 1e3, -5e4))
    problem = _Problem(prepare(m))
    assert potential.is_associative(problem.law)
    rng = np.random.default_rng(1)
    u = np.zeros(6 * s.n_blocks)
    u[12:] = rng.normal(scale=2e-5, size=12)
    u[14], u[20] = -5e-5, -5e-5  # compress, so points slide rather than open
    hist = problem.respond(
        0.5 * u, problem.respond(np.zeros_like(u), _initial(problem)).local.history
    ).local.history
    resp = problem.respond(u, hist)
    assert np.any(resp.local.state == 1)
    r, _ = problem.residual(1.0, resp)
    h = 1e-10
    grad = np.zeros(len(problem.rows))
    for j, row in enumerate(problem.rows):
        e = np.zeros_like(u)
        e[row] = h
        up = potential.potential(problem, u + e, problem.respond(u + e, hist), hist, 1.0)[0]
        um = potential.potential(problem, u - e, problem.respond(u - e, hist), hist, 1.0)[0]
        grad[j] = (up - um) / (2 * h)
    grad[~problem.keep] = 0.0
    np.testing.assert_allclose(grad, -r, atol=1e-5 * np.abs(r).max())


def _initial(problem: Any) -> Any:
    from ffdem.laws.constitutive import History

    return History.initial(problem.law.n_points)


def test_line_search_never_accepts_a_rise() -> None:
    """The measured pitfall of the old line search: a trial whose merit rose was kept. Along an
    overshooting descent direction the search must return a shorter step with a lower merit,
    and along an ascent direction it must return nothing (the step then fails honestly)."""
    from ffdem.analyses import potential
    from ffdem.analyses.common import prepare
    from ffdem.analyses.step import _Problem

    s = ffdem.box_grid((1, 1, 2), 1.0)
    m = ffdem.Model(s, ffdem.NoTension(kn=1e9, ks=1e9))
    m.fix([0])
    m.add_force([1], (1e3, 0.0, -1e5))
    problem = _Problem(prepare(m))
    hist = _initial(problem)
    start = potential.evaluate(problem, np.zeros(12), hist, 1.0, 1.0, True)
    r = start.r
    overshoot = potential.line_search(problem, hist, 1.0, start, 1e-7 * r, True)  # ~100× K⁻¹ r
    assert overshoot is not None and overshoot.eta < 1.0 and overshoot.merit < start.merit
    assert potential.line_search(problem, hist, 1.0, start, -1e-9 * r, True) is None


def test_steps_below_a_certified_collapse_end() -> None:
    """Why: after a certified collapse at λ_c, converged steps bisected towards λ_c
    without end (λ_n → λ_c geometrically; a hard-case wedge ran a million steps).
    The step control must stop once the bracket is narrower than min_step."""
    from ffdem.analyses.step_control import _StepControl

    control = _StepControl(dlam=0.2, max_step=0.8, min_step=1e-4)
    control.lowest_certified = 0.5
    lam, steps = 0.0, 0
    while not control.bracketed(lam):
        lam += control.next(lam)
        control.converged(1)
        steps += 1
        assert steps < 100
    assert 0.5 - 1e-4 <= lam < 0.5
