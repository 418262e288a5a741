"""Typed configuration: files, SYNTHAIR_* environment overrides, check-config."""

from __future__ import annotations

from pathlib import Path

import pytest

from synthair_companion.cli import main
from synthair_companion.settings.profile import load_profile, shipped_profiles
from synthair_companion.settings.service import load_service

CONFIG = Path(__file__).resolve().parents[2] / "config"
EXAMPLES = sorted(p for p in CONFIG.glob("*.toml") if "[vehicle]" not in p.read_text())


def test_every_shipped_profile_loads():
    assert {"vsqp", "quadplane", "fixedwing", "kinematic", "px4-vtol"} <= set(shipped_profiles())
    for name in shipped_profiles():
        load_profile(name)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_every_example_service_config_is_valid(path, capsys):
    assert main(["check-config", str(path)]) == 0
    assert f"{path}: valid" in capsys.readouterr().out


def test_precedence_default_file_environment(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('profile = "vsqp"\n[outputs]\nwind_hz = 4.0\n[monitors.pitot.high]\n'
                 'threshold = 6.0\n')
    env = {"SYNTHAIR_OUTPUTS__WIND_HZ": "5", "SYNTHAIR_ZENOH__ENABLED": "false",
           "SYNTHAIR_MAVLINK__LINKS": '["udpin:127.0.0.1:15000"]'}
    got = load_service(f, env)
    c = got.config
    assert c.outputs.wind_hz == 5.0 and got.sources["outputs.wind_hz"] == "environment"
    assert c.monitors.pitot.high.threshold == 6.0
    assert got.sources["monitors.pitot.high.threshold"] == "file"
    # a partial table keeps the rest of that table's defaults
    assert c.monitors.pitot.high.time_s == 0.25
    assert got.sources["monitors.pitot.high.time_s"] == "default"
    assert c.mavlink.links == ["udpin:127.0.0.1:15000"] and not c.zenoh.enabled
    assert got.profile.vehicle.name == "vsqp"


def test_unknown_names_are_rejected_with_their_path(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text("[outputs]\nairspeed_hzz = 3\n")
    assert main(["check-config", str(f)]) == 2
    assert "outputs.airspeed_hzz" in capsys.readouterr().err
    with pytest.raises(ValueError, match="SYNTHAIR_MAVLNK__LINKS"):
        load_service(None, {"SYNTHAIR_MAVLNK__LINKS": "x"})
    # the test suite's SITL binary shares the prefix and is not a setting
    cfg = load_service(None, {"SYNTHAIR_ARDUPILOT_SITL": "/opt/ardupilot/arduplane"})
    assert cfg == load_service(None, {})
    with pytest.raises(ValueError, match="outputs.wind_hz"):
        load_service(None, {"SYNTHAIR_OUTPUTS__WIND_HZ": "-1"})


def test_a_directory_named_like_a_profile_does_not_hide_it(tmp_path, monkeypatch):
    """``--profile vsqp`` run where ./vsqp is a directory (a results folder, say) loads
    the shipped profile; before, it crashed opening the directory."""
    (tmp_path / "vsqp").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_profile("vsqp") == load_profile(CONFIG / "vsqp.toml")
    with pytest.raises(ValueError, match="not found"):
        load_profile(str(tmp_path))


def test_a_config_stream_table_replaces_the_default_one(tmp_path):
    """[streams] rates in a config are the whole set: the quadplane config's HIGHRES_IMU
    is not requested on top of the default RAW_IMU."""
    from synthair_companion.settings.service import DEFAULT_STREAM_RATES_HZ

    cfg = tmp_path / "svc.toml"
    cfg.write_text("[streams]\nrates = { HIGHRES_IMU = 50.0, ATTITUDE = 50.0 }\n")
    rates = load_service(cfg, environ={}).config.streams.rates
    assert rates == {"HIGHRES_IMU": 50.0, "ATTITUDE": 50.0}
    assert "RAW_IMU" in DEFAULT_STREAM_RATES_HZ
    shipped = load_service(Path(__file__).resolve().parents[2] / "config"
                           / "ardupilot-quadplane-sitl.toml", environ={}).config.streams.rates
    assert "HIGHRES_IMU" in shipped and "RAW_IMU" not in shipped
    # other [streams] keys still merge with their defaults
    cfg.write_text("[streams]\nack_timeout_s = 2.5\n")
    st = load_service(cfg, environ={}).config.streams
    assert st.ack_timeout_s == 2.5 and st.rates == DEFAULT_STREAM_RATES_HZ


def test_the_service_defaults_are_what_process_uses_without_a_config():
    """``synthair process --profile`` reads no service config (commands/process.py): it
    takes the estimator None and the monitors' defaults, which must be the service's."""
    from synthair_companion.monitors.config import MonitorsSection
    from synthair_companion.settings.service import ServiceConfig

    assert ServiceConfig().estimator is None
    assert ServiceConfig().monitors == MonitorsSection()


def test_the_kernels_choice_is_not_a_setting():
    """SYNTHAIR_KERNELS (compiled.py) shares the prefix; it is ignored, not rejected."""
    from synthair_companion.settings.service import environment_overrides

    assert environment_overrides({"SYNTHAIR_KERNELS": "jit"}) == {}
    with pytest.raises(ValueError, match="unknown setting 'kernel'"):
        environment_overrides({"SYNTHAIR_KERNEL": "jit"})
