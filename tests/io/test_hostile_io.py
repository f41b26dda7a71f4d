"""Hostile output calls: unwritable folders, results of other models, stale series.

Found by a hostile test run: a VTU or PVD path in a folder that takes no file
(root passes ``os.access`` everywhere) was a bare ``FileNotFoundError``; a result
of another model with the same block and contact counts was written silently
on the wrong geometry; a second, shorter ``write_pvd`` to the same path left the
first series' extra step files on disk.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import ffdem

#: A folder that exists but refuses new files even to root (Linux).
NO_FILES = Path("/proc")
needs_proc = pytest.mark.skipif(not NO_FILES.is_dir(), reason="needs Linux /proc")


def _model(law, shape=(3, 2, 2), spacing=1.0, face_points=3) -> ffdem.Model:
    s = ffdem.box_grid(shape, spacing, face_points=face_points)
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (1e4, 0, -1e4))
    return m


ELASTIC = ffdem.Elastic(1e9, 1e9)
COULOMB = ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e5, tensile_strength=1e5)


@pytest.fixture(scope="module")
def solved():
    m = _model(ELASTIC)
    return m, ffdem.solve(m)


@needs_proc
@pytest.mark.parametrize("writer", ["write_vtu", "write_pvd", "write_pvtu"])
def test_output_in_a_folder_that_takes_no_file_is_an_input_error(solved, writer) -> None:
    """Would fail before the fix: /proc exists and os.access says writable (root), so
    the writer went on and meshio raised a bare FileNotFoundError."""
    m, r = solved
    write = getattr(ffdem, writer)
    with pytest.raises(ffdem.InputError, match=r"cannot create a file in the directory '/proc'"):
        write(NO_FILES / "out", m, [r] if writer == "write_pvd" else r)


def test_missing_parent_folder_is_named(solved, tmp_path) -> None:
    """Guards the fix: a missing folder is named (it was, and stays, an InputError)."""
    m, r = solved
    with pytest.raises(ffdem.InputError, match=rf"its directory '{tmp_path / 'no'}' does not"):
        ffdem.write_vtu(tmp_path / "no" / "out.vtu", m, r)


def test_step_folder_that_is_a_file_is_refused_before_writing(solved, tmp_path) -> None:
    """Would fail before the fix: mkdir of <stem>_steps raised a bare FileExistsError."""
    m, r = solved
    (tmp_path / "s_steps").write_text("not a folder")
    with pytest.raises(ffdem.InputError, match="step folder .*s_steps' is a file"):
        ffdem.write_pvd(tmp_path / "s.pvd", m, [r])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s_steps"]


@pytest.mark.parametrize(
    "other",
    [
        lambda: _model(ELASTIC, shape=(2, 3, 2)),  # 12 blocks, 20 contacts: the same counts
        lambda: _model(ELASTIC, spacing=1.1),
        lambda: _model(ffdem.Elastic(2e9, 1e9)),
    ],
    ids=["other-shape", "other-spacing", "other-law"],
)
def test_elastic_result_of_another_model_with_the_same_counts_is_refused(
    solved, other, tmp_path
) -> None:
    """Would fail before the fix: only the block and contact counts were compared, so
    the displacements were drawn on the wrong blocks (and the point tractions silently
    left out). Now its DOFs must give its own contact stresses on this model's joints."""
    _, r = solved
    m = other()
    assert (m.system.n_blocks, m.system.contacts.n_contacts) == (12, 20)
    with pytest.raises(ffdem.InputError, match="result does not belong to this model"):
        ffdem.write_vtu(tmp_path / "x", m, r)
    with pytest.raises(ffdem.InputError, match=r"results\[1\] does not belong"):
        ffdem.write_pvd(tmp_path / "x", m, [ffdem.solve(m), r], times=[0, 1])
    assert list(tmp_path.iterdir()) == []  # refused before any file


def test_result_of_the_same_blocks_under_other_loads_is_written(solved, tmp_path) -> None:
    """Guards the fix: staged models share the blocks but not the loads or supports
    (docs/nonlinear.md); their results must still be written with either model."""
    m, r = solved
    live = _model(ELASTIC)
    live.add_force([6], (5e4, 0.0, 0.0))
    live.fix([7])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        blocks, _ = ffdem.write_vtu(tmp_path / "x", live, r)
    assert blocks.exists()


def test_result_with_another_count_of_contact_points_is_refused(tmp_path) -> None:
    """Would fail before the fix: a nonlinear result with 4 x 4 points per face written on
    a model with 3 x 3 (same blocks and contacts) silently lost its point states."""
    r = ffdem.solve(_model(COULOMB, face_points=4), steps=2)
    with pytest.raises(ffdem.InputError, match="point_state has 320 contact points, the model 180"):
        ffdem.write_vtu(tmp_path / "x", _model(COULOMB), r)


def test_nonlinear_result_on_other_laws_warns_and_on_other_geometry_is_refused(tmp_path) -> None:
    """A nonlinear result may legally meet other laws on its own blocks (a stage solved
    before set_law): a UserWarning, and the point tractions, which its DOFs do not give
    under the new laws, are not written. On another geometry with the same counts it is
    refused outright by the block system's digest (it was only a warning before the
    digest existed)."""
    r = ffdem.solve(_model(COULOMB), steps=2)
    m = _model(COULOMB)
    m.set_law(np.ones(m.system.contacts.n_contacts, dtype=bool), ffdem.MohrCoulomb(
        3e9, 3e9, 30, cohesion=1e5, tensile_strength=1e5))  # fmt: skip
    with pytest.warns(UserWarning, match="result does not belong to this model"):
        ffdem.write_vtu(tmp_path / "x", m, r)
    with pytest.raises(ffdem.InputError, match="another block system"):
        ffdem.write_vtu(tmp_path / "y", _model(COULOMB, spacing=1.1), r)


def test_shorter_series_removes_the_stale_step_files(solved, tmp_path) -> None:
    """Would fail before the fix: step_0002*.vtu of the first (3-step) series stayed in
    s_steps/ after a 2-step series was written to the same path. Files of other names
    in the folder are left alone."""
    m, r = solved
    folder = tmp_path / "s_steps"
    ffdem.write_pvd(tmp_path / "s.pvd", m, [r, r, r], times=[0, 1, 2])
    keep = ["notes.txt", "step_0002.vtu.bak", "my_step_0005.vtu", "step_02.vtu"]
    for name in keep:
        (folder / name).write_text("the user's")
    ffdem.write_pvd(tmp_path / "s.pvd", m, [r, r], times=[0, 1])
    steps = [f"step_{i:04d}{k}.vtu" for i in range(2) for k in ("", "_contacts", "_points")]
    assert sorted(p.name for p in folder.iterdir()) == sorted(steps + keep)
    listed = (tmp_path / "s.pvd").read_text()
    assert "step_0001.vtu" in listed and "step_0002" not in listed


def test_result_carries_the_digest_of_its_block_system(tmp_path) -> None:
    """A result of another block system with the same counts is refused by its geometry
    digest even where its contact stresses cannot be re-evaluated (deformable blocks),
    which the other checks let through."""
    import numpy as np

    import ffdem

    def model(h: float) -> ffdem.Model:
        s = ffdem.box_grid((2, 1, 2), h)
        m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
        m.set_deformable(E=1e9, nu=0.2)
        m.fix(s.centroids[:, 2] < h)
        m.add_gravity(2000.0)
        return m

    a, b = model(1.0), model(1.1)
    r = ffdem.solve(a, method="direct")
    assert r.system_digest == a.system.digest != b.system.digest
    ffdem.write_vtu(tmp_path / "ok.vtu", a, r)
    try:
        ffdem.write_vtu(tmp_path / "bad.vtu", b, r)
    except ffdem.InputError as err:
        assert "another block system" in str(err)
    else:
        raise AssertionError("a result of another block system was written")
    assert np.all(np.isfinite(r.displacement))
