# seqdeepipc: every target creates the virtual environment (.venv) first if it is missing.
PY      := .venv/bin/python
PIP     := .venv/bin/pip
DATA    ?= data/synthetic
STAMP   := .venv/.install-stamp

.PHONY: help install test test-full lint format data check-data demo bench clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PIP) install --disable-pip-version-check -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)  ## create .venv and install the package with its dev extras

test: $(STAMP)  ## the fast test suite (CI runs this)
	$(PY) -m pytest -q

test-full: $(STAMP)  ## every test, slow ones included
	$(PY) -m pytest -q -m ''

lint: $(STAMP)  ## ruff
	$(PY) -m ruff check src tests
	$(PY) -m ruff format --check src tests

format: $(STAMP)  ## ruff format + autofix
	$(PY) -m ruff format src tests
	$(PY) -m ruff check --fix src tests

data: $(STAMP)  ## write the default synthetic dataset to $(DATA) and check it
	$(PY) -m seqdeepipc.data.synthetic --out $(DATA)
	$(PY) -m seqdeepipc.data.check $(DATA)

demo: $(STAMP)  ## the main job on the embedded default
	@test -f $(DATA)/dataset.yml || $(MAKE) --no-print-directory data
	$(PY) -m seqdeepipc.data.check $(DATA) --stats

bench: $(STAMP)  ## speed benchmarks (results in bench/)
	$(PY) -m seqdeepipc.bench out=bench

clean:  ## remove caches (keeps data and logs)
	rm -rf .pytest_cache .ruff_cache
	find . -name __pycache__ -prune -exec rm -rf {} +
