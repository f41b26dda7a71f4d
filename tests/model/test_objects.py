"""Models and results as objects: a readable repr, pickling, and an exact save/load.

Why these must hold: a model is the definition of a problem, so a copy of it
(pickled to a worker process, or saved and loaded in another session) must be
the same problem to the bit, or a solve of the copy silently answers another
question. A repr that dumps kilobytes of arrays (the dataclass default of a
Result) or says nothing (the object address of a Model) hides what a session
holds.
"""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest

import ffdem
from ffdem.geometry import BlockSystem


def _same(a: Any, b: Any, where: str = "") -> None:
    """``a`` and ``b`` equal to the bit: arrays in dtype, shape and values, recursively."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), where
        # The bits, not only the values: -0.0 against +0.0 would change a solve.
        assert a.tobytes() == b.tobytes(), where
    elif isinstance(a, BlockSystem) or dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, Mapping):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert type(a) is type(b) and a == b, where


def _same_model(a: ffdem.Model, b: ffdem.Model) -> None:
    """Every attribute of two models equal to the bit, the block system included."""
    assert sorted(vars(a)) == sorted(vars(b))
    for k in vars(a):
        _same(getattr(a, k), getattr(b, k), k)
    _same(a.system.local, b.system.local, "system.local")  # derived from what was stored
    for law_a, law_b in zip(a.laws, b.laws, strict=True):  # Elastic.continuum: compare=False
        assert getattr(law_a, "continuum", None) == getattr(law_b, "continuum", None)


def _same_result(a: ffdem.Result, b: ffdem.Result) -> None:
    """Two solves that gave the same bits in every field (timings aside)."""
    for f in dataclasses.fields(a):
        if f.name in ("timings", "info", "history", "steps"):
            continue
        _same(getattr(a, f.name), getattr(b, f.name), f.name)
    assert (a.info.get("method"), a.info.get("backend")) == (
        b.info.get("method"),
        b.info.get("backend"),
    )


def _rigid() -> ffdem.Model:
    """A rigid wall at georeferenced coordinates: forces at points, a prescribed block."""
    s = ffdem.box_grid((4, 1, 3), (1.0, 0.5, 0.8), origin=(4.5e5, 5.2e6, 120.0))
    m = ffdem.Model(s, ffdem.Elastic(2e9, 1e9))
    base = s.centroids[:, 2] < s.centroids[:, 2].min() + 1e-6
    m.fix(base)
    m.prescribe([s.n_blocks - 1], (1e-4, 0.0, 0.0), dofs=["ux"])
    rng = np.random.default_rng(5)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e4,
                point=s.centroids + 0.1)  # fmt: skip
    return m


def _mixed() -> ffdem.Model:
    """Deformable blocks on rigid ones, Mohr–Coulomb bedding, gravity, a top traction."""
    s = ffdem.box_grid((2, 2, 4), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.25, 1.0))
    up = s.centroids[:, 2] > 1.0
    m.set_deformable(up, E=3e9, nu=0.25)
    bedding = s.contacts.normals[:, 2] > 0.5
    m.set_law(bedding, ffdem.MohrCoulomb(3e9, 1e9, 35.0, cohesion=2e5, tensile_strength=1e5))
    m.fix(~up)
    m.fix(up, ["rx", "ry", "rz", "exx", "eyy"])
    m.prescribe(np.flatnonzero(up)[-1:], (2e-5, 0.0, 0.0), dofs=["ux"])
    m.add_gravity(2500.0)
    m.add_traction(
        s.boundary.normals[:, 2] > 0.5,
        lambda p: np.c_[0 * p[:, 0], 0 * p[:, 0], -1e5 - 1e4 * p[:, 0]],
    )
    return m


def _insitu() -> ffdem.Model:
    """The docs' in-situ column with continuum-calibrated blocks (model.calibration set)."""
    s = ffdem.box_grid((2, 2, 4), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e10, 0.25, 1.0))
    upper = s.centroids[:, 2] > 1.0
    m.set_deformable(upper)
    m.fix(~upper)
    m.fix(upper, ["ux", "uy", "rx", "ry", "rz", "exx", "eyy", "gxy", "gyz", "gxz"])
    m.add_gravity(2500.0)
    k0 = 0.25 / 0.75

    def sigma(p: np.ndarray) -> np.ndarray:
        sv = 2500.0 * 9.81 * (p[:, 2] - 4.0)
        return np.einsum("q,ij->qij", sv, np.diag([k0, k0, 1.0]))

    m.set_initial_stress(sigma)
    m.add_force([s.n_blocks - 1], (0.0, 0.0, -1e5))  # the push, on top of the state
    return m


MODELS = {"rigid": _rigid, "mixed": _mixed, "insitu": _insitu}


def test_model_repr_is_a_short_summary() -> None:
    """The repr names the counts, kinds, laws, supports, total load and in-situ state."""
    m = _mixed()
    text = repr(m)
    assert text.startswith("<Model: 16 blocks, ") and text.endswith(">")
    assert len(text.splitlines()) <= 7 and len(text) < 800
    assert "4 × Rigid()" in text and "12 × ConstantStrain(E=3e+09, nu=0.25)" in text
    assert "MohrCoulomb(kn=3e+09, ks=1e+09, friction_angle=35" in text
    total = m.loads[:, 2].sum()
    assert f"{total:.4g}" in text and "in-situ stress: no" in text
    assert "in-situ stress: yes" in repr(_insitu())
    bare = ffdem.Model(ffdem.box_grid((2, 1, 1), 1.0), ffdem.Elastic(1e9, 1e9))
    assert "supports: none (a floating model)" in repr(bare) and "loads: none" in repr(bare)
    html = m._repr_html_()
    assert html.startswith("<table>") and html.count("<tr>") == len(m.summary())
    assert "12 × ConstantStrain" in html and "<Model" not in html


def test_result_repr_is_a_few_lines_and_the_dataclass_still_works() -> None:
    """The default dataclass repr printed every array (kB for a tiny model); the repr is
    now a few lines, while replace(), equality and frozenness are the dataclass's."""
    r = ffdem.solve(_rigid())
    text = repr(r)
    assert text.startswith("<Result: converged, load factor 1, 1 iteration (method ")
    assert len(text.splitlines()) <= 5 and len(text) < 500
    assert "max |u|" in text and "contacts:" in text and "stick" in text
    assert "<table>" in r._repr_html_() and "converged" in r._repr_html_()
    r2 = dataclasses.replace(r, converged=False)
    assert "NOT converged" in repr(r2) and r2.displacement is r.displacement
    assert r == r and r2 != r
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.converged = False  # type: ignore[misc]
    rd = ffdem.solve(_insitu(), method="direct")
    assert rd.kind_dofs is not None and "kind DOFs: 6 per block" in repr(rd)


@pytest.mark.parametrize("build", [
    lambda: ffdem.box_grid((3, 2, 2), 1.0),
    lambda: ffdem.box_grid((3, 2, 2), 1.0, origin=(6e5, 4e6, 0.0)),  # stored local geometry
    lambda: ffdem.cut_blocks(((0, 0, 0), (2, 1.5, 1)), [ffdem.JointSet(30, 60, 0.7),
                                                        ffdem.JointSet(0, 0, 0.5)]),
], ids=["grid", "georeferenced", "polyhedra"])  # fmt: skip
def test_block_system_pickles_frozen(build) -> None:
    """Its read-only group mappings (MappingProxyType) could not be pickled, nor so any
    model; now the copy has every array, frozen as the original is, and the same
    derived data."""
    s = build()
    c = pickle.loads(pickle.dumps(s))
    _same(s, c)
    _same(s.local, c.local)
    assert c.components[0] == s.components[0] and c.length_scale == s.length_scale
    for group in ("cell_data", "cell_sets", "contact_data"):
        assert isinstance(getattr(c, group), MappingProxyType)
    for fs in (c.contacts, c.boundary):
        for f in dataclasses.fields(fs):
            assert not getattr(fs, f.name).flags.writeable, f.name
    assert not c.centroids.flags.writeable and not c.local.contact_qp.flags.writeable


@pytest.mark.parametrize("name", list(MODELS))
def test_pickled_model_solves_identically(name: str) -> None:
    """pickle.dumps/loads gives the same model; its solve gives the same bits."""
    m = MODELS[name]()
    ref = ffdem.solve(m)
    m.solver_cache  # noqa: B018 -- a cache beside the model, never in the pickle
    c = pickle.loads(pickle.dumps(m))
    _same_model(m, c)
    assert "solver_cache" not in vars(c) and c.solver_cache == {}
    _same_result(ref, ffdem.solve(c))


@pytest.mark.parametrize("name", list(MODELS))
def test_save_load_round_trip_is_exact(name: str, tmp_path) -> None:
    """Model.save / Model.load: every array, law, kind, support, load and the in-situ
    state come back identical, and a solve of the loaded model gives the same bits."""
    m = MODELS[name]()
    ref = ffdem.solve(m)
    path = tmp_path / "model.ffdem"  # any suffix: the name is kept as given
    m.save(path)
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["model.ffdem"]
    back = ffdem.Model.load(path)
    _same_model(m, back)
    assert repr(back) == repr(m)
    _same_result(ref, ffdem.solve(back))
    # The loaded model is a model like any other: its arrays take further edits.
    back.add_force([-1], (1.0, 0.0, 0.0))
    back.save(path)  # saved again over the old file
    assert ffdem.Model.load(path).loads[-1, 0] == back.loads[-1, 0] != m.loads[-1, 0]


def test_polyhedral_model_round_trip(tmp_path) -> None:
    """Polyhedron cells (tuples of face arrays) and per-contact data (joint sets) come
    back as they were, with identical contacts and quadrature."""
    s = ffdem.cut_blocks(((0, 0, 0), (2, 1.5, 1)), [ffdem.JointSet(30, 60, 0.7),
                                                    ffdem.JointSet(0, 0, 0.5)])  # fmt: skip
    assert (
        any(t.startswith("polyhedron") for t, _ in s.mesh_cells) and "joint_set" in s.contact_data
    )
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.set_law(s.contact_data["joint_set"] == 0, ffdem.MohrCoulomb(1e9, 1e9, 30.0, cohesion=1e6))
    m.fix(s.centroids[:, 2] < 0.3)
    m.add_gravity(2600.0)
    m.save(tmp_path / "cut.npz")
    back = ffdem.Model.load(tmp_path / "cut.npz")
    _same_model(m, back)
    for _, conn in back.system.mesh_cells:
        if not isinstance(conn, np.ndarray):
            assert all(not f.flags.writeable for cell in conn for f in cell)
    _same_result(ffdem.solve(m), ffdem.solve(back))


def test_save_file_is_plain_arrays_read_without_pickle(tmp_path) -> None:
    """The format: an .npz of plain arrays and a JSON header, loadable with
    allow_pickle=False (so a file from elsewhere runs no code when loaded)."""
    import json

    m = _mixed()
    m.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz", allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
        assert all(data[k].dtype.kind in "biufU" for k in data.files)
    assert header["format"] == "ffdem.Model" and header["version"] == 1
    assert [law["type"] for law in header["laws"]] == ["Elastic", "MohrCoulomb"]
    assert header["kinds"][1] == {"name": "constant_strain", "params": {"E": 3e9, "nu": 0.25}}
