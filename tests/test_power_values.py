"""Monte Carlo power: the rejection counts of ``am.power`` against tests computed outside the
package on the same resampled studies.

Kept to ``power``'s public contract (its arguments and ``rows``: ``n, metric, test, pair,
studies, rejections``), run as plain Monte Carlo (``method="monte-carlo"``, equal-weight
resampling ``source_uncertainty="none"``, no adaptive rounds ``max_studies=studies``), and its
documented random stream (chunk ``c`` of size ``n`` draws from
``SeedSequence(seed, spawn_key=(n, c, null))``: ``integers(0, B, (m, n))`` picks the blocks,
under H0 ``argsort(random((m, n, k)))`` permutes each block's labels). The references:
``scipy.stats.friedmanchisquare``, SciPy's F distribution for Iman-Davenport,
``scikit_posthocs.posthoc_conover_friedman`` and brute-force enumeration of all (k!)^n
arrangements for the exact p. Two checks need no stream at all: a source whose blocks are all
the same gives every study the same decision, and under H0 the rejection counts scatter
binomially around the size computed by enumeration.
"""

import itertools
import math
import warnings

import numpy as np
import pandas as pd
import pytest
import scikit_posthocs as sp
from brute import friedman_exact_p
from scipy import stats

import assistme_study as am

CONDS = ("NA", "RB", "ASC")
#: plain Monte Carlo with equal weights: the documented stream, rejection counts in every row
MONTE_CARLO = {"method": "monte-carlo", "source_uncertainty": "none"}


def _trials(time, coll):
    rows = [(f"p{i}", c, float(time[i, j]), int(coll[i, j]))
            for i in range(time.shape[0]) for j, c in enumerate(CONDS)]
    return am.trials_from_frame(pd.DataFrame(rows, columns=["participant", "condition",
                                                            "time_s", "collisions"]))


def _source(b=7, seed=0):
    """Continuous times with a shift, collisions a permutation of 0, 1, 3 per participant
    (no ties anywhere, so SciPy's tie correction never divides by zero)."""
    rng = np.random.default_rng(seed)
    time = 120 + 5 * rng.normal(size=(b, 3)) + [0, 6, 3]
    coll = np.array([rng.permutation([0, 1, 3]) for _ in range(b)])
    return time, coll


def _reference_counts(time, coll, *, n, studies, chunk, seed, null, level, alpha, p_adjust):
    """Rejections per (metric, test, pair), from the documented stream and outside tests."""
    B = time.shape[0]
    counts = {}
    for c in range(math.ceil(studies / chunk)):
        m = min(chunk, studies - c * chunk)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n, c, int(null))))
        idx = rng.integers(0, B, size=(m, n))
        order = np.argsort(rng.random((m, n, 3)), axis=-1) if null else None
        for s in range(m):
            for metric, src in (("score", time + alpha * coll), ("time", time),
                                ("collisions", coll.astype(float))):
                x = src[idx[s]]
                if null:
                    x = np.take_along_axis(x, order[s], axis=-1)
                hits = {}
                if np.all(x == x[:, :1]):                   # pragma: no cover - not drawn
                    continue
                f = stats.friedmanchisquare(*x.T)
                chi2 = float(f.statistic)
                hits[("chi2", "")] = f.pvalue
                hits[("exact", "")] = friedman_exact_p(x)
                w = chi2 / (n * 2)
                hits[("iman-davenport", "")] = (0.0 if math.isclose(w, 1.0) else stats.f.sf(
                    (n - 1) * chi2 / (n * 2 - chi2), 2, (n - 1) * 2))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pm = sp.posthoc_conover_friedman(x, p_adjust=p_adjust).to_numpy()
                for i, j in itertools.combinations(range(3), 2):
                    p = pm[i, j]
                    hits[("conover", f"{CONDS[i]}-{CONDS[j]}")] = 0.0 if np.isnan(p) else p
                for key, p in hits.items():
                    counts[(metric, *key)] = counts.get((metric, *key), 0) + int(p <= level)
    return counts


@pytest.mark.parametrize("null", [False, True])
def test_rejections_equal_outside_tests_on_the_same_resampled_studies(null,
                                                                      statsmodels_without_gc):
    time, coll = _source()
    n, studies, chunk, seed, level = 4, 32, 15, 3, 0.1   # chunks of 15, 15 and 2 studies
    res = am.power(_trials(time, coll), participants=[n], studies=studies, chunk_size=chunk,
                   seed=seed, level=level, null=null, p_adjust="holm", alpha=5,
                   max_studies=studies, **MONTE_CARLO)
    expect = _reference_counts(time, coll, n=n, studies=studies, chunk=chunk, seed=seed,
                               null=null, level=level, alpha=5, p_adjust="holm")
    got = {(r.metric, r.test, r.pair): int(r.rejections) for r in res.rows.itertuples()}
    assert set(got) == set(expect)
    assert got == expect
    assert (res.rows["studies"] == studies).all()
    np.testing.assert_array_equal(res.rows["power"], res.rows["rejections"] / studies)


def test_identical_blocks_give_every_study_the_same_decision():
    # every participant drives alike, so every resampled study is the same study, whatever
    # the stream: rejections are 0 or all, as SciPy decides that one study
    time = np.tile([120.0, 131.0, 127.5], (6, 1))
    coll = np.tile([2, 0, 1], (6, 1))
    n, studies = 5, 40
    res = am.power(_trials(time, coll), participants=[n], studies=studies, seed=1,
                   metrics="time", tests="chi2,exact", level=0.05, max_studies=studies,
                   **MONTE_CARLO)
    x = time[:n]
    expect = {"chi2": stats.friedmanchisquare(*x.T).pvalue <= 0.05,
              "exact": friedman_exact_p(x) <= 0.05}
    got = res.rows.set_index("test")["rejections"]
    for test, rejects in expect.items():
        assert got[test] == (studies if rejects else 0), test


def _null_size(n, level):
    """P(p <= level) under H0 for n untied blocks of k = 3, by enumerating all 6^n
    arrangements: (chi-square test, exact test)."""
    perms = np.array(list(itertools.permutations([1.0, 2.0, 3.0])))
    sums = np.zeros((1, 3))
    for _ in range(n):
        sums = (sums[:, None, :] + perms[None, :, :]).reshape(-1, 3)
    t = ((sums - 2 * n) ** 2).sum(axis=1)
    chi2 = 12.0 / (n * 3 * 4) * (sums**2).sum(axis=1) - 3 * n * 4
    p_chi2 = stats.chi2.sf(chi2, 2)
    tail = np.array([np.mean(t >= v - 1e-9) for v in t])          # the exact p of each
    return float(np.mean(p_chi2 <= level)), float(np.mean(tail <= level))


def test_sizes_under_h0_scatter_around_their_enumerated_values():
    time, coll = _source(b=30, seed=5)
    studies, level = 1500, 0.05
    res = am.power(_trials(time, coll), participants=[4], studies=studies, null=True,
                   metrics="time", tests="chi2,exact", seed=11, level=level, **MONTE_CARLO)
    size_chi2, size_exact = _null_size(4, level)
    assert size_exact <= level < size_chi2                 # exact keeps its level at n = 4
    got = res.rows.set_index("test")["rejections"]
    for test, q in (("chi2", size_chi2), ("exact", size_exact)):
        assert abs(got[test] - studies * q) <= 4.5 * math.sqrt(studies * q * (1 - q)), test


def test_a_p_value_equal_to_the_level_rejects():
    # "a study rejects when p <= level": identical blocks make every study the same study
    # with exact p = 6/6^5 = 1/1296; at that level it rejects, just below it does not
    time = np.tile([120.0, 131.0, 127.5], (6, 1))
    coll = np.tile([2, 0, 1], (6, 1))
    p = friedman_exact_p(time[:5])
    assert p == pytest.approx(1 / 1296, rel=1e-12)
    # a level equal to the exact p up to the rounding of either (here 1e-12 relative below
    # it; the computed p is a few ulp off 1/1296) decides as equal: it rejects ('p <=
    # level' with the documented rounding tolerance; 'p < level' would not)
    for level, expect in ((p, 20), (p * (1 - 1e-12), 20), (p * 0.999, 0)):
        res = am.power(_trials(time, coll), participants=[5], studies=20, seed=1,
                       metrics="time", tests="exact", level=level, max_studies=20,
                       **MONTE_CARLO)
        assert int(res.rows["rejections"].iloc[0]) == expect, level
