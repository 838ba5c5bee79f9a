"""`assistme-study`: exit codes, stdout, stderr, files written.

Most tests run the CLI in this process (`clirun.run_cli`); `installed` runs the program itself
for what only a child process shows (the entry point and the exit code it leaves).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from clirun import run_cli

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
WIDE = str(ROOT / "data" / "paper_trials_wide.csv")


def run(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def installed(*args, cwd=None):
    """The installed program in a child process (the entry point, the process's exit code),
    with a fixed hash seed: string hashing, hence set order, differs from this process's."""
    exe = Path(sys.executable).with_name("assistme-study")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "assistme_study"]
    env = {**os.environ, "PYTHONWARNINGS": "error::RuntimeWarning", "PYTHONHASHSEED": "12345"}
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=120)


def test_help_and_version():
    r = installed("--help")
    assert r.returncode == 0
    assert "analyse" in r.stdout and "solve" in r.stdout
    v = installed("--version")
    assert v.returncode == 0 and "0.1.0" in v.stdout


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "assistme_study", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "analyse" in r.stdout


def test_installed_program_gives_what_the_in_process_run_gives(tmp_path):
    # the child process's exit codes and streams are those the in-process runner reports,
    # on success, on a bad value and on a usage error (so the other tests may run in this
    # process)
    for args in (["analyse", LONG, "--format", "json"], ["analyse", LONG, "--alpha", "-1"],
                 ["solve", "--driver", "expert"]):
        child, here = installed(*args, cwd=tmp_path), run(*args, cwd=tmp_path)
        assert (child.returncode, child.stdout, child.stderr) == \
            (here.returncode, here.stdout, here.stderr), args
    assert child.returncode == 2 and child.stderr.startswith("error: ")


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("args", [
    ["controller", "--driver", "naughty", "--evaluate", "2"],
    ["simulate", "--participants", "1", "--seed", "3", "--circuit", "{circuit}"],
    ["solve", "--driver", "expert", "--no-penalty"],
    ["power", "--from", LONG, "--participants", "4", "--studies", "20", "--quiet"],
], ids=lambda a: a[0])
def test_outputs_are_the_same_bytes_in_another_process(tmp_path, args):
    # determinism across processes: a child with another hash seed (and its own exit-time
    # handlers) writes the same files, exit code and stderr as a run in this process
    from sim_fixtures import tiny_circuit

    args = [str(tiny_circuit(tmp_path)) if a == "{circuit}" else a for a in args]
    here = run(*args, "--out", tmp_path / "here")
    child = installed(*args, "--out", str(tmp_path / "child"))
    assert (child.returncode, child.stderr) == (here.returncode, here.stderr) == (0, ""), args
    a, b = _files(tmp_path / "here"), _files(tmp_path / "child")
    assert a.keys() == b.keys() and len(a) >= 2
    for name in a:
        assert a[name] == b[name], name


def test_long_and_wide_give_identical_json():
    a = run("analyse", LONG, "--format", "json")
    b = run("analyse", WIDE, "--format", "json")
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    assert a.stdout == b.stdout
    d = json.loads(a.stdout)
    assert d["alpha"] == 5.0
    assert d["conditions"] == ["NA", "RB", "ASC"]
    assert d["dropped_participants"] == []
    f = d["metrics"]["score"]["friedman"]
    assert f["statistic"] == pytest.approx(8.0) and round(f["pvalue"], 4) == 0.0183
    assert set(d["metrics"]["score"]["normality"][0]) >= {
        "condition", "W", "pvalue", "skewness", "skewness_se", "outliers", "normal"}
    assert set(d["metrics"]["score"]["posthoc"][0]) >= {
        "a", "b", "statistic", "df", "pvalue", "p_adj", "p_adjust"}
    assert d["metrics"]["collisions"]["friedman"]["kendall_w"] == pytest.approx(0.375)


def test_text_output_is_readable():
    r = run("analyse", LONG)
    assert r.returncode == 0, r.stderr
    assert "Friedman" in r.stdout and "Durbin-Conover" in r.stdout
    assert "degenerate" in r.stdout
    assert r.stderr == ""


def test_markdown_and_options():
    r = run("analyse", LONG, "--format", "markdown", "--alpha", "10", "--metric", "score",
            "--p-adjust", "holm")
    assert r.returncode == 0, r.stderr
    assert "| condition |" in r.stdout and "alpha = 10" in r.stdout


def test_out_writes_one_csv_per_table(tmp_path):
    out = tmp_path / "tables"
    r = run("analyse", LONG, "--out", str(out), "--format", "json")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    assert "friedman.csv" in names and "score_posthoc.csv" in names
    assert "alpha_sensitivity.csv" in names
    assert not [n for n in names if n.startswith(".tmp")]


BAD = [
    ("participant,condition,time_s,collisions\n1,NA,abc,0\n", "line 2", "column 'time_s'"),
    ("participant,condition,time_s,collisions\n1,NA,3,-1\n", "line 2", "column 'collisions'"),
    ("participant,condition,time_s,collisions\n1,NA,-3,0\n", "line 2",
     "expected a non-negative number of seconds, got '-3'"),
    ("participant,condition,time_s,collisions\n1,NA,3,0.5\n", "line 2",
     "expected a non-negative integer, got '0.5'"),
    ("participant,condition,time_s\n", "", "file is empty"),
    ("participant,condition,time_s\n1,NA,3\n", "line 1", "missing required column"),
    ("participant,NA,RB\n1,1 (0),2 [0]\n", "line 2", "malformed cell"),
    ("participant,condition,time_s,collisions\n1,NA,3,0\n1,NA,4,0\n", "line 3", "duplicate"),
    ("a,b\n1,2\n", "line 1", "unknown format"),
    ("", "", "file is empty"),
]


@pytest.mark.parametrize(("text", "line", "what"), BAD)
def test_bad_input_exit_code_2_one_line_nothing_written(tmp_path, text, line, what):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    out = tmp_path / "out"
    r = run("analyse", str(p), "--out", str(out))
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert lines[0].startswith("error: ") and "bad.csv" in lines[0] and what in lines[0]
    if line:
        assert f"bad.csv:{line.split()[1]}:" in lines[0]
    assert not out.exists()


def test_missing_file_exit_2(tmp_path):
    r = run("analyse", str(tmp_path / "nope.csv"))
    assert r.returncode == 2
    assert r.stderr.strip() == f"error: {tmp_path / 'nope.csv'}: no such file"


@pytest.mark.parametrize(("args", "what"), [
    (["--alpha", "-5"], "alpha must be a finite number >= 0, got -5"),
    (["--alpha", "abc"], "alpha must be a number"),
    (["--aggregate", "avg"], "aggregate"),
])
def test_bad_parameters_exit_2(args, what):
    r = run("analyse", LONG, *args)
    assert r.returncode == 2
    assert what in r.stderr and "Traceback" not in r.stderr


def test_incomplete_blocks_warn_and_strict_fails(tmp_path):
    p = tmp_path / "inc.csv"
    p.write_text("participant,NA,RB,ASC\n1,1 (0),2 (0),3 (0)\n2,1 (0),,3 (0)\n"
                 "3,3 (0),2 (0),1 (0)\n")
    r = run("analyse", str(p), "--format", "json")
    assert r.returncode == 0, r.stderr
    assert "warning: incomplete blocks" in r.stderr
    assert json.loads(r.stdout)["dropped_participants"] == ["2"]
    s = run("analyse", str(p), "--strict")
    assert s.returncode == 2 and "--strict" in s.stderr


def test_aggregate_option(tmp_path):
    p = tmp_path / "trials.csv"
    p.write_text("participant,condition,trial,time_s,collisions\n"
                 + "".join(f"{i},{c},{t},{100 + i + 10 * j + t},{t % 2}\n"
                           for i in range(3) for j, c in enumerate(["NA", "RB"])
                           for t in (1, 2)))
    assert run("analyse", str(p)).returncode == 2
    r = run("analyse", str(p), "--aggregate", "time=mean,collisions=sum", "--format", "json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["metrics"]["collisions"]["descriptives"][0]["mean"] == 1.0


def test_solve_writes_maps_and_summary(tmp_path):
    r = run("solve", "--driver", "expert", "--no-penalty", "--out", str(tmp_path / "maps"))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "maps").iterdir())
    assert "summary.csv" in names
    assert any(n.endswith(".npz") for n in names) and any(n.endswith(".csv") for n in names)
    assert "6.29" in r.stdout  # spec: mean J of the expert without penalty 6.291 s


@pytest.mark.parametrize(("args", "what"), [
    (["--refine", "0"], "--refine must be a whole number in [1, 100], got 0"),
    (["--beta", "-1"], "--beta must be a number in [1e-06, 1e+06], got -1"),
])
def test_solve_bad_parameters(tmp_path, args, what):
    r = run("solve", *args, "--out", str(tmp_path / "m"))
    assert r.returncode == 2
    assert what in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "m").exists()


def test_controller_writes_table_and_header(tmp_path):
    r = run("controller", "--driver", "naughty", "--threshold", "7", "--out",
            str(tmp_path / "ctl"))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "ctl").iterdir())
    # the all-or-nothing folder's manifest (issue 12: controller --out via _io.output_dir)
    assert names == [".assistme-study-outputs.json", "asc_boundary.h", "boundary.csv",
                     "controller.json"]
    assert "fit_N" in r.stdout


def test_controller_bad_threshold(tmp_path):
    r = run("controller", "--threshold", "-1", "--out", str(tmp_path / "ctl"))
    assert r.returncode == 2
    assert "threshold" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "ctl").exists()


def test_unwritable_out_is_one_error_line(tmp_path):
    r = run("analyse", LONG, "--out", "/dev/null/x")
    assert r.returncode == 2
    assert r.stderr.startswith("error: cannot write") and "Traceback" not in r.stderr


def test_empty_sensitivity_is_a_parameter_error():
    r = run("analyse", LONG, "--sensitivity", "")
    assert r.returncode == 2 and "--sensitivity" in r.stderr
