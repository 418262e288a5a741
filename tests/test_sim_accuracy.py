"""Estimator accuracy on simulated VSQP flights (issue 4 "done means").

The issue's targets (force-model estimator, ``vsqp`` profile, ``vsqp-transition``,
6 m/s wind, moderate turbulence, truth coefficients perturbed +-15 %: RMS at most
1.2 m/s overall and 0.9 m/s in forward flight) are NOT met yet: 0.76-1.73 m/s overall
and 0.56-2.05 m/s forward over seeds 1-12 (tools/sim_accuracy.py prints the table; the
README has it). The opt-in model-bias state (test_model_bias.py) does not change that
under this scenario's moderate turbulence. What is tested here is what holds: the
model earns its place (it beats the kinematic estimator on the same flights in every
phase it is designed for).

``test_simulator_is_consistent_with_the_estimator``: with the truth equal to the
estimator's own model, no unmodelled effects and no turbulence, the estimator must
be nearly exact; this guards the simulator's sensors, units and time base.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parents[1] / "tools" / "sim_accuracy.py"
_spec = importlib.util.spec_from_file_location("sim_accuracy", _TOOL)
sim_accuracy = importlib.util.module_from_spec(_spec)
sys.modules["sim_accuracy"] = sim_accuracy  # dataclasses resolve types through it
_spec.loader.exec_module(sim_accuracy)

from synthair_companion.sim import SimConfig, simulate_to_files  # noqa: E402


def test_simulator_is_consistent_with_the_estimator(tmp_path):
    tlog, truth = tmp_path / "c.tlog", tmp_path / "c.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=1, perturbation=0.0,
                                unmodelled_effects=False, turbulence="none"), tlog, truth)
    acc = sim_accuracy.evaluate(tlog, truth)
    assert acc.n["hover"] > 500 and acc.n["transition"] > 50 and acc.n["forward"] > 2000
    assert acc.rms["overall"] < 0.3
    assert acc.rms["forward"] < 0.3
    assert abs(acc.mean["overall"]) < 0.15


@pytest.mark.parametrize("seed", [1, 2])
def test_force_model_beats_the_kinematic_estimator(tmp_path, seed):
    tlog, truth = tmp_path / "f.tlog", tmp_path / "f.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=seed), tlog, truth)
    model = sim_accuracy.evaluate(tlog, truth)
    kin = sim_accuracy.evaluate(tlog, truth, estimator="kinematic")
    assert model.n["forward"] > 2000 and model.n["hover"] > 500
    for phase in ("hover", "forward", "overall"):
        assert model.rms[phase] < kin.rms[phase], (phase, model, kin)
