"""``python -m assistme_study.report ARGS`` is ``assistme-study report ARGS``.

An entry point, so it belongs to the command-line layer: it calls the CLI, and nothing in the
report package imports it (the report itself never reaches up to the command line)."""

import sys

from ..cli import main

main(["report", *sys.argv[1:]])
