"""Built-in simulator: truth-labelled flights of the supported vehicles as tlogs, truth
CSVs or a live MAVLink stream (issue 4).

    from synthair_companion.sim import SimConfig, simulate_to_files
    simulate_to_files(SimConfig("vsqp-transition", seed=1), "f.tlog", "f.truth.csv")

See ``engine`` (dynamics), ``vehicles`` (truth vs nominal force model), ``atmosphere``
(wind, Dryden turbulence), ``sensors``, ``telemetry`` (ArduPilot message set),
``scenarios`` (the flights), ``legs`` and ``fw_legs`` (their guidance legs),
``faults_adapter`` and ``live``.
"""

from synthair_companion.sim.config import TRUTH_COLUMNS, SimConfig
from synthair_companion.sim.engine import RECORD_COLUMNS, Simulation, record_array
from synthair_companion.sim.scenarios import PROFILE_OF, SCENARIOS, build_scenario
from synthair_companion.sim.writer import SimSummary, simulate_to_files

__all__ = [
    "PROFILE_OF",
    "RECORD_COLUMNS",
    "SCENARIOS",
    "TRUTH_COLUMNS",
    "SimConfig",
    "SimSummary",
    "Simulation",
    "build_scenario",
    "record_array",
    "simulate_to_files",
]
