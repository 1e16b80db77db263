"""Frequency and damping estimators: FFT, matrix pencil + NLS, uncertainty coverage."""

from __future__ import annotations

import numpy as np
import pytest

from crane_env.sysid.estimators import (
    STRUCTURAL_KINDS,
    ModeEstimate,
    estimate_modes,
    experiment_modes,
    fft_peaks,
    match_modes,
    matrix_pencil,
)
from crane_env.sysid.virtual import make_campaign, true_modes

FS = 50.0  # [Hz]


def damped(f, zeta, amp, phase, t):
    """Free response of one mode with natural frequency f [Hz] and damping ratio zeta."""
    wn = 2 * np.pi * f
    return amp * np.exp(-zeta * wn * t) * np.cos(wn * np.sqrt(1 - zeta**2) * t + phase)


def test_fft_clean_sinusoid_within_interpolation_error():
    T = 20.0
    t = np.arange(0, T, 1 / FS)
    for f0 in (0.6123, 1.2345, 6.789):
        (f, a), *_ = fft_peaks(np.cos(2 * np.pi * f0 * t + 0.4), FS)
        assert abs(f - f0) < 0.01 / T  # a hundredth of the FFT bin width 1/T
        assert a == pytest.approx(1.0, rel=0.02)


def test_pencil_noise_free_poles_exact():
    t = np.arange(0, 10, 1 / FS)
    y = damped(1.5, 0.02, 1.0, 0.3, t) + damped(4.0, 0.05, 0.5, 1.0, t)
    s = matrix_pencil(y, 1 / FS, 4)
    s = s[s.imag > 0]
    s = s[np.argsort(np.abs(s))]
    np.testing.assert_allclose(np.abs(s) / (2 * np.pi), [1.5, 4.0], rtol=1e-8)
    np.testing.assert_allclose(-s.real / np.abs(s), [0.02, 0.05], rtol=1e-6)


def _coverage(truth, seeds, T=10.0, noise=0.05, offset=0.2):
    t = np.arange(0, T, 1 / FS)
    hits = np.zeros((len(truth), 2))
    for seed in seeds:
        rng = np.random.default_rng(seed)
        y = offset + noise * rng.normal(size=t.size)
        for f, z, a, ph in truth:
            y = y + damped(f, z, a, ph, t)
        est = estimate_modes(t, y)
        assert len(est) == len(truth), (seed, est)
        for k, (f, z, _, _) in enumerate(truth):
            hits[k, 0] += abs(est[k].frequency - f) <= 2 * est[k].frequency_std
            hits[k, 1] += abs(est[k].damping - z) <= 2 * est[k].damping_std
    return hits / len(seeds)


def test_one_mode_uncertainty_coverage():
    cov = _coverage([(1.5, 0.02, 1.0, 0.3)], range(60))
    assert np.all(cov >= 0.85), cov


def test_two_close_modes_uncertainty_coverage():
    # 0.08 Hz apart: less than one FFT bin (0.1 Hz) of the 10 s record
    cov = _coverage([(1.5, 0.02, 1.0, 0.3), (1.58, 0.01, 0.7, 1.0)], range(60))
    assert np.all(cov >= 0.85), cov


def test_gaps_masked_fit_agrees():
    t = np.arange(0, 10, 1 / FS)
    rng = np.random.default_rng(1)
    y = damped(2.0, 0.03, 1.0, 0.0, t) + 0.02 * rng.normal(size=t.size)
    keep = np.ones(t.size, bool)
    keep[120:140] = keep[300:310] = False
    full = estimate_modes(t, y)[0]
    tk, yk = t[keep], y[keep]
    part = estimate_modes(tk, yk, segment=slice(120, 280))[0]
    assert abs(part.frequency - full.frequency) < 3 * part.frequency_std
    assert abs(part.damping - 0.03) < 3 * part.damping_std
    assert part.frequency_std > full.frequency_std  # fewer samples, larger uncertainty


def test_match_gating():
    class Modal:
        n_modes = 3
        directions = ("radial",) * 3
        kinds = ("pendulum", "jib_radial", "tower_bending")
        frequency_hz = np.array([0.1, 1.25, 1.55])

    def est(f):
        return ModeEstimate(f, 0.02, 1.0, 1e-3, 1e-3, 0.1)

    ms = match_modes([est(1.252), est(1.544), est(1.657)], Modal(), "radial",
                     kinds=STRUCTURAL_KINDS)  # fmt: skip
    assert [(m.kind, round(m.estimate.frequency, 3)) for m in ms] == [
        ("jib_radial", 1.252), ("tower_bending", 1.544)]  # fmt: skip


@pytest.fixture(scope="module")
def damped_campaign(tmp_path_factory):
    return make_campaign(
        tmp_path_factory.mktemp("est") / "c", seed=0, grid={"payload": (600.0,),
        "trolley": (30.0,), "rope": (15.0,)}, excitations=("lift_off", "set_down", "free_decay"),
        damping={"structural": 0.02, "pendulum": 0.005}, duration=16.0,
        free_decay_energy=(1.0, 20.0), gaps=1, ideal=True,
    )  # fmt: skip


def test_end_to_end_virtual_campaign(damped_campaign):
    """Known structural damping 0.02: frequencies within 1 %, damping within 3 sigma."""
    vc = damped_campaign
    found = set()
    for e in vc.campaign.experiments:
        res = true_modes(e, vc.params, damping=vc.damping)
        dirs = ("radial",) if e.excitation != "free_decay" else ("slewing",)
        for d in dirs:
            ms = match_modes(experiment_modes(e, d), res, d, kinds=STRUCTURAL_KINDS)
            for m in ms:
                found.add((e.excitation, d, m.kind))
                assert abs(m.relative_error) < 0.01, m
                zeta = res.damping_ratios[m.mode]
                assert abs(m.estimate.damping - zeta) <= 3 * m.estimate.damping_std, m
    for exc in ("lift_off", "set_down"):
        assert {(exc, "radial", "jib_radial"), (exc, "radial", "tower_bending")} <= found
    for kind in ("tower_torsion", "tower_bending", "jib_slewing_bending"):
        assert ("free_decay", "slewing", kind) in found


def test_short_window_is_an_error(damped_campaign):
    e = damped_campaign.campaign.experiments[0]
    with pytest.raises(ValueError, match="too short"):
        experiment_modes(e, "radial", window=slice(0, 100))
