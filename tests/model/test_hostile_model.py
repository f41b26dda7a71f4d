"""Hostile input to a model: named InputErrors, warnings for loads that do nothing, bad files.

Why these must hold (issue "No silent wrong answer"): a ragged selection or a
string in-situ stress escaped as NumPy's bare ValueError, with no name of the
argument; a load on an empty selection, or only on fixed blocks, gave a
converged answer of zero displacement with no sign that the load had missed;
and a file that is not a saved model must be refused by name, never half read.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import ffdem
from ffdem import InputError


def _model() -> ffdem.Model:
    s = ffdem.box_grid((2, 1, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0, 1])
    return m


RAGGED = [[0, 1], [2]]


@pytest.mark.parametrize("call", [
    lambda m: m.fix(RAGGED),
    lambda m: m.add_force(RAGGED, (0, 0, 1.0)),
    lambda m: m.prescribe(RAGGED, (0, 0, 1e-3)),
    lambda m: m.set_law(RAGGED, ffdem.Elastic(1e9, 1e9)),
    lambda m: m.add_traction(RAGGED, (0, 0, 1.0)),
    lambda m: m.set_deformable(RAGGED, E=1e9, nu=0.2),
], ids=["fix", "add_force", "prescribe", "set_law", "add_traction", "set_deformable"])  # fmt: skip
def test_ragged_selection_is_an_input_error_naming_it(call) -> None:
    """NumPy's 'inhomogeneous shape' ValueError came out bare; now it names the selection."""
    with pytest.raises(InputError, match=r"selection .*ragged sequence \[\[0, 1\], \[2\]\]"):
        call(_model())


@pytest.mark.parametrize("sigma, what", [
    ("geostatic", "must be numbers, got 'geostatic'"),
    (b"xx", "must be numbers"),
    ([[1.0, 0.0], [0.0]], "regular array of numbers"),
    (np.eye(3) * 1j, "must be real numbers, got complex values"),
    (lambda p: "geostatic", r"callable's result\) must be numbers"),
    (lambda p: np.full((len(p), 3, 3), "a"), r"callable's result\) must be real numbers"),
    (np.eye(2), r"\(3, 3\) tensor"),
], ids=["name", "bytes", "ragged", "complex", "call str", "call strs", "shape"])  # fmt: skip
def test_bad_initial_stress_is_an_input_error(sigma, what) -> None:
    """set_initial_stress('geostatic') was a float-conversion ValueError."""
    m = _model()
    with pytest.raises(InputError, match=what):
        m.set_initial_stress(sigma)
    assert not m.has_initial_stress


def _bnd_of(m: ffdem.Model, blocks) -> np.ndarray:
    """Boundary faces owned by ``blocks``."""
    return np.isin(m.system.boundary.blocks, blocks)


@pytest.mark.parametrize("call, what", [
    (lambda m: m.add_force([], (0, 0, -1e5)), "add_force: the selection is empty"),
    (lambda m: m.add_force(np.zeros(6, bool), (0, 0, -1e5)), "add_force: the selection is empty"),
    (lambda m: m.add_traction(np.zeros(m.system.boundary.n_faces, bool), (0, 0, -1e5)),
     "add_traction: the selection is empty"),
    (lambda m: m.add_force([0, 1], (0, 0, -1e5)), "add_force: every loaded block"),
    (lambda m: m.add_traction(_bnd_of(m, [0]), (0, 0, -1e5)), "add_traction: every loaded block"),
], ids=["force []", "force empty mask", "traction empty mask", "force on fixed",
        "traction on fixed"])  # fmt: skip
def test_load_that_moves_nothing_warns_at_the_call(call, what) -> None:
    """The solve of such a model converges to zero displacement: the warning, at the
    user's own line, is the only sign the load missed."""
    m = _model()
    with pytest.warns(UserWarning, match=what) as rec:
        call(m)
    assert Path(rec[0].filename).resolve() == Path(__file__).resolve()
    m.add_force([5], (0, 0, 0.0))  # a zero force on a free block: no warning, no load
    r = ffdem.solve(m)
    assert r.converged and np.all(r.displacement == 0.0)


def test_gravity_on_a_fully_fixed_model_warns() -> None:
    m = _model()
    m.fix(np.arange(6))
    with pytest.warns(UserWarning, match="add_gravity: every loaded block"):
        m.add_gravity(2500.0)


def test_loads_that_move_something_do_not_warn() -> None:
    """No warning where the load reaches a free DOF: a free block, a block fixed only in
    part, a deformable block whose strains stay free while its rigid DOFs are fixed."""
    m = _model()
    m.fix([2], ["ux", "uy"])
    m.prescribe([3], (0, 0, 1e-4))  # translations prescribed, rotations free
    m.set_deformable([0], E=1e9, nu=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m.add_force([2, 3], (0, 0, -1e5))
        m.add_force([0], (0, 0, -1e5), point=m.system.centroids[0] + 0.4)  # strains it
        m.add_traction(_bnd_of(m, [0, 5]), (0, 0, -1e5))
        m.add_gravity(2500.0)
    m.fix([0], "strain")  # now block 0 is held in all 12 DOFs
    with pytest.warns(UserWarning, match="every loaded block"):
        m.add_force([0], (0, 0, -1e5))
    assert m.fully_constrained().tolist() == [True, True, False, False, False, False]


# -- files ---------------------------------------------------------------------------------


def _saved(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    m = _model()
    m.set_deformable([4, 5], E=1e9, nu=0.2)
    m.add_gravity(2500.0)
    p = tmp_path / "m.npz"
    m.save(p)
    with np.load(p) as data:
        return p, {k: data[k] for k in data.files}


def _write(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def _header(arrays: dict[str, np.ndarray]) -> dict:
    return json.loads(str(arrays["header"]))


def _with_header(arrays: dict[str, np.ndarray], header: dict) -> dict[str, np.ndarray]:
    return {**arrays, "header": np.str_(json.dumps(header))}


def test_load_refuses_what_is_not_a_saved_model(tmp_path) -> None:
    """Missing, a folder, empty, random bytes, a bare .npy, another .npz: each an
    InputError naming the file."""
    cases = {
        "missing.npz": None,
        "empty.npz": b"",
        "random.npz": np.random.default_rng(1).bytes(300),
        "text.npz": b"not a model\n",
    }
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(InputError, match=re.escape(str(p))):
            ffdem.Model.load(p)
    with pytest.raises(InputError, match="is not a file"):
        ffdem.Model.load(tmp_path)
    np.save(tmp_path / "bare.npy", np.arange(3.0))
    with pytest.raises(InputError, match="not a saved ffdem model"):
        ffdem.Model.load(tmp_path / "bare.npy")
    other = _write(tmp_path / "other.npz", {"x": np.arange(3.0)})
    with pytest.raises(InputError, match="other.npz is not a saved ffdem model .no ffdem header"):
        ffdem.Model.load(other)
    with pytest.raises(InputError, match="path must be a file path"):
        ffdem.Model.load(3)  # type: ignore[arg-type]


def test_load_names_what_was_tampered_with(tmp_path) -> None:
    """A saved file changed by hand: the message names the array, law or kind."""
    p, arrays = _saved(tmp_path)
    h = _header(arrays)
    bad_law = {**h, "laws": [{"type": "Elastic", "kn": -1.0, "ks": 1e9, "continuum": None}]}
    bad_index = {**arrays, "model.kind_index": np.full(6, 7, dtype=np.int64)}
    short = {**arrays, "model.loads": np.zeros((5, 6))}
    cases = [
        (_with_header(arrays, {**h, "version": 99}), "format version 99"),
        (_with_header(arrays, {**h, "format": "x"}), "header is not ffdem's"),
        ({**arrays, "header": np.str_("{not json")}, "not valid JSON"),
        (_with_header(arrays, bad_law), "law 0: kn must be positive"),
        (_with_header(arrays, {**h, "laws": [{"type": "Plastic"}]}), "law 0: not a joint law"),
        (
            _with_header(arrays, {**h, "kinds": [{"name": "wobbly", "params": {}}]}),
            "kind 0: block kind 'wobbly' is not registered",
        ),
        (bad_index, "model.kind_index refers past the 2 stored entries"),
        (short, r"model.loads has shape \(5, 6\), expected \(6, 6\)"),
        (
            {k: v for k, v in arrays.items() if k != "system.contacts.qp_face"},
            "'contacts.qp_face' is missing",
        ),
        (
            {**arrays, "system.contacts.pairs": arrays["system.contacts.pairs"] + 100},
            r"contacts.pairs holds indices outside \[0, 6\)",
        ),
        (
            {**arrays, "system.centroids": arrays["system.centroids"] * np.nan},
            "centroids holds non-finite values",
        ),
        (
            {**arrays, "model.fixed": arrays["model.fixed"].astype(float)},
            "model.fixed has dtype float64",
        ),
    ]
    for i, (tampered, what) in enumerate(cases):
        q = _write(tmp_path / f"t{i}.npz", tampered)
        with pytest.raises(InputError, match=what) as exc:
            ffdem.Model.load(q)
        assert str(q) in str(exc.value)


def test_save_refuses_bad_paths_and_names_what_it_leaves_out(tmp_path) -> None:
    m = _model()
    with pytest.raises(InputError, match="does not exist"):
        m.save(tmp_path / "no" / "m.npz")
    with pytest.raises(InputError, match="is a folder"):
        m.save(tmp_path)
    with pytest.raises(InputError, match="path must be a file path"):
        m.save(None)  # type: ignore[arg-type]
    m.note = "by hand"  # type: ignore[attr-defined]
    with pytest.warns(UserWarning, match=r"attributes \['note'\] .* not saved"):
        m.save(tmp_path / "m.npz")
    assert not hasattr(ffdem.Model.load(tmp_path / "m.npz"), "note")
    s = ffdem.box_grid((1, 1, 2), 1.0)
    objects = ffdem.Model(
        type(s)(
            **{
                **{f: getattr(s, f) for f in s.__dataclass_fields__},
                "cell_data": {"tag": np.array([object(), object()])},
            }
        ),  # fmt: skip
        ffdem.Elastic(1e9, 1e9),
    )
    with pytest.raises(InputError, match="cell_data.0 holds Python objects"):
        objects.save(tmp_path / "o.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # no temporary left


def test_load_refuses_a_crafted_header_before_allocating(tmp_path) -> None:
    """A saved model whose array header claims 10¹² entries must be an InputError read
    from the headers, not numpy's MemoryError (the hostile class the checkpoint loader
    already guarded against; both now share ffdem.npz)."""
    import zipfile

    import ffdem

    s = ffdem.box_grid((2, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    good = tmp_path / "m.npz"
    m.save(good)
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "model.loads.npy":  # claims 10¹² × 6 float64
                head = {"descr": "<f8", "fortran_order": False, "shape": (10**12, 6)}
                data = _npy_with_header(head, data)
            zout.writestr(info, data)
    try:
        ffdem.Model.load(bad)
    except ffdem.InputError as err:
        assert "claims shape" in str(err) and "model.loads" in str(err)
    else:
        raise AssertionError("a crafted header was loaded")


def _npy_with_header(head: dict, data: bytes) -> bytes:
    """``data`` (a whole .npy member) with its header replaced by ``head``."""
    import io

    import numpy as np

    old = io.BytesIO(data)
    np.lib.format.read_magic(old)
    np.lib.format.read_array_header_1_0(old)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, head)
    return buf.getvalue() + old.read()
