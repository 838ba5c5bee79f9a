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
MC = ["--method", "monte-carlo", "--max-studies", "40"]      # Monte Carlo, one round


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
    # no progress bar into a pipe: one line per size
    assert r.stderr.splitlines() == ["power: n = 4: exact for collisions (15 compositions)",
                                     "power: n = 6: exact for collisions (28 compositions)"]
    quiet = run("power", "--from", LONG, *SMALL, "--metric", "collisions", "-q")
    assert quiet.returncode == 0 and quiet.stderr == ""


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
    (["--participants", "1"], "participants must be whole numbers from 2 to 10,000"),
    (["--participants", "4,x"], "participants must be comma-separated"),
    (["--studies", "0"], "studies must be a whole number >= 1"),
    (["--metric", "speed"], "metrics must be among"),
    (["--test", "anova"], "tests must be among"),
    (["--level", "1.5"], r"level must be in (0, 1)"),
    (["--alpha", "-2"], "alpha must be a finite number >= 0"),
    (["--pool", "impaired"], "give one of --from FILES, --pool or --effect, not --from "
                             "FILES and --pool"),
    (["--effect", "kendall_w=0.3"], "not --from FILES and --effect"),
    # issue 18: refused before allocating or looping, with the estimate and the cap
    (["--participants", "10000000000"], "participants: 10,000,000,000 per study is above "
                                        "the cap of 10,000 (one chunk of 250 such studies "
                                        "would need at least 454.7 TiB of memory)"),
    (["--studies", "100000000000"], "studies: 100,000,000,000 studies per size is above the "
                                    "cap of 10,000,000 (the sweep would simulate about "
                                    "1e+13 participants)"),
    (["--max-studies", "100000000000"], "max_studies: 100,000,000,000 studies per size is "
                                        "above the cap of 10,000,000"),
    (["--max-studies", "5"], "max_studies must be >= studies (10), got 5"),
    (["--scheduler", "tcp://[::1"], "scheduler: 'tcp://[::1' is not a valid address "
                                    "(Invalid IPv6 URL); write tcp://HOST:PORT"),
    (["--scheduler", "file:///x"], "scheduler: file:// is not a protocol a Dask scheduler "
                                   "listens on (tcp, tls, inproc, ucx, ws, wss)"),
    (["--workers", "0"], "workers must be a whole number >= 1, got 0"),
    (["--chunk-size", "0"], "chunk_size must be a whole number >= 1, got 0"),
    (["--method", "exact", "--participants", "32", "--null"], "method: exact at n = 32"),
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
    r = run("power", "--from", LONG, *SMALL, *MC, "--scheduler", "tcp://127.0.0.1:9",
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
    cmd = [str(exe), "power", "--from", LONG, *SMALL, *MC, "--metric", "time", "--test",
           "chi2"]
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
    assert b"power: n = " not in err                      # the bar instead of the lines


def test_from_several_files_with_aggregate():
    # data/ holds the same study twice (long and wide): as for analyse, name the aggregation
    files = [LONG, str(ROOT / "data" / "paper_trials_wide.csv")]
    dup = run("power", "--from", *files, *SMALL)
    assert dup.returncode == 2 and "--aggregate" in dup.stderr
    r = run("power", "--from", *files, "--aggregate", "mean", *SMALL, "--format", "json",
            "--metric", "time", "--test", "chi2")
    from assistme_study.planning import power

    single = power(LONG, participants=[4, 6], studies=40, chunk_size=20, metrics="time",
                   tests="chi2")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rows"] == single.to_dict()["rows"]


@pytest.mark.parametrize("content", ['{"counts":[[99999,-5]]}', "[[1,2,3]]", '"abc"', "null",
                                     "[[1e30,2]]", "[[1.7,2.2]]"])
def test_corrupt_cache_chunk_is_recomputed_not_a_traceback(tmp_path, content):
    cache = tmp_path / "cache"
    args = ["power", "--from", LONG, *SMALL, *MC, "--metric", "collisions", "--test",
            "chi2", "--cache", str(cache), "--format", "json", "-q"]
    ref = run(*args)
    assert ref.returncode == 0, ref.stderr
    chunk = sorted(cache.glob("power-*.json"))[0]
    chunk.write_text(content)
    r = run(*args)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    got, want = json.loads(r.stdout), json.loads(ref.stdout)
    assert got["rows"] == want["rows"] and got["min_n"] == want["min_n"]
    assert got["notes"][-1] == (f"cache: 1 chunk in {cache} did not verify (edited, corrupt "
                                f"or of other parameters) and was recomputed")


def test_workers_above_the_cores_are_capped_not_a_hang(monkeypatch):
    # --workers 1000 used to start 1000 worker processes and hang: capped at the cores, with
    # a note (the engine is recorded, not started, here; test_power starts real clusters)
    pytest.importorskip("distributed")
    from assistme_study.planning import engines, options

    asked = []

    class Recorder(engines._Local):
        def __init__(self, *, workers, **_):
            asked.append(workers)
            self.label = f"dask LocalCluster ({workers} worker{'s' * (workers > 1)})"

    monkeypatch.setattr(options, "cores", lambda: 1)
    monkeypatch.setattr(engines, "_Dask", Recorder)
    r = run("power", "--from", LONG, "--participants", "4", "--studies", "20",
            "--chunk-size", "10", *MC, "--metric", "collisions", "--test", "chi2",
            "--workers", "1000", "--format", "json", "-q")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert asked == [1] and d["engine"] == "dask LocalCluster (1 worker)"
    assert d["notes"][0].startswith("workers: 1,000 asked for, capped at this machine's 1 "
                                    "cores")


def test_effect_answers_how_many_participants(tmp_path):
    r = run("power", "--effect", "kendall_w=0.3", "--conditions", "NA,RB,ASC",
            "--participants", "6,8", "--studies", "200", "--max-studies", "200", "--metric",
            "time", "--test", "chi2", "--format", "json", "-q")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["conditions"] == ["NA", "RB", "ASC"] and d["source_uncertainty"] == "none"
    assert d["effect"]["kendall_w"] == pytest.approx(0.3, abs=1e-9)
    assert {row["method"] for row in d["rows"]} == {"monte-carlo"}
    bad = run("power", "--effect", "kendall_w=2 k=3", "--out", str(tmp_path / "o"))
    assert bad.returncode == 2 and bad.stderr == ("error: effect: kendall_w must be in "
                                                  "(0, 1), got 2.0\n")
    assert not (tmp_path / "o").exists()


def test_readme_answers_the_w_question_with_what_the_program_prints():
    # README: "How many participants for 80% power at W = 0.3": its command and the answer
    # it quotes are what the program prints
    import re
    import shlex

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    line = next(x for x in readme.splitlines() if 'power --effect "kendall_w=0.3"' in x)
    args = shlex.split(line)[1:]
    # the README quotes a line of the wide layout: a width at which nothing wraps (the
    # default width comes from the terminal, which differs between a shell and xdist)
    r = run_cli(*args, env={"COLUMNS": "200"})
    assert r.returncode == 0, r.stderr
    flat = " ".join(readme.split())
    quoted = re.search(r"prints \(among the rows\) `([^`]+)`", flat).group(1)
    assert quoted in r.stdout
    quotes = re.findall(r"(\d\.\d{3})(?: \[[^\]]+\])? at (\d+)",
                        flat[flat.index(quoted):][:200])
    assert len(quotes) == 3                                  # power at 13, 14 and 15
    for value, n in quotes:
        row = next(x for x in r.stdout.splitlines() if re.match(rf"time\s+exact\s+{n}\b", x))
        assert f" {value} " in row


def test_the_min_n_heading_mentions_conover_only_when_conover_ran():
    base = ["power", "--from", LONG, "--participants", "4,6", "--metric", "collisions",
            "--source-uncertainty", "none", "-q"]
    without = run_cli(*base, "--test", "chi2,exact", env={"COLUMNS": "200"})
    assert without.returncode == 0, without.stderr
    assert "Smallest n reaching the target power:" in without.stdout
    assert "Conover" not in without.stdout
    with_c = run_cli(*base, "--test", "conover", env={"COLUMNS": "200"})
    assert with_c.returncode == 0, with_c.stderr
    assert ("Smallest n reaching the target power (Conover: degenerate studies counted as "
            "no rejection):") in with_c.stdout
