"""Setting JSBSim up for a flight: the units, a quiet logger and the trimmed start in wind.

Units: SI inside. JSBSim's feet, pounds, slugs, psf and Rankine are converted once,
where a property is read (``FT_M``, ``SLUGFT3_KGM3``, ``PSF_PA``, ``RANKINE_K``).

Start: airborne in trim. Trimming in wind is unreliable in JSBSim's initial
conditions, so the aircraft is trimmed (``simulation/do_simple_trim`` = 1, full
trim) in still air at the commanded true airspeed and heading; the initial
conditions are then re-run with the ground velocity ``v_air + w`` (body axes) and
the wind set, and the models are evaluated once without integrating, so the first
frame flies exactly the trimmed air-relative state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from synthair_companion.sim.atmosphere import TURBULENCE_W20_MPS, Wind
from synthair_companion.sim.control import dcm
from synthair_companion.sim.jsbsim_control import Controls
from synthair_companion.sim.jsbsim_scenarios import JsbsimScenario

FT_M = 0.3048
SLUG_KG = 14.593902937206364
PSF_PA = 47.88025898033584
SLUGFT3_KGM3 = SLUG_KG / FT_M**3
RANKINE_K = 5.0 / 9.0

#: MIL-F-8785C probability-of-exceedance curve per turbulence level (JSBSim severity).
TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}


class TrimmedStart(NamedTuple):
    """A JSBSim model airborne in trim, its models evaluated at the first frame."""

    fdm: Any
    #: The quiet logger's records of the model loading (``quiet_logger``).
    log: Any
    #: Trimmed control positions and pitch attitude [rad].
    trim: Controls
    theta_trim: float
    #: The steady wind set at the start [m/s], NED.
    wind: tuple[float, float, float]


def quiet_logger(jsbsim: Any) -> Any:
    """A JSBSim logger that keeps the records instead of printing the model loading
    chatter (and the c172x's own CSV output directive, which is disabled)."""

    class _Quiet(jsbsim.FGLogger):
        def __init__(self):
            super().__init__()
            self.records: list[tuple[object, str]] = []
            self._cur: list | None = None

        def set_level(self, level) -> None:
            self._cur = [level, ""]

        def file_location(self, filename: str, line: int) -> None:
            pass

        def message(self, message: str) -> None:
            if self._cur is None:
                self._cur = [None, ""]
            self._cur[1] += message

        def format(self, format) -> None:
            pass

        def flush(self) -> None:
            if self._cur is not None:
                self.records.append((self._cur[0], self._cur[1]))
            self._cur = None

    return _Quiet()


def start_trimmed(jsbsim: Any, sc: JsbsimScenario, h: float, seed: int, wind: Wind,
                  turbulence: str) -> TrimmedStart:
    """Load ``sc.aircraft`` with JSBSim steps of ``h`` [s], trim it in still air, then
    re-initialise it in the steady wind and ``turbulence`` (module docstring, "Start");
    ``seed`` seeds JSBSim's gust generator."""
    prev = jsbsim.get_logger()
    log = quiet_logger(jsbsim)
    jsbsim.set_logger(log)
    try:
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        if not fdm.load_model(sc.aircraft):
            raise RuntimeError(f"JSBSim could not load aircraft {sc.aircraft!r}")
        # The c172x ships a CSV output directive; nothing is written to the cwd.
        fdm.set_output_filename(0, "/dev/null")
        fdm.disable_output()
        fdm.set_dt(h)
        fdm["simulation/integrator/rate/translational"] = 1  # rectangular Euler
        fdm["simulation/randomseed"] = seed
        lat0, lon0, alt0 = sc.home
        fdm["ic/lat-geod-deg"] = lat0
        fdm["ic/long-gc-deg"] = lon0
        fdm["ic/terrain-elevation-ft"] = alt0 / FT_M
        fdm["ic/h-agl-ft"] = sc.alt_agl_m / FT_M
        fdm["ic/psi-true-deg"] = sc.heading_deg
        fdm["ic/vt-fps"] = sc.airspeed_mps / FT_M
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        try:
            fdm["simulation/do_simple_trim"] = 1  # full trim, still air
        except jsbsim.TrimFailureError as exc:
            raise RuntimeError(f"JSBSim could not trim {sc.aircraft} at "
                               f"{sc.airspeed_mps:g} m/s, {sc.alt_agl_m:g} m") from exc
        trim = Controls(fdm["fcs/aileron-cmd-norm"], fdm["fcs/elevator-cmd-norm"],
                        fdm["fcs/rudder-cmd-norm"], fdm["fcs/throttle-cmd-norm"])
        phi, theta, psi = (fdm["attitude/phi-rad"], fdm["attitude/theta-rad"],
                           fdm["attitude/psi-rad"])
        uvw = (fdm["velocities/u-fps"], fdm["velocities/v-fps"], fdm["velocities/w-fps"])
        # Re-initialise with the ground velocity v_air + w (body axes), then the wind.
        r = dcm(phi, theta, psi)
        w = wind.steady(sc.alt_agl_m)
        wb = tuple((r[i] * w[0] + r[3 + i] * w[1] + r[6 + i] * w[2]) / FT_M
                   for i in range(3))
        fdm["ic/u-fps"] = uvw[0] + wb[0]
        fdm["ic/v-fps"] = uvw[1] + wb[1]
        fdm["ic/w-fps"] = uvw[2] + wb[2]
        fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = phi, theta, psi
        fdm.run_ic()
        fdm["atmosphere/wind-north-fps"] = w[0] / FT_M
        fdm["atmosphere/wind-east-fps"] = w[1] / FT_M
        fdm["atmosphere/wind-down-fps"] = w[2] / FT_M
        w20 = TURBULENCE_W20_MPS[turbulence]
        sev = TURBULENCE_SEVERITY.get(turbulence, 4)
        fdm["atmosphere/turb-type"] = 3 if w20 > 0 else 0
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20 / FT_M
        fdm["atmosphere/turbulence/milspec/severity"] = sev
        # Evaluate every model at the initial state with the wind, without
        # integrating: the first frame's forces are those of the trimmed flight.
        fdm.suspend_integration()
        fdm.run()
        fdm.resume_integration()
    finally:
        jsbsim.set_logger(prev)
    return TrimmedStart(fdm, log, trim, theta, w)
