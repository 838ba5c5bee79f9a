"""Issue 22 §6 and §8: presentation order (design and Friedman's test of position, from an
``order`` column or the logs' order) and alpha break points at the data's resolution. Each
expectation is computed here from the constructed data (scipy's Friedman test on the
position-wide table, counts by hand)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli
from scipy import stats as ss

import assistme_study as am
from assistme_study.analysis import order_effects

CONDS = ("NA", "RB", "ASC")


def _study(orders, *, learning=-10.0, effect=(0.0, 0.0, 0.0), noise=0.3, seed=0,
           column="position"):
    """One trial per participant x condition; ``orders[p]`` the conditions in the order
    driven. Time = 120 + effect[condition] + learning * (position - 1) + noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for p, seq in enumerate(orders):
        for pos, c in enumerate(seq, start=1):
            t = 120 + effect[CONDS.index(c)] + learning * (pos - 1) + rng.normal(0, noise)
            order = pos if column == "position" else " ".join(seq)
            rows.append((f"P{p + 1:02d}", c, round(t, 1), 0, order))
    frame = pd.DataFrame(rows, columns=["participant", "condition", "time_s", "collisions",
                                        "order"])
    return frame.sort_values(["participant", "condition"], key=lambda s: s.map(
        {c: i for i, c in enumerate(CONDS)}) if s.name == "condition" else s)


def _by_position(frame):
    f = frame.assign(position=frame.groupby("participant").cumcount())
    pos = {(p, c): int(o) - 1 if str(o).isdigit() else str(o).split().index(c)
           for p, c, o in zip(frame["participant"], frame["condition"], frame["order"],
                              strict=True)}
    f["position"] = [pos[(p, c)] for p, c in zip(f["participant"], f["condition"],
                                                 strict=True)]
    return f.pivot(index="participant", columns="position", values="time_s")


ALL6 = [list(p) for p in itertools.permutations(CONDS)]
LATIN = [["NA", "RB", "ASC"], ["RB", "ASC", "NA"], ["ASC", "NA", "RB"]] * 2


def test_complete_counterbalancing_separates_learning_from_condition():
    frame = _study(ALL6)
    res = am.analyse(am.trials_from_frame(frame), metrics="time")
    o = res.order
    assert o.design == "complete" and o.source == "order column"
    assert (o.counts[["position_1", "position_2", "position_3"]] == 2).all().all()
    ref = ss.friedmanchisquare(*_by_position(frame).to_numpy().T)
    f = o.friedman["time"]
    assert f.statistic == pytest.approx(ref.statistic) and f.pvalue == pytest.approx(ref.pvalue)
    assert f.exact_pvalue < 0.05                         # the drives get faster
    assert o.position_means["time"][0] > o.position_means["time"][2]
    assert res["time"].friedman.exact_pvalue > 0.05      # no condition effect


def test_one_order_for_everyone_is_confounded():
    frame = _study([list(CONDS)] * 5)
    res = am.analyse(am.trials_from_frame(frame), metrics="time")
    assert res.order.design == "confounded"
    # position and condition coincide: the two Friedman tests are the same test
    assert res.order.friedman["time"].statistic == res["time"].friedman.statistic


def test_latin_square_is_balanced_and_a_partial_design_is_partial():
    frame = _study(LATIN, column="sequence")
    o = am.analyse(am.trials_from_frame(frame), metrics="time").order
    assert o.design == "balanced"
    assert o.sequences["P02"] == ("RB", "ASC", "NA")     # read from "RB ASC NA"
    frame = _study([["NA", "RB", "ASC"], ["NA", "ASC", "RB"], ["RB", "NA", "ASC"],
                    ["NA", "RB", "ASC"]])
    o = am.analyse(am.trials_from_frame(frame), metrics="time").order
    assert o.design == "partial"
    counts = o.counts.set_index("condition")
    assert counts.loc["NA"].tolist() == [3, 1, 0]          # by hand from the four orders


def test_no_order_no_result_and_json_key():
    paper = am.analyse(am.load_trials("data/paper_trials_long.csv"))
    assert paper.order is None
    assert paper.to_dict()["order"] is None


def test_order_from_the_logs_file_order(tmp_path):
    # one file per participant, trials in the order driven (as the simulator writes them)
    for p, seq in enumerate(ALL6):
        lines = ["participant,condition,trial,t_s,contact"]
        for pos, c in enumerate(seq):
            dur = 130 - 10 * pos + 0.1 * p
            lines += [f"P{p},{c},1,0,0", f"P{p},{c},1,{dur:.1f},0"]
        (tmp_path / f"P{p}.csv").write_text("\n".join(lines) + "\n")
    t = am.load_trials(sorted(tmp_path.glob("*.csv")), conditions=list(CONDS))
    o = order_effects(t)
    assert o.source == "logs" and o.design == "complete"
    assert o.sequences["P3"] == tuple(ALL6[3])
    assert o.friedman["time"].statistic == pytest.approx(12.0)   # every block: 3 > 2 > 1


def test_several_trials_per_cell_is_a_note_not_a_test():
    frame = _study(ALL6)
    frame = pd.concat([frame, frame.assign(time_s=frame["time_s"] + 1)])
    t = am.trials_from_frame(frame, aggregate="mean")
    o = am.analyse(t, metrics="time").order
    assert not o.friedman
    assert any("several trials" in n for n in o.notes)


def test_order_effects_in_the_cli_json():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.csv"
        _study(ALL6).to_csv(path, index=False)
        r = run_cli("analyse", path, "--format", "json", "--metric", "time")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["order"]["design"] == "complete"
    assert doc["order"]["friedman"][0]["metric"] == "time"


# --------------------------------------------------------------------------- break points
def test_breakpoints_are_at_the_data_resolution():
    # 125.9 - 125.1 = 0.8000000000000114 in floating point; the break point is 0.8
    df = pd.DataFrame({"participant": [1, 1, 1, 2, 2, 2], "condition": list(CONDS) * 2,
                       "time_s": [125.1, 125.9, 130.2, 110.3, 111.1, 120.0],
                       "collisions": [1, 0, 0, 2, 1, 0]})
    bp = am.alpha_breakpoints(am.trials_from_frame(df))
    points = bp.loc[bp["alpha_from"] == bp["alpha_to"], "alpha_from"].tolist()
    assert 125.9 - 125.1 != 0.8
    # by hand: (t_j - t_i) / (c_i - c_j) in tenths of a second
    assert points == [8 / 10, 97 / 20, 51 / 10, 89 / 10]


# --------------------------------------------------------------------------- sentences
def _statements(frame) -> str:
    from assistme_study.report.statements import order_statements

    return "\n".join(order_statements(am.analyse(am.trials_from_frame(frame), metrics="time")))


def test_order_sentences_follow_the_design_and_the_position_test():
    full = _statements(_study(ALL6))
    assert ("The presentation order was completely counterbalanced (from the order column): "
            "each of the 3! = 6 orders was driven by 1 participant") in full
    assert "confounded" not in full
    assert "The completion time differs by position" in full          # learning: -10 s
    flat = _statements(_study(ALL6, learning=0.0, noise=3.0, seed=2))
    ref = ss.friedmanchisquare(*_by_position(_study(ALL6, learning=0.0, noise=3.0,
                                                    seed=2)).to_numpy().T)
    assert ref.pvalue > 0.05
    assert "No evidence at the 0.05 level that the completion time depends on the position" \
        in flat
    assert "differs by position" not in flat
    same = _statements(_study([list(CONDS)] * 5))
    assert ("Condition and presentation order are confounded (from the order column): all 5 "
            "participants drove NA, RB, ASC in that order") in same
    assert "counterbalanced" not in same
    assert "With this confounded order it is the condition effect itself." in same
    latin = _statements(_study(LATIN, column="sequence"))
    assert "The presentation order was balanced" in latin
    assert "only 3 of the 6 orders were used" in latin
    part = _statements(_study([["NA", "RB", "ASC"], ["NA", "ASC", "RB"], ["RB", "NA", "ASC"],
                               ["NA", "RB", "ASC"]]))
    assert "not counterbalanced" in part and "NA 3/1/0" in part
    assert _statements(pd.read_csv("data/paper_trials_long.csv", keep_default_na=False)) == ""
