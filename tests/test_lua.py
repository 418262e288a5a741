"""tools/ardupilot/synthair_airspeed.lua: syntax (luac -p) and behaviour under a Lua
interpreter with stubbed ArduPilot bindings (tests/lua/), fed with NAMED_VALUE_FLOAT
frames packed by our own encoder. Runs under every interpreter found among lua5.3
(the version ArduPilot embeds) and lua5.4; at least one must be installed
(``apt-get install -y lua5.3``)."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.outputs.mavlink_out import MavlinkPacker, OutputEncoder

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tools" / "ardupilot" / "synthair_airspeed.lua"
STUBS = ROOT / "tests" / "lua" / "ardupilot_stubs.lua"
RUNNER = ROOT / "tests" / "lua" / "run_script.lua"

INTERPRETERS = [
    (lua, luac)
    for lua, luac in (("lua5.3", "luac5.3"), ("lua5.4", "luac5.4"))
    if shutil.which(lua) and shutil.which(luac)
]
if not INTERPRETERS and shutil.which("lua") and shutil.which("luac"):
    INTERPRETERS = [("lua", "luac")]


def test_a_lua_interpreter_is_installed():
    assert INTERPRETERS, "no Lua interpreter: apt-get install -y lua5.3 (or lua5.4)"


@pytest.fixture(params=INTERPRETERS or [None], ids=lambda x: x[0] if x else "none")
def lua(request):
    if request.param is None:
        pytest.fail("no Lua interpreter: apt-get install -y lua5.3 (or lua5.4)")
    return request.param


def test_syntax(lua):
    for path in (SCRIPT, STUBS, RUNNER):
        r = subprocess.run([lua[1], "-p", str(path)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


@dataclass
class Result:
    calls: list[tuple[int, str, float, int]] = field(default_factory=list)
    texts: list[tuple[int, int, str]] = field(default_factory=list)
    params: list[tuple[int, str, float]] = field(default_factory=list)
    end: tuple[int, ...] = ()
    out: str = ""


class Scenario:
    def __init__(self, sysid: int = 1, compid: int = 191) -> None:
        self.lines: list[str] = []
        self.enc = OutputEncoder(boot_time_s=0.0)
        self.packer = MavlinkPacker(sysid, compid)
        self.m = mavlink.MAVLink(None)

    def add(self, line: str) -> Scenario:
        self.lines.append(line)
        return self

    def frame(self, t_ms: int, msg, rx_ms: int | None = None, packer=None) -> Scenario:
        raw = (packer or self.packer).pack(msg)
        return self.add(f"frame {t_ms} {raw.hex()}" + ("" if rx_ms is None else f" {rx_ms}"))

    def nvf(self, t_ms: int, name: str, value: float, **kw) -> Scenario:
        return self.frame(t_ms, self.enc.named_value_float(name, value, t_ms / 1000), **kw)

    def companion(self, t0: int, t1: int, aspd, fault: float = 0.0, sigma: float = 0.5,
                  period: int = 100) -> Scenario:
        """The daemon's 10 Hz set: SYN_ASPD, SYN_ASIG, PITOT_RES, PITOT_FLT."""
        for t in range(t0, t1, period):
            v = aspd(t) if callable(aspd) else aspd
            for msg in self.enc.airdata(t / 1000, v, sigma, v == v, 0.1, fault >= 0.5)[1:]:
                self.frame(t, msg)
        return self

    def run(self, lua, until_ms: int, tmp_path: Path) -> Result:
        path = tmp_path / "scenario.txt"
        path.write_text("\n".join(self.lines + [f"run {until_ms}"]) + "\n")
        r = subprocess.run([lua[0], str(RUNNER), str(STUBS), str(SCRIPT), str(path)],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr + r.stdout
        res = Result(out=r.stdout)
        for line in r.stdout.splitlines():
            w = line.split(" ", 3)
            if w[0] == "CALL":
                c = line.split(" ")
                res.calls.append((int(c[1]), c[2], float(c[3]), int(c[4])))
            elif w[0] == "TEXT":
                res.texts.append((int(w[1]), int(w[2]), w[3]))
            elif w[0] == "PARAM":
                c = line.split(" ")
                res.params.append((int(c[1]), c[2], float(c[3])))
            elif w[0] == "END":
                res.end = tuple(int(x) for x in line.split(" ")[1:])
        assert res.end, r.stdout
        assert not any("internal error" in t for _, _, t in res.texts), res.out
        return res


def aspd_calls(res: Result) -> list[tuple[int, float]]:
    return [(t, v) for t, m, v, _ in res.calls if m == "handle_script_airspeed"]


def test_always_mode_feeds_every_fresh_value_once(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2")
    sc.companion(1000, 3000, lambda t: 15.0 + t / 1000.0)
    res = sc.run(lua, 4000, tmp_path)
    calls = aspd_calls(res)
    assert len(calls) == 20  # one per SYN_ASPD, none repeated
    for k, (t, v) in enumerate(calls):
        t_msg = 1000 + 100 * k
        assert v == pytest.approx(15.0 + t_msg / 1000.0, abs=1e-5)
        assert 0 <= t - t_msg <= 50  # within one script period
    assert all(inst == 1 for *_, inst in res.calls)  # ARSPD2 by default
    assert res.params == []  # "always" never touches ARSPD_PRIMARY
    assert calls[-1][0] < 3000  # the companion stopped: nothing fed after that
    texts = [x[2] for x in res.texts]
    assert texts[0].startswith("SynthAir airspeed") and "mode 2" in texts[0]
    assert any("feeding synthetic airspeed to ARSPD2 (always)" in x for x in texts)
    stopped = [t for t, _, x in res.texts if "stopped feeding" in x]
    assert stopped and 3400 <= stopped[0] <= 3500  # stale after 500 ms


def test_replacement_mode_feeds_only_while_the_pitot_is_failed(lua, tmp_path):
    sc = Scenario()  # defaults: mode 1 (replacement), instance 1
    sc.companion(0, 1000, 20.0, fault=0.0)
    sc.companion(1000, 2000, 18.0, fault=1.0)
    sc.companion(2000, 3000, 21.0, fault=0.0)
    res = sc.run(lua, 3500, tmp_path)
    calls = aspd_calls(res)
    assert len(calls) == 10
    assert all(1000 <= t < 2050 and v == pytest.approx(18.0) for t, v in calls)
    sev = {x[2].split(" (")[0]: x[1] for x in res.texts}
    assert sev["SynthAir: feeding synthetic airspeed to ARSPD2"] == 4  # WARNING
    assert sev["SynthAir: stopped feeding airspeed"] == 5  # NOTICE
    assert any("(pitot OK)" in x[2] for x in res.texts)
    # the synthetic sensor is made primary while fed, and the pitot given back after
    assert [(n, v) for _, n, v in res.params] == [("ARSPD_PRIMARY", 1.0), ("ARSPD_PRIMARY", 0.0)]
    (t_on, *_), (t_off, *_) = res.params
    assert 1000 <= t_on <= 1050 and 2000 <= t_off <= 2050


def test_replacement_without_switching_the_primary(lua, tmp_path):
    sc = Scenario().add("param SYNA_SWITCH 0")
    sc.companion(0, 1000, 18.0, fault=1.0)
    res = sc.run(lua, 1200, tmp_path)
    assert len(aspd_calls(res)) == 10 and res.params == []


def test_stale_fault_flag_stops_the_replacement(lua, tmp_path):
    sc = Scenario()
    sc.companion(0, 1000, 17.0, fault=1.0)
    for t in range(1000, 2500, 100):  # SYN_ASPD goes on, PITOT_FLT no longer comes
        sc.nvf(t, "SYN_ASPD", 17.0)
    res = sc.run(lua, 2600, tmp_path)
    calls = aspd_calls(res)
    assert calls and max(t for t, _ in calls) <= 900 + 500 + 50
    assert any("no fault flag" in x[2] for x in res.texts)
    assert [v for _, _, v in res.params] == [1.0, 0.0]  # primary restored when stale


def test_old_data_invalid_values_and_strangers_are_not_fed(lua, tmp_path):
    other = MavlinkPacker(1, 1)  # the autopilot's own component
    foreign = MavlinkPacker(2, 191)  # another vehicle's companion
    sc = Scenario().add("param SYNA_MODE 2")
    sc.nvf(100, "SYN_ASPD", 11.0, packer=other)
    sc.nvf(200, "SYN_ASPD", 12.0, packer=foreign)
    sc.nvf(300, "SYN_ASPD", float("nan"))  # estimate not valid
    sc.nvf(400, "SYN_ASPD", -3.0)
    sc.nvf(500, "SYN_ASPD_X"[:10], 13.0)  # another name
    sc.nvf(1600, "SYN_ASPD", 14.0, rx_ms=1000)  # received 600 ms before the script saw it
    sc.frame(700, sc.m.heartbeat_encode(18, 8, 0, 0, 4, 3))  # not registered: never queued
    sc.nvf(2000, "SYN_ASPD", 15.0)  # the one good value
    res = sc.run(lua, 2200, tmp_path)
    assert [v for _, v in aspd_calls(res)] == [15.0]
    assert res.end[3] == 1  # the heartbeat was not delivered to the script


def test_sigma_check_and_parameters_override_constants(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2").add("param SYNA_MAX_SIG 2")
    sc.add("param SYNA_COMPID 0")
    sc.companion(0, 500, 19.0, sigma=0.8)
    sc.companion(500, 1000, 19.5, sigma=3.0)  # too uncertain: refused
    sc.nvf(1100, "SYN_ASPD", 20.0, packer=MavlinkPacker(1, 42))  # any component now
    res = sc.run(lua, 1300, tmp_path)
    calls = aspd_calls(res)
    assert [v for _, v in calls] == [19.0] * 5  # 20.0 came without a fresh SYN_ASIG <= 2
    # SYNA_INST 0 on a vehicle whose ARSPD_TYPE is not 20: told once, nothing fed
    sc0 = Scenario().add("param SYNA_MODE 2").add("param SYNA_INST 0")
    sc0.companion(0, 500, 19.0)
    res0 = sc0.run(lua, 600, tmp_path)
    assert aspd_calls(res0) == []
    assert [x[2] for x in res0.texts if "no airspeed backend" in x[2]] == [
        "SynthAir: no airspeed backend 0; set ARSPD_TYPE=20"
    ]


def test_backend_appearing_late_and_mavlink2_1_layout(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2").add("layout 299").add("backend_from 450")
    sc.companion(0, 1000, 22.0)
    res = sc.run(lua, 1100, tmp_path)
    calls = aspd_calls(res)
    assert len(calls) == 5 and calls[0][0] >= 500  # fed once the backend exists
    warn = [x for x in res.texts if "no airspeed backend 1" in x[2]]
    assert len(warn) == 1  # warned once, not every 50 ms


def test_off_and_sysid_filter(lua, tmp_path):
    off = Scenario().add("param SYNA_MODE 0")
    off.companion(0, 1000, 20.0, fault=1.0)
    assert aspd_calls(off.run(lua, 1100, tmp_path)) == []
    other_vehicle = Scenario(sysid=1).add("param SYNA_MODE 2").add("sysid 3")
    other_vehicle.companion(0, 1000, 20.0)
    assert aspd_calls(other_vehicle.run(lua, 1100, tmp_path)) == []


def test_malformed_message_does_not_kill_the_script(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2")
    sc.add("struct 100 fdfd")  # far too short for a mavlink_message_t
    sc.add(f"struct 150 {'00' * 40}")  # 40 bytes: header fields only, no payload
    sc.companion(200, 700, 16.0)
    res = sc.run(lua, 800, tmp_path)
    assert len(aspd_calls(res)) == 5
