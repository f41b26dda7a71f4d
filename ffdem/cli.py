"""The ``ffdem`` command line.

Each subcommand is one function that adds its parser to the subparsers and sets
``func``, the callable that runs it; :data:`COMMANDS` lists them. A new
subcommand (``ffdem bench``, say) is one more such function in that list.

``ffdem validate boussinesq`` runs :mod:`ffdem.validation.report` and
``ffdem bench`` runs :mod:`ffdem.benchmarks.bench_solvers` (``ffdem bench
distributed`` and ``ffdem bench newton-distributed`` the PETSc benchmarks of a
distributed model, :data:`BENCHES`); both ship in the
package, so the command line works after a plain ``pip install``
(``scripts/check_wheel.sh`` checks that on a wheel installed away from the
source tree).

Exit status: 0 on success, 2 for a usage error (an unknown option, a bad
value, an :class:`~ffdem.InputError` from the run), as argparse does.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

Subparsers = Any  # argparse's _SubParsersAction, which is private

#: What a command that draws figures says when matplotlib is not installed.
MISSING_MATPLOTLIB = (
    "{what} draws figures with matplotlib, which is not installed: pip install 'ffdem[report]'\n"
)


def _module(name: str) -> ModuleType:
    """Import ``ffdem.<name>`` (the validation and benchmark code ships in the package)."""
    return importlib.import_module(f"ffdem.{name}")


def _validate(sub: Subparsers) -> None:
    """``ffdem validate boussinesq [options]``: the seed case and its report."""
    parser = sub.add_parser("validate", help="run a validation case and write its report")
    cases = parser.add_subparsers(dest="case", required=True, metavar="CASE")
    bq = cases.add_parser(
        "boussinesq",
        help="the seed paper's point load on a cube of blocks (Guo & Li 2002)",
        description="The seed paper's Boussinesq case: runs the cases, writes figures, "
        "report.md and metrics.json. Without options: the full report of `make validate`.",
    )
    report = _module("validation.report")
    report.add_arguments(bq)

    def run(args: argparse.Namespace) -> int:
        if importlib.util.find_spec("matplotlib") is None:  # say so before the cases run
            bq.exit(1, MISSING_MATPLOTLIB.format(what="ffdem validate"))
        command = "ffdem " + " ".join(args.argv)
        return int(report.main_from_args(args, command))

    bq.set_defaults(func=run)


#: ``ffdem bench NAME [options]``: benchmarks other than the solver suite, by name.
BENCHES = {
    "distributed": "benchmarks.bench_distributed",
    "newton-distributed": "benchmarks.bench_newton_distributed",
}


def _bench(sub: Subparsers) -> None:
    """``ffdem bench [options]``: the solver benchmark suite (ffdem/benchmarks/bench_solvers.py).

    Registered for ``ffdem --help``; :func:`main` hands its options to the suite's
    own parser (:data:`PASSTHROUGH`).
    """
    parser = sub.add_parser(
        "bench",
        help="run the solver benchmark suite (direct, AMG, explicit) and write its tables; "
        f"'ffdem bench NAME --help' for {', '.join(BENCHES)}",
        add_help=False,  # the suite's own parser prints the options
    )
    del parser


def _run_bench(argv: list[str]) -> int:
    if argv and argv[0] in BENCHES:  # a named benchmark takes the rest of the options
        return int(_module(BENCHES[argv[0]]).main(argv[1:]))
    bench = _module("benchmarks.bench_solvers")
    return int(bench.main(argv))


#: Subcommands whose options belong to the module they run (passed on untouched).
PASSTHROUGH: dict[str, Callable[[list[str]], int]] = {"bench": _run_bench}


#: Subcommand registrars, in the order ``ffdem --help`` lists them.
COMMANDS: list[Callable[[Subparsers], None]] = [_validate, _bench]


def build_parser() -> argparse.ArgumentParser:
    """The ``ffdem`` parser with every subcommand of :data:`COMMANDS`."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="ffdem", description="Face-to-face distinct element method (ffdem)."
    )
    parser.add_argument("--version", action="version", version=f"ffdem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ffdem`` console script; returns the exit status."""
    from .errors import InputError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PASSTHROUGH:
        return PASSTHROUGH[argv[0]](argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return int(args.func(args))
    except InputError as exc:  # bad options: a usage error, not a traceback
        parser.exit(2, f"ffdem: error: {exc}\n")


if __name__ == "__main__":
    raise SystemExit(main())
