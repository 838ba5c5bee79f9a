"""Findings of the adversarial review of main (``reports/review_attack.md``), one test per case.

Each CLI case checks the command, its exit code, the single ``error:`` line, the files on
disk, and that a decoy folder outside the target is untouched (the ``decoy`` fixture, as in
``test_hostile_outputs.py``). The finding's number is in each test's name or comment.
"""

from __future__ import annotations

import math
import os
import random
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from clirun import one_line, run_cli, tree

import assistme_study as am
from assistme_study.errors import ParameterError

ROOT = Path(__file__).parents[1]
LONG = str(ROOT / "data" / "paper_trials_long.csv")
HEADER = "participant,condition,time_s,collisions\n"


@pytest.fixture
def decoy(tmp_path):
    """A folder of the user's beside every target; it must hold exactly the same bytes when
    the test ends."""
    d = tmp_path / "victim"
    d.mkdir()
    for name in ("keep.txt", "P001.csv", "a.csv"):
        (d / name).write_text(f"the user's {name}\n")
    before = tree(d)
    yield d
    assert tree(d) == before


def big_study(path: Path, n: int, k: int = 3, seed: int = 0) -> Path:
    rnd = random.Random(seed)
    rows = [f"P{p},C{c},{rnd.randint(90, 200)},{rnd.randint(0, 2)}\n"
            for p in range(n) for c in range(k)]
    path.write_text(HEADER + "".join(rows))
    return path


# -- 1: exact floors at >= 1024 non-zero differences --------------------------------------------
@pytest.mark.parametrize("method", ["sign-flip", "wilcoxon-exact"])
def test_1_exact_pairwise_tests_at_1500_participants(tmp_path, decoy, method):
    src = big_study(tmp_path / "n1500.csv", 1500)
    r = run_cli("analyse", src, "--posthoc", method, "--metric", "time", "--format", "json",
                "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    import json

    rows = json.loads(r.stdout)["metrics"]["time"]["posthoc"]
    # oracle: scipy's Wilcoxon test (normal approximation at this n) on the same pairs
    from scipy import stats

    df = pd.read_csv(src)
    wide = df.pivot(index="participant", columns="condition", values="time_s")
    for row in rows:
        d = wide[row["a"]] - wide[row["b"]]
        assert (d != 0).sum() >= 1024  # the case that overflowed 2.0 ** n
        if method == "wilcoxon-exact":
            ref = stats.wilcoxon(wide[row["a"]], wide[row["b"]], method="approx").pvalue
            assert row["pvalue"] == pytest.approx(ref, abs=0.02)
        assert 0 <= row["pvalue"] <= 1


def test_1_report_statements_at_1500_participants():
    from assistme_study.report.statements import study_statements

    rnd = random.Random(3)
    frame = pd.DataFrame([{"participant": f"P{p}", "condition": c,
                           "time_s": rnd.randint(90, 200) + 8 * j, "collisions": rnd.randint(0, 2)}
                          for p in range(1500) for j, c in enumerate(("NA", "RB", "ASC"))])
    t = am.trials_from_frame(frame)
    for method in ("conover", "sign-flip", "wilcoxon-exact"):
        res = am.analyse(t, metrics="time", posthoc=method, effects=False, order=False)
        text = " ".join(map(str, study_statements(res)))
        assert "2/2^" not in text  # no floor at n = 1500: 2/2^1500 is below every level


# -- 8, 9: solver ranges ---------------------------------------------------------------------
@pytest.mark.parametrize("cmd", ["solve", "controller"])
def test_8_a_huge_refine_names_the_real_range(tmp_path, decoy, cmd):
    out = tmp_path / "o"
    msg = one_line(run_cli(cmd, "--refine", "99999999999999999999", "--out", out))
    assert msg == (f"error: --refine must be a whole number in [1, 100], got "
                   f"99999999999999999999 (see 'assistme-study {cmd} --help')")
    assert sorted(os.listdir(tmp_path)) == ["victim"]


def test_8_9_the_cli_ranges_are_the_librarys():
    from assistme_study.solver.grid import MAX_REFINE
    from assistme_study.solver.model import MAX_BETA, MIN_BETA

    assert (MAX_REFINE, MIN_BETA, MAX_BETA) == (100, 1e-6, 1e6)  # the CLI's literals
    with pytest.raises(ParameterError, match=r"refine must be a whole number in \[1, 100\], "
                                             r"got 101"):
        am.solve("expert", refine=101)
    with pytest.raises(ParameterError, match=r"refine must be a whole number in \[1, 100\]"):
        am.solve("expert", refine=10**20)


def _independent_evaluation(m, beta: float) -> np.ndarray:
    """J of the map's own policy, by one sparse direct solve of (I - P) J = g written here."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from assistme_study.solver import build_model, make_grid
    from assistme_study.solver.drivers import driver_model

    model = build_model(make_grid(), driver_model(m.driver.name), penalty=True, beta=beta)
    act = np.isfinite(m.J).ravel() & ~model.terminal_mask.ravel()
    u = np.nan_to_num(m.policy)  # the map's controls (m/s) -> indices of the grid's u
    pol = np.abs(u[..., None] - np.asarray(m.u)[None, None, :]).argmin(axis=-1)
    P = model.policy_matrix(pol).tocsr()[act][:, act]
    A = sp.identity(int(act.sum()), format="csc") - P.tocsc()
    J = np.full(model.n_states, np.nan)
    J[act] = spla.spsolve(A, model.cost.ravel()[act])
    J[model.terminal_mask.ravel()] = 0.0
    return J.reshape(model.shape)


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_9_beta_across_its_documented_range_solves_on_both_backends(backend):
    from assistme_study.solver import _fast

    if backend == "c" and _fast.backend("auto") != "c":  # pragma: no cover
        pytest.skip("compiled kernels not installed")
    for driver in ("expert", "naughty", "blind"):
        means = []
        for beta in (1e-6, 10.0, 2000.0, 1e4, 1e6):
            m = am.solve(driver, penalty=True, beta=beta, backend=backend)
            ref = _independent_evaluation(m, beta)
            ok = np.isfinite(m.J)
            assert np.isfinite(ref[ok]).all()
            assert np.max(np.abs(m.J[ok] - ref[ok])) <= 1e-9 * np.max(np.abs(ref[ok])), \
                (driver, beta)
            means.append(m.mean_J)
        # property: a larger penalty on the same states never lowers the cost to go
        assert means == sorted(means), (driver, means)


@pytest.mark.parametrize("beta", ["1e-7", "1e-11", "0", "2e6"])
def test_9_beta_outside_the_range_names_beta(tmp_path, decoy, beta):
    msg = one_line(run_cli("solve", "--beta", beta, "--out", tmp_path / "o"))
    assert msg == (f"error: --beta must be a number in [1e-06, 1e+06], got {beta} (see "
                   f"'assistme-study solve --help')")
    with pytest.raises(ParameterError, match=r"beta must be a number in \[1e-06, 1e\+06\]"):
        am.solve("expert", beta=float(beta))
    assert sorted(os.listdir(tmp_path)) == ["victim"]


def test_9_controller_at_the_top_of_its_beta_range(tmp_path, decoy):
    r = run_cli("controller", "--driver", "naughty", "--variant", "paper", "--beta", "1e6",
                "--out", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "c" / "controller.json").is_file()
    assert math.isfinite(float(r.stdout.rsplit("x_A = ", 1)[1].split(",")[0]))


# -- 5: a signal during the commit: the exit code tells whether DIR changed -------------------
def _snapshot(folder: Path) -> dict:
    return tree(folder)


def _term_on_rename(monkeypatch, when):
    """Send this process SIGTERM from inside the ``rename`` for which ``when(src, dst)`` is
    true (after it is done: ``when`` returns "after"; before it: "before")."""
    import signal
    import threading

    from assistme_study import _io

    real = _io._FileSystem.rename
    calls = []

    def rename(self, src, dst, src_dir_fd, dst_dir_fd):
        calls.append((src, dst))
        at = when(src, dst, calls)
        if at == "before":
            signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
        real(self, src, dst, src_dir_fd, dst_dir_fd)
        if at == "after":
            signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)

    monkeypatch.setattr(_io._FileSystem, "rename", rename)
    return calls


def test_5_sigterm_after_the_commit_point_reports_success(tmp_path, decoy, monkeypatch):
    from assistme_study._io import MANIFEST

    out = tmp_path / "o"
    ref = tmp_path / "ref"
    assert run_cli("analyse", LONG, "--metric", "time", "--out", out,
                   "--format", "json").returncode == 0
    assert run_cli("analyse", LONG, "--out", ref, "--format", "json").returncode == 0
    # the second manifest rename of an in-place commit is its commit point
    _term_on_rename(monkeypatch, lambda src, dst, calls: "after" if dst == MANIFEST and sum(
        d == MANIFEST for _, d in calls) == 2 else None)
    r = run_cli("analyse", LONG, "--out", out, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines() == [
        f"warning: terminated (SIGTERM) after {out} was written in full; it holds this "
        f"run's complete output (what was left to print was not)"]
    assert _snapshot(out) == _snapshot(ref)  # the new run, complete
    assert sorted(os.listdir(tmp_path)) == ["o", "ref", "victim"]  # no stage, no lock


def test_5_sigterm_before_the_commit_point_rolls_back(tmp_path, decoy, monkeypatch):
    out = tmp_path / "o"
    assert run_cli("analyse", LONG, "--metric", "time", "--out", out,
                   "--format", "json").returncode == 0
    before = _snapshot(out)
    # held while the files move in; the commit is rolled back before its commit point
    _term_on_rename(monkeypatch, lambda src, dst, calls: "after" if src == "friedman.csv"
                    and len(calls) > 3 else None)
    r = run_cli("analyse", LONG, "--out", out, "--format", "json")
    assert r.returncode == 143, r.stderr
    assert r.stderr.splitlines() == ["error: terminated (SIGTERM)"]
    assert _snapshot(out) == before  # exactly the earlier run
    assert sorted(os.listdir(tmp_path)) == ["o", "victim"]


@pytest.mark.parametrize("at", ["before", "after"])
def test_5_sigterm_at_the_rename_that_creates_dir(tmp_path, decoy, monkeypatch, at):
    out = tmp_path / "o"
    ref = tmp_path / "ref"
    assert run_cli("analyse", LONG, "--out", ref, "--format", "json").returncode == 0
    # the signal comes inside the commit's one rename, held until it is done: DIR exists
    _term_on_rename(monkeypatch, lambda src, dst, calls: at if dst == "o" else None)
    r = run_cli("analyse", LONG, "--out", out, "--format", "json")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines()[0].startswith(f"warning: terminated (SIGTERM) after {out} ")
    assert _snapshot(out) == _snapshot(ref)
    assert sorted(os.listdir(tmp_path)) == ["o", "ref", "victim"]


def test_5_sigterm_before_the_commit_of_a_new_dir_leaves_nothing(tmp_path, decoy, monkeypatch):
    import signal
    import threading

    from assistme_study import _io

    real = _io._FileSystem.write

    def write(self, name, data, dir_fd):  # the manifest into the staging folder: not held
        real(self, name, data, dir_fd)
        if name == _io.MANIFEST:
            signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)

    monkeypatch.setattr(_io._FileSystem, "write", write)
    r = run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json")
    assert (r.returncode, r.stderr) == (143, "error: terminated (SIGTERM)\n")
    assert sorted(os.listdir(tmp_path)) == ["victim"]


def test_5_sigterm_while_printing_after_the_commit(tmp_path, decoy, monkeypatch):
    import signal
    import threading

    from assistme_study.cli import study  # analyse prints its text through study._print_text

    def term(*args, **kwargs):
        signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)

    monkeypatch.setattr(study, "_print_text", term)
    r = run_cli("analyse", LONG, "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith(f"warning: terminated (SIGTERM) after {tmp_path / 'o'} was "
                               f"written in full")
    assert (tmp_path / "o" / "friedman.csv").is_file()
    # without an output folder the same signal is an interrupted run
    r = run_cli("analyse", LONG)
    assert (r.returncode, r.stderr) == (143, "error: terminated (SIGTERM)\n")


# -- 6: the lock file never writes a file that is not a lock of ours -------------------------
@pytest.mark.parametrize("content", [b"my notes on the study\n", b"", b"assistme-study lock: "
                                     b"pid 12\nand more\n"])
def test_6_a_file_of_the_users_named_like_the_lock_is_refused_untouched(tmp_path, decoy,
                                                                        content):
    lock = tmp_path / ".o.lock"
    lock.write_bytes(content)
    msg = one_line(run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json"))
    assert msg == (f"error: {lock}: exists and is not a lock file of assistme-study (which "
                   f"keeps its lock there); move it away or choose another output folder")
    assert lock.read_bytes() == content
    assert sorted(os.listdir(tmp_path)) == [".o.lock", "victim"]


def test_6_a_hard_link_named_like_the_lock_is_never_written_through(tmp_path, decoy):
    thesis = decoy / "keep.txt"
    before = thesis.read_bytes()
    os.link(thesis, tmp_path / ".o.lock")
    # even with a lock's text: a second link means it is not a lock file of ours
    thesis2 = tmp_path / "thesis2.txt"
    thesis2.write_bytes(b"assistme-study lock: pid 1\n")
    os.link(thesis2, tmp_path / ".p.lock")
    for name in ("o", "p"):
        msg = one_line(run_cli("analyse", LONG, "--out", tmp_path / name, "--format", "json"))
        assert "exists and is not a lock file of assistme-study" in msg
    assert thesis.read_bytes() == before
    assert thesis2.read_bytes() == b"assistme-study lock: pid 1\n"
    assert sorted(os.listdir(tmp_path)) == [".o.lock", ".p.lock", "thesis2.txt", "victim"]


def test_6_a_stale_lock_of_a_killed_run_is_taken_over(tmp_path, decoy):
    (tmp_path / ".o.lock").write_bytes(b"assistme-study lock: pid 99999\n")  # nobody holds it
    r = run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["o", "victim"]


def test_6_a_held_lock_names_its_holder(tmp_path, decoy):
    import fcntl

    (tmp_path / ".o.lock").write_bytes(b"assistme-study lock: pid 4242\n")
    with open(tmp_path / ".o.lock", "rb") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        msg = one_line(run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json"))
    assert msg == f"error: {tmp_path / 'o'} is being written by another assistme-study run " \
                  f"(pid 4242)"
    assert (tmp_path / ".o.lock").read_bytes() == b"assistme-study lock: pid 4242\n"


# -- 15: a full disk or a read-only target: nothing left, the real target named --------------
def test_15_a_full_disk_at_the_lock_leaves_nothing(tmp_path, decoy, monkeypatch):
    from assistme_study import _io

    real = _io._FileSystem.write

    def full(self, name, data, dir_fd):
        real(self, name, b"", dir_fd)  # the file is made, its bytes do not fit
        raise OSError(28, "No space left on device")

    def pwrite(fd, data, offset):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_io._FileSystem, "write", full)
    monkeypatch.setattr(os, "pwrite", pwrite)  # (how an earlier version wrote the pid)
    out = tmp_path / "m" / "a"
    msg = one_line(run_cli("analyse", LONG, "--out", out, "--format", "json"))
    assert msg == f"error: cannot write {out}: No space left on device"
    assert sorted(os.listdir(tmp_path)) == ["victim"]  # no m/, no m/.a.lock


def test_15_a_read_only_target_is_named_not_the_staging_folder(tmp_path, decoy, monkeypatch):
    from assistme_study import _io

    out = tmp_path / "o"
    assert run_cli("analyse", LONG, "--out", out, "--format", "json").returncode == 0
    before = tree(out)

    def mkdir(self, name, dir_fd, mode=0o777):
        raise OSError(30, "Read-only file system", name)

    monkeypatch.setattr(_io._FileSystem, "mkdir", mkdir)
    msg = one_line(run_cli("analyse", LONG, "--out", out, "--format", "json"))
    assert msg == f"error: cannot write {out}: Read-only file system"
    assert tree(out) == before
    assert sorted(os.listdir(tmp_path)) == ["o", "victim"]


# -- 7: only a staging folder of ours is removed as a leftover --------------------------------
def test_7_a_folder_named_like_a_leftover_stage_is_kept(tmp_path, decoy):
    mine = tmp_path / ".o2.tmp-abcdefgh"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious\n")
    r = run_cli("analyse", LONG, "--out", tmp_path / "o2", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert (mine / "notes.txt").read_text() == "precious\n"
    assert sorted(os.listdir(tmp_path)) == [".o2.tmp-abcdefgh", "o2", "victim"]


def test_7_an_output_written_under_a_stage_like_name_is_kept(tmp_path, decoy):
    other = tmp_path / ".o.tmp-abcdefgh"
    assert run_cli("analyse", LONG, "--out", other, "--format", "json").returncode == 0
    before = tree(other)
    assert "friedman.csv" in before and ".assistme-study.stage" not in before  # no mark left
    r = run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert tree(other) == before


def test_7_a_killed_runs_marked_stage_and_an_empty_one_are_removed(tmp_path, decoy):
    from assistme_study import _io

    stage = tmp_path / ".o.tmp-killed00"
    stage.mkdir()
    (stage / ".assistme-study.stage").write_bytes(_io._STAGE_TEXT)
    (stage / "friedman.csv").write_text("half\n")
    (tmp_path / ".o.tmp-empty000").mkdir()
    r = run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["o", "victim"]


# -- 4: input files have a size limit, checked before reading -------------------------------
@pytest.mark.parametrize(("args", "where"), [
    (["analyse", "/dev/zero"], "/dev/zero: is a device, not a data file"),
    (["simulate", "--circuit", "/dev/zero", "--participants", "2"],
     "/dev/zero: is a device, not a data file"),
    (["simulate", "--pool", "/dev/zero", "--participants", "2"],
     "/dev/zero: is a device, not a data file"),
])
def test_4_a_device_is_refused_before_reading(tmp_path, decoy, args, where):
    msg = one_line(run_cli(*args, "--out", tmp_path / "o") if args[0] == "simulate"
                   else run_cli(*args))
    assert msg == f"error: {where}"
    assert sorted(os.listdir(tmp_path)) == ["victim"]


def test_4_a_file_over_the_limit_is_refused_by_its_size(tmp_path, decoy):
    from assistme_study import ingest
    from assistme_study.sim import circuit

    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:  # sparse: 513 MiB on paper, nothing on disk
        fh.write(HEADER.encode())
        fh.truncate(ingest.MAX_FILE_BYTES + 2**20)
    msg = one_line(run_cli("analyse", big))
    assert msg == (f"error: {big}: 513 MiB, more than the 512 MiB a trial file may have; "
                   f"split it into several files")
    toml = tmp_path / "c.toml"
    toml.write_bytes(b"name = 'x'\n" + b"#" * circuit.MAX_DOC_BYTES)
    msg = one_line(run_cli("simulate", "--circuit", toml, "--out", tmp_path / "o"))
    assert msg == (f"error: {toml}: 1,048,587 bytes, more than the 1,048,576 bytes a circuit "
                   f"file may have; a circuit is one file and a few KB hold one (the shipped "
                   f"circuits are under 8 KB): is this the right file?")
    assert sorted(os.listdir(tmp_path)) == ["big.csv", "c.toml", "victim"]


def test_4_a_stream_is_cut_at_the_limit(tmp_path):
    import contextlib
    import threading

    from assistme_study._io import read_input
    from assistme_study.errors import DataError

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)

    def feed():
        with contextlib.suppress(BrokenPipeError), open(fifo, "wb") as fh:
            for _ in range(64):
                fh.write(b"x" * 4096)

    t = threading.Thread(target=feed)
    t.start()
    with pytest.raises(DataError, match=r"fifo: more than the 65,536 bytes a trial file may "
                                        r"have \(a device or a stream without an end\?\)"):
        read_input(fifo, 64 * 1024, "trial file")
    t.join(timeout=60)


def test_4_a_row_cap(tmp_path, monkeypatch):
    from assistme_study import ingest

    monkeypatch.setattr(ingest, "MAX_ROWS", 12)
    src = big_study(tmp_path / "s.csv", 4)  # 12 rows: at the cap
    assert len(am.load_trials(src).data) == 12
    src = big_study(tmp_path / "s.csv", 5)  # 15 rows
    with pytest.raises(am.DataError, match=r"s\.csv:14: more than 12 data rows, the most a "
                                           r"trial file may have; split it"):
        am.load_trials(src)


# -- 10: report.html shows labels as report.md does -----------------------------------------
def test_10_html_shows_control_and_bidi_characters_in_labels(tmp_path, decoy):
    import html as html_mod
    import re

    labels = ["N\u202eA", "R\nB", "A\tSC"]  # a right-to-left override, a newline, a tab
    rnd = random.Random(5)
    rows = [{"participant": f"P{p}", "condition": c, "time_s": 100 + 9 * j + rnd.random(),
             "collisions": rnd.randint(0, 2)} for p in range(8) for j, c in enumerate(labels)]
    src = tmp_path / "h.csv"
    pd.DataFrame(rows).to_csv(src, index=False)
    r = run_cli("report", src, "--out", tmp_path / "r", "-q")
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "r" / "report.html").read_text()
    body = re.sub(r'src="data:[^"]*"', "", page)
    assert "\u202e" not in body  # nowhere raw, not even in the figures' alt text
    text = html_mod.unescape(re.sub(r"<[^>]+>", "|", body))
    from assistme_study.report.tables import md_inline

    md = (tmp_path / "r" / "report.md").read_text()
    for label, shown in zip(labels, ("N\\u202eA", "R\\nB", "A\\tSC"), strict=True):
        assert shown in text  # as visible() writes them
        assert md_inline(label) in md  # and as report.md shows them (Markdown-escaped)
    for raw in labels[1:]:
        assert raw not in text


# -- 14, 16: the standard output failing is named as such, never blamed on DIR ---------------
EXE = Path(sys.executable).with_name("assistme-study")


def _program(*args, shell_redirect: str, cwd: Path):
    import shlex
    import subprocess

    cmd = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "assistme_study"]
    line = " ".join(shlex.quote(str(a)) for a in [*cmd, *args]) + " " + shell_redirect
    return subprocess.run(["bash", "-c", line], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_14_a_full_stdout_is_not_blamed_on_the_folder(tmp_path, decoy):
    ref = tmp_path / "ref"
    assert run_cli("analyse", LONG, "--out", ref).returncode == 0
    r = _program("analyse", LONG, "--out", tmp_path / "of", shell_redirect="> /dev/full",
                 cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert r.stderr.splitlines() == [f"error: cannot write the standard output: No space left "
                                     f"on device; {tmp_path / 'of'} was written in full"]
    assert tree(tmp_path / "of") == tree(ref)  # complete, as the line says
    r = _program("analyse", LONG, "--format", "json", shell_redirect="> /dev/full",
                 cwd=tmp_path)
    assert (r.returncode, r.stderr) == (1, "error: cannot write the standard output: No space "
                                           "left on device\n")


def test_16_a_closed_stdout_is_one_error_line(tmp_path, decoy):
    r = _program("analyse", LONG, shell_redirect=">&-", cwd=tmp_path)
    assert (r.returncode, r.stderr) == (1, "error: cannot write the standard output: Bad file "
                                           "descriptor (it was closed)\n")
    r = _program("analyse", LONG, "--out", tmp_path / "o", shell_redirect=">&-", cwd=tmp_path)
    assert r.returncode == 1
    assert r.stderr.endswith(f"; {tmp_path / 'o'} was written in full\n")
    assert (tmp_path / "o" / "friedman.csv").is_file()
    # a closed stderr: the run goes on (its errors cannot be shown; the exit code says)
    r = _program("analyse", LONG, "--format", "json", shell_redirect="2>&-", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("{")
    r = _program("analyse", "missing.csv", shell_redirect="2>&-", cwd=tmp_path)
    assert r.returncode == 2


# -- 17: a newline in a file name or an option's value does not split the error line ---------
@pytest.mark.parametrize(("args", "line"), [
    (["analyse", "bad\nname.csv"], "error: bad\\nname.csv: no such file"),
    (["analyse", LONG, "--format", "x\ny"], "error: Invalid value for '--format': 'x\\ny' is "
                                            "not one of 'text', 'markdown', 'json'. (see "
                                            "'assistme-study analyse --help')"),
    (["analyse", LONG, "--metric", "ti\tme"], None),
])
def test_17_error_lines_show_control_characters(tmp_path, args, line):
    msg = one_line(run_cli(*args, cwd=tmp_path))
    if line is not None:
        assert msg == line
    assert "\t" not in msg and ("\\t" in msg or "\\n" in msg)


def test_17_an_output_folder_with_a_newline_in_its_name(tmp_path, decoy, monkeypatch):
    from assistme_study import _io

    out = tmp_path / "li\nnk"

    def mkdir(self, name, dir_fd, mode=0o777):
        raise OSError(30, "Read-only file system", name)

    monkeypatch.setattr(_io._FileSystem, "mkdir", mkdir)
    msg = one_line(run_cli("analyse", LONG, "--out", out))
    assert msg == f"error: cannot write {tmp_path}/li\\nnk: Read-only file system"


# -- 18: a cap on the sensitivity analysis ---------------------------------------------------
def test_18_too_many_sensitivity_alphas_are_refused_before_any_work(tmp_path):
    from assistme_study.analysis import MAX_SENSITIVITY_ALPHAS

    many = ",".join(str(i) for i in range(3001))
    msg = one_line(run_cli("analyse", LONG, "--sensitivity", many))
    assert msg == (f"error: --sensitivity: at most {MAX_SENSITIVITY_ALPHAS} alphas (each is a "
                   f"whole analysis), got 3,001")
    tr = am.load_trials(LONG)
    with pytest.raises(ParameterError, match=r"alphas: at most 101 alphas .* got 3,001"):
        am.alpha_sensitivity(tr, list(range(3001)))
    with pytest.raises(ParameterError, match=r"sensitivity: at most 101 alphas"):
        am.analyse(tr, sensitivity=list(range(102)))
    # at the cap: one row per alpha
    assert len(am.alpha_sensitivity(tr, range(MAX_SENSITIVITY_ALPHAS))) == 101


# -- 19 (analysis part) and 13 (analyse half) -------------------------------------------------
def test_19_library_arguments_of_the_wrong_type_are_refused():
    tr = am.load_trials(LONG)
    for bad in ("5", True):
        with pytest.raises(ParameterError, match=r"alpha must be a number >= 0, got "):
            am.analyse(tr, alpha=bad)
    with pytest.raises(ParameterError, match=r"strict must be True or False, got 'no'"):
        am.analyse(tr, strict="no")
    with pytest.raises(ParameterError, match=r"alphas must be a sequence of alphas .* got "
                                             r"'0,5' \(text: give a list"):
        am.alpha_sensitivity(tr, "0,5")
    assert am.alpha_sensitivity(tr, np.array([0.0, 5.0]))["alpha"].tolist() == [0.0, 5.0]


def test_19_alpha_1e400_is_echoed_as_given():
    msg = one_line(run_cli("analyse", LONG, "--alpha", "1e400"))
    assert msg == "error: alpha must be a finite number >= 0, got 1e400"


def test_13_the_overflow_refusal_shows_plain_numbers(tmp_path):
    src = tmp_path / "s.csv"
    src.write_text(HEADER + "P1,A,111,2\nP1,B,120,0\nP2,A,115,0\nP2,B,118,1\n")
    msg = one_line(run_cli("analyse", src, "--alpha", "1e308"))
    assert msg == ("error: score overflows the float range: time 111.0 + alpha 1e+308 x "
                   "collisions 2.0 for participant 'P1', condition 'A'")


# -- 19: smaller gaps (ingestion, options, circuits) -----------------------------------------
@pytest.mark.parametrize(("body", "error"), [
    ("P1,A,１２５,0\n", "t.csv:2: column 'time_s': expected a non-negative number of seconds, "
                       "got '１２５'"),
    ("P1,A,125,1e3\n", "t.csv:2: column 'collisions': expected a non-negative integer, got "
                       "'1e3'"),
    ("P1,A,125,99999999999999999999999\n", "t.csv:2: column 'collisions': "
                                            "99999999999999999999999 is too large a count"),
])
def test_19_numbers_are_read_as_written(tmp_path, body, error):
    src = tmp_path / "t.csv"
    src.write_text(HEADER + body + "P1,B,120,0\n")
    with pytest.raises(am.DataError) as exc:
        am.load_trials(src)
    assert str(exc.value).startswith(f"{tmp_path}/{error}")


def test_19_wide_cells_take_digit_counts_only(tmp_path):
    src = tmp_path / "w.csv"
    src.write_text("participant,A,B\nP1,125 (1e3),120 (0)\n")
    with pytest.raises(am.DataError, match=r"w\.csv:2: column 'A': expected a non-negative "
                                           r"integer, got '1e3'"):
        am.load_trials(src)
    src.write_text("participant,A,B\nP1,125 (2.0),120 (0)\nP2,1e2 (1),99 (0)\n")
    assert am.load_trials(src).data["collisions"].tolist() == [2, 0, 1, 0]


def test_19_completed_message_names_every_accepted_spelling(tmp_path):
    src = tmp_path / "c.csv"
    src.write_text(HEADER.strip() + ",completed\nP1,A,125,0,maybe\nP1,B,120,0,1\n")
    with pytest.raises(am.DataError, match=r"expected 1 \(the trial reached the goal\) or 0 "
                                           r"\(it was stopped before\), also written "
                                           r"true/false or yes/no, got 'maybe'"):
        am.load_trials(src)


def test_19_log_times_in_nanoseconds_are_refused(tmp_path):
    src = tmp_path / "log.csv"
    rows = "".join(f"P1,{c},1,{k * 100_000_000},0\n" for c in ("A", "B")
                   for k in range(1300))  # 130 s of samples at 10 Hz, in nanoseconds
    src.write_text("participant,condition,trial,t_s,contact\n" + rows)
    with pytest.raises(am.DataError, match=r"log\.csv:2: trial '1' of participant 'P1', "
                                           r"condition 'A' lasts 129,900,000,000 s by column "
                                           r"'t_s', more than a day: are its times in seconds"):
        am.load_trials(src)
    ok = "".join(f"P1,{c},1,{k / 10:.1f},0\n" for c in ("A", "B") for k in range(1300))
    src.write_text("participant,condition,trial,t_s,contact\n" + ok)
    assert am.load_trials(src).data["time_s"].tolist() == [129.9, 129.9]


def test_19_the_same_file_twice_is_named_once(tmp_path):
    msg = one_line(run_cli("analyse", LONG, LONG))
    assert msg == f"error: {LONG}: given twice"
    link = tmp_path / "again.csv"
    link.symlink_to(LONG)
    with pytest.raises(ParameterError, match=rf"again\.csv: given twice \(also as {LONG}\)"):
        am.load_trials([LONG, link])


def test_19_empty_out_and_a_twice_given_aggregate_are_refused(tmp_path):
    assert one_line(run_cli("analyse", LONG, "--out", "", cwd=tmp_path)) == \
        "error: --out must name a folder, got ''"
    assert os.listdir(tmp_path) == []
    msg = one_line(run_cli("analyse", LONG, "--aggregate", "time=mean,time=sum"))
    assert msg == ("error: --aggregate gives time_s twice ('time=mean,time=sum'); give one "
                   "rule per column")


@pytest.mark.parametrize(("zone", "radius", "reach"), [("goal", "100", "home"),
                                                  ("goal", "4.8", "home"),
                                                  ("home", "4.7", "the goal")])
def test_19_a_stop_radius_that_reaches_the_other_stop_is_refused(tmp_path, zone, radius, reach):
    import re
    from importlib import resources

    from assistme_study.sim.circuit import check_fits, load_circuit

    text = resources.files("assistme_study.sim").joinpath("data/study.toml").read_text()
    text, n = re.subn(rf"(\[{zone}\][^\[]*?radius\s*=\s*)[0-9.]+", rf"\g<1>{radius}", text,
                      flags=re.S)
    assert n == 1
    src = tmp_path / "c.toml"
    src.write_text(text)
    c = load_circuit("study")  # the goal 4.7 m from home (an independent look at the file)
    assert math.hypot(c.outbound[-1][0] - c.inbound[-1][0],
                      c.outbound[-1][1] - c.inbound[-1][1]) == pytest.approx(4.7)
    msg = one_line(run_cli("simulate", "--participants", "1", "--circuit", src, "--out",
                           tmp_path / "o"))
    assert re.search(rf"c\.toml:\d+: key '{zone}\.radius': {radius} m reaches {reach} \(4\.7 "
                     rf"m from the {zone}\): the stop would be reached without driving to it$",
                     msg), msg
    text = re.sub(r"radius\s*=\s*4\.[78]|radius\s*=\s*100", "radius = 4.6", src.read_text())
    src.write_text(text)
    check_fits(load_circuit(str(src)), rear=0.3, front=0.75, half_width=0.325)  # accepted
    assert not (tmp_path / "o").exists()


# -- 19: CSV injection -------------------------------------------------------------------------
@pytest.mark.parametrize("label", ["=HYPERLINK(\"http://x\")", "+cmd|' /C calc'!A0", "@SUM(1)",
                                   "-2+3+cmd|' /C calc'!A0"])
def test_19_a_label_a_spreadsheet_would_run_as_a_formula_is_refused(tmp_path, decoy, label):
    import csv

    src = tmp_path / "f.csv"
    with open(src, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["participant", "condition", "time_s", "collisions"])
        w.writerows([["P1", label, 120, 0], ["P1", "B", 125, 1]])
    msg = one_line(run_cli("analyse", src, "--out", tmp_path / "o"))
    assert msg == (f"error: {src}:2: column 'condition': the label {label[:40]!r} starts with "
                   f"{label[0]!r}, which a spreadsheet opening the tables this program writes "
                   f"would run as a formula; rename it")
    assert sorted(os.listdir(tmp_path)) == ["f.csv", "victim"]
    wide = tmp_path / "w.csv"
    with open(wide, "w", newline="") as fh:
        csv.writer(fh).writerows([["participant", label, "B"], ["P1", "120 (0)", "125 (1)"]])
    with pytest.raises(am.DataError, match=r"w\.csv:1: column 2: the condition name"):
        am.load_trials(wide)


def test_19_labels_that_are_plain_numbers_stay(tmp_path):
    src = tmp_path / "n.csv"
    src.write_text(HEADER + "-1,A,120,0\n-1,B,125,1\n+2,A,110,0\n+2,B,111,0\n")
    assert am.load_trials(src).participants == ("-1", "+2")


@pytest.mark.parametrize("method", ["sign-flip", "wilcoxon-exact"])
def test_1_the_floor_at_small_n_is_two_over_two_to_the_n(method):
    # 4 participants, every paired difference non-zero: the exact two-sided p is >= 2/2^4
    frame = pd.DataFrame([{"participant": f"P{p}", "condition": c,
                           "time_s": 100 + 10 * j + p, "collisions": 0}
                          for p in range(4) for j, c in enumerate(("NA", "RB", "ASC"))])
    res = am.analyse(am.trials_from_frame(frame), metrics="time", posthoc=method,
                     effects=False, order=False)
    notes = " ".join(res["time"].posthoc.notes)
    assert "cannot be below 2/2^n" in notes and f"2/2^4 = {2 / 2**4:.4g}" in notes
    assert min(res["time"].posthoc.table["pvalue"]) == pytest.approx(2 / 2**4)


def test_5_a_signal_during_the_interpreters_teardown_keeps_the_exit_code(tmp_path):
    # the run is over (DIR written, exit code settled); a SIGTERM while the interpreter shuts
    # down (here: from an exit handler) must not turn it into "killed by SIGTERM"
    import subprocess

    code = ("import atexit, os, signal, sys, time\n"
            "atexit.register(lambda: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(0.3)))\n"
            f"sys.argv = ['assistme-study', 'analyse', {LONG!r}, '--out', {str(tmp_path / 'o')!r},"
            " '--format', 'json']\n"
            "from assistme_study.cli import main\n"
            "main()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600)
    assert (r.returncode, r.stderr) == (0, "")
    assert (tmp_path / "o" / "friedman.csv").is_file()


def test_4_a_file_whose_reading_needs_more_memory_than_available(tmp_path, monkeypatch):
    from assistme_study import _limits

    src = big_study(tmp_path / "s.csv", 100)  # 301 lines and a final newline, 4 columns
    need = 302 * (800 + 60 * 4) + 3 * src.stat().st_size  # 800 + 60 per column per line
    monkeypatch.setattr(_limits, "memory_available", lambda: need)
    assert len(am.load_trials(src).data) == 300
    monkeypatch.setattr(_limits, "memory_available", lambda: need - 1)
    with pytest.raises(am.DataError, match=r"s\.csv: reading its 302 lines needs about .* GiB "
                                           r"of memory, more than the .* GiB available"):
        am.load_trials(src)


def test_6_a_file_system_without_hard_links_still_locks(tmp_path, decoy, monkeypatch):
    import errno

    def no_links(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    r = run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["o", "victim"]
    (tmp_path / ".o.lock").write_text("the user's\n")  # still never written over
    msg = one_line(run_cli("analyse", LONG, "--out", tmp_path / "o", "--format", "json"))
    assert "exists and is not a lock file of assistme-study" in msg
    assert (tmp_path / ".o.lock").read_text() == "the user's\n"
