"""The report's sentences follow the data: four contrasting studies, right and wrong statements.

Each expectation is computed in the test from the raw data (pandas means, SciPy's Friedman
test), not read back from the report builder.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pandas as pd
import pytest
from scipy import stats

from assistme_study.errors import IncompleteBlocksWarning
from assistme_study.report import build_report

DATA = Path(__file__).parents[1] / "data"
CONDS = ["NA", "RB", "ASC"]
BANNED = ("the issue", "the spec", "spec's", "issue expected")


def _frame(rows) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["participant", "condition", "time_s", "collisions"])


def _assistant_best() -> pd.DataFrame:
    # RB lowest mean; rankings disagree between participants (W well below 1)
    times = {1: (130, 120, 125), 2: (118, 121, 119), 3: (140, 128, 150), 4: (122, 125, 121),
             5: (135, 126, 131), 6: (119, 124, 122), 7: (127, 118, 126), 8: (131, 133, 128)}
    return _frame([(p, c, t, 0) for p, ts in times.items() for c, t in zip(CONDS, ts, strict=True)])


def _collision_effect() -> pd.DataFrame:
    # collisions: NA > RB > ASC for most participants, one participant swaps RB and ASC
    col = {1: (4, 2, 0), 2: (3, 1, 0), 3: (5, 2, 1), 4: (4, 1, 0), 5: (3, 2, 0),
           6: (6, 3, 1), 7: (2, 0, 1), 8: (4, 2, 0)}
    times = {1: (120, 125, 123), 2: (131, 128, 130), 3: (118, 122, 117), 4: (125, 121, 126),
             5: (129, 133, 128), 6: (122, 119, 124), 7: (127, 126, 121), 8: (119, 124, 120)}
    return _frame([(p, c, times[p][i], col[p][i]) for p in col for i, c in enumerate(CONDS)])


def _incomplete() -> pd.DataFrame:
    df = pd.read_csv(DATA / "paper_trials_long.csv", keep_default_na=False)
    drop = (df["participant"] == 4) & (df["condition"] == "RB")
    return df[~drop].reset_index(drop=True)


def _build(tmp_path, frame: pd.DataFrame, name: str, **kw) -> str:
    src = tmp_path / f"{name}.csv"
    frame.to_csv(src, index=False)
    build_report([str(src)], str(tmp_path / name), **kw)
    return (tmp_path / name / "report.md").read_text(encoding="utf-8")


def _scores(frame: pd.DataFrame, alpha: float = 5.0) -> pd.DataFrame:
    f = frame.assign(score=frame["time_s"] + alpha * frame["collisions"],
                     time=frame["time_s"])
    full = f.groupby("participant")["condition"].nunique() == len(CONDS)
    return f[f["participant"].isin(full[full].index)]


def _friedman_p(scores: pd.DataFrame, dv: str) -> float:
    wide = scores.pivot(index="participant", columns="condition", values=dv)[CONDS]
    return stats.friedmanchisquare(*[wide[c] for c in CONDS]).pvalue


def _best(scores: pd.DataFrame, dv: str) -> str:
    return str(scores.groupby("condition")[dv].mean().idxmin())


def _statements(frame: pd.DataFrame, alphas=(0, 5, 10)) -> str:
    import assistme_study as am
    from assistme_study.report.statements import study_statements

    trials = am.trials_from_frame(frame)
    res = am.analyse(trials, alpha=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        sens = am.alpha_sensitivity(trials, alphas)
    return "\n".join(study_statements(res, sens))


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    frames = {"paper": pd.read_csv(DATA / "paper_trials_long.csv", keep_default_na=False),
              "assistant_best": _assistant_best(), "collisions": _collision_effect()}
    out = {k: (f, _statements(f)) for k, f in frames.items()}
    with pytest.warns(IncompleteBlocksWarning, match="4 \\(no RB\\)"):
        out["incomplete"] = (_incomplete(), _statements(_incomplete()))
    return out


@pytest.mark.parametrize("name", ["paper", "assistant_best", "collisions", "incomplete"])
def test_best_condition_is_the_lowest_mean(reports, name):
    frame, md = reports[name]
    sc = _scores(frame)
    best = _best(sc, "score")
    assert f"{best} had the lowest mean score" in md
    for other in set(CONDS) - {best}:
        assert f"{other} had the lowest mean score" not in md


@pytest.mark.parametrize(("name", "dv"), [("assistant_best", "score"), ("collisions", "score"),
                                          ("collisions", "collisions")])
def test_omnibus_statement_follows_the_p_value(reports, name, dv):
    frame, md = reports[name]
    p = _friedman_p(_scores(frame), dv)  # SciPy, chi-square
    yes = f"The conditions differ in {dv}:"
    no = f"No evidence at the 0.05 level that the conditions differ in {dv}:"
    assert (p < 0.01) or (p > 0.1), "test data must be clear-cut"
    assert (yes in md) == (p < 0.05)
    assert (no in md) == (p >= 0.05)


def test_degenerate_only_when_every_participant_ranks_alike(reports):
    for name, (frame, md) in reports.items():
        sc = _scores(frame)
        wide = sc.pivot(index="participant", columns="condition", values="score")[CONDS]
        ranks = wide.rank(axis=1)
        same = bool((ranks == ranks.iloc[0]).all().all())  # every row has the same ranking
        assert ("Durbin-Conover p-values for score are degenerate" in md) == same, name


def test_paper_data_statements(reports):
    _, md = reports["paper"]
    assert "Kendall's W = 1" in md
    assert "2/2^4 = 0.125" in md                      # exact paired-test floor, n = 4
    assert "(3!)^(1-4) = 0.00463" in md               # 6^-3: exact Friedman floor
    assert "Shapiro-Wilk rejects normality of score for RB" in md
    assert "Reproduction of the paper" not in md      # no comparison unless asked
    assert "the paper prints" not in md


def test_assistant_best_has_no_degenerate_and_no_pair(reports):
    frame, md = reports["assistant_best"]
    assert "degenerate" not in md.split("### Sensitivity")[0]
    assert "No pair of conditions differs in score" in md
    assert "2/2^" not in md                           # no pairwise claim to qualify
    # no collision at all: the test is not computable, and no pair is listed as tied
    assert "Friedman's test on collisions is not computable: every block is tied" in md
    assert "have equal collisions in every block" not in md


def test_collision_effect_is_stated(reports):
    frame, md = reports["collisions"]
    best = _best(_scores(frame), "collisions")
    assert best == "ASC"
    assert "ASC had the lowest mean number of collisions" in md
    assert "The conditions differ in collisions" in md


def test_incomplete_block_is_a_note_and_a_statement(reports):
    _, md = reports["incomplete"]
    assert "1 participant (4) lacks a condition and was left out listwise" in md
    assert "the tests use the 3 complete blocks" in md
    assert "2/2^3 = 0.25" in md
    assert "4 complete blocks" not in md


def test_report_carries_statements_and_notes(tmp_path):
    # end to end: the built report.md holds the statements and the incomplete-block note
    with pytest.warns(IncompleteBlocksWarning):
        md = _build(tmp_path, _incomplete(), "incomplete", metrics="score")
    assert "the tests use the 3 complete blocks" in md
    notes = md.split("## Notes")[1].split("\n## ")[0]
    assert "incomplete blocks" in notes
    assert "NA had the lowest mean score" in md


@pytest.mark.parametrize("name", ["paper", "assistant_best", "collisions", "incomplete"])
def test_no_development_vocabulary(reports, name):
    _, md = reports[name]
    low = md.lower()
    for word in BANNED:
        assert word not in low, word


def test_alpha_sensitivity_statement_names_the_change(tmp_path):
    # with alpha = 0 NA is fastest; with a large alpha NA's collisions make ASC best
    rows = [(p, "NA", 100 + p, 3) for p in range(1, 7)]
    rows += [(p, "RB", 110 + p, 1) for p in range(1, 7)]
    rows += [(p, "ASC", 108 + p, 0) for p in range(1, 7)]
    md = _statements(_frame(rows), alphas=(0, 20))
    for a in (0, 20):
        sc = _scores(_frame(rows), a)
        assert f"alpha = {a}: {_best(sc, 'score')}" in md
    assert "changes with alpha" in md
    assert not math.isnan(_friedman_p(_scores(_frame(rows), 0), "score"))


def test_warning_free_on_clean_data():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _statements(_assistant_best())


def test_significance_is_p_strictly_below_the_level():
    """The report's rule is 'p < 0.05' (the sentences say so): an exact p of exactly 0.05
    (e.g. a Monte Carlo p (1 + 0)/(1 + 19)) is not significant, one just below is."""
    from types import SimpleNamespace

    from assistme_study.report.statements import LEVEL, significant

    assert LEVEL == 0.05
    assert (1 + 0) / (1 + 19) == LEVEL
    assert significant(SimpleNamespace(exact_pvalue=(1 + 0) / (1 + 19), pvalue=0.01)) == (
        False, 0.05, "exact p")
    assert significant(SimpleNamespace(exact_pvalue=0.0499, pvalue=0.2))[0] is True
    assert significant(SimpleNamespace(exact_pvalue=None, pvalue=0.05)) == (False, 0.05, "p")
