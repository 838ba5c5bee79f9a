"""``python -m assistme_study.cli``: the console script."""

from . import main

main()
