"""`synthair fit` (issue 19): it recovers a simulated airframe's coefficients, beats the
template on another flight of that airframe, refuses logs it cannot fit, and writes a
profile every command loads."""

from __future__ import annotations

import contextlib
import io
import re
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import ALFA

from synthair_companion.cli import main
from synthair_companion.fitting import FitRefused, coefficients, fit, load_samples
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import load_service
from synthair_companion.sim import SimConfig, simulate_to_files
from synthair_companion.sim.engine import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
from sim_accuracy import evaluate  # noqa: E402

AIRFRAME = 7


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """Airframe 7 flown twice (flight seeds 7 and 57); ``synthair fit`` on the first."""
    d = tmp_path_factory.mktemp("fit")
    for name, seed in (("a", AIRFRAME), ("b", 57)):
        simulate_to_files(SimConfig("vsqp-transition", seed=seed, airframe_seed=AIRFRAME),
                          d / f"{name}.tlog", d / f"{name}.csv")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["fit", str(d / "a.tlog"), "--profile", "vsqp", "--out",
                   str(d / "fitted.toml")])
    return d, rc, out.getvalue()


def test_fit_recovers_the_excited_coefficients_within_10_percent(tmp_path):
    """On a flight whose truth has the model's own structure (the simulator's unmodelled
    effects off), every coefficient the fit vouches for (excited, posterior 1-sigma at
    most 5 %, so 10 % is two sigma) is within 10 % of the truth; the ones not excited
    keep the template's value exactly."""
    cfg = SimConfig("vsqp-transition", seed=AIRFRAME, unmodelled_effects=False)
    simulate_to_files(cfg, tmp_path / "f.tlog", None)
    prof = load_profile("vsqp")
    res = fit(load_samples(tmp_path / "f.tlog", prof)[0], prof)
    truth = {c.name: c.template for c in coefficients(Simulation(cfg).truth_model_section)}
    vouched = 0
    for c, t, sd, e in zip(res.coefficients, res.theta, res.sigma, res.excited, strict=True):
        if not e:
            assert t == 1.0
        elif sd <= 0.05:
            vouched += 1
            assert c.template * t == pytest.approx(truth[c.name], rel=0.10), (c.name, t, sd)
    assert vouched >= 3  # at least the hover thrust, the rotors' drag, the pusher's K1
    assert res.rms["held"]["fitted"] < res.rms["held"]["template"]


def test_fit_prints_each_coefficient_and_the_held_out_score(fitted):
    d, rc, out = fitted
    assert rc == 0, out
    template = {c.name: c.template for c in coefficients(load_profile("vsqp").model)}
    got = {c.name: c.template for c in coefficients(load_profile(str(d / "fitted.toml")).model)}
    excited = [n for n in template
               if re.search(rf"^\s+{re.escape(n)}\s+\S+\s+\S+\s+x", out, re.M)]
    kept = [n for n in template if re.search(rf"^\s+{re.escape(n)}\s.*not excited", out, re.M)]
    assert len(excited) + len(kept) == len(template) and excited, out
    for n in kept:
        assert got[n] == template[n]
    # held out: the fitted force model beats the template and the kinematic estimator
    held = {k: float(v) for k, v in re.findall(
        r"^\s+(kinematic|template|fitted) \S.*?\s+[\d.]+\s+([\d.]+)$", out, re.M)}
    assert held["fitted"] < held["template"] < held["kinematic"], out


def test_fitted_profile_beats_the_template_on_another_flight_of_the_airframe(fitted):
    d, rc, _ = fitted
    assert rc == 0
    b = (d / "b.tlog", d / "b.csv")
    tmpl = evaluate(*b, load_profile("vsqp"), AIRFRAME, "force-model").rms
    fit_ = evaluate(*b, load_profile(str(d / "fitted.toml")), AIRFRAME, "force-model").rms
    assert fit_["forward"] < tmpl["forward"] and fit_["overall"] < tmpl["overall"], (tmpl, fit_)
    assert fit_["forward"] <= 0.9 and fit_["overall"] <= 1.2, fit_


def test_fitted_profile_loads_in_process_evaluate_and_run(fitted, tmp_path):
    d, rc, _ = fitted
    assert rc == 0
    prof = str(d / "fitted.toml")
    doc = tomllib.loads((d / "fitted.toml").read_text())
    assert doc["default_estimator"] == "force-model"
    assert main(["process", str(d / "b.tlog"), "--profile", prof, "--out",
                 str(tmp_path / "b.csv"), "--quiet"]) == 0
    assert main(["evaluate", str(d / "b.tlog"), "--truth", str(d / "b.csv"), "--profile",
                 prof, "--report", str(tmp_path / "rep")]) == 0
    loaded = load_service(Path(prof))  # what `synthair run` and `check-config` load
    assert loaded.profile.model == load_profile(prof).model
    assert main(["check-config", prof]) == 0


def test_fit_refuses_a_flight_without_airspeed(tmp_path, capsys):
    tlog = tmp_path / "hover.tlog"
    simulate_to_files(SimConfig("vsqp-hover-wind", seed=2, wind_mps=1.0, duration_s=90.0),
                      tlog, None)
    assert main(["fit", str(tlog), "--profile", "vsqp", "--out", str(tmp_path / "x.toml"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "cannot fit" in err and "pitot above 5 m/s" in err
    assert not (tmp_path / "x.toml").exists()


def test_fit_refuses_a_log_without_the_models_inputs(tmp_path, capsys):
    """The real fixed-wing flight has no hover rotors, pusher ESC or skew: the VSQP
    template's model is never evaluated on it."""
    assert main(["fit", str(ALFA), "--profile", "vsqp", "--out", str(tmp_path / "x.toml"),
                 "--quiet"]) == 2
    assert "the force model was never evaluated" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_fit_refuses_a_flight_that_excites_nothing(fitted):
    """A prior far tighter than the flight's information: every coefficient's posterior
    is its prior, so nothing is excited."""
    d, _, _ = fitted
    prof = load_profile("vsqp")
    samples, _ = load_samples(d / "a.tlog", prof)
    with pytest.raises(FitRefused, match="excites no coefficient"):
        fit(samples, prof, prior=1e-4)


def test_fit_bad_usage_exits_2(tmp_path, capsys):
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    for args, why in (
        (["--prior", "0"], "--prior must be > 0"),
        (["--hold-out-every", "1"], "--hold-out-every must be 0 (none) or >= 2"),
    ):
        assert main(["fit", str(log), "--profile", "vsqp", "--out", str(tmp_path / "o.toml"),
                     *args]) == 2
        assert why in capsys.readouterr().err
    assert main(["fit", str(log), "--profile", "kinematic", "--out",
                 str(tmp_path / "o.toml")]) == 2
    assert "no [model] section" in capsys.readouterr().err
