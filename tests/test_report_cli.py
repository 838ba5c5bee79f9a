"""`assistme-study report` (run in this process by `clirun.run_cli`): the study options, the
bad-input contract (one line, exit 2, nothing written), warnings as one line, progress on
stderr."""

from __future__ import annotations

from pathlib import Path

import pytest
from clirun import run_cli

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")


def run(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def _one_error_line(r, needle: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(("args", "needle"), [
    ((LONG,), "Missing option '--out'"),
    ((LONG, "--sections", "study,nope"), "unknown section 'nope'"),
    ((LONG, "--alpha", "-5"), "alpha"),
    ((LONG, "--compare", "jamovi"), "--compare"),
    (("missing.csv",), "missing.csv"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "r"
    extra = [] if "--out" in needle else ["--out", str(out)]
    r = run("report", *args, *extra)
    _one_error_line(r, needle)
    assert not out.exists()
    assert not list(tmp_path.iterdir())


def test_incomplete_block_is_a_warning_and_progress_is_on_stderr(tmp_path):
    src = tmp_path / "study.csv"
    lines = Path(LONG).read_text().splitlines()
    src.write_text("\n".join(x for x in lines if x != "4,RB,172,1") + "\n")
    r = run("report", str(src), "--out", str(tmp_path / "r"), "--metric", "score",
            "--p-adjust", "holm", "--sensitivity", "0,5")
    assert r.returncode == 0, r.stderr
    err = r.stderr.splitlines()
    assert "report: section 1/1: study" in err
    assert [x for x in err if x.startswith("warning: incomplete blocks")]
    assert "Traceback" not in r.stderr
    md = (tmp_path / "r" / "report.md").read_text()
    assert "the tests use the 3 complete blocks" in md
    assert "p_adjust = holm" in md
    assert "wrote" in r.stdout and str(tmp_path / "r") in r.stdout


def test_strict_makes_the_incomplete_block_an_error(tmp_path):
    src = tmp_path / "study.csv"
    lines = Path(LONG).read_text().splitlines()
    src.write_text("\n".join(x for x in lines if x != "4,RB,172,1") + "\n")
    r = run("report", str(src), "--out", str(tmp_path / "r"), "--strict")
    _one_error_line(r, "--strict")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("p_adjust", ["fdr_bh", "none"])
def test_report_headings_are_sentence_case_without_raw_names(tmp_path, p_adjust):
    # a completely counterbalanced study with an order column: the report has the
    # presentation-order tables beside every metric's tables; every heading reads as text
    import itertools
    import re

    orders = list(itertools.permutations(["NA", "RB", "ASC"]))
    rows = ["participant,condition,time_s,collisions,order"]
    for i, seq in enumerate(orders):
        for pos, c in enumerate(seq):
            t = 100 + 3 * i + {"NA": 0, "RB": 9, "ASC": 4}[c] + 2 * pos + (i * pos) % 3
            rows.append(f"P{i + 1},{c},{t},{(i + pos) % 3},{pos + 1}")
    src = tmp_path / "ordered.csv"
    src.write_text("\n".join(rows) + "\n")
    r = run("report", str(src), "--out", str(tmp_path / "r"), "--p-adjust", p_adjust)
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "r" / "report.md").read_text()
    heads = [re.sub(r"^#+\s*", "", x) for x in md.splitlines() if x.startswith("#")]
    assert len(heads) > 20
    for h in heads:
        assert h[:1].isupper(), h
        assert "_" not in h, h
    assert "Presentation order (complete): condition x position counts" in heads
    assert "Presentation order: Friedman's test of position" in heads
    adjusted = {"fdr_bh": "Benjamini-Hochberg-adjusted", "none": "unadjusted"}[p_adjust]
    assert f"Score: Durbin-Conover pairwise (p-values {adjusted})" in heads
    html = (tmp_path / "r" / "report.html").read_text()
    assert "<h4>Presentation order: Friedman&#x27;s test of position</h4>" in html \
        or "<h4>Presentation order: Friedman's test of position</h4>" in html
