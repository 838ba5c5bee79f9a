"""Power, round 4 of the reviews: what ran (Monte Carlo p-values inside an enumeration),
formula-like labels of an assumed effect, the report's source wording, the figure title,
power printed so that a value below a target never reads as the target, ``n_high``."""

import pytest

import assistme_study as am
from assistme_study import planning as pw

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


# --------------------------------------------------------------------------------------------
# 1: the compositions enumerated, the exact test's p-values by Monte Carlo: said as such
# --------------------------------------------------------------------------------------------
def many_conditions(k):
    import random

    import pandas as pd

    rnd = random.Random(1)
    return am.trials_from_frame(pd.DataFrame(
        [{"participant": f"P{p}", "condition": f"C{c}", "time_s": float(rnd.randint(90, 200)),
          "collisions": rnd.randint(0, 2)} for p in range(5) for c in range(k)]))


def test_monte_carlo_pvalues_inside_an_enumeration_are_said():
    from assistme_study.stats import batch

    res = pw.power(many_conditions(14), participants=[4], tests="exact", metrics="time")
    assert (res.rows.method == "exact").all()
    # the condition: the batch computes 14-condition p-values by Monte Carlo (k! = 8.7e10
    # arrangements per block is past any exact table)
    assert res.exact_method[4].startswith("monte carlo (n_resamples=")
    import numpy as np

    assert batch.exact_pvalues(np.random.default_rng(0).random((1, 4, 14)))[1].startswith(
        "monte carlo")
    assert batch.exact_pvalues(np.random.default_rng(0).random((1, 4, 3)))[1] == "exact"
    text = pw.format_text(res)
    assert "(no Monte Carlo)" not in text and "(no Monte Carlo error)" not in text
    assert ("exact enumeration of every composition at every n; the exact test's p-values "
            "are Monte Carlo permutation estimates at n = 4, so its power there carries "
            "their Monte Carlo error") in " ".join(text.split())
    row = [x for x in text.splitlines() if x.startswith("time ")][0]
    assert "(enumerated; p by Monte Carlo)" in row and "(exact)" not in row
    assert ("the compositions carry no Monte Carlo error, but the exact test's p-values are "
            "Monte Carlo permutation estimates at n = 4") in " ".join(res.notes)


def test_exact_pvalues_inside_an_enumeration_keep_no_monte_carlo():
    # the condition false: three conditions, every p exact
    res = pw.power(many_conditions(3), participants=[4], tests="exact,chi2", metrics="time")
    assert (res.rows.method == "exact").all() and res.exact_method[4] == "exact"
    text = pw.format_text(res)
    assert text.splitlines()[1].startswith(
        "exact enumeration of every composition at every n (no Monte Carlo)")
    assert "Monte Carlo permutation estimates" not in text
    assert all("(exact)" in x for x in text.splitlines() if x.startswith("time "))


def test_monte_carlo_pvalues_name_only_the_exact_test_rows():
    # chi2 is enumerated with its asymptotic p: its row stays "(exact)"
    res = pw.power(many_conditions(14), participants=[4], tests="exact,chi2", metrics="time")
    rows = {x.split()[1]: x for x in pw.format_text(res).splitlines()
            if x.startswith("time ")}
    assert "(enumerated; p by Monte Carlo)" in rows["exact"]
    assert "(exact)" in rows["chi2"]


# --------------------------------------------------------------------------------------------
# 6: n_high is set for every bracketed answer, null where nothing brackets it
# --------------------------------------------------------------------------------------------
def test_n_high_brackets_every_answer():
    sizes = [4, 6, 8, 12, 16, 24, 32]
    res = pw.power(PAPER, participants=sizes, metrics="collisions", tests="chi2,exact",
                   seed=1)
    assert (res.rows.method == "exact").all()
    seen = set()
    for r in res.min_n.itertuples():
        p = res.rows[res.rows.test == r.test].set_index("n")["power"]
        reach = [n for n in sizes if p[n] >= r.target]
        below = [n for n in sizes if reach and n < reach[0]]
        seen.add(r.bound)
        # independent: the first tried size reaching the target, one above the last below
        assert r.n_high == reach[0] and r.n == reach[0]
        if below:
            assert r.n_low == below[-1] + 1
        else:
            assert pd_na(r.n_low)
    assert "between" in seen
    d = res.to_dict()["min_n"]
    ex90 = next(m for m in d if m["test"] == "exact" and m["target"] == 0.9)
    # the reviewer's numbers: 0.8998 at 24 (below 90%), reached at 32 among the sizes tried
    assert (ex90["bound"], ex90["n_low"], ex90["n_high"]) == ("between", 25, 32)
    assert all(isinstance(m["n_high"], int) for m in d)


def pd_na(v):
    import pandas as pd

    return v is None or v is pd.NA


def test_n_high_is_null_when_not_reached_and_n_at_most():
    res = pw.power(PAPER, participants=[4, 6], metrics="collisions", tests="exact", seed=1)
    m = res.min_n.set_index("target")
    # exact-test power of the paper's collisions at n = 4, 6 is far below 80% (0.8213 first
    # at n = 12, README): nothing brackets the answer
    assert (res.rows.power < 0.8).all()
    assert pd_na(m.loc[0.8, "n_high"]) and m.loc[0.8, "bound"] == "not_reached"
    big = pw.power(PAPER, participants=[32, 40], metrics="collisions", tests="exact", seed=1)
    b = big.min_n.set_index("target")
    assert (b.loc[0.8, "bound"], b.loc[0.8, "n_high"]) == ("at_most", 32)
    assert pd_na(b.loc[0.8, "n_low"])


# --------------------------------------------------------------------------------------------
# 5: a power below a target never prints as the target (text, report table, sentences)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("p", "text"), [
    (0.8998, "0.8998"), (0.89996, "0.89996"), (0.79951, "0.7995"), (0.8, "0.800"),
    (0.9004, "0.9004"), (0.95, "0.950"), (0.614, "0.614"), (0.0, "0.000"), (1.0, "1.000"),
    (0.5, "0.500")])
def test_format_power_never_crosses_a_target(p, text):
    got = pw.format_power(p)
    assert got == text
    for t in (0.8, 0.9):      # the printed number lies on the value's side of every target
        assert (float(got) < t) == (p < t) and (float(got) > t) == (p > t)


def test_format_power_sizes_beside_the_level():
    assert pw.format_power(0.05004, thresholds=[0.05], digits=4, strip=True) == "0.05004"
    assert pw.format_power(0.04996, thresholds=[0.05], digits=4, strip=True) == "0.04996"
    assert pw.format_power(0.042, thresholds=[0.05], digits=4, strip=True) == "0.042"
    assert pw.format_power(0.05, thresholds=[0.05], digits=4, strip=True) == "0.05"
    assert pw.format_power(0.0, thresholds=[0.05], digits=4, strip=True) == "0"


def test_exact_power_below_ninety_percent_is_printed_below_it():
    sizes = [4, 8, 12, 16, 24, 32]
    res = pw.power(PAPER, participants=sizes, metrics="collisions", tests="exact")
    p24 = float(res.rows.set_index("n").loc[24, "power"])
    assert 0.8995 <= p24 < 0.9                       # the reviewer's 0.8998
    lines = {int(x.split()[2]): x for x in pw.format_text(res).splitlines()
             if x.startswith("collisions exact")}
    shown = {n: x.split()[5] for n, x in lines.items()}
    assert shown[24] == "0.8998" and float(shown[24]) < 0.9
    # the condition false: far from a target, three decimals as before
    p8 = float(res.rows.set_index("n").loc[8, "power"])
    assert shown[8] == f"{p8:.3f}"
    m = res.min_n.set_index("target")
    assert m.loc[0.9, "text"] == "between 25 and 32"


def test_report_sizes_keep_their_side_of_the_level():
    import pandas as pd

    from assistme_study.report import power_section as ps
    from assistme_study.report.tables import markdown_table

    table = pd.DataFrame([{"metric": "time", "test": "chi2", "pair": "", "n_80": "4",
                           "bound_80": "exact", "n_90": "4", "bound_90": "exact",
                           "size_at_smallest_n": 0.05004, "size_max": 0.0420,
                           "n_size_above_level": "4"}])
    md = markdown_table(ps._display(table, 0.05))
    assert "| 0.05004 | 0.042 |" in md
    # without the display copy the tables' 4 digits would read 0.05004 as the level
    assert "| 0.05 | 0.042 |" in markdown_table(table)
    assert table.size_at_smallest_n.iloc[0] == 0.05004          # the CSV keeps the number


# --------------------------------------------------------------------------------------------
# 3: the report's power source names the simulation section only when it is there; simulated
#    participants are not "observed"
# --------------------------------------------------------------------------------------------
def test_report_context_knows_its_sections(monkeypatch, tmp_path):
    from assistme_study.report import build

    seen = {}

    def fake(ctx):
        seen["sections"] = ctx.sections
        return "## x", "<h2>x</h2>"

    monkeypatch.setattr(build, "_section_functions",
                        lambda names: [(n, fake) for n in names])
    build.build_report(PAPER, str(tmp_path / "r1"), sections=["power"])
    assert seen["sections"] == ("power",)
    build.build_report(PAPER, str(tmp_path / "r2"), sections=["simulation", "power"])
    assert seen["sections"] == ("simulation", "power")


def test_power_pool_is_the_simulation_sections_pool():
    # the power section asks for the pool with the simulation section's arguments, so the
    # report's cache gives both the same simulated participants
    from types import SimpleNamespace

    from assistme_study.report import power_section as ps
    from assistme_study.report import simulation_section as ss
    from assistme_study.sim.pool import load_pool
    from assistme_study.sim.study import default_controller_set

    calls = []
    ctx = SimpleNamespace(trials=None, data=[PAPER],
                          simulated=lambda *a, **k: calls.append((a, k)) or
                          SimpleNamespace(trials=None))
    ps._sources(ctx)
    assert calls == [(("impaired", ss.IMPAIRED_N),
                      {"seed": ss.SEED, "controller_set":
                       default_controller_set(load_pool("impaired"))})]


def test_simulated_participants_are_not_called_observed():
    import pandas as pd

    frame = pd.DataFrame([{"participant": f"p{i}", "condition": c,
                           "time_s": 100.0 + 7 * j + 3 * i, "collisions": 0}
                          for i in range(5) for j, c in enumerate(["NA", "RB", "ASC"])])
    kw = dict(participants=[4], metrics="time", tests="chi2",
              source_uncertainty="bayesian-bootstrap")
    sim = pw.power(am.trials_from_frame(frame, name="<simulation>"), **kw)
    real = pw.power(am.trials_from_frame(frame, name="pilot.csv"), **kw)
    assert "treats the 5 simulated participants as a sample" in " ".join(sim.notes)
    assert "observed" not in " ".join(sim.notes)
    assert "treats the 5 observed participants as a sample" in " ".join(real.notes)
    none = pw.power(am.trials_from_frame(frame, name="<simulation>"),
                    **{**kw, "source_uncertainty": "none"})
    assert "resample the 5 simulated participants" in " ".join(none.notes)


# --------------------------------------------------------------------------------------------
# 4: the figure's title says what its bars are, by what ran
# --------------------------------------------------------------------------------------------
def test_figure_title_says_what_the_bars_are():
    from assistme_study.report import power_section as ps

    every = pw.power(PAPER, participants=[4, 6], metrics="collisions", tests="chi2")
    assert (every.rows.method == "exact").all()
    assert ps._bars_text(every) == "every size enumerated exactly: no interval bars"
    mc = pw.power(PAPER, participants=[4], metrics="collisions", tests="chi2",
                  method="monte-carlo", studies=50, max_studies=50)
    assert ps._bars_text(mc) == "bars: Wilson 95%"
    mixed = pw.power(PAPER, participants=[4, 32], metrics="collisions", tests="chi2",
                     studies=200, max_studies=400)
    assert set(mixed.rows.method) == {"exact", "monte-carlo"}
    assert ps._bars_text(mixed) == "bars: Wilson 95%; n = 4 enumerated exactly, no bar"
    for r in (every, mc, mixed):
        assert "exact sizes: none" not in ps._bars_text(r)
    k14 = pw.power(many_conditions(14), participants=[4], tests="exact", metrics="time")
    assert ps._bars_text(k14) == ("every size enumerated exactly: no interval bars; the "
                                  "exact test's p by Monte Carlo at n = 4")


def test_figure_title_is_drawn(tmp_path, monkeypatch):
    from assistme_study.report import figures as figs
    from assistme_study.report import power_section as ps

    res = pw.power(PAPER, participants=[4, 6], metrics="collisions", tests="chi2")
    got = {}
    real = figs.save_figure

    def keep(fig, path, **kw):
        got["title"] = fig._suptitle.get_text()
        return real(fig, path, **kw)

    monkeypatch.setattr(figs, "save_figure", keep)
    ps._plot(res, tmp_path / "p.png", "Power, x")
    assert got["title"] == "Power, x (every size enumerated exactly: no interval bars)"
