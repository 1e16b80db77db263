"""The analytic variable-projection Jacobian gives the fit of the finite-difference one.

:func:`fit_damped_sinusoids` refines the poles by Levenberg-Marquardt on the
variable-projection residual with the Jacobian of :class:`VariableProjection`;
``jacobian="2-point"`` runs the same iteration on forward differences of the same
residual. Both stop at the same least-squares minimum, so the estimates agree to
what the tolerances (``ftol = xtol = 1e-12``) leave open: the cost within about
1e-12 relative, which moves a parameter by ``sqrt(2 N 1e-12)`` ~ 1e-4 of its
standard error at N ~ 1e4 residuals. The tests allow 1e-2 standard errors and a
1e-5 relative change of the standard errors (they are evaluated at the minimum).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from crane_env.sysid import spectral
from crane_env.sysid.spectral import (
    VariableProjection,
    fit_damped_sinusoids,
    matrix_pencil,
    select_order,
)

ROOT = Path(__file__).resolve().parents[2]
FIELD = Path(os.environ.get("CRANE_ENV_FIELD_SAMPLES", ROOT.parent / "shared" / "field-samples"))
FS = 50.0  # [Hz]
#: (natural frequency [Hz], damping ratio, amplitudes per channel)
MODES = ((0.55, 0.004, (1.0, 0.3, 0.05)), (1.24, 0.01, (0.2, 1.0, 0.4)),
         (1.55, 0.002, (0.05, 0.1, 1.0)))  # fmt: skip


def record(seed: int = 0, noise: float = 0.05, gap: bool = True):
    """Three channels of three damped modes with white noise; a gap of 2 s when ``gap``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 30.0, 1.0 / FS)
    if gap:
        t = t[(t < 12.0) | (t > 14.0)]
    Y = np.zeros((len(t), 3))
    for f, z, amps in MODES:
        wn = 2 * np.pi * f
        for c, a in enumerate(amps):
            ph = rng.uniform(0, 2 * np.pi)
            Y[:, c] += a * np.exp(-z * wn * t) * np.cos(wn * np.sqrt(1 - z * z) * t + ph)
    Y += 0.1 + noise * rng.standard_normal(Y.shape)
    return t, Y


def true_theta(scale: float = 0.0, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = []
    for f, z, _ in MODES:
        wn = 2 * np.pi * f
        th += [z * wn, wn * np.sqrt(1 - z * z)]
    return np.array(th) * (1 + scale * rng.standard_normal(len(th)))


def model(t, theta, coef):
    """The model of :mod:`crane_env.sysid.spectral` written out, channels stacked."""
    y = np.tile(coef[-1], (len(t), 1))
    for k in range(len(theta) // 2):
        e = np.exp(-theta[2 * k] * t)
        ph = theta[2 * k + 1] * t
        y += np.outer(e * np.cos(ph), coef[2 * k]) + np.outer(e * np.sin(ph), coef[2 * k + 1])
    return y.ravel(order="F")


def numeric_jacobian(t, Y, theta, offset):
    def r(th):
        return VariableProjection(t, Y, th, offset).r.ravel(order="F")

    # central differences, step ~ eps^(1/3) relative
    h = 6e-6 * np.maximum(np.abs(theta), 1.0)
    return np.column_stack([(r(theta + h[j] * e) - r(theta - h[j] * e)) / (2 * h[j])
                            for j, e in enumerate(np.eye(len(theta)))])  # fmt: skip


@pytest.mark.parametrize("offset", [True, False])
def test_jacobian_is_the_derivative_of_the_residual(offset):
    """Golub-Pereyra Jacobian against central differences (truncation ~1e-9 relative)."""
    t, Y = record()
    theta = true_theta(scale=0.02)
    J = VariableProjection(t, Y, theta, offset).jacobian()
    J_num = numeric_jacobian(t, Y, theta, offset)
    assert J.shape == (Y.size, len(theta))
    np.testing.assert_allclose(J, J_num, rtol=0, atol=1e-6 * np.abs(J_num).max())


def test_reduced_problem_has_the_geometry_of_the_full_one():
    """|r|^2, J^T r and J^T J of the rows Levenberg-Marquardt sees equal the full ones."""
    t, Y = record()
    vp = VariableProjection(t, Y, true_theta(scale=0.02), True)
    J, r = vp.jacobian(), vp.r.ravel(order="F")
    f_red, J_red = vp.reduced()
    assert len(f_red) < len(r) / 50
    assert f_red @ f_red == pytest.approx(r @ r, rel=1e-13)
    np.testing.assert_allclose(J_red.T @ f_red, J.T @ r, rtol=0,
                               atol=1e-12 * np.abs(J.T @ r).max())  # fmt: skip
    np.testing.assert_allclose(J_red.T @ J_red, J.T @ J, rtol=0,
                               atol=1e-13 * np.abs(J.T @ J).max())  # fmt: skip


def test_jacobian_svd_branch_equals_cholesky_branch(monkeypatch):
    """The branch for an ill-conditioned basis (SVD) is the same Jacobian as the fast one."""
    t, Y = record()
    theta = true_theta(scale=0.02)
    fast = VariableProjection(t, Y, theta, True)
    assert fast.cho is not None

    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError

    monkeypatch.setattr(spectral, "cho_factor", singular)
    slow = VariableProjection(t, Y, theta, True)
    assert slow.svd is not None
    np.testing.assert_allclose(slow.r, fast.r, rtol=0, atol=1e-12 * np.abs(Y).max())
    np.testing.assert_allclose(slow.jacobian(), fast.jacobian(), rtol=0,
                               atol=1e-9 * np.abs(fast.jacobian()).max())  # fmt: skip


def test_model_derivatives_are_the_derivatives_of_the_model():
    """d(model)/d(theta) at fixed amplitudes (the pole columns of the covariance's Jacobian)."""
    t, Y = record(gap=False)
    theta = true_theta(scale=0.01)
    vp = VariableProjection(t, Y, theta, True)
    h = 1e-6 * np.abs(theta)
    D_num = np.column_stack([
        (model(t, theta + h[j] * e, vp.coef) - model(t, theta - h[j] * e, vp.coef)) / (2 * h[j])
        for j, e in enumerate(np.eye(len(theta)))])  # fmt: skip
    D = vp.model_derivatives()
    np.testing.assert_allclose(D, D_num, rtol=0, atol=1e-7 * np.abs(D_num).max())


def assert_same_fit(a, b, what: str = ""):
    """Two fits of one record: same modes within the optimiser's tolerance."""
    assert len(a.modes) == len(b.modes), what
    for ma, mb in zip(a.modes, b.modes, strict=True):
        assert abs(ma.frequency - mb.frequency) < 1e-2 * mb.frequency_std, what
        assert abs(ma.damping - mb.damping) < 1e-2 * mb.damping_std, what
        assert abs(ma.amplitude - mb.amplitude) < 1e-2 * mb.amplitude_std, what
        std_a = [ma.frequency_std, ma.damping_std, ma.amplitude_std]
        std_b = [mb.frequency_std, mb.damping_std, mb.amplitude_std]
        np.testing.assert_allclose(std_a, std_b, rtol=1e-5, err_msg=what)
        np.testing.assert_allclose(ma.amplitudes, mb.amplitudes, rtol=1e-6, err_msg=what)
        assert ma.channel == mb.channel, what
    np.testing.assert_allclose(a.noise_std, b.noise_std, rtol=1e-8, err_msg=what)
    rss_a, rss_b = np.sum(a.residual**2), np.sum(b.residual**2)
    assert rss_a == pytest.approx(rss_b, rel=1e-8), what


@pytest.mark.parametrize("covariance", ["ls", "hac"])
@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_fit_equals_finite_difference_fit(covariance, seed):
    """Same poles, amplitudes and standard errors from the same start (pencil + BIC poles)."""
    t, Y = record(seed)
    poles, _ = select_order(t, Y / Y.std(axis=0), 4, 0.0, 0.98 * FS / 2, 0.3, True,
                            slice(0, int(12.0 * FS)))  # fmt: skip
    fast = fit_damped_sinusoids(t, Y, poles, covariance=covariance)
    ref = fit_damped_sinusoids(t, Y, poles, covariance=covariance, jacobian="2-point")
    assert fast.success and ref.success
    assert_same_fit(fast, ref)
    # and the estimates are the modes of the record, within a few standard errors
    for f, z, _ in MODES:
        (m,) = [m for m in fast.modes if abs(m.frequency - f) < 0.05]
        assert abs(m.frequency - f) < 5 * m.frequency_std
        assert abs(m.damping - z) < 5 * m.damping_std


def test_covariance_is_the_least_squares_covariance():
    """cov = s^2 (J^T J)^-1 with J the model's Jacobian over [poles, amplitudes] (numeric)."""
    t, Y = record(2, gap=False)
    t, Y = t[::4], Y[::4, :2]
    fit = fit_damped_sinusoids(t, Y, true_theta()[1::2] * 1j - true_theta()[0::2],
                               weights=np.ones(2))  # fmt: skip
    K = len(fit.sigma)
    th = np.empty(2 * K)
    th[0::2], th[1::2] = fit.sigma, fit.omega
    x0 = np.concatenate([th, fit.coef.ravel(order="F")])
    nb = fit.coef.shape[0]

    def full(x):
        return model(t - t[0], x[: 2 * K], x[2 * K :].reshape(nb, -1, order="F"))

    h = 1e-6 * np.maximum(np.abs(x0), 1e-3)
    J = np.column_stack([(full(x0 + h[j] * e) - full(x0 - h[j] * e)) / (2 * h[j])
                         for j, e in enumerate(np.eye(len(x0)))])  # fmt: skip
    r = fit.residual.ravel(order="F")
    cov = np.linalg.inv(J.T @ J) * (r @ r) / (len(r) - len(x0))
    np.testing.assert_allclose(np.sqrt(np.diag(fit.cov)), np.sqrt(np.diag(cov)), rtol=1e-5)


def test_jacobian_option_is_checked():
    t, Y = record()
    with pytest.raises(ValueError, match="jacobian"):
        fit_damped_sinusoids(t, Y, np.array([-0.01 + 3.5j]), jacobian="3-point")


@pytest.mark.skipif(not (FIELD / "FS1" / "campaign.toml").is_file(),
                    reason=f"no field samples at {FIELD}")  # fmt: skip
@pytest.mark.parametrize(("eid", "direction"), [("estop_0600kg_x35_l20", "slewing"),
                                                 ("lift_1500kg_x35_l20", "radial")])  # fmt: skip
def test_field_record_analytic_equals_finite_difference(eid, direction):
    """A measured record (noise, bias, anti-alias filter): both Jacobians, same estimates."""
    from crane_env.sysid.campaign import read_campaign
    from crane_env.sysid.estimators import DIRECTION_CHANNELS, free_window, gap_segments

    (exp,) = [e for e in read_campaign(FIELD / "FS1").experiments if e.id == eid]
    win = free_window(exp)
    t = exp.t[win]
    Y = np.column_stack([exp.column(c)[win] for c in DIRECTION_CHANNELS[direction]])
    seg = max(gap_segments(t, exp.nominal_dt), key=lambda s: s.stop - s.start)
    dt = float(np.median(np.diff(t[seg])))
    poles, _ = select_order(t, Y / Y.std(axis=0), 8, 0.0, 0.49 / dt, 0.3, True, seg)
    fast = fit_damped_sinusoids(t, Y, poles)
    ref = fit_damped_sinusoids(t, Y, poles, jacobian="2-point")
    assert len(fast.modes) >= 3
    assert_same_fit(fast, ref, exp.id)


@pytest.mark.parametrize("channels", [1, 3])
def test_pencil_gram_by_lag_sums_equals_the_hankel_svd(channels):
    """Matrix pencil poles from the Gram matrix built by lag sums = from the SVD of H itself."""
    t, Y = record(3, gap=False)
    Y = Y[:, :channels]
    L, order, dt = 250, 8, 1.0 / FS
    idx = np.arange(len(t) - L)[:, None] + np.arange(L + 1)[None, :]
    H = np.vstack([Y[idx, c] for c in range(channels)])
    Vm = np.linalg.svd(H, full_matrices=False)[2][:order].T
    z = np.linalg.eigvals(np.linalg.lstsq(Vm[:-1], Vm[1:], rcond=None)[0])
    ref = np.log(z.astype(complex)) / dt
    s = matrix_pencil(Y if channels > 1 else Y[:, 0], dt, order, L)
    assert len(s) == len(ref) == order
    s, ref = s[np.lexsort((s.real, s.imag))], ref[np.lexsort((ref.real, ref.imag))]
    np.testing.assert_allclose(s, ref, rtol=1e-8)
