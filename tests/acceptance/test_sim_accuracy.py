"""Estimator accuracy on simulated VSQP flights (issue 4 "done means").

The issue's targets (force-model estimator, ``vsqp`` profile, ``vsqp-transition``,
6 m/s wind, moderate turbulence, truth coefficients perturbed +-15 %: RMS at most
1.2 m/s overall and 0.9 m/s in forward flight) are NOT met on every seed: with the
gust states of the ``vsqp`` profile (core/ekf.py) 0.56-1.61 m/s overall and
0.38-1.99 m/s forward over seeds 1-12, both met on 7 of them (3, 4, 5, 6, 8, 9, 12);
without the gust states 0.76-1.73 and 0.56-2.05 m/s, the same 7 (tools/sim_accuracy.py
prints the table; docs/accuracy.md has it). The misses are the force model's coefficient
error (the pusher's K1 10-15 % low on every failing seed), which the opt-in model-bias
state (test_model_bias.py) does not take out under this scenario's moderate
turbulence. What is tested here is what holds: the model earns its place (it beats
the kinematic estimator on the same flights in every phase it is designed for), and
with the truth's coefficients unperturbed (same turbulence and unmodelled effects) the
targets are met with margin on seeds that miss them otherwise.

``test_simulator_is_consistent_with_the_estimator``: with the truth equal to the
estimator's own model, no unmodelled effects and no turbulence, the estimator must
be nearly exact; this guards the simulator's sensors, units and time base.
"""

from __future__ import annotations

import pytest
from conftest import load_tool

from synthair_companion.sim import SimConfig, simulate_to_files

sim_accuracy = load_tool("sim_accuracy")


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
def test_force_model_beats_the_kinematic_estimator(default_flight, seed):
    # SimConfig("vsqp-transition", seed=seed), flown once for this and
    # test_sim_no_false_alarms
    tlog, truth = default_flight("vsqp-transition", seed)
    model = sim_accuracy.evaluate(tlog, truth)
    kin = sim_accuracy.evaluate(tlog, truth, estimator="kinematic")
    assert model.n["forward"] > 2000 and model.n["hover"] > 500
    for phase in ("hover", "forward", "overall"):
        assert model.rms[phase] < kin.rms[phase], (phase, model, kin)


@pytest.mark.parametrize("seed", [1, 2])
def test_targets_hold_where_the_model_is_right(tmp_path, seed):
    """Seeds 1 and 2 miss the targets with +-15 % coefficients (forward 1.23 / 1.89 m/s);
    with the truth's coefficients equal to the estimator's, in the same moderate
    turbulence and with every unmodelled effect, measured overall 0.55 / 0.44 and forward
    0.50 / 0.37 m/s (the 6-state filter without the gust states: 0.84 / 0.84 and
    0.81 / 0.63)."""
    tlog, truth = tmp_path / "p.tlog", tmp_path / "p.csv"
    simulate_to_files(SimConfig("vsqp-transition", seed=seed, perturbation=0.0), tlog, truth)
    acc = sim_accuracy.evaluate(tlog, truth)
    assert acc.n["forward"] > 2000
    assert acc.rms["overall"] < 0.75, acc
    assert acc.rms["forward"] < 0.65, acc
