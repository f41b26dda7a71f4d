"""Progress reporting and kept steps of the Newton and explicit solves.

Why: a long solve must say where it is (issue: silence on long work), through
``logging`` always and a tqdm bar when asked; ``keep_steps=True`` keeps each
converged step's state for a time series; ``result.info`` names the linear
back end that ran.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

import ffdem


def sliding_block(lam: float = 0.3) -> ffdem.Model:
    """A 3 × 1 × 1 m block on a fixed base (φ = 20°), weight plus λ W sideways: it sticks
    then slips partly, in several Newton steps, for λ < tan 20° = 0.364."""
    s = ffdem.box_grid((1, 1, 2), (3.0, 1.0, 1.0), origin=(0.0, 0.0, -1.0))
    m = ffdem.Model(s, ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=20.0))
    m.fix([0])
    m.add_gravity(2500.0, g=(lam * 9.81, 0.0, -9.81))
    return m


class FakeBar:
    """Stands in for tqdm: records what the solve showed."""

    made: list[FakeBar] = []

    def __init__(self, *args, **kwargs) -> None:
        self.kwargs = kwargs
        self.n = kwargs.get("initial", 0)
        self.postfix: list[dict] = []
        self.closed = False
        FakeBar.made.append(self)

    def set_postfix(self, **kw) -> None:
        self.postfix.append(kw)

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def fake_tqdm(monkeypatch):
    import tqdm.auto

    FakeBar.made = []
    monkeypatch.setattr(tqdm.auto, "tqdm", FakeBar)
    return FakeBar


def test_newton_logs_every_converged_step(caplog) -> None:
    # Why: λ, iterations and the unbalanced force ratio of each step reach the log at INFO.
    with caplog.at_level(logging.INFO, logger="ffdem.analyses.newton"):
        r = ffdem.solve(sliding_block(), steps=4)
    lines = [
        rec.getMessage()
        for rec in caplog.records
        if rec.name == "ffdem.analyses.newton" and "unbalanced force ratio" in rec.getMessage()
    ]
    assert len(lines) == len(r.history) >= 3
    for line, h in zip(lines, r.history, strict=True):
        assert f"λ = {h['load_factor']:.6g}" in line
        assert f"in {h['iterations']} iterations" in line
        assert f"{h['residuals'][-1]:.3e}" in line


def test_newton_progress_bar_only_when_asked(fake_tqdm) -> None:
    # Why: progress=True shows a bar over λ that ends at 1 and is closed; the default shows none.
    ffdem.solve(sliding_block(), steps=4)
    assert fake_tqdm.made == []
    r = ffdem.solve(sliding_block(), steps=4, progress=True)
    (bar,) = fake_tqdm.made
    assert bar.closed and bar.n == pytest.approx(1.0)
    assert [p["step"] for p in bar.postfix] == [h["step"] for h in r.history]


def test_newton_progress_bar_closed_on_collapse(fake_tqdm) -> None:
    # Why: a solve that raises (collapse above tan φ) must not leave a bar open.
    with pytest.raises(ffdem.ConvergenceError):
        ffdem.solve(sliding_block(0.5), steps=4, progress=True)
    assert fake_tqdm.made and all(b.closed for b in fake_tqdm.made)


def test_bad_progress_and_keep_steps_values() -> None:
    for kw in ({"progress": "yes"}, {"keep_steps": 1}):
        with pytest.raises(ffdem.InputError, match=next(iter(kw))):
            ffdem.solve(sliding_block(), **kw)


def test_explicit_progress_bar_and_stage_log(fake_tqdm, caplog) -> None:
    # Why: dynamic relaxation reports likewise: a bar when asked, an INFO line per stage.
    with caplog.at_level(logging.INFO, logger="ffdem.analyses.explicit"):
        ffdem.solve(sliding_block(0.1), method="explicit", steps=2, progress=True, tol=1e-4)
    assert len(fake_tqdm.made) == 1 and fake_tqdm.made[0].closed
    stages = [r for r in caplog.records if "explicit stage" in r.getMessage()]
    assert len(stages) == 2
    FakeBar.made = []
    ffdem.solve(sliding_block(0.1), method="explicit", steps=1, progress=False, tol=1e-4)
    assert FakeBar.made == []


def test_keep_steps_holds_every_converged_step() -> None:
    # Why: one Result per converged step, in order, built like the final one; the last is
    # the final state. Without keep_steps nothing is kept.
    r0 = ffdem.solve(sliding_block(), steps=4)
    assert r0.steps == ()
    r = ffdem.solve(sliding_block(), steps=4, keep_steps=True)
    assert len(r.steps) == len(r.history) >= 3
    assert [s.load_factor for s in r.steps] == [h["load_factor"] for h in r.history]
    last = r.steps[-1]
    np.testing.assert_array_equal(last.displacement, r.displacement)
    np.testing.assert_array_equal(last.rotation, r.rotation)
    np.testing.assert_array_equal(last.point_state, r.point_state)
    np.testing.assert_allclose(last.contact_normal_stress, r.contact_normal_stress, rtol=1e-14)
    np.testing.assert_allclose(last.reactions, r.reactions, rtol=1e-14)
    np.testing.assert_array_equal(r0.displacement, r.displacement)  # keeping changes nothing
    # The states differ along the path (the block slides further at each step).
    ux = [s.displacement[1, 0] for s in r.steps]
    assert np.all(np.diff(ux) > 0)


def test_keep_steps_on_failure_is_in_the_error_result() -> None:
    # Why: a push-over that ends in collapse keeps its path up to the last converged step.
    # Staged: the weight first, then weight + 0.5 W sideways; it slides at λ = tan 20° / 0.5.
    dead = sliding_block(0.0)
    r0 = ffdem.solve(dead, steps=1)
    with pytest.raises(ffdem.ConvergenceError) as e:
        ffdem.solve(sliding_block(0.5), steps=4, keep_steps=True, initial=r0)
    res = e.value.result
    assert res.load_factor == pytest.approx(np.tan(np.radians(20.0)) / 0.5, rel=1e-2)
    assert len(res.steps) == len(res.history) >= 3
    assert res.steps[-1].load_factor == res.load_factor
    np.testing.assert_array_equal(res.steps[-1].displacement, res.displacement)


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_info_names_the_linear_backend(method) -> None:
    # Why: result.info says which linear solver ran (issue: clear behaviour without CHOLMOD).
    from ffdem.solvers.direct import HAVE_CHOLMOD

    r = ffdem.solve(sliding_block(), steps=2, method=method)
    expected = {"direct": "cholmod" if HAVE_CHOLMOD else "superlu", "amg": "amg"}[method]
    assert r.info["backend"] == expected
    r = ffdem.solve(sliding_block(), steps=2, method="direct", backend="superlu")
    assert r.info["backend"] == "superlu"
