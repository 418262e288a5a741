"""What defines a simulated flight and the truth it writes, shared by the built-in
simulation (``engine``) and the JSBSim flight (``jsbsim_flight``): :class:`SimConfig`,
the physical constants both use and the truth CSV's columns and format.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Standard gravity [m/s^2].
G0 = 9.80665
#: WGS84 equatorial radius [m] (local north/east offsets to latitude/longitude).
EARTH_R = 6_378_137.0

#: Effects of the truth the estimator does not model (SimConfig.effects).
EFFECTS = ("rotor_drag", "motor_split", "vibration", "sideslip", "ahrs_error", "imu_bias")

#: Columns of the truth CSV (:func:`format_truth_row`), both simulators.
TRUTH_COLUMNS = (
    "t_s", "tas_true_mps", "eas_true_mps", "wind_n_mps", "wind_e_mps", "wind_d_mps",
    "alpha_deg", "beta_deg", "skew_deg", "phase", "in_air", "pitot_fault", "gnss_fault",
    "rpm_fault",
)


#: How long a ``SimConfig.wind_change`` takes [s]: a front or a sea breeze setting in
#: over seconds, not a step.
WIND_CHANGE_S = 10.0


@dataclass
class SimConfig:
    """Everything that defines a simulated flight (deterministic given ``seed``)."""

    scenario: str
    seed: int = 1
    duration_s: float | None = None
    faults: list[str] = field(default_factory=list)
    #: Truth coefficients = nominal x (1 + U(-p, p)); 0 = the estimator's own model.
    perturbation: float = 0.15
    #: "coefficient": each coefficient its own factor; "term": one per force term
    #: (``vehicles.perturb_model``).
    perturb_by: str = "coefficient"
    #: Seed of the truth's perturbed coefficients alone (None: ``seed``). The same
    #: airframe seed with two ``seed`` values is one airframe flown twice (turbulence,
    #: sensor noise and timing differ): fit on one flight, judge on the other.
    airframe_seed: int | None = None
    wind_mps: float | None = None
    wind_from_deg: float | None = None
    #: (t_s, speed_mps, from_deg): the steady wind turns into this one from t_s on,
    #: linearly over WIND_CHANGE_S (the wind vector blended), e.g. while hovering.
    wind_change: tuple[float, float, float] | None = None
    turbulence: str | None = None
    dt_s: float = 0.02
    truth_rate_hz: float = 50.0
    #: Epoch time of boot [s] (tlog time base: record time = t0_epoch + sim time).
    t0_epoch: float = 1_800_000_000.0
    #: Keep every physics step in :attr:`Simulation.record` (tests).
    record: bool = False
    #: Rotor-speed-proportional hover drag, per-motor thrust, vibration, sideslip in
    #: turns, AHRS error, IMU bias: False switches these unmodelled effects off.
    unmodelled_effects: bool = True
    #: Wind of the truth CSV: "total" (steady + turbulence, the true airspeed) or "mean".
    truth_wind: str = "total"
    #: Subset of EFFECTS to apply (None: all of them, if ``unmodelled_effects``).
    effects: tuple[str, ...] | None = None

    def has(self, effect: str) -> bool:
        if effect not in EFFECTS:
            raise ValueError(f"unknown effect {effect!r} (choose from {', '.join(EFFECTS)})")
        return self.unmodelled_effects and (self.effects is None or effect in self.effects)


def truth_header() -> str:
    return ",".join(TRUTH_COLUMNS)


def format_truth_row(row: tuple) -> str:
    t, tas, eas, wn, we, wd, al, be, sk, ph, ia, pf, gf, rf = row
    return (f"{t:.3f},{tas:.6f},{eas:.6f},{wn:.6f},{we:.6f},{wd:.6f},{al:.3f},{be:.3f},"
            f"{sk:.3f},{ph},{ia},{pf},{gf},{rf}")
