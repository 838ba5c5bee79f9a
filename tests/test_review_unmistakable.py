"""A reviewer's findings on what the commands write and print, one test per behaviour.

1. ``solve --method value --beta 1e6``: value iteration stopped at max_iter and summary.csv
   held the iterate (J(0, 0) = 50 000 s; policy iteration: 4.5e6 s) as a cost map, exit 0.
2. The refusal of an oversized circuit or pool file advised splitting it into several files.
3. ``report --alpha 1e308``: an overflow RuntimeWarning (Tukey hinges of the box plot) and a
   Hodges-Lehmann estimate printed as a 309-digit number.
4. A newline in an output folder's name split the commands' "wrote ... to DIR" line.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import warnings
from fractions import Fraction
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest
from clirun import one_line, run_cli

import assistme_study as am
from assistme_study import ingest
from assistme_study.errors import ConvergenceWarning, SolverError
from assistme_study.sim.circuit import SHIPPED_CIRCUITS
from assistme_study.sim.pool import SHIPPED_POOLS
from assistme_study.solver.costmap import UnconvergedMapsError
from assistme_study.stats import tukey_hinges

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")


def tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()} if folder.exists() else {}


# --------------------------------------------------------------------------------------------
# 1. an unconverged map is never written as a cost map
# --------------------------------------------------------------------------------------------
@pytest.fixture
def vi_limit(monkeypatch):
    """Value iteration with a limit of 2 000 steps instead of 100 000: the same refusal as
    the reviewer's ``--beta 1e6`` run (which needs 14 s to reach 100 000), in 0.3 s."""
    from assistme_study.solver import costmap

    real = costmap.value_iteration

    def limited(model, **kw):
        return real(model, **{**kw, "max_iter": 2000})

    monkeypatch.setattr(costmap, "value_iteration", limited)


def test_solve_refuses_value_iteration_stopped_at_max_iter(tmp_path, vi_limit):
    out = tmp_path / "maps"
    r = run_cli("solve", "--driver", "naughty", "--method", "value", "--beta", "1e6",
                "--out", out)
    msg = one_line(r)
    assert msg.startswith("error: --method value: value iteration stopped at max_iter=2000 "
                          "before converging on naughty_penalty_r1 (beta=1e+06; ")
    assert "nothing was written; use policy iteration (--method policy, the default)" in msg
    assert r.stdout == ""
    assert not out.exists()


def test_a_refused_value_iteration_leaves_an_earlier_run_as_it_was(tmp_path, vi_limit):
    out = tmp_path / "maps"
    r = run_cli("solve", "--driver", "naughty", "--beta", "1e6", "--out", out)
    assert r.returncode == 0, r.stderr
    before = tree(out)
    one_line(run_cli("solve", "--driver", "naughty", "--method", "value", "--beta", "1e6",
                     "--out", out))
    assert tree(out) == before


def test_write_maps_refuses_an_unconverged_iterate_that_is_far_below_the_cost_map(tmp_path):
    out = tmp_path / "maps"
    with pytest.warns(ConvergenceWarning), pytest.raises(UnconvergedMapsError,
                                                         match=r"^method='value': value "
                                                               r"iteration stopped at "
                                                               r"max_iter=2000 .*beta=1e\+06"
                                                               r".*method='policy'") as exc:
        am.write_maps(out, drivers=["naughty"], penalties=[True], beta=1e6, method="value",
                      max_iter=2000)
    assert isinstance(exc.value, SolverError)      # one error line from the CLI, exit 2
    assert not out.exists()
    # why: the iterate is no approximation of the map (value iteration from J = 0 rises
    # towards J from below; policy iteration solves it exactly)
    vi = exc.value.maps[0]
    pi = am.solve("naughty", penalty=True, beta=1e6)
    assert pi.converged and not vi.converged
    assert vi.J00 < pi.J00 / 100


def test_write_maps_refuses_policy_iteration_stopped_at_max_iter(tmp_path):
    out = tmp_path / "maps"
    with pytest.warns(ConvergenceWarning), pytest.raises(
            SolverError, match=r"^method='policy': policy iteration stopped at max_iter=2 "
                               r".*nothing was written; raise max_iter$"):
        am.write_maps(out, drivers=["naughty"], penalties=[True], max_iter=2)
    assert not out.exists()


def test_value_iteration_at_the_default_beta_still_writes_the_policy_iteration_map(tmp_path):
    out = tmp_path / "maps"
    r = run_cli("solve", "--driver", "naughty", "--penalty", "--method", "value", "--out",
                out)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    row = pd.read_csv(out / "summary.csv").iloc[0]
    assert row["J00"] == pytest.approx(52.807, abs=5e-4)   # spec/model.md, naughty, penalty
    assert row["J00"] == pytest.approx(am.solve("naughty", penalty=True).J00, abs=1e-8)


# --------------------------------------------------------------------------------------------
# 2. the advice of the size refusal fits the kind of file
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["circuit", "pool"])
def test_an_oversized_circuit_or_pool_is_not_told_to_be_split(tmp_path, kind):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:     # the reviewer's 2,000,000 bytes, sparse
        fh.truncate(2_000_000)
    msg = one_line(run_cli("simulate", "--participants", 2, f"--{kind}", big, "--out",
                           tmp_path / "s2"))
    assert msg == (f"error: {big}: 2,000,000 bytes, more than the 1,048,576 bytes a {kind} "
                   f"file may have; a {kind} is one file and a few KB hold one (the shipped "
                   f"{kind}s are under 8 KB): is this the right file?")
    assert "split" not in msg
    assert sorted(os.listdir(tmp_path)) == ["big.toml"]


def test_the_shipped_circuits_and_pools_are_under_8_kb():
    """What the refusal above says of them."""
    data = resources.files("assistme_study.sim").joinpath("data")
    sizes = {p.name: len(p.read_bytes()) for p in data.iterdir() if p.name.endswith(".toml")}
    names = {*(f"{c}.toml" for c in SHIPPED_CIRCUITS),
             *(f"{p}.toml" for p in SHIPPED_POOLS)}
    assert names <= set(sizes)
    assert max(sizes.values()) < 8 * 1024, sizes


def test_an_oversized_trial_file_is_still_told_to_be_split(tmp_path):
    big = tmp_path / "t.csv"
    with open(big, "wb") as fh:
        fh.write(b"participant,condition,time_s,collisions\n")
        fh.truncate(ingest.MAX_FILE_BYTES + 1)
    msg = one_line(run_cli("analyse", big))
    assert msg.endswith("a trial file may have; split it into several files")


# --------------------------------------------------------------------------------------------
# 3. alpha near the float range: no overflow warning, no 309-digit numbers
# 4. a newline in an output folder's name: the success line stays one line
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def report_1e308(tmp_path_factory):
    """One report at alpha = 1e308 into a folder whose name holds a newline (both findings
    on one run: a report takes seconds)."""
    out = tmp_path_factory.mktemp("r") / "r308\nx"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)    # an overflow fails the run
        r = run_cli("report", LONG, "--alpha", "1e308", "--out", out, "-q")
    return out, r


def test_report_at_alpha_1e308_leaks_no_overflow_warning(report_1e308):
    _, r = report_1e308
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""


def _hl(d: list[Fraction]) -> float:
    """Median of the Walsh averages (d_i + d_j)/2, i <= j, in exact arithmetic."""
    w = [(d[i] + d[j]) / 2 for i in range(len(d)) for j in range(i, len(d))]
    return float(statistics.median(w))


def test_report_at_alpha_1e308_prints_large_estimates_in_scientific_form(report_1e308):
    out, r = report_1e308
    md = (out / "report.md").read_text(encoding="utf-8")
    html = (out / "report.html").read_text(encoding="utf-8")
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    for text in (md, html, json.dumps(doc, ensure_ascii=False)):
        assert not re.search(r"\d{17}", text)       # no number written out digit by digit
    # the NA - ASC shift of the scores t + 1e308 c, computed here exactly from the trials
    t = pd.read_csv(LONG, keep_default_na=False)     # "NA" is a condition here
    t["score"] = [Fraction(x) + Fraction(1e308) * int(c)
                  for x, c in zip(t["time_s"], t["collisions"], strict=True)]
    wide = t.pivot(index="participant", columns="condition", values="score")
    hl = _hl(list(wide["NA"] - wide["ASC"]))
    assert hl > 1e307
    assert f"NA \u2212 ASC: HL = {hl:.2e} s" in md        # 5.00e+307, not 309 digits
    assert "RB \u2212 ASC: HL = 10.50 s" in md             # ordinary numbers as before


def test_tukey_hinges_near_the_float_range_do_not_overflow():
    x = [1.7e308, 1e308, 1.75e308, 1.5e308]     # two values in each half: their mean
    s = sorted(Fraction(v) for v in x)      # exact medians of the lower and upper halves
    half = (len(s) + 1) // 2
    want = (float(statistics.median(s[:half])), float(statistics.median(s[-half:])))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert tukey_hinges(x) == want
    assert tukey_hinges([142, 142, 143, 177]) == (142.0, 160.0)   # Tukey's rule


@pytest.mark.parametrize(("x", "places", "want"), [
    (5e307, 2, "5.00e+307"),
    (-1.25e20, 1, "-1.3e+20"),          # a half away from zero, as in fixed point
    (2.5e15, 0, "3e+15"),
    (1e15, 2, "1.00e+15"),
    (999999999999999.0, 0, "999999999999999"),    # below 1e15: fixed point as before
    (123456.785, 2, "123456.79"),
    (-35.25, 1, "-35.3"),
])
def test_fixed_writes_very_large_numbers_in_scientific_form(x, places, want):
    from assistme_study.report.tables import fixed

    assert fixed(x, places) == want


def test_apa_number_and_fmt_of_very_large_numbers():
    from assistme_study.report.apa import effect_apa, number
    from assistme_study.report.tables import fmt

    assert number(-5e307) == "\u22125.00e+307"
    assert number(12.5) == "12.50"
    row = {"hl_estimate": 5e307, "ci_low": -31.0, "ci_high": 1e308, "ci_level": 0.875,
           "rank_biserial": 0.4, "n_nonzero": 4}
    assert effect_apa(row, " s") == ("HL = 5.00e+307 s, 87.5% CI [\u221231.00, 1.00e+308], "
                                     "r_rb = .40 (4 non-zero differences)")
    assert fmt(5e307) == "5e+307"
    assert fmt(137.25) == "137.25"


def test_report_success_line_shows_a_newline_in_its_folder(report_1e308):
    out, r = report_1e308
    assert r.stdout.splitlines() == [
        f"wrote 20 tables, 3 figures, report.md, report.html and report.json to "
        f"{out.parent}/r308\\nx"]


def test_solve_success_line_shows_a_newline_in_its_folder(tmp_path):
    r = run_cli("solve", "--driver", "naughty", "--out", tmp_path / "sv\nx")
    assert r.returncode == 0, r.stderr
    last = r.stdout.splitlines()[-1]
    assert last.startswith(f"wrote 2 maps (.npz and .csv) and summary.csv to {tmp_path}/sv\\nx ")
    assert (tmp_path / "sv\nx" / "summary.csv").is_file()


def test_simulate_success_line_shows_a_newline_in_its_folder(tmp_path):
    r = run_cli("simulate", "--participants", 2, "--out", tmp_path / "si\nx")
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(rf"wrote \d+ files to {re.escape(str(tmp_path))}/si\\nx\n", r.stdout)


def test_controller_success_lines_show_a_newline_in_their_folder(tmp_path):
    r = run_cli("controller", "--out", tmp_path / "c\nx")
    assert r.returncode == 0, r.stderr
    wrote = [x for x in r.stdout.splitlines() if x.startswith("wrote ")]
    assert wrote == [f"wrote {tmp_path}/c\\nx/{name}"
                     for name in ("boundary.csv", "asc_boundary.h", "controller.json")]


def test_calibrate_success_line_shows_a_newline_in_its_folder(tmp_path, monkeypatch):
    """The calibration itself takes about 20 s; the line is the CLI's, so a stand-in result
    that writes into the folder as the real one does checks it."""
    from assistme_study.sim import calibrate

    class Result:
        parameters = pd.DataFrame(columns=["parameter", "estimate", "lo", "hi"])
        notes = ("a note naming\nthe folder",)

        def write(self, out):
            os.makedirs(out)
            return ["pool.toml"]

        def statements(self):
            return []

    monkeypatch.setattr(calibrate, "calibrate_pool", lambda *a, **k: Result())
    r = run_cli("calibrate", LONG, "--out", tmp_path / "cal\nx")
    assert r.returncode == 0, r.stderr
    assert r.stdout == f"wrote pool.toml to {tmp_path}/cal\\nx\n"
    assert r.stderr == "note: a note naming\\nthe folder\n"     # notes are one line too


def test_calibrate_on_a_terminal_hands_its_progress_bar_to_the_calibration(tmp_path,
                                                                          monkeypatch):
    """On a terminal, calibrate showed a bar the calibration was never given (it stayed at
    0 %); the stand-in calibration must receive ``progress`` and its calls must draw."""
    import clirun

    from assistme_study.sim import calibrate

    seen = []

    class Result:
        parameters = pd.DataFrame(columns=["parameter", "estimate", "lo", "hi"])
        notes = ()

        def write(self, out):
            os.makedirs(out)
            return ["pool.toml"]

        def statements(self):
            return []

    def stand_in(*a, progress=None, **k):
        seen.append(progress)
        progress(5, 10)
        progress(10, 10)
        return Result()

    monkeypatch.setattr(calibrate, "calibrate_pool", stand_in)
    monkeypatch.setattr(clirun._Stream, "isatty", lambda self: True, raising=False)
    r = run_cli("calibrate", LONG, "--out", tmp_path / "cal")
    assert r.returncode == 0, r.stderr
    assert len(seen) == 1 and callable(seen[0])
    assert "calibrating" in r.stderr and "100%" in r.stderr


def test_box_plot_of_scores_near_the_float_range_draws_without_overflow(tmp_path):
    """Every NA trial with one collision at alpha = 1e308: the box's median, the mean of two
    scores near 1e308, overflowed in np.median; the box stats are now of x / 2^k."""
    import matplotlib.pyplot as plt

    rows = ["participant,condition,time_s,collisions"]
    for i in range(1, 5):
        rows += [f"{i},NA,{100 + i},1", f"{i},RB,{140 + i},0", f"{i},ASC,{130 + 2 * i},0"]
    f = tmp_path / "t.csv"
    f.write_text("\n".join(rows) + "\n")
    res = am.analyse(am.load_trials(str(f)), alpha=1e308)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ax = am.plot_scores(res, "score")
    try:
        box = [c for c in ax.get_children() if type(c).__name__ == "PathPatch"][0]
        top = box.get_path().vertices[:, 1].max()
        # the NA scores are 1e308 + t: every hinge and the median of them is 1e308
        assert top == pytest.approx(1e308, rel=1e-12)
    finally:
        plt.close(ax.figure)
