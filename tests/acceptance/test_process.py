"""`synthair process` on the shared logs: the output contract and the accuracy figures."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import ALFA, ALFA_ENGINE_FAILURE_S, SITL_QUADPLANE, SITL_VTOL

from synthair_companion.cli import main
from synthair_companion.evaluation.metrics import error_stats, wind_triangle_airspeed
from synthair_companion.mavlink.tlog import iter_tlog
from synthair_companion.offline import process_tlog
from synthair_companion.outputs.csv_writer import CONTRACT_COLUMNS
from synthair_companion.settings.profile import load_profile


@pytest.fixture(scope="module")
def alfa_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("alfa")
    out, ev = d / "out.csv", d / "events.jsonl"
    rc = main(["process", str(ALFA), "--profile", "kinematic", "--end",
               str(ALFA_ENGINE_FAILURE_S), "--out", str(out), "--events", str(ev), "--quiet"])
    assert rc == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    return rows, ev.read_text().splitlines()


def test_csv_contract_header_units_and_time_base(alfa_csv):
    rows, _ = alfa_csv
    header = list(rows[0].keys())
    assert tuple(header[: len(CONTRACT_COLUMNS)]) == CONTRACT_COLUMNS
    recs = list(iter_tlog(ALFA))
    first = recs[0].rx_s
    rx_times = {round(r.rx_s, 6) for r in recs}
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    assert first <= t[0] and t[-1] <= first + ALFA_ENGINE_FAILURE_S + 0.2
    # t_s is the record timestamp of the sample that produced the row
    assert all(round(x, 6) in rx_times for x in t[:200])
    aspd = np.array([float(r["airspeed_mps"]) for r in rows])
    assert 5 < np.median(aspd) < 30  # m/s, not knots or cm/s
    for r in rows:
        assert r["pitot_fault"] in ("0", "1") and r["gnss_fault"] in ("0", "1")
        for c in ("airspeed_mps", "airspeed_sigma_mps", "wind_n_mps", "alpha_deg", "beta_deg"):
            assert math.isfinite(float(r[c]))


def test_real_flight_kinematic_accuracy_and_no_false_alarm(alfa_csv):
    """Issue 2 acceptance: from 20 s to the engine failure, RMS <= 1.66 m/s against the
    pitot TAS (SCALED_PRESSURE with AIRSPEED_AUTOCAL ratio and EAS2TAS)."""
    rows, events = alfa_csv
    t0 = next(iter_tlog(ALFA)).rx_s
    sel = [r for r in rows if 20.0 <= float(r["t_s"]) - t0 <= ALFA_ENGINE_FAILURE_S]
    est = np.array([float(r["airspeed_mps"]) for r in sel])
    pit = np.array([float(r["airspeed_meas_mps"]) for r in sel])
    st = error_stats(est, pit)
    assert st.n > 900
    assert st.rms <= 1.66, st
    assert not any(json.loads(e)["kind"] == "pitot_fault" for e in events)
    assert all(r["pitot_fault"] == "0" for r in rows)


def test_ardupilot_reference_reproduces_the_published_figures():
    """|v_gps - wind_AP| against the pitot: 1.29 m/s on 20-116.3 s (data README)."""
    run = process_tlog(ALFA, load_profile("kinematic"), end_s=ALFA_ENGINE_FAILURE_S)
    ok = [i for i, (w, g) in enumerate(zip(run.reference_wind, run.ground_velocity, strict=True))
          if w is not None and g is not None and run.results[i].t_s - run.log_start_rx_s >= 20]
    ap = wind_triangle_airspeed(np.array([run.ground_velocity[i] for i in ok]),
                                np.array([run.reference_wind[i] for i in ok]))
    pit = np.array([run.results[i].pitot_tas_mps for i in ok])
    assert abs(error_stats(ap, pit).rms - 1.29) < 0.05


def test_process_summary_prints_ours_and_ardupilot_side_by_side(tmp_path, capsys):
    rc = main(["process", str(ALFA), "--end", "60", "--out", str(tmp_path / "o.csv")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "synthetic airspeed vs pitot TAS: RMS" in out
    assert "ArduPilot |v_gps - wind| vs pitot (same window): RMS" in out


@pytest.mark.parametrize("log", [SITL_QUADPLANE, SITL_VTOL], ids=["wind4", "vtol"])
def test_quadplane_profile_runs_through_every_phase_without_nan(log):
    prof = load_profile("quadplane")
    run = process_tlog(log, prof, "force-model")
    flight_s = run.results[-1].t_s - run.results[0].t_s
    rate = len(run.results) / flight_s
    assert flight_s > 150 and rate > 3.5  # the VTOL log streams at about 4 Hz
    for r in run.results:
        assert math.isfinite(r.airspeed_mps) and math.isfinite(r.airspeed_sigma_mps)
        assert all(math.isfinite(x) for x in (*r.wind_ned_mps, r.alpha_deg, r.beta_deg))
    used = {n for r in run.results for n in r.used}
    assert {"accel_x", "accel_z", "gnss_n"} <= used
    if log == SITL_QUADPLANE:  # the truth labels the phases
        truth = np.genfromtxt(str(log).replace(".tlog", ".truth.csv"), delimiter=",",
                              names=True, dtype=None, encoding=None)
        t = np.array([r.rx_s for r in run.results])
        ph = np.array(truth["phase"])[np.clip(np.searchsorted(truth["t_s"], t), 0,
                                               len(truth) - 1)]
        for p in ("hover", "transition", "forward"):
            assert (ph == p).sum() > 50, p


def test_bad_usage_exits_2_with_a_reason(tmp_path, capsys):
    assert main(["process", str(tmp_path / "missing.tlog"), "--out", str(tmp_path / "x")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nname = "x"\nmass_kg = -1\n')
    assert main(["process", str(ALFA), "--config", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "vehicle.mass_kg" in err


def test_csv_blocks_are_identical_to_the_general_row():
    """CsvWriter writes blocks of rows, a format string per row; the text must equal
    csv.writer(row()) on every row of a real flight and on rows with missing,
    non-finite, large, comma or percent fields, in blocks of any size."""
    import dataclasses
    import io

    from synthair_companion.outputs import csv_writer
    from synthair_companion.outputs.csv_writer import CsvWriter, row

    run = process_tlog(SITL_QUADPLANE, load_profile("quadplane"), "force-model",
                       parallel=False)
    results = list(run.results[::3])
    r0 = results[len(results) // 2]
    results += [
        dataclasses.replace(r0, pitot_tas_mps=None),
        dataclasses.replace(r0, alpha_deg=float("nan")),
        dataclasses.replace(r0, wind_var=(0.1, float("inf"), 0.2)),
        dataclasses.replace(r0, inputs=dataclasses.replace(r0.inputs, skew_rad=None)),
        dataclasses.replace(r0, inputs=None),
        dataclasses.replace(r0, faults={"pitot_fault": 1, "gnss_fault": True}),
        dataclasses.replace(r0, used=("a,b",)),
        dataclasses.replace(r0, used=()),
        dataclasses.replace(r0, airspeed_mps=-0.0, beta_deg=-1e-9),
    ]
    expected = io.StringIO()
    ref = csv.writer(expected, lineterminator="\n")
    ref.writerow(csv_writer.COLUMNS)
    for res in results:
        ref.writerow(row(res))
    big = [dataclasses.replace(r0, wind_var=(1e12, 0.1, 0.2), used=("100%",))]
    ref.writerow(row(big[0]))
    for block in (1, 7, 512):
        buf = io.StringIO()
        w = CsvWriter(buf, block_rows=block)
        for res in results + big:
            w.write(res)
        w.flush()
        assert w.rows == len(results) + 1
        assert buf.getvalue() == expected.getvalue(), block
