"""`assistme-study power` (in this process by `clirun.run_cli`, in a child process where
noted): JSON keys, --out files, bad input (one line, exit 2, nothing written), Dask missing or
unreachable."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from clirun import run_cli

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
SMALL = ["--participants", "4,6", "--studies", "40", "--chunk-size", "20"]


def run(*args, pre=None):
    if pre is None:
        return run_cli(*args)
    # main() in a child process after a set-up statement (e.g. hiding Dask)
    cmd = [sys.executable, "-c",
           f"{pre}; import sys; from assistme_study.cli import main; main(sys.argv[1:])"]
    env = {**os.environ, "PYTHONWARNINGS": "error::RuntimeWarning"}
    return subprocess.run([*cmd, *args], capture_output=True, text=True, env=env,
                          timeout=120)


def test_json_output_and_out_folder(tmp_path):
    out = tmp_path / "pw"
    r = run("power", "--from", LONG, *SMALL, "--metric", "collisions", "--test",
            "chi2,conover", "--pairs", "RB-ASC", "--format", "json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {"level", "alpha", "tests", "metrics", "rows", "min_n", "seed", "engine"} <= set(d)
    assert d["tests"] == ["chi2", "conover"] and d["metrics"] == ["collisions"]
    assert [(x["n"], x["test"], x["pair"]) for x in d["rows"]] == [
        (4, "chi2", None), (4, "conover", "RB-ASC"), (6, "chi2", None),
        (6, "conover", "RB-ASC")]
    assert sorted(p.name for p in out.iterdir()) == [
        ".assistme-study-outputs.json", "min_n.csv", "power.csv", "power.json"]
    assert json.loads((out / "power.json").read_text()) == d
    assert r.stderr == ""                                  # no progress bar into a pipe


def test_text_output_names_min_n():
    r = run("power", "--from", LONG, *SMALL, "--metric", "score", "--test", "exact")
    assert r.returncode == 0, r.stderr
    assert "Smallest n reaching the target power" in r.stdout
    assert "score exact:" in r.stdout


def test_null_reports_size():
    r = run("power", "--from", LONG, *SMALL, "--null", "--metric", "time", "--test", "chi2")
    assert r.returncode == 0, r.stderr
    assert "size (rejection rate under H0)" in r.stdout


@pytest.mark.parametrize(("args", "message"), [
    (["--participants", "1"], "participants must be whole numbers >= 2"),
    (["--participants", "4,x"], "participants must be comma-separated"),
    (["--studies", "0"], "studies must be a whole number >= 1"),
    (["--metric", "speed"], "metrics must be among"),
    (["--test", "anova"], "tests must be among"),
    (["--level", "1.5"], r"level must be in (0, 1)"),
    (["--alpha", "-2"], "alpha must be a finite number >= 0"),
    (["--pool", "impaired"], "give --from FILES or --pool, not both"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, message):
    out = tmp_path / "pw"
    r = run("power", "--from", LONG, "--studies", "10", *args, "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.stderr
    assert r.stdout == "" and not out.exists()


def test_too_few_complete_blocks(tmp_path):
    f = tmp_path / "one.csv"
    f.write_text("participant,condition,time_s,collisions\n1,NA,100,0\n1,RB,110,1\n"
                 "1,ASC,105,0\n2,NA,99,0\n")
    out = tmp_path / "pw"
    r = run("power", "--from", str(f), "--studies", "10", "--out", str(out))
    assert r.returncode == 2 and "need at least 2 complete blocks" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


def test_no_source():
    r = run("power", "--studies", "10")
    assert r.returncode == 2 and r.stderr.startswith("error: give --from FILES")


def test_workers_without_dask_is_one_error_line(tmp_path):
    out = tmp_path / "pw"
    r = run("power", "--from", LONG, "--studies", "10", "--workers", "2", "--out", str(out),
            pre="import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None")
    assert r.returncode == 2
    assert r.stderr.strip() == ("error: --workers/--scheduler need Dask, which is not "
                                "installed: pip install 'assistme_study[dask]'")
    assert not out.exists()


def test_unreachable_scheduler(tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "pw"
    # a child process: distributed logs through its own handlers on the process's stderr,
    # which an in-process run would not see
    r = run("power", "--from", LONG, *SMALL, "--scheduler", "tcp://127.0.0.1:9",
            "--timeout", "1", "--out", str(out), pre="pass")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in lines[0]
    assert not out.exists()


def test_pool_needs_the_simulator():
    import importlib.util

    if importlib.util.find_spec("assistme_study.sim") is not None:
        pytest.skip("the simulated pool is installed")
    r = run("power", "--pool", "impaired", "--studies", "10")
    assert r.returncode == 2 and "simulated participant pool" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_help_lists_power_and_stays_light():
    r = run("power", "--help")
    assert r.returncode == 0 and "--participants" in r.stdout and "--scheduler" in r.stdout
    code = ("import sys; from assistme_study.cli import main\n"
            "try:\n    main(['power', '--help'])\nexcept SystemExit:\n    pass\n"
            "print('numpy' in sys.modules, 'pandas' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.stdout.strip().splitlines()[-1] == "False False"


def test_progress_bar_on_a_terminal_only():
    import pty

    exe = Path(sys.executable).with_name("assistme-study")
    cmd = [str(exe), "power", "--from", LONG, *SMALL, "--metric", "time", "--test", "chi2"]
    master, slave = pty.openpty()
    try:
        r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=slave, timeout=120)
        os.close(slave)
        err = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            if not chunk:
                break
            err += chunk
    finally:
        os.close(master)
    assert r.returncode == 0
    assert b"chunks [" in err and b"4/4" in err


def test_from_several_files_with_aggregate():
    # data/ holds the same study twice (long and wide): as for analyse, name the aggregation
    files = [LONG, str(ROOT / "data" / "paper_trials_wide.csv")]
    dup = run("power", "--from", *files, *SMALL)
    assert dup.returncode == 2 and "--aggregate" in dup.stderr
    r = run("power", "--from", *files, "--aggregate", "mean", *SMALL, "--format", "json",
            "--metric", "time", "--test", "chi2")
    from assistme_study.power import power

    single = power(LONG, participants=[4, 6], studies=40, chunk_size=20, metrics="time",
                   tests="chi2")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rows"] == single.to_dict()["rows"]
