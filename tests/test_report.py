"""The report builder: sections, the comparison with the paper, the record of inputs,
all-or-nothing output and the same bytes for the same inputs."""

import json
import re
from pathlib import Path

import pandas as pd
import pytest

from assistme_study.errors import ParameterError
from assistme_study.report import build_report

DATA = Path(__file__).parents[1] / "data"
LONG = str(DATA / "paper_trials_long.csv")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from assistme_study import _plotstyle
    from assistme_study.report import control_section as cs

    out = tmp_path_factory.mktemp("reports") / "full"
    with pytest.MonkeyPatch.context() as mp:  # the sections' structure, at test sizes
        mp.setattr(_plotstyle, "PNG_DPI", 60)  # the 200 dpi default is tested in test_figures
        mp.setattr(cs, "N_EPISODES", 60)
        mp.setattr(cs, "N_SWEEP", 30)
        mp.setattr(cs, "REFINES", (1, 2))
        mp.setattr(cs, "SWEEP_TAUS", (5.0, 7.0, 10.0))  # out of range, the default, the far one
        mp.setattr(cs, "N_WORST", 2)
        mp.setattr(cs, "MARGINS", False)  # margins: tests/test_certify.py
        mp.setattr(cs, "PROFILES_SHOWN", ("paper",))  # the deployed one: test_certify.py
        from assistme_study.control import closedloop

        mp.setattr(closedloop, "REPRESS_EVERY", 10)  # fewer re-press schedules
        ctx = build_report([LONG], str(out), sections=("study", "maps", "controller"),
                           compare=("paper",))
    return out, ctx


def test_writes_tables_figures_and_documents(report):
    out, ctx = report
    for name in ("friedman", "score_descriptives", "score_normality", "score_posthoc",
                 "alpha_sensitivity", "paper_comparison", "solver_maps",
                 "solver_driver_ordering", "control_closed_loop", "control_boundary_fits"):
        assert (out / "tables" / f"{name}.csv").exists(), name
    for fig in ("score_boxplot", "solver_cost_maps_3d", "solver_convergence",
                "solver_policies", "control_safety_areas", "control_threshold_plane",
                "control_boundary_fits", "control_joystick_scaling"):
        png = out / "figures" / f"{fig}.png"
        assert png.read_bytes()[:4] == b"\x89PNG", fig
        assert png.stat().st_size < 2_000_000
        svg = out / "figures" / f"{fig}.svg"
        assert svg.read_bytes().lstrip().startswith(b"<?xml"), fig
        assert svg.stat().st_size < 2_000_000, fig  # meshes rasterised inside the SVG
    for doc in ("report.md", "report.html", "report.json"):
        assert (out / doc).exists()
    assert not list(out.parent.glob(".full.tmp-*"))
    assert all(Path(p).exists() for p in ctx.figures)


def test_every_paper_number_is_reproduced(report):
    out, _ = report
    comp = pd.read_csv(out / "tables" / "paper_comparison.csv")
    assert comp["agrees"].all(), comp[~comp["agrees"]]
    md = (out / "report.md").read_text()
    assert f"All {len(comp)} numbers the paper prints for its study are reproduced" in md


def test_report_states_what_the_data_do_not_support(report):
    out, _ = report
    md = (out / "report.md").read_text()
    assert "degenerate" in md
    assert "2/2^4 = 0.125" in md                        # exact paired-test floor with n = 4
    assert "does not follow from the model" in md       # driver ordering vs the paper
    assert "kappa_c" in md


def test_report_records_inputs_options_version_backend(report):
    import hashlib

    import assistme_study as am
    from assistme_study.solver._fast import describe

    out, _ = report
    rec = json.loads((out / "report.json").read_text())
    assert rec["version"] == am.__version__
    assert rec["solver_backend"] == describe("auto")
    assert rec["inputs"] == [{"file": "paper_trials_long.csv",
                              "sha256": hashlib.sha256(Path(LONG).read_bytes()).hexdigest()}]
    assert rec["options"]["alpha"] == 5.0 and rec["options"]["p_adjust"] == "none"
    assert rec["sections"] == ["study", "maps", "controller"] and rec["compare"] == ["paper"]
    md = (out / "report.md").read_text()
    assert f"assistme_study {am.__version__}; solver: {describe('auto')}" in md


def test_solver_maps_match_reference(report):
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


def test_controller_safety_sentences_come_from_certificates(report):
    out, _ = report
    md = (out / "report.md").read_text()
    certs = pd.read_csv(out / "tables" / "control_certificates.csv")
    tk = certs.set_index("controller").loc["ASC: toolkit default (certified, converged maps)"]
    assert bool(tk["certified"]) and tk["worst_contact_mps"] <= tk["contact_limit_mps"]
    assert "is certified: over those demands" in md
    # the profile after the label without a second parenthesis ('(certified) (paper ...')
    assert re.search(r"ASC: toolkit default \(certified, converged maps\), on the paper "
                     r"profile \(v_max [0-9.]+ m/s\), is certified: over those demands",
                     " ".join(md.split()))
    assert "every sequence of joystick demands" in md
    # the sampled worst case never exceeds the bound, for every controller
    assert (certs["sampled_worst_mps"] <= certs["worst_contact_mps"] + 1e-12).all()
    # sampled stochastic drivers are not presented as a safety claim
    assert "say nothing about faster demands" in md
    assert "paper variant's failure modes" in md


def test_certificate_sentences_only_certify_what_is_safe():
    from assistme_study.control import NA, certify
    from assistme_study.report.control_section import certificate_sentences

    c = certify(NA(), margins=False, price=False, name="NA")
    tab = pd.DataFrame([{"profile": "paper", "controller": "NA", "worst_contact_mps":
                         c.worst_contact, "certified": c.safe, "sampled_worst_mps": 0.5}])
    worst = pd.DataFrame({"driver": ["full stick"], "controller": ["NA"]})
    text = " ".join(certificate_sentences({("paper", "NA"): c}, tab, worst))
    assert "is certified" not in text and "Not certified" in text
    tab.loc[0, "sampled_worst_mps"] = 0.6  # above the bound: said, not hidden
    text = " ".join(certificate_sentences({("paper", "NA"): c}, tab, worst))
    assert "EXCEEDS the certified bound" in text and "no run exceeds" not in text


def test_default_is_the_study_alone_without_paper(tmp_path, small_figures):
    build_report([LONG], str(tmp_path / "r"))
    md = (tmp_path / "r" / "report.md").read_text()
    assert "## Study analysis" in md
    assert "Cost maps" not in md and "paper_comparison" not in md
    assert not (tmp_path / "r" / "tables" / "paper_comparison.csv").exists()
    assert not list((tmp_path / "r" / "tables").glob("solver_*"))


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_same_inputs_give_the_same_bytes(tmp_path, small_figures):
    a, b = tmp_path / "a", tmp_path / "b"
    build_report([LONG], str(a), metrics="score")
    build_report([LONG], str(b), metrics="score")
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    for name in fa:
        assert fa[name] == fb[name], name
    for name in ("report.md", "report.html", "report.json", "figures/score_boxplot.svg"):
        text = fa[name].decode()
        assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), name
    assert b"<dc:date>" not in fa["figures/score_boxplot.svg"]


def test_failure_part_way_leaves_the_target_as_it_was(tmp_path, monkeypatch, small_figures):
    from assistme_study.report import build

    out = tmp_path / "r"
    build_report([LONG], str(out), metrics="score")
    before = _files(out)

    def broken(ctx):
        ctx.table("half_written", pd.DataFrame({"a": [1]}))
        raise ParameterError("boom")

    monkeypatch.setitem(build.SECTIONS, "maps", ("build", "_broken_for_test"))
    monkeypatch.setattr(build, "_broken_for_test", broken, raising=False)
    with pytest.raises(ParameterError, match="boom"):
        build_report([LONG], str(out), sections=("study", "maps"), metrics="score")
    assert _files(out) == before
    assert not list(tmp_path.glob(".r.tmp-*"))


@pytest.mark.parametrize(("kw", "match"), [
    ({"sections": ("study", "nope")}, "unknown section 'nope'"),
    ({"compare": ("jamovi",)}, "compare must be one of paper"),
    ({"sections": ()}, "sections: none given"),
])
def test_bad_options_write_nothing(tmp_path, kw, match):
    with pytest.raises(ParameterError, match=match):
        build_report([LONG], str(tmp_path / "r"), **kw)
    assert not (tmp_path / "r").exists()


def test_absent_section_is_one_line_error(tmp_path, monkeypatch):
    from assistme_study.report import build

    monkeypatch.setitem(build.SECTIONS, "power", ("no_such_section_module", "power_section"))
    with pytest.raises(ParameterError, match="^section 'power' is not available$"):
        build_report([LONG], str(tmp_path / "r"), sections=("power",))


def _cells(line: str) -> list[str]:
    """The cells of a Markdown table row, splitting on unescaped ``|`` only."""
    return re.split(r"(?<!\\)\|", line.strip())[1:-1]


def test_labels_cannot_break_the_markdown(tmp_path, small_figures):
    # a '|' in a label must not add a column; '<...>' must not become raw HTML; a line break
    # inside a quoted label must not end the list item or the table row
    labels = ["A|B", "<img src=x>", "two\nlines"]
    rows = [{"participant": p, "condition": c, "time_s": 100 + 7 * p + 13 * j,
             "collisions": (p + j) % 2} for p in range(1, 6) for j, c in enumerate(labels)]
    src = tmp_path / "odd.csv"
    pd.DataFrame(rows).to_csv(src, index=False)
    build_report([str(src)], str(tmp_path / "r"), alphas=(0, 5, 10))  # mean_<label> columns
    md = (tmp_path / "r" / "report.md").read_text()
    assert "<img" not in md and "&lt;img src=x>" in md
    lines = md.splitlines()
    assert not any(line.strip() == "lines" or line.startswith("lines") for line in lines)
    n_tables = 0
    for i, line in enumerate(lines[:-1]):
        if re.fullmatch(r"\|(---\|)+", lines[i + 1]):  # a header row and its separator
            n_tables += 1
            width = lines[i + 1].count("---")
            assert len(_cells(line)) == width, line
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                assert len(_cells(row)) == width, row
    assert n_tables >= 5
    assert "A\\|B" in md
    htm = (tmp_path / "r" / "report.html").read_text()
    assert "<img src=x>" not in htm and "&lt;img src=x&gt;" in htm


def test_md_inline_keeps_comparisons_as_written():
    from assistme_study.report.tables import md_inline

    assert md_inline("p < 0.05 for alpha in [0, 17)") == "p < 0.05 for alpha in [0, 17)"
    assert md_inline("<b>x</b> and a<b") == "&lt;b>x&lt;/b> and a&lt;b"
    assert md_inline("alt [1]", brackets=True) == "alt \\[1\\]"
