"""The tie rule is relative, at every magnitude: told apart from an absolute tolerance.

Two neighbouring values of a block are tied when their gap is at most ``TIE_RTOL`` (1e-9)
times the larger magnitude (``stats.resolve_ties``). The expected groups are derived by hand
from that rule; an absolute tolerance of 1e-9, or one of 1e-9 times the block's (or the
study's) largest value, gives other groups on each row of the table. The statistics of data
with near-ties are checked against SciPy / scikit-posthocs on the same data with the ties
made exact by hand, and the paired tests against brute-force enumeration of sign patterns.
"""

import itertools
import warnings

import numpy as np
import pytest
import scikit_posthocs as sp
from brute import sign_flip_exact_p
from frames import to_long
from scipy import stats

from assistme_study.stats import (
    TIE_RTOL,
    durbin_conover,
    friedman,
    paired_effects,
    paired_posthoc,
    resolve_ties,
)

# (values, groups: equal numbers = tied, each tied member becomes its group's smallest value)
TABLE = [
    # 5e-7 apart beside 1000: relative tolerance 1e-6 ties them; 2e-6 does not
    ([1000.0, 1000.0 + 5e-7, 1000.0 + 2.5e-6], [0, 0, 1]),
    # near 1e-7 beside 1000: 5e-8 apart is a third of the value, not a tie (an absolute
    # tolerance of 1e-9 x the block's largest value, 1e-6, would tie them)
    ([1e-7, 1.5e-7, 1000.0], [0, 1, 2]),
    ([1.0e-7, 1.0e-7 * (1 + 5e-10), 1000.0], [0, 0, 1]),
    # near 1e12: 100 apart is a tie (tolerance 1000), 5000 is not (an absolute 1e-9 ties
    # nothing here)
    ([1e12, 1e12 + 100.0, 1e12 + 5000.0], [0, 0, 1]),
    ([1e12 + 2000.0, 1e12, 1e12 + 100.0], [1, 0, 0]),
    # negative values: the magnitude decides, not the signed value
    ([-1000.0, -1000.0 + 5e-7, 5.0], [0, 0, 1]),
    ([-1e12 - 100.0, -1e12, 1e12], [0, 0, 1]),
    ([-1e-7, 1e-7, 0.0], [0, 2, 1]),
    # a run of neighbours each within the tolerance is one group, though its ends are not
    ([1.0, 1.0 + 8e-10, 1.0 + 1.6e-9], [0, 0, 0]),
    # zero beside a tiny value: distinct (relative to the tiny one)
    ([0.0, 1e-300, 1.0], [0, 1, 2]),
]


def _expected(values, groups):
    v = np.asarray(values, dtype=float)
    g = np.asarray(groups)
    return np.array([v[g == gi].min() for gi in g])


@pytest.mark.parametrize(("values", "groups"), TABLE)
def test_resolve_ties_groups_by_the_relative_rule(values, groups):
    out = resolve_ties(values)
    np.testing.assert_array_equal(out, _expected(values, groups))
    # the same block scaled by a power of two, or reversed, groups the same way
    np.testing.assert_array_equal(resolve_ties(np.asarray(values) * 2.0**-40),
                                  _expected(values, groups) * 2.0**-40)
    np.testing.assert_array_equal(resolve_ties(values[::-1]), _expected(values, groups)[::-1])


def test_resolve_ties_rtol_and_atol_arguments():
    assert resolve_ties([1.0, 1.0 + 1e-6], rtol=1e-5).tolist() == [1.0, 1.0]
    assert resolve_ties([1.0, 1.0 + 1e-6]).tolist() == [1.0, 1.0 + 1e-6]
    # an explicit absolute tolerance ties small values that the relative rule keeps apart
    assert resolve_ties([1e-7, 1.5e-7], atol=1e-6).tolist() == [1e-7, 1e-7]
    assert resolve_ties([1e-7, 1.5e-7]).tolist() == [1e-7, 1.5e-7]
    assert TIE_RTOL == 1e-9


def test_resolve_ties_is_blockwise_on_the_last_axis():
    x = np.array([[1e-7, 1.5e-7, 2e-7], [1000.0, 1000.0 + 5e-7, 999.0]])
    out = resolve_ties(x)
    np.testing.assert_array_equal(out[0], x[0])                  # no tie among tiny values
    np.testing.assert_array_equal(out[1], [1000.0, 1000.0, 999.0])


# blocks at very different magnitudes; near-ties only where the relative rule says so
RAW = np.array([
    [1.0e-7, 1.2e-7, 1.4e-7],                 # a participant in other units: no tie
    [1000.0, 1000.0 + 5e-7, 1003.0],          # near-tie of the first two
    [1e12, 1e12 + 100.0, 1e12 - 5000.0],      # near-tie at 1e12
    [-1000.0, -1003.0, -1000.0 - 4e-7],       # negative, near-tie of first and last
    [5.0, 3.0, 4.0],
    [7.0, 9.0, 8.0],
    [2.5, 1.5, 3.5],
])
# the same study with the ties made exact by hand
EXACT = RAW.copy()
EXACT[1, 1] = 1000.0
EXACT[2, 1] = 1e12
EXACT[3, 2] = -1000.0


def test_friedman_at_mixed_magnitudes_matches_scipy_on_the_exact_ties():
    ref = stats.friedmanchisquare(*EXACT.T)
    r = friedman(to_long(RAW), dv="y")
    assert r.statistic == pytest.approx(ref.statistic, rel=1e-12)
    assert r.pvalue == pytest.approx(ref.pvalue, rel=1e-12)
    # and the data as typed differ from that: the near-ties are what the rule decides
    assert stats.friedmanchisquare(*RAW.T).statistic != pytest.approx(ref.statistic)


def test_conover_at_mixed_magnitudes_matches_scikit_posthocs_on_the_exact_ties():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = sp.posthoc_conover_friedman(EXACT).to_numpy()
    mine = durbin_conover(to_long(RAW), dv="y").matrix("pvalue").to_numpy()
    np.testing.assert_allclose(mine, ref, rtol=1e-10, atol=1e-12)


def _signed_rank_brute(d):
    """Two-sided exact conditional signed-rank p (mid-ranks of |d|, zeros dropped) and T+,
    from all 2^m sign patterns."""
    d = np.asarray([v for v in d if v != 0], dtype=float)
    r = stats.rankdata(np.abs(d))
    t = r[d > 0].sum()
    ts = np.array([sum(ri for ri, s in zip(r, signs, strict=True) if s)
                   for signs in itertools.product([True, False], repeat=d.size)])
    p = min(1.0, 2 * min(np.mean(ts <= t + 1e-9), np.mean(ts >= t - 1e-9)))
    return t, p, d.size


# one pair: a participant near 1e-7 beside participants near 1000 and 1e12
PAIR_RAW = np.array([
    [1.0e-7, 1.2e-7],            # a 17 % difference: not zero
    [1000.0, 1003.0],
    [1000.0, 1000.0 + 5e-7],     # a near-tie: zero
    [1010.0, 1002.0],
    [990.0, 995.0],
    [1e12, 1e12 + 100.0],        # a near-tie at 1e12: zero
    [1e12, 1e12 + 6e3],
    [1001.0, 1007.0],
])
PAIR_EXACT_D = np.array([1.0e-7 - 1.2e-7, -3.0, 0.0, 8.0, -5.0, 0.0, -6e3, -6.0])


def test_wilcoxon_at_mixed_magnitudes_keeps_the_small_participants_difference():
    t_plus, p, n = _signed_rank_brute(PAIR_EXACT_D)
    row = paired_posthoc(to_long(PAIR_RAW), dv="y", method="wilcoxon-exact").table.iloc[0]
    assert int(row["n"]) == n == 6
    assert row["statistic"] == t_plus
    assert row["pvalue"] == pytest.approx(p, abs=1e-12)


def test_sign_flip_at_mixed_magnitudes_equals_enumeration():
    row = paired_posthoc(to_long(PAIR_RAW), dv="y", method="sign-flip").table.iloc[0]
    assert row["pvalue"] == pytest.approx(sign_flip_exact_p(PAIR_EXACT_D), abs=1e-12)


def test_noise_level_differences_of_large_values_are_tied_differences():
    # |d| = 0.01 at values near 1e6 carries float noise of ~1e-10 (1e-8 relative, above
    # TIE_RTOL): equal differences of different blocks tie by the values' own scale
    base = np.array([1e6 + 0.1, 2e6 + 0.3, 3e6 + 0.7, 5.0, 9.0])
    x = np.column_stack([base + 0.01, base])
    d = x[:, 0] - x[:, 1]
    assert len(set(np.abs(d).tolist())) > 1                         # noise in the floats
    t_plus, p, n = _signed_rank_brute(np.full(5, 0.01))              # five tied |d|
    row = paired_posthoc(to_long(x), dv="y", method="wilcoxon-exact").table.iloc[0]
    assert (row["statistic"], int(row["n"])) == (t_plus, n) == (15.0, 5)
    assert row["pvalue"] == pytest.approx(p, abs=1e-12) == 2 / 32


def test_effect_sizes_at_mixed_magnitudes_use_the_same_differences():
    # matched-pairs rank-biserial (T+ - T-)/(T+ + T-) on the mid-ranks of the non-zero |d|
    d = PAIR_EXACT_D[PAIR_EXACT_D != 0]
    r = stats.rankdata(np.abs(d))
    rbc = (r[d > 0].sum() - r[d < 0].sum()) / r.sum()
    row = paired_effects(to_long(PAIR_RAW), dv="y").table.iloc[0]
    assert row["rank_biserial"] == pytest.approx(rbc, abs=1e-12)
    assert row["median_difference"] == pytest.approx(np.median(PAIR_EXACT_D), abs=1e-9)


def test_differences_of_large_values_tie_by_the_values_scale_not_their_own():
    """|d| = 0.5 and 0.5001 computed from values near 1e6 are tied by the documented rule
    (gap 1e-4 <= TIE_RTOL x 1e6 = 1e-3), not by one relative to |d| itself (5e-10): with
    opposite signs the tie changes T+ (8.5 with the mid-ranks of the tie, 8 without).
    Expected from the brute-force signed-rank enumeration of the exactly tied differences."""
    x = np.column_stack([[1e6 + 0.5, 1e6, 3.0, 5.0, 1.0], [1e6, 1e6 + 0.5001, 1.0, 2.0, 5.0]])
    t_plus, p, n = _signed_rank_brute(np.array([0.5, -0.5, 2.0, 3.0, -4.0]))
    assert t_plus == 8.5
    row = paired_posthoc(to_long(x), dv="y", method="wilcoxon-exact").table.iloc[0]
    assert (row["statistic"], int(row["n"])) == (t_plus, n)
    assert row["pvalue"] == pytest.approx(p, abs=1e-12)
