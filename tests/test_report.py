"""`make report`'s builder: every table and figure, and the plain statements it must make."""

from pathlib import Path

import pandas as pd
import pytest

from assistme_study.report import build_report

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    files = sorted(str(p) for p in DATA.glob("*.csv"))
    ctx = build_report(files, str(out))
    return out, ctx


def test_writes_tables_figures_and_documents(report):
    out, ctx = report
    for name in ("friedman", "score_descriptives", "score_normality", "score_posthoc",
                 "alpha_sensitivity", "paper_comparison", "solver_maps",
                 "solver_driver_ordering", "control_closed_loop", "control_boundary_fits"):
        assert (out / "tables" / f"{name}.csv").exists(), name
    for fig in ("scores_boxplot.png", "solver_cost_maps_3d.png", "solver_convergence.png",
                "solver_policies.png", "control_safety_areas.png",
                "control_threshold_plane.png", "control_boundary_fits.png",
                "control_joystick_scaling.png"):
        p = out / "figures" / fig
        assert p.read_bytes()[:4] == b"\x89PNG", fig
        assert p.stat().st_size < 500_000
    assert (out / "report.md").exists() and (out / "report.html").exists()
    assert not list(out.rglob(".tmp-*"))


def test_every_paper_number_is_reproduced(report):
    out, _ = report
    comp = pd.read_csv(out / "tables" / "paper_comparison.csv")
    assert comp["agrees"].all(), comp[~comp["agrees"]]


def test_report_states_what_the_data_do_not_support(report):
    out, _ = report
    md = (out / "report.md").read_text()
    assert "degenerate" in md
    assert "identical results" in md                   # wide and long give the same numbers
    assert "2/2^4 = 0.125" in md                        # exact paired-test floor with n = 4
    assert "does not follow from the model" in md       # driver ordering vs the paper
    assert "kappa_c" in md


def test_solver_maps_match_spec(report):
    out, _ = report
    maps = pd.read_csv(out / "tables" / "solver_maps.csv")
    assert maps["agrees_to_1e-3"].all()
    assert (maps["excluded_states"] == 0).all()


def test_closed_loop_asc_cuts_hits(report):
    out, _ = report
    loop = pd.read_csv(out / "tables" / "control_closed_loop.csv", keep_default_na=False,
                       na_values=[""])
    chair = loop[~loop["setting"].str.startswith("MDP")]
    rates = chair.pivot(index="driver", columns="controller", values="hit_rate_0.05")
    default = "ASC: map boundary, quadratic foot through A"  # the library default (issue 12)
    assert (rates[default] < rates["NA (no assistance)"]).all()


def test_report_is_deterministic(report, tmp_path):
    out, _ = report
    files = sorted(str(p) for p in DATA.glob("*.csv"))
    build_report(files, str(tmp_path))
    for name in ("report.md", "tables/control_closed_loop.csv", "tables/score_posthoc.csv",
                 "figures/scores_boxplot.png"):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name
