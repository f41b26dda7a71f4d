"""Scene build of the seed case with the lean ``box_grid`` or the old one: peak RSS and time.

Run from the repository root, one builder per process (``ru_maxrss`` is the
process's peak)::

    PYTHONPATH=$PWD python tests/scene_build_compare.py 1e6        # ffdem.box_grid
    PYTHONPATH=$PWD python tests/scene_build_compare.py 1e6 ref    # tests/grid_ref.py

``ref`` swaps the old builder (:func:`grid_ref.box_grid_ref`) into the seed
scene (:mod:`ffdem.validation.boussinesq`); everything else is the same. The
sampler is :class:`experiments.bench_memory.StageSampler` (``PYTHONPATH=$PWD``
makes the repository's ``experiments`` importable). The old builder peaks at
about 7.3 GiB at 10⁶ blocks: hold the big-memory lock.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

import ffdem  # noqa: E402
import ffdem.validation.boussinesq as bq  # noqa: E402
from experiments.bench_memory import StageSampler  # noqa: E402
from ffdem.benchmarks.scenes import build_scene  # noqa: E402


class _WithReference:
    """The ``ffdem`` namespace with ``box_grid`` replaced by the old builder."""

    def __getattr__(self, name: str) -> Any:
        from grid_ref import box_grid_ref

        return box_grid_ref if name == "box_grid" else getattr(ffdem, name)


def main(argv: list[str]) -> int:
    """``argv = [blocks]`` or ``[blocks, "ref"]``: build, print peaks and times."""
    blocks, which = int(float(argv[0])), (argv[1:] or ["new"])[0]
    if which == "ref":
        bq.ffdem = _WithReference()  # type: ignore[assignment]
    s = StageSampler(0.002)
    with s:
        s.enter("scene build")
        t, c = time.perf_counter(), time.process_time()
        m = build_scene("seed", blocks)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        s.enter("model built")
        time.sleep(0.05)
    g = 2**30
    print(
        f"{which}: {m.system.n_blocks:,} blocks, scene build {wall:.1f} s wall, {cpu:.1f} s CPU; "
        f"peak {s.peaks['scene build'] / g:.3f} GiB, model built "
        f"{s.peaks['model built'] / g:.3f} GiB, "
        f"ru_maxrss {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.3f} GiB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
