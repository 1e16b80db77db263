"""Stiffness calibration by eq. (54): known factors are recovered."""

from __future__ import annotations

import pytest

from crane_env.sysid.calibration import (
    CalibrationError,
    calibrate,
    campaign_measurements,
    synthetic_measurements,
)
from crane_env.sysid.virtual import make_campaign

TRUE = {"c_tz": 0.8, "c_jy": 1.2, "c_tx": 1.1}
POINTS = [
    dict(payload_mass=m, hook_mass=150.0, sling_length=2.0, rope_length=l, trolley_position=x)
    for m, x, l in [(600.0, 35.0, 20.0), (1000.0, 25.0, 10.0), (300.0, 15.0, 20.0)]
]


def _truth(name):
    return TRUE.get(name, 1.0)


@pytest.mark.parametrize("method", ["frequency", "determinant"])
def test_noise_free_recovered(params, method):
    ms = synthetic_measurements(params, POINTS, TRUE)
    r = calibrate(params, ms, method=method)
    assert r.success and not r.fixed
    for n, v in r.factors.items():
        assert v == pytest.approx(_truth(n), rel=0.01), (n, v)
    assert abs(r.frequency_residuals).max() < 1e-4


@pytest.mark.parametrize("method", ["frequency", "determinant"])
def test_noisy_within_ci(params, method):
    """0.5 % frequency noise: the 95 % intervals hold the true factors (>= 85 % of 60)."""
    inside = []
    for seed in range(12):
        ms = synthetic_measurements(params, POINTS, TRUE, rel_noise=0.005, seed=seed)
        r = calibrate(params, ms, method=method)
        assert set(r.ci95) == set(r.factors)
        for n, (lo, hi) in r.ci95.items():
            inside.append(lo <= _truth(n) <= hi)
            assert hi - lo < 0.1 and abs(r.factors[n] - _truth(n)) < 0.05
    assert sum(inside) / len(inside) >= 0.85, sum(inside)


def test_degenerate_inputs(params):
    ms = synthetic_measurements(params, POINTS[:1], TRUE)
    with pytest.raises(CalibrationError, match="cannot determine"):
        calibrate(params, ms[:3])
    # only radial modes measured: the slewing-only stiffnesses are held with a warning
    radial = [m for m in ms if m.direction == "radial"] + [
        m for m in synthetic_measurements(params, POINTS[1:], TRUE) if m.direction == "radial"
    ]
    with pytest.warns(UserWarning, match="held at their start values"):
        r = calibrate(params, radial)
    assert set(r.fixed) == {"c_tx", "c_tz", "i_zz_j"}
    assert r.factors["c_jy"] == pytest.approx(1.2, rel=0.01)
    assert r.factors["c_tz"] == 1.0 and "c_tz" not in r.ci95
    with pytest.raises(CalibrationError, match="unknown stiffness"):
        calibrate(params, ms, names=("c_xx",))


def test_from_virtual_campaign(tmp_path, params):
    """A campaign made with hidden stiffness factors is calibrated back from its files."""
    vc = make_campaign(
        tmp_path / "c", seed=2, grid={"payload": (600.0, 1000.0), "trolley": (25.0,),
        "rope": (15.0,)}, excitations=("lift_off", "free_decay"), duration=12.0,
        stiffness_factors={"c_tz": 0.8, "c_jy": 1.2}, damping={"structural": 0.02},
        free_decay_energy=(1.0, 20.0), ideal=True,
    )  # fmt: skip
    ms = campaign_measurements(vc.campaign)
    r = calibrate(vc.campaign.load_parameters(), ms)
    assert r.factors["c_tz"] == pytest.approx(0.8, rel=0.03)
    assert r.factors["c_jy"] == pytest.approx(1.2, rel=0.03)
    for n in ("c_tx", "c_ty", "i_zz_j"):
        assert r.factors[n] == pytest.approx(1.0, rel=0.03)
