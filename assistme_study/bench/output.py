"""Benchmark section "output": one run into a folder whose manifest lists N files (issue 18).

A forged or inherited manifest may list millions of entries; each must cost the same, so the
time of a run grows linearly with N. The section times :func:`assistme_study._io.output_dir`
(one small table written, every listed entry checked and found missing) for growing N and
prints the time per entry above a run with an empty manifest (the baseline, in the same run).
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
    from .._io import MANIFEST, output_dir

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


def output_section(ctx: dict) -> str:
    sizes = (2_000, 20_000, 200_000) if ctx.get("quick") else (20_000, 200_000, 2_000_000)
    base = min(_run(0) for _ in range(5))
    lines = ["## Output folders (issue 18)", "",
             "One run of `output_dir` (one small table) into a folder whose manifest lists N "
             "missing files: each entry is validated and checked, none removed. Baseline: the "
             f"same run with an empty manifest, {base * 1e3:.3g} ms in this run. Linear when "
             "the cost per entry, (run - baseline) / N, stays the same. (The earlier code, "
             "which rebuilt the set of written files for every entry, took 40 s for 2,000,000 "
             "entries on the 2-core development machine.)", "",
             "| N entries | run (s) | x baseline | per entry (us) |", "|---|---|---|---|"]
    for n in sizes:
        ours = min(_run(n) for _ in range(1 if n >= 1_000_000 else 3))
        lines.append(f"| {n:,} | {ours:.3g} | {ours / base:.3g} | "
                     f"{1e6 * (ours - base) / n:.3g} |")
    return "\n".join([*lines, ""])
