# The two commands a new user types: `make demo` and `make test`.
# Each one creates (or refreshes) a local virtual environment in .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test check bench lint venv clean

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

# The whole product on a built-in simulated VSQP flight: the simulator streams as a live
# autopilot on UDP loopback, the daemon runs against it (MAVLink in and out, Zenoh), a
# pitot blockage is injected in forward flight; about a minute.
demo: $(STAMP)
	$(VENV)/bin/synthair demo

# The whole suite: tests/unit and tests/acceptance (simulated flights, the logs in
# tests/data), with the integration tests that time nothing (marked concurrent), one
# test file per worker on the two cores; then the rest of tests/integration (sockets,
# Zenoh, the daemon, MAVSDK, ArduPilot SITL when present) apart from that CPU-bound
# pass, two at a time (a file, or one SITL flight): these mostly wait on the wall clock
# (about 40 % of one core between them), every port they use is their own
# (tests/integration/conftest.py).
test: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not alone" --durations=10 tests/unit tests/acceptance tests/integration
	$(PY) -m pytest -q -n 2 --dist loadgroup -m alone --durations=10 tests/integration

# The edit loop: lint and tests/unit, in seconds.
check: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q tests/unit

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
