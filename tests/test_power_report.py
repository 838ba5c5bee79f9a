"""The power report section: tables, figure and sentences that follow from the results."""

import os

import pytest

from assistme_study import _plotstyle
from assistme_study.report import power_section as ps
from assistme_study.report.build import ReportContext


@pytest.fixture(scope="module")
def section(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ps, "STUDIES", 400)
        mp.setattr(ps, "MAX_STUDIES", 1600)
        mp.setattr(ps, "SIZES", (4, 12))
        mp.setattr(ps, "POOL_N", 0)  # the resampled reference study only (fast)
        mp.setattr(_plotstyle, "PNG_DPI", 60)  # the 200 dpi default is tested in test_figures
        said = []
        ctx = ReportContext(out=str(tmp_path_factory.mktemp("report")),
                            data=["data/paper_trials_long.csv", "data/paper_trials_wide.csv"],
                            progress=said.append)
        md, htm = ps.power_section(ctx)
    return ctx, md, htm, said


def test_tables_and_figure(section):
    ctx, md, htm, _ = section
    for name in ("power_resampled", "power_size_resampled", "power_min_n_resampled"):
        assert name in ctx.tables
        assert os.path.exists(os.path.join(ctx.tables_dir, f"{name}.csv"))
    assert os.path.exists(os.path.join(ctx.figures_dir, "power_resampled.png"))
    assert "figures/power_resampled.png" in md and "<img" in htm


def test_progress_inside_the_power_step(section):
    *_, said = section
    assert said[0] == "power: resampled study"
    assert [s.split(":")[1].strip() for s in said if s.startswith("power: n = ")] == [
        "n = 4", "n = 12", "n = 4", "n = 12"]                     # power, then size


def test_sentences_follow_the_results(section):
    ctx, md, _, _ = section
    table = ctx.tables["power_min_n_resampled"]
    size = ctx.tables["power_size_resampled"]
    # a "rejects a true H0 more often" sentence exactly for the tests whose size lies above
    # the level at some n: exactly (an enumerated size) or with its Wilson interval
    exact = size.method == "exact"
    above = size[(exact & (size.power > 0.05 + 1e-12)) | (~exact & (size.ci_low > 0.05))]
    for (test, pair), _ in table.groupby(["test", "pair"]):
        name = f"{test}{' ' + pair if pair else ''} rejects a true H0"
        assert (name in md) == (((above.test == test) & (above.pair == pair)).any())
    rows = ctx.tables["power_resampled"]
    for r in table[table.test == "exact"].itertuples():
        g = rows[(rows.metric == r.metric) & (rows.test == "exact")].sort_values("n")
        hit = g[g.power >= 0.8]
        if hit.empty:
            assert r.n_80 == "not reached within 4–12"
        elif hit.n.min() == 4:
            assert (r.n_80, r.bound_80) == ("≤ 4", "at_most")       # not "4": a bound
        else:   # 5-11 were not tried
            assert (r.n_80, r.bound_80) == ("between 5 and 12", "between")
        assert f"{r.metric}: smallest n for 80% power: chi2 " in md
    # the reference study's participants all rank score identically: that caveat is printed
    assert "every participant of the source ranks the conditions identically" in md
    assert "an optimistic bound" not in md                     # issue 21: it is no bound
    # the source's uncertainty is stated in plain words (Bayesian bootstrap by default)
    assert "treats the 4 observed participants as a sample of the population" in md
    # degenerate studies (zero rank variance): said, and the Conover power without them
    deg = rows[rows.test.isin(["iman-davenport", "conover"]) & (rows.degenerate_rate > 0)]
    assert ("ranks the conditions alike (Kendall's W = 1, zero rank variance)" in md) == (
        not deg.empty)


def test_undecided_sentence_only_when_a_bound_is_undecided(section):
    ctx, md, _, _ = section
    table = ctx.tables["power_min_n_resampled"]
    undecided = (table.bound_80 == "undecided") | (table.bound_90 == "undecided")
    assert ("Undecided at the cap" in md) == bool(undecided.any())


def test_undecided_and_liberal_sentences_appear_exactly_when_they_hold():
    import types

    import pandas as pd

    res = types.SimpleNamespace(metrics=("time",), level=0.05, max_studies=100_000, notes=())
    base = {"metric": "time", "pair": "", "n_80": "12", "bound_80": "exact", "n_90": "16",
            "bound_90": "exact", "size_at_smallest_n": 0.04, "size_max": 0.045,
            "n_size_above_level": ""}
    calm = pd.DataFrame([{**base, "test": "chi2"}, {**base, "test": "exact"}])
    text = " ".join(ps._sentences(res, calm))
    assert "Undecided" not in text and "rejects a true H0" not in text
    assert "time: smallest n for 80% power: chi2 12; exact 12." in text
    open_ = calm.copy()
    open_.loc[0, ["n_90", "bound_90"]] = ["between 12 and 16 (undecided at 10⁵ studies)",
                                          "undecided"]
    open_.loc[0, ["n_size_above_level", "size_max"]] = ["4", 0.069]
    text = " ".join(ps._sentences(res, open_))
    assert ("Undecided at the cap of 100,000 Monte Carlo studies (the interval still "
            "contains the target): time chi2.") in text
    assert "chi2 rejects a true H0 more often than the level 0.05" in text
    assert "The exact test's size is never significantly above the level" in text
