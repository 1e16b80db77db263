"""Long tests (``make test-slow``): not in the default suite."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import excite_modes

from crane_env.model.parameters import OperatingPoint
from crane_env.model.simulation import CraneModel

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("kinematics", ["paper", "consistent"])
def test_energy_conserved_over_ten_minutes(params, kinematics):
    """600 s of free motion, every mode excited with 200 J: the energy error grows linearly.

    A fixed-step Runge-Kutta method has a secular (linear in time) energy
    error, O(dt^8) per unit time for DOP853; the default suite's bound of 1e-3
    over 60 s thus extends to 1e-2 over 600 s. Linear growth is checked too:
    after 600 s the drift is at most 15 times the drift after 60 s (an
    instability would grow exponentially).
    """
    model = CraneModel(params, OperatingPoint(900.0, 150.0, 2.0), kinematics=kinematics)
    x0 = model.rest_state(x_tr=25.0, l=12.0)
    e_rest = sum(model.energy(x0))
    x = excite_modes(model, x0, energy_per_mode=200.0, seed=3)
    tr = model.simulate(x, np.zeros((6000, 3)), 600.0, interval=0.1)
    assert tr.status == "ok"
    E = np.array([sum(model.energy(xx)) for xx in tr.x[::100]])  # every second
    drift = np.abs(E - E[0]) / (E[0] - e_rest)
    assert drift.max() < 1e-2
    assert drift[600] < 15 * max(drift[60], 1e-12)


def test_identify_24_experiments_names_the_slewing_gear():
    """The README's diagnosis benchmark: 24 realistic experiments, a slewing gear hidden."""
    from benchmarks.bench_identify import bench_identify

    res = bench_identify(24)
    assert res["verdict"] == "explained"
    assert res["findings"] == ["slewing_compliance"]
    assert abs(res["c_slew"] / res["c_slew_true"] - 1) < 0.2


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
