"""Alias of :mod:`validation.bench_solvers` (``python -m benchmarks.bench_solvers``).

The suite lives in ``validation/`` with the other scripts that ``ffdem``'s
command line runs; this module keeps the name that
:mod:`ffdem.solvers.choice` cites working.
"""

from __future__ import annotations

from validation.bench_solvers import main

if __name__ == "__main__":
    raise SystemExit(main())
