"""The package stands alone: command line, version, metadata, documented options.

`scripts/check_wheel.sh` (run by `.ci/run`) checks an installed wheel away
from the source tree; these tests check the same promises from the checkout.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import ffdem
from ffdem import cli

tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11
ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ffdem", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_version_has_one_source() -> None:
    # Why: __version__ was hard-coded apart from pyproject.toml.
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "ffdem.__version__"}
    out = run_cli("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"ffdem {ffdem.__version__}"


def test_metadata_license_and_typing_marker() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["authors"] == [{"name": "the ffdem developers"}]
    # Why: the license as an SPDX expression (PEP 639); the table form and a license
    # classifier beside it are deprecated and made every build warn.
    assert meta["license"] == "BSD-3-Clause" and meta["license-files"] == ["LICENSE"]
    assert not any(c.startswith("License ::") for c in meta["classifiers"])
    assert meta["keywords"]
    assert "BSD 3-Clause" in (ROOT / "LICENSE").read_text()
    assert "the ffdem developers" in (ROOT / "LICENSE").read_text()
    assert (ROOT / "ffdem" / "py.typed").is_file()
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in pyproject["tool"]["setuptools"]["package-data"]["ffdem"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["validate", "boussinesq", "--ladder", "7,x"], "'x' in '7,x' is not a block count"),
        (["validate", "boussinesq", "--ladder", "8"], "must be odd and ≥ 3, got 8"),
        (["validate", "boussinesq", "--n", "x"], "invalid int value"),
        (["validate", "boussinesq", "--n", "8", "--out", "/nonexistent/x"], "odd and ≥ 3"),
        (["validate", "nosuchcase"], "invalid choice"),
        (["bench", "--sizes", "7"], "invalid choice"),
        (["bench", "--repeat", "x"], "invalid int value"),
        (["nosuchcommand"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(args, message) -> None:
    # Why: `--ladder 7,x` gave a traceback (issue 15).
    out = run_cli(*args)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr


def test_help_of_every_command() -> None:
    for args in (["--help"], ["bench", "--help"], ["validate", "boussinesq", "--help"]):
        out = run_cli(*args)
        assert out.returncode == 0 and "usage: ffdem" in out.stdout
    assert "--explicit" in run_cli("bench", "--help").stdout


def test_budget_of_make_validate_matches_the_help() -> None:
    # Why: the Makefile said --budget 130 while --help and the docs said 160.
    make = re.search(r"--budget (\d+)", (ROOT / "Makefile").read_text()).group(1)
    helptext = " ".join(run_cli("validate", "boussinesq", "--help").stdout.split())  # unwrap
    assert f"make validate uses {make}" in helptext
    assert f"`make validate` uses {make}" in (ROOT / "docs" / "validation.md").read_text()
    assert "uses 160" not in helptext


def test_validate_without_matplotlib_says_what_to_install(monkeypatch, capsys) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "matplotlib" else real(name, *a),
    )
    with pytest.raises(SystemExit) as exc:
        cli.main(["validate", "boussinesq", "--n", "7"])
    assert exc.value.code == 1
    assert "pip install 'ffdem[report]'" in capsys.readouterr().err


def test_every_solve_option_is_documented() -> None:
    # Why: help(ffdem.solve) and docs/solving.md must list every option of every method.
    from ffdem.analyses import explicit
    from ffdem.analyses.options import COMMON_KEYWORDS, NEWTON_KEYWORDS
    from ffdem.solvers.registry import REGISTRY

    text = (ROOT / "docs" / "solving.md").read_text()
    table = text[text.index("## Every option, by method") : text.index("## The `Result`")]
    names = set(COMMON_KEYWORDS) | set(NEWTON_KEYWORDS) | explicit.Options.keywords()
    for entry in REGISTRY.values():
        names |= set(entry.keywords)
    missing = sorted(n for n in names if f"`{n}`" not in table and f"`{n}(" not in table)
    assert not missing, f"options missing from docs/solving.md: {missing}"


def test_every_solve_option_is_in_help() -> None:
    # Why: help(ffdem.solve) lists every option of every method and the errors it raises,
    # in step with docs/solving.md (the test above).
    import ffdem
    from ffdem.analyses import explicit
    from ffdem.analyses.options import COMMON_KEYWORDS, NEWTON_KEYWORDS
    from ffdem.solvers.registry import REGISTRY

    doc = ffdem.solve.__doc__ or ""
    names = set(COMMON_KEYWORDS) | set(NEWTON_KEYWORDS) | explicit.Options.keywords()
    names |= set(explicit.ALIASES)
    for entry in REGISTRY.values():
        names |= set(entry.keywords)
    missing = sorted(n for n in names if f"``{n}``" not in doc and f"``{n}(" not in doc)
    assert not missing, f"options missing from ffdem.solve.__doc__: {missing}"
    for err in ("InputError", "MechanismError", "ConvergenceError", "SolverError"):
        assert err in doc


def test_experiments_are_not_packaged() -> None:
    # Why: the one-off experiments moved out of ffdem/benchmarks/ to experiments/
    # (repository only); the wheel carries ffdem's packages and the benchmark suite.
    from setuptools import find_packages

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    include = meta["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = find_packages(str(ROOT), include=include)
    assert "ffdem.benchmarks" in packages
    assert not [p for p in packages if p.split(".")[0] != "ffdem"], packages
    assert (ROOT / "experiments" / "__init__.py").is_file()
    assert not (ROOT / "ffdem" / "benchmarks" / "tune_amg.py").exists()
