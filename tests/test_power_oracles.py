"""Power against numbers from outside the engine: enumerations written here (with SciPy's
Friedman test, the single-study exact p of assistme_study.stats and SciPy's
Dirichlet-multinomial), exact sizes under H0 by enumerating every arrangement, the Bayesian
bootstrap against a direct loop with scipy.stats.friedmanchisquare, --effect against a plain
simulation loop, Conover's degenerate studies against scikit-posthocs (issue 21 §7)."""

import itertools
import math
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import assistme_study as am
from assistme_study import planning as pw
from assistme_study.stats import exact_friedman_pvalue

PAPER = "data/paper_trials_long.csv"
LEVEL = 0.05


def trials_of(blocks, conds=("NA", "RB", "ASC")):
    """A TrialTable of (B, k) values used as both time and collisions."""
    rows = [{"participant": f"p{i}", "condition": c, "time_s": float(b[j]) + 100.0,
             "collisions": float(b[j])}
            for i, b in enumerate(blocks) for j, c in enumerate(conds)]
    return am.trials_from_frame(pd.DataFrame(rows))


def chi2_and_exact(x):
    """(chi-square p, exact p) of one (n, k) study, without assistme_study.stats.batch."""
    x = np.asarray(x, dtype=float)
    if np.all(x == x[:, :1]):             # every block tied: no evidence (p = 1)
        return 1.0, 1.0
    return float(stats.friedmanchisquare(*x.T).pvalue), exact_friedman_pvalue(x)[0]


# paper, Table: collisions of the 4 participants in NA, RB, ASC
PAPER_TYPES = [np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([1.0, 1, 0])]
PAPER_COUNTS = np.array([2, 1, 1])        # participants 1 and 3 tied, 2 and 4 as above


def enumerate_types(n, pmf):
    """Power of chi2 and exact over every composition (a, b, c) of n, weighted by pmf."""
    chi = ex = total = 0.0
    for a in range(n + 1):
        for b in range(n + 1 - a):
            c = n - a - b
            pr = pmf(np.array([a, b, c]))
            x = np.array([PAPER_TYPES[0]] * a + [PAPER_TYPES[1]] * b + [PAPER_TYPES[2]] * c)
            pc, pe = chi2_and_exact(x)
            chi += pr * (pc <= LEVEL)
            ex += pr * (pe <= LEVEL)
            total += pr
    assert total == pytest.approx(1.0, abs=1e-12)
    return chi, ex


@pytest.mark.parametrize(("n", "chi_ref", "exact_ref"), [(8, 0.6914, 0.3975),
                                                         (12, 0.9404, 0.8213)])
def test_exact_power_equals_the_enumeration_over_the_papers_block_types(n, chi_ref,
                                                                        exact_ref):
    # issue 21: "an enumeration over the three block types gives 0.6914 / 0.9404 and
    # 0.3975 / 0.8213" (resampling the paper's collisions with equal weights)
    def multinomial(d):
        return stats.multinomial.pmf(d, n, PAPER_COUNTS / 4)

    chi, ex = enumerate_types(n, multinomial)
    assert round(chi, 4) == chi_ref and round(ex, 4) == exact_ref
    res = pw.power(PAPER, participants=[n], metrics="collisions", tests="chi2,exact",
                   source_uncertainty="none")
    rows = res.rows.set_index("test")
    assert (rows["method"] == "exact").all()
    assert rows.loc["chi2", "power"] == pytest.approx(chi, abs=1e-12)
    assert rows.loc["exact", "power"] == pytest.approx(ex, abs=1e-12)
    assert rows.loc["exact", "ci_low"] == rows.loc["exact", "ci_high"] == rows.loc["exact",
                                                                                   "power"]


@pytest.mark.parametrize("n", [4, 8])
def test_bayesian_bootstrap_exact_power_is_the_dirichlet_multinomial_sum(n):
    # Dirichlet(1, 1, 1, 1) weights over the 4 participants, then n draws: the counts of the
    # three block types are Dirichlet-multinomial with alpha = participants per type
    def polya(d):
        return stats.dirichlet_multinomial.pmf(d, PAPER_COUNTS.astype(float), n)

    chi, ex = enumerate_types(n, polya)
    res = pw.power(PAPER, participants=[n], metrics="collisions", tests="chi2,exact")
    assert res.source_uncertainty == "bayesian-bootstrap"
    rows = res.rows.set_index("test")
    assert rows.loc["chi2", "power"] == pytest.approx(chi, abs=1e-12)
    assert rows.loc["exact", "power"] == pytest.approx(ex, abs=1e-12)
    # the pilot's uncertainty spreads the studies: fewer reach the level at n = 8
    none = pw.power(PAPER, participants=[n], metrics="collisions", tests="chi2",
                    source_uncertainty="none").rows["power"].iloc[0]
    assert (rows.loc["chi2", "power"] < none) == (n == 8)


def null_size_by_enumeration(source, n):
    """Size (chi2, exact) under H0 when n blocks are drawn with equal weights from
    ``source`` (rows) and each is arranged uniformly: every sequence of source blocks and
    every arrangement enumerated."""
    k = source.shape[1]
    B = source.shape[0]
    arrs = [np.unique(np.array(list(itertools.permutations(b))), axis=0) for b in source]
    chi = ex = 0.0
    for seq in itertools.product(range(B), repeat=n):
        choices = [arrs[i] for i in seq]
        w_seq = 1.0 / B**n
        studies = np.array([np.stack(c) for c in itertools.product(*choices)])   # (A, n, k)
        w_arr = 1.0 / math.prod(len(c) for c in choices)
        r = stats.rankdata(studies, axis=-1)
        R = r.sum(axis=1)
        T = ((R - n * (k + 1) / 2) ** 2).sum(axis=1)
        ties = (r**2).sum(axis=(1, 2)) - n * k * (k + 1) ** 2 / 4
        with np.errstate(invalid="ignore", divide="ignore"):
            q = np.where(ties > 0, (k - 1) * T / np.where(ties > 0, ties, 1), 0.0)
        p_chi = np.where(ties > 0, stats.chi2.sf(q, k - 1), 1.0)
        # exact p: the share of arrangements at least as extreme (T is the statistic's
        # increasing function for these blocks)
        Ts = np.sort(T)
        p_ex = (Ts.size - np.searchsorted(Ts, T - 1e-9, side="left")) / Ts.size
        chi += w_seq * w_arr * np.sum(p_chi <= LEVEL)
        ex += w_seq * w_arr * np.sum(p_ex <= LEVEL * (1 + 1e-9))
    return chi, ex


@pytest.mark.parametrize(("source", "n", "published"), [
    # k = 3 without ties: issue 21's sizes at n = 4 (0.0694 chi-square, 0.0417 exact)
    (np.array([[1.0, 2, 3], [3, 1, 2]]), 4, (0.0694, 0.0417)),
    (np.array([[1.0, 2, 3], [1, 1, 2]]), 4, None),          # ties in one source block
    (np.array([[1.0, 2, 3, 4], [2, 4, 1, 3]]), 3, None),    # k = 4 without ties, (4!)^3
    (np.array([[1.0, 1, 2, 3], [2, 2, 1, 1]]), 3, None),    # k = 4, two tie patterns
])
def test_exact_sizes_under_h0_equal_the_enumeration_of_every_arrangement(source, n,
                                                                          published):
    chi, ex = null_size_by_enumeration(source, n)
    conds = [f"c{j}" for j in range(source.shape[1])]
    res = pw.power(trials_of(source, conds), participants=[n], null=True, metrics="collisions",
                   tests="chi2,exact", source_uncertainty="none", method="exact")
    rows = res.rows.set_index("test")
    assert rows.loc["chi2", "power"] == pytest.approx(chi, abs=1e-12)
    assert rows.loc["exact", "power"] == pytest.approx(ex, abs=1e-12)
    assert rows.loc["exact", "power"] <= LEVEL + 1e-12           # the exact test keeps it
    if published is not None:
        assert (round(chi, 4), round(ex, 4)) == published


def test_bayesian_bootstrap_monte_carlo_agrees_with_a_direct_scipy_loop():
    # 2000 studies of 8 from a 4-participant source, Dirichlet weights drawn per study; the
    # loop is independent of the engine (its own stream, numpy's choice, SciPy's Friedman
    # test). With equal weights the power is 0.37, with the Bayesian bootstrap 0.53: the
    # check would see the weights dropped
    src = np.array([[1.0, 2, 3], [1, 2, 3], [1, 3, 2], [3, 2, 1]])
    S, n = 2000, 8
    trials = trials_of(src)
    res = pw.power(trials, participants=[n], studies=S, max_studies=S, metrics="collisions",
                   tests="chi2", method="monte-carlo", seed=3)
    ours = res.rows["power"].iloc[0]
    rng = np.random.default_rng(12345)
    hits = 0
    for _ in range(S):
        w = rng.dirichlet(np.ones(src.shape[0]))
        x = src[rng.choice(src.shape[0], size=n, p=w)]
        hits += stats.friedmanchisquare(*x.T).pvalue <= LEVEL
    loop = hits / S
    se = math.sqrt(ours * (1 - ours) / S + loop * (1 - loop) / S)
    assert abs(ours - loop) <= 3 * se, (ours, loop, se)
    # the exact Polya sum (checked against SciPy above) and the equal-weights answer
    exact = pw.power(trials, participants=[n], metrics="collisions", tests="chi2",
                     method="exact").rows["power"].iloc[0]
    flat = pw.power(trials, participants=[n], metrics="collisions", tests="chi2",
                    method="exact", source_uncertainty="none").rows["power"].iloc[0]
    one = math.sqrt(ours * (1 - ours) / S)
    assert abs(ours - exact) <= 3 * one and abs(ours - flat) > 6 * one, (ours, exact, flat)


def test_effect_agrees_with_a_plain_simulation_loop():
    means, sd, rho, rates = np.array([100.0, 108, 104]), 10.0, 0.5, np.array([1.0, 0.4, 0.6])
    S, n = 1000, 8
    eff = am.Effect(means=tuple(means), sd=sd, correlation=rho, collisions=tuple(rates),
                    conditions=("NA", "RB", "ASC"))
    res = pw.power(effect=eff, participants=[n], studies=S, max_studies=S,
                   metrics="time,score", tests="chi2", seed=4)
    assert res.source_uncertainty == "none" and res.conditions == ("NA", "RB", "ASC")
    rng = np.random.default_rng(99)
    hits = {"time": 0, "score": 0}
    for _ in range(S):
        shared = rng.normal(size=(n, 1)) * sd * math.sqrt(rho)
        t = means + shared + rng.normal(size=(n, 3)) * sd * math.sqrt(1 - rho)
        c = rng.poisson(rates, size=(n, 3))
        for metric, v in (("time", t), ("score", t + 5 * c)):
            hits[metric] += stats.friedmanchisquare(*v.T).pvalue <= LEVEL
    for metric in ("time", "score"):
        ours = res.rows.set_index("metric").loc[metric, "power"]
        loop = hits[metric] / S
        se = math.sqrt(ours * (1 - ours) / S + loop * (1 - loop) / S)
        assert abs(ours - loop) <= 3 * se, (metric, ours, loop)


@pytest.mark.parametrize(("means", "rho"), [(None, 0.0), ((120.0, 150, 135), 0.6),
                                            ((1.0, 2, 3, 2.5), -0.2)])
def test_effect_kendall_w_is_the_population_w_of_the_times(means, rho):
    # independent: expected ranks within a participant by simulating 400,000 participants
    eff = pw.Effect(means=means, sd=12.0, correlation=rho, kendall_w=0.3,
                    k=None if means else 3)
    e = eff.resolved()
    k = len(e["means"])
    cov = 144.0 * ((1 - rho) * np.eye(k) + rho)
    rng = np.random.default_rng(7)
    x = rng.multivariate_normal(e["means"], cov, size=400_000)
    rbar = stats.rankdata(x, axis=1).mean(axis=0)
    w = 12 * ((rbar - (k + 1) / 2) ** 2).sum() / (k * (k * k - 1))
    assert w == pytest.approx(0.3, abs=0.004)
    assert e["kendall_w"] == pytest.approx(0.3, abs=1e-9)
    if means is not None:                               # the shape is kept
        d = np.asarray(means) - np.mean(means)
        np.testing.assert_allclose((e["means"] - e["means"].mean()) / e["scale"], d)


def conover_by_scikit_posthocs(x):
    import scikit_posthocs as sp

    n = x.shape[0]
    df = pd.DataFrame({"s": np.repeat(np.arange(n), 3), "c": np.tile(["NA", "RB", "ASC"], n),
                       "y": x.ravel()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # its x/0 on degenerate studies
        return sp.posthoc_conover_friedman(df, y_col="y", group_col="c", block_col="s",
                                           block_id_col="s", melted=True)


@pytest.mark.parametrize("n", [4, 6])
def test_conover_degenerate_studies_against_scikit_posthocs(n):
    # three participants rank NA < RB < ASC, one RB < NA < ASC: at n = 4 a third of the
    # studies have every participant ranking alike (zero rank variance). scikit-posthocs
    # 0.19 gives t = inf, p = 0 there (it divides by the zero variance), so its raw rate is
    # our ``power``; without those studies (identified here from the ranks) it is
    # ``power_excluding_degenerate``
    src = np.array([[1.0, 2, 3]] * 3 + [[2.0, 1, 3]])
    res = pw.power(trials_of(src), participants=[4, 6], metrics="time", tests="conover",
                   source_uncertainty="none", method="exact")
    raw, excl, deg = {}, {}, 0.0
    for a in range(n + 1):                              # a studies of the majority type
        pr = stats.binom.pmf(a, n, 0.75)
        m = conover_by_scikit_posthocs(np.array([src[0]] * a + [src[3]] * (n - a)))
        degenerate = a in (0, n)                        # every block ranks alike
        deg += pr * degenerate
        for a_, b_ in (("NA", "RB"), ("NA", "ASC"), ("RB", "ASC")):
            hit = bool(m.loc[a_, b_] <= LEVEL)
            raw[f"{a_}-{b_}"] = raw.get(f"{a_}-{b_}", 0.0) + pr * hit
            excl[f"{a_}-{b_}"] = excl.get(f"{a_}-{b_}", 0.0) + pr * (hit and not degenerate)
    rows = res.rows[res.rows.n == n].set_index("pair")
    assert deg == pytest.approx(0.75**n + 0.25**n)
    for pair in raw:
        assert rows.loc[pair, "power"] == pytest.approx(raw[pair], abs=1e-12)
        assert rows.loc[pair, "power_excluding_degenerate"] == pytest.approx(excl[pair],
                                                                             abs=1e-12)
        assert rows.loc[pair, "degenerate_rate"] == pytest.approx(deg, abs=1e-12)
    assert raw["NA-ASC"] - excl["NA-ASC"] == pytest.approx(deg)   # all degenerate reject
    # the smallest n is decided without them: NA-ASC is 1.0 raw at n = 4 (which would read
    # "<= 4"), 0.68 / 0.82 without at n = 4 / 6: 80% first at 6
    m80 = res.min_n[(res.min_n.pair == "NA-ASC") & (res.min_n.target == 0.8)].iloc[0]
    if n == 4:
        assert raw["NA-ASC"] >= 0.8 > excl["NA-ASC"]
    else:
        assert excl["NA-ASC"] >= 0.8
        # 5 was not tried: between 5 and 6; counting the degenerate studies as rejections
        # (scikit-posthocs' raw rate) it would be <= 4, and both are said
        assert (m80.n, m80.bound) == (6, "between")
        assert m80.text.startswith("between 5 and 6 with the degenerate studies as no "
                                   "rejection; ≤ 4 counting them as rejections (degenerate: ")
        assert (m80.n_including_degenerate, m80.bound_including_degenerate) == (4, "at_most")


def test_the_smallest_n_no_longer_depends_on_the_seed():
    # issue 21: min n for 80% exact power on collisions was 12 with seeds 0, 2, 3 and "not
    # reached" with seed 1 (true power at 12: 0.8213, by the enumeration above)
    # (11 is not tried by the default sizes: "between 9 and 12")
    for uncertainty, expect in (("none", "between 9 and 12"), ("bayesian-bootstrap", None)):
        texts = set()
        for seed in range(4):
            res = pw.power(PAPER, metrics="collisions", tests="exact", seed=seed,
                           source_uncertainty=uncertainty)
            texts.add(res.min_n[res.min_n.target == 0.8].iloc[0].text)
        assert len(texts) == 1 and (expect is None or texts == {expect})
