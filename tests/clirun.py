"""The command line in this test process, with what a subprocess would give back.

Importing pandas, scipy and the package costs a second or more per child process; the CLI
tests run ``assistme_study.cli.main`` here instead (the imports are paid once per worker)
and get a :class:`subprocess.CompletedProcess` with the exit code, stdout and stderr, so
that a test reads the same whether it ran in-process or as a program. What only a real
process shows (the installed entry point, a closed pipe, Ctrl-C, a terminal, the README's
shell lines) stays a subprocess in its own tests: ``test_cli.py::test_help_and_version``,
``test_cli.py::test_installed_program_*``, ``test_bad_input.py`` (pipes, signals),
``test_power_cli.py`` (terminal, hidden Dask) and ``test_readme.py``.

Differences from a child process, on purpose: warnings raised inside the command follow
pytest's ``filterwarnings = error`` (stricter than ``PYTHONWARNINGS=error::RuntimeWarning``),
and an exception the CLI fails to turn into an ``error:`` line propagates into the test
instead of being printed as a traceback, so the test fails either way.

What an in-process run cannot see, and where it is tested in a child instead: bytes written
to the file descriptors directly (C code, ``os.write``), log records (pytest's handlers take
them), exit-time handlers, and a different hash seed (``PYTHONHASHSEED``) -- covered by
``test_cli.py::test_installed_program_gives_what_the_in_process_run_gives`` and
``test_cli.py::test_outputs_are_the_same_bytes_in_another_process`` for every command.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import subprocess
import sys
import tempfile


class _Stream(io.StringIO):
    """A text stream that says it is not a terminal and has no file descriptor."""

    encoding = "utf-8"

    def isatty(self) -> bool:  # pragma: no cover - StringIO's answer, stated
        return False


@contextlib.contextmanager
def _environment(cwd, env):
    old_cwd = os.getcwd()
    saved = {k: os.environ.get(k) for k in (env or {})}
    try:
        for k, v in (env or {}).items():
            os.environ[k] = v
        if cwd is not None:
            os.chdir(cwd)
        yield
    finally:
        os.chdir(old_cwd)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _descriptors():
    """Bytes written to file descriptors 1 and 2 directly (``os.write``, C stdio once
    flushed) while the block runs; yields a dict filled with them on exit."""
    got = {}
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as f1, tempfile.TemporaryFile() as f2:
        saved = os.dup(1), os.dup(2)
        os.dup2(f1.fileno(), 1)
        os.dup2(f2.fileno(), 2)
        try:
            yield got
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            for fd, f in ((1, f1), (2, f2)):
                f.seek(0)
                got[fd] = f.read().decode("utf-8", "replace")


@contextlib.contextmanager
def _log_records_to(stream):
    """Log records of WARNING and above on ``stream`` as the message alone, which is what
    Python's last-resort handler prints in a program that configures no logging."""
    handler = logging.StreamHandler(stream)
    handler.setLevel(logging.WARNING)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)


def run_cli(*args, cwd=None, env=None) -> subprocess.CompletedProcess:
    """Run ``assistme-study ARGS...`` in this process; exit code, stdout and stderr back.

    stdout and stderr hold what the command wrote through ``sys.stdout``/``sys.stderr``,
    followed by anything written to file descriptors 1 and 2 directly, and log records of
    WARNING and above (so a stray write or log line shows up as an extra line).
    """
    from assistme_study.cli import main

    args = [str(a) for a in args]
    out, err = _Stream(), _Stream()
    with _environment(cwd, env), _descriptors() as raw, contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err), _log_records_to(err):
        try:
            main(args)
            code = 0
        except SystemExit as exc:
            if exc.code is None or isinstance(exc.code, int):
                code = exc.code or 0
            else:  # sys.exit("message"): the interpreter prints it on stderr, exit code 1
                print(exc.code, file=err)
                code = 1
    return subprocess.CompletedProcess(["assistme-study", *args], code,
                                       out.getvalue() + raw[1], err.getvalue() + raw[2])


def tree(folder) -> dict:
    """Everything below ``folder``, never through a link: rel -> bytes | ('link', target) |
    '<dir>'."""
    from pathlib import Path

    out = {}
    if not os.path.lexists(folder):
        return out
    for base, dirs, files in os.walk(folder):
        for name in sorted(dirs + files):
            p = Path(base) / name
            rel = str(p.relative_to(folder))
            out[rel] = (("link", os.readlink(p)) if p.is_symlink() else
                        "<dir>" if p.is_dir() else p.read_bytes())
    return out


def one_line(r, code: int = 2) -> str:
    """The single ``error: ...`` line of a refused run (exit ``code``, no traceback)."""
    assert r.returncode == code, (r.returncode, r.stdout[-500:], r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]
