"""alpha_breakpoints: every interval and its exact p recomputed independently.

The break points come from solving t_i + alpha c_i = t_j + alpha c_j for every participant
and pair in exact rational arithmetic (``fractions.Fraction`` of the typed decimals); on each
interval (and at each break point) the scores are formed exactly, ranked by exact
comparison, and the exact p-value is the share of all (k!)^n within-block arrangements of
those ranks whose rank-sum statistic is at least the observed one (``tests/brute.py``);
chi-square and its p come from ``scipy.stats.friedmanchisquare`` on the exact ranks.
"""

import itertools
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
from brute import friedman_exact_p
from scipy import stats

import assistme_study as am

CONDS = ["NA", "RB", "ASC"]
# participant: (time NA, RB, ASC as typed, collisions NA, RB, ASC)
STUDY = {
    "P1": (("130.2", "125.4", "127.0"), (3, 1, 0)),
    "P2": (("118.9", "121.3", "119.5"), (2, 0, 1)),
    "P3": (("140.1", "133.0", "128.8"), (4, 2, 0)),
    "P4": (("122.0", "124.4", "126.3"), (1, 1, 0)),
    "P5": (("127.5", "129.9", "125.1"), (2, 0, 3)),
}


def _trials(study=STUDY):
    rows = [(p, c, float(t[j]), n[j]) for p, (t, n) in study.items()
            for j, c in enumerate(CONDS)]
    return am.trials_from_frame(pd.DataFrame(rows, columns=["participant", "condition",
                                                            "time_s", "collisions"]))


def _frac(v):
    """The exact rational value of a typed decimal, or of the float a value is read as."""
    return Fraction(v) if isinstance(v, str) else Fraction(float(v))


def _break_points(study=STUDY):
    pts = set()
    for t, c in study.values():
        t = [_frac(v) for v in t]
        for i, j in itertools.combinations(range(3), 2):
            if c[i] != c[j]:
                a = (t[j] - t[i]) / (c[i] - c[j])
                if a >= 0:
                    pts.add(a)
    return sorted(pts)


def _exact_ranks(alpha: Fraction, study=STUDY) -> np.ndarray:
    out = []
    for t, c in study.values():
        s = [_frac(v) + alpha * n for v, n in zip(t, c, strict=True)]
        out.append([1 + sum(x < v for x in s) + (sum(x == v for x in s) - 1) / 2 for v in s])
    return np.array(out, dtype=float)


def _expected_rows(study=STUDY):
    pts = _break_points(study)
    rows = []                                # (alpha_from, alpha_to, representative alpha)
    if pts[0] > 0:
        rows.append((Fraction(0), pts[0], pts[0] / 2))
    for n, a in enumerate(pts):
        rows.append((a, a, a))
        nxt = pts[n + 1] if n + 1 < len(pts) else None
        rows.append((a, nxt, (a + nxt) / 2 if nxt is not None else a + 1))
    return rows


@pytest.fixture(scope="module")
def table():
    return am.alpha_breakpoints(_trials())


def test_break_points_are_the_crossings_of_the_score_lines(table):
    exp = _expected_rows()
    assert len(_break_points()) >= 5                       # a study with several crossings
    assert len(table) == len(exp)
    for row, (lo, hi, _) in zip(table.itertuples(), exp, strict=True):
        assert row.alpha_from == float(lo)
        assert row.alpha_to == (float(hi) if hi is not None else float("inf"))


def test_each_interval_has_the_enumerated_exact_p_and_scipys_chi_square(table):
    b, k = len(STUDY), len(CONDS)
    for row, (_, _, alpha) in zip(table.itertuples(), _expected_rows(), strict=True):
        r = _exact_ranks(alpha)
        if np.all(r == r[:, :1]):                             # pragma: no cover
            continue
        ref = stats.friedmanchisquare(*r.T)
        assert row.statistic == pytest.approx(ref.statistic, rel=1e-12, abs=1e-12), alpha
        assert row.pvalue == pytest.approx(ref.pvalue, rel=1e-12), alpha
        assert row.kendall_w == pytest.approx(ref.statistic / (b * (k - 1)), rel=1e-12)
        assert row.exact_pvalue == pytest.approx(friedman_exact_p(r), abs=1e-12), alpha


def test_the_exact_p_changes_across_the_table(table):
    # the study is chosen so that the conclusion moves with alpha: the check above is
    # not satisfied by one constant p
    assert table["exact_pvalue"].nunique() >= 3
    assert table["statistic"].nunique() >= 3


# Sub-second times at full float precision (no decimal grid up to 9 places within the tie
# tolerance: the code's other branch, differences of the floats themselves) and a tie in
# time with different collision counts (a break point at alpha = 0 exactly).
FLOATS = {
    "P1": ((0.030 + 1 / 3000, 0.025 + 2 / 7000, 0.027 + 1 / 11000), (3, 1, 0)),
    "P2": ((0.018 + 1 / 13000, 0.021 + 1 / 3000, 0.019 + 5 / 17000), (2, 0, 1)),
    "P3": ((0.040 + 1 / 7000, 0.033 + 1 / 19000, 0.028 + 3 / 23000), (4, 2, 0)),
    "P4": ((0.022 + 2 / 3000, 0.024 + 1 / 29000, 0.026 + 1 / 31000), (1, 1, 0)),
    "P5": ((0.027 + 1 / 37000, 0.029 + 1 / 41000, 0.025 + 1 / 43000), (2, 0, 3)),
}
TIE_AT_ZERO = {
    "P1": (("120.0", "120.0", "118.0"), (2, 0, 1)),       # NA and RB tie in time
    "P2": (("121.0", "119.0", "117.0"), (0, 1, 2)),
    "P3": (("125.0", "122.0", "119.0"), (1, 0, 3)),
}


@pytest.mark.parametrize("study", [FLOATS, TIE_AT_ZERO], ids=["full-precision", "tie-at-0"])
def test_break_points_of_other_data_are_the_crossings_too(study):
    table = am.alpha_breakpoints(_trials(study))
    exp = _expected_rows(study)
    if study is TIE_AT_ZERO:
        assert _break_points(study)[0] == 0                 # the case this data is for
    else:                                                   # no decimal grid: float branch
        from assistme_study.analysis import _decimal_places
        assert _decimal_places([v for t, _ in study.values() for v in t]) is None
    assert len(table) == len(exp)
    b, k = len(study), len(CONDS)
    for row, (lo, hi, alpha) in zip(table.itertuples(), exp, strict=True):
        assert row.alpha_from == pytest.approx(float(lo), rel=1e-9, abs=1e-15)
        if hi is None:
            assert row.alpha_to == float("inf")
        else:
            assert row.alpha_to == pytest.approx(float(hi), rel=1e-9, abs=1e-15)
        r = _exact_ranks(alpha, study)
        if np.all(r == r[:, :1]):                             # pragma: no cover
            continue
        ref = stats.friedmanchisquare(*r.T)
        assert row.statistic == pytest.approx(ref.statistic, rel=1e-12, abs=1e-12), alpha
        assert row.kendall_w == pytest.approx(ref.statistic / (b * (k - 1)), rel=1e-12)
