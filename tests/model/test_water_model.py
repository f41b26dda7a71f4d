"""``Model.set_water``: what it stores, how calls combine, and bad input.

Why: the water is folded into the model's load arrays and kept apart in
``model.water`` so that limit analysis can hold it fixed. A second call, a
selection, ``clear_loads``, ``add_loads_from``, pickling and ``save``/``load``
must all keep the two consistent (the loads hold exactly the water that
``model.water`` says, plus the other loads), or a solve answers another
question silently. Bad input must be refused by name before anything changes.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import ffdem
from ffdem import InputError

GW = 9810.0


@pytest.fixture
def model() -> ffdem.Model:
    m = ffdem.Model(ffdem.box_grid((2, 1, 2), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0, 1])
    m.add_gravity(2500.0)
    return m


def _gravity(m: ffdem.Model) -> np.ndarray:
    return -2500.0 * 9.81 * m.system.volumes


def test_water_is_folded_into_the_loads_and_replaced(model) -> None:
    """set_water adds its loads; a second call on every face replaces them (not adds)."""
    model.set_water(level=1.5)
    assert model.water is not None
    w1 = model.water.loads.copy()
    assert model.loads[:, 2] == pytest.approx(_gravity(model) + w1[:, 2], rel=1e-14)
    model.set_water(level=3.0)
    assert model.loads[:, 2] == pytest.approx(_gravity(model) + GW * model.system.volumes)
    assert model.water.loads[:, 2] == pytest.approx(GW * model.system.volumes, rel=1e-13)
    assert not np.allclose(w1, model.water.loads)


def test_selection_sets_only_those_faces(model) -> None:
    """A call with contacts= sets only those contacts and leaves the other faces as they
    were (as set_law does); pressure=0 on every face removes the water."""
    s = model.system
    model.set_water(level=3.0)
    before = model.water
    model.set_water(pressure=5e3, contacts=[0])
    w = model.water
    assert w is not None and len(w.specs) == 2
    q0 = s.contacts.qp_face == 0
    assert np.all(w.contact_pressure[q0] == 5e3)
    assert np.array_equal(w.contact_pressure[~q0], before.contact_pressure[~q0])
    assert np.array_equal(w.boundary_force, before.boundary_force)
    model.set_water(pressure=0.0)
    assert model.water is None
    assert model.loads[:, 2] == pytest.approx(_gravity(model), rel=1e-12)


def test_boundary_only_leaves_the_contacts_dry(model) -> None:
    """boundary= alone: the contacts keep no water (a dam's upstream face only)."""
    model.set_water(level=3.0, boundary=[0])
    assert model.water is not None
    assert not model.water.contact_pressure.any() and model.water.boundary_pressure.any()


def test_clear_loads_removes_the_water(model) -> None:
    """clear_loads removes every load: the water goes too (model.water is None)."""
    model.set_water(level=3.0)
    model.clear_loads()
    assert model.water is None and not model.loads.any()


def test_add_loads_from_brings_the_water(model) -> None:
    """add_loads_from(other, f) adds f × the other's water to this model's water, so that
    the loads and model.water stay consistent; a negative factor with water, or water on
    another block system's faces, is refused."""
    other = ffdem.Model(model.system, ffdem.Elastic(1e9, 1e9))
    other.set_water(level=3.0)
    model.add_loads_from(other, 0.5)
    assert model.water is not None
    assert model.water.loads == pytest.approx(0.5 * other.water.loads, rel=1e-15)
    assert np.array_equal(model.water.contact_pressure, 0.5 * other.water.contact_pressure)
    with pytest.raises(InputError, match="negative"):
        model.add_loads_from(other, -1.0)
    elsewhere = ffdem.Model(ffdem.box_grid((2, 1, 2), 1.1), ffdem.Elastic(1e9, 1e9))
    elsewhere.set_water(level=3.0)
    with pytest.raises(InputError, match="another block system"):
        model.add_loads_from(elsewhere)


def test_summary_and_repr_mention_the_water(model) -> None:
    """The repr shows the water, when there is some, and what set it."""
    assert "water" not in repr(model)
    model.set_water(level=3.0)
    text = repr(model)
    assert "water: table at z = 3 m" in text and "uplift" in text
    assert "water" in model._repr_html_()


def _same_water(a: ffdem.Model, b: ffdem.Model) -> None:
    assert a.water is not None and b.water is not None
    for k in ("loads", "load_dyads", "load_couples", "contact_pressure", "boundary_force"):
        x, y = getattr(a.water, k), getattr(b.water, k)
        assert x.tobytes() == y.tobytes(), k
    assert a.water.specs == b.water.specs
    assert a.loads.tobytes() == b.loads.tobytes()


def test_pickle_and_save_load_keep_the_water(model, tmp_path) -> None:
    """A pickled or saved model has the same water to the bit (a callable pressure need
    not pickle: what is stored is its values), and a solve of the copy matches."""
    model.set_water(level=1.5)
    model.set_water(pressure=lambda p: 1e3 * (1 + p[:, 0]), contacts=[0])
    copy = pickle.loads(pickle.dumps(model))
    _same_water(model, copy)
    model.save(tmp_path / "m.npz")
    back = ffdem.Model.load(tmp_path / "m.npz")
    _same_water(model, back)
    r1, r2 = ffdem.solve(model), ffdem.solve(back)
    assert r1.displacement.tobytes() == r2.displacement.tobytes()


def test_a_model_without_water_saves_as_before(model, tmp_path) -> None:
    """No water: the header says so and the loaded model has none."""
    model.save(tmp_path / "m.npz")
    assert ffdem.Model.load(tmp_path / "m.npz").water is None


def test_a_tampered_water_array_is_refused(model, tmp_path) -> None:
    """A saved water array of the wrong shape is named on load."""
    model.set_water(level=1.5)
    model.save(tmp_path / "m.npz")
    data = dict(np.load(tmp_path / "m.npz"))
    data["water.contact_pressure"] = data["water.contact_pressure"][:-1]
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(InputError, match="water.contact_pressure"):
        ffdem.Model.load(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"level": 1.0, "unit_weight": -9810.0}, "unit_weight"),
        ({"level": 1.0, "unit_weight": np.nan}, "unit_weight"),
        ({"level": 1.0, "unit_weight": 0.0}, "unit_weight"),
        ({"level": np.nan}, "level"),
        ({"level": np.inf}, "level"),
        ({"level": "high"}, "level"),
        ({"level": lambda x, y: np.full(len(x) + 1, 2.0)}, "level"),
        ({"level": lambda x, y: np.where(x > 0.5, np.nan, 2.0)}, "level"),
        ({"pressure": lambda p: np.ones((len(p), 1))}, "pressure"),
        ({"pressure": lambda p: -np.ones(len(p))}, "negative"),
        ({"pressure": lambda p: np.full(len(p), np.nan)}, "pressure"),
        ({"pressure": lambda p: "wet"}, "pressure"),
        ({"pressure": -1.0}, "pressure"),
        ({"level": 1.0, "pressure": 1e3}, "both"),
        ({}, "neither"),
        ({"level": 1.0, "contacts": [99]}, "contact"),
        ({"level": 1.0, "boundary": np.ones(3, dtype=bool)}, "boundary face"),
    ],
)
def test_bad_input_is_named_and_changes_nothing(model, kwargs, name) -> None:
    """Negative or non-finite unit weight, NaN levels, pressure callables of the wrong
    shape or with negative or NaN values, both or neither of level and pressure, bad
    selections: an InputError naming it, and the model is as it was."""
    model.set_water(level=0.5)
    before, water = model.loads.copy(), model.water
    with pytest.raises(InputError, match=name):
        model.set_water(**kwargs)
    assert model.loads.tobytes() == before.tobytes() and model.water is water


def test_sloping_table_from_a_callable(model) -> None:
    """level as a callable of (x, y): p = γ_w (z_w(x, y) − z) at every point below it."""
    model.set_water(level=lambda x, y: 3.0 + 0.5 * x)
    w, b = model.water, model.system.boundary
    assert w is not None
    want = GW * np.maximum(3.0 + 0.5 * b.qp_points[:, 0] - b.qp_points[:, 2], 0.0)
    assert w.boundary_pressure == pytest.approx(want, rel=1e-14)
