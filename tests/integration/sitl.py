"""A real ArduPilot (ArduPlane SITL) as a peer of the daemon, driven over MAVLink the way a
ground station drives it.

``Sitl`` starts ``arduplane`` (``$SYNTHAIR_ARDUPILOT_SITL``, else ``../shared/sitl/arduplane``
beside the clone) in a temporary directory with the project's Lua script, connects to its
first serial port as a ground station, and hands its second serial port to the daemon over
UDP. The truth comes from SIM_STATE (the simulator's own velocity) and the configured mean
wind: the true airspeed is |v_ground - wind| (shared/sitl/README.md).
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from synthair_companion.settings.service import DEFAULT_STREAM_RATES_HZ

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "ardupilot" / "synthair_airspeed.lua"
ENV_VAR = "SYNTHAIR_ARDUPILOT_SITL"
DEFAULT_BINARY = ROOT.parent / "shared" / "sitl" / "arduplane"
HOW_TO_GET = (f"no ArduPilot SITL: set {ENV_VAR}=/path/to/arduplane (ArduPlane SITL with the "
              "scripting airspeed backend, ARSPDn_TYPE 20; tools/ardupilot/README.md, 'SITL')")

#: Canberra, as in ArduPilot's autotest.
HOME = (-35.363261, 149.165230, 584.0, 353.0)
#: Simulated time runs this many times faster than the wall clock.
SPEEDUP = 5
#: parameters every flight starts with (a test's own override them). The vehicle is
#: flown from the ground station alone: the defaults' flight-mode switch (channel 5 at
#: 1500 on the quadplane, FBWA) would otherwise take the mode back whenever ArduPlane
#: first reads it, which on a loaded machine can be after the test has set AUTO.
BASE_PARAMS = {"FLTMODE_CH": 0}


def sitl_binary() -> Path | None:
    """The arduplane binary, or None when there is none here."""
    env = os.environ.get(ENV_VAR)
    p = Path(env) if env else DEFAULT_BINARY
    return p if p.is_file() and os.access(p, os.X_OK) else None


def worker_instance() -> int:
    """The SITL instance of this pytest-xdist worker (``gw<N>``: N; 0 without xdist).
    test_sitl_msp.py takes instances from 5 up."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(worker[2:]) if worker[2:].isdigit() else 0


def defaults_dir(binary: Path) -> Path:
    """Where plane.parm / quadplane.parm are: beside the binary."""
    return binary.parent


def isa_eas2tas(alt_amsl_m: float) -> float:
    """EAS -> TAS factor of the ISA troposphere, sqrt(rho0 / rho)."""
    t = 288.15 - 0.0065 * alt_amsl_m
    rho_ratio = (t / 288.15) ** 4.2559
    return 1.0 / math.sqrt(rho_ratio)


def wind_ned(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """(north, east) of a wind blowing from ``from_deg`` (SIM_WIND_DIR's convention)."""
    d = math.radians(from_deg)
    return -speed_mps * math.cos(d), -speed_mps * math.sin(d)


@dataclass
class Truth:
    t_s: float  # SITL boot time [s] (simulated)
    airspeed_mps: float  # true airspeed, |v_ground - mean wind|
    alt_amsl_m: float


@dataclass
class Record:
    """What the ground station saw, each list of (boot time [s], value)."""

    truth: list[Truth] = field(default_factory=list)
    vfr_airspeed: list[tuple[float, float]] = field(default_factory=list)
    #: (t, source component, severity, text): the autopilot's and its script's come
    #: from component 1, the daemon's (forwarded by ArduPilot) from 191
    texts: list[tuple[float, int, int, str]] = field(default_factory=list)
    #: (t, source component, AIRSPEED.id, airspeed [m/s, EAS from ArduPilot], flags)
    airspeed_msgs: list[tuple[float, int, int, float, int]] = field(default_factory=list)
    alt_rel_m: list[tuple[float, float]] = field(default_factory=list)
    #: the daemon's NAMED_VALUE_FLOATs as ArduPilot forwards them: name -> [(t, value)]
    nvf: dict[str, list[tuple[float, float]]] = field(default_factory=dict)


class Sitl:
    """One ArduPlane SITL process and a ground-station connection to it."""

    def __init__(self, workdir: Path, *, model: str = "plane", params: dict[str, float],
                 instance: int | None = None, speedup: int = SPEEDUP, extra_serial: dict[int, str]
                 | None = None, script: Path | None = SCRIPT,
                 tlog: Path | None = None) -> None:
        binary = sitl_binary()
        if binary is None:
            raise RuntimeError(HOW_TO_GET)
        self.binary = binary
        self.workdir = Path(workdir)
        self.model = model
        #: SITL's -I: its ports are 5760 + 10 I (ground station) and 14560 + 10 I (the
        #: daemon); by default one per pytest-xdist worker, so two flights never share
        self.instance = worker_instance() if instance is None else instance
        self.speedup = speedup
        self.params = {**BASE_PARAMS, **params}
        self.extra_serial = dict(extra_serial or {})
        self.script = script
        self.tlog = tlog
        self.gcs_port = 5760 + 10 * self.instance
        self.daemon_port = 14560 + 10 * self.instance
        self.proc: subprocess.Popen | None = None
        self.mav: mavutil.mavfile | None = None
        self.rec = Record()
        # the mean wind the truth is taken against (SIM_WIND_SPD/DIR; set_wind changes it)
        self.wind_ned = wind_ned(self.params.get("SIM_WIND_SPD", 0.0),
                                 self.params.get("SIM_WIND_DIR", 0.0))
        self._boot_s = 0.0
        self._listeners: list[Callable] = []
        #: the autopilot's flight mode and armed flag as its last HEARTBEAT reported them
        self.custom_mode: int | None = None
        self.armed = False
        #: SYS_STATUS: the autopilot's pre-arm checks pass; EKF_STATUS_REPORT.flags
        self.prearm_ok = False
        self.ekf_flags = 0

    # -- process ---------------------------------------------------------------------
    def start(self) -> Sitl:
        (self.workdir / "scripts").mkdir(parents=True, exist_ok=True)
        if self.script is not None:
            shutil.copy(self.script, self.workdir / "scripts" / self.script.name)
        extra = self.workdir / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in self.params.items()))
        parm = defaults_dir(self.binary) / ("quadplane.parm" if self.model == "quadplane"
                                             else "plane.parm")
        home = ",".join(str(x) for x in HOME)
        cmd = [str(self.binary), "--model", self.model, "--speedup", str(self.speedup),
               "-I", str(self.instance), "--home", home, "--wipe",
               "--defaults", f"{parm},{extra}",
               "--serial0", f"tcp:{self.gcs_port}",
               "--serial1", f"udpclient:127.0.0.1:{self.daemon_port}"]
        for n, url in sorted(self.extra_serial.items()):
            cmd += [f"--serial{n}", url]
        self.log_path = self.workdir / "arduplane.out"
        self.proc = subprocess.Popen(cmd, cwd=self.workdir, stdout=self.log_path.open("wb"),
                                     stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 30
        while True:
            try:
                self.mav = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.gcs_port}",
                                                      source_system=255, source_component=190,
                                                      autoreconnect=False)
                break
            except OSError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise RuntimeError(f"SITL did not start: {self.log_tail()}") from None
                time.sleep(0.2)
        if self.tlog is not None:  # what the ground station receives, for `synthair process`
            self.mav.setup_logfile(str(self.tlog), "wb")
        self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30,
                  "the autopilot's HEARTBEAT")
        # the truth at 25 Hz (it also times the messages to 40 ms), the rest at the
        # rates the checks need; with a tlog, also every stream the daemon asks for at
        # its rate, so that `synthair process` of the tlog sees the daemon's input
        rates = {"SIM_STATE": 25.0, "VFR_HUD": 10.0, "AIRSPEED": 5.0,
                 "GLOBAL_POSITION_INT": 5.0}
        if self.tlog is not None:
            for name, hz in DEFAULT_STREAM_RATES_HZ.items():
                rates[name] = max(hz, rates.get(name, 0.0))
        for name, hz in rates.items():
            self.message_interval(name, hz)
        return self

    def stop(self) -> None:
        if self.mav is not None:
            self.mav.close()
            self.mav = None
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.proc = None

    def __enter__(self) -> Sitl:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def log_tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    # -- messages --------------------------------------------------------------------
    @property
    def boot_s(self) -> float:
        """The autopilot's clock [s] as last seen (simulated time)."""
        return self._boot_s

    def on_message(self, fn: Callable) -> None:
        self._listeners.append(fn)

    def _handle(self, m) -> None:
        t = m.get_type()
        if hasattr(m, "time_boot_ms") and m.get_srcComponent() == 1:
            self._boot_s = max(self._boot_s, m.time_boot_ms * 1e-3)
        r = self.rec
        now = self._boot_s
        if t == "SIM_STATE":
            vn, ve = m.vn - self.wind_ned[0], m.ve - self.wind_ned[1]
            r.truth.append(Truth(now, math.sqrt(vn * vn + ve * ve + m.vd * m.vd), m.alt))
        elif t == "VFR_HUD":
            r.vfr_airspeed.append((now, m.airspeed))
        elif t == "STATUSTEXT":
            r.texts.append((now, m.get_srcComponent(), m.severity, m.text))
        elif t == "AIRSPEED":
            r.airspeed_msgs.append((now, m.get_srcComponent(), m.id, m.airspeed, m.flags))
        elif t == "NAMED_VALUE_FLOAT" and m.get_srcComponent() == 191:
            r.nvf.setdefault(m.name, []).append((now, m.value))
        elif t == "GLOBAL_POSITION_INT":
            r.alt_rel_m.append((now, m.relative_alt * 1e-3))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.custom_mode = m.custom_mode
            self.armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "SYS_STATUS":
            self.prearm_ok = bool(m.onboard_control_sensors_health
                                  & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif t == "EKF_STATUS_REPORT":
            self.ekf_flags = m.flags
        for fn in self._listeners:
            fn(m)

    def pump(self, timeout: float = 0.05):
        """Read one message (or None after ``timeout`` wall seconds)."""
        m = self.mav.recv_match(blocking=True, timeout=timeout)
        if m is not None and m.get_type() != "BAD_DATA":
            if m.get_srcSystem() == 1:
                self._handle(m)
            return m
        return None

    def wait(self, cond: Callable, wall_timeout_s: float, what: str):
        deadline = time.monotonic() + wall_timeout_s
        while time.monotonic() < deadline:
            m = self.pump(0.1)
            if m is not None and cond(m):
                return m
            if self.proc.poll() is not None:
                raise RuntimeError(f"SITL exited while waiting for {what}: {self.log_tail()}")
        raise TimeoutError(f"no {what} within {wall_timeout_s} s (wall)")

    def run_for(self, sim_s: float, until: Callable[[], bool] | None = None,
                wall_limit_s: float | None = None) -> bool:
        """Pump messages for ``sim_s`` simulated seconds (or until ``until()``)."""
        end = self._boot_s + sim_s
        wall = wall_limit_s if wall_limit_s is not None else 3 * sim_s / self.speedup + 30
        deadline = time.monotonic() + wall
        while self._boot_s < end:
            self.pump(0.1)
            if until is not None and until():
                return True
            if time.monotonic() > deadline:
                raise TimeoutError(f"{sim_s} s of simulated time took over {wall:.0f} s wall")
            if self.proc.poll() is not None:
                raise RuntimeError(f"SITL exited: {self.log_tail()}")
        return False

    # -- commands --------------------------------------------------------------------
    def message_interval(self, name: str, hz: float) -> None:
        msg_id = getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}")
        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def command(self, cmd: int, *params: float, ack: bool = True) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.mav.command_long_send(1, 1, cmd, 0, *p)
        if not ack:
            return None
        m = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 10,
                      f"COMMAND_ACK of {cmd}")
        return m.result

    def set_param(self, name: str, value: float, tries: int = 3) -> None:
        for _ in range(tries):
            self.mav.mav.param_set_send(1, 1, name.encode(), float(value),
                                        mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            try:
                self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name
                          and abs(m.param_value - value) < 1e-3 * max(1.0, abs(value)), 5,
                          f"PARAM_VALUE {name}={value}")
                return
            except TimeoutError:
                continue
        raise TimeoutError(f"could not set {name}={value}")

    def set_speedup(self, speedup: float) -> None:
        """Run the simulation at ``speedup`` times real time from now (SIM_SPEEDUP)."""
        self.set_param("SIM_SPEEDUP", speedup)
        self.speedup = speedup

    def get_param(self, name: str) -> float:
        self.mav.mav.param_request_read_send(1, 1, name.encode(), -1)
        m = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5,
                      f"PARAM_VALUE {name}")
        return m.param_value

    def set_wind(self, speed_mps: float, from_deg: float, turbulence: float = 0.0) -> None:
        """SIM_WIND_*: ``from_deg`` is where the wind comes from; the truth follows."""
        self.set_param("SIM_WIND_DIR", from_deg)
        self.set_param("SIM_WIND_TURB", turbulence)
        self.set_param("SIM_WIND_SPD", speed_mps)
        self.wind_ned = wind_ned(speed_mps, from_deg)

    def set_mode(self, name: str, tries: int = 20) -> None:
        """Change mode and wait for the HEARTBEAT to show it. A refusal is retried each
        simulated second: ArduPlane refuses AUTO until its EKF has a position, which on
        a loaded machine comes seconds later than on an idle one."""
        mode = self.mav.mode_mapping()[name]
        for _ in range(tries):
            result = self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE,
                                  mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
            if result == mavutil.mavlink.MAV_RESULT_ACCEPTED and self.run_for(
                    3.0, until=lambda: self.custom_mode == mode):
                return
            self.run_for(1.0)
        texts = [x[3] for x in self.rec.texts[-5:]]
        raise RuntimeError(f"mode {name} refused {tries} times (last result {result}): "
                           f"{texts}")

    #: EKF_STATUS_REPORT flags a pilot waits for before arming: attitude, velocity and
    #: an absolute position, horizontal and vertical
    EKF_READY = (mavutil.mavlink.EKF_ATTITUDE | mavutil.mavlink.EKF_VELOCITY_HORIZ
                 | mavutil.mavlink.EKF_VELOCITY_VERT | mavutil.mavlink.EKF_POS_HORIZ_ABS
                 | mavutil.mavlink.EKF_POS_VERT_ABS)

    def ready_to_arm(self) -> bool:
        """What a ground station shows as "ready to arm": the pre-arm checks pass and the
        EKF has an absolute position (ArduPlane's SITL GPS takes 10-50 s after boot)."""
        return (self.prearm_ok and self.ekf_flags & self.EKF_READY == self.EKF_READY
                and not self.ekf_flags & mavutil.mavlink.EKF_UNINITIALIZED)

    def arm(self, force: bool = True) -> int:
        return self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                            21196 if force else 0)

    def upload_mission(self, items: Iterable[tuple]) -> None:
        """``items``: (command, lat, lon, alt_rel, p1, p2, p3, p4); item 0 (home) added.
        A refusal before any item was asked for is retried: just after boot (``--wipe``)
        the autopilot may answer MAV_MISSION_NO_SPACE while its storage initialises.
        An accepted upload is read back (MISSION_COUNT) before it counts."""
        items = [(mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, HOME[0], HOME[1], 0, 0, 0, 0, 0),
                 *items]
        for _ in range(10):
            acked, sent = self._upload(items)
            if acked == 0:
                count = self._mission_count()
                if count == len(items):
                    return
                raise RuntimeError(f"mission accepted but {count} of {len(items)} items kept")
            if sent:
                raise RuntimeError(f"mission refused: MISSION_ACK type {acked}")
            self.run_for(1.0)
        raise RuntimeError(f"mission refused: MISSION_ACK type {acked}, 10 tries")

    def _mission_count(self) -> int:
        self.mav.mav.mission_request_list_send(1, 1, mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
        m = self.wait(lambda m: m.get_type() == "MISSION_COUNT", 10, "MISSION_COUNT")
        return m.count

    def _upload(self, items: list[tuple]) -> tuple[int, set]:
        mav = self.mav.mav
        mav.mission_count_send(1, 1, len(items), mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
        sent: set = set()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            m = self.pump(0.2)
            if m is None:
                continue
            t = m.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                seq = m.seq
                cmd, lat, lon, alt, p1, p2, p3, p4 = items[seq]
                frame = (mavutil.mavlink.MAV_FRAME_GLOBAL if seq == 0
                         else mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
                mav.mission_item_int_send(1, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4,
                                          int(lat * 1e7), int(lon * 1e7), alt,
                                          mavutil.mavlink.MAV_MISSION_TYPE_MISSION)
                sent.add(seq)
            elif t == "MISSION_ACK":
                return m.type, sent
        raise TimeoutError(f"mission upload: sent {sorted(sent)} of {len(items)}")


def offset_ne(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    dlat = north_m / 6378137.0
    dlon = east_m / (6378137.0 * math.cos(math.radians(lat)))
    return lat + math.degrees(dlat), lon + math.degrees(dlon)


def circuit(alt_m: float, legs_m: tuple[float, float] = (900.0, 500.0),
            laps: int = 20) -> list[tuple]:
    """A takeoff and a rectangular circuit around home repeated ``laps`` times."""
    lat0, lon0 = HOME[0], HOME[1]
    c = mavutil.mavlink
    corners = [(legs_m[0] / 2, 0), (legs_m[0] / 2, legs_m[1]), (-legs_m[0] / 2, legs_m[1]),
               (-legs_m[0] / 2, 0)]
    items = [(c.MAV_CMD_NAV_TAKEOFF, lat0, lon0, alt_m, 15, 0, 0, 0)]
    first = len(items) + 1  # mission index of the first corner (home is 0)
    for n, e in corners:
        lat, lon = offset_ne(lat0, lon0, n, e)
        items.append((c.MAV_CMD_NAV_WAYPOINT, lat, lon, alt_m, 0, 0, 0, 0))
    items.append((c.MAV_CMD_DO_JUMP, 0, 0, 0, first, laps, 0, 0))
    return items


class Daemon:
    """``synthair run`` against the SITL's second serial port, as systemd would run it."""

    def __init__(self, workdir: Path, port: int, config: str | None = None,
                 args: Iterable[str] = ()) -> None:
        self.workdir = Path(workdir)
        self.events = self.workdir / "events.jsonl"
        self.record = self.workdir / "record.csv"
        self.log_path = self.workdir / "daemon.log"
        cmd = [sys.executable, "-c", "from synthair_companion.cli import main; "
               "raise SystemExit(main())", "run",
               "--mavlink", f"udpin:127.0.0.1:{port}", "--no-zenoh",
               "--events", str(self.events), "--record", str(self.record)]
        if config:
            cmd += ["--config", config]
        self.cmd = cmd + list(args)
        self.proc: subprocess.Popen | None = None

    def start(self, ready_timeout_s: float = 180.0) -> Daemon:
        """Start it and wait until it listens (a cold numba cache compiles first)."""
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, stdout=self.log_path.open("wb"),
                                     stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + ready_timeout_s
        while "synthair.daemon: started" not in self.log():
            if self.proc.poll() is not None:
                raise RuntimeError(f"synthair run exited {self.proc.returncode}: {self.log()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"synthair run not listening after {ready_timeout_s} s")
            time.sleep(0.2)
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""
