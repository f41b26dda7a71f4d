"""Time the same solves on two source trees, interleaved: the before/after ratio of a change.

Why: the block-kind engine promises unchanged speed on rigid models; the ratio of
two trees timed in one run, alternating, is what a busy or noisy machine can still
measure. Each run is a fresh process (no warm caches shared between the trees)
that builds the scene untimed, then times ``ffdem.solve`` (wall and CPU).

    python scripts/bench_ab.py --before /path/to/old/tree [--repeat 3] [--cases ...]

``--before`` is a checkout of the old commit (``git worktree add /tmp/old <commit>``);
the current tree is this script's repository. Prints, per case, the median wall
and CPU seconds of each tree and the ratio after / before.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name -> (code that builds ``model`` and ``kw``), run in the child.
CASES = {
    "seed-35^3-amg": (
        "from ffdem.benchmarks.scenes import build_scene\n"
        "model = build_scene('seed', 35**3); kw = dict(method='amg')"
    ),
    "seed-1e4-direct": (
        "from ffdem.benchmarks.scenes import build_scene\n"
        "model = build_scene('seed', 10**4); kw = dict(method='direct')"
    ),
    "deformable-11^3-direct": (
        "from ffdem.validation.boussinesq import Case, build_model\n"
        "model = build_model(Case(n=11, nu=0.3, deformable=True)); kw = dict(method='direct')"
    ),
    "deformable-11^3-amg": (
        "from ffdem.validation.boussinesq import Case, build_model\n"
        "model = build_model(Case(n=11, nu=0.3, deformable=True)); kw = dict(method='amg')"
    ),
    "deformable-15^3-direct": (
        "from ffdem.validation.boussinesq import Case, build_model\n"
        "model = build_model(Case(n=15, nu=0.3, deformable=True)); kw = dict(method='direct')"
    ),
    "deformable-15^3-amg": (
        "from ffdem.validation.boussinesq import Case, build_model\n"
        "model = build_model(Case(n=15, nu=0.3, deformable=True)); kw = dict(method='amg')"
    ),
}

CHILD = """
import json, time, warnings
warnings.simplefilter("ignore")
import ffdem
{build}
ffdem.solve(model, **kw)  # warm: numba kernels, CHOLMOD, pyamg imports
w, c = time.perf_counter(), time.process_time()
r = ffdem.solve(model, **kw)
print(json.dumps({{"wall": time.perf_counter() - w, "cpu": time.process_time() - c,
                  "backend": r.info.get("backend")}}))
"""


def run(tree: Path, case: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    code = CHILD.format(build=CASES[case])
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", type=Path, required=True)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    a = p.parse_args(argv)
    trees = {"before": a.before.resolve(), "after": ROOT}
    for case in a.cases:
        times: dict[str, list[dict]] = {"before": [], "after": []}
        for _ in range(a.repeat):
            for name, tree in trees.items():  # interleaved: drifts hit both alike
                times[name].append(run(tree, case))
        med = {n: (statistics.median(t["wall"] for t in ts), statistics.median(t["cpu"] for t in ts))
               for n, ts in times.items()}  # fmt: skip
        print(
            f"{case:24s} before wall {med['before'][0]:7.3f} s cpu {med['before'][1]:7.3f} s | "
            f"after wall {med['after'][0]:7.3f} s cpu {med['after'][1]:7.3f} s | "
            f"ratio wall {med['after'][0] / med['before'][0]:.3f} "
            f"cpu {med['after'][1] / med['before'][1]:.3f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
