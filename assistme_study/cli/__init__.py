"""Command line: ``assistme-study analyse|report|solve|controller|simulate|calibrate|power``.

A thin front end over the functions a notebook calls. Heavy libraries are imported inside the
commands, so ``assistme-study --help`` starts instantly. Bad input (a malformed file, an
impossible parameter) prints one ``error: ...`` line to stderr and exits with code 2, without
a traceback and without writing anything.

The package: :mod:`.guard` (signals, the guarded standard streams, errors as one line),
:mod:`.options` (option types and parsing the commands share), :mod:`.text` (the text layout of
``analyse``), and one module per command family: :mod:`.study` (``analyse``, ``report``),
:mod:`.maps` (``solve``, ``controller``), :mod:`.simulation` (``simulate``, ``calibrate``) and
:mod:`.planning` (``power``). The group and :func:`main` are here.
"""

from __future__ import annotations

import signal
import sys

import click

from .._version import __version__
from .guard import (
    _MARK,
    _ClosedStream,
    _DiscardStream,
    _exit_interrupted,
    _exit_stdout_failed,
    _GuardedStdout,
    _hold_closed_descriptors,
    _one_line,
    _PipeClosed,
    _quiet_stdout,
    _raise_signalled,
    _StdoutFailed,
)
from .maps import controller, solve
from .options import _floats as _floats
from .options import study_options as study_options
from .planning import power
from .simulation import calibrate, simulate
from .study import analyse, report

__all__ = ["main", "cli"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="assistme-study")
def cli() -> None:
    """Analyse, model and plan assist-as-needed wheelchair-control studies.

    \b
    assistme-study analyse data/paper_trials_long.csv --alpha 5
    assistme-study solve --driver all --both --out maps/
    assistme-study controller --driver naughty --threshold 7 --out ctl/
    """


for _command in (analyse, calibrate, controller, power, report, simulate, solve):
    cli.add_command(_command)


def main(argv=None) -> None:
    """Console-script entry point.

    Every error is one ``error: ...`` line on stderr with exit code 2, Click's own usage
    errors included; ``--help`` and ``--version`` print as usual. A closed pipe
    (``assistme-study analyse ... | head``) ends the program quietly.
    """
    import threading

    saved = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):  # handled like Ctrl-C (exit 143, 129)
            saved[sig] = signal.signal(sig, _raise_signalled)
    streams = sys.stdout, sys.stderr
    _hold_closed_descriptors()
    sys.stdout = _GuardedStdout(_ClosedStream() if sys.stdout is None else sys.stdout)
    if sys.stderr is None:  # started with 2>&-: errors cannot be shown, the exit code says
        sys.stderr = _DiscardStream()
    try:
        _main(argv)
    finally:
        for sig, old in saved.items():
            signal.signal(sig, old)
        if argv is None and saved:  # the program, on its way out: its exit code is settled
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # (a signal in the
                signal.signal(sig, signal.SIG_IGN)  # interpreter's teardown would say 143)
        if sys.stdout is not streams[0] and isinstance(sys.stdout, _GuardedStdout):
            sys.stdout = streams[0]
        if streams[1] is None:
            sys.stderr = None


def _main(argv) -> None:
    from .. import _io

    _MARK[0] = _io.commit_mark()
    try:
        code = cli.main(args=argv, prog_name="assistme-study", standalone_mode=False)
    except click.UsageError as exc:
        where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        click.echo(_one_line(f"error: {exc.format_message()}{where}"), err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(_one_line(f"error: {exc.format_message()}"), err=True)
        sys.exit(2)
    except _StdoutFailed as exc:  # --help or --version into a full disk
        _exit_stdout_failed(exc)
    except click.Abort as exc:
        _exit_interrupted(exc.__cause__ or exc.__context__ or exc)
    except KeyboardInterrupt as exc:  # a signal outside a command (while Click parses)
        _exit_interrupted(exc)
    except (_PipeClosed, BrokenPipeError):
        _quiet_stdout()
        sys.exit(0)
    if isinstance(code, int) and code:
        sys.exit(code)
