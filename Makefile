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

test: install
	$(PY) -m pytest -q

report: install
	$(PY) -m assistme_study.report --data data --out reports

bench: install
	$(PY) -m assistme_study.bench --out BENCHMARKS.md

lint: install
	$(PY) -m ruff check assistme_study tests

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
