"""Issue 10: every documented promise holds on bad input.

One test per case: the exit code, the single ``error: ...`` line on stderr, and the files on
disk (nothing written, the target as it was, no ``.tmp-*`` left behind).
"""

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import assistme_study as am
from assistme_study.errors import DataError, ParameterError

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
WIDE = str(ROOT / "data" / "paper_trials_wide.csv")
HEADER = "participant,condition,time_s,collisions\n"
EXE = Path(sys.executable).with_name("assistme-study")


def run(*args, cwd=None, **kw):
    cmd = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "assistme_study"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300, **kw)


def run_here(capsys, *args):
    """The CLI in this process (imports already paid for): for the tests about files."""
    from assistme_study.cli import main

    capsys.readouterr()
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def one_error_line(r, code=2) -> str:
    """The single stderr line of a failed run (asserting there is exactly one)."""
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (relative path -> sha256), and every folder."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "<dir>"
    return out


def no_temporaries(folder: Path) -> None:
    left = [p.name for p in folder.rglob("*") if ".tmp-" in p.name]
    assert not left, left


def paper_frame(**kw) -> pd.DataFrame:
    return pd.read_csv(LONG, **kw)


# -- §1 silent wrong or stale results ----------------------------------------------------
def test_analyse_out_replaces_the_tables_of_an_earlier_run(tmp_path, capsys):
    out = tmp_path / "tables"
    assert run_here(capsys, "analyse", LONG, "--out", str(out), "--format", "json"
                    ).returncode == 0
    assert (out / "time_posthoc.csv").exists()
    (out / "my_notes.txt").write_text("mine\n")
    other = tmp_path / "other.csv"
    other.write_text(HEADER + "".join(f"{p},{c},{100 + 7 * p + 3 * j},{p % 2}\n"
                                      for p in range(1, 6) for j, c in enumerate("AB")))
    r = run_here(capsys, "analyse", str(other), "--metric", "score", "--out", str(out),
                 "--format", "json")
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    # the earlier run's time/collisions tables are gone; the user's file stays
    assert "time_posthoc.csv" not in names and "collisions_friedman.csv" not in names
    assert "my_notes.txt" in names and (out / "my_notes.txt").read_text() == "mine\n"
    assert pd.read_csv(out / "score_descriptives.csv")["condition"].tolist() == ["A", "B"]
    manifest = json.loads((out / ".assistme-study-outputs.json").read_text())
    assert sorted(manifest["files"]) == sorted(names - {"my_notes.txt",
                                                         ".assistme-study-outputs.json"})
    no_temporaries(tmp_path)


def test_frame_with_pandas_nan_for_NA_is_an_error_saying_how_to_read():
    df = paper_frame()  # pandas reads the label NA as NaN
    assert df["condition"].isna().any()
    with pytest.raises(DataError, match=r"^<frame>:row 0: column 'condition': missing label"
                                        r".*keep_default_na=False"):
        am.trials_from_frame(df)


def test_frame_with_a_missing_participant_is_an_error_naming_the_row():
    df = paper_frame(keep_default_na=False)
    df["participant"] = df["participant"].astype(object)
    df.loc[4, "participant"] = None  # without the check: one fake participant 'None'/'nan'
    with pytest.raises(DataError, match=r"^<frame>:row 4: column 'participant': missing "
                                        r"label"):
        am.trials_from_frame(df)
    with pytest.raises(DataError, match=r"<frame>:row 4: column 'participant'"):
        am.load_trials(df)


def test_load_trials_and_analyse_take_a_dataframe_with_the_csv_rules():
    from_file = am.load_trials(LONG)
    for frame in (paper_frame(keep_default_na=False), pd.read_csv(WIDE)):
        t = am.load_trials(frame)
        assert t.conditions == ("NA", "RB", "ASC")
        pd.testing.assert_frame_equal(t.data, from_file.data)
    res = am.analyse(paper_frame(keep_default_na=False))
    ref = am.analyse(from_file)
    assert res["score"].friedman.statistic == ref["score"].friedman.statistic == 8.0
    with pytest.raises(DataError, match="keep_default_na=False"):
        am.analyse(paper_frame())


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"max_iter": -5}, "max_iter must be a positive integer or None, got -5"),
    ({"max_iter": 0}, "max_iter must be a positive integer or None, got 0"),
    ({"max_iter": 2.5}, "max_iter must be a positive integer or None, got 2.5"),
    ({"max_iter": True}, "max_iter must be a positive integer or None, got True"),
    ({"penalty": "no"}, "penalty must be True or False, got 'no'"),
    ({"penalty": 0}, "penalty must be True or False, got 0"),
    ({"beta": "10"}, "beta must be a number in [1e-06, 1e+06], got '10'"),
    ({"beta": float("nan")}, "beta must be a number in [1e-06, 1e+06], got nan"),
    ({"beta": 0}, "beta must be a number in [1e-06, 1e+06], got 0 (at 0 the penalised states cost "
                  "nothing: no policy is proper)"),
    ({"beta": 1e300}, "beta must be a number in [1e-06, 1e+06], got 1e+300"),
    ({"refine_support": "yes"}, "refine_support must be True or False, got 'yes'"),
    ({"method": "newton"}, "method must be 'policy' or 'value', got 'newton'"),
    ({"params": "x"}, "params must be a WheelchairParams or None, got 'x'"),
])
def test_solve_rejects_invalid_parameters(kwargs, message):
    with pytest.raises(ParameterError, match=f"^{re.escape(message)}$"):
        am.solve("expert", **kwargs)


def test_solve_all_and_write_maps_reject_invalid_penalties(tmp_path):
    with pytest.raises(ParameterError, match="penalty must be True or False, got 'no'"):
        am.solver.solve_all(drivers=["expert"], penalties=["no"])
    with pytest.raises(ParameterError, match="penalty must be True or False, got 'yes'"):
        am.write_maps(tmp_path / "m", drivers=["expert"], penalties=["yes"])
    assert not (tmp_path / "m").exists()


def test_max_iter_one_is_honoured_not_replaced_by_the_default():
    with pytest.warns(am.ConvergenceWarning):
        m = am.solve("naughty", penalty=True, max_iter=1)
    assert m.iterations == 1 and not m.converged


def test_wide_condition_order_comes_from_the_header(tmp_path, capsys):
    p = tmp_path / "wide.csv"
    # the first data row lacks NA: the header, not that row, gives the order
    p.write_text("participant,NA,RB,ASC\n1,,2 (0),3 (0)\n2,1 (0),2 (0),3 (1)\n"
                 "3,1 (0),2 (1),4 (0)\n")
    assert am.load_trials(str(p)).conditions == ("NA", "RB", "ASC")
    r = run_here(capsys, "analyse", str(p), "--format", "json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["conditions"] == ["NA", "RB", "ASC"]


# -- §2 crashes and tracebacks -------------------------------------------------------------
@pytest.mark.parametrize(("body", "line", "what"), [
    ('1,"NA,110,0\n1,RB,120,0\n', 2, "never closed"),
    ('1,NA,110,0\n2,"RB"x,120,0\n', 3, "malformed quoting"),
    ("1,NA,110,0\n2," + "x" * 140_000 + ",120,0\n", 3, "a field longer than 131,072"),
    ("1,NA,110,0\n2,RB\0,120,0\n", 3, "a NUL byte"),
])
def test_malformed_csv_is_one_line_naming_file_and_line(tmp_path, body, line, what, capsys):
    p = tmp_path / "bad.csv"
    p.write_text(HEADER + body)
    out = tmp_path / "out"
    msg = one_error_line(run_here(capsys, "analyse", str(p), "--out", str(out)))
    assert msg.startswith(f"error: {p}:{line}: ") and what in msg
    assert not out.exists()


def test_labels_are_printed_literally_not_as_markup(tmp_path, capsys):
    p = tmp_path / "labels.csv"
    p.write_text(HEADER + "".join(f"{i},{c},{100 + i + 9 * j},0\n" for i in range(1, 4)
                                  for j, c in enumerate(["[/x]", "[bold]B"])))
    r = run_here(capsys, "analyse", str(p))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert "conditions [/x], [bold]B;" in r.stdout
    assert "Sensitivity" in r.stdout or "sensitivity" in r.stdout  # printed to the end


def test_refine_1000_is_refused_before_allocating(tmp_path, monkeypatch):
    # a child process: were the refusal missing, the allocation must not take this worker down
    out = tmp_path / "maps"
    t0 = time.perf_counter()
    msg = one_error_line(run("solve", "--driver", "expert", "--refine", "1000", "--out",
                             str(out)))
    assert time.perf_counter() - t0 < 60  # refused, not attempted
    assert msg.startswith("error: --refine must be a whole number in [1, 100], got 1000")
    assert not out.exists()
    # inside the range, the memory estimate refuses what the machine cannot hold
    from assistme_study.solver import costmap

    monkeypatch.setattr(costmap, "_memory_limit", lambda: 8 * 2**30)
    with pytest.raises(am.ParameterError, match=r"^refine=100: .* GiB of memory .* more "
                                                r"than the 8 GiB available"):
        am.solve("expert", refine=100)


@pytest.mark.parametrize("refine", [1, 8, 30])
def test_memory_estimate_covers_the_arrays_that_must_exist(refine):
    from assistme_study.solver.costmap import memory_estimate

    grid = am.solver.make_grid(None, refine)
    model = am.solver.build_model(grid, am.driver_model("blind"))
    n = grid.n_states
    # independent lower bounds: J, policy (float64) and X (intp) per state for both; the
    # NumPy path also holds the (n_c, N) int32 successor table and its (n_u, N) safe mask
    assert memory_estimate(grid, "c") >= n * (3 * 8 + grid.n_u)
    assert memory_estimate(grid, "numpy") >= n * (3 * 8 + 4 * model.c_values.size
                                                   + grid.n_u)


@pytest.mark.parametrize(("call", "message"), [
    (lambda: am.load_trials(None), "paths must be a path, a list of paths or a pandas "
                                   "DataFrame, got None"),
    (lambda: am.load_trials(3), "paths must be a path, a list of paths or a pandas "
                                "DataFrame, got 3 (int)"),
    (lambda: am.load_trials([LONG, None]), "paths: expected file paths, got None"),
    (lambda: am.trials_from_frame([1, 2]), "frame must be a pandas DataFrame, got [1, 2]"),
    (lambda: am.solve(beta="10"), "beta must be a number in [1e-06, 1e+06], got '10'"),
])
def test_wrong_types_are_parameter_errors_naming_the_argument(call, message):
    with pytest.raises(ParameterError) as exc:
        call()
    assert str(exc.value).startswith(message)


# -- §3 nothing written ------------------------------------------------------------------
def test_analyse_out_failing_part_way_leaves_the_target_as_it_was(tmp_path, capsys):
    out = tmp_path / "tables"
    assert run_here(capsys, "analyse", LONG, "--out", str(out), "--format", "json"
                    ).returncode == 0
    (out / "friedman.csv").unlink()
    (out / "friedman.csv").mkdir()  # a folder where a file must go
    before = snapshot(out)
    msg = one_error_line(run_here(capsys, "analyse", WIDE, "--out", str(out), "--format",
                                  "json"))
    assert msg == f"error: {out / 'friedman.csv'}: is a folder, cannot write a file there"
    assert snapshot(out) == before
    no_temporaries(tmp_path)


def test_solve_out_failing_part_way_leaves_the_target_as_it_was(tmp_path, capsys):
    out = tmp_path / "maps"
    out.mkdir()
    (out / "summary.csv").mkdir()
    (out / "keep.txt").write_text("x")
    before = snapshot(out)
    msg = one_error_line(run_here(capsys, "solve", "--driver", "expert", "--out", str(out)))
    assert msg == f"error: {out / 'summary.csv'}: is a folder, cannot write a file there"
    assert snapshot(out) == before
    no_temporaries(tmp_path)


def test_write_maps_interrupted_while_writing_leaves_nothing(tmp_path, monkeypatch):
    from assistme_study.solver import CostMap

    out = tmp_path / "maps"
    am.write_maps(out, drivers=["expert"], penalties=[False])
    before = snapshot(out)
    calls = []
    real = CostMap.to_csv

    def flaky(self, path):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, path)

    monkeypatch.setattr(CostMap, "to_csv", flaky)
    with pytest.raises(KeyboardInterrupt):
        am.write_maps(out, drivers=["expert", "blind"], penalties=[False, True])
    assert len(calls) == 2
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]


def test_solve_interrupted_by_ctrl_c_writes_nothing(tmp_path, capsys):
    """Ctrl-C part-way through ``solve --refine 10`` (the CLI in this process, so that the
    interrupt lands in the solver, not in the imports): one line, exit 130, no files."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    out = tmp_path / "maps"
    old = signal.signal(signal.SIGALRM, interrupt)
    signal.setitimer(signal.ITIMER_REAL, 0.5)
    try:
        r = run_here(capsys, "solve", "--refine", "10", "--out", str(out))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    if r.returncode == 0:  # pragma: no cover - a very fast machine finished first
        pytest.skip("the solve finished before the interrupt")
    assert one_error_line(r, code=130) == "error: interrupted"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("named", [True, False])
def test_full_disk_names_the_real_target_and_writes_nothing(tmp_path, capsys, monkeypatch,
                                                             named):
    import errno

    from assistme_study.solver import CostMap

    out = tmp_path / "maps"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    before = snapshot(out)

    def full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path) if named else None)

    monkeypatch.setattr(CostMap, "to_csv", full)
    msg = one_error_line(run_here(capsys, "solve", "--driver", "expert", "--out", str(out)))
    where = out / "expert_nopenalty_r1.csv" if named else out
    assert msg == f"error: cannot write {where}: No space left on device"
    assert snapshot(out) == before
    no_temporaries(tmp_path)


# -- §4 one line, exit 2, for the command line's own errors --------------------------------
@pytest.mark.parametrize(("args", "what"), [
    (["analyse", LONG, "--format", "bogus"], "Invalid value for '--format'"),
    (["analyse", LONG, "--metric", "speed"], "Invalid value for '--metric'"),
    (["analyse", str(ROOT / "data")], "is a directory"),
    (["analyse", LONG, "--no-such-option"], "No such option '--no-such-option'"),
    (["analyse"], "Missing argument 'FILES...'"),
    (["solve", "--refine", "x", "--out", "m"],
     "--refine must be a whole number in [1, 100], got x"),
    (["solve"], "Missing option '--out'"),
    (["frobnicate"], "No such command 'frobnicate'"),
])
def test_usage_errors_are_one_line_exit_2(tmp_path, args, what, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    msg = one_error_line(run_here(capsys, *args))
    assert what in msg
    assert list(tmp_path.iterdir()) == []


def test_an_error_after_a_warning_is_still_one_line(tmp_path, capsys):
    p = tmp_path / "inc.csv"
    p.write_text("participant,NA,RB\n1,1 (0),\n2,,2 (0)\n")  # every block incomplete
    msg = one_error_line(run_here(capsys, "analyse", str(p), "--out", str(tmp_path / "o")))
    assert msg.startswith(f"error: {p}: no complete block")
    assert not (tmp_path / "o").exists()


def test_a_given_condition_without_trials_is_named(capsys):
    msg = one_error_line(run_here(capsys, "analyse", LONG, "--conditions", "NA,RB,ASC,XX"))
    assert msg == (f"error: {LONG}: condition(s) 'XX' given in conditions have no trials "
                   f"(the data hold NA, RB, ASC)")


def test_solve_both_and_no_penalty_exclude_each_other(tmp_path, capsys):
    msg = one_error_line(run_here(capsys, "solve", "--both", "--no-penalty", "--out",
                                  str(tmp_path / "m")))
    assert msg == "error: --both and --no-penalty exclude each other"
    assert not (tmp_path / "m").exists()


def test_help_is_unchanged(capsys):
    r = run_here(capsys, "analyse", "--help")
    assert r.returncode == 0 and r.stderr == ""
    assert r.stdout.startswith("Usage: assistme-study analyse")


@pytest.mark.parametrize("value", ["abc", "-1", "0,nan", "inf", ""])
def test_bad_sensitivity_names_sensitivity(tmp_path, value, capsys):
    msg = one_error_line(run_here(capsys, "analyse", LONG, "--sensitivity", value, "--out",
                             str(tmp_path / "o")))
    assert msg.startswith("error: --sensitivity")
    assert "alpha must" not in msg
    assert not (tmp_path / "o").exists()


def test_one_condition_names_the_file(tmp_path, capsys):
    p = tmp_path / "one.csv"
    p.write_text(HEADER + "1,NA,3,0\n2,NA,4,0\n")
    msg = one_error_line(run_here(capsys, "analyse", str(p)))
    assert msg == f"error: {p}: only one condition (NA); the analysis compares at least 2"


def test_wide_table_with_a_condition_called_T_is_not_a_trial_log(tmp_path, capsys):
    p = tmp_path / "t.csv"
    p.write_text("participant,T,NA\n1,10 (0),12 (1)\n2,11 (0),13 (0)\n3,9 (1),14 (0)\n")
    t = am.load_trials(str(p))
    assert t.formats == ("wide",) and t.conditions == ("T", "NA")
    r = run_here(capsys, "analyse", str(p), "--format", "json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["conditions"] == ["T", "NA"]


@pytest.mark.parametrize("fmt", ["text", "json"])
def test_closed_pipe_exits_quietly(fmt):
    cmd = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "assistme_study"]
    proc = subprocess.Popen([*cmd, "analyse", LONG, "--format", fmt], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before anything is printed (``| head``)
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0
    assert err == ""


def test_head_in_a_shell_pipeline_exits_quietly():
    r = subprocess.run(["bash", "-c", f"set -o pipefail; '{EXE}' analyse '{LONG}' | head -n 1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "" and r.stdout.startswith("Study analysis")


# -- §5 reproducible outputs ---------------------------------------------------------------
def test_analyse_out_is_byte_identical_for_the_same_input(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        r = run_here(capsys, "analyse", LONG, "--out", str(d), "--format", "json")
        assert r.returncode == 0, r.stderr
    assert snapshot(a) == snapshot(b)
    assert len(snapshot(a)) > 5


def test_solve_out_is_byte_identical_for_the_same_command(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        r = run_here(capsys, "solve", "--driver", "naughty", "--out", str(d))
        assert r.returncode == 0, r.stderr
        if d == a:
            time.sleep(2.1)  # past the 2 s resolution of zip timestamps
    assert snapshot(a) == snapshot(b)
    assert "seconds" not in (a / "summary.csv").read_text().splitlines()[0]
    with np.load(a / "naughty_penalty_r1.npz") as z:
        assert "timings" not in json.loads(str(z["metadata"]))


def test_saved_map_bytes_do_not_depend_on_the_clock(tmp_path, monkeypatch):
    # no run time in the metadata, and zip entries dated 1980-01-01 (ZipFile.open's default)
    m = am.solve("expert", penalty=False)
    m.save(tmp_path / "a.npz")
    monkeypatch.setattr(time, "time", lambda: 2_000_000_000.0)  # another day
    m.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = am.CostMap.load(tmp_path / "b.npz")
    np.testing.assert_array_equal(back.J, m.J)


def test_map_csv_is_exact_and_matches_pandas(tmp_path):
    import dataclasses

    m = am.solve("naughty", penalty=True)
    J = m.J.copy()
    J[3, :5] = np.nan  # as on excluded states
    m = dataclasses.replace(m, J=J)
    m.to_csv(tmp_path / "n.csv")
    text = (tmp_path / "n.csv").read_text()
    # oracle: pandas' own writer (shortest round-trip floats, NaN as an empty cell)
    assert text == m.to_frame().to_csv(index=False, lineterminator="\n")
    back = pd.read_csv(tmp_path / "n.csv")
    np.testing.assert_array_equal(back["J"].to_numpy(), m.J.ravel())  # NaN == NaN here
    assert back["J"].isna().sum() == 5


def test_solve_no_csv(tmp_path, capsys):
    r = run_here(capsys, "solve", "--driver", "expert", "--no-penalty", "--no-csv", "--out",
            str(tmp_path / "m"))
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "m")) == [".assistme-study-outputs.json",
                                                  "expert_nopenalty_r1.npz", "summary.csv"]
