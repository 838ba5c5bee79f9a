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


def _trials():
    rows = [(p, c, float(t[j]), n[j]) for p, (t, n) in STUDY.items()
            for j, c in enumerate(CONDS)]
    return am.trials_from_frame(pd.DataFrame(rows, columns=["participant", "condition",
                                                            "time_s", "collisions"]))


def _break_points():
    pts = set()
    for t, c in STUDY.values():
        t = [Fraction(v) for v in t]
        for i, j in itertools.combinations(range(3), 2):
            if c[i] != c[j]:
                a = (t[j] - t[i]) / (c[i] - c[j])
                if a >= 0:
                    pts.add(a)
    return sorted(pts)


def _exact_ranks(alpha: Fraction) -> np.ndarray:
    out = []
    for t, c in STUDY.values():
        s = [Fraction(v) + alpha * n for v, n in zip(t, c, strict=True)]
        out.append([1 + sum(x < v for x in s) + (sum(x == v for x in s) - 1) / 2 for v in s])
    return np.array(out, dtype=float)


def _expected_rows():
    pts = _break_points()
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
