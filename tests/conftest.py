"""Shared test fixtures. The flight logs the tests read are in tests/data (README there)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
ALFA = DATA / "alfa_carbonz_2018-07-18_engine_failure.tlog"
SITL_PLANE = DATA / "arduplane_sitl_plane_wind8.tlog"
SITL_QUADPLANE = DATA / "arduplane_sitl_quadplane_wind4.tlog"
SITL_VTOL = DATA / "arduplane_quadplane_sitl_vtol.tlog"
#: The engine fails 116.3 s into the real flight (tests/data/README.md).
ALFA_ENGINE_FAILURE_S = 116.3
TOOLS = Path(__file__).resolve().parents[1] / "tools"


def load_tool(name: str):
    """A module of tools/ (not part of the run-time package: the peers' checks, the
    accuracy tables), loaded once under its own name."""
    import importlib.util
    import sys

    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve their types through it
    spec.loader.exec_module(module)
    return module


def pytest_configure(config):
    config.addinivalue_line("markers", "concurrent: an integration test that times nothing, "
                            "run beside other tests (tests/integration/conftest.py)")
    config.addinivalue_line("markers", "alone: an integration test that wants the machine "
                            "to itself (every one not marked concurrent)")
    config.addinivalue_line("markers", "jit: needs numba's JIT (what it compiles, its cache, "
                            "its helpers); make test runs these with SYNTHAIR_KERNELS=jit")


def pytest_runtest_setup(item):
    from synthair_companion import compiled

    if item.get_closest_marker("jit") is not None and compiled.KERNELS != "jit":
        pytest.skip(f"needs numba's JIT, and the kernels here are {compiled.DESCRIPTION} "
                    f"(make test runs these with {compiled.KERNELS_ENV}=jit)")
    if not ALFA.exists():
        raise pytest.UsageError(f"test flight logs not found at {DATA} (tests/data/README.md)")


def fd_jacobian(f, x, h=1e-6):
    """Central finite-difference Jacobian of f at x (the tests' check on every analytic
    Jacobian)."""
    x = np.asarray(x, float)
    f0 = np.asarray(f(x))
    j = np.zeros((f0.size, x.size))
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = h
        j[:, i] = (np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * h)
    return j


@pytest.fixture(scope="session")
def faulty_vsqp(tmp_path_factory):
    """A simulated VSQP flight with a GNSS, an RPM and a pitot fault (exclusions,
    re-admission, a pitot verdict), for the tests that hold the compiled filter step
    equal to the Python one (test_compiled_paths) in each shape of the filter.
    The one fixture of this name: a test module that wants another flight names it
    differently."""
    from synthair_companion.sim import SimConfig, simulate_to_files

    log = tmp_path_factory.mktemp("faulty_vsqp") / "vsqp.tlog"
    simulate_to_files(SimConfig("vsqp-transition", seed=5, duration_s=140.0,
                                faults=["gnss-zero@45/8", "rpm-zero@75/6",
                                        "pitot-drop@100/8"]), log)
    return log


class DefaultFlights:
    """``flights(scenario, seed) -> (tlog, truth CSV)`` of ``SimConfig(scenario,
    seed=seed)`` (every other setting its default), flown on the first call and kept
    under ``root``. The simulator is deterministic by its configuration (test_sim.py).
    Picklable, for a forked pool worker; the files are written under temporary names,
    then renamed."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def __call__(self, scenario: str, seed: int) -> tuple[Path, Path]:
        import fcntl

        from synthair_companion.sim import SimConfig, simulate_to_files

        tlog = self.root / f"{scenario}-{seed}.tlog"
        truth = self.root / f"{scenario}-{seed}.truth.csv"
        # one process flies it, any other (an xdist worker, a pool worker) waits for it
        with open(self.root / f"{scenario}-{seed}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (tlog.exists() and truth.exists()):
                tmp_tlog, tmp_truth = tlog.with_suffix(".part"), truth.with_suffix(".part")
                simulate_to_files(SimConfig(scenario, seed=seed), tmp_tlog, tmp_truth)
                tmp_truth.replace(truth)
                tmp_tlog.replace(tlog)
        return tlog, truth


@pytest.fixture(scope="session")
def default_flight(tmp_path_factory, worker_id) -> DefaultFlights:
    """The default flights, once per run: test_sim_accuracy, test_sim_no_false_alarms
    and test_gnss_isolation fly vsqp-transition seeds 1 and 2 at the defaults. Under
    pytest-xdist the workers share one directory (their base temporary directories'
    parent, this run's), so a flight is flown once whichever worker asks first."""
    if worker_id == "master":
        return DefaultFlights(tmp_path_factory.mktemp("default_flights"))
    root = tmp_path_factory.getbasetemp().parent / "default_flights"
    root.mkdir(exist_ok=True)
    return DefaultFlights(root)


def assert_stays_spd(ekf, rng, steps: int, check_last: int = 0,
                     max_airspeed_mps: float | None = None) -> float:
    """Random predict/update steps on ``ekf`` (attitudes, dt from 4 ms to 0.4 s, the
    quick-convergence gain, 1-7 rows of any H with R from 4e-5 to 100): x and P stay
    finite and P symmetric positive definite, checked every 10th step and on the last
    ``check_last``. ``max_airspeed_mps`` halves the airspeed states beyond it (a filter
    whose transition depends on the airspeed, as the gust states' does, needs it
    plausible). Returns the least eigenvalue seen."""
    from synthair_companion.core.frames import dcm_body_to_ned

    # The draws of rng.uniform(lo, hi) and rng.choice(values[, m]), taken the way
    # numpy's Generator takes them (lo + (hi - lo) * random(); values[integers(0, n)]):
    # the same numbers from the same stream, without choice's list-to-array conversion
    # on every call (about half of the steps' time: 1e5 steps 19.4 -> 10.2 s).
    lo, hi = np.array((-1.0, -0.5, -np.pi)), np.array((1.0, 0.5, np.pi))
    span = hi - lo
    dts, q_scales = np.array([0.004, 0.04, 0.1, 0.4]), np.array([1.0, 100.0])
    h_scales, r_vals = np.array([1e-3, 1.0, 30.0]), np.array([4e-5, 1e-2, 1.0, 100.0])
    i64 = np.int64
    n = ekf.x.shape[0]
    min_eig = float("inf")
    for k in range(steps):
        r_eb = dcm_body_to_ned(*(lo + span * rng.random(3)))
        ekf.predict(dts[rng.integers(0, 4, dtype=i64)], rng.normal(0, 3, 3) + (0, 0, -9.8),
                    tuple(rng.normal(0, 1.0, 3)), r_eb, q_scales[rng.integers(0, 2, dtype=i64)])
        m = rng.integers(1, 8)
        h = rng.normal(0, 1, (m, n))
        h[:, :3] *= h_scales[rng.integers(0, 3, dtype=i64)]
        ekf.update(h, rng.normal(0, 2, m), r_vals[rng.integers(0, 4, size=m, dtype=i64)])
        if max_airspeed_mps is not None and abs(ekf.x[:3]).max() > max_airspeed_mps:
            ekf.x[:3] *= 0.5
        if k % 10 == 0 or k >= steps - check_last:
            P = ekf.P
            assert np.isfinite(P).all() and np.isfinite(ekf.x).all()
            assert np.array_equal(P, P.T)
            e = np.linalg.eigvalsh(P)[0]
            min_eig = min(min_eig, e)
            assert e > 0, f"P lost positive definiteness at step {k}: {e}"
    return min_eig


# ------------------------------------------------------------------ compiled kernels
def _compile_filter() -> None:
    """The tlog scan, the decoder and the filter step (without the monitors)."""
    from synthair_companion.offline import process_tlog
    from synthair_companion.settings.profile import load_profile

    prof = load_profile("kinematic")  # one step function whatever the estimator
    process_tlog(SITL_PLANE, prof, end_s=60.0, keep_results=False, parallel=False)


def _compile_monitors() -> None:
    """The pitot monitor and the innovation detector (each one float64 signature)."""
    from synthair_companion.monitors.config import Criterion, PitotSection
    from synthair_companion.monitors.pitot import PitotMonitor
    from synthair_companion.monitors.sensors import InnovationDetector

    PitotMonitor(PitotSection()).sample(0.0, 20.0, None)
    InnovationDetector(2.0, Criterion(threshold=1.0, time_s=0.2),
                       Criterion(threshold=5.0, time_s=0.1), 5.0).update(0.0, 0.1)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels(worker_id: str) -> None:
    """With a cold numba cache (a fresh clone, or a kernel source changed) compiling
    takes 45-60 s a process, and both pytest-xdist workers would compile everything
    at once. Each worker compiles one half first, holding that half's lock, then takes
    the other half's (which waits, then loads what the other worker cached); then the
    daemon's whole warm-up path (service/warmup.py) loads, so that no test's time limit
    meets a compile. About 1 s with a warm cache."""
    import fcntl
    import os
    import tempfile

    from synthair_companion import compiled
    from synthair_companion.service.warmup import prime_compiled_paths

    if compiled.KERNELS != "jit":  # ahead of time or plain: nothing compiles
        return
    parts = [("filter", _compile_filter), ("monitors", _compile_monitors)]
    k = int(worker_id[2:]) if worker_id[2:].isdigit() else 0
    lock_dir = Path(tempfile.gettempdir())
    for name, part in parts[k % 2:] + parts[:k % 2]:
        tag = Path(os.environ.get("NUMBA_CACHE_DIR", "numba")).name  # numba-<sources>
        with open(lock_dir / f"synthair-compile-{tag}-{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            part()
    prime_compiled_paths()
