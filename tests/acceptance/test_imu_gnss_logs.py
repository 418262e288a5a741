"""Each accelerometer axis against the GNSS (monitors/imu_gnss.py) on the shared real
and SITL logs: healthy, so no axis is named; the SITL plane's noisy GNSS vertical
velocity raises its own z threshold; the 4 Hz SITL VTOL log is never judged (its
sampled accelerometer, integrated at a quarter second, is not the velocity change, and
its 1 mg readings repeat for seconds)."""

from __future__ import annotations

import pytest

from synthair_companion.monitors.runner import MonitoredPipeline
from synthair_companion.offline import process_tlog
from synthair_companion.settings.profile import load_profile
from tests.conftest import ALFA, SITL_PLANE, SITL_QUADPLANE, SITL_VTOL


def _run(tlog, profile):
    prof = load_profile(profile)
    mp = MonitoredPipeline(prof)
    verdicts = []
    fix = mp.imu_gnss.fix

    def traced(*a, **k):
        out = fix(*a, **k)
        if mp.imu_gnss.body_mps2 is not None:
            verdicts.append(mp.imu_gnss.body_mps2)
        return out

    mp.imu_gnss.fix = traced
    process_tlog(tlog, prof, pipeline=mp, parallel=False, keep_results=False)
    return mp, verdicts


@pytest.mark.parametrize("tlog, profile", [(ALFA, "fixedwing"), (SITL_PLANE, "kinematic"),
                                           (SITL_QUADPLANE, "quadplane"),
                                           (SITL_VTOL, "quadplane")])
def test_no_accelerometer_axis_is_named_on_a_healthy_log(tlog, profile):
    mp, verdicts = _run(tlog, profile)
    assert [e for e in mp.events if e.kind == "accel_fault"] == []
    if tlog is SITL_VTOL:
        assert verdicts == []
    else:
        assert len(verdicts) > 500
        worst = [max(abs(v[i]) for v in verdicts) for i in range(3)]
        assert all(w < mp.imu_gnss.threshold(i) for i, w in enumerate(worst)), worst


def test_a_noisy_axis_raises_its_own_threshold():
    """The SITL plane's z: an RMS of about 0.4 m/s^2 learnt quiet, so z's threshold is
    above the 1.5 floor while x and y stay on it."""
    mp, _ = _run(SITL_PLANE, "kinematic")
    thr = [mp.imu_gnss.threshold(i) for i in range(3)]
    assert thr[0] == thr[1] == 1.5 and 1.8 < thr[2] < 4.0, thr
