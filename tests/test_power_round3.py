"""Power, round 3 of the reviews: the smallest n between untried sizes, Iman-Davenport on
studies in which everybody ranks alike, what does not apply is null, and more."""

import itertools
import math

import numpy as np
import pandas as pd
import pytest

import assistme_study as am
from assistme_study import planning as pw
from assistme_study.planning import decide, options
from assistme_study.planning.draws import _has_uncertainty

PAPER = "data/paper_trials_long.csv"


# --------------------------------------------------------------------------------------------
# new-user review 1: "exact" only where the size below was tried
# --------------------------------------------------------------------------------------------
def first_reaching(rows, test, target):
    g = rows[rows.test == test].sort_values("n")
    return int(g.loc[g.power >= target, "n"].min())


def test_smallest_n_between_untried_sizes_contains_the_gap_filled_answer():
    kw = dict(metrics="collisions", tests="chi2,exact", seed=1)
    sparse = pw.power(PAPER, participants=[4, 6, 8, 12, 16, 24, 32], **kw)
    # every size in between, tried: the answer the sparse sweep must bracket
    dense = pw.power(PAPER, participants=list(range(8, 33)), **kw)
    assert (dense.rows.method == "exact").all()
    m = sparse.min_n.set_index(["test", "target"])
    for test, target, low, high in (("chi2", 0.8, 9, 12), ("chi2", 0.9, 17, 24),
                                    ("exact", 0.8, 13, 16), ("exact", 0.9, 25, 32)):
        truth = first_reaching(dense.rows, test, target)
        r = m.loc[(test, target)]
        assert (r.bound, r.n_low, r.n, r.text) == ("between", low, high,
                                                   f"between {low} and {high}")
        assert low <= truth <= high
    # the reviewer's numbers: chi2 0.8962 at 18, 0.9052 at 19; exact 0.8998 at 24, 0.9066 at 25
    d = dense.rows.set_index(["test", "n"])["power"]
    assert (round(d[("chi2", 18)], 4), round(d[("chi2", 19)], 4)) == (0.8962, 0.9052)
    assert (round(d[("exact", 24)], 4), round(d[("exact", 25)], 4)) == (0.8998, 0.9066)
    md = dense.min_n.set_index(["test", "target"])
    assert (md.loc[("chi2", 0.9)].bound, md.loc[("chi2", 0.9)].text) == ("exact", "19")
    assert (md.loc[("exact", 0.9)].bound, md.loc[("exact", 0.9)].text) == ("exact", "25")


def test_smallest_n_from_two_is_exact():
    # n = 2 is the least design: reached at 2 is exactly 2, not "<= 2"
    src = am.trials_from_frame(pd.DataFrame(
        [{"participant": f"p{i}", "condition": c, "time_s": 100.0 + 10 * j + i,
          "collisions": 0} for i in range(3) for j, c in enumerate(["a", "b", "c"])]))
    res = pw.power(src, participants=[2, 3], metrics="time", tests="chi2",
                   source_uncertainty="none", level=0.2)
    # every block ranks a < b < c: chi2 = 2n, p = exp(-n) = 0.135 <= 0.2 at n = 2
    assert res.rows.power.tolist() == [1.0, 1.0]
    assert res.min_n.text.tolist() == ["2", "2"]


# --------------------------------------------------------------------------------------------
# new-user review 2: Iman-Davenport where everybody ranks alike
# --------------------------------------------------------------------------------------------
def brute_exact_p_all_alike(ranks, n):
    """Exact permutation p of n blocks with the same rank vector: each block permuted
    independently, every arrangement equally likely; p = P(sum of R_j^2 >= observed)."""
    arr = sorted(set(itertools.permutations(ranks)))
    obs = sum((n * r) ** 2 for r in ranks)
    hit = total = 0
    for combo in itertools.product(arr, repeat=n):
        R = np.sum(combo, axis=0)
        hit += (R**2).sum() >= obs - 1e-9
        total += 1
    return hit / total


@pytest.mark.parametrize(("ranks", "n"), [((1, 2, 3), 2), ((1, 2, 3), 3), ((1, 2.5, 2.5), 3),
                                          ((1.5, 1.5, 3.5, 3.5), 3), ((1, 2, 3, 4), 2)])
def test_perfect_pvalue_is_the_exact_permutation_p(ranks, n):
    r2 = (2 * np.array([[ranks] * n], dtype=float)).astype(np.int64)
    got = float(decide._perfect_pvalue(r2)[0])
    assert got == pytest.approx(brute_exact_p_all_alike(ranks, n), rel=1e-12)


def test_iman_davenport_agrees_with_chi2_where_everybody_ranks_alike():
    # the paper's score: all four participants rank NA < ASC < RB, so does every resampled
    # study (W = 1). chi2 = 2n, p = exp(-n); the exact p is 6^(1 - n): 1/6 at n = 2,
    # 1/36 at n = 3 (chi2's exp(-3) = 0.0498 rejects too). Iman-Davenport is a monotone
    # function of chi2 and W = 1 its largest value: decided by the exact p it is 0 at n = 2
    # and 1 from n = 3, never "not reached"
    res = pw.power(PAPER, participants=[2, 3, 4, 8], metrics="score",
                   tests="chi2,exact,iman-davenport")
    p = res.rows.set_index(["test", "n"])["power"]
    expect_chi2 = [float(math.exp(-n) <= 0.05) for n in (2, 3, 4, 8)]
    expect_exact = [float(6.0 ** (1 - n) <= 0.05) for n in (2, 3, 4, 8)]
    assert [p[("chi2", n)] for n in (2, 3, 4, 8)] == expect_chi2 == [0, 1, 1, 1]
    assert [p[("exact", n)] for n in (2, 3, 4, 8)] == expect_exact == [0, 1, 1, 1]
    assert [p[("iman-davenport", n)] for n in (2, 3, 4, 8)] == expect_exact
    m = res.min_n[res.min_n.test == "iman-davenport"]
    assert m.text.tolist() == ["3", "3"]
    deg = res.rows[res.rows.test == "iman-davenport"].degenerate_rate
    assert (deg == 1.0).all()
    assert any("decided by its exact permutation p" in n for n in res.notes)


# --------------------------------------------------------------------------------------------
# new-user review 10: what does not apply is null
# --------------------------------------------------------------------------------------------
def test_degenerate_columns_are_null_where_they_do_not_apply():
    d = pw.power(PAPER, participants=[4, 16], metrics="collisions", studies=200,
                 max_studies=200).to_dict()
    for r in d["rows"]:
        if r["test"] in ("chi2", "exact"):
            assert r["degenerate_rate"] is None and r["degenerate"] is None
        else:
            assert r["degenerate_rate"] is not None
        assert (r["power_excluding_degenerate"] is None) == (r["test"] != "conover")
    text = pw.format_text(pw.power(PAPER, participants=[4], metrics="collisions"))
    assert "nan" not in text


# --------------------------------------------------------------------------------------------
# issue 20 point 4: a calibrated pool's parameters drawn from the calibration's uncertainty
# --------------------------------------------------------------------------------------------
POOL_KW = dict(pool_size=8, participants=[4, 8], metrics="time", tests="chi2,exact",
               studies=100, max_studies=100, seed=3)


@pytest.fixture(scope="module")
def sim():
    return pytest.importorskip("assistme_study.sim")


@pytest.fixture(scope="module")
def drawn(sim):
    return pw.power(pool="experienced", pool_draws=2, **POOL_KW)


def with_covariance(sim, scale):
    from dataclasses import replace

    pool = sim.load_pool("experienced")
    cal = dict(pool.calibration)
    cal["covariance"] = (np.asarray(cal["covariance"], float) * scale).tolist()
    return replace(pool, calibration=cal)


def test_pool_power_is_the_mean_over_the_documented_draws(sim, drawn):
    # recomputed draw by draw through the documented streams: SeedSequence(seed,
    # spawn_key=(0, d)) -> draw_pool -> the fixed-parameter power of that pool (a fresh run:
    # the same numbers, deterministic by seed)
    from assistme_study.sim.calibrate import draw_pool

    pool = sim.load_pool("experienced")
    per = []
    for d in range(2):
        q = draw_pool(pool, np.random.default_rng(np.random.SeedSequence(3, spawn_key=(0, d))))
        per.append(pw.power(pool=q, pool_uncertainty="none", **POOL_KW).rows["power"]
                   .to_numpy())
        assert drawn.pool_draws[d]["parameters"]["v_pref_mean"] == pytest.approx(
            q.kinds[0][2]["v_pref"]["mean"], rel=0, abs=0)
    per = np.array(per)
    np.testing.assert_allclose(drawn.rows["power"].to_numpy(), per.mean(axis=0), atol=1e-15)
    np.testing.assert_allclose(drawn.rows["power_draws_sd"].to_numpy(),
                               per.std(axis=0, ddof=1), atol=1e-12)
    # the draws differ: the calibration leaves the pool's parameters uncertain
    assert drawn.rows["power_draws_sd"].max() > 0
    assert len({p["parameters"]["v_pref_mean"] for p in drawn.pool_draws}) == 2
    # another seed, other draws
    other = draw_pool(pool, np.random.default_rng(np.random.SeedSequence(4, spawn_key=(0, 0))))
    assert other.kinds[0][2]["v_pref"]["mean"] != drawn.pool_draws[0]["parameters"][
        "v_pref_mean"]
    assert drawn.to_dict()["pool_uncertainty"] == "calibration"
    assert any(n.startswith("pool uncertainty (calibration): ") for n in drawn.notes)
    assert "sd(draws)" in pw.format_text(drawn)


def test_pool_without_uncertainty_gives_the_fixed_pools_answer(sim):
    fixed = pw.power(pool="experienced", pool_uncertainty="none", **POOL_KW)
    # a zero covariance: nothing to draw, said, and the fixed pool's numbers
    zero = pw.power(pool=with_covariance(sim, 0.0), **POOL_KW)
    pd.testing.assert_frame_equal(zero.rows, fixed.rows)
    assert any("carries no calibration uncertainty" in n for n in zero.notes)
    # a vanishing one (1e-30 of the fit's): every draw at the estimate, the same answer
    tiny = pw.power(pool=with_covariance(sim, 1e-30), pool_draws=1, **POOL_KW)
    assert tiny.pool_uncertainty == "calibration" and len(tiny.pool_draws) == 1
    np.testing.assert_allclose(tiny.rows["power"].to_numpy(), fixed.rows["power"].to_numpy(),
                               atol=1e-12)
    # an uncalibrated pool is used as it is (the same test as a zero covariance)
    from dataclasses import replace

    assert not _has_uncertainty(replace(sim.load_pool("experienced"), calibration=None))
    assert not _has_uncertainty(sim.load_pool("impaired"))
    assert _has_uncertainty(sim.load_pool("experienced"))


def test_pool_uncertainty_refusals():
    with pytest.raises(am.ParameterError, match="pool_uncertainty: calibration draws"):
        pw.power(PAPER, pool_uncertainty="calibration", participants=[4])
    with pytest.raises(am.ParameterError, match="pool_uncertainty must be one of"):
        pw.power(pool="experienced", pool_uncertainty="bootstrap", participants=[4])
    with pytest.raises(am.ParameterError, match="pool_draws: 201 is above the cap of 200"):
        pw.power(pool="experienced", pool_draws=201, participants=[4])
    with pytest.raises(am.ParameterError, match="pool_draws must be a whole number >= 1"):
        pw.power(pool="experienced", pool_draws=0, participants=[4])


def test_cli_pool_uncertainty(sim, tmp_path):
    from clirun import run_cli

    r = run_cli("power", "--pool", "experienced", "--pool-draws", "1", "--pool-size", "4",
                "--participants", "4", "--studies", "20", "--metric", "time", "--test", "chi2",
                "-q", "--format", "json", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    draws = pd.read_csv(tmp_path / "o" / "power_draws.csv")
    assert sorted(set(draws["draw"])) == [0]
    import json

    doc = json.loads(r.stdout)
    assert doc["pool_uncertainty"] == "calibration" and len(doc["pool_draws"]) == 1
    assert {"power_draws_sd", "power_draws_min", "power_draws_max"} <= set(doc["rows"][0])
    r = run_cli("power", "--from", PAPER, "--pool-uncertainty", "calibration", "-q")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "error: --pool-uncertainty applies to --pool (simulated participants); --from "
        "simulates none"]


# --------------------------------------------------------------------------------------------
# new-user review 3 and 12: the header says what ran; the text follows COLUMNS
# --------------------------------------------------------------------------------------------
def test_header_describes_what_ran():
    ex = pw.power(PAPER, participants=[4, 6], metrics="collisions")
    assert (ex.rows.method == "exact").all()
    second = pw.format_text(ex).splitlines()[1]
    assert second.startswith("exact enumeration of every composition at every n (no Monte "
                             "Carlo); level 0.05")
    assert "Monte Carlo studies per n" not in second and "engine" not in second
    mc = pw.power(PAPER, participants=[4], metrics="collisions", method="monte-carlo",
                  studies=50, max_studies=50)
    assert pw.format_text(mc).splitlines()[1].startswith(
        "50 Monte Carlo studies per n, engine local (in-process); level")
    mixed = pw.power(PAPER, participants=[4, 32], metrics="collisions", tests="chi2",
                     studies=200, max_studies=400)
    assert set(mixed.rows.method) == {"exact", "monte-carlo"}
    assert pw.format_text(mixed).splitlines()[1].startswith(
        "exact enumeration at n = 4 (method exact); elsewhere 200 Monte Carlo studies per n, "
        "rounds up to 400 studies, engine local (in-process)")


def test_power_text_follows_columns(monkeypatch):
    from clirun import run_cli

    args = ("power", "--from", PAPER, "--participants", "4,6", "--metric", "collisions", "-q")
    monkeypatch.setenv("COLUMNS", "60")
    r = run_cli(*args)
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert max(len(x) for x in lines) <= 60
    # the table, too wide for 60 columns, is one block per row; nothing is cut
    assert "collisions conover NA-ASC, n = 4: method exact; studies -; power 0.371;" in \
        r.stdout.replace("\n  ", " ")
    monkeypatch.setenv("COLUMNS", "200")
    wide = run_cli(*args).stdout.splitlines()
    assert any(x.startswith("metric") and "95% CI (Wilson)" in x for x in wide)
    assert max(len(x) for x in wide) > 100          # a note on one line


# --------------------------------------------------------------------------------------------
# adversarial review 11, 13, 19: labels, overflow, options that do nothing, API types
# --------------------------------------------------------------------------------------------
def odd_labels_frame(conds):
    rng = np.random.default_rng(0)
    return pd.DataFrame([{"participant": f"p{i}", "condition": c,
                          "time_s": 100.0 + 10 * j + rng.normal(), "collisions": 0}
                         for i in range(5) for j, c in enumerate(conds)])


def test_labels_with_control_characters_stay_on_one_line():
    conds = ["a\nb\tc", "RB", "ASC"]
    res = pw.power(am.trials_from_frame(odd_labels_frame(conds)), participants=[4],
                   metrics="time", tests="chi2,conover")
    text = pw.format_text(res)
    head = [x for x in text.splitlines() if x.startswith("metric")][0]
    rows = [x for x in text.splitlines() if x.startswith("time ")]
    assert len(rows) == 4                                # chi2 + 3 pairs, one line each
    assert "\t" not in text and any("a\\nb\\tc-RB" in x for x in rows)
    assert "conditions a\\nb\\tc, RB, ASC" in text.splitlines()[0]
    assert all(len(x) == len(head) or x.endswith(" -") or len(x) <= len(head) for x in rows)


@pytest.mark.parametrize(("conds", "match"), [
    ("NA,R\nB,ASC", r"effect: conditions: the label 'R\\nB' holds a control or invisible"),
    ("NA,RB," + "x" * 201, "effect: conditions: a label of 201 characters; labels are "
                           "limited to 200 characters"),
])
def test_effect_labels_are_checked_like_a_files(conds, match):
    with pytest.raises(am.ParameterError, match=match):
        pw.power(effect=pw.Effect.parse("kendall_w=0.3", conditions=conds.split(",")),
                 participants=[4], studies=10)


def test_alpha_that_overflows_the_score_is_refused(recwarn, tmp_path):
    from clirun import run_cli

    # 1e308 x 2 collisions overflows (the largest float is 1.8e308); x 1 does not
    study = tmp_path / "two.csv"
    study.write_text("participant,condition,time_s,collisions\n" + "".join(
        f"p{i},{c},{100 + 10 * j + i},{2 if (i, c) == (1, 'RB') else 0}\n"
        for i in range(4) for j, c in enumerate(["NA", "RB", "ASC"])))
    r = run_cli("power", "--from", str(study), "--alpha", "1e308", "--participants", "4", "-q")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        "error: alpha: the score t + alpha x c overflows the float range: time 111 + alpha "
        "1e+308 x collisions 2 (lower alpha, or use the metrics time and collisions)"]
    ok = run_cli("power", "--from", PAPER, "--alpha", "1e308", "--participants", "4", "-q")
    assert ok.returncode == 0 and "warning" not in ok.stderr
    with pytest.raises(am.ParameterError, match="of this effect can overflow"):
        pw.power(effect="kendall_w=0.3 collisions=1,1,1", alpha=1e308, participants=[4],
                 studies=10)
    # collisions only, or no collisions at all: nothing overflows
    pw.power(PAPER, alpha=1e308, metrics="time,collisions", participants=[4])
    pw.power(effect="kendall_w=0.3 k=3", alpha=1e308, participants=[4], studies=10,
             max_studies=10, metrics="score", tests="chi2")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_participants_message_gives_the_range():
    from clirun import run_cli

    r = run_cli("power", "--from", PAPER, "--participants", "99999999999999999999999", "-q")
    assert r.returncode == 2
    assert r.stderr.strip() == ("error: participants: 99,999,999,999,999,999,999,999 per study "
                                "is above the cap of 10,000 (one chunk of 250 such studies "
                                "would need at least "
                                + options._bytes_text(250 * 99999999999999999999999 * 2 * 100)
                                + " of memory)")
    for bad in ([1], [2.5], ["x"], [True]):
        with pytest.raises(am.ParameterError, match="participants must be whole numbers from "
                                                    "2 to 10,000"):
            pw.power(PAPER, participants=bad)
    assert options._check_sizes([4.0, "6", np.int64(8)]) == (4, 6, 8)


@pytest.mark.parametrize(("args", "msg"), [
    (["--effect", "kendall_w=0.3", "--aggregate", "mean"],
     "--aggregate combines the trials of --from FILES; --effect has none"),
    (["--effect", "kendall_w=0.3", "--pool-size", "50"],
     "--pool-size applies to --pool (simulated participants); --effect simulates none"),
    (["--from", PAPER, "--pool-size", "50"],
     "--pool-size applies to --pool (simulated participants); --from simulates none"),
    (["--from", PAPER, "--pool-draws", "3"],
     "--pool-draws applies to --pool (simulated participants); --from simulates none"),
    (["--pool", "experienced", "--conditions", "NA,RB,ASC"],
     "--conditions orders the conditions of --from FILES or names those of --effect; a "
     "--pool's conditions are its controllers'"),
])
def test_options_of_another_source_are_refused(args, msg):
    from clirun import run_cli

    r = run_cli("power", *args, "--participants", "4", "-q")
    assert r.returncode == 2 and r.stderr.strip() == f"error: {msg}"


def test_p_adjust_without_conover_is_said():
    res = pw.power(PAPER, participants=[4], metrics="collisions", tests="chi2",
                   p_adjust="single-step")
    assert ("p_adjust single-step adjusts Conover's pairwise p-values; the tests run (chi2) "
            "have none, so it changes nothing") in res.notes
    res = pw.power(PAPER, participants=[4], metrics="collisions", tests="chi2,conover",
                   p_adjust="holm")
    assert not any(n.startswith("p_adjust") for n in res.notes)


def test_api_types():
    frame = pd.read_csv(PAPER, keep_default_na=False)      # 'NA' is a condition here
    a = pw.power(frame, participants=[4], metrics="collisions")
    b = pw.power(PAPER, participants=[4], metrics="collisions")
    pd.testing.assert_frame_equal(a.rows, b.rows)
    with pytest.raises(am.ParameterError, match="tests must be 'all' or some of chi2"):
        pw.power(PAPER, tests=None)
    with pytest.raises(am.ParameterError, match="metrics must be 'all' or some of score"):
        pw.power(PAPER, metrics=5)
    with pytest.raises(am.ParameterError, match="cache must be a folder path, got 5"):
        pw.power(PAPER, participants=[4], cache=5)
    with pytest.raises(am.ParameterError, match="trials must be a TrialTable, a long "
                                                "DataFrame, a trial file or a list of them, "
                                                "got int"):
        pw.power(7, participants=[4])


# --------------------------------------------------------------------------------------------
# adversarial review 2: labels in the power figure are drawn literally
# --------------------------------------------------------------------------------------------
def test_power_figure_draws_labels_literally(tmp_path, monkeypatch):
    from assistme_study.report import power_section as ps

    conds = ["$x^2$", "a$b", "t\tab", "c"]
    res = pw.power(am.trials_from_frame(odd_labels_frame(conds)), participants=[4],
                   metrics="time", tests="chi2,conover")
    drawn = {}
    import assistme_study.report.figures as figs

    real = figs.save_figure

    def keep(fig, path, **kw):
        fig.canvas.draw()                      # mathtext would be parsed here
        texts = fig.axes[0].get_legend().get_texts()
        drawn["legend"] = [t.get_text() for t in texts]
        # drawn as written: none is read as mathtext ('$x^2$-c' would be, by default)
        drawn["math"] = [t._preprocess_math(t.get_text())[1] for t in texts]
        return real(fig, path, **kw)

    monkeypatch.setattr(figs, "save_figure", keep)
    ps._plot(res, tmp_path / "p.png", f"Power, {res.source}")
    assert "conover $x^2$-a$b" in drawn["legend"]
    assert "conover a$b-t\\tab" in drawn["legend"] and "conover $x^2$-c" in drawn["legend"]
    assert not any(drawn["math"])
    assert (tmp_path / "p.png").exists()


def test_figure_plots_the_power_the_smallest_n_uses():
    # new-user review 2: Iman-Davenport was drawn flat at 0 (its studies with W = 1 left out)
    # while chi2 and exact were at 1; the figure draws each test's planning power
    res = pw.power(PAPER, participants=[4, 8], metrics="score")
    pp = pw._planning_power(res.rows)
    idv = res.rows.test == "iman-davenport"
    con = res.rows.test == "conover"
    assert (pp.loc[idv, "power"] == 1.0).all()
    np.testing.assert_array_equal(pp.loc[con, "power"],
                                  res.rows.loc[con, "power_excluding_degenerate"])
    np.testing.assert_array_equal(pp.loc[~con, "power"], res.rows.loc[~con, "power"])
