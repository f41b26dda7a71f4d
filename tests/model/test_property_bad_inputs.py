"""Property-based: no bare exception from the public functions over generated bad values.

Every failure over a generated space of hostile arguments (wrong types,
NaN / inf, negative, complex, ragged, empty, huge, strings, None, objects)
must be an :class:`ffdem.InputError` or a :class:`ffdem.SolverError`; any
other exception type (TypeError, KeyError, ZeroDivisionError, a library's
own error) fails the test (issue 16: "none bare"). A success is also fine:
hypothesis may draw a value that happens to be valid. The examples per test
are capped so that the whole module stays within about a minute.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ffdem
from ffdem import InputError, SolverError

ALLOWED = (InputError, SolverError)
#: Seconds one call may take before it counts as a hang (valid cases take < 1 s).
HANG = 10
SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,  # the same cases every run: a failure reproduces
)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    # Non-positive or absurdly large: a valid small count would only build a model.
    st.integers(-(10**20), 0),
    st.integers(2**62, 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.complex_numbers(max_magnitude=1e3),
    st.text(max_size=4),
    st.binary(max_size=4),
    st.just(object()),
    st.just(np.float32(np.nan)),
    st.just(np.int64(-3)),
)
arrays = st.one_of(
    st.lists(scalars, max_size=4),
    st.lists(st.lists(st.floats(allow_nan=True), max_size=3), max_size=3),  # ragged
    st.builds(lambda n, v: np.full(n, v), st.integers(0, 5), st.floats(allow_nan=True)),
    st.builds(lambda s: np.zeros(s), st.tuples(st.integers(0, 3), st.integers(0, 4))),
    st.just(np.array([], dtype=float)),
    st.just(np.array(["a", "b", "c"])),
    st.just({"x": 1}),
)
bad = st.one_of(scalars, arrays)


class _Hang(BaseException):
    """Raised by the alarm: not an Exception, so no handler in ffdem swallows it."""


def _on_alarm(*_: object) -> None:
    raise _Hang


def _call(f: Any, *args: Any, **kwargs: Any) -> None:
    """Call f; only InputError / SolverError may escape, and within :data:`HANG` seconds."""
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(HANG)
    try:
        f(*args, **kwargs)
    except ALLOWED:
        pass
    except _Hang:
        raise AssertionError(f"still running after {HANG} s: a hang") from None
    except Exception as exc:  # the property: nothing else escapes
        raise AssertionError(f"bare {type(exc).__name__}: {exc}") from exc
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _model() -> ffdem.Model:
    return ffdem.Model(ffdem.box_grid((2, 1, 2), 1.0), ffdem.Elastic(1e9, 1e9))


@SETTINGS
@given(value=bad, where=st.sampled_from(["shape", "spacing", "origin", "face_points"]))
def test_box_grid_raises_only_input_errors(value, where) -> None:
    """box_grid with one hostile argument."""
    kw: dict[str, Any] = {"shape": (2, 1, 1), "spacing": 1.0, "origin": (0, 0, 0)}
    kw[where] = value
    _call(ffdem.box_grid, **kw)


METHODS = {
    "fix": lambda m, v: m.fix(v),
    "fix dofs": lambda m, v: m.fix([0], dofs=v),
    "prescribe": lambda m, v: m.prescribe([1], v),
    "prescribe rotation": lambda m, v: m.prescribe([1], (0, 0, 0), v),
    "prescribe dofs": lambda m, v: m.prescribe([1], (0, 0, 0), dofs=v),
    "add_force": lambda m, v: m.add_force([1], v),
    "add_force blocks": lambda m, v: m.add_force(v, (0, 0, 1.0)),
    "add_force point": lambda m, v: m.add_force([1], (0, 0, 1.0), point=v),
    "add_traction": lambda m, v: m.add_traction([0], v),
    "add_traction faces": lambda m, v: m.add_traction(v, (0, 0, 1.0)),
    "add_gravity": lambda m, v: m.add_gravity(v),
    "add_gravity g": lambda m, v: m.add_gravity(2500.0, v),
    "set_law": lambda m, v: m.set_law(v, ffdem.Elastic(1e9, 1e9)),
    "set_law law": lambda m, v: m.set_law([0], v),
    "Model law": lambda m, v: ffdem.Model(m.system, v),
    "Model blocks": lambda m, v: ffdem.Model(v, ffdem.Elastic(1e9, 1e9)),
    "Elastic kn": lambda m, v: ffdem.Elastic(v, 1e9),
    "MohrCoulomb angle": lambda m, v: ffdem.MohrCoulomb(1e9, 1e9, v),
    "MohrCoulomb cohesion": lambda m, v: ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=v),
}


@SETTINGS
@given(value=bad, method=st.sampled_from(sorted(METHODS)))
def test_model_methods_raise_only_input_errors(value, method) -> None:
    """Model construction and its methods with one hostile argument."""
    _call(METHODS[method], _model(), value)


SOLVE_OPTIONS = ["maxiter", "max_iterations", "tol", "steps", "equilibrium_tol", "min_step",
                 "max_step", "energy_tol", "line_search", "tangent", "krylov_tol",
                 "krylov_maxiter", "checkpoint", "resume", "callback", "initial", "amg",
                 "backend", "ordering", "solver", "method"]  # fmt: skip


@SETTINGS
@given(
    value=bad,
    option=st.sampled_from(SOLVE_OPTIONS),
    nonlinear=st.booleans(),
    method=st.sampled_from(["auto", "direct", "amg", "explicit"]),
)
def test_solve_options_raise_only_input_or_solver_errors(value, option, nonlinear, method) -> None:
    """ffdem.solve with one hostile option, elastic or Mohr–Coulomb, any method."""
    law = ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e5) if nonlinear else ffdem.Elastic(1e9, 1e9)
    m = ffdem.Model(ffdem.box_grid((1, 1, 2), 1.0), law)
    m.fix([0])
    m.add_force([1], (1e3, 0, -1e4))
    if method == "explicit" and option not in ("tol", "steps", "method", "maxiter"):
        return  # dynamic relaxation has options of its own (checked in test_explicit)
    kw: dict[str, Any] = {"method": method, option: value}
    if option in ("checkpoint", "resume") and isinstance(value, (str, bytes)):
        kw[option] = f"/nonexistent-dir-ffdem/{value!r}.npz"  # never write in the tree
    _call(ffdem.solve, m, **kw)


@SETTINGS
@given(value=bad, where=st.sampled_from(["path", "model", "result"]))
def test_write_vtu_raises_only_input_errors(value, where, tmp_path_factory) -> None:
    """write_vtu with one hostile argument (a string path goes under a temporary folder)."""
    m = _model()
    m.fix([0])
    m.add_force([1], (0, 0, -1.0))
    r = ffdem.solve(m)
    kw: dict[str, Any] = {"path": tmp_path_factory.mktemp("vtu") / "out", "model": m, "result": r}
    if where == "path" and isinstance(value, str):
        value = Path(kw["path"]).parent / (value or "x")
    kw[where] = value
    _call(ffdem.write_vtu, kw["path"], kw["model"], kw["result"])


@SETTINGS
@given(value=bad, where=st.sampled_from(["mesh", "planarity_tol", "merge_tol", "coplanar_tol"]))
def test_from_meshio_raises_only_input_errors(value, where) -> None:
    """from_meshio with a hostile mesh (or path) or tolerance."""
    meshio = pytest.importorskip("meshio")
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    mesh = meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3]]))])
    kw: dict[str, Any] = {}
    if where == "mesh":
        if isinstance(value, str):
            value = f"/nonexistent-dir-ffdem/{value!r}.msh"
        mesh = value
    else:
        kw[where] = value
    _call(ffdem.from_meshio, mesh, **kw)


@settings(SETTINGS, max_examples=10)
@given(
    value=bad,
    where=st.sampled_from(["dead", "flow", "facets", "cone_tol", "max_rounds", "solver"]),
)
def test_limit_analysis_raises_only_input_or_solver_errors(value, where) -> None:
    """limit_analysis with one hostile option on a small wall."""
    m = ffdem.Model(ffdem.box_grid((2, 1, 2), 1.0), ffdem.MohrCoulomb(1e9, 1e9, 30))
    m.fix(m.system.centroids[:, 2] < 1)
    m.add_force([2, 3], (1e3, 0, 0))
    _call(ffdem.limit_analysis, m, **{where: value})
