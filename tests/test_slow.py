"""Long tests (``make test-slow``): not in the default suite."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import excite_modes

from crane_env.model import CraneModel
from crane_env.parameters import OperatingPoint

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("kinematics", ["paper", "consistent"])
def test_energy_conserved_over_ten_minutes(params, kinematics):
    """600 s of free motion, every mode excited with 200 J: drift stays below 1e-3.

    DOP853's error per step is O(dt^9); its energy error grows linearly in
    time, so ten times the default test's span must still be well inside 1e-3
    (60 s gave 6e-5).
    """
    model = CraneModel(params, OperatingPoint(900.0, 150.0, 2.0), kinematics=kinematics)
    x0 = model.rest_state(x_tr=25.0, l=12.0)
    e_rest = sum(model.energy(x0))
    x = excite_modes(model, x0, energy_per_mode=200.0, seed=3)
    tr = model.simulate(x, np.zeros((6000, 3)), 600.0, interval=0.1)
    assert tr.status == "ok"
    E = np.array([sum(model.energy(xx)) for xx in tr.x[::100]])
    assert np.max(np.abs(E - E[0])) / (E[0] - e_rest) < 1e-3


def test_identify_24_experiments_names_both_hidden_effects():
    """The README's diagnosis benchmark: 24 experiments, two hidden damping effects."""
    from crane_env.identify import bench_identify

    res = bench_identify(24)
    assert res["verdict"] == "explained"
    assert set(res["findings"]) == {"structural_damping", "pendulum_damping"}


def test_rigid_limit_simulation_with_stable_step(params):
    """A 100x stiffer crane simulates stably at the step stable_step() gives."""
    stiff = CraneModel(params.scaled(100.0), OperatingPoint(600.0, 150.0, 2.0))
    dt = stiff.stable_step()
    model = CraneModel(
        params.scaled(100.0), OperatingPoint(600.0, 150.0, 2.0), dt=0.1 / np.ceil(0.1 / dt)
    )
    x = model.rest_state(x_tr=30.0, l=20.0)
    x[6] = 0.05
    tr = model.simulate(x, np.zeros((100, 3)), 10.0)
    assert tr.status == "ok" and np.max(np.abs(tr.x[:, 6])) < 0.06
