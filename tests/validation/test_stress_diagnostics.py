"""The σ_z error diagnostics of the deformable seed case (ffdem.validation.stress_diagnostics).

The docs quote their numbers (docs/theory.md §13, docs/validation.md); these
tests check that each diagnostic computes what it says, on fields where the
answer is known, and run the whole script at a coarse size.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffdem.validation import stress_diagnostics as sd
from ffdem.validation.boussinesq import Case

A = np.array([[1.0, 2.0, 3.0], [2.0, -4.0, 5.0], [3.0, 5.0, 6.0]])  # Pa
GRAD = np.arange(27.0).reshape(3, 3, 3)  # Pa/m; symmetrised below


def _linear_field(case: Case, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A symmetric stress linear in position (Pa), in place of Boussinesq."""
    g = 0.5 * (GRAD + np.transpose(GRAD, (1, 0, 2)))
    s = A + np.einsum("ijk,nk->nij", g, points)
    return np.zeros((len(points), 3)), s


@pytest.fixture
def linear(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sd, "analytic", _linear_field)


def _centroids(n: int, h: float) -> np.ndarray:
    g = (np.arange(n) + 0.5) * h
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1)[..., ::-1].reshape(-1, 3)


def test_cube_average_of_a_linear_field_is_its_centroid_value(linear: None) -> None:
    # Why: the "sampling" row is the cube average compared at the centroid; for a
    # linear field the two agree exactly, so the quadrature and the offsets are right.
    case = Case(n=5)
    x = _centroids(5, case.h)
    np.testing.assert_allclose(sd.cube_averages(case, x), _linear_field(case, x)[1], rtol=1e-12)


def test_readout_of_a_linear_field_is_exact_on_cubes(linear: None) -> None:
    # Why: the face-traction read-out is exact for a linear field on boxes
    # (docs/theory.md §13); the diagnostic must reproduce that, or its
    # "read-out of exact tractions" row would measure its own mistakes.
    case = Case(n=3)
    x = _centroids(3, case.h)
    np.testing.assert_allclose(
        sd.readout_of_exact(case, x), _linear_field(case, x)[1], rtol=1e-12, atol=1e-9
    )


def test_neighbour_average_of_a_linear_field() -> None:
    # Why: on an interior block the 27-block mean of a linear field is its own value;
    # at the corner block it is the mean over the 8 blocks that exist.
    n, h = 5, 1.0
    x = _centroids(n, h)
    s = np.zeros((len(x), 3, 3))
    s[:, 0, 0] = x[:, 0] + 2 * x[:, 1] - 3 * x[:, 2]
    avg = sd.neighbour_average(n, s)
    inner = np.all((x > h) & (x < (n - 1) * h), axis=1)
    np.testing.assert_allclose(avg[inner, 0, 0], s[inner, 0, 0], rtol=1e-12)
    corner = np.flatnonzero(np.all(x < h, axis=1))[0]
    near = np.all(x < 2 * h, axis=1)
    assert avg[corner, 0, 0] == pytest.approx(s[near, 0, 0].mean(), rel=1e-12)


def test_diagnose_coarse() -> None:
    # Why: the script runs end to end, its solved row is the validation metric of
    # the deformable ladder, and the comparison costs (sampling, read-out of exact
    # tractions) are small against the solved error, as the docs state.
    d = sd.diagnose(n=9, method="direct")
    assert 0.0 < d["sampling"] < 0.01
    assert d["sampling"] < d["readout_of_exact"] < 0.02
    assert d["readout_of_exact"] < d["solved_recovered"] < d["solved_raw"]
    assert d["smoothed_raw"] > d["solved_raw"]
    depths = [r[0] for r in d["axis_tractions"]]
    assert depths == sorted(depths) and len(depths) == 8
    assert 0.8 < d["axis_ratio_at_5h"] < 1.0
    assert "27-block average" in sd.report(d)
