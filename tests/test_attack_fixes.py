"""Findings of the adversarial review of main (``reports/review_attack.md``), one test per case.

Each CLI case checks the command, its exit code, the single ``error:`` line, the files on
disk, and that a decoy folder outside the target is untouched (the ``decoy`` fixture, as in
``test_hostile_outputs.py``). The finding's number is in each test's name or comment.
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import pandas as pd
import pytest
from clirun import run_cli

import assistme_study as am

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
HEADER = "participant,condition,time_s,collisions\n"


def tree(folder: Path) -> dict:
    """Everything below ``folder``, never through a link: rel -> bytes | ('link', target) |
    '<dir>'."""
    out = {}
    if not os.path.lexists(folder):
        return out
    for root, dirs, files in os.walk(folder):
        for name in sorted(dirs + files):
            p = Path(root) / name
            rel = str(p.relative_to(folder))
            out[rel] = (("link", os.readlink(p)) if p.is_symlink() else
                        "<dir>" if p.is_dir() else p.read_bytes())
    return out


def one_line(r, code: int = 2) -> str:
    assert r.returncode == code, (r.returncode, r.stdout[-500:], r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


@pytest.fixture
def decoy(tmp_path):
    """A folder of the user's beside every target; it must hold exactly the same bytes when
    the test ends."""
    d = tmp_path / "victim"
    d.mkdir()
    for name in ("keep.txt", "P001.csv", "a.csv"):
        (d / name).write_text(f"the user's {name}\n")
    before = tree(d)
    yield d
    assert tree(d) == before


def big_study(path: Path, n: int, k: int = 3, seed: int = 0) -> Path:
    rnd = random.Random(seed)
    rows = [f"P{p},C{c},{rnd.randint(90, 200)},{rnd.randint(0, 2)}\n"
            for p in range(n) for c in range(k)]
    path.write_text(HEADER + "".join(rows))
    return path


# -- 1: exact floors at >= 1024 non-zero differences --------------------------------------------
@pytest.mark.parametrize("method", ["sign-flip", "wilcoxon-exact"])
def test_1_exact_pairwise_tests_at_1500_participants(tmp_path, decoy, method):
    src = big_study(tmp_path / "n1500.csv", 1500)
    r = run_cli("analyse", src, "--posthoc", method, "--metric", "time", "--format", "json",
                "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    import json

    rows = json.loads(r.stdout)["metrics"]["time"]["posthoc"]
    # oracle: scipy's Wilcoxon test (normal approximation at this n) on the same pairs
    from scipy import stats

    df = pd.read_csv(src)
    wide = df.pivot(index="participant", columns="condition", values="time_s")
    for row in rows:
        d = wide[row["a"]] - wide[row["b"]]
        assert (d != 0).sum() >= 1024  # the case that overflowed 2.0 ** n
        if method == "wilcoxon-exact":
            ref = stats.wilcoxon(wide[row["a"]], wide[row["b"]], method="approx").pvalue
            assert row["pvalue"] == pytest.approx(ref, abs=0.02)
        assert 0 <= row["pvalue"] <= 1


def test_1_report_statements_at_1500_participants():
    from assistme_study.report.statements import study_statements

    rnd = random.Random(3)
    frame = pd.DataFrame([{"participant": f"P{p}", "condition": c,
                           "time_s": rnd.randint(90, 200) + 8 * j, "collisions": rnd.randint(0, 2)}
                          for p in range(1500) for j, c in enumerate(("NA", "RB", "ASC"))])
    t = am.trials_from_frame(frame)
    for method in ("conover", "sign-flip", "wilcoxon-exact"):
        res = am.analyse(t, metrics="time", posthoc=method, effects=False, order=False)
        text = " ".join(map(str, study_statements(res)))
        assert "2/2^" not in text  # no floor at n = 1500: 2/2^1500 is below every level
