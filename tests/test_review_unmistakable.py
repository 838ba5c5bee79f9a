"""A reviewer's findings on what the commands write and print, one test per behaviour.

1. ``solve --method value --beta 1e6``: value iteration stopped at max_iter and summary.csv
   held the iterate (J(0, 0) = 50 000 s; policy iteration: 4.5e6 s) as a cost map, exit 0.
2. The refusal of an oversized circuit or pool file advised splitting it into several files.
3. ``report --alpha 1e308``: an overflow RuntimeWarning (Tukey hinges of the box plot) and a
   Hodges-Lehmann estimate printed as a 309-digit number.
4. A newline in an output folder's name split the commands' "wrote ... to DIR" line.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest
from clirun import run_cli

import assistme_study as am
from assistme_study import ingest
from assistme_study.errors import ConvergenceWarning, SolverError
from assistme_study.sim.circuit import SHIPPED_CIRCUITS
from assistme_study.sim.pool import SHIPPED_POOLS
from assistme_study.solver.costmap import UnconvergedMapsError

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")


def one_line(r, code: int = 2) -> str:
    assert r.returncode == code, (r.returncode, r.stdout[-500:], r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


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


