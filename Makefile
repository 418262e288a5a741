# The two commands a new user types: `make demo` and `make test`.
# Each one creates (or refreshes) a local virtual environment in .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test check bench lint venv clean kernels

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

# The hot kernels compiled ahead of time for this machine (`synthair kernels --build`,
# about a minute; a no-op when the module of the current sources is built), and the
# package's bytecode (an editable install compiles none of it): the service starts in
# half a second and needs no JIT. Without a C compiler the build fails with its reason
# and the kernels run under numba's JIT.
kernels: $(STAMP)
	@command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || \
	  { echo "installing a C compiler (gcc) for the ahead-of-time kernels"; \
	    (apt-get update -qq && apt-get install -y -qq gcc) >/dev/null 2>&1 || \
	    echo "warning: could not install gcc; the kernels will run under numba's JIT"; }
	@$(PY) -m compileall -q synthair_companion >/dev/null
	@$(VENV)/bin/synthair kernels --build >/dev/null || \
	  echo "warning: no ahead-of-time kernels; they run under numba's JIT"

# The whole product on a built-in simulated VSQP flight: the simulator streams as a live
# autopilot on UDP loopback, the daemon runs against it (MAVLink in and out, Zenoh), a
# pitot blockage is injected in forward flight; about a minute.
demo: kernels
	$(VENV)/bin/synthair demo

# The whole suite: tests/unit and tests/acceptance (simulated flights, the logs in
# tests/data), with the integration tests that time nothing (marked concurrent), one
# test file per worker on the two cores, on the kernels compiled ahead of time; the
# tests of numba's JIT itself (marked jit) under SYNTHAIR_KERNELS=jit; then the rest
# of tests/integration (sockets, Zenoh, the daemon, MAVSDK, ArduPilot SITL when
# present) apart from that CPU-bound pass, two at a time (a file, or one SITL flight): these mostly wait on the wall clock
# (about 40 % of one core between them), every port they use is their own
# (tests/integration/conftest.py).
test: kernels
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not alone" --durations=10 tests/unit tests/acceptance tests/integration
	SYNTHAIR_KERNELS=jit $(PY) -m pytest -q -m jit tests/unit tests/acceptance
	$(PY) -m pytest -q -n 2 --dist loadgroup -m alone --durations=10 tests/integration

# The edit loop: lint and tests/unit, in seconds.
check: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks
	$(PY) -m pytest -q tests/unit

bench: kernels
	$(PY) benchmarks/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check synthair_companion tests tools benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
