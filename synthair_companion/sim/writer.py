"""Writing a simulated flight to a tlog and a truth CSV."""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from synthair_companion.sim.config import SimConfig, format_truth_row, truth_header
from synthair_companion.sim.engine import Simulation
from synthair_companion.sim.jsbsim_flight import JsbsimFlight
from synthair_companion.sim.jsbsim_scenarios import is_jsbsim_scenario

_TS = struct.Struct(">Q")


@dataclass
class SimSummary:
    duration_s: float
    frames: int
    bytes: int
    truth_rows: int
    by_message: dict[str, int] = field(default_factory=dict)
    faults: list[str] = field(default_factory=list)


def simulate_to_files(
    cfg: SimConfig,
    tlog_path: str | Path | None,
    truth_path: str | Path | None = None,
    progress: Callable[[float, float], None] | None = None,
    sim: Simulation | JsbsimFlight | None = None,
) -> SimSummary:
    """Run ``cfg`` and write the tlog (record = 8-byte big-endian epoch microseconds +
    frame, as mavlink/tlog.write_record) and the truth CSV (TRUTH_COLUMNS). Either
    path may be None. ``progress(t_sim, duration)`` is called about once per
    simulated minute."""
    truth_fh = open(truth_path, "w", newline="") if truth_path is not None else None
    rows = 0

    def sink(row: tuple) -> None:
        nonlocal rows
        rows += 1
        truth_fh.write(format_truth_row(row))
        truth_fh.write("\n")

    if sim is None and is_jsbsim_scenario(cfg.scenario):
        sim = JsbsimFlight(cfg)  # JSBSim physics, the same sensors, telemetry and truth
    if sim is None:
        sim = Simulation(cfg, truth_sink=sink if truth_fh is not None else None)
    elif truth_fh is not None:
        sim.truth_sink = sink
    nframes = nbytes = 0
    chunks: list[bytes] = []
    out = open(tlog_path, "wb") if tlog_path is not None else None
    try:
        if truth_fh is not None:
            truth_fh.write(truth_header() + "\n")
        next_progress = 60.0
        pack = _TS.pack
        for rx_s, frames in sim.steps():
            ts = pack(int(round(rx_s * 1e6)))
            for fr in frames:
                chunks.append(ts)
                chunks.append(fr)
                nbytes += 8 + len(fr)
            nframes += len(frames)
            if len(chunks) > 20000:
                if out is not None:
                    out.write(b"".join(chunks))
                chunks.clear()
            if progress is not None and sim.t >= next_progress:
                progress(sim.t, sim.duration_s)
                next_progress += 60.0
        if out is not None and chunks:
            out.write(b"".join(chunks))
    finally:
        if out is not None:
            out.close()
        if truth_fh is not None:
            truth_fh.close()
    return SimSummary(sim.duration_s, nframes, nbytes, rows, dict(sim.telemetry.sent),
                      [str(f) for f in sim.faults])
