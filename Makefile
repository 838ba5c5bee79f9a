# assistme_study — the two set-up commands are `make report` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test report bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml setup.py assistme_study/solver/_kernels.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	touch $(STAMP)

# The suite runs on TEST_WORKERS processes (pytest-xdist), one test file per worker at a time.
TEST_WORKERS ?= 2

test: install
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# The report is rebuilt only when its inputs change: the bundled data or the package's code.
REPORT_DATA    := data/paper_trials_long.csv
REPORT_SOURCES := $(shell find assistme_study -name '*.py' -o -name '*.c' -o -name '*.toml')

report: reports/report.md

reports/report.md: $(STAMP) $(REPORT_DATA) $(REPORT_SOURCES)
	$(PY) -m assistme_study report $(REPORT_DATA) --out reports --sections all --compare paper

bench: install
	$(PY) -m assistme_study.bench --out BENCHMARKS.md

lint: install
	$(PY) -m ruff check assistme_study tests

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
