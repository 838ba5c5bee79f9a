"""The all-or-nothing output folder (``_io.output_dir``) that every ``--out`` uses."""

import hashlib
import json
import os

import pytest

from assistme_study._io import MANIFEST, output_dir, write_csv
from assistme_study.errors import OutputError


def _names(folder):
    return sorted(p for p in os.listdir(folder))


def test_new_folder_gets_files_and_manifest(tmp_path):
    target = tmp_path / "a" / "b"
    with output_dir(target) as stage:
        (stage / "x.csv").write_text("1\n")
        (stage / "sub").mkdir()
        (stage / "sub" / "y.csv").write_text("2\n")
    assert _names(target) == sorted([MANIFEST, "sub", "x.csv"])
    doc = json.loads((target / MANIFEST).read_text())
    # each file with the SHA-256 of its bytes (hashlib, on the bytes written above)
    assert doc["files"] == {"sub/y.csv": hashlib.sha256(b"2\n").hexdigest(),
                            "x.csv": hashlib.sha256(b"1\n").hexdigest()}
    assert doc["kind"] == "output" and doc["version"] == 2
    assert _names(tmp_path / "a") == ["b"]  # no staging folder left beside it


def test_second_run_removes_only_its_own_stale_files(tmp_path):
    with output_dir(tmp_path) as stage:
        (stage / "old_posthoc.csv").write_text("old\n")
        (stage / "friedman.csv").write_text("old\n")
    (tmp_path / "notes.txt").write_text("the user's own file\n")
    with output_dir(tmp_path) as stage:
        (stage / "friedman.csv").write_text("new\n")
    assert (tmp_path / "friedman.csv").read_text() == "new\n"
    assert not (tmp_path / "old_posthoc.csv").exists()  # stale output of the earlier run
    assert (tmp_path / "notes.txt").read_text() == "the user's own file\n"


def test_failure_leaves_target_untouched_and_no_temporary_files(tmp_path):
    target = tmp_path / "out"
    with output_dir(target) as stage:
        (stage / "a.csv").write_text("first\n")
    before = {p: (target / p).read_bytes() for p in _names(target)}
    def run():
        with output_dir(target) as stage:
            (stage / "a.csv").write_text("second\n")
            raise RuntimeError("interrupted half-way")

    with pytest.raises(RuntimeError):
        run()
    assert {p: (target / p).read_bytes() for p in _names(target)} == before
    assert _names(tmp_path) == ["out"]


def test_failure_removes_folders_it_created(tmp_path):
    with pytest.raises(KeyboardInterrupt), output_dir(tmp_path / "new" / "deep"):
        raise KeyboardInterrupt
    assert _names(tmp_path) == []


def test_target_that_is_a_file_is_refused_before_work(tmp_path):
    f = tmp_path / "taken"
    f.write_text("x")
    with pytest.raises(OutputError, match="taken: exists and is not a folder"), output_dir(f):
        pytest.fail("the block must not run")


def test_folder_where_a_file_should_go_is_refused_before_any_rename(tmp_path):
    with output_dir(tmp_path) as stage:
        (stage / "a.csv").write_text("old\n")
    (tmp_path / "b.csv").mkdir()

    def run():
        with output_dir(tmp_path) as stage:
            (stage / "a.csv").write_text("new\n")
            (stage / "b.csv").write_text("new\n")

    with pytest.raises(OutputError, match=r"b\.csv: is a folder"):
        run()
    assert (tmp_path / "a.csv").read_text() == "old\n"


def test_oserror_names_the_real_target(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(OSError, match="out") as info, output_dir(target) as stage:
        open(stage / "missing" / "x.csv", "w")  # noqa: SIM115 - raises FileNotFoundError
    assert info.value.filename == os.path.join(str(target), "missing", "x.csv")


def test_write_csv_inside_stage(tmp_path):
    pd = pytest.importorskip("pandas")
    with output_dir(tmp_path / "o") as stage:
        write_csv(stage / "t.csv", pd.DataFrame({"a": [1, 2]}))
    assert (tmp_path / "o" / "t.csv").read_text() == "a\n1\n2\n"


def test_another_commands_folder_is_refused(tmp_path):
    with output_dir(tmp_path / "o", kind="simulate") as stage:
        (stage / "trials.csv").write_text("x\n")
    with pytest.raises(OutputError, match="holds the output of 'simulate'"), \
            output_dir(tmp_path / "o", kind="analyse"):
        pass
    assert (tmp_path / "o" / "trials.csv").read_text() == "x\n"


def test_an_input_that_would_be_removed_or_overwritten_is_refused(tmp_path):
    with output_dir(tmp_path / "o", kind="report") as stage:
        (stage / "report.md").write_text("old\n")
        (stage / "friedman.csv").write_text("old\n")
    src = tmp_path / "o" / "friedman.csv"  # an earlier output, now used as an input

    def run():
        with output_dir(tmp_path / "o", kind="report", inputs=[src]) as stage:
            (stage / "report.md").write_text("new\n")

    with pytest.raises(OutputError, match="would be removed"):
        run()
    assert src.read_text() == "old\n" and (tmp_path / "o" / "report.md").read_text() == "old\n"


def test_simulate_folder_survives_analyse_and_report_into_it(tmp_path):
    from clirun import run_cli

    out = tmp_path / "o"
    trials = out / "trials.csv"
    with output_dir(out, kind="simulate") as stage:  # what `simulate --out o` leaves
        (stage / "trials.csv").write_text("participant,condition,time_s,collisions\n1,NA,110,0\n"
                                          "1,RB,140,0\n2,NA,120,1\n2,RB,150,0\n")
    before = sorted(p.name for p in out.iterdir())
    for cmd in (["analyse", str(trials), "--out", str(out)],
                ["report", str(trials), "--out", str(out)]):
        r = run_cli(*cmd)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "holds the output of 'simulate'" in r.stderr
        assert sorted(p.name for p in out.iterdir()) == before
