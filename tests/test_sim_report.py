"""The simulation report section: tables, figures and rule-computed sentences."""

import pytest
from sim_fixtures import tiny_circuit

from assistme_study.report.build import ReportContext
from assistme_study.report.simulation_section import _sentences, simulation_section


def test_section_builds_tables_figures_and_text(tmp_path, small_figures):
    ctx = ReportContext(out=str(tmp_path / "rep"), data=[], compare=("paper",))
    md, htm = simulation_section(ctx, experienced_n=1, impaired_n=1,
                                 circuit=tiny_circuit(tmp_path))
    for name in ("sim_experienced_controllers", "sim_impaired_controllers",
                 "sim_experienced_vs_paper", "sim_impaired_speed_profile"):
        assert name in ctx.tables
        assert (tmp_path / "rep" / "tables" / f"{name}.csv").exists()
    for fig in ctx.figures:
        assert fig.endswith(".png")
        assert (tmp_path / "rep" / "figures").joinpath(fig.rsplit("/", 1)[-1]).exists()
    assert "## Simulated studies on the tiny circuit" in md and "<h2>" in htm
    assert "is the fastest condition" in md


class _F:
    def __init__(self, p):
        self.df, self.statistic, self.pvalue, self.n = 2, 6.0, p, 4


class _Res:
    def __init__(self, completed=True):
        import pandas as pd

        self.summary = pd.DataFrame({"completed": [completed]})
        self.settings = {"max_time_s": 900.0}


@pytest.mark.parametrize(("times", "coll", "expect", "absent"), [
    ({"NA": 110, "RB": 150, "ASC": 130}, {"NA": 0.5, "RB": 0.25, "ASC": 0.0},
     ["ASC is faster than RB by 20 s", "ASC: 0 collisions per trial against NA's 0.5 (100 %"],
     ["not faster", "paper"]),
    ({"NA": 110, "RB": 130, "ASC": 250}, {"NA": 0.0, "RB": 0.0, "ASC": 0.0},
     ["ASC is not faster than RB here: 250 s against 130 s.", "No condition had a collision"],
     ["as the paper found", "paper"]),
])
def test_sentences_follow_the_numbers(times, coll, expect, absent):
    import pandas as pd

    tab = pd.DataFrame({"condition": list(times), "time_mean_s": list(times.values()),
                        "collisions_per_trial": list(coll.values()),
                        "reduced_share": [0.0, 0.3, 0.8]})
    text = " ".join(_sentences("x", _Res(), {"score": type("M", (), {"friedman": _F(0.2)})},
                               tab))
    for e in expect:
        assert e in text
    for a in absent:
        assert a not in text
    assert "do not differ detectably" in text


def test_paper_is_named_only_when_compared():
    import pandas as pd

    tab = pd.DataFrame({"condition": ["NA", "RB", "ASC"], "time_mean_s": [110, 150, 130],
                        "collisions_per_trial": [0.5, 0.25, 0.0],
                        "reduced_share": [0.0, 0.3, 0.8]})
    m = {"score": type("M", (), {"friedman": _F(0.2)})}
    assert "paper" not in " ".join(_sentences("x", _Res(), m, tab))
    assert "as the paper found" in " ".join(_sentences("x", _Res(), m, tab, paper=True))


def test_section_without_compare_has_no_paper_table(tmp_path, small_figures):
    ctx = ReportContext(out=str(tmp_path / "rep"), data=[])
    md, _ = simulation_section(ctx, experienced_n=1, impaired_n=1,
                               circuit=tiny_circuit(tmp_path))
    assert "sim_experienced_vs_paper" not in ctx.tables
    assert "paper" not in md.lower() and "issue" not in md.lower()
