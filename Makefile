# The two commands a new user types: `make demo` and `make test`.
# Each one creates (or refreshes) a local virtual environment in .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/synthair demo

test: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
