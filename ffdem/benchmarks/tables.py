"""The solver benchmark's output: the Markdown table, scaling slopes, targets, figures."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .scenes import SIZES, TARGET_ITERATIONS

log = logging.getLogger("ffdem.benchmarks.tables")


def _fmt(x: Any, spec: str) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _label(rec: dict[str, Any]) -> str:
    m = rec["method"]
    return m if m == "direct" else f"{m} {rec.get('tol_used', rec['tol']):.2g}"


def fit_slope(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def markdown_table(records: list[dict[str, Any]]) -> str:
    """One row per case; the ratio column compares with AMG 1e-8 of the same scene and size."""
    lines = [
        "| scene | blocks | method | runs | assembly (s) | solve (s) | total (s) "
        "| total / AMG 1e-8 | iterations | residual | error vs ref | peak RSS (GiB) "
        "| peak RSS per DOF (B) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rec in records:
        amg8 = next(
            (
                r
                for r in records
                if r["scene"] == rec["scene"]
                and r["size"] == rec["size"]
                and r["method"] == "amg"
                and r["tol"] == 1e-8
                and not r.get("failed")
            ),
            None,
        )
        if rec.get("failed"):
            lines.append(
                f"| {rec['scene']} | {rec['n_blocks']:,} | {_label(rec)} | – | – | – | – | – | – "
                f"| – | failed: {rec['failed'][:90]} | "
                f"{_fmt(rec.get('peak_rss', float('nan')) / 2**30, '.2f')} | "
                f"{_fmt(peak_per_dof(rec), ',.0f')} |"
            )
            continue
        ratio = rec["total"] / amg8["total"] if amg8 else float("nan")
        err = "reference" if rec.get("reference") else _fmt(rec.get("error"), ".1e")
        lines.append(
            f"| {rec['scene']} | {rec['n_blocks']:,} | {_label(rec)} | {rec['repeat']} | "
            f"{rec['assembly']:.2f} | {rec['solve']:.2f} | {rec['total']:.2f} | "
            f"{_fmt(ratio, '.2f')} | {rec['iterations']:g} | {rec['residual']:.1e} | {err} | "
            f"{rec['peak_rss'] / 2**30:.2f} | {_fmt(peak_per_dof(rec), ',.0f')} |"
        )
    return "\n".join(lines)


def peak_per_dof(rec: dict[str, Any]) -> float:
    """Peak RSS of a case's child process per DOF of its model (6 per block), bytes.

    Records written before the field existed are computed from ``n_blocks``.
    """
    if rec.get("peak_rss_per_dof") is not None:
        return float(rec["peak_rss_per_dof"])
    peak = rec.get("peak_rss")
    return float(peak) / (6 * rec["n_blocks"]) if peak and rec.get("n_blocks") else float("nan")


def _ok(rec: dict[str, Any]) -> bool:
    return not rec.get("failed") and "total" in rec


def scaling_slopes(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Time and peak-RSS slopes against blocks, seed geometry, 10⁴ blocks and up, per method."""
    out: dict[str, dict[str, float]] = {}
    for label in sorted({_label(r) for r in records if r["scene"] == "seed"}):
        rs = sorted(
            (
                r
                for r in records
                if r["scene"] == "seed" and _label(r) == label and _ok(r) and r["n_blocks"] >= 9000
            ),
            key=lambda r: r["n_blocks"],
        )
        if len(rs) >= 2:
            n = [r["n_blocks"] for r in rs]
            out[label] = {
                "time": fit_slope(n, [r["total"] for r in rs]),
                "memory": fit_slope(n, [r["peak_rss"] for r in rs]),
                "from": n[0],
                "to": n[-1],
            }
    return out


def targets(records: list[dict[str, Any]], slopes: dict[str, dict[str, float]]) -> list[str]:
    """Issue 4's targets, each with its measured value and PASS/FAIL (or not run)."""
    lines = []
    amg = [r for r in records if r["method"] == "amg" and not r.get("reference")]
    amg8 = [r for r in amg if r["tol"] == 1e-8]
    for scene in sorted({r["scene"] for r in amg}):
        parts, ok = [], True
        for size in sorted({r["size"] for r in amg if r["scene"] == scene}, key=lambda s: SIZES[s]):
            rs = [r for r in amg if r["scene"] == scene and r["size"] == size]
            done = sorted((r for r in rs if _ok(r)), key=lambda r: r["tol"])
            n = rs[0]["n_blocks"]
            if not done:
                parts.append(f"{n:,}: failed")
                ok = False
                continue
            r = done[0]  # the tightest tolerance that ran (1e-8 unless below the floor)
            parts.append(
                f"{n:,}: {r['iterations']:g}" + ("" if r["tol"] == 1e-8 else f" at {r['tol']:g}")
            )
            ok = ok and r["iterations"] <= TARGET_ITERATIONS and r["tol"] == 1e-8
        lines.append(
            f"- AMG iterations ≤ {TARGET_ITERATIONS} at 1e-8, {scene}: {', '.join(parts)} — "
            f"{'PASS' if ok else 'FAIL'}"
        )
    seed = {
        (r["method"], r["tol"]): r for r in records if r["scene"] == "seed" and r["size"] == "35^3"
    }
    for (method, tol), limit, name in (
        (("amg", 1e-8), 5.0, "AMG"),
        (("direct", 1e-8), 15.0, "CHOLMOD"),
    ):
        found = seed.get((method, tol))
        if found and _ok(found):
            r = found
            t = r["assembly"] + r["solve"]
            lines.append(
                f"- seed scene (35³), {name} assembly + solve ≤ {limit:g} s: {t:.1f} s — "
                f"{'PASS' if t <= limit else 'FAIL'}"
            )
        else:
            lines.append(f"- seed scene (35³), {name} assembly + solve ≤ {limit:g} s: not run")
    big = [r for r in amg8 if r["scene"] == "seed" and r["size"] == "1e6"]
    if big and _ok(big[0]):
        r = big[0]
        ok = r["total"] <= 600 and r["peak_rss"] <= 16e9
        lines.append(
            f"- 10⁶ blocks AMG ≤ 10 min and ≤ 16 GB: {r['total']:.0f} s, "
            f"{r['peak_rss'] / 1e9:.1f} GB — {'PASS' if ok else 'FAIL'}"
        )
        ok8 = r["peak_rss"] <= 8e9
        lines.append(
            f"- 10⁶ blocks AMG peak RSS ≤ 8 GB (issue 17): {r['peak_rss'] / 1e9:.1f} GB, "
            f"{peak_per_dof(r):,.0f} B per DOF — {'PASS' if ok8 else 'FAIL'}"
        )
    else:
        lines.append("- 10⁶ blocks AMG ≤ 10 min and ≤ 16 GB: not run (needs --large)")
    s = slopes.get("amg 1e-08")
    if s:
        ok = s["time"] <= 1.15 and s["to"] >= 9e5
        lines.append(
            f"- AMG 1e-8 time slope {s['from']:,}→{s['to']:,} blocks ≤ 1.15: {s['time']:.2f}"
            f"{'' if s['to'] >= 9e5 else ' (10⁶ not run)'} — "
            f"{'PASS' if ok else ('FAIL' if s['to'] >= 9e5 else 'partial')}"
        )
    return lines


def _scaling_figure(series: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """Log–log time and memory against blocks, one line per method (seed geometry)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, rs in series.items():
        n = np.array([r["n_blocks"] for r in rs], dtype=float)
        for ax, key, scale in ((axes[0], "total", 1.0), (axes[1], "peak_rss", 2.0**-30)):
            y = np.array([r[key] for r in rs]) * scale
            big = n >= 9000
            tag = label
            if big.sum() >= 2:
                tag += f" (slope {fit_slope(n[big], y[big]):.2f})"
            ax.loglog(n, y, "o-", label=tag)
    axes[0].set(xlabel="blocks", ylabel="solve total, median (s)", title="Time, seed geometry")
    axes[1].set(xlabel="blocks", ylabel="peak RSS (GiB)", title="Memory, seed geometry")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(NullFormatter())  # the minor labels overlap
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "scaling.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figures(records: list[dict[str, Any]], out: Path) -> list[Path]:
    """Log–log time and memory against blocks (seed geometry), and speed against error (35³).

    A figure is written only when it has data: without a seed-scene run there
    is no ``scaling.png`` (an empty figure would also make matplotlib warn).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    series = {
        label: sorted(
            (r for r in records if r["scene"] == "seed" and _label(r) == label and _ok(r)),
            key=lambda r: r["n_blocks"],
        )
        for label in sorted({_label(r) for r in records if r["scene"] == "seed"})
    }
    series = {k: v for k, v in series.items() if v}
    if series:
        paths.append(_scaling_figure(series, out))

    seed = [r for r in records if r["scene"] == "seed" and r["size"] == "35^3" and _ok(r)]
    if not seed:
        size = max((r["size"] for r in records if r["scene"] == "seed"), default=None, key=str)
        seed = [r for r in records if r["scene"] == "seed" and r["size"] == size and _ok(r)]
    if seed:
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        floor = 1e-16
        for r in seed:
            e = max(r.get("error", float("nan")), floor)
            ax.loglog(e, r["total"], "o")
            name = _label(r) + (" (reference)" if r.get("reference") else "")
            ax.annotate(name, (e, r["total"]), textcoords="offset points", xytext=(5, 3))
        ax.set(
            xlabel="relative displacement error vs reference",
            ylabel="solve total, median (s)",
            title=f"Seed scene, {seed[0]['n_blocks']:,} blocks",
        )
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        paths.append(out / "seed_speed_error.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def environment_line(records: list[dict[str, Any]]) -> str:
    """BLAS libraries and thread counts, as the children read them with threadpoolctl."""
    rec = next((r for r in records if r.get("threads")), None)
    if rec is None:
        return "threads: not recorded"
    libs = sorted(
        {
            f"{t.get('internal_api', t.get('user_api'))} {t.get('version', '')} "
            f"({Path(str(t.get('filepath', ''))).name}): {t.get('num_threads')} threads"
            for t in rec["threads"]
        }
    )
    return (
        f"{rec['cpu_count']} CPUs; CHOLMOD's BLAS: {rec['blas_under_cholmod']}; "
        f"threadpoolctl: {'; '.join(libs)}"
    )


def summarize(records: list[dict[str, Any]], out: Path, plots: bool) -> str:
    """Write bench_solvers.{json,md} (and the figures) and return the markdown."""
    slopes = scaling_slopes(records)
    loads = [float(r["loadavg_start"]) for r in records if r.get("loadavg_start") is not None]
    md = [
        "# ffdem solver benchmark",
        "",
        f"Environment: {environment_line(records)}.",
        f"Load average at case starts: {min(loads, default=0):.1f}–{max(loads, default=0):.1f}.",
        "",
        markdown_table(records),
        "",
        "Targets (issue 4):",
        "",
        *targets(records, slopes),
    ]
    if slopes:
        md += ["", "Slopes (log–log, seed geometry, ≥ 10⁴ blocks):", ""]
        md += [
            f"- {k}: time {v['time']:.2f}, peak RSS {v['memory']:.2f} "
            f"({v['from']:,}→{v['to']:,} blocks)"
            for k, v in slopes.items()
        ]
    if plots:
        names = [p.name for p in figures(records, out)]
        md += ["", "Figures: " + (", ".join(names) or "none (they plot the seed scene, not run)")]
    text = "\n".join(md) + "\n"
    (out / "bench_solvers.md").write_text(text)
    (out / "bench_solvers.json").write_text(
        json.dumps({"records": records, "slopes": slopes}, indent=2)
    )
    return text
