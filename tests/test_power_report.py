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
        mp.setattr(ps, "SIZES", (4, 12))
        mp.setattr(ps, "POOL_N", 0)  # the resampled reference study only (fast)
        mp.setattr(_plotstyle, "PNG_DPI", 60)  # the 200 dpi default is tested in test_figures
        ctx = ReportContext(out=str(tmp_path_factory.mktemp("report")),
                            data=["data/paper_trials_long.csv", "data/paper_trials_wide.csv"])
        md, htm = ps.power_section(ctx)
    return ctx, md, htm


def test_tables_and_figure(section):
    ctx, md, htm = section
    for name in ("power_resampled", "power_size_resampled", "power_min_n_resampled"):
        assert name in ctx.tables
        assert os.path.exists(os.path.join(ctx.tables_dir, f"{name}.csv"))
    assert os.path.exists(os.path.join(ctx.figures_dir, "power_resampled.png"))
    assert "figures/power_resampled.png" in md and "<img" in htm


def test_sentences_follow_the_results(section):
    ctx, md, _ = section
    table = ctx.tables["power_min_n_resampled"]
    size = ctx.tables["power_size_resampled"]
    # a "rejects a true H0 more often" sentence exactly for the tests whose Wilson interval
    # of the size lies above the level at some n
    above = size[size.ci_low > 0.05]
    for (test, pair), _ in table.groupby(["test", "pair"]):
        name = f"{test}{' ' + pair if pair else ''} rejects a true H0"
        assert (name in md) == (((above.test == test) & (above.pair == pair)).any())
    for r in table[table.test == "exact"].itertuples():
        rows = ctx.tables["power_resampled"]
        hit = rows[(rows.metric == r.metric) & (rows.test == "exact") & (rows.power >= 0.8)]
        assert r.n_80 == (hit.n.min() if len(hit) else None)
    # the reference study's participants all rank score identically: that caveat is printed
    assert "every participant of the source ranks the conditions identically" in md
