"""What this machine charges for memory that is new to a process (first touch).

A process that fills memory it has never used makes the kernel supply and
zero each page at its first touch; that time shows up as the process's
*system* CPU time. The zeroing alone is about 0.15 s per GiB (what memory
recycled at once costs, phase 2 below). On a virtual machine whose host
takes the guest's free pages back (what a virtio balloon with free-page
reporting does; the machines this project runs on are KVM guests with a
virtio balloon driver), a page is also supplied again by the host at its
next first touch; on these machines that cost 25–60 times more (3.7–9 s per
GiB, phases 1 and 3, in one session of 2026-12-17). It is then the
largest part of a 10⁶-block solve's system time: the solve touches its peak
memory (7.3 GiB) at least once, and memory freed and reused seconds later
may have been handed back in between (docs/performance.md, "First touches on
a virtual machine").

Three measurements, each of ``--gib`` GiB in arrays of ``--chunk-mib`` MiB
filled with ones, in one fresh interpreter per repeat:

1. **fresh**: memory the process never had, after ``--pause`` seconds of
   sleep at the start (so that it is not memory that the previous
   interpreter, or another process, freed a moment ago: the kernel hands
   such pages out again, and they are cheap, phase 2);
2. **recycled at once**: the same amount again, right after freeing the first;
3. **recycled after a pause**: freed, ``--pause`` seconds of sleep, then the
   same amount again (the host may have taken the freed pages back by then).

Each gives the wall and system seconds per GiB; medians over ``--repeat``
interpreters are printed. Run ``python -m experiments.bench_first_touch``
(``--gib 2 --pause 5 --repeat 3 --json out.json``) right before or after a
benchmark whose system time it is meant to explain: the rate of a virtual
machine changes with its host's load.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

#: The three measurements, in the order they run.
PHASES = ("fresh", "recycled_at_once", "recycled_after_pause")


def _fill(gib: float, chunk_mib: int) -> tuple[list[np.ndarray], float, float]:
    """Allocate and fill ``gib`` GiB in chunks; (the arrays, wall s, system s)."""
    n_chunks = max(1, round(gib * 1024 / chunk_mib))
    per = chunk_mib * 2**20 // 8
    ru = resource.getrusage(resource.RUSAGE_SELF)
    t = time.perf_counter()
    arrays = [np.ones(per) for _ in range(n_chunks)]  # np.ones writes every page
    wall = time.perf_counter() - t
    system = resource.getrusage(resource.RUSAGE_SELF).ru_stime - ru.ru_stime
    return arrays, wall, system


def measure(gib: float, chunk_mib: int, pause: float) -> dict[str, Any]:
    """The three phases in this process (run it in a fresh one): seconds per GiB."""
    actual = max(1, round(gib * 1024 / chunk_mib)) * chunk_mib / 1024
    rec: dict[str, Any] = {"gib": actual, "chunk_mib": chunk_mib, "pause_s": pause}
    for phase in PHASES:
        if phase != "recycled_at_once":
            time.sleep(pause)
        arrays, wall, system = _fill(gib, chunk_mib)
        rec[phase] = {"wall_s_per_gib": wall / actual, "system_s_per_gib": system / actual}
        del arrays  # freed before the next phase allocates the same amount
    return rec


def _child(gib: float, chunk_mib: int, pause: float, queue: Any) -> None:
    queue.put(measure(gib, chunk_mib, pause))


def run(gib: float = 2.0, chunk_mib: int = 256, pause: float = 5.0, repeat: int = 3) -> dict:
    """``repeat`` fresh interpreters (spawned one after the other), with medians."""
    ctx = mp.get_context("spawn")
    runs = []
    for _ in range(repeat):
        queue = ctx.Queue()
        proc = ctx.Process(target=_child, args=(gib, chunk_mib, pause, queue))
        proc.start()
        runs.append(queue.get())
        proc.join()
    median = {
        phase: {
            key: statistics.median(r[phase][key] for r in runs)
            for key in ("wall_s_per_gib", "system_s_per_gib")
        }
        for phase in PHASES
    }
    return {
        "runs": runs,
        "median": median,
        "gib": runs[0]["gib"],
        "pause_s": pause,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def table(result: dict) -> str:
    """Markdown table of the medians."""
    lines = [
        f"{result['gib']:g} GiB per phase, pause {result['pause_s']:g} s, "
        f"median of {len(result['runs'])} interpreters",
        "",
        "| phase | wall s per GiB | system s per GiB |",
        "|---|---:|---:|",
    ]
    for phase in PHASES:
        wall, system = (result["median"][phase][k] for k in ("wall_s_per_gib", "system_s_per_gib"))
        lines.append(f"| {phase.replace('_', ' ')} | {wall:.3f} | {system:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    """Command line: measure, print the table, optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gib", type=float, default=2.0, help="GiB per phase (default 2)")
    parser.add_argument("--chunk-mib", type=int, default=256, help="array size in MiB")
    parser.add_argument("--pause", type=float, default=5.0, help="seconds before phase 3")
    parser.add_argument("--repeat", type=int, default=3, help="fresh interpreters")
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args(argv)
    result = run(args.gib, args.chunk_mib, args.pause, args.repeat)
    print(table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
