"""Issue 18: output folders, inputs and labels that cannot be turned against the user.

One test per case of the issue: the command, its exit code, the single ``error:`` line, the
files on disk, and that a decoy folder outside the target is untouched (checked after every
test by the ``decoy`` fixture). The CLI runs in this process (``clirun.run_cli``) except
where a real process is the point (signals, a second program holding the folder).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from clirun import one_line, run_cli, tree
from hypothesis import given, settings
from hypothesis import strategies as st

import assistme_study as am
from assistme_study import _io
from assistme_study._io import MANIFEST, output_dir
from assistme_study.errors import DataError, OutputError, ParameterError

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
EXE = Path(sys.executable).with_name("assistme-study")
HEADER = "participant,condition,time_s,collisions\n"


@pytest.fixture
def decoy(tmp_path):
    """A folder of the user's beside every target (and behind every link the tests make);
    it must hold exactly the same bytes when the test ends."""
    d = tmp_path / "victim"
    d.mkdir()
    for name in ("keep.txt", "P001.csv", "P003.csv", "a.csv"):
        (d / name).write_text(f"the user's {name}\n")
    before = tree(d)
    yield d
    assert tree(d) == before


def trials_file(path: Path, labels=("NA", "RB", "ASC"), n: int = 5) -> Path:
    rows = "".join(f"{p},{c},{100 + 7 * p + 13 * j},{(p + j) % 2}\n"
                   for p in range(1, n + 1) for j, c in enumerate(labels))
    path.write_text(HEADER + rows)
    return path


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# -- links and forged manifests ---------------------------------------------------------------
def test_forged_manifest_through_a_linked_subfolder_removes_nothing_outside(tmp_path, decoy):
    t = tmp_path / "t"
    t.mkdir()
    (t / "lnk").symlink_to("../victim", target_is_directory=True)
    # the forged manifest (no checksums): refused, never believed
    (t / MANIFEST).write_text(json.dumps({"kind": "analyse", "files": ["lnk/keep.txt"]}))
    before = tree(t)
    msg = one_line(run_cli("analyse", LONG, "--out", t, "--format", "json"))
    assert msg.startswith(f"error: {t / MANIFEST}: ") and "cannot be told from other" in msg
    assert tree(t) == before
    # forged in the current format, even with the right checksum: the link is not followed
    (t / MANIFEST).write_text(json.dumps({
        "format": "assistme_study.outputs", "version": 2, "kind": "analyse",
        "files": {"lnk/keep.txt": sha((decoy / "keep.txt").read_bytes())}}))
    r = run_cli("analyse", LONG, "--out", t, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert (t / "lnk").is_symlink() and (t / "friedman.csv").is_file()
    assert set(json.loads((t / MANIFEST).read_text())["files"]) == {
        p.name for p in t.iterdir() if p.suffix == ".csv"}


def test_report_refuses_a_linked_tables_folder(tmp_path, decoy, small_figures):
    t = tmp_path / "t"
    t.mkdir()
    (t / "tables").symlink_to(decoy, target_is_directory=True)
    (t / "mine.txt").write_text("mine\n")
    before = tree(t)
    msg = one_line(run_cli("report", LONG, "--out", t, "-q"))
    assert msg.startswith(f"error: {t / 'tables'}: is a symbolic link; outputs are written "
                          f"only into real folders inside {t}")
    assert tree(t) == before
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name or p.suffix == ".lock"]


def test_simulate_refuses_a_logs_folder_replaced_by_a_link(tmp_path, decoy):
    t3 = tmp_path / "t3"
    sim = ["simulate", "--participants", "1", "--circuit", "corridor", "--out", t3]
    assert run_cli(*sim).returncode == 0
    assert sorted(p.name for p in (t3 / "logs").iterdir()) == ["P001.csv"]
    os.rename(t3 / "logs", tmp_path / "old_logs")
    (t3 / "logs").symlink_to(decoy, target_is_directory=True)
    before = tree(t3)
    msg = one_line(run_cli(*sim))
    assert msg.startswith(f"error: {t3 / 'logs'}: is a symbolic link")
    assert tree(t3) == before  # and the decoy's P001.csv / P003.csv: the fixture


def test_a_file_the_manifest_does_not_own_is_refused_not_overwritten(tmp_path, decoy):
    t = tmp_path / "t"
    t.mkdir()
    (t / "friedman.csv").write_text("the user's own table\n")
    msg = one_line(run_cli("analyse", LONG, "--out", t, "--format", "json"))
    assert msg == (f"error: {t / 'friedman.csv'}: exists and was not written here by "
                   f"assistme-study (its {MANIFEST} does not list it); move it away or choose "
                   f"another output folder")
    assert tree(t) == {"friedman.csv": b"the user's own table\n"}


def test_an_output_edited_by_the_user_is_neither_overwritten_nor_removed(tmp_path, decoy):
    t = tmp_path / "t"
    assert run_cli("analyse", LONG, "--out", t, "--format", "json").returncode == 0
    (t / "friedman.csv").write_text("my edits\n")
    before = tree(t)
    msg = one_line(run_cli("analyse", LONG, "--out", t, "--format", "json"))
    assert msg.startswith(f"error: {t / 'friedman.csv'}: changed since assistme-study wrote it")
    assert tree(t) == before
    # a stale output that was edited is not removed either (only dropped from the manifest)
    (t / "time_posthoc.csv").write_text("edited too\n")
    (t / "friedman.csv").unlink()
    r = run_cli("analyse", LONG, "--metric", "score", "--out", t, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert (t / "time_posthoc.csv").read_text() == "edited too\n"
    assert not (t / "collisions_posthoc.csv").exists()  # stale and unchanged: removed
    assert "time_posthoc.csv" not in json.loads((t / MANIFEST).read_text())["files"]


@pytest.mark.parametrize(("text", "why"), [
    ("garbage{", "not JSON"),
    (json.dumps({"format": "assistme_study.outputs", "version": 2, "files": {}}),
     "no 'kind'"),
    (json.dumps({"format": "assistme_study.outputs", "version": 2, "kind": "analyse",
                 "files": {"../victim/keep.txt": "0" * 64}}), "not a file inside the folder"),
    (json.dumps({"format": "assistme_study.outputs", "version": 2, "kind": "analyse",
                 "files": {"friedman.csv": "nope"}}), "no sha256"),
    (json.dumps([1, 2]), "not a JSON object"),
])
def test_a_manifest_that_cannot_be_believed_is_refused(tmp_path, decoy, text, why):
    t = tmp_path / "t"
    assert run_cli("analyse", LONG, "--out", t, "--format", "json").returncode == 0
    (t / MANIFEST).write_text(text)
    before = tree(t)
    msg = one_line(run_cli("analyse", LONG, "--metric", "score", "--out", t, "--format",
                           "json"))
    assert msg.startswith(f"error: {t / MANIFEST}: not a valid manifest (") and why in msg
    assert tree(t) == before  # the earlier run's tables neither orphaned nor removed


def test_a_manifest_of_many_entries_is_read_once(tmp_path, decoy):
    # 100,000 forged entries of files that are not there: nothing to remove, no set rebuilt
    # per entry (the old code took 46 s at 2 million); the user's file stays
    t = tmp_path / "t"
    t.mkdir()
    (t / "notes.txt").write_text("mine\n")
    files = {f"old/f{i:06d}.csv": "0" * 64 for i in range(100_000)}
    (t / MANIFEST).write_text(json.dumps({"format": "assistme_study.outputs", "version": 2,
                                          "kind": "analyse", "files": files}))
    r = run_cli("analyse", LONG, "--metric", "score", "--out", t, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert (t / "notes.txt").read_text() == "mine\n"
    assert set(json.loads((t / MANIFEST).read_text())["files"]) == {
        p.name for p in t.iterdir() if p.suffix == ".csv"}  # the forged entries are dropped


def test_the_manifest_place_taken_by_a_folder_is_refused_before_anything_moves(tmp_path,
                                                                              decoy):
    t = tmp_path / "t"
    assert run_cli("analyse", LONG, "--out", t, "--format", "json").returncode == 0
    (t / MANIFEST).unlink()
    (t / MANIFEST).mkdir()
    before = tree(t)
    msg = one_line(run_cli("analyse", LONG, "--out", t, "--format", "json"))
    assert msg.startswith(f"error: {t / MANIFEST}: is not a regular file")
    assert tree(t) == before


def test_a_full_disk_when_the_manifest_is_written_leaves_the_folder_as_it_was(
        tmp_path, decoy, monkeypatch):
    t = tmp_path / "t"
    assert run_cli("analyse", LONG, "--out", t, "--format", "json").returncode == 0
    before = tree(t)
    real = _io.fs._fs.write
    writes = []

    def full(name, data, dir_fd):
        if name.startswith(".t.lock"):  # the lock file, made under a temporary name
            return real(name, data, dir_fd)
        writes.append(name)
        if len(writes) == 2:  # the journal went in, the tables moved; now the manifest
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(name, data, dir_fd)

    monkeypatch.setattr(_io.fs._fs, "write", full)
    msg = one_line(run_cli("analyse", WIDE_PAPER(tmp_path), "--out", t, "--format", "json"))
    assert msg == f"error: cannot write {t / MANIFEST}: No space left on device"
    assert len(writes) == 3  # the rollback put the earlier manifest back
    assert tree(t) == before


def WIDE_PAPER(tmp_path: Path) -> str:  # noqa: N802 - a path, spelled like the constants
    """Other data than LONG: every table's bytes differ, so the commit moves every file."""
    return str(trials_file(tmp_path / "other.csv"))


def test_a_crash_in_the_middle_of_a_commit_is_rolled_back_by_the_next_run(tmp_path, decoy,
                                                                          monkeypatch):
    t = tmp_path / "t"
    assert run_cli("analyse", LONG, "--out", t, "--format", "json").returncode == 0
    before = tree(t)
    real = _io.fs._fs.rename
    calls = []

    class Killed(BaseException):
        pass

    def die(*args, **kwargs):  # the 5th rename: earlier tables moved aside, some new in
        calls.append(args)
        if len(calls) >= 5:
            raise Killed
        return real(*args, **kwargs)

    monkeypatch.setattr(_io.fs._fs, "rename", die)
    # a dead process does nothing
    monkeypatch.setattr(_io.journal, "_rollback", lambda *a, **k: None)
    def run():
        with output_dir(t, kind="analyse") as stage:
            for name in before:
                if name != MANIFEST:
                    (stage / name).write_text("new\n")

    with pytest.raises(Killed):
        run()
    monkeypatch.undo()
    assert json.loads((t / MANIFEST).read_text())["state"] == "committing"
    assert tree(t) != before  # half-moved, as a SIGKILL would leave it
    r = run_cli("analyse", LONG, "--metric", "score", "--out", t, "--format", "json")
    assert r.returncode == 0, r.stderr  # the next run first rolled the commit back
    assert not [n for n in os.listdir(t) if n.startswith(".assistme-study.")]
    after = tree(t)  # the earlier bytes came back, then this run replaced what it wrote
    assert after["score_descriptives.csv"] == before["score_descriptives.csv"]
    assert "time_posthoc.csv" not in after  # stale: removed after the rollback restored it


def test_rollback_restores_the_exact_earlier_bytes(tmp_path, decoy, monkeypatch):
    t = tmp_path / "t"
    with output_dir(t, kind="analyse") as stage:
        for n in ("a.csv", "b.csv", "c.csv"):
            (stage / n).write_text(f"old {n}\n")
    (t / "user.txt").write_text("mine\n")
    before = tree(t)
    real = _io.fs._fs.rename
    new = {"a.csv": b"new a.csv\n", "c.csv": b"new c.csv\n", "d.csv": b"new d.csv\n"}
    for k in range(1, 20):  # die at every rename of the commit in turn
        calls = []

        def die(*args, k=k, calls=calls, **kwargs):
            calls.append(args)
            if len(calls) >= k:
                raise KeyboardInterrupt  # then every later step is refused too
            return real(*args, **kwargs)

        monkeypatch.setattr(_io.fs._fs, "rename", die)
        monkeypatch.setattr(_io.journal, "_rollback", lambda *a, **k: None)
        try:
            with output_dir(t, kind="analyse") as stage:
                for n in new:
                    (stage / n).write_bytes(new[n])
            died = False
        except KeyboardInterrupt:
            died = True
        monkeypatch.undo()
        _io.tidy_output_dir(t)  # what the next run does first
        now = tree(t)
        if not died:  # k is past the last rename: the commit went through
            assert {n: now[n] for n in new} == new and "b.csv" not in now, k
            assert now["user.txt"] == b"mine\n" and k == len(calls) + 1
            break
        assert now == before, k  # every crash point before the commit point: as it was
    else:
        pytest.fail("the commit never went through")
    assert k == 9  # journal, 3 earlier files aside, 3 new in, the manifest: 8 renames


# -- one run per folder ---------------------------------------------------------------------
def test_a_second_run_into_a_folder_in_use_is_refused_naming_the_first(tmp_path, decoy):
    c = tmp_path / "c"
    with output_dir(c, kind="report") as stage:
        (stage / "report.md").write_text("# report\n")
        msg = one_line(run_cli("analyse", LONG, "--out", c, "--format", "json"))
        assert msg == (f"error: {c} is being written by another assistme-study run "
                       f"(pid {os.getpid()})")
    assert sorted(os.listdir(c)) == [MANIFEST, "report.md"]


def test_a_second_program_holding_the_folder_is_named_by_its_pid(tmp_path, decoy):
    # another process holds c (an assistme-study run in the middle of writing its outputs)
    c = tmp_path / "c"
    code = ("import sys; from assistme_study._io import output_dir\n"
            "with output_dir(sys.argv[1], kind='report') as s:\n"
            "    (s / 'report.md').write_text('# r\\n'); print('holding', flush=True)\n"
            "    sys.stdin.readline()\n")
    child = subprocess.Popen([sys.executable, "-c", code, str(c)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "holding\n"
        msg = one_line(run_cli("analyse", LONG, "--out", c, "--format", "json"))
        assert msg == (f"error: {c} is being written by another assistme-study run "
                       f"(pid {child.pid})")
        assert not c.exists()
    finally:
        child.communicate("\n", timeout=300)
    assert child.returncode == 0
    # the report is there, the refused analyse wrote nothing; analyse into it now: refused
    assert sorted(os.listdir(c)) == [MANIFEST, "report.md"]
    msg = one_line(run_cli("analyse", LONG, "--out", c, "--format", "json"))
    assert "holds the output of 'report'" in msg
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".lock"]


# -- inputs ---------------------------------------------------------------------------------
def _json_pool(path: Path) -> Path:
    import tomllib

    doc = tomllib.loads((ROOT / "assistme_study" / "sim" / "data" / "experienced.toml")
                        .read_text())
    path.write_text(json.dumps(doc))
    return path


def test_simulate_never_overwrites_its_pool_or_circuit_file(tmp_path, decoy):
    t5 = tmp_path / "t5"
    t5.mkdir()
    pool = _json_pool(t5 / "pool.json")
    before = tree(t5)
    msg = one_line(run_cli("simulate", "--participants", "1", "--circuit", "corridor",
                           "--pool", pool, "--out", t5))
    assert msg == (f"error: {pool}: an input of this run would be overwritten by writing to "
                   f"{t5}; choose another output folder")
    assert tree(t5) == before


def test_power_never_writes_into_its_cache_or_over_its_pool_file(tmp_path, decoy):
    out = tmp_path / "pw"
    small = ["--participants", "4", "--studies", "20", "--chunk-size", "20", "--metric",
             "score", "--test", "chi2"]
    r = run_cli("power", "--from", LONG, *small, "--cache", out, "--out", out)
    assert "an input folder of this run" in one_line(r)
    assert not (out / "power.csv").exists()
    t = tmp_path / "t"
    t.mkdir()
    pool = _json_pool(t / "power.json")  # a pool file with the name of an output
    before = tree(t)
    # -q: the refusal comes at commit, after the per-size progress lines of a piped run
    msg = one_line(run_cli("power", "--pool", pool, "--pool-size", "3", *small, "-q",
                           "--out", t))
    assert msg == (f"error: {pool}: an input of this run would be overwritten by writing to "
                   f"{t}; choose another output folder")
    assert tree(t) == before


# -- signals and leftovers ------------------------------------------------------------------
def _start_report(out: Path) -> subprocess.Popen:
    cmd = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "assistme_study"]
    return subprocess.Popen([*cmd, "report", LONG, "--out", str(out), "-q"],
                            stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_stage(proc, parent: Path, name: str, limit_s: float = 240):
    """The staging folder of the run, once it exists (None: the run ended first)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        found = [p for p in parent.iterdir() if p.name.startswith(f".{name}.tmp-")]
        if found:
            return found[0]
        if proc.poll() is not None:
            return None
        time.sleep(0.01)
    pytest.fail("no staging folder appeared")


@pytest.mark.parametrize(("sig", "code", "line"), [
    (signal.SIGTERM, 143, "error: terminated (SIGTERM)"),
    (signal.SIGHUP, 129, "error: hung up (SIGHUP)"),
])
def test_sigterm_and_sighup_remove_the_staging_like_ctrl_c(tmp_path, decoy, sig, code, line):
    out = tmp_path / "r"
    proc = _start_report(out)
    stage = _wait_for_stage(proc, tmp_path, "r")
    if stage is None:  # pragma: no cover - a very fast machine finished first
        proc.communicate(timeout=300)
        pytest.skip("the report finished before the signal")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert err.splitlines() == [line]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["victim"]  # no stage, no lock


def test_leftovers_of_a_killed_run_are_removed_by_the_next_run(tmp_path, decoy):
    out = tmp_path / "r"
    proc = _start_report(out)
    stage = _wait_for_stage(proc, tmp_path, "r")
    if stage is None:  # pragma: no cover
        proc.communicate(timeout=300)
        pytest.skip("the report finished before the signal")
    proc.kill()
    proc.communicate(timeout=300)
    assert stage.is_dir() and (tmp_path / ".r.lock").exists()  # what SIGKILL leaves
    r = run_cli("analyse", LONG, "--out", out, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r", "victim"]


def test_a_long_out_name_gets_short_temporary_names(tmp_path, decoy):
    out = tmp_path / ("x" * 245)
    r = run_cli("analyse", LONG, "--out", out, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert (out / "friedman.csv").is_file()
    r = run_cli("analyse", LONG, "--metric", "time", "--out", out, "--format", "json")
    assert r.returncode == 0, r.stderr  # in place, and through the lock beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, "victim"])


# -- labels are data ------------------------------------------------------------------------
def _rendered(md_text: str):
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark").enable("table").enable("strikethrough").parse(md_text)


def _links_and_images(tokens) -> list[str]:
    out = []
    for tok in tokens:
        for child in tok.children or []:
            if child.type in ("link_open", "image"):
                out.append(child.attrs.get("href") or child.attrs.get("src"))
    return out


def test_markdown_in_labels_is_shown_not_rendered(tmp_path, decoy, small_figures):
    labels = ["![t](http://host/t.png)", "[click](javascript:alert(1))", "*x* `y` # z"]
    src = trials_file(tmp_path / "odd.csv", labels)
    r = run_cli("report", src, "--out", tmp_path / "r", "-q")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "r" / "report.md").read_text()
    tokens = _rendered(md)
    targets = _links_and_images(tokens)
    assert targets and all(t.startswith("figures/") for t in targets), targets  # only ours
    text = "".join(c.content for tok in tokens for c in (tok.children or [])
                   if c.type == "text")
    for label in labels:
        assert label in text  # shown as written
    assert not [t for t in tokens if t.type.startswith("em_") or t.type == "code_inline"]


def test_text_tables_show_line_breaks_and_tabs(tmp_path, decoy):
    src = tmp_path / "nl.csv"
    pd.DataFrame([{"participant": p, "condition": c, "time_s": 100 + p + 9 * j,
                   "collisions": 0} for p in range(1, 5)
                  for j, c in enumerate(["two\nlines", "a\ttab"])]).to_csv(src, index=False)
    r = run_cli("analyse", src, "--metric", "time")
    assert r.returncode == 0, r.stderr
    assert "conditions two\\nlines, a\\ttab;" in r.stdout
    rows = [ln for ln in r.stdout.splitlines() if ln.startswith(("two", "a\\t"))]
    assert any(ln.startswith("two\\nlines ") for ln in rows), r.stdout
    assert not any(ln.strip() == "lines" or ln.startswith("lines") for ln in
                   r.stdout.splitlines())


def test_dollars_and_tabs_in_labels_are_drawn_literally(tmp_path, decoy, small_figures):
    # pytest turns any warning into an error: no mathtext parse error, no "Glyph missing"
    src = trials_file(tmp_path / "d.csv", ["$a$", "cost $5", "b\tc"])
    r = run_cli("report", src, "--out", tmp_path / "r", "--metric", "time", "-q")
    assert r.returncode == 0, r.stderr
    svg = (tmp_path / "r" / "figures" / "time_boxplot.svg").read_text()
    assert ">$a$<" in svg and ">cost $5<" in svg and ">b\\tc<" in svg  # text, not maths


def test_a_label_over_200_characters_is_refused_naming_file_line_column(tmp_path, decoy):
    src = trials_file(tmp_path / "long.csv", ["NA", "x" * 100_000])
    out = tmp_path / "r"
    msg = one_line(run_cli("report", src, "--out", out, "-q"))
    assert msg == (f"error: {src}:3: column 'condition': a label of 100,000 characters; "
                   f"labels are limited to 200 characters")
    assert not out.exists()
    wide = tmp_path / "wide.csv"
    wide.write_text(f"participant,NA,{'y' * 201}\n1,1 (0),2 (0)\n")
    with pytest.raises(DataError, match=r"wide\.csv:1: column 3: a condition name of 201 "
                                        r"characters; labels are limited to 200"):
        am.load_trials(wide)
    ok = trials_file(tmp_path / "ok.csv", ["NA", "z" * 200])
    assert am.load_trials(ok).conditions[1] == "z" * 200


# -- unfinished trials ----------------------------------------------------------------------
def _with_unfinished(tmp_path: Path) -> Path:
    rows = ["participant,condition,trial,time_s,collisions,completed"]
    for p in range(1, 7):
        for j, c in enumerate(("NA", "RB", "ASC")):
            done = not (p == 3 and c == "NA")
            t = 900 if not done else 100 + 5 * p + 11 * j + (p * j) % 4
            rows.append(f"{p},{c},1,{t},{425 if not done else j},{int(done)}")
    src = tmp_path / "trials.csv"
    src.write_text("\n".join(rows) + "\n")
    return src


def test_unfinished_trials_are_left_out_named_and_strict_refuses_them(tmp_path, decoy):
    from scipy import stats

    src = _with_unfinished(tmp_path)
    t = am.load_trials(src)
    assert t.unfinished == (f"{src}:8 (participant 3, condition NA, trial 1)",)
    assert t.trials["completed"].tolist().count(False) == 1
    with pytest.warns(am.IncompleteBlocksWarning) as caught:  # (its subclass too)
        res = am.analyse(t, metrics="time")
    assert [str(w.message)[:20] for w in caught
            if w.category is am.UnfinishedTrialsWarning] == ["1 unfinished trial(s"]
    assert res.dropped_participants == ("3",)
    assert any("left out of the analysis" in n for n in res.notes)
    # oracle: scipy's Friedman test on the five complete, finished blocks
    df = pd.read_csv(src, keep_default_na=False)
    df = df[df["participant"] != 3]
    wide = df.pivot(index="participant", columns="condition", values="time_s")
    ref = stats.friedmanchisquare(wide["NA"], wide["RB"], wide["ASC"])
    assert res["time"].friedman.statistic == pytest.approx(ref.statistic, rel=1e-12)
    r = run_cli("analyse", src, "--metric", "time", "--format", "json")
    assert r.returncode == 0
    assert [ln.split(":")[0] for ln in r.stderr.splitlines()] == ["warning", "warning"]
    msg = one_line(run_cli("analyse", src, "--strict"))
    assert msg.startswith(f"error: {src}:8 (participant 3, condition NA, trial 1): an "
                          f"unfinished trial (completed = 0")
    with pytest.raises(DataError, match="unfinished trial"):
        am.analyse(t, strict=True)


def test_a_retried_trial_keeps_the_block_complete(tmp_path, decoy):
    src = tmp_path / "retry.csv"
    src.write_text("participant,condition,trial,time_s,collisions,completed\n"
                   "1,NA,1,900,40,0\n1,NA,2,120,1,1\n1,RB,1,130,0,1\n"
                   "2,NA,1,121,0,1\n2,RB,1,131,0,1\n")
    t = am.load_trials(src)  # the unfinished attempt is no duplicate of the finished one
    assert t.wide("time_s").loc["1", "NA"] == 120 and len(t.unfinished) == 1


def test_log_files_say_unfinished_on_their_last_sample(tmp_path, decoy):
    src = tmp_path / "log.csv"
    lines = ["participant,condition,trial,t_s,contact,completed"]
    for p in ("1", "2"):
        for c in ("NA", "RB"):
            done = "0" if (p, c) == ("2", "RB") else "1"
            lines += [f"{p},{c},1,0.0,0,1", f"{p},{c},1,5.0,0,1", f"{p},{c},1,9.5,0,{done}"]
    src.write_text("\n".join(lines) + "\n")
    t = am.load_trials(src)
    assert t.unfinished == (f"{src}:11 (participant 2, condition RB, trial 1)",)
    assert len(t.data) == 3


def test_the_simulators_unfinished_trials_are_honoured_when_read_back(tmp_path, decoy):
    res = am.simulate_study(2, seed=1, circuit="corridor", max_time_s=25)
    res.write(tmp_path / "s")
    t = am.load_trials(tmp_path / "s" / "trials.csv")
    # oracle: the simulator's own record of which trials finished
    stopped = res.summary.loc[~res.summary["completed"], ["participant", "condition"]]
    got = {tuple(re.search(r"participant (\S+), condition (\w+)", u).groups())
           for u in t.unfinished}
    assert got == set(map(tuple, stopped.to_numpy().tolist())) and got
    assert len(t.data) == len(res.summary) - len(stopped)


def test_completed_must_be_a_flag(tmp_path, decoy):
    src = tmp_path / "bad.csv"
    src.write_text("participant,condition,time_s,collisions,completed\n1,NA,3,0,maybe\n")
    with pytest.raises(DataError, match=r"bad\.csv:2: column 'completed': expected 1 .* or 0"):
        am.load_trials(src)


# -- refused before allocating, ranges, circuits and pools ------------------------------------
@pytest.mark.parametrize(("args", "line"), [
    (["controller", "--evaluate", "1000000000"],
     "error: --evaluate must be a whole number in [0, 1000000], got 1000000000"),
    (["controller", "--seed", "-1", "--evaluate", "1"],
     "error: --seed must be a whole number >= 0, got -1"),
    (["controller", "--threshold", "inf"], "error: --threshold must be a finite number > 0 "
                                           "(s), got inf"),
    (["simulate", "--participants", "1000000000"],
     "error: --participants must be a whole number in [1, 100000], got 1000000000"),
    (["simulate", "--rate", "1e-9"], "error: --rate must be a number in [1, 1000] (Hz), got "
                                     "1e-9"),
    (["simulate", "--rate", "inf"], "error: --rate must be a number in [1, 1000] (Hz), got inf"),
    (["simulate", "--latency", "nan"], "error: --latency must be a number in [0, 10] (s), got "
                                       "nan"),
    (["solve", "--beta", "0"], "error: --beta must be a number in [1e-06, 1e+06], got 0"),
])
def test_numeric_options_name_their_real_range(tmp_path, decoy, args, line):
    out = tmp_path / "o"
    msg = one_line(run_cli(*args, "--out", out))
    assert msg.startswith(line + " (see 'assistme-study ")
    assert not out.exists()


def test_the_api_refuses_before_allocating(tmp_path, monkeypatch):
    from assistme_study import _limits

    with pytest.raises(ParameterError, match=r"participants must be in \[1, 100,000\]"):
        am.simulate_study(10**9)
    monkeypatch.setattr(_limits, "memory_available", lambda: 8 * 2**30)
    # oracle: 50,000 x 3 trials x 9,001 samples x 600 bytes (the documented estimate)
    need = 50_000 * 3 * 9001 * 600 + 150_000 * 40_000
    with pytest.raises(ParameterError, match=rf"need an estimated {need / 2**30:.3g} GiB of "
                                             r"memory .* more than the 8 GiB available"):
        am.simulate_study(50_000)
    with pytest.raises(ParameterError, match=r"rate_hz must be in \[1, 1000\] Hz"):
        am.simulate_study(2, rate_hz=0.5)
    with pytest.raises(ParameterError, match=r"evaluate must be in \[0, 1,000,000\]"):
        am.write_controller(tmp_path / "c", evaluate=10**9)
    with pytest.raises(ParameterError, match=r"beta must be a number in \[1e-06, 1e\+06\], got 0 "
                                             r"\(at 0 the penalised states cost nothing"):
        am.solve("expert", beta=0)
    assert not (tmp_path / "c").exists()


def _circuit(size="[4.0, 3.0]", pose="[1.0, 1.5, 0.0]", route="[[3.0, 1.5]]") -> str:
    return (f'name = "c"\n[arena]\nsize = {size}\n[start]\npose = {pose}\n[route]\n'
            f"outbound = {route}\ninbound = {route}\n")


@pytest.mark.parametrize(("text", "line", "key", "what"), [
    (_circuit("[1e-9, 1e-9]", "[0.0, 0.0, 0.0]", "[[0.0, 0.0]]"), 3, "arena.size",
     "the arena [1e-09, 1e-09] is smaller than the chair (1.05 m x 0.65 m)"),
    (_circuit(pose="[0.1, 1.5, 0.0]"), 5, "start.pose",
     "the chair (1.05 m x 0.65 m) at the start pose crosses a wall of the arena [4.0, 3.0]"),
    (_circuit(pose="[1.0, 1.5, 1e300]"), 5, "start.pose",
     "heading 1e+300 deg must be in [-360, 360]"),
])
def test_a_circuit_the_chair_does_not_fit_is_an_error_naming_the_key(tmp_path, decoy, text,
                                                                     line, key, what):
    src = tmp_path / "c.toml"
    src.write_text(text)
    msg = one_line(run_cli("simulate", "--participants", "1", "--circuit", src, "--out",
                           tmp_path / "o"))
    assert msg == f"error: {src}:{line}: key '{key}': {what}"
    assert not (tmp_path / "o").exists()


def test_a_start_overlapping_an_obstacle_and_a_tiny_arena_are_refused(tmp_path):
    from assistme_study.sim.circuit import check_fits, circuit_from_dict

    base = {"arena": {"size": [4.0, 3.0]}, "start": {"pose": [1.0, 1.5, 90.0]},
            "route": {"outbound": [[3.0, 1.5]], "inbound": [[1.0, 1.5]]}}
    # heading 90 deg: the chair's 0.75 m front reaches y = 2.25, into a box at y >= 2.0
    c = circuit_from_dict({**base, "obstacle": [{"name": "box", "rect": [0.8, 2.0, 1.2,
                                                                         2.5]}]})
    with pytest.raises(DataError, match=r"key 'start\.pose': .* overlaps obstacle 'box'"):
        check_fits(c, rear=0.3, front=0.75, half_width=0.325)
    c = circuit_from_dict({**base, "obstacle": [{"name": "box", "rect": [0.8, 2.3, 1.2,
                                                                         2.5]}]})
    check_fits(c, rear=0.3, front=0.75, half_width=0.325)  # 5 cm clear: fits
    tiny = circuit_from_dict({"arena": {"size": [1e-9, 1e-9]}, "start": {"pose": [0, 0, 0]},
                              "route": {"outbound": [[0, 0]], "inbound": [[0, 0]]}})
    with pytest.raises(DataError, match=r"key 'arena\.size': the arena \[1e-09, 1e-09\] is "
                                        r"smaller than the chair"):
        check_fits(tiny, rear=0.3, front=0.75, half_width=0.325)
    for name in ("study", "corridor"):  # the shipped circuits fit the default chair
        check_fits(am.load_circuit(name), rear=0.3, front=0.75, half_width=0.325)


POOL = (ROOT / "assistme_study" / "sim" / "data" / "experienced.toml").read_text()


@pytest.mark.parametrize(("name", "text", "what"), [
    ("weight.toml", POOL.replace("weight = 1.0", "weight = 1e308", 1),
     "key 'kind[0].weight': expected a number in (0, 1e+06] (weights are relative), got "
     "1e+308"),
    ("sigma.toml", re.sub(r"sigma = [0-9.]+", "sigma = 1e10", POOL, count=1),
     "lognormal needs median > 0 and sigma in [0, 10]"),
    ("deep.json", "[" * 100_000 + "]" * 100_000, "nested"),
    ("deep.toml", "x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nested"),
    ("deep2.json", json.dumps({"name": "p", "traits": {"v_pref": [[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]
                                                                  ]]]]]]]]}}),
     "nested more than 16 deep"),
])
def test_bad_pool_files_are_one_line(tmp_path, decoy, name, text, what):
    src = tmp_path / name
    src.write_text(text)
    for opt in ("--pool", "--circuit"):
        if opt == "--circuit" and "deep" not in name:
            continue
        msg = one_line(run_cli("simulate", "--participants", "1", opt, src, "--out",
                               tmp_path / "o"))
        assert msg.startswith(f"error: {src}") and what in msg, msg
    assert not (tmp_path / "o").exists()


def test_output_dir_refuses_a_run_that_writes_a_link_or_a_reserved_name(tmp_path):
    with pytest.raises(OutputError, match="reserved name"), output_dir(tmp_path / "o") as s:
        (s / MANIFEST).write_text("{}")
    with pytest.raises(OutputError, match="not a file or a folder"), \
            output_dir(tmp_path / "o") as s:
        (s / "x").symlink_to("/etc/passwd")
    assert sorted(os.listdir(tmp_path)) == []


_BLOCKS = {f"{name}_{end}" for name in ("paragraph", "bullet_list", "list_item", "blockquote",
                                         "table", "thead", "tbody", "tr", "th", "td")
           for end in ("open", "close")} | {"inline"}
_MARKUP = "![]()*_`#>-+=|\\<>&;~$.:1) \t\n\u2028aé"


@settings(max_examples=400, deadline=None, derandomize=True, database=None)
@given(st.text(alphabet=_MARKUP, max_size=24) | st.text(max_size=24))
def test_md_inline_renders_as_the_text_itself(text):
    """Property, with markdown-it (CommonMark + tables + strikethrough) as the oracle: in a
    paragraph, a list item, a quote and a table cell the escaped text renders as no markup
    (no link, image, emphasis, code, HTML, heading, list, rule ...) and reads exactly as the
    text (control characters shown as escapes, leading spaces dropped)."""
    from markdown_it import MarkdownIt

    from assistme_study.report.tables import md_inline, visible

    md = MarkdownIt("commonmark").enable("table").enable("strikethrough")
    escaped = md_inline(text)
    assert "\n" not in escaped and "\r" not in escaped
    want = visible(text).strip(" ")
    for ctx in ("{}", "- {}", "> {}", "| h |\n|---|\n| {} |"):
        tokens = md.parse(ctx.format(escaped))
        assert {t.type for t in tokens} <= _BLOCKS, (ctx, escaped, tokens)
        inline = [t for t in tokens if t.type == "inline"][1 if ctx[0] == "|" else 0:]
        kids = [c for t in inline for c in t.children or []]
        assert {c.type for c in kids} <= {"text", "text_special"}, (ctx, escaped, kids)
        shown = "".join(c.content for c in kids).strip(" ")
        if ctx[0] == "|":  # a table cell is trimmed of any white space, U+00A0 too
            shown, want = shown.strip(), want.strip()
        assert shown == want, (ctx, escaped)


def test_a_folder_swapped_for_a_link_after_the_check_is_still_not_followed(tmp_path, decoy,
                                                                           monkeypatch):
    # the race: the check sees a real folder, then someone puts a link there before it is
    # opened; the open itself (O_NOFOLLOW, relative to the parent's descriptor) refuses it
    t = tmp_path / "t"
    with output_dir(t, kind="report") as stage:
        (stage / "tables").mkdir()
        (stage / "tables" / "a.csv").write_text("old\n")
    real_lstat = _io.fs._lstat

    def swapped(name, dir_fd):
        st = real_lstat(name, dir_fd)
        if name == "tables" and not (t / "tables").is_symlink():
            os.rename(t / "tables", tmp_path / "moved")
            (t / "tables").symlink_to(decoy, target_is_directory=True)
        return st

    def run():
        with output_dir(t, kind="report") as stage:
            (stage / "tables").mkdir()
            (stage / "tables" / "a.csv").write_text("new\n")

    monkeypatch.setattr(_io.fs, "_lstat", swapped)
    with pytest.raises(OutputError, match=r"tables: is a symbolic link"):
        run()
    assert (tmp_path / "moved" / "a.csv").read_text() == "old\n"


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.lists(st.text(alphabet=_MARKUP + "^x", max_size=16), min_size=2, max_size=4))
def test_no_label_can_define_a_link_for_another(texts):
    """A label cannot plant a link reference definition (``[x]: url``, a footnote ``[^x]:``)
    that turns ``[x]`` in another label into a link: a document of several escaped items has
    no link or image."""
    from markdown_it import MarkdownIt

    from assistme_study.report.tables import md_inline

    doc = "\n".join(f"- {md_inline(t)}" for t in texts) + "\n\n" + md_inline(texts[0]) + "\n"
    tokens = MarkdownIt("commonmark").enable("table").parse(doc)
    kids = [c.type for t in tokens if t.type == "inline" for c in t.children or []]
    assert not [k for k in kids if k in ("link_open", "image")], doc
