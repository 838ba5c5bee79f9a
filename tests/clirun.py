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
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess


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


def run_cli(*args, cwd=None, env=None) -> subprocess.CompletedProcess:
    """Run ``assistme-study ARGS...`` in this process; exit code, stdout and stderr back."""
    from assistme_study.cli import main

    args = [str(a) for a in args]
    out, err = _Stream(), _Stream()
    with _environment(cwd, env), contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        try:
            main(args)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return subprocess.CompletedProcess(["assistme-study", *args], code, out.getvalue(),
                                       err.getvalue())
