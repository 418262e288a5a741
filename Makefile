# The two commands a new user types: `make demo` and `make test`.
# Each one creates (or refreshes) a local virtual environment in .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint venv clean

$(STAMP): pyproject.toml
	@command -v lua5.3 >/dev/null 2>&1 || command -v lua5.4 >/dev/null 2>&1 || \
	  { echo "installing a Lua interpreter (lua5.3, as embedded in ArduPilot) for the script tests"; \
	    (apt-get update -qq && apt-get install -y -qq lua5.3) >/dev/null 2>&1 || \
	    echo "warning: could not install lua5.3; tests/test_lua.py will fail"; }
	@command -v systemd-analyze >/dev/null 2>&1 || \
	  { echo "installing systemd-analyze (systemd) for the unit checks"; \
	    (apt-get update -qq && apt-get install -y -qq systemd) >/dev/null 2>&1 || \
	    echo "warning: could not install systemd; tests/test_systemd.py will fail"; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

SHARED_FLIGHT := ../shared/data/alfa_carbonz_2018-07-18_engine_failure.tlog

# Until `synthair demo` (simulator live on UDP + daemon) lands: a built-in simulated VSQP
# flight with a pitot blockage, processed end to end, then the shared real flight.
demo: $(STAMP)
	@mkdir -p out/demo
	$(VENV)/bin/synthair sim vsqp-transition --out out/demo/flight.tlog \
	    --truth out/demo/truth.csv --fault pitot-ramp@150:-2.5
	$(VENV)/bin/synthair process out/demo/flight.tlog --profile vsqp \
	    --out out/demo/estimate.csv --events out/demo/events.jsonl
	@if [ -f $(SHARED_FLIGHT) ]; then \
	  $(VENV)/bin/synthair process $(SHARED_FLIGHT) --end 116.3 \
	    --out out/demo/real_flight.csv --events out/demo/real_flight.jsonl; fi
	@echo "outputs in out/demo/ (estimate.csv, events.jsonl, truth.csv, real_flight.csv)"

test: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
