"""The diagnosis on field samples that another simulation recorded.

The three campaigns of ``../shared/field-samples`` (or ``$CRANE_ENV_FIELD_SAMPLES``)
were written by an independent simulation of the reference crane with a data
logger that behaves like a real one (noise and bias on every column, encoders and
drive speeds included, an anti-alias filter, emergency stops from full speed). The
answers are in the folder's ``ANSWERS.md``; these tests require them from the
files alone. Skipped where the folder is absent (a clone without the shared data).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from crane_env.sysid.diagnosis import identify

ROOT = Path(__file__).resolve().parents[2]
FIELD = Path(os.environ.get("CRANE_ENV_FIELD_SAMPLES", ROOT.parent / "shared" / "field-samples"))

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (FIELD / "FS1" / "campaign.toml").is_file(),
                       reason=f"no field samples at {FIELD}"),  # fmt: skip
]


def _diagnose(name: str) -> dict:
    return identify(FIELD / name).report


def _finding(report: dict, effect: str) -> dict:
    return next(f for f in report["findings"] if f["effect"] == effect)


def test_fs1_nothing_hidden_gives_none():
    rep = _diagnose("FS1")
    assert rep["verdict"] == "none", rep["base"]["candidates"]
    assert rep["findings"] == []
    # calibration, not a cause: the factors stay within a few per cent of the data sheet
    for name, f in rep["base"]["calibration"]["factors"].items():
        assert abs(f["value"] - 1.0) < 0.05, (name, f)


def test_fs2_structural_damping_and_drive_lag():
    rep = _diagnose("FS2")
    assert rep["verdict"] == "explained", rep["base"]["candidates"]
    assert {f["effect"] for f in rep["findings"]} == {"structural_damping", "drive_lag"}
    zeta = _finding(rep, "structural_damping")["parameters"]["zeta_s"]
    tau = _finding(rep, "drive_lag")["parameters"]["tau"]
    # ANSWERS.md: zeta 0.015 on every structural mode, tau 0.25 s on all three drives
    assert zeta["ci95"][0] <= 0.015 * 1.1 and zeta["ci95"][1] >= 0.015 * 0.9, zeta
    assert abs(zeta["value"] / 0.015 - 1) < 0.1, zeta
    assert abs(tau["value"] / 0.25 - 1) < 0.1, tau


def test_fs3_slewing_gear_not_absorbed_into_torsion():
    rep = _diagnose("FS3")
    assert rep["verdict"] == "explained", rep["base"]["candidates"]
    assert [f["effect"] for f in rep["findings"]] == ["slewing_compliance"]
    f = _finding(rep, "slewing_compliance")
    c_slew = f["parameters"]["c_slew"]["value"]
    assert abs(c_slew / 2.5e8 - 1) < 0.1, c_slew
    # the stiffness calibration finds the built crane, with the gear beside it
    factors = {n: v["value"] for n, v in f["joint_calibration"]["factors"].items()}
    assert abs(factors["c_tz"] - 0.90) < 0.02, factors
    assert abs(factors["c_jy"] - 1.08) < 0.02, factors
    # and the report shows the trade-off: the base model's c_tz absorbs the gear
    base_row = f["profile"][-1]
    assert base_row["c_slew"] is None and base_row["factors"]["c_tz"] < factors["c_tz"] - 0.05
    assert min(r["chi2"] for r in f["profile"]) < base_row["chi2"]
