"""The output folder as a state machine (issue 18): random sequences of runs of different
commands, with failures and crashes injected at every step of ``_io.output_dir``, symbolic
links, forged manifests, files of the user's, a second run while one holds the folder.

Invariants, checked after every step (once the folder has been opened again, as the next run
would, with ``tidy_output_dir``):

* nothing outside the target is written or removed (a victim folder behind the links, a
  decoy beside the target, the parent's listing);
* no file the program did not write is replaced or removed (the model keeps every
  (path, bytes) the program ever committed);
* the folder holds exactly the earlier state, or exactly one complete new run: every file of
  the run with its bytes, a manifest listing those and no other, nothing half-moved.

Runs are in this process with tiny files, so several hundred sequences take seconds.
Failures go through the one seam every change of the folder passes, ``_io.fs._fs``: "raise"
makes one call fail with ``ENOSPC`` (the run cleans up after itself), "crash" makes that call
and every later one fail, as a ``SIGKILL`` would leave the folder (only the kernel's release
of the lock and of descriptors happens), "sigterm" sends this process a real SIGTERM at that
call (held while the folder changes, it acts right after), "block" fails the command itself
while it writes its outputs.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from assistme_study import _io
from assistme_study._io import MANIFEST, output_dir, tidy_output_dir
from assistme_study.errors import OutputError

FILES = {
    "analyse": ("friedman.csv", "score_posthoc.csv", "time_posthoc.csv", "alpha_sensitivity.csv"),
    "report": ("report.md", "report.html", "tables/a.csv", "tables/b.csv", "figures/f.png",
               "figures/deep/g.svg"),
    "simulate": ("trials.csv", "pool.json", "logs/P001.csv", "logs/P002.csv", "logs/P003.csv"),
}
SUBDIRS = ("tables", "logs", "figures", "figures/deep")
USER_PATHS = ("notes.txt", "friedman.csv", "report.md", "tables/mine.csv", "tables/a.csv",
              "logs/P002.csv", "trials.csv")


#: A memory file system where there is one (the same semantics; thousands of folders made and
#: removed cost milliseconds instead of seconds on a disk that discards blocks on removal).
_FAST = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def _terminated(signum, frame):
    raise KeyboardInterrupt  # what the command line's SIGTERM handler raises


class _Crash(BaseException):
    """The process died here (not an Exception: nothing may catch it as an error)."""


class _Injector:
    """Counts the calls through ``_io.fs._fs``; fails the ``at``-th one ("raise": that one with
    ENOSPC; "crash": that one and every later one)."""

    def __init__(self, mode: str | None, at: int):
        self.mode, self.at, self.n, self.dead = mode, at, 0, False
        self.real = _io.fs._fs

    def __getattr__(self, name):
        op = getattr(self.real, name)

        def call(*args, **kwargs):
            if self.dead:
                raise _Crash
            self.n += 1
            if self.mode is not None and self.n == self.at:
                if self.mode == "sigterm":  # a real signal, to the main thread, at this step
                    signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
                    return op(*args, **kwargs)
                if self.mode == "crash":
                    self.dead = True
                    raise _Crash
                raise OSError(errno.ENOSPC, "No space left on device")
            return op(*args, **kwargs)

        return call


def _snap(folder: Path, skip: str | None = None) -> dict:
    """rel -> ('f', bytes) | ('l', link text) | ('d',) for everything below ``folder`` (a
    top-level entry named ``skip`` left out)."""
    out = {}
    top = os.fspath(folder)
    if not os.path.lexists(top):
        return out
    for root, dirs, files in os.walk(top):
        if root == top and skip is not None:
            dirs[:] = [d for d in dirs if d != skip]
            files = [f for f in files if f != skip]
        for name in dirs + files:
            p = os.path.join(root, name)
            rel = os.path.relpath(p, top)
            if os.path.islink(p):
                out[rel] = ("l", os.readlink(p))
            elif os.path.isdir(p):
                out[rel] = ("d",)
            else:
                with open(p, "rb") as fh:
                    out[rel] = ("f", fh.read())
    return out


class OutputFolder(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.root = Path(tempfile.mkdtemp(prefix="osm-", dir=_FAST))
        self.target = self.root / "out"
        victim = self.root / "victim"
        victim.mkdir()
        for name in ("keep.txt", "P001.csv", "a.csv", "f.png"):
            (victim / name).write_bytes(b"victim:" + name.encode())
        (self.root / "decoy.txt").write_bytes(b"decoy")
        self.outside = self._outside()
        self.written: set[tuple[str, bytes]] = set()  # every (path, bytes) ever committed
        self.kind: str | None = None
        self.runs = 0

    def teardown(self):
        _io.fs._fs = _io.fs._FileSystem()
        shutil.rmtree(self.root, ignore_errors=True)

    def _tidy(self) -> None:
        """What the next run does first (refused, changing nothing, on a manifest it cannot
        believe)."""
        with contextlib.suppress(OutputError):
            tidy_output_dir(self.target)

    def _outside(self) -> dict:
        return _snap(self.root, skip="out")

    # -- the runs ------------------------------------------------------------------------
    _RUN = {"kind": st.sampled_from(sorted(FILES)), "same": st.booleans(),
            "pick": st.lists(st.integers(0, 5), min_size=1, max_size=6, unique=True),
            "fail": st.sampled_from([None, "raise", "crash", "block", "sigterm"]),
            "at": st.integers(1, 20)}

    @rule(**_RUN)
    def run(self, kind, same, pick, fail, at):
        self._run(kind, same, pick, fail, at)

    @rule(**_RUN)
    def run_again(self, kind, same, pick, fail, at):  # runs are half of all steps
        self._run(kind, same, pick, fail, at)

    def _run(self, kind, same, pick, fail, at):
        if same and self.kind is not None:
            kind = self.kind
        names = sorted({FILES[kind][i % len(FILES[kind])] for i in pick})
        self.runs += 1
        data = {n: f"run {self.runs}: {n}\n".encode() for n in names}
        self._tidy()  # (the run does this first: an earlier forged journal is undone)
        before = _snap(self.target)
        inj = _Injector(fail if fail in ("raise", "crash", "sigterm") else None, at)
        _io.fs._fs = inj
        outcome = "ok"
        old_handler = signal.signal(signal.SIGTERM, _terminated)
        try:
            with output_dir(self.target, kind=kind) as stage:
                for i, n in enumerate(names):
                    (stage / n).parent.mkdir(parents=True, exist_ok=True)
                    (stage / n).write_bytes(data[n])
                    if fail == "block" and i == len(names) // 2:
                        raise RuntimeError("the command failed part-way")
        except OutputError:
            outcome = "refused"
        except (OSError, RuntimeError):
            outcome = "failed"
        except _Crash:
            outcome = "crashed"
        except KeyboardInterrupt:  # SIGTERM, as the command line turns it into one
            outcome = "crashed"  # (cleaned up in-process; the checks are the same)
        finally:
            _io.fs._fs = inj.real
            signal.signal(signal.SIGTERM, old_handler)
        if outcome == "ok" and (inj.mode is None or inj.n < inj.at):
            assert not [n for n in os.listdir(self.root) if ".tmp-" in n or n.endswith(".lock")]
        self._tidy()
        after = _snap(self.target)
        assert self._outside() == self.outside
        if outcome in ("refused", "failed"):
            assert after == before, (outcome, fail, at)
        elif outcome == "crashed" and after == before:
            pass  # rolled back
        else:
            self._check_new_run(before, after, kind, data)
            self.kind = kind
            self.written |= set(data.items())

    def _check_new_run(self, before, after, kind, data):
        files = {k: v[1] for k, v in after.items() if v[0] == "f"}
        for n, b in data.items():
            assert files.get(n) == b, n  # every file of the run, complete
        doc = json.loads(files[MANIFEST])
        assert doc["kind"] == kind
        assert doc["files"] == {n: hashlib.sha256(b).hexdigest() for n, b in data.items()}
        for rel, was in before.items():
            if rel == MANIFEST or rel in data:
                if rel in data and was[0] == "f":  # replaced: must have been ours
                    assert (rel, was[1]) in self.written, rel
                continue
            now = after.get(rel)
            if now != was:
                assert now is None, rel  # nothing is changed in place: replaced or removed
                if was == ("d",):  # a folder that removing stale files of ours left empty
                    assert any(r.startswith(rel + "/") and v[0] == "f"
                               and (r, v[1]) in self.written and r not in after
                               for r, v in before.items()), rel
                else:  # only a file this program wrote may go: never a user's file or link
                    assert was[0] == "f" and (rel, was[1]) in self.written, rel
        for rel, now in after.items():  # nothing new but the run's files and their folders
            if rel not in before:
                assert rel == MANIFEST or rel in data or now == ("d",), rel

    # -- what a user (or an attacker) does to the folder -----------------------------------
    def _real_folders(self, folder: Path) -> bool:
        """No link and no file on the way from the target down to ``folder``."""
        for sub in [folder, *folder.parents]:
            if sub == self.root:
                return True
            if sub.is_symlink() or (sub.exists() and not sub.is_dir()):
                return False
        return True  # pragma: no cover

    @rule(action=st.sampled_from(["user_file", "user_edits_an_output",
                                  "subfolder_becomes_a_link", "forge_manifest",
                                  "user_repairs_the_folder", "user_removes_the_folder"]),
          which=st.sampled_from(USER_PATHS), sub=st.sampled_from(SUBDIRS),
          mode=st.sampled_from(["garbage", "nokind", "legacy", "victim", "traversal",
                                "wrong-sha", "journal", "folder"]), data=st.data())
    def tamper(self, action, which, sub, mode, data):
        """What a user (or an attacker) does to the folder between runs."""
        if action == "user_file":
            self.user_file(which)
        elif action == "user_edits_an_output":
            self.user_edits_an_output(data)
        elif action == "subfolder_becomes_a_link":
            self.subfolder_becomes_a_link(sub)
        elif action == "forge_manifest":
            self.forge_manifest(mode)
        elif action == "user_repairs_the_folder":
            self.user_repairs_the_folder()
        elif self.target.exists():
            shutil.rmtree(self.target)

    def user_file(self, which):
        p = self.target / which
        if not self._real_folders(p.parent):
            return
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.is_symlink() or p.parent.is_symlink() or p.is_dir():
                return
            p.write_bytes(f"user: {which}\n".encode())
        except OSError:
            return  # a file where a folder would be: the user gives up

    def user_edits_an_output(self, data):
        mine = [rel for rel, v in _snap(self.target).items()
                if v[0] == "f" and rel != MANIFEST and (rel, v[1]) in self.written]
        if mine:
            rel = data.draw(st.sampled_from(sorted(mine)))
            (self.target / rel).write_bytes(b"edited by the user\n")

    def subfolder_becomes_a_link(self, which):
        p = self.target / which
        if not self._real_folders(p.parent):
            return
        self.target.mkdir(exist_ok=True)
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_symlink():
            return
        if p.exists():
            p.rename(p.with_name(p.name + ".moved"))
        p.symlink_to(self.root / "victim", target_is_directory=True)

    def forge_manifest(self, mode):
        self.target.mkdir(exist_ok=True)
        m = self.target / MANIFEST
        victim = (self.root / "victim" / "keep.txt").read_bytes()
        sha = hashlib.sha256(victim).hexdigest()
        if m.is_dir():
            return
        lnk = self.target / "lnk"
        if not os.path.lexists(lnk):
            lnk.symlink_to(self.root / "victim", target_is_directory=True)
        base = {"format": "assistme_study.outputs", "version": 2, "written_by": "x",
                "kind": self.kind or "analyse"}
        docs = {
            "garbage": "garbage{",
            "nokind": json.dumps({**base, "kind": None, "files": {"lnk/keep.txt": sha}}),
            "legacy": json.dumps({"written_by": "assistme_study", "kind": "analyse",
                                  "files": ["lnk/keep.txt", "notes.txt"]}),
            "victim": json.dumps({**base, "files": {"lnk/keep.txt": sha, "logs/keep.txt": sha,
                                                    "tables/keep.txt": sha}}),
            "traversal": json.dumps({**base, "files": {"../decoy.txt": sha}}),
            "wrong-sha": json.dumps({**base, "files": {
                rel: "0" * 64 for rel in USER_PATHS}}),
            "journal": json.dumps({**base, "files": {}, "state": "committing", "commit": {
                "kind": "analyse", "files": {"lnk/keep.txt": sha, "notes.txt": sha},
                "replace": [], "remove": [], "dirs": ["lnk"],
                "backup": ".assistme-study.bak-aaaaaaaa", "stage_in": "parent",
                "stage": "..tmp-aaaaaaaa", "old": None}}),
        }
        if mode == "folder":
            if m.exists():
                m.unlink()
            m.mkdir()
        else:
            m.write_text(docs[mode])

    def user_repairs_the_folder(self):
        """The refusals say how: remove the manifest the program cannot believe."""
        m = self.target / MANIFEST
        if m.is_dir():
            m.rmdir()
        elif m.exists():
            try:
                ok = json.loads(m.read_text()).get("version") == 2 and "commit" not in \
                    m.read_text()
            except ValueError:
                ok = False
            if not ok:
                m.unlink()

    @rule(kind=st.sampled_from(sorted(FILES)))
    def second_run_while_one_holds_the_folder(self, kind):
        self._tidy()
        before = _snap(self.target)
        first = output_dir(self.target, kind=kind)
        try:
            stage = first.__enter__()
        except OutputError:
            return  # the folder is refused to the first run already
        try:
            (stage / "x.csv").write_bytes(b"first")
            with pytest.raises(OutputError, match=r"is being written by another "
                                                  r"assistme-study run \(pid \d+\)"), \
                    output_dir(self.target, kind=kind):
                pass
        finally:  # the first run fails: the folder is as it was
            stop = RuntimeError("the first run stops")
            assert first.__exit__(RuntimeError, stop, None) is False
        assert _snap(self.target) == before

    @invariant()
    def nothing_outside_changes(self):
        assert self._outside() == self.outside


OutputFolder.TestCase.settings = settings(
    max_examples=300, stateful_step_count=10, deadline=None, derandomize=True, database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
test_output_folder_state_machine = OutputFolder.TestCase


@pytest.mark.parametrize("start", ["absent", "earlier run", "earlier run, edited, linked"])
@pytest.mark.parametrize("mode", ["crash", "raise", "sigterm"])
def test_every_step_of_a_run_can_fail(start, mode):
    """Exhaustively, besides the random sequences: a failure at each change a run makes, from
    three starting folders, with the same invariants (checked inside ``_run``)."""
    for at in range(1, 40):
        m = OutputFolder()
        try:
            if start != "absent":
                m._run("report", False, [0, 2, 3, 4], None, 1)
            if start == "earlier run, edited, linked":
                m.user_file("notes.txt")
                m.user_edits_an_output(_Draw("report.md"))
                m.subfolder_becomes_a_link("figures")
            inj_calls = _count_calls(m, mode, at)
        finally:
            m.teardown()
        if inj_calls < at:  # past the last change of the run: it went through
            break
    else:  # pragma: no cover
        pytest.fail("a run makes more than 40 changes")


class _Draw:
    """Stands in for hypothesis' ``data`` where a test picks the value itself."""

    def __init__(self, value):
        self.value = value

    def draw(self, strategy):
        return self.value


def _count_calls(m: OutputFolder, mode: str, at: int) -> int:
    seen = []
    real = _Injector.__init__

    def init(self, mode_, at_):
        real(self, mode_, at_)
        seen.append(self)

    _Injector.__init__ = init
    try:
        m._run("report", True, [0, 1, 3, 5], mode, at)
    finally:
        _Injector.__init__ = real
    return seen[0].n
