"""The virtual instrumented crane's realism: logger, true structure, field plans, decoys."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from scipy.signal import welch

from crane_env.cli.campaign import register as add_campaign_parser
from crane_env.modal.analysis import modal_analysis
from crane_env.model.parameters import OperatingPoint
from crane_env.model.simulation import CraneModel
from crane_env.sysid.calibration import STIFFNESS_NAMES
from crane_env.sysid.campaign import read_campaign
from crane_env.sysid.decoys import (
    COM_SHIFT_RANGE,
    TILT_RANGE,
    decoy_campaign,
    jib_second_moment,
)
from crane_env.sysid.recording import (
    DEFAULT_NOISE,
    ENCODER_RESOLUTION,
    REALISTIC_BIAS,
    REALISTIC_NOISE,
    low_pass,
    rotation_matrix,
)
from crane_env.sysid.schema import CMD_COLUMNS, DRIVE_COLUMNS, IMU_COLUMNS, SWAY_COLUMNS
from crane_env.sysid.virtual import (
    FIELD_EXCITATIONS,
    HIDDEN_RANGES,
    IDEAL_HIDDEN_RANGES,
    STIFFNESS_SPREAD,
    field_plan,
    hidden_effect_campaign,
    make_campaign,
    relative_equilibrium,
    true_structure_draw,
)

POINT = {"payload_mass": 1000.0, "trolley_position": 30.0, "rope_length": 15.0}
PLAN = [(POINT, "lift_off"), (POINT, "emergency_stop")]
MEASURED = (*DRIVE_COLUMNS, *IMU_COLUMNS, *SWAY_COLUMNS)


def _group(col: str) -> str:
    if col in DRIVE_COLUMNS:
        return col
    if col in SWAY_COLUMNS:
        return "sway"
    return "gyro" if "_gyro_" in col else "acc"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Seed 4: realistic, realistic without noise and bias, ideal, ideal without noise."""
    root = tmp_path_factory.mktemp("virtual")
    kw = dict(seed=4, plan=PLAN, duration=10.0)
    return {
        "real": make_campaign(root / "real", **kw),
        "quiet": make_campaign(root / "quiet", noise=0, bias=0, **kw),
        "ideal": make_campaign(root / "ideal", ideal=True, **kw),
        "ideal_quiet": make_campaign(root / "ideal_quiet", ideal=True, noise=0, bias=0, **kw),
    }


def test_noise_and_bias_on_every_measured_column(runs):
    """Against the noise-free run of the same seed: each column's noise and bias as specified."""
    real, quiet = runs["real"], runs["quiet"]
    for e, q in zip(real.campaign.experiments, quiet.campaign.experiments, strict=True):
        bias = real.truth[e.id]["bias"]
        assert set(bias) == set(MEASURED)
        for col in MEASURED:
            d = e.column(col) - q.column(col)
            g = _group(col)
            sigma = REALISTIC_NOISE[g]
            res = ENCODER_RESOLUTION.get(col, 0.0)
            expected = math.sqrt(sigma**2 + res**2 / 6)  # two roundings of the encoder count
            assert 0.7 * expected < np.std(d) < 1.4 * expected, (e.id, col, np.std(d), expected)
            # the mean offset is the drawn bias (filtered noise: ~n/4 independent samples)
            tol = 5 * expected / math.sqrt(len(d) / 4) + res
            assert abs(np.mean(d) - bias[col]) < tol, (e.id, col)
            assert bias[col] != 0.0
        for col in ENCODER_RESOLUTION:  # quantised encoders
            counts = e.column(col) / ENCODER_RESOLUTION[col]
            np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    # the bias spread: rms over the experiments' columns of the order of its specification
    z = [b / REALISTIC_BIAS[_group(c)] for t in real.truth.values() for c, b in t["bias"].items()]
    assert 0.3 < np.sqrt(np.mean(np.square(z))) < 2.0


def test_commands_exact(runs):
    stops = [vc.campaign.experiments[1] for vc in runs.values()]
    p = runs["real"].params
    n_brake = math.ceil(p.slewing.max_speed / p.slewing.emergency_deceleration / 0.1 - 1e-9)
    for e in stops:
        assert e.slewing_speed == pytest.approx(p.slewing.max_speed)  # full speed
        cmd = e.column("gamma_ddot_cmd")
        brake = e.column("t") < n_brake * 0.1 - 1e-9
        np.testing.assert_array_equal(cmd[brake], -p.slewing.max_speed / (n_brake * 0.1))
        np.testing.assert_array_equal(cmd[~brake], 0.0)
        for col in CMD_COLUMNS:
            np.testing.assert_array_equal(e.column(col), stops[0].column(col))


def test_stiffness_factors_drawn_per_seed(runs, params, tmp_path):
    vc = runs["real"]
    f = vc.stiffness_factors
    assert set(f) == set(STIFFNESS_NAMES)
    assert all(1 - STIFFNESS_SPREAD <= v <= 1 + STIFFNESS_SPREAD for v in f.values())
    assert max(abs(v - 1.0) for v in f.values()) > 0.02
    for n in ("c_tx", "c_ty", "c_tz", "c_jy", "i_zz_j"):
        assert getattr(vc.params, n) == pytest.approx(getattr(params, n) * f[n], rel=1e-12)
    # the written data sheet stays the nominal one, and no truth is written
    assert vc.campaign.load_parameters().c_tz == pytest.approx(params.c_tz, rel=1e-12)
    names = {p.name for p in vc.path.iterdir()}
    assert names == {"campaign.toml", "reference.toml"} | {e.file for e in vc.campaign.experiments}
    draws = [true_structure_draw(s, STIFFNESS_SPREAD, 0.0)[0] for s in range(20)]
    allf = np.array([[d[n] for n in STIFFNESS_NAMES] for d in draws])
    assert allf.min() >= 0.8 and allf.max() <= 1.2 and allf.min() < 0.85 and allf.max() > 1.15
    assert len({tuple(r) for r in allf}) == 20  # different per seed
    assert true_structure_draw(4, STIFFNESS_SPREAD, 0.0)[0] == f
    # given factors replace the draw for their keys; ideal keeps the data sheet
    given = make_campaign(tmp_path / "g", seed=4, plan=PLAN[:1], duration=1.0,
                          stiffness_factors={"c_tz": 0.9})  # fmt: skip
    assert given.stiffness_factors == {**f, "c_tz": 0.9}
    assert runs["ideal"].stiffness_factors == dict.fromkeys(STIFFNESS_NAMES, 1.0)
    assert runs["ideal"].params == params


def test_anti_alias_filter():
    fs = 100.0
    t = np.arange(2000) / fs
    for f, lo, hi in ((2.0, 0.99, 1.01), (40.0, 0.0, 0.06)):
        y = low_pass(np.sin(2 * np.pi * f * t), 20.0, fs, 0.0)
        amp = np.sqrt(2) * np.std(y[500:])
        assert lo < amp < hi, (f, amp)
    np.testing.assert_allclose(low_pass(np.full(50, 9.81), 20.0, fs), 9.81, rtol=1e-12)


def test_recorded_noise_spectrum(runs):
    """Noise alone (realistic minus noise-free): flat in band, attenuated near Nyquist."""

    def band_ratio(noisy, quiet):
        pw = []
        for e, q in zip(noisy.campaign.experiments, quiet.campaign.experiments, strict=True):
            for col in IMU_COLUMNS:
                d = e.column(col) - q.column(col)
                f, p = welch(d - d.mean(), fs=50.0, nperseg=128)
                pw.append(p / p[(f > 1) & (f < 10)].mean())
        p = np.mean(pw, axis=0)
        return p[(f >= 22.5) & (f <= 25.0)].mean()

    assert band_ratio(runs["real"], runs["quiet"]) < 0.45  # |H(22.5..25 Hz)|^2 <= 0.4
    assert band_ratio(runs["ideal"], runs["ideal_quiet"]) > 0.7  # white: no filter


def test_misalignment(runs, tmp_path):
    rot = runs["real"].imu_rotations
    half = math.radians(0.3)
    for imu in ("jib_imu", "tower_imu"):
        v = np.array(rot[imu]["misalignment"])
        assert np.all(np.abs(v) <= half) and math.radians(0.05) < np.linalg.norm(v) < 0.6 * 0.0175
        assert rot[imu]["mounting"] == [0.0, 0.0, 0.0]
    aligned = make_campaign(tmp_path / "a", seed=4, plan=PLAN[:1], duration=10.0, noise=0,
                            bias=0, misalignment=0.0)  # fmt: skip
    e, a = runs["quiet"].campaign.experiments[0], aligned.campaign.experiments[0]
    for imu in ("jib", "tower"):
        v = rot[f"{imu}_imu"]["misalignment"]
        R = rotation_matrix(v)
        f_al = np.stack([a.column(f"{imu}_acc_{c}") for c in "xyz"], axis=1)
        f_mis = np.stack([e.column(f"{imu}_acc_{c}") for c in "xyz"], axis=1)
        np.testing.assert_allclose(f_mis, f_al @ R, atol=1e-9)  # v_imu = R^T v
        # gravity leaks into the horizontal axes by about g |v_xy|
        assert np.max(np.abs(f_mis - f_al)) > 9.81 * 0.5 * np.linalg.norm(v[:2])


def test_ideal_keeps_the_ideal_crane(runs):
    ideal, quiet = runs["ideal"], runs["ideal_quiet"]
    assert ideal.ideal and not runs["real"].ideal
    assert ideal.instruments["anti_alias_cutoff"] is None and ideal.instruments["resolution"] == {}
    lift = ideal.campaign.experiments[0]
    np.testing.assert_array_equal(lift.column("x_tr"), POINT["trolley_position"])
    np.testing.assert_array_equal(lift.column("gamma"), 0.0)
    np.testing.assert_array_equal(lift.column("gamma_dot"), 0.0)
    for col in IMU_COLUMNS:  # only IMU noise and bias (DEFAULT_NOISE), drives exact
        d = lift.column(col) - quiet.campaign.experiments[0].column(col)
        sigma = DEFAULT_NOISE[_group(col)]
        assert 0.8 * sigma < np.std(d) < 1.2 * sigma
    # the noise-free ideal IMUs: the model's sensors at the sample times, exactly
    p = ideal.params
    model = CraneModel(p, OperatingPoint(POINT["payload_mass"], p.hook_mass, 2.0))
    v = p.slewing.max_speed
    x0 = relative_equilibrium(model, POINT["trolley_position"], POINT["rope_length"], v)
    stop = quiet.campaign.experiments[1]
    a0 = stop.column("gamma_ddot_cmd")[0]
    s = model.sensors(x0, (a0, 0.0, 0.0), quiet.campaign.sensors["jib_imu"].position,
                      quiet.campaign.sensors["tower_imu"].position)  # fmt: skip
    row = np.concatenate([s["jib_gyro"], s["jib_acc"], s["tower_gyro"], s["tower_acc"]])
    np.testing.assert_allclose([stop.column(c)[0] for c in IMU_COLUMNS], row, rtol=1e-12,
                               atol=1e-15)  # fmt: skip
    assert stop.column("gamma_dot")[0] == v
    assert all(v == [0.0, 0.0, 0.0] for r in ideal.imu_rotations.values() for v in r.values())


def test_deterministic_per_seed(runs, tmp_path):
    a = make_campaign(tmp_path / "a", seed=4, plan=PLAN[:1], duration=10.0)
    b = make_campaign(tmp_path / "b", seed=5, plan=PLAN[:1], duration=10.0)
    name = a.campaign.experiments[0].file
    assert (a.path / name).read_bytes() == (runs["real"].path / name).read_bytes()
    assert (a.path / name).read_bytes() != (b.path / name).read_bytes()
    assert a.stiffness_factors != b.stiffness_factors


def test_field_plan_and_hidden_effect_campaign(params, tmp_path):
    plans = [field_plan(params, np.random.default_rng(s)) for s in (1, 2)]
    for plan in plans:
        assert len(plan) == 24
        exc = [e for _, e in plan]
        assert exc.count("set_down") == 3 and exc.count("lift_off") >= 10
        assert exc.count("emergency_stop") >= 10 and set(exc) == set(FIELD_EXCITATIONS)
        pts = [p for p, _ in plan]
        assert all(p["payload_mass"] <= params.max_payload(p["trolley_position"]) for p in pts)
        for key in ("payload_mass", "trolley_position", "rope_length"):
            assert len({p[key] for p in pts}) >= 4, key  # sweeps over each
    assert plans[0] != plans[1]
    vc, eff = hidden_effect_campaign(tmp_path / "h", 1, ("drive_lag",), n_experiments=3,
                                     duration=6.0)  # fmt: skip
    lo, hi = HIDDEN_RANGES["drive_lag"]
    assert lo <= eff["drive_lag"]["tau"] <= hi and HIDDEN_RANGES["drive_lag"] == (0.1, 0.5)
    assert [e.excitation for e in vc.campaign.experiments] == ["lift_off", "emergency_stop",
                                                               "set_down"]  # fmt: skip
    stop = vc.campaign.experiments[1]
    assert stop.slewing_speed == pytest.approx(params.slewing.max_speed)
    assert not vc.ideal and vc.instruments["anti_alias_cutoff"] == pytest.approx(20.0)
    _, eff2 = hidden_effect_campaign(tmp_path / "h2", 2, ("drive_lag",), n_experiments=1,
                                     duration=2.0)  # fmt: skip
    assert eff2 != eff
    assert IDEAL_HIDDEN_RANGES["rope_elasticity"] == (0.6e6, 1.5e6)
    assert HIDDEN_RANGES["rope_elasticity"] == (3e6, 6e6)


def test_decoys(tmp_path, params):
    kw = dict(n_experiments=2, duration=6.0)
    plain, _ = hidden_effect_campaign(tmp_path / "plain", 7, (), **kw)
    tilted, truth = decoy_campaign(tmp_path / "tilt", 7, "tilted_imu", **kw)
    assert truth["expected_verdict"] == "unexplained"
    assert TILT_RANGE[0] <= truth["tilt"] <= TILT_RANGE[1]
    R_mount = rotation_matrix(truth["rotation_vector"])
    R_mis = rotation_matrix(tilted.imu_rotations["jib_imu"]["misalignment"])
    for e, p in zip(tilted.campaign.experiments, plain.campaign.experiments, strict=True):
        b = np.array([tilted.truth[e.id]["bias"][f"jib_acc_{c}"] for c in "xyz"])
        f_t = np.array([e.column(f"jib_acc_{c}").mean() for c in "xyz"])
        f_p = np.array([p.column(f"jib_acc_{c}").mean() for c in "xyz"])
        # same noise and bias draws: the tilted IMU reads the plain one's signal turned
        np.testing.assert_allclose(f_t, (f_p - b) @ R_mis.T @ R_mount @ R_mis + b, atol=2e-3)
        # gravity in the horizontal axes: g sin(tilt), far beyond misalignment and bias
        dxy = np.linalg.norm(f_t[:2] - f_p[:2])
        assert dxy == pytest.approx(9.81 * math.sin(truth["tilt"]), rel=0.1)
        for col in ("tower_acc_x", "tower_gyro_z", "x_tr"):  # the other sensors as before
            np.testing.assert_array_equal(e.column(col), p.column(col))
    heavy, truth = decoy_campaign(tmp_path / "jib", 7, "jib_mass_distribution", **kw)
    sheet = read_campaign(heavy.path).load_parameters()  # the data sheet stays nominal
    assert sheet.mu0 == params.mu0 and sheet.s_j == params.s_j and heavy.params.mu0 != params.mu0
    assert COM_SHIFT_RANGE[0] <= truth["com_shift"] <= COM_SHIFT_RANGE[1]
    q, p0 = heavy.params, plain.params
    l = q.l_j
    assert q.mu0 * l + q.mu1 * l**2 / 2 == pytest.approx(p0.mu0 * l + p0.mu1 * l**2 / 2)
    assert q.s_j == pytest.approx(p0.s_j + truth["com_shift"])
    assert truth["second_moment_ratio"] == pytest.approx(jib_second_moment(q)
                                                         / jib_second_moment(p0))  # fmt: skip
    assert truth["second_moment_ratio"] > 1.2
    assert heavy.stiffness_factors == plain.stiffness_factors and q.c_jy == p0.c_jy
    # the heavier outer jib lowers its radial and slewing-bending modes
    op = OperatingPoint(300.0, q.hook_mass, 2.0)
    fr = [modal_analysis(CraneModel(x, op), 30.0, 15.0, check=False) for x in (q, p0)]
    for kind in ("jib_radial", "jib_slewing_bending"):
        f_q, f_p = (r.omega[list(r.kinds).index(kind)] for r in fr)
        assert f_q < 0.97 * f_p, kind
    e, p = heavy.campaign.experiments[0], plain.campaign.experiments[0]
    assert np.std(e.column("jib_acc_z") - p.column("jib_acc_z")) > 10 * REALISTIC_NOISE["acc"]
    with pytest.raises(NotImplementedError, match="rocking"):
        decoy_campaign(tmp_path / "x", 7, "foundation_rocking")
    with pytest.raises(ValueError, match="unknown decoy"):
        decoy_campaign(tmp_path / "x", 7, "wind")


def test_cli_ideal_flag(tmp_path):
    ap = argparse.ArgumentParser()
    add_campaign_parser(ap.add_subparsers())
    base = ["campaign", "--payload", "600", "--trolley", "30", "--rope", "15", "--duration", "1",
            "--excitations", "lift_off"]  # fmt: skip
    for flag, out in (([], "real"), (["--ideal"], "ideal")):
        args = ap.parse_args([*base, "--out", str(tmp_path / out), *flag])
        assert args.func(args) == 0
    real = read_campaign(tmp_path / "real").experiments[0]
    ideal = read_campaign(tmp_path / "ideal").experiments[0]
    np.testing.assert_array_equal(ideal.column("x_tr"), 30.0)
    assert np.std(real.column("x_tr")) > 1e-4 and real.column("x_tr")[0] != 30.0
