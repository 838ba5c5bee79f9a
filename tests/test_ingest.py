"""Reading long, wide and log files; validation messages name file, line and column."""

import warnings
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import assistme_study as am
from assistme_study.errors import DataError, IncompleteBlocksWarning, ParameterError

DATA = Path(__file__).parents[1] / "data"
LONG = DATA / "paper_trials_long.csv"
WIDE = DATA / "paper_trials_wide.csv"


def write(tmp_path, text, name="t.csv", mode="w"):
    p = tmp_path / name
    if mode == "wb":
        p.write_bytes(text)
    else:
        p.write_text(text, newline="")
    return str(p)


# --------------------------------------------------------------------------- bundled data
def test_long_and_wide_paper_tables_are_identical():
    a, b = am.load_trials(LONG), am.load_trials(WIDE)
    assert a.conditions == b.conditions == ("NA", "RB", "ASC")
    assert a.data.equals(b.data)
    assert a.formats == ("long",) and b.formats == ("wide",)


def test_na_condition_is_a_label_not_missing():
    t = am.load_trials(LONG)
    assert t.data["condition"].isna().sum() == 0
    assert (t.data["condition"] == "NA").sum() == 4


def test_paper_values():
    # paper, Table "Experimental data"
    w = am.load_trials(WIDE).wide("time_s")
    assert w.loc["2"].tolist() == [125.0, 142.0, 136.0]
    assert am.load_trials(WIDE).wide("collisions").loc["4"].tolist() == [1.0, 1.0, 0.0]


# --------------------------------------------------------------------------- dialects
def test_bom_crlf_semicolons_and_whitespace(tmp_path):
    text = "\ufeffParticipant ; Condition ; Time ; Collisions\r\n 1 ; na ; 111 ; 0 \r\n" \
           "1;RB;143;0\r\n\r\n1; asc ;132;0\r\n"
    t = am.load_trials(write(tmp_path, text.encode("utf-8"), mode="wb"))
    assert t.conditions == ("na", "RB", "asc")
    assert t.data["time_s"].tolist() == [111.0, 143.0, 132.0]


def test_conditions_match_case_insensitively_and_keep_first_spelling(tmp_path):
    p = write(tmp_path, "participant,condition,time_s,collisions\n1,asc,1,0\n1,NA,2,0\n"
                        "2,ASC,3,0\n2,na,4,0\n")
    t = am.load_trials(p)
    assert t.conditions == ("asc", "NA")
    assert len(t.data) == 4


def test_given_condition_order_and_spelling(tmp_path):
    p = write(tmp_path, "participant,condition,time_s,collisions\n1,asc,1,0\n1,na,2,0\n"
                        "1,rb,3,0\n")
    t = am.load_trials(p, conditions=["NA", "RB", "ASC"])
    assert t.conditions == ("NA", "RB", "ASC")
    assert t.data["condition"].astype(str).tolist() == ["NA", "RB", "ASC"]


def test_any_number_of_conditions(tmp_path):
    rows = "".join(f"{p},C{c},{p + c},0\n" for p in range(3) for c in range(5))
    t = am.load_trials(write(tmp_path, "subject,mode,completion_time_s,n_collisions\n" + rows))
    assert t.conditions == tuple(f"C{c}" for c in range(5))


def test_several_files_are_concatenated(tmp_path):
    a = write(tmp_path, "participant,condition,time_s,collisions\n1,NA,1,0\n", "a.csv")
    b = write(tmp_path, "participant,NA,RB\n2,3 (1),4 (0)\n", "b.csv")
    t = am.load_trials([a, b])
    assert t.participants == ("1", "2")
    assert t.formats == ("long", "wide")


# --------------------------------------------------------------------------- trial logs
LOG = ("participant,condition,trial,t_s,contact,x_m,v_mps\n"
       "1,NA,1,0.0,0,0,0\n1,NA,1,0.5,1,0.1,0.2\n1,NA,1,1.0,1,0.2,0.2\n1,NA,1,1.5,0,0.3,0.2\n"
       "1,NA,1,2.0,1,0.4,0.2\n1,NA,1,12.5,0,0.5,0\n"
       "1,ASC,1,3.0,0,0,0\n1,ASC,1,10.0,0,1,0\n")


def test_log_completion_time_and_contact_episodes(tmp_path):
    t = am.load_trials(write(tmp_path, LOG))
    d = t.data.set_index("condition")
    assert d.loc["NA", "time_s"] == 12.5
    assert d.loc["NA", "collisions"] == 2  # a contact over two samples counts once
    assert d.loc["ASC", "time_s"] == 7.0
    assert d.loc["ASC", "collisions"] == 0
    assert t.formats == ("log",)


def test_log_time_going_backwards_is_an_error(tmp_path):
    p = write(tmp_path, "participant,condition,trial,t_s,contact\n1,NA,1,1.0,0\n1,NA,1,0.5,0\n")
    with pytest.raises(DataError, match=r"t\.csv:3: column 't_s': time goes backwards"):
        am.load_trials(p)


def test_log_contact_must_be_binary(tmp_path):
    p = write(tmp_path, "participant,condition,trial,t_s,contact\n1,NA,1,1.0,2\n")
    with pytest.raises(DataError, match=r"t\.csv:2: column 'contact': expected 0 or 1"):
        am.load_trials(p)


# --------------------------------------------------------------------------- aggregation
TWO_TRIALS = ("participant,condition,trial,time_s,collisions\n"
              "1,NA,1,100,0\n1,NA,2,110,2\n1,RB,1,120,1\n")


def test_several_trials_need_an_explicit_aggregate(tmp_path):
    p = write(tmp_path, TWO_TRIALS)
    with pytest.raises(DataError, match=r"t\.csv:3: duplicate rows for participant '1', "
                                        r"condition 'NA' \(first at .*t\.csv:2\)"):
        am.load_trials(p)


def test_aggregate_mean_and_per_column(tmp_path):
    p = write(tmp_path, TWO_TRIALS)
    mean = am.load_trials(p, aggregate="mean").data.set_index("condition")
    assert mean.loc["NA", "time_s"] == 105 and mean.loc["NA", "collisions"] == 1
    assert mean.loc["NA", "n_trials"] == 2
    mixed = am.load_trials(p, aggregate={"time_s": "mean", "collisions": "sum"})
    assert mixed.data.set_index("condition").loc["NA", "collisions"] == 2


def test_bad_aggregate_is_named(tmp_path):
    with pytest.raises(ParameterError, match="aggregate"):
        am.load_trials(write(tmp_path, TWO_TRIALS), aggregate="average")


# --------------------------------------------------------------------------- bad input
HEADER = "participant,condition,time_s,collisions\n"
BAD = [
    ("missing column", "participant,condition,time_s\n1,NA,3\n",
     r"t\.csv:1: missing required column 'collisions'"),
    ("missing condition column", "participant,time_s,collisions\n1,3,0\n",
     r"t\.csv:1: missing required column 'condition'"),
    ("non-numeric time", HEADER + "1,NA,abc,0\n",
     r"t\.csv:2: column 'time_s': expected a non-negative number of seconds, got 'abc'"),
    ("negative time", HEADER + "1,NA,3,0\n1,RB,-4,0\n",
     r"t\.csv:3: column 'time_s': expected a non-negative number of seconds, got '-4'"),
    ("empty time", HEADER + "1,NA,,0\n",
     r"t\.csv:2: column 'time_s': expected a non-negative number of seconds, got an empty"),
    ("negative collisions", HEADER + "1,NA,3,-1\n",
     r"t\.csv:2: column 'collisions': expected a non-negative integer, got '-1'"),
    ("non-integer collisions", HEADER + "1,NA,3,1.5\n",
     r"t\.csv:2: column 'collisions': expected a non-negative integer, got '1.5'"),
    ("malformed wide cell", "participant,NA,RB\n1,111 (0),143 0\n",
     r"t\.csv:2: column 'RB': malformed cell '143 0'"),
    ("negative wide time", "participant,NA,RB\n1,111 (0),-3 (0)\n",
     r"t\.csv:2: column 'RB': expected a non-negative number of seconds, got '-3'"),
    ("duplicate rows", HEADER + "1,NA,3,0\n1,na,4,0\n",
     r"t\.csv:3: duplicate rows for participant '1', condition 'NA'"),
    ("unknown format", "foo,bar\n1,2\n", r"t\.csv:1: unknown format"),
    ("header only", HEADER, r"t\.csv: file is empty \(a header but no data rows\)"),
    ("empty", "", r"t\.csv: file is empty"),
    ("whitespace only", "\n \n", r"t\.csv: file is empty"),
]


@pytest.mark.parametrize(("case", "text", "match"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_has_one_clear_message(tmp_path, case, text, match):
    with pytest.raises(DataError, match=match):
        am.load_trials(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"nope\.csv: no such file"):
        am.load_trials(tmp_path / "nope.csv")


def test_condition_not_in_given_list(tmp_path):
    p = write(tmp_path, HEADER + "1,XX,3,0\n")
    with pytest.raises(DataError, match=r"t\.csv:2: condition 'XX' is not one of"):
        am.load_trials(p, conditions=["NA", "RB"])


# --------------------------------------------------------------------------- incomplete blocks
def test_incomplete_blocks_dropped_with_warning(tmp_path):
    p = write(tmp_path, "participant,NA,RB,ASC\n1,1 (0),2 (0),3 (0)\n2,1 (0),,3 (0)\n"
                        "3,3 (0),2 (0),1 (0)\n")
    t = am.load_trials(p)
    with pytest.warns(IncompleteBlocksWarning, match=r"dropped listwise: 2 \(no RB\)"):
        res = am.analyse(t)
    assert res.dropped_participants == ("2",)
    assert res["score"].friedman.n == 2


def test_incomplete_blocks_strict_is_an_error(tmp_path):
    p = write(tmp_path, "participant,NA,RB\n1,1 (0),2 (0)\n2,1 (0),\n")
    with pytest.raises(DataError, match=r"t\.csv: incomplete blocks.*2 \(no RB\).*--strict"):
        am.analyse(am.load_trials(p), strict=True)


# --------------------------------------------------------------------------- property
cells = st.lists(st.tuples(st.integers(0, 500), st.integers(0, 4)), min_size=3, max_size=3)


@settings(max_examples=25, deadline=None)
@given(st.lists(cells, min_size=2, max_size=6))
def test_wide_and_long_give_the_same_analysis(tmp_path_factory, table):
    d = tmp_path_factory.mktemp("wl")
    long = HEADER + "".join(f"{i},{c},{t},{k}\n" for i, row in enumerate(table)
                            for c, (t, k) in zip(["NA", "RB", "ASC"], row, strict=True))
    wide = "participant,NA,RB,ASC\n" + "".join(
        f"{i}," + ",".join(f"{t} ({k})" for t, k in row) + "\n" for i, row in enumerate(table))
    (d / "l.csv").write_text(long)
    (d / "w.csv").write_text(wide)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = am.analyse(am.load_trials(d / "l.csv"), metrics="score", exact=False)
        b = am.analyse(am.load_trials(d / "w.csv"), metrics="score", exact=False)
    assert a.to_dict() == b.to_dict()


# --------------------------------------------------------------------------- review findings
@pytest.mark.parametrize(("text", "match"), [
    # a decimal comma must not be silently read as "5 collisions"
    (HEADER + "1,NA,111,5,0\n", r"t\.csv:2: 5 fields but the header \(line 1\) has 4"),
    ("participant,NA,RB\n1,111 (0),143 (0),999 (9)\n", r"t\.csv:2: 4 fields but the header"),
    ("participant,condition,time_s,time_s,collisions\n1,NA,1,2,0\n",
     r"t\.csv:1: columns 'time_s' and 'time_s' both read as 'time_s'"),
    ("participant,group,condition,time_s,collisions\n1,young,NA,1,0\n",
     r"t\.csv:1: columns 'group' and 'condition' both read as 'condition'"),
    ("participant,NA,na\n1,1 (0),2 (0)\n", r"t\.csv:1: conditions 'NA' and 'na' are the same"),
    (HEADER + "1,NA,1_000,0\n", r"t\.csv:2: column 'time_s': expected a non-negative number"),
    ("\n\nparticipant,condition,time_s\n1,NA,3\n", r"t\.csv:3: missing required column"),
    ("participant,condition,trial,t_s,contact\n1,NA,1,0.0,1\n1,RB,1,0.0,0\n1,RB,1,2.0,0\n",
     r"t\.csv:2: trial '1' of participant '1', condition 'NA' has a single sample"),
])
def test_review_findings_are_errors(tmp_path, text, match):
    with pytest.raises(DataError, match=match):
        am.load_trials(write(tmp_path, text))


def test_trailing_delimiters_are_accepted_in_long_and_wide(tmp_path):
    long = am.load_trials(write(tmp_path, "participant,condition,time_s,collisions,\n"
                                          "1,NA,3,0,\n1,RB,4,1,\n", "l.csv"))
    wide = am.load_trials(write(tmp_path, "participant,NA,RB,\n1,3 (0),4 (1),\n", "w.csv"))
    assert long.data.equals(wide.data)


def test_log_condition_case_does_not_split_a_trial(tmp_path):
    p = write(tmp_path, "participant,condition,trial,t_s,contact\n1,NA,1,0,0\n1,na,1,4,0\n")
    t = am.load_trials(p)
    assert t.data["time_s"].tolist() == [4.0]
    assert t.conditions == ("NA",)


def test_non_utf8_file_names_the_line(tmp_path):
    p = tmp_path / "cp.csv"
    p.write_bytes(HEADER.encode() + "1,caf\xe9,3,0\n".encode("cp1252"))
    with pytest.raises(DataError, match=r"cp\.csv:2: not UTF-8 text"):
        am.load_trials(p)


def test_trials_from_frame_validates_like_files():
    import pandas as pd

    df = pd.DataFrame({"participant": [1, 1], "condition": ["NA", "RB"],
                       "time_s": [3.0, 4.0], "collisions": [0, 1]})
    t = am.trials_from_frame(df)
    assert t.conditions == ("NA", "RB") and t.participants == ("1",)
    bad = df.assign(collisions=[0, -1])
    with pytest.raises(DataError, match=r"<frame>:row 1: column 'collisions'"):
        am.trials_from_frame(bad)


# --------------------------------------------------------------------------- issue 22 §4
def _clock_log(path, durations, epoch_ds: int, gap_ds: int = 3003) -> None:
    """A 10 Hz log whose clock reads ``epoch_ds`` tenths of a second at the first sample;
    trials follow each other ``gap_ds`` tenths apart; timestamps written as the clock's
    text (one decimal)."""
    lines = ["participant,condition,trial,t_s,contact"]
    start = epoch_ds
    for p, row in enumerate(durations):
        for cond, dur in zip(("NA", "RB", "ASC"), row, strict=True):
            steps = round(dur * 10)
            for i in range(steps + 1):
                t = start + i
                lines.append(f"P{p + 1},{cond},1,{t // 10}.{t % 10},{int(i == 5)}")
            start += steps + gap_ds
    path.write_text("\n".join(lines) + "\n")


def test_epoch_clock_logs_tie_exactly_like_logs_from_zero(tmp_path):
    # NA = RB = 125.1 s for every participant, ASC slower: every block ranks (1.5, 1.5, 3),
    # so chi-square = 12 and W = 1 (by hand: R = (9, 9, 18), tie-corrected denominator 9)
    durations = [(125.1, 125.1, 131.4 + p) for p in range(6)]
    _clock_log(tmp_path / "zero.csv", durations, epoch_ds=0)
    _clock_log(tmp_path / "epoch.csv", durations, epoch_ds=16_000_000_000)   # t = 1.6e9 s
    zero = am.load_trials(tmp_path / "zero.csv")
    epoch = am.load_trials(tmp_path / "epoch.csv")
    assert zero.wide().to_numpy().tolist() == epoch.wide().to_numpy().tolist()
    assert epoch.wide().loc["P1"].tolist()[:2] == [125.1, 125.1]
    # what float subtraction of the epoch timestamps would give instead: not a tie
    assert float("1600000425.4") - float("1600000300.3") != 125.1
    a, b = (am.analyse(t, metrics=("time", "collisions")) for t in (zero, epoch))
    fa, fb = a["time"].friedman, b["time"].friedman
    assert (fa.statistic, fa.kendall_w) == (fb.statistic, fb.kendall_w) == (12.0, 1.0)
    assert fa.exact_pvalue == fb.exact_pvalue
    pd.testing.assert_frame_equal(a["time"].posthoc.table, b["time"].posthoc.table)
    pd.testing.assert_frame_equal(a["time"].effects.table, b["time"].effects.table)
    assert a["collisions"].friedman.statistic == b["collisions"].friedman.statistic


def test_nanosecond_clock_text_keeps_its_nanoseconds(tmp_path):
    (tmp_path / "ns.csv").write_text(
        "participant,condition,trial,t_s,contact\n"
        "1,NA,1,1600000000.000000001,0\n1,NA,1,1600000125.100000003,0\n"
        "1,RB,1,0,0\n1,RB,1,125.100000002,0\n")
    w = am.load_trials(tmp_path / "ns.csv").wide()
    assert w.loc["1", "NA"] == 125.100000002 == w.loc["1", "RB"]
