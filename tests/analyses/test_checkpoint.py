"""Checkpoints: resume = the uninterrupted run; contents and paths validated (issue 16, 2/3/8/9).

The checkpoint stored Δλ before its 1.5× growth, so a resumed run took other
steps (λ 0.333, 0.521, 0.802 instead of 0.396, 0.677) and ended 2.8e-6 away
on a path-dependent layer; a file with lam = 1.5, NaN DOFs or another load
case was accepted; corrupt files gave BadZipFile / EOFError / KeyError /
ValueError; a bad checkpoint path gave a bare OSError after the first step.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ffdem
from ffdem import InputError
from ffdem.analyses import checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import ckpt_run  # noqa: E402  (the subprocess script doubles as the model definition)

HERE = Path(__file__).resolve().parents[1]  # tests/, where the helper scripts are


class _Stop(Exception):
    pass


def _interrupted(ck: Path, after: int) -> None:
    """Run with checkpoints and stop (an exception from the callback) after ``after`` steps.

    The callback of step k runs before step k's checkpoint: stopping in step
    ``after + 1`` leaves the checkpoint of step ``after``.
    """

    def stop(record, *_):
        if record["step"] == after + 1:
            raise _Stop

    with pytest.raises(_Stop):
        ffdem.solve(ckpt_run.layer(), steps=ckpt_run.STEPS, tangent="full", checkpoint=ck,
                    callback=stop)  # fmt: skip


@pytest.fixture(scope="module")
def whole() -> ffdem.Result:
    return ckpt_run.run()


@pytest.mark.parametrize("after", [1, 2, 3, 4])
def test_resume_takes_the_steps_of_the_uninterrupted_run(tmp_path, whole, after) -> None:
    """Resumed after k steps: the same λ sequence as the rest of the whole run, and the
    same DOFs to 1e-12 (the checkpoint holds the Δλ the next step uses, after growth)."""
    ck = tmp_path / "run.npz"
    _interrupted(ck, after)
    resumed = ckpt_run.run(resume=ck)
    lam_whole = [h["load_factor"] for h in whole.history]
    lam_resumed = [h["load_factor"] for h in resumed.history]
    np.testing.assert_allclose(lam_resumed, lam_whole[after:], rtol=1e-14)
    assert [h["step"] for h in resumed.history] == list(range(after + 1, len(lam_whole) + 1))
    scale = np.abs(whole.dofs).max()
    assert np.abs(resumed.dofs - whole.dofs).max() <= 1e-12 * scale


def _tampered(tmp_path: Path, **changes) -> Path:
    ck = tmp_path / "run.npz"
    _interrupted(ck, 2)
    with np.load(ck) as d:
        data = {k: d[k] for k in d.files}
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v(data[k]) if callable(v) else v
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    return bad


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"lam": 1.5}, "lam"),  # came back as converged at λ = 1.5
        ({"lam": -0.1}, "lam"),
        ({"dofs": lambda d: np.full_like(d, np.nan)}, "dofs"),  # gave a NaN result
        ({"plastic": lambda p: np.full_like(p, np.inf)}, "plastic"),
        ({"dlam": 0.0}, "dlam"),  # looped forever
        ({"dlam": np.nan}, "dlam"),
        ({"step": -1}, "step"),
        ({"step": 2.5}, "step"),
        ({"version": 1}, "version"),
        ({"fp_loads": np.str_("0" * 64)}, "loads"),
        ({"dofs": np.zeros(12)}, "dofs"),
        ({"failed": lambda f: f.astype(float)}, "failed"),
        ({"lam": None}, "missing"),
        ({"fp_geometry": None}, "missing"),
    ],
)
def test_tampered_checkpoint_is_refused_naming_what(tmp_path, changes, match) -> None:
    """Each field is validated on load; the InputError names the field or the part."""
    bad = _tampered(tmp_path, **changes)
    with pytest.raises(InputError, match=match):
        ckpt_run.run(resume=bad)


@pytest.mark.parametrize(
    ("edit", "part"),
    [
        (lambda m: m.add_force([5], (1.0, 0, 0)), "loads"),  # another load case, same sizes
        (lambda m: m.fix([6]), "supports"),
        (lambda m: m.set_law([0], ffdem.MohrCoulomb(2e9, 1e9, 31, cohesion=2e4)), "laws"),
    ],
)
def test_checkpoint_of_another_model_names_the_part(tmp_path, edit, part) -> None:
    """Same sizes, other loads / supports / laws: the fingerprint part that differs is named."""
    ck = tmp_path / "run.npz"
    _interrupted(ck, 2)
    m = ckpt_run.layer()
    edit(m)
    with pytest.raises(InputError, match=f"different model.*{part}"):
        ffdem.solve(m, steps=ckpt_run.STEPS, tangent="full", resume=ck)


def test_checkpoint_of_another_geometry_is_refused(tmp_path) -> None:
    """A grid of other spacing (same counts) differs in geometry."""
    ck = tmp_path / "run.npz"
    _interrupted(ck, 2)
    m = ckpt_run.layer()
    other = ffdem.Model(ffdem.box_grid((3, 2, 2), 1.1), m.laws[0])
    other.fix(other.system.cell_sets["boundary-z"])
    other.add_force(other.system.cell_sets["boundary+z"], (5e4, 1e4, -1e5))
    with pytest.raises(InputError, match="geometry"):
        ffdem.solve(other, steps=ckpt_run.STEPS, tangent="full", resume=ck)


@pytest.mark.parametrize("kind", ["empty", "truncated", "random", "missing", "directory", "text"])
def test_corrupt_resume_file_is_input_error(tmp_path, kind) -> None:
    """Truncated (BadZipFile), empty (EOFError), random bytes (ValueError), a folder."""
    ck = tmp_path / "run.npz"
    _interrupted(ck, 2)
    bad = tmp_path / "bad.npz"
    raw = ck.read_bytes()
    if kind == "empty":
        bad.write_bytes(b"")
    elif kind == "truncated":
        bad.write_bytes(raw[: len(raw) // 2])
    elif kind == "random":
        bad.write_bytes(np.random.default_rng(0).bytes(4000))
    elif kind == "text":
        bad.write_text("lam=0.5\n")
    elif kind == "directory":
        bad.mkdir()
    with pytest.raises(InputError, match="resume"):
        ckpt_run.run(resume=bad)


@pytest.mark.parametrize("kind", ["missing directory", "file as parent", "directory as path"])
def test_bad_checkpoint_path_fails_before_the_first_step(tmp_path, kind) -> None:
    """The path is checked before any step: the callback never runs."""
    (tmp_path / "afile").write_text("x")
    path = {
        "missing directory": tmp_path / "nope" / "run.npz",
        "file as parent": tmp_path / "afile" / "run.npz",
        "directory as path": tmp_path,
    }[kind]
    steps = []
    with pytest.raises(InputError, match="checkpoint"):
        ffdem.solve(ckpt_run.layer(), steps=4, checkpoint=path,
                    callback=lambda *a: steps.append(1))  # fmt: skip
    assert steps == []


def test_checkpoint_write_is_atomic_and_leaves_no_temporary(tmp_path) -> None:
    """After a run only the checkpoint is in its folder (temporaries renamed or removed)."""
    ck = tmp_path / "run.npz"
    ckpt_run.run(checkpoint=ck)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]
    m = ckpt_run.layer()
    zeros = np.zeros(72)  # the starting loads and DOFs of a solve that is not staged
    fp = checkpoint.fingerprint(m, m.loads, (zeros, zeros))
    cp = checkpoint.load(ck, fp, 72, len(m.system.contacts.qp_weights))
    assert cp.lam == 1.0 and cp.step == ckpt_run.STEPS  # steps=N: N steps where none fails


def test_sigkill_at_random_points_then_resume_matches_uninterrupted(tmp_path, whole) -> None:
    """Fault injection: a real SIGKILL of a subprocess at random instants of its run
    (seeded), then a resume from whatever checkpoint survived; the final DOFs equal
    the uninterrupted run's to 1e-12. Atomic writes mean the checkpoint is always
    whole; validation means a resume either continues the same run or refuses."""
    rng = np.random.default_rng(16)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), str(HERE)])}
    scale = np.abs(whole.dofs).max()
    killed = 0
    for trial in range(3):
        ck = tmp_path / f"run{trial}.npz"
        out = tmp_path / f"out{trial}.npy"
        p = subprocess.Popen([sys.executable, str(HERE / "ckpt_run.py"), str(out), str(ck)],
                             env=env)  # fmt: skip
        t_end = time.monotonic() + 120
        while not ck.exists() and p.poll() is None and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(float(rng.uniform(0.0, 0.6)))  # a random point of the run
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            killed += 1
        p.wait(timeout=60)
        assert ck.exists()
        r = subprocess.run([sys.executable, str(HERE / "ckpt_run.py"), str(out), str(ck),
                            str(ck)], env=env, timeout=300, check=True)  # fmt: skip
        assert r.returncode == 0
        assert np.abs(np.load(out) - whole.dofs).max() <= 1e-12 * scale
    assert killed >= 1  # at least one run was really killed mid-way


@pytest.mark.parametrize("after", [1, 3])
def test_resume_with_the_secant_predictor_takes_the_uninterrupted_steps(tmp_path, after) -> None:
    """With predictor="secant" a step starts from the last two converged states: the
    checkpoint keeps the one before (prev_lam, prev_dofs), so the resumed run starts its
    first step from the same prediction and repeats the uninterrupted run's iterations,
    λ sequence and DOFs (to 1e-12); a file without them resumes from a plain start and
    still ends at the same equilibrium (to the solve's tolerance), and a tampered
    previous state is an InputError naming it."""
    kw = {"steps": ckpt_run.STEPS, "tangent": "auto", "predictor": "secant"}
    whole = ffdem.solve(ckpt_run.layer(), **kw)
    ck = tmp_path / "run.npz"

    def stop(record, *_):
        if record["step"] == after + 1:
            raise _Stop

    with pytest.raises(_Stop):
        ffdem.solve(ckpt_run.layer(), checkpoint=ck, callback=stop, **kw)
    with np.load(ck) as d:
        assert "prev_dofs" in d.files and float(d["prev_lam"]) < float(d["lam"])
    resumed = ffdem.solve(ckpt_run.layer(), resume=ck, **kw)
    its = [h["iterations"] for h in whole.history]
    assert [h["iterations"] for h in resumed.history] == its[after:]
    lam_whole = [h["load_factor"] for h in whole.history]
    np.testing.assert_allclose([h["load_factor"] for h in resumed.history], lam_whole[after:],
                               rtol=1e-14)  # fmt: skip
    scale = np.abs(whole.dofs).max()
    assert np.abs(resumed.dofs - whole.dofs).max() <= 1e-12 * scale
    # Without the previous state (a file written before it was kept): a plain start.
    with np.load(ck) as d:
        data = {k: d[k] for k in d.files if not k.startswith("prev_")}
    old = tmp_path / "old.npz"
    np.savez(old, **data)
    plain = ffdem.solve(ckpt_run.layer(), resume=old, **kw)
    assert plain.load_factor == 1.0
    assert np.abs(plain.dofs - whole.dofs).max() <= 1e-6 * scale
    for bad, match in (({"prev_lam": 2.0}, "prev_lam"), ({"prev_dofs": np.zeros(3)}, "prev_dofs")):
        t = tmp_path / "bad.npz"
        np.savez(t, **{**data, "prev_lam": 0.0, "prev_dofs": whole.dofs.ravel() * 0, **bad})
        with pytest.raises(InputError, match=match):
            ffdem.solve(ckpt_run.layer(), resume=t, **kw)


def test_staged_checkpoint_ignores_rounding_of_the_free_starting_dofs(tmp_path) -> None:
    """A staged solve's fingerprint covers its starting DOFs on the constrained DOFs only:
    a resume whose ``initial`` differs in the free DOFs by rounding (as the same stage
    solved on another partition does) is accepted and finishes as the uninterrupted run,
    while a start that moves a prescribed DOF is another model (its loads differ)."""
    m = ckpt_run.layer()
    s = m.system
    first = ffdem.solve(m, steps=2, tangent="full")
    m.add_force(s.cell_sets["boundary+z"], (2e3, 0.0, 0.0))
    whole = ffdem.solve(m, steps=4, tangent="full", initial=first)
    ck = tmp_path / "staged.npz"

    def stop(record: dict, *_: object) -> None:
        if record["step"] == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ffdem.solve(m, steps=4, tangent="full", initial=first, checkpoint=ck, callback=stop)
    rounded = dataclasses.replace(first, displacement=first.displacement * (1 + 2**-50))
    assert not np.array_equal(rounded.displacement, first.displacement)
    again = ffdem.solve(m, steps=4, tangent="full", initial=rounded, resume=ck)
    assert again.history[0]["step"] == 3
    scale = np.abs(whole.dofs).max()
    assert np.abs(again.dofs - whole.dofs).max() <= 1e-10 * scale
    fixed = np.flatnonzero(m.constrained.any(axis=1))[0]
    moved = first.displacement.copy()
    moved[fixed, 0] = 1e-6
    other = dataclasses.replace(first, displacement=moved)
    with pytest.raises(InputError, match="loads differ"):
        ffdem.solve(m, steps=4, tangent="full", initial=other, resume=ck)
