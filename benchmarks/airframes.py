"""A simulated airframe identified as its user would identify it (issue 19): ``synthair
fit`` with the vehicle's shipped template on a healthy flight of the same airframe
(``--airframe-seed N``, flight seed 1000 + N, the scenario's default duration), the
benchmarks' ``--fitted`` profiles."""

from __future__ import annotations

from pathlib import Path

from synthair_companion.fitting import fit, load_samples
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.toml_write import dumps
from synthair_companion.sim import SimConfig, simulate_to_files

#: The fit flight's seed is this plus the airframe seed: no benchmark or test flies it.
FIT_FLIGHT_SEED = 1000


def identified_profile(scenario: str, airframe_seed: int, template: str, tmp: str | Path,
                       turbulence: str | None = None) -> Path:
    """Fit ``template`` to a healthy ``scenario`` flight of airframe ``airframe_seed``;
    the fitted profile's TOML in ``tmp``."""
    tmp = Path(tmp)
    tlog = tmp / f"fit-{scenario}-{airframe_seed}.tlog"
    simulate_to_files(SimConfig(scenario, seed=FIT_FLIGHT_SEED + airframe_seed,
                                airframe_seed=airframe_seed, turbulence=turbulence), tlog)
    prof = load_profile(template)
    out = tmp / f"fitted-{scenario}-{airframe_seed}.toml"
    out.write_text(dumps(fit(load_samples(tlog, prof)[0], prof).profile
                         .model_dump(exclude_none=True)))
    return out
