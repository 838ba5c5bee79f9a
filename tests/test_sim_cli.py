"""assistme-study simulate: files, determinism, errors; analyse reads what it writes."""

import json

from clirun import run_cli
from sim_fixtures import tiny_circuit


def _run(*args):
    return run_cli(*args)


def test_simulate_then_analyse_trials_and_logs(tmp_path):
    circ = tiny_circuit(tmp_path)
    out = tmp_path / "sim"
    r = _run("simulate", "--participants", "2", "--seed", "3", "--circuit", str(circ),
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # no progress bar when stderr is not a terminal
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert names == [".assistme-study-outputs.json", "contacts.csv", "logs/P001.csv",
                     "logs/P002.csv", "pool.json", "trials.csv"]
    header = (out / "trials.csv").read_text().splitlines()[0]
    assert header == "participant,condition,trial,order,time_s,collisions,completed"
    pool = json.loads((out / "pool.json").read_text())
    assert pool["seed"] == 3 and [p["participant"] for p in pool["participants"]] == [
        "P001", "P002"]
    a = _run("analyse", str(out / "trials.csv"), "--format", "json")
    b = _run("analyse", *map(str, sorted((out / "logs").glob("*.csv"))), "--format", "json",
             "--conditions", "NA,RB,ASC")  # the logs list trials in the order driven
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert set(ja["metrics"]) == {"score", "time", "collisions"}
    assert ja["metrics"] == jb["metrics"] and ja["participants"] == jb["participants"]


def test_bad_circuit_is_one_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[arena]\nsize = [1.0]\n', encoding="utf-8")
    out = tmp_path / "sim"
    r = _run("simulate", "--participants", "1", "--circuit", str(bad), "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1
    assert r.stderr.startswith("error: ") and "bad.toml:3: key 'arena.size'" in r.stderr
    assert not out.exists()
    r = _run("simulate", "--participants", "0", "--out", str(out))
    assert r.returncode == 2 and r.stderr.startswith("error: ")
    r = _run("simulate", "--pool", "nobody", "--out", str(out))
    assert r.returncode == 2 and "shipped pools: experienced, impaired" in r.stderr
    assert not out.exists()
