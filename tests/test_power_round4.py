"""Power, round 4 of the reviews: what ran (Monte Carlo p-values inside an enumeration),
formula-like labels of an assumed effect, the report's source wording, the figure title,
power printed so that a value below a target never reads as the target, ``n_high``."""

import pytest

import assistme_study as am
from assistme_study import power as pw

PAPER = "data/paper_trials_long.csv"


# --------------------------------------------------------------------------------------------
# 2: an assumed effect's condition labels are refused like a file's (CSV injection)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["=cmd", "+x", "-x", "@a", "=1+1"])
def test_effect_label_starting_like_a_formula_is_refused(bad, tmp_path):
    from clirun import run_cli

    out = tmp_path / "peq"
    r = run_cli("power", "--effect", "kendall_w=0.3", "--conditions", f"{bad},RB,ASC",
                "--participants", "4", "-q", "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == (f"error: effect: conditions: the label '{bad}' starts with "
                                f"'{bad[0]}', which a spreadsheet opening the tables this "
                                f"program writes would run as a formula; rename it")
    assert not out.exists()
    with pytest.raises(am.ParameterError, match="would run as a formula"):
        pw.Effect.parse("kendall_w=0.3", conditions=[bad, "RB", "ASC"]).resolved()


@pytest.mark.parametrize("good", ["-1", "+2.5", "x=1", "a-b"])
def test_effect_label_that_is_a_number_or_starts_plainly_is_kept(good):
    # ingestion's rule: a plain number is harmless; a formula character later is too
    res = pw.power(effect=pw.Effect.parse("kendall_w=0.3", conditions=[good, "RB", "ASC"]),
                   participants=[4], studies=20, max_studies=20, metrics="time",
                   tests="chi2")
    assert res.conditions[0] == good
