"""A reviewer's findings on what the commands write and print, one test per behaviour.

1. ``solve --method value --beta 1e6``: value iteration stopped at max_iter and summary.csv
   held the iterate (J(0, 0) = 50 000 s; policy iteration: 4.5e6 s) as a cost map, exit 0.
2. The refusal of an oversized circuit or pool file advised splitting it into several files.
3. ``report --alpha 1e308``: an overflow RuntimeWarning (Tukey hinges of the box plot) and a
   Hodges-Lehmann estimate printed as a 309-digit number.
4. A newline in an output folder's name split the commands' "wrote ... to DIR" line.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from clirun import run_cli

import assistme_study as am
from assistme_study.errors import ConvergenceWarning, SolverError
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


