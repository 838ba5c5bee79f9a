"""``python -m assistme_study.bench`` (``make bench``)."""

from . import main

raise SystemExit(main())
