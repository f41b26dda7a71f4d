"""Hostile solve options and checkpoint files: each an InputError before any work.

Found by a hostile test run: ``solve(model, mehtod="direct")`` listed the valid
options without ``method``/``steps``/``tol`` and suggested nothing; a checkpoint
in a folder that takes no file (root passes ``os.access`` everywhere) was a bare
``FileNotFoundError`` after the first converged step; a checkpoint whose array
header claims 10^12 entries was a bare ``MemoryError``.
"""

from __future__ import annotations

import io
import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import ffdem
from ffdem.analyses import checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import ckpt_run  # noqa: E402  (the checkpointed Newton model of test_checkpoint.py)

#: A folder that exists but refuses new files even to root (Linux).
NO_FILES = Path("/proc")


def _elastic() -> ffdem.Model:
    m = ffdem.Model(ffdem.box_grid((1, 1, 2), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([1], (0.0, 0.0, -1e3))
    return m


@pytest.mark.parametrize(
    ("kw", "meant"),
    [({"mehtod": "direct"}, "method"), ({"stpes": 4}, "steps"), ({"tols": 1e-9}, "tol")],
)
def test_misspelled_solve_parameter_is_suggested(kw, meant) -> None:
    """Would fail before the fix: method, steps and tol are solve's own parameters, so
    the unknown-keyword check (parse_analysis_options) neither listed nor suggested them."""
    with pytest.raises(ffdem.InputError, match=f"did you mean '{meant}'") as err:
        ffdem.solve(_elastic(), **kw)
    listed = str(err.value).split("(valid: ")[1]
    for name in ("method", "steps", "tol", "maxiter"):
        assert f" {name}," in f" {listed.replace(')', ',')}"


def test_every_misspelled_keyword_gets_its_suggestion() -> None:
    """Would fail before the fix: only the first unknown name got a suggestion."""
    with pytest.raises(ffdem.InputError) as err:
        ffdem.solve(_elastic(), mehtod="direct", tols=1e-9, zzzz=1)
    msg = str(err.value)
    assert "'mehtod': did you mean 'method'?" in msg and "'tols': did you mean 'tol'?" in msg
    assert "zzzz'" in msg


def test_solve_parameter_names_are_not_taken_as_options() -> None:
    """Guards the fix: listing method/steps/tol does not make the options parser accept them."""
    from ffdem.analyses.options import parse_analysis_options

    with pytest.raises(ffdem.InputError, match=r"unknown solve options \['steps'\]"):
        parse_analysis_options({"steps": 3})


@pytest.mark.skipif(not NO_FILES.is_dir(), reason="needs Linux /proc")
def test_checkpoint_in_a_folder_that_takes_no_file_fails_before_the_first_step() -> None:
    """Would fail before the fix: os.access('/proc', W_OK) is True for root, so the
    check passed and the first checkpoint write raised a bare FileNotFoundError after
    a converged step (the callback ran)."""
    steps: list[int] = []
    with pytest.raises(ffdem.InputError, match=r"checkpoint .*cannot create a file in .*/proc"):
        ffdem.solve(ckpt_run.layer(), steps=4, checkpoint=NO_FILES / "run.npz",
                    callback=lambda *a: steps.append(1))  # fmt: skip
    assert steps == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anyway")
def test_checkpoint_in_a_read_only_folder_is_refused(tmp_path) -> None:
    """Would fail before the fix only for root; kept for non-root runs: a folder without
    write permission is refused by trying, as for root."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(ffdem.InputError, match="cannot create a file"):
            checkpoint.check_path(ro / "run.npz")
    finally:
        ro.chmod(0o700)


def test_path_check_leaves_nothing_behind(tmp_path) -> None:
    """Guards the fix: the probe file that proves a folder writable is removed again."""
    (tmp_path / "keep").write_text("x")
    assert checkpoint.check_path(tmp_path / "run.npz") == tmp_path / "run.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep"]


def _huge_member(name: str, shape: tuple[int, ...]) -> bytes:
    """A ``.npy`` member whose header claims ``shape`` float64 but holds 8 bytes."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + b"\0" * 8


@pytest.mark.parametrize("key", ["dofs", "plastic", "lam", "fp_loads"])
def test_checkpoint_header_claiming_1e12_entries_is_refused_unread(tmp_path, key) -> None:
    """Would fail before the fix: np.load allocated the 10^12 entries the crafted header
    claims (a bare MemoryError); now every header is checked against the model's sizes
    before any array is read, and the InputError names the array."""
    good = tmp_path / "good.npz"
    ffdem.solve(ckpt_run.layer(), steps=2, tangent="full", checkpoint=good)
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            if info.filename == f"{key}.npy":
                dst.writestr(info.filename, _huge_member(key, (10**12,)))
            else:
                dst.writestr(info, src.read(info))
    with pytest.raises(ffdem.InputError, match=rf"not a checkpoint of this model: {key} has shape"):
        ffdem.solve(ckpt_run.layer(), steps=2, tangent="full", resume=bad)
