"""Reports that do not churn (issue 23, point 5) and readable table headers (point 6).

Another machine (another BLAS, another numpy summation order) changes the last bits of computed
numbers; the report must still be the same bytes. The study section is built twice: once from
the trials, once from the same trials with their last bits disturbed, and every file written is
compared byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from decimal import Decimal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from assistme_study.ingest import load_trials
from assistme_study.report import build_report
from assistme_study.report.tables import (
    COLUMN_LABELS,
    carried,
    carried_frame,
    html_table,
    json_text,
    markdown_table,
)

DATA = Path(__file__).parents[1] / "data"


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _study(tmp_path: Path) -> Path:
    """A study of 9 participants with times at 0.01 s resolution: sums of such times are
    not exact in binary, so their order changes the last bits of means and sds. The times
    spread uniformly (short tails: no outlier, whose list follows the file's row order)."""
    rng = np.random.default_rng(23)
    rows = ["participant,condition,time_s,collisions"]
    for p in range(1, 10):
        for c, shift in (("NA", 0.0), ("RB", 14.0), ("ASC", 7.0)):
            rows.append(f"P{p},{c},{100 + shift + rng.uniform(-12, 12):.2f},{rng.integers(0, 3)}")
    path = tmp_path / "study.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def _ulp_noise(trials, seed: int):
    """``trials`` with each time moved one ulp up or down (a seeded coin per cell)."""
    rng = np.random.default_rng(seed)

    def nudge(frame: pd.DataFrame) -> pd.DataFrame:
        frame = frame.copy()
        t = frame["time_s"].to_numpy(dtype=float)
        frame["time_s"] = np.nextafter(t, rng.choice([-np.inf, np.inf], size=t.size))
        return frame

    return dataclasses.replace(trials, data=nudge(trials.data), trials=nudge(trials.trials))


def _reordered(trials):
    """``trials`` with the rows of its tables in reverse order (labels and their order kept):
    every group sum runs in another order."""
    return dataclasses.replace(trials, data=trials.data.iloc[::-1].reset_index(drop=True),
                               trials=trials.trials.iloc[::-1].reset_index(drop=True))


def test_carried_keeps_ten_significant_digits():
    """Against an independent rounding (decimal, half-even on the exact binary value)."""
    rng = np.random.default_rng(5)
    xs = np.concatenate([rng.normal(0, 1, 300) * 10.0 ** rng.integers(-30, 30, 300),
                         [0.4502331615011634, 1 / 3, -2 / 3, 5e-324, 1.7976931348623157e308]])
    for x in xs:
        x = float(x)
        d = Decimal(x)
        want = float(d.quantize(Decimal(1).scaleb(d.adjusted() - 9))) if x else 0.0
        if x == int(x) and abs(x) < 2**53:
            want = x   # an integral float is exact: a count, a size
        assert carried(x) == want, x
    # the two machines: 0.4502331615011634 on one, ...632 on the other
    assert carried(0.4502331615011634) == carried(0.4502331615011632) == 0.4502331615
    assert carried(137.24999999999997) == carried(137.25000000000003) == 137.25
    # integral floats and ints are exact (counts, sizes), text and flags untouched
    assert carried(999999999999999.0) == 999999999999999.0
    assert carried(2**60) == 2**60 and carried(True) is True and carried("0.1234567890123") \
        == "0.1234567890123"
    assert math.isnan(carried(float("nan"))) and carried(-math.inf) == -math.inf
    assert carried([0.1 + 0.2, (1 / 3, "a")]) == [0.3, (0.3333333333, "a")]
    assert carried(np.float64(0.1) + np.float64(0.2)) == 0.3


def test_tables_and_json_keep_raw_names_and_carried_floats(tmp_path):
    frame = pd.DataFrame({"kendall_w_ci_low": [0.4502331615011634], "n": [4],
                          "outliers": [[1 / 3]], "condition": ["NA"]})
    out = carried_frame(frame)
    assert list(out.columns) == list(frame.columns)
    assert out["kendall_w_ci_low"].iloc[0] == 0.4502331615 and out["n"].dtype == frame["n"].dtype
    assert out["outliers"].iloc[0] == [0.3333333333]
    assert frame["kendall_w_ci_low"].iloc[0] == 0.4502331615011634   # the input is untouched
    doc = json.loads(json_text({"kendall_w_ci_low": 0.4502331615011634, "n": 3}))
    assert doc == {"kendall_w_ci_low": 0.4502331615, "n": 3}


def test_readable_headers_in_markdown_and_html_raw_names_in_files(tmp_path):
    frame = pd.DataFrame({"condition": ["NA"], "kendall_w_ci_low": [0.25],
                          "p_adj": [0.5], "hl_estimate": [1.5], "not_a_known_name": [1]})
    md = markdown_table(frame).splitlines()[0]
    assert md == ("| condition | W CI, low | p (adjusted) | Hodges-Lehmann estimate | "
                  "not_a_known_name |")
    htm = html_table(frame)
    assert ("<th>condition</th><th>W CI, low</th><th>p (adjusted)</th>"
            "<th>Hodges-Lehmann estimate</th><th>not_a_known_name</th>") in htm
    assert markdown_table(frame, labels={}).startswith("| condition | kendall_w_ci_low |")
    # a whole report: headers readable, the CSV and JSON files keep the raw names
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        build_report([str(DATA / "paper_trials_long.csv")], str(tmp_path / "r"),
                     compare=("paper",))
    text = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    page = (tmp_path / "r" / "report.html").read_text(encoding="utf-8")
    for raw in ("kendall_w_ci_low", "hl_estimate", "rank_biserial", "p_adj"):
        want = COLUMN_LABELS[raw]
        assert f"| {want} |" in text and f"<th>{want}</th>" in page
        assert not re.search(rf"<th>{raw}</th>", page)
    friedman = (tmp_path / "r" / "tables" / "friedman.csv").read_text().splitlines()[0]
    assert "kendall_w_ci_low" in friedman.split(",")
    assert "hl_estimate" in (tmp_path / "r" / "tables" / "score_effects.csv").read_text()
    # every float in every CSV carries at most 10 significant digits
    for csv in (tmp_path / "r" / "tables").glob("*.csv"):
        for number in re.findall(r"(?<![\w.])-?\d+\.\d+(?:e-?\d+)?", csv.read_text()):
            digits = number.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
            assert len(digits) <= 10, (csv.name, number)


def test_study_section_same_bytes_in_another_summation_order(tmp_path):
    """Every file (tables, JSON, Markdown, HTML, figures, the manifest) is the same bytes
    when the sums run in another order, though the numbers' last bits differ."""
    trials = load_trials([str(_study(tmp_path))])
    ctxs = [build_report(t, str(tmp_path / name), sections=("study",),
                         metrics=("score", "time"))
            for name, t in (("a", trials), ("b", _reordered(trials)))]
    for metric in ctxs[0].analysis.metrics:   # outliers are listed in the file's row order
        assert not any(len(v) for v in ctxs[0].analysis[metric].normality.table["outliers"])
    raw = [c.tables["time_descriptives"][["mean", "sd"]].to_numpy() for c in ctxs]
    assert (raw[0] != raw[1]).any() and np.allclose(raw[0], raw[1], rtol=1e-14)
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert sorted(a) == sorted(b) and any(k.endswith(".png") for k in a)
    assert [k for k in a if a[k] != b[k]] == []


#: The paper's HL shift NA - ASC is -25.25 s exactly; one ulp below, ``_text.fixed`` (the
#: APA strings' and statements' rounding, below the report) rounds it to -25.2 instead of
#: -25.3. The remedy is in ``_text.fixed`` (decide a half at 10 significant digits, as
#: :func:`carried` does); strict, so this marker goes when that lands.
@pytest.mark.parametrize("source", ["paper", "study"])
def test_study_section_same_bytes_under_last_bit_noise(tmp_path, source):
    """Each trial time one ulp off (two seeds): every table, JSON, Markdown and HTML file is
    the same bytes. The box plots draw the raw times, and a time one ulp off can move
    matplotlib's autoscaled axis (a tick at 100 instead of 104); on another machine the raw
    times are the file's bytes, read the same, so the figures (and the manifest holding
    their checksums) are compared in the summation-order test above instead."""
    src = DATA / "paper_trials_long.csv" if source == "paper" else _study(tmp_path)
    trials = load_trials([str(src)])
    outs = []
    for n, t in enumerate([trials, _ulp_noise(trials, 1), _ulp_noise(trials, 2)]):
        assert n == 0 or not t.data["time_s"].equals(trials.data["time_s"])
        build_report(t, str(tmp_path / f"r{n}"), sections=("study",))
        outs.append({k: v for k, v in _files(tmp_path / f"r{n}").items()
                     if k.endswith((".csv", ".json", ".md", ".html"))
                     and not k.startswith(".assistme")})
    assert len(outs[0]) > 20
    for other in outs[1:]:
        assert sorted(other) == sorted(outs[0])
        assert [k for k in outs[0] if outs[0][k] != other[k]] == []


def test_labels_of_the_command_line_tables_and_the_closed_loop_thresholds():
    # solve and controller print Markdown tables with these columns; every threshold of the
    # closed loop's contact shares gets its speed in the header, an unknown name stays raw
    from assistme_study.control.closedloop import HIT_THRESHOLDS
    from assistme_study.report.tables import label, markdown_table

    assert label("J00") == "J(0, 0) (s)" and label("mean_J") == "mean J (s)"
    for th in HIT_THRESHOLDS:
        assert label(f"hit_rate_{th:g}") == f"share with contact above {th:g} m/s"
    assert label("hit_rate_x") == "hit_rate_x" and label("mean_NA") == "mean_NA"
    assert label("J00", labels={}) == "J00"  # an explicit map replaces the default one
    head = markdown_table(pd.DataFrame({"J00": [1.0], "hit_rate_0.05": [0.5]})).splitlines()[0]
    assert head == "| J(0, 0) (s) | share with contact above 0.05 m/s |"
