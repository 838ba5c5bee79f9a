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
    # the experienced pool drives the deployed set; the impaired pool is labelled
    assert "Controllers: the deployed set" in md
    assert "### Impaired pool (illustrative)" in md and "is illustrative" in md
    assert "### Experienced pool\n" in md
    # one parenthesis, the participant count in the singular for one (finding 14 wording)
    assert "- impaired pool (illustrative; 1 participant, seed " in md
    assert "- experienced pool (1 participant, seed " in md
    assert ") (" not in md


class _F:
    def __init__(self, p):
        self.df, self.statistic, self.pvalue, self.n = 2, 6.0, p, 4
        self.kendall_w = 0.75


class _Res:
    def __init__(self, completed=True):
        import pandas as pd

        self.summary = pd.DataFrame({"completed": [completed]})
        self.settings = {"max_time_s": 900.0}


@pytest.mark.parametrize(("times", "coll", "expect", "absent"), [
    ({"NA": 110, "RB": 150, "ASC": 130}, {"NA": 0.5, "RB": 0.25, "ASC": 0.0},
     ["ASC is faster than RB by 20.0 s",
      "ASC: 0.00 collisions per trial against NA's 0.50 (100%"],
     ["not faster", "paper"]),
    ({"NA": 110, "RB": 130, "ASC": 250}, {"NA": 0.0, "RB": 0.0, "ASC": 0.0},
     ["ASC is not faster than RB here: 250.0 s against 130.0 s.",
      "No condition had a collision"],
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
    # the calibration's source file may be named; the paper may not
    text = md.lower().replace("paper_trials_long.csv", "")
    assert "paper" not in text and "issue" not in text


def test_unfinished_trials_are_listed_by_participant_and_condition():
    import pandas as pd

    res = _Res()
    res.summary = pd.DataFrame({"participant": ["P001", "P001", "P002", "P003"],
                                "condition": ["NA", "RB", "ASC", "NA"],
                                "completed": [False, True, False, True]})
    tab = pd.DataFrame({"condition": ["NA", "RB", "ASC"], "time_mean_s": [110, 150, 130],
                        "collisions_per_trial": [0.5, 0.25, 0.0],
                        "reduced_share": [0.0, 0.3, 0.8]})
    text = " ".join(_sentences("x", res, {"score": type("M", (), {"friedman": _F(0.2)})}, tab))
    assert "2 trial(s) did not finish within 900 s" in text
    assert "P001 (NA); P002 (ASC)." in text
    res.summary["completed"] = True
    text = " ".join(_sentences("x", res, {"score": type("M", (), {"friedman": _F(0.2)})}, tab))
    assert "did not finish" not in text


def test_validation_sentences_follow_the_pool_table():
    from types import SimpleNamespace

    from assistme_study.report.simulation_section import _validation_sentences

    val = {"NA__time_mean_s": dict(observed=112, study_lo=97, study_hi=127, simulated=113,
                                   lo=100, hi=130),
           "RB__time_mean_s": dict(observed=150, study_lo=126, study_hi=173, simulated=118,
                                   lo=110, hi=130),
           "ASC-RB__time_mean_diff_s": dict(observed=-12.5, study_lo=-25, study_hi=0.1,
                                            simulated=-3, lo=-9, hi=4)}
    pool = SimpleNamespace(calibration={"validation": val, "conditions": ["NA"],
                                        "source": "s.csv"})
    out = _validation_sentences(pool)
    assert out[0].startswith("Calibrated on s.csv (NA); 1 of 2 predictions")
    assert any(s.startswith("RB mean time (s): predicted 118.0, outside") for s in out)
    assert any(s.startswith("ASC-RB mean within-participant time difference (s): predicted "
                            "-3.0, inside") for s in out)
    assert not any(s.startswith("NA ") for s in out)  # fitted, not predicted
    assert _validation_sentences(SimpleNamespace(calibration=None)) == []


def test_sentences_round_times_shares_and_write_friedman_in_apa_style():
    import pandas as pd

    tab = pd.DataFrame({"condition": ["NA", "RB", "ASC"],
                        "time_mean_s": [137.225, 150.04, 137.26],
                        "collisions_per_trial": [0.55, 0.337, 0.0],
                        "reduced_share": [0.0, 0.38727, 0.04512]})
    f = _F(0.0183)
    f.statistic, f.n, f.kendall_w = 8.0, 20, 0.2
    text = " ".join(_sentences("x", _Res(), {"score": type("M", (), {"friedman": f})}, tab))
    # by hand: 137.225 -> 137.2 (half away from zero on the decimal), 137.26 -> 137.3
    assert "mean completion time NA 137.2 s, ASC 137.3 s, RB 150.0 s" in text
    assert "ASC is faster than RB by 12.8 s on average" in text       # 150.04 - 137.26
    # (0.55 - 0.337) / 0.55 = 0.3873 -> 39 %
    assert "RB: 0.34 collisions per trial against NA's 0.55 (39% fewer)" in text
    assert "Share of samples with the demand reduced: RB 39%, ASC 4.5%." in text
    assert ("Friedman's test on the score (alpha = 5 s): \u03c7\u00b2(2, N = 20) = 8.00, "
            "p = .018, W = .20: the conditions differ at the 5% level.") in text
    assert "chi2(" not in text and "0.0183" not in text and "137.225" not in text
    # a gap that rounds to 0.0 s is said as less than 0.1 s, not "by 0.0 s"
    tab["time_mean_s"] = [110.0, 130.02, 130.0]
    text = " ".join(_sentences("x", _Res(), {"score": type("M", (), {"friedman": f})}, tab))
    assert "ASC is faster than RB by less than 0.1 s on average" in text


def test_validation_sentences_round_times_and_collisions_and_write_one_percent():
    # the reviewer's numbers: times to 0.1 s, collisions per trial to 0.01 (by hand, halves
    # away from zero on the decimal), "95%" as in the rest of the report
    import re
    from types import SimpleNamespace

    from assistme_study.report.simulation_section import _validation_sentences

    val = {"ASC__time_mean_s": dict(observed=137.25, study_lo=125.5299, study_hi=148.9701,
                                    simulated=132.055, lo=120, hi=140),
           "RB__collision_rate": dict(observed=0.25, study_lo=0.0063, study_hi=1.3929,
                                      simulated=0.775, lo=0, hi=2),
           # outside by less than 0.05 s: printed to 0.01 s, not as "149.0 ... 149.0]"
           "RB__time_mean_s": dict(observed=149.75, study_lo=126.1349, study_hi=148.9701,
                                   simulated=149.02, lo=120, hi=160),
           "ASC__time_sd_s": dict(observed=7.3655, study_lo=4.1725, study_hi=27.4625,
                                  simulated=12.0556, lo=3, hi=20)}
    pool = SimpleNamespace(calibration={"validation": val, "conditions": ["NA"],
                                        "source": "s.csv"})
    out = _validation_sentences(pool)
    assert ("ASC mean time (s): predicted 132.1, inside the calibration study's 95% interval "
            "[125.5, 149.0] (observed 137.3).") in out
    assert ("RB collisions per trial: predicted 0.78, inside the calibration study's 95% "
            "interval [0.01, 1.39] (observed 0.25).") in out
    assert ("RB mean time (s): predicted 149.02, outside the calibration study's 95% "
            "interval [126.13, 148.97] (observed 149.75).") in out
    assert ("ASC SD of time between participants (s): predicted 12.1, inside the calibration "
            "study's 95% interval [4.2, 27.5] (observed 7.4).") in out
    assert out[0].startswith("Calibrated on s.csv (NA); 3 of 4 predictions of the other "
                             "conditions fall inside that study's 95% intervals:")
    text = " ".join(out)
    assert not re.search(r"\d %", text)
    assert not re.search(r"\d\.\d{3}", text)        # nothing printed beyond 0.01


def test_simulation_sentences_write_percent_as_the_report_does():
    import re

    import pandas as pd

    tab = pd.DataFrame({"condition": ["NA", "RB", "ASC"], "time_mean_s": [110, 150, 130],
                        "collisions_per_trial": [0.5, 0.25, 0.75],
                        "reduced_share": [0.0, 0.045, 0.11]})
    text = " ".join(_sentences("x", _Res(), {"score": type("M", (), {"friedman": _F(0.2)})},
                               tab))
    assert "RB: 0.25 collisions per trial against NA's 0.50 (50% fewer)." in text
    assert "ASC: 0.75 collisions per trial against NA's 0.50 (50% more)." in text
    assert "Share of samples with the demand reduced: RB 4.5%, ASC 11%." in text
    assert "at the 5% level" in text
    assert not re.search(r"\d %", text)


def test_calibration_statements_round_as_the_report_does():
    from types import SimpleNamespace

    import pandas as pd

    from assistme_study.sim.calibrate import CalibrationResult

    m = pd.DataFrame([dict(role="prediction", condition="ASC", moment="time_mean_s",
                           observed=137.25, study_lo=125.5299, study_hi=148.9701,
                           simulated=132.055, lo=120.04, hi=140.26, participants=4,
                           simulated_in_study_interval=True),
                      dict(role="prediction", condition="ASC", moment="collision_rate",
                           observed=0.0, study_lo=0.0, study_hi=0.9222, simulated=1.6,
                           lo=0.5, hi=2.755, participants=4,
                           simulated_in_study_interval=False)])
    out = CalibrationResult.statements(SimpleNamespace(moments=m))
    assert out == [
        "ASC mean time (s): the simulator predicts 132.1, inside the study's 95% interval "
        "[125.5, 149.0] (observed 137.3; simulated studies of 4: 120.0 to 140.3).",
        "ASC collisions per trial: the simulator predicts 1.60, outside the study's 95% "
        "interval [0.00, 0.92] (observed 0.00; simulated studies of 4: 0.50 to 2.76)."]
