"""``make bench``: timings of assistme_study, written to BENCHMARKS.md.

Usage::

    python -m assistme_study.bench --out BENCHMARKS.md [--quick] [--only solver]

The report is a list of sections. Each section is a callable ``section(ctx) -> str``
returning Markdown, in a module of this package; list yours in :data:`SECTIONS`. ``ctx`` is a
dict with ``quick`` (bool) and ``repeats`` (int).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

from .control import certified_section, controller_section
from .output import output_section
from .power import power_bench_section
from .simulation import simulation_section
from .solver import solver_section
from .stats import stats_section

#: sections of BENCHMARKS.md, in order: ``(name, callable)``; each callable takes ``ctx`` and
#: returns Markdown starting with a "## " heading. A new section is a module of this package
#: with a ``*_section(ctx)`` function, listed here.
SECTIONS: list[tuple[str, Callable[[dict], str]]] = [
    ("solver", solver_section),
    ("controller", controller_section),
    ("certified", certified_section),  # issue 19
    ("simulation", simulation_section),  # issue 13
    ("power", power_bench_section),  # issue 14
    ("stats", stats_section),  # issue 9
    ("output", output_section),  # issue 18
]


def _header(argv: list[str]) -> str:
    import numpy as np
    import scipy

    cmd = "python -m assistme_study.bench " + " ".join(argv)
    return "\n".join([
        "# Benchmarks",
        "",
        f"- command: `{cmd.strip()}` (`make bench`)",
        f"- machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs",
        f"- python {platform.python_version()}, numpy {np.__version__}, scipy "
        f"{scipy.__version__}",
        f"- date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
        "",
        "Times are wall-clock seconds (`time.perf_counter`); medians where stated.",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark sections and write the Markdown report atomically."""
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(prog="python -m assistme_study.bench")
    ap.add_argument("--out", default="BENCHMARKS.md", help="Markdown file to write")
    ap.add_argument("--quick", action="store_true", help="smaller grids (a smoke run)")
    ap.add_argument("--repeats", type=int, default=7, help="runs per median")
    ap.add_argument("--only", action="append", default=None,
                    help="run only the named section(s)")
    args = ap.parse_args(argv)
    ctx = {"quick": args.quick, "repeats": max(1, args.repeats)}
    parts = [_header(argv)]
    for name, section in SECTIONS:
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        parts.append(section(ctx))
        print(f"bench: {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr,
              flush=True)
    text = "\n".join(parts).rstrip() + "\n"
    from assistme_study._io import write_text

    out = Path(args.out)
    write_text(out, text)
    print(f"bench: wrote {out}", file=sys.stderr)
    return 0
