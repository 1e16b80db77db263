"""Steps of the diagnosis that measured data need: drive rest from noisy records, and a
mechanism separated from the stiffness factor that would absorb it."""

from __future__ import annotations

import numpy as np
import pytest

from crane_env.modal.analysis import modal_analysis
from crane_env.model.extensions import build_model
from crane_env.model.parameters import OperatingPoint
from crane_env.sysid.calibration import FrequencyMeasurement, calibrate
from crane_env.sysid.estimators import free_window
from crane_env.sysid.schema import Experiment

FS = 50.0  # [Hz]


def _record(rng, with_cmd: bool, keep_moving: bool = False, tau: float = 0.25) -> Experiment:
    """An emergency stop as a logger records it: the slewing drive brakes from 0.084
    rad/s at 0.12 rad/s^2 (0.7 s), a first-order lag ``tau`` behind the command;
    every measured column with white noise and a bias, the commands exact."""
    t = np.arange(0.0, 30.0, 1.0 / FS)
    cmd = np.where(t < 0.7, 0.12, 0.0)
    acc = np.zeros_like(t)
    for i in range(1, len(t)):  # the lag, exact per sample for a held command
        a = np.exp(-(t[i] - t[i - 1]) / tau)
        acc[i] = a * acc[i - 1] + (1 - a) * cmd[i - 1]
    speed = -0.084 + np.cumsum(acc) / FS
    speed = np.where(speed > 0, 0.0, speed)
    if keep_moving:
        speed = np.full_like(t, 0.02)
    gamma = np.cumsum(speed) / FS
    data = {
        "t": t,
        "gamma": gamma + 2e-3 + 5e-5 * rng.standard_normal(len(t)),
        "gamma_dot": speed + 5e-5 + 2e-4 * rng.standard_normal(len(t)),
        "x_tr": 35.0 + 1e-2 + 1e-3 * rng.standard_normal(len(t)),
        "x_tr_dot": 5e-4 + 1e-3 * rng.standard_normal(len(t)),
        "l": 20.0 + 1e-3 * rng.standard_normal(len(t)),
        "l_dot": -5e-4 + 1e-3 * rng.standard_normal(len(t)),
    }
    if with_cmd:
        data |= {"gamma_ddot_cmd": cmd, "x_tr_ddot_cmd": 0 * t, "l_ddot_cmd": 0 * t}
    return Experiment("estop", "estop.csv", "emergency_stop", 600.0, 150.0, 20.0, 2.0, 35.0,
                      columns=tuple(data), data=data, nominal_dt=1.0 / FS)  # fmt: skip


@pytest.mark.parametrize("with_cmd", [True, False])
def test_free_window_on_noisy_drive_records(with_cmd):
    rng = np.random.default_rng(11)
    e = _record(rng, with_cmd)
    start = e.t[free_window(e).start]
    # the lagged drive is at rest (within 6 noise sigmas, 1.2e-3 rad/s) 0.7 s + a few
    # lag time constants after the braking command began, never before the command ends
    assert 0.7 < start < 0.7 + 8 * 0.25
    # a drive still moving at the end of the record never rests: no window
    moving = _record(rng, with_cmd, keep_moving=True)
    w = free_window(moving)
    assert w.start == w.stop == len(moving)


def _measurements(params, truth: dict, c_slew: float) -> list[FrequencyMeasurement]:
    """Structural frequencies of a crane with a slewing-gear spring, over a payload and
    trolley sweep, with 0.05 % scatter (what a free decay's estimate carries)."""
    rng = np.random.default_rng(5)
    built = params.scaled(**truth)
    out = []
    for m, x in ((300.0, 35.0), (600.0, 35.0), (1000.0, 30.0), (600.0, 15.0), (600.0, 25.0),
                 (1500.0, 25.0)):  # fmt: skip
        op = OperatingPoint(m, 150.0, 2.0)
        res = modal_analysis(build_model(built, op, {"slewing_compliance": {"c_slew": c_slew}}),
                             x, 20.0, check=False)  # fmt: skip
        for f, d, k in zip(res.frequency_hz, res.directions, res.kinds, strict=True):
            if k in ("tower_bending", "tower_torsion", "jib_radial", "jib_slewing_bending") \
                    and f < 20.0:  # fmt: skip
                fm = f * (1 + 5e-4 * rng.standard_normal())
                out.append(FrequencyMeasurement(m, 150.0, 2.0, 20.0, x, d, fm, 5e-4 * f, k))
    return out


def test_joint_fit_separates_gear_from_torsion(params):
    truth, c_slew = {"c_tz": 0.9, "c_jy": 1.08}, 2.5e8
    meas = _measurements(params, truth, c_slew)

    def factory(p, o, x):
        return build_model(p, o, {"slewing_compliance": {"c_slew": x["c_slew"]}})

    joint = calibrate(params, meas, model_factory=factory, extra={"c_slew": (1e9, 1e6, 1e10)})
    assert joint.extra["c_slew"] == pytest.approx(c_slew, rel=0.03)
    assert joint.factors["c_tz"] == pytest.approx(0.9, abs=0.01)
    assert joint.factors["c_jy"] == pytest.approx(1.08, abs=0.005)
    lo, hi = joint.extra_ci95["c_slew"]
    assert lo < c_slew < hi
    assert joint.correlation("c_slew", "c_tz") < 0  # in series: a softer gear, a stiffer tower
    # without the gear, only the torsion factor can take it up, and it does
    gear_modes = [m for m in meas if m.frequency < 7.5 or m.kind != "tower_torsion"]
    base = calibrate(params, gear_modes, loss="soft_l1", f_scale=2.5)
    assert base.factors["c_tz"] < 0.9 - 0.05


@pytest.mark.parametrize("quiet", [False, True])
def test_diagnosis_steps_draw_a_progress_bar(monkeypatch, quiet):
    import io
    import types

    import crane_env.util.progress as prog
    from crane_env.sysid.state import DiagnosisState

    out = io.StringIO()
    real = prog.progress
    monkeypatch.setattr(prog, "progress", lambda *a, **k: real(*a, **k, enabled=True,
                                                                stream=out, interval=0.0))
    dg = types.SimpleNamespace(ray_tasks=None, quiet=quiet, workers=1)
    assert DiagnosisState.map(dg, lambda d, x: 2 * x, [1, 2, 3], "estimate") == [2, 4, 6]
    assert ("identify: estimate" in out.getvalue()) is not quiet


def test_verdict_scores_the_final_model_over_its_own_terms():
    """A model with new DOFs is scored over more estimates: its limit is that of its terms."""
    from types import SimpleNamespace

    from scipy.stats import chi2 as chi2_dist

    from crane_env.sysid.selection import verdict
    from crane_env.sysid.terms import SIGNIFICANCE, UNEXPLAINED_FACTOR

    n0, n1 = 60, 75
    q0, q1 = (float(chi2_dist.ppf(SIGNIFICANCE, n)) for n in (n0, n1))
    c1 = UNEXPLAINED_FACTOR * (q0 + q1) / 2  # above the base model's limit, below its own
    dg = SimpleNamespace(notes=[])
    found = [{"effect": "jib_radial_bending"}]
    assert verdict(dg, found, 2 * c1, n0, c1, n1) == ("explained", q0)
    assert verdict(dg, found, 2 * c1, n0, c1)[0] == "unexplained"  # same terms as the base
    assert verdict(dg, [], c1, n0, c1, n1)[0] == "unexplained"  # no finding: the base's limit


def test_survey_table_gives_the_main_parameter_error():
    """The survey's per-case line: median and largest |estimate / true - 1| of what was found."""
    from benchmarks.identify_seeds import markdown, parameter_error

    def row(seed, ratio, ok=True):
        eff = {"parameter": "tau", "true": 0.3}
        if ratio is not None:
            eff.update(ratio=ratio, estimate=0.3 * ratio, gain=0.5)
        return {"case": "drive_lag", "seed": seed, "ok": ok, "failures": [] if ok else ["x"],
                "verdict": "explained", "named": ["drive_lag"] if ratio else [],
                "effects": {"drive_lag": eff}, "identify_seconds": 10.0}  # fmt: skip

    rows = [row(1, 1.02), row(2, 0.95), row(3, 1.10), row(4, None, ok=False)]
    assert parameter_error(rows) == "5.0 / 10.0 % (3 of 4 found)"
    assert parameter_error([row(4, None, ok=False)]) == "not found (0 of 1)"
    assert parameter_error([{**row(5, None), "effects": {}}]) == "-"
    assert "| drive_lag | 3/4 | 5.0 / 10.0 % (3 of 4 found) | 4 | 10 |" in markdown(rows,
                                                                                 ["drive_lag"])


def test_identify_in_worker_processes_gives_the_serial_report(tmp_path):
    """``workers=2`` (forked copies of the diagnosis) reproduces the serial report exactly,
    frequency-extension fits and their joint calibrations included."""
    from crane_env.sysid.diagnosis import identify
    from crane_env.sysid.virtual import hidden_effect_campaign

    vc, _ = hidden_effect_campaign(tmp_path / "c", 1, ("rope_elasticity",), ideal=True)
    a = identify(vc.path, extensions=["rope_elasticity", "drive_lag"])
    b = identify(vc.path, extensions=["rope_elasticity", "drive_lag"], workers=2)
    assert a.report == b.report
    assert [f["effect"] for f in a.report["findings"]] == ["rope_elasticity"]
