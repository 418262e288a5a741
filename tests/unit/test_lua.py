"""tools/ardupilot/synthair_airspeed.lua: syntax (luac -p) and behaviour under a Lua
interpreter with stubbed ArduPilot bindings (tests/lua/), fed with NAMED_VALUE_FLOAT
frames packed by our own encoder. Every binding call is checked (by the stubs at run
time, and statically on the script text) against tests/lua/api_signatures.txt,
transcribed from ArduPilot's docs.lua -- except mavlink:init, whose argument order
follows lua_mavlink_init() in lua_bindings.cpp (queue depth FIRST), the other way
round from the docs.lua parameter names. Runs under every interpreter found among
lua5.3 (the version ArduPilot embeds) and lua5.4; at least one must be installed
(``apt-get install -y lua5.3``)."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import MavlinkPacker, OutputEncoder

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "ardupilot" / "synthair_airspeed.lua"
STUBS = ROOT / "tests" / "lua" / "ardupilot_stubs.lua"
RUNNER = ROOT / "tests" / "lua" / "run_script.lua"
SIGNATURES = ROOT / "tests" / "lua" / "api_signatures.txt"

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
    params: list[tuple[int, str, float]] = field(default_factory=list)  # the script's
    errors: list[str] = field(default_factory=list)  # STUBERROR lines: binding misuse
    end: tuple[int, ...] = ()  # t, calls, texts, dropped (queue full), not registered
    out: str = ""

    @property
    def dropped(self) -> int:
        return self.end[3]

    @property
    def unregistered(self) -> int:
        return self.end[4]


def run_lua(lua, script_text: str | None, lines: list[str], tmp_path: Path,
            name: str = "scenario.txt") -> subprocess.CompletedProcess:
    """The runner on the real script (or on ``script_text``) and a scenario."""
    script = SCRIPT
    if script_text is not None:
        script = tmp_path / "script.lua"
        script.write_text(script_text)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return subprocess.run([lua[0], str(RUNNER), str(STUBS), str(script), str(path)],
                          capture_output=True, text=True, timeout=30)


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
                  period: int = 100, packer=None) -> Scenario:
        """The daemon's 10 Hz set: SYN_ASPD, SYN_ASIG, PITOT_RES, PITOT_FLT."""
        for t in range(t0, t1, period):
            v = aspd(t) if callable(aspd) else aspd
            s = sigma(t) if callable(sigma) else sigma
            for msg in self.enc.airdata(t / 1000, v, s, v == v, 0.1, fault >= 0.5)[1:]:
                self.frame(t, msg, packer=packer)
        return self

    def run(self, lua, until_ms: int, tmp_path: Path, script_text: str | None = None) -> Result:
        r = run_lua(lua, script_text, self.lines + [f"run {until_ms}"], tmp_path)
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
            elif w[0] == "STUBERROR":
                res.errors.append(line)
            elif w[0] == "END":
                res.end = tuple(int(x) for x in line.split(" ")[1:])
        assert res.end, r.stdout
        # a binding misused (wrong arguments, unlisted, text too long) is a Lua error the
        # script's pcall turns into "SynthAir: error: ..."; neither may happen
        assert res.errors == [], res.out
        assert not any("SynthAir: error" in t for _, _, t in res.texts), res.out
        return res


def aspd_calls(res: Result) -> list[tuple[int, float]]:
    return [(t, v) for t, m, v, _ in res.calls if m == "handle_script_airspeed"]


def texts(res: Result) -> list[str]:
    return [x[2] for x in res.texts]


def param_seq(res: Result) -> list[tuple[str, float]]:
    return [(n, v) for _, n, v in res.params]


# -- feeding ---------------------------------------------------------------------------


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
    assert res.params == []  # "always" never touches a parameter
    assert calls[-1][0] < 3000  # the companion stopped: nothing fed after that
    assert texts(res)[0] == "SynthAir airspeed 1.1: mode 2, ARSPD2"
    assert "SynthAir: feeding ARSPD2 (always)" in texts(res)
    stopped = [(t, x) for t, _, x in res.texts if "stopped feeding" in x]
    assert stopped == [(stopped[0][0], "SynthAir: stopped feeding (companion data stale)")]
    assert 3400 <= stopped[0][0] <= 3500  # stale after 500 ms


def test_the_companion_rate_loses_no_message(lua, tmp_path):
    """The daemon's 10 Hz set of 4 NAMED_VALUE_FLOAT, all arriving in the same
    millisecond, read every 50 ms: the queue (RX_QUEUE_LENGTH) holds them all."""
    sc = Scenario()  # replacement: needs every PITOT_FLT as well as every SYN_ASPD
    sc.companion(0, 5000, lambda t: 18.0 + (t % 700) / 100.0, fault=1.0)
    res = sc.run(lua, 5200, tmp_path)
    assert res.dropped == 0 and res.unregistered == 0
    calls = aspd_calls(res)
    assert [round(v, 4) for _, v in calls] == [
        round(18.0 + (t % 700) / 100.0, 4) for t in range(0, 5000, 100)
    ]  # every SYN_ASPD fed, once, in order


OLD_INIT = "mavlink:init(1, 20)"  # before the fix; also the docs.lua parameter order


def test_the_old_mavlink_init_order_would_drop_the_companion_data(lua, tmp_path):
    """mavlink:init(1, 20) is a queue of ONE message (lua_mavlink_init reads the queue
    depth first), so of each burst of 4 NAMED_VALUE_FLOAT only SYN_ASPD survives:
    PITOT_FLT never arrives and the replacement never feeds; with SYNA_MAX_SIG the
    SYN_ASIG is lost too. The fixed call on the same data: see the test above."""
    text = SCRIPT.read_text()
    assert text.count("mavlink:init(RX_QUEUE_LENGTH, NUM_RX_MSGID)") == 1
    old = text.replace("mavlink:init(RX_QUEUE_LENGTH, NUM_RX_MSGID)", OLD_INIT)
    sc = Scenario()
    sc.companion(0, 5000, 18.0, fault=1.0)
    res = sc.run(lua, 5200, tmp_path, script_text=old)
    assert res.dropped == 3 * 50  # SYN_ASIG, PITOT_RES, PITOT_FLT of every set
    assert aspd_calls(res) == []  # all 50 SYN_ASPD lost to the replacement
    new = sc.run(lua, 5200, tmp_path)
    assert new.dropped == 0 and len(aspd_calls(new)) == 50
    # always mode with a sigma limit: the same loss
    sig = Scenario().add("param SYNA_MODE 2").add("param SYNA_MAX_SIG 2")
    sig.companion(0, 2000, 18.0)
    assert aspd_calls(sig.run(lua, 2200, tmp_path, script_text=old)) == []
    assert len(aspd_calls(sig.run(lua, 2200, tmp_path))) == 20


def test_replacement_mode_feeds_only_while_the_pitot_is_failed(lua, tmp_path):
    sc = Scenario()  # defaults: mode 1 (replacement), instance 1
    sc.companion(0, 1000, 20.0, fault=0.0)
    sc.companion(1000, 2000, 18.0, fault=1.0)
    sc.companion(2000, 3000, 21.0, fault=0.0)
    res = sc.run(lua, 3500, tmp_path)
    calls = aspd_calls(res)
    assert len(calls) == 10
    assert all(1000 <= t < 2050 and v == pytest.approx(18.0) for t, v in calls)
    assert [(sev, x) for _, sev, x in res.texts] == [
        (6, "SynthAir airspeed 1.1: mode 1, ARSPD2"),
        (4, "SynthAir: feeding ARSPD2 (pitot failed)"),  # WARNING
        (4, "SynthAir: ARSPD_PRIMARY 0 -> 1 (synthetic)"),
        (5, "SynthAir: stopped feeding (pitot OK)"),  # NOTICE
        (5, "SynthAir: ARSPD_PRIMARY back to 0"),
    ]
    # the synthetic sensor is switched in while fed (ARSPD2_USE preset 0, the
    # recommended configuration) and the pitot given back after
    assert param_seq(res) == [("ARSPD2_USE", 1), ("ARSPD_PRIMARY", 1),
                              ("ARSPD_PRIMARY", 0), ("ARSPD2_USE", 0)]
    t_on = [t for t, *_ in res.params[:2]]
    t_off = [t for t, *_ in res.params[2:]]
    assert all(1000 <= t <= 1050 for t in t_on) and all(2000 <= t <= 2050 for t in t_off)


def test_replacement_sets_a_use_cleared_by_the_health_check_again(lua, tmp_path):
    """ArduPilot's health check sets ARSPDn_USE=0 mid-fault (setparam, as the firmware
    would, not through param:set): the next feed sets it to 1 again with a WARNING, and
    the end of the fault restores the configured 0."""
    sc = Scenario().add("setparam 1520 ARSPD2_USE 0")
    sc.companion(1000, 3000, 18.0, fault=1.0)
    sc.companion(3000, 3500, 20.0, fault=0.0)
    res = sc.run(lua, 3600, tmp_path)
    assert param_seq(res) == [("ARSPD2_USE", 1), ("ARSPD_PRIMARY", 1),
                              ("ARSPD2_USE", 1),  # set again
                              ("ARSPD_PRIMARY", 0), ("ARSPD2_USE", 0)]
    again = res.params[2][0]
    assert 1520 < again <= 1600 + 50  # at the first feed after it was cleared
    warn = [(t, sev) for t, sev, x in res.texts if x == "SynthAir: ARSPD2_USE was cleared, set 1"]
    assert warn == [(again, 4)]
    assert len(aspd_calls(res)) == 20  # feeding went on throughout


def test_replacement_leaves_a_use_already_set_and_restores_only_what_differs(lua, tmp_path):
    sc = Scenario().add("apparam ARSPD2_USE 1")
    sc.companion(0, 1000, 18.0, fault=1.0)
    res = sc.run(lua, 1600, tmp_path)
    assert param_seq(res) == [("ARSPD_PRIMARY", 1), ("ARSPD_PRIMARY", 0)]
    # already primary: nothing switched, nothing restored
    sc1 = Scenario().add("apparam ARSPD_PRIMARY 1").add("apparam ARSPD2_USE 1")
    sc1.companion(0, 1000, 18.0, fault=1.0)
    res1 = sc1.run(lua, 1600, tmp_path)
    assert res1.params == [] and len(aspd_calls(res1)) == 10
    assert not any("ARSPD_PRIMARY" in x for x in texts(res1))


def test_replacement_on_instance_0_switches_arspd_use(lua, tmp_path):
    sc = Scenario().add("param SYNA_INST 0").add("backends 0 1")
    sc.add("apparam ARSPD_USE 0").add("apparam ARSPD_PRIMARY 1").add("apparam ARSPD2_USE 1")
    sc.add("setparam 1350 ARSPD_USE 0")
    sc.companion(1000, 2000, 18.0, fault=1.0)
    res = sc.run(lua, 2700, tmp_path)
    assert all(inst == 0 for *_, inst in res.calls) and len(res.calls) == 10
    assert param_seq(res) == [("ARSPD_USE", 1), ("ARSPD_PRIMARY", 0), ("ARSPD_USE", 1),
                              ("ARSPD_PRIMARY", 1), ("ARSPD_USE", 0)]
    assert [x for x in texts(res) if "ARSPD" in x] == [
        "SynthAir airspeed 1.1: mode 1, ARSPD1",
        "SynthAir: feeding ARSPD1 (pitot failed)",
        "SynthAir: ARSPD_PRIMARY 1 -> 0 (synthetic)",
        "SynthAir: ARSPD_USE was cleared, set 1",
        "SynthAir: ARSPD_PRIMARY back to 1",
    ]


def test_changing_syna_inst_mid_fault_restores_the_sensor_that_was_switched_in(lua, tmp_path):
    sc = Scenario().add("backends 0 1").add("setparam 1500 SYNA_INST 0")
    sc.companion(1000, 3000, 18.0, fault=1.0)
    res = sc.run(lua, 4000, tmp_path)
    # today: ... ("ARSPD_PRIMARY", 0), ("ARSPD_USE", 0): the pitot's USE cleared, and
    # ARSPD2_USE left at 1
    assert ("ARSPD_USE", 0) not in param_seq(res)
    assert param_seq(res)[-1] == ("ARSPD2_USE", 0)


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
    assert "SynthAir: stopped feeding (no fault flag)" in texts(res)
    # switched in, then everything put back when the flag went stale
    assert param_seq(res) == [("ARSPD2_USE", 1), ("ARSPD_PRIMARY", 1),
                              ("ARSPD_PRIMARY", 0), ("ARSPD2_USE", 0)]


@pytest.mark.parametrize("why", ["companion data stale", "estimate not valid",
                                 "sigma too large", "SYNA_MODE off"])
def test_every_stop_reason_is_told_and_restores_the_parameters(lua, tmp_path, why):
    sc = Scenario().add("param SYNA_MAX_SIG 2")
    sc.companion(0, 1000, 18.0, fault=1.0)
    if why == "companion data stale":  # PITOT_FLT goes on, SYN_ASPD no longer comes
        for t in range(1000, 2500, 100):
            sc.nvf(t, "PITOT_FLT", 1.0)
    elif why == "estimate not valid":
        sc.companion(1000, 2500, float("nan"), fault=1.0)
    elif why == "sigma too large":
        sc.companion(1000, 2500, 18.0, fault=1.0, sigma=3.0)
    else:
        sc.companion(1000, 2500, 18.0, fault=1.0)
        sc.add("setparam 1000 SYNA_MODE 0")  # the pilot turns it off
    res = sc.run(lua, 2600, tmp_path)
    assert max(t for t, _ in aspd_calls(res)) < 1000
    stopped = [(sev, x) for _, sev, x in res.texts if "stopped" in x]
    assert stopped == [(5, f"SynthAir: stopped feeding ({why})")]
    assert param_seq(res)[2:] == [("ARSPD_PRIMARY", 0), ("ARSPD2_USE", 0)]


def test_every_text_fits_one_statustext(lua, tmp_path):
    """gcs:send_text in the stubs fails on more than 50 characters (STATUSTEXT.text is
    char[50]); the script must not have to cut its own texts either: the longest ones
    arrive whole."""
    sc = Scenario().add("param SYNA_INST 0").add("param SYNA_MODE 2")
    sc.companion(0, 500, 18.0)
    res = sc.run(lua, 1200, tmp_path)
    assert "SynthAir: no backend 0; set ARSPD_TYPE=20" in texts(res)
    assert all(len(x) <= 50 for x in texts(res))
    assert len("SynthAir: stopped feeding (companion data stale)") <= 50
    long = 'gcs:send_text(6, string.rep("x", 51))\nreturn function() end, 1000\n'
    r = run_lua(lua, long, ["run 10"], tmp_path)
    assert r.returncode != 0 and "STATUSTEXT longer than 50" in r.stdout
    ok = 'gcs:send_text(6, string.rep("x", 50))\nreturn function() end, 1000\n'
    assert run_lua(lua, ok, ["run 10"], tmp_path).returncode == 0


# -- EAS2TAS ---------------------------------------------------------------------------


def test_the_backend_gets_equivalent_airspeed(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2").add("eas2tas 1.035")
    sc.companion(0, 500, 20.0)
    res = sc.run(lua, 600, tmp_path)
    assert [v for _, v in aspd_calls(res)] == pytest.approx([20.0 / 1.035] * 5, abs=2e-6)
    default = Scenario().add("param SYNA_MODE 2")
    default.companion(0, 500, 20.0)
    assert [v for _, v in aspd_calls(default.run(lua, 600, tmp_path))] == [20.0] * 5


@pytest.mark.parametrize("k", ["nil", "nan", "5", "0.2", "-1"])
def test_an_unusable_eas2tas_falls_back_to_the_true_airspeed(lua, tmp_path, k):
    sc = Scenario().add("param SYNA_MODE 2").add(f"eas2tas {k}")
    sc.companion(0, 500, 20.0)
    assert [v for _, v in aspd_calls(sc.run(lua, 600, tmp_path))] == [20.0] * 5


# -- filtering -------------------------------------------------------------------------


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
    assert res.unregistered == 1 and res.dropped == 0  # the heartbeat never reached it


@pytest.mark.parametrize("name", ["MAV_SYSID", "SYSID_THISMAV"])
def test_sysid_filter_with_either_parameter_name(lua, tmp_path, name):
    """MAV_SYSID (4.7+) or SYSID_THISMAV (older): whichever the firmware has."""
    own = Scenario(sysid=3).add("param SYNA_MODE 2").add(f"sysid_param {name}").add("sysid 3")
    own.companion(0, 500, 20.0)
    own.companion(500, 1000, 25.0, packer=MavlinkPacker(1, 191))  # another vehicle's
    res = own.run(lua, 1100, tmp_path)
    assert [v for _, v in aspd_calls(res)] == [20.0] * 5


def test_without_a_sysid_parameter_the_filter_is_off(lua, tmp_path):
    sc = Scenario(sysid=7).add("param SYNA_MODE 2").add("sysid_param none")
    sc.companion(0, 500, 20.0)
    assert len(aspd_calls(sc.run(lua, 600, tmp_path))) == 5


def test_off(lua, tmp_path):
    off = Scenario().add("param SYNA_MODE 0")
    off.companion(0, 1000, 20.0, fault=1.0)
    res = off.run(lua, 1100, tmp_path)
    assert aspd_calls(res) == [] and res.params == []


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
    assert [x for x in texts(res0) if "no backend" in x] == [
        "SynthAir: no backend 0; set ARSPD_TYPE=20"
    ]


def test_backend_appearing_late_and_mavlink2_1_layout(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2").add("layout 299").add("backend_from 450")
    sc.companion(0, 1000, 22.0)
    res = sc.run(lua, 1100, tmp_path)
    calls = aspd_calls(res)
    assert len(calls) == 5 and calls[0][0] >= 500  # fed once the backend exists
    warn = [x for x in texts(res) if "no backend 1" in x]
    assert warn == ["SynthAir: no backend 1; set ARSPD2_TYPE=20"]  # once, not every 50 ms


def test_malformed_message_does_not_kill_the_script(lua, tmp_path):
    sc = Scenario().add("param SYNA_MODE 2")
    sc.add("struct 100 fdfd")  # far too short for a mavlink_message_t
    sc.add(f"struct 150 {'00' * 40}")  # 40 bytes: header fields only, no payload
    sc.companion(200, 700, 16.0)
    res = sc.run(lua, 800, tmp_path)
    assert len(aspd_calls(res)) == 5


# -- the stubs follow the C bindings ---------------------------------------------------


TINY_END = "\nreturn function() end, 1000\n"


@pytest.mark.parametrize("call, error", [
    ("mavlink:init(26, 1)", "out of range 0..25"),
    ("mavlink:init(20, 26)", "out of range 0..25"),
    ("mavlink:init(-1, 1)", "out of range 0..25"),
    ("mavlink:init(2.5, 1)", "integer expected"),
    ("mavlink:init(20)", "takes 2..2 arguments"),
    ("mavlink:init(20, 1)\nmavlink:register_rx_msgid(251)\nmavlink:register_rx_msgid(0)",
     "no registrations free"),
    ("mavlink:receive_chan()", "RX not initialized"),
    ("ahrs:get_EAS2TAS(1)", "takes 0..0 arguments"),
    ("gcs:send_text('x', 6)", "argument 1: integer expected"),
    ("airspeed:get_backend(1):handle_script_temperature(20)", "not in api_signatures.txt"),
    ("ahrs.get_EAS2TAS()", "must be called with ':'"),
])
def test_stub_bindings_refuse_what_ardupilot_refuses(lua, tmp_path, call, error):
    r = run_lua(lua, call + TINY_END, ["run 10"], tmp_path)
    assert r.returncode != 0 and error in r.stdout, r.stdout + r.stderr


def test_stub_mavlink_queue_depth_is_the_first_argument(lua, tmp_path):
    text = ("mavlink:init(3, 1)\nassert(mavlink:register_rx_msgid(251))\n"
            "assert(mavlink:register_rx_msgid(251) == false)\n"
            "return function()\n  local n = 0\n"
            "  while mavlink:receive_chan() do n = n + 1 end\n"
            "  gcs:send_text(6, 'got ' .. n)\n  return nil\nend, 100\n")
    sc = Scenario()
    for k in range(5):
        sc.nvf(50, "SYN_ASPD", float(k))
    r = run_lua(lua, text, sc.lines + ["run 200"], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "TEXT 100 6 got 3" in r.stdout and r.stdout.splitlines()[-1].endswith(" 2 0")


# -- API signatures ---------------------------------------------------------------------

LUA_BUILTINS = {
    "assert", "error", "ipairs", "pairs", "pcall", "xpcall", "select", "tonumber",
    "tostring", "type", "setmetatable", "getmetatable", "rawget", "rawset", "rawequal",
    "rawlen", "next", "unpack", "require",
}  # print is an ArduPilot binding, so not here
LUA_LIBS = {"string", "math", "table", "utf8", "coroutine", "os", "io"}
STRING_METHODS = {"byte", "find", "format", "gmatch", "gsub", "len", "lower", "match",
                  "rep", "reverse", "sub", "unpack", "upper"}
KEYWORDS = {"and", "break", "do", "else", "elseif", "end", "false", "for", "function",
            "goto", "if", "in", "local", "nil", "not", "or", "repeat", "return", "then",
            "true", "until", "while"}


@dataclass
class Signature:
    binding: str
    min_args: int
    max_args: int
    returns: str
    source: str


def load_signatures(path: Path = SIGNATURES) -> dict[str, Signature]:
    out = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        binding, params, returns, source = (x.strip() for x in line.split(";", 3))
        args = [p.strip() for p in params.split(",") if p.strip()]
        for p in args:
            assert re.fullmatch(r"\w+\??:[\w|]+", p), f"bad parameter {p!r} in {line!r}"
        required = [p for p in args if "?:" not in p]
        assert args[: len(required)] == required, f"optional parameters last: {line!r}"
        name = binding.split(":")[-1]
        assert re.match(rf"function [\w.:]*\b{name}\(", source), f"bad source: {line!r}"
        out[binding] = Signature(binding, len(required), len(args), returns, source)
    return out


def strip_lua(text: str) -> str:
    """The script with comments removed and every string literal replaced by "", so
    that what is left is calls, names and punctuation."""
    out, i, n = [], 0, len(text)
    while i < n:
        if text.startswith("--", i):
            m = re.match(r"--\[(=*)\[", text[i:])
            if m:
                close = "]" + m.group(1) + "]"
                j = text.index(close, i + m.end()) + len(close)
                out.append("\n" * text.count("\n", i, j))  # keep the line numbers
                i = j
            else:
                j = text.find("\n", i)
                i = n if j < 0 else j
            continue
        m = re.match(r"\[(=*)\[", text[i:])
        if m:
            close = "]" + m.group(1) + "]"
            j = text.index(close, i + m.end()) + len(close)
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j
            continue
        c = text[i]
        if c in "\"'":
            j = i + 1
            while text[j] != c:
                j += 2 if text[j] == "\\" else 1
            i = j + 1
            out.append('""')
            continue
        out.append(c)
        i += 1
    return "".join(out)


def count_args(code: str, open_paren: int) -> int:
    depth, commas, j = 0, 0, open_paren
    while True:
        c = code[j]
        if c in "([{":
            depth += 1
        elif c in ")]}":
            depth -= 1
            if depth == 0:
                break
        elif c == "," and depth == 1:
            commas += 1
        j += 1
    inner = code[open_paren + 1 : j].strip()
    return 0 if not inner else commas + 1


def api_calls(text: str, sigs: dict[str, Signature]) -> list[tuple[str, int, int]]:
    """Every ArduPilot binding the script calls: (binding, number of arguments, line).
    Raises AssertionError for a call that resolves to nothing known."""
    code = strip_lua(text)
    locals_ = set(re.findall(r"\blocal\s+function\s+(\w+)", code))
    for names in re.findall(r"\blocal\s+([\w\s,]+?)\s*=", code):
        locals_.update(x.strip() for x in names.split(","))
    for params in re.findall(r"\bfunction\b[\w.:\s]*\(([^)]*)\)", code):
        locals_.update(x.strip() for x in params.split(",") if x.strip() not in ("", "..."))
    for names in re.findall(r"\bfor\s+([\w\s,]+?)\s*(?:=|\bin\b)", code):
        locals_.update(x.strip() for x in names.split(","))
    singletons = {b.split(":")[0] for b in sigs if ":" in b and not b.split(":")[0].endswith("_ud")}
    ud_methods: dict[str, list[str]] = {}
    for b in sigs:
        if ":" in b and b.split(":")[0].endswith("_ud"):
            ud_methods.setdefault(b.split(":")[1], []).append(b)
    found, problems = [], []
    for m in re.finditer(r"(?<![\w.:])(\w+)\s*([:.])\s*(\w+)\s*\(|(?<![\w.:])(\w+)\s*\(", code):
        line = code.count("\n", 0, m.start()) + 1
        paren = m.end() - 1
        if m.group(4):  # a bare call name(...)
            name = m.group(4)
            before = code[: m.start()].rstrip()
            if name in KEYWORDS or before.endswith("function") or name in LUA_BUILTINS:
                continue
            if name in locals_:
                continue
            binding = name
        else:
            obj, sep, meth = m.group(1), m.group(2), m.group(3)
            if sep == ".":
                if obj in LUA_LIBS or obj in locals_:
                    continue
                problems.append(f"line {line}: {obj}.{meth}() (a binding is called with ':')")
                continue
            if obj in singletons and obj not in locals_:
                binding = f"{obj}:{meth}"
            elif len(ud_methods.get(meth, [])) == 1:
                binding = ud_methods[meth][0]
            elif meth in STRING_METHODS and meth not in ud_methods:
                continue  # s:format(...) on a string
            else:
                problems.append(f"line {line}: {obj}:{meth}() resolves to no single binding "
                                f"in {SIGNATURES.name}")
                continue
        nargs = count_args(code, paren)
        sig = sigs.get(binding)
        if sig is None:
            problems.append(f"line {line}: {binding}() is not in {SIGNATURES.name}")
        elif not sig.min_args <= nargs <= sig.max_args:
            problems.append(f"line {line}: {binding}() with {nargs} arguments, "
                            f"{sig.source} takes {sig.min_args}..{sig.max_args}")
        found.append((binding, nargs, line))
    assert not problems, "\n".join(problems)
    return found


# what the script is meant to use (the brief of the 1.1 rewrite); the test below checks
# the script text against api_signatures.txt, this set keeps the table free of extras
EXPECTED_BINDINGS = {
    "param:add_table", "param:add_param", "Parameter", "Parameter_ud:init",
    "Parameter_ud:get", "param:get", "param:set", "mavlink:init",
    "mavlink:register_rx_msgid", "mavlink:receive_chan", "millis", "uint32_t_ud:toint",
    "gcs:send_text", "airspeed:get_backend", "AP_Airspeed_Backend_ud:handle_script_airspeed",
    "ahrs:get_EAS2TAS",
}


def test_every_api_call_of_the_script_matches_api_signatures():
    sigs = load_signatures()
    calls = api_calls(SCRIPT.read_text(), sigs)
    used = {b for b, _, _ in calls}
    assert used == EXPECTED_BINDINGS == set(sigs)
    # the call the SITL flight showed wrong: two arguments, queue depth first
    init = [n for b, n, _ in calls if b == "mavlink:init"]
    assert init == [2]
    assert "mavlink:init(RX_QUEUE_LENGTH, NUM_RX_MSGID)" in SCRIPT.read_text()
    assert "docs.lua" in SIGNATURES.read_text() and "lua_bindings.cpp" in SIGNATURES.read_text()


@pytest.mark.parametrize("old, new, problem", [
    ("local k = ahrs:get_EAS2TAS()", "local k = ahrs:get_EAS2TAS(1)", "with 1 arguments"),
    ("mavlink:register_rx_msgid(MSGID_NAMED_VALUE_FLOAT)", "mavlink:register_rx_msgid()",
     "with 0 arguments"),
    ("local k = ahrs:get_EAS2TAS()", "local k = ahrs:airspeed_estimate()",
     "ahrs:airspeed_estimate() is not in"),
    ("local now = to_ms(millis())", "local now = to_ms(micros())", "micros() is not in"),
    ("be:handle_script_airspeed(equivalent(v))", "be:handle_script_temperature(v)",
     "resolves to no single binding"),
    ("mavlink:init(RX_QUEUE_LENGTH", "mavlink.init(RX_QUEUE_LENGTH", "called with ':'"),
])
def test_the_signature_check_catches_a_wrong_call(old, new, problem):
    text = SCRIPT.read_text()
    assert old in text
    with pytest.raises(AssertionError, match=re.escape(problem)):
        api_calls(text.replace(old, new, 1), load_signatures())


def test_api_signatures_table_is_read_the_same_by_the_stubs(lua, tmp_path):
    """The Lua stubs wrap the bindings with the same table: it must parse there."""
    text = (f"local s = stub.parse_signatures({str(SIGNATURES)!r})\n"
            "local n = 0\nfor b, sig in pairs(s) do n = n + 1\n"
            "  gcs:send_text(6, b .. ' ' .. sig.min .. ' ' .. sig.max) end\n" + TINY_END)
    r = run_lua(lua, text, ["run 1"], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    got = {tuple(line.split(" ")[3:6]) for line in r.stdout.splitlines()
           if line.startswith("TEXT")}
    assert got == {(s.binding, str(s.min_args), str(s.max_args))
                   for s in load_signatures().values()}
