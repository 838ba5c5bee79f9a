"""Benchmark section "output": one run into a folder whose manifest lists N files (issue 18).

A forged or inherited manifest may list millions of entries; each must cost the same, so the
time of a run grows linearly with N. The section times :func:`assistme_study._io.output_dir`
(one small table written, every listed entry checked and found missing) for growing N and
prints the time per entry, against the earlier code's way of finding stale entries (a set of
the new files rebuilt for every entry), timed on the same manifests in the same run.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["output_section"]


def _manifest(n: int) -> dict:
    return {"format": "assistme_study.outputs", "version": 2, "written_by": "bench",
            "kind": "analyse", "files": {f"old/f{i:07d}.csv": "0" * 64 for i in range(n)}}


def _run(n: int) -> float:
    from ._io import MANIFEST, output_dir

    root = Path(tempfile.mkdtemp(prefix="io-bench-"))
    try:
        target = root / "out"
        target.mkdir()
        (target / MANIFEST).write_text(json.dumps(_manifest(n)))
        t0 = time.perf_counter()
        with output_dir(target, kind="analyse") as stage:
            (stage / "friedman.csv").write_text("x\n1\n")
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _earlier(n: int) -> float:
    """The stale list as the earlier ``output_dir`` built it: ``set(files)`` per entry."""
    listed = list(_manifest(n)["files"])
    files = [f"new{i:02d}.csv" for i in range(14)]  # an analyse run's 14 tables
    t0 = time.perf_counter()
    stale = [f for f in listed if f not in set(files) and f != ".assistme-study-outputs.json"]
    assert len(stale) == n
    return time.perf_counter() - t0


def output_section(ctx: dict) -> str:
    sizes = (2_000, 20_000, 200_000) if ctx.get("quick") else (20_000, 200_000, 2_000_000)
    old_sizes = sizes
    lines = ["## Output folders (issue 18)", "",
             "One run of `output_dir` into a folder whose manifest lists N missing files "
             "(each entry checked, none removed): seconds, and microseconds per entry; "
             "linear when the per-entry cost stays the same. Baseline: the earlier code's "
             "stale-entry expression alone (`set(files)` of the run's 14 files rebuilt per "
             "entry) on the same N, in the same run.", "",
             "| N entries | output_dir (s) | per entry (us) | earlier stale list (s) "
             "| ratio |", "|---|---|---|---|---|"]
    for n in sizes:
        ours = min(_run(n) for _ in range(1 if n >= 1_000_000 else 3))
        old = _earlier(n) if n in old_sizes else None
        ratio = f"{old / ours:.3g}" if old else "—"
        lines.append(f"| {n:,} | {ours:.3g} | {1e6 * ours / n:.3g} | "
                     f"{f'{old:.3g}' if old else '—'} | {ratio} |")
    return "\n".join([*lines, ""])
