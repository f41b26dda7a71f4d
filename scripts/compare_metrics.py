"""Compare two validation ``metrics.json`` files: every numeric leaf except timings.

Usage: ``python scripts/compare_metrics.py OLD.json NEW.json [--rtol 1e-10]``.
Prints each leaf whose relative difference exceeds ``rtol`` and the worst one;
exits 1 when any does. Timing, memory and environment keys are skipped (they
are measurements of the machine, not of the method).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from typing import Any

SKIP = (
    "time", "timings", "seconds", "wall", "rss", "speed", "budget", "predicted", "date",
    "host", "blas", "command", "platform", "python", "cpu",
)  # fmt: skip


def leaves(d: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(d, dict):
        for k, v in d.items():
            yield from leaves(v, f"{path}.{k}")
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from leaves(v, f"{path}[{i}]")
    else:
        yield path, d


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--rtol", type=float, default=1e-10)
    args = parser.parse_args(argv)
    a = dict(leaves(json.load(open(args.old))))
    b = dict(leaves(json.load(open(args.new))))
    if set(a) != set(b):
        print("keys differ:", sorted(set(a) ^ set(b)))
        return 1
    n, worst, bad = 0, 0.0, 0
    for k in sorted(a):
        parts = [
            q for q in k.replace("[", ".").replace("]", "").split(".") if q and not q.isdigit()
        ]
        if any(any(t in q.lower() for t in SKIP) for q in parts) or "environment" in parts:
            continue
        x, y = a[k], b[k]
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            if x != y:
                print("DIFF", k, x, y)
                bad += 1
            continue
        n += 1
        d = abs(x - y) / max(abs(x), abs(y), 1e-300) if x != y else 0.0
        worst = max(worst, d)
        if d > args.rtol:
            print("DIFF", k, x, y, f"{d:.3g}")
            bad += 1
    print(f"{n} numeric metrics compared, worst relative difference {worst:.3g}, {bad} over")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
