"""``LQR-identified``: lag compensation, design model from a diagnosis, cache, no leak."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import crane_env  # noqa: F401
from agents.baselines import BASELINE_NAMES, EXTRA_BASELINE_NAMES, make_baseline
from agents.baselines.commissioning import DiagnosisCache, diagnosis_summary
from agents.baselines.identified import IdentifiedLQRPolicy, LagCompensator, design_model
from agents.policy import context_from_env
from crane_env.envs import randomization as rnd
from crane_env.envs.field import dof_effects
from crane_env.model.coordinates import QA_DOT
from crane_env.model.extensions import ExtendedCraneModel, lag_filter

T = 0.1  # [s] control period of the envs
A_MAX = np.array([0.02, 0.4, 0.5])  # data-sheet drive accelerations [rad/s^2, m/s^2, m/s^2]


def field_context(seed: int = 1000):
    env = gym.make("crane_env/CraneTransport-v0", randomization="field")
    env.reset(seed=seed)
    return env, context_from_env(env)


def report_dict(factors: dict, findings: list[dict], verdict: str = "explained") -> dict:
    """The parts of an identify report that the design reads (crane_env.sysid.diagnosis)."""
    return {
        "verdict": verdict, "findings": findings, "partial": [],
        "base": {"calibration": {"factors": {k: {"value": v} for k, v in factors.items()}},
                 "held_out": {"error": 3.0, "final_error": 1.5}},
    }  # fmt: skip


# ------------------------------------------------------------------ lag compensation
def analytic_means(wanted: np.ndarray, tau: float) -> np.ndarray:
    """Period means of a first-order lag whose output is brought to ``wanted[k]`` at the end
    of period k from ``wanted[k - 1]`` at its start (zero before the first): with ``a(t) =
    u + (a0 - u) exp(-t / tau)`` and ``a(T) = w``, the mean is ``g w + (1 - g) a0``,
    ``g = (1 - beta) / (1 - alpha)``, ``alpha = exp(-T / tau)``, ``beta = tau (1 - alpha) / T``."""
    alpha = math.exp(-T / tau)
    beta = tau / T * (1.0 - alpha)
    g = (1.0 - beta) / (1.0 - alpha)
    prev = np.vstack([np.zeros((1, 3)), wanted[:-1]])
    return g * wanted + (1.0 - g) * prev


def test_lag_compensation_brings_the_lag_output_to_the_wanted_acceleration():
    """On crane_env's own discretisation of the lag (lag_filter) at the field step, the
    lag output at every control instant is the wanted acceleration of the period before,
    and the period means are the analytic ones; without compensation the same lag leaves
    the drives far behind."""
    tau, dt = 0.35, 0.005
    n_sub = round(T / dt)
    comp = LagCompensator(tau, T, A_MAX)
    k = np.arange(120)
    wanted = 0.1 * A_MAX[None, :] * np.sin(2 * np.pi * k / 60.0)[:, None]  # within authority
    u = np.array([comp.command(w) for w in wanted])
    assert np.all(np.abs(u) < A_MAX)  # never clipped here
    a, _ = lag_filter(np.repeat(u, n_sub, axis=0), tau, dt)
    ends = np.empty_like(wanted)
    for j in range(len(k)):  # the lag output at the end of period j, from its last sub-step
        _, ends[j] = lag_filter(np.repeat(u[: j + 1], n_sub, axis=0), tau, dt)
    np.testing.assert_allclose(ends, wanted, atol=1e-12 * A_MAX.max())
    means = a.reshape(len(k), n_sub, 3).mean(axis=1)
    np.testing.assert_allclose(means, analytic_means(wanted, tau), atol=1e-12 * A_MAX.max())
    np.testing.assert_allclose(comp.mean, means[-1], atol=1e-12 * A_MAX.max())
    raw, _ = lag_filter(np.repeat(wanted, n_sub, axis=0), tau, dt)
    lagged = raw.reshape(len(k), n_sub, 3).mean(axis=1)
    assert np.abs(lagged - wanted).max() > 3 * np.abs(means - wanted).max()


def test_lag_compensation_on_the_compiled_lagged_drives():
    """The compiled lagged drive model (ExtendedCraneModel with drive_lag, the envs' lag)
    driven by the compensated commands: the drive speeds grow by the analytic period
    means, so they trail the unlagged drive by ``(1 - g) T a_w`` (the means telescope),
    a delay of ``(1 - g) T`` (about T / 2) where the uncompensated lag delays by ``tau``."""
    tau = 0.4
    comp = LagCompensator(tau, T, A_MAX)
    wanted = np.zeros((60, 3))
    wanted[5:45] = 0.1 * A_MAX * np.sin(np.pi * np.arange(40) / 20.0)[:, None]
    means = analytic_means(wanted, tau)

    def speeds(commands: np.ndarray) -> np.ndarray:
        model = ExtendedCraneModel(effects={"drive_lag": {"tau": tau}})
        model.reset_drive_lag()
        x = model.rest_state(gamma=0.0, x_tr=20.0, l=15.0)
        out = []
        for c in commands:
            x, _ = model.step(x, c, T)
            out.append(x[QA_DOT].copy())
        return np.array(out)

    v = speeds(np.array([comp.command(w) for w in wanted]))
    # the lag is integrated exactly per step; the drives' speed state to round-off
    np.testing.assert_allclose(v, np.cumsum(means, axis=0) * T, atol=1e-9 * A_MAX.max())
    ideal = np.cumsum(wanted, axis=0) * T  # unlagged drives
    alpha = math.exp(-T / tau)
    g = (1.0 - tau / T * (1.0 - alpha)) / (1.0 - alpha)
    np.testing.assert_allclose(v - ideal, -(1.0 - g) * T * wanted, atol=1e-9 * A_MAX.max())
    assert 0.45 < 1.0 - g < 0.5  # the delay: just under half a period
    raw = speeds(wanted)  # a first-order lag trails by about tau a_w: 8 times more here
    assert np.all(np.abs(raw - ideal).max(axis=0) > 5 * np.abs(v - ideal).max(axis=0))


def test_lag_compensation_saturates_within_the_drive_limits_and_tracks_the_true_lag():
    """A step beyond the authority: commands clipped to the limits, and the compensator's
    lag state stays the true lag output (crane_env's lag_filter) through the clipping."""
    tau = 0.5
    comp = LagCompensator(tau, T, A_MAX)
    wanted = np.tile(0.6 * A_MAX, (30, 1))
    u = np.array([comp.command(w) for w in wanted])
    assert np.all(np.abs(u) <= A_MAX + 1e-15)
    assert np.allclose(u[0], A_MAX)  # (0.6 / (1 - alpha) > 1 at tau = 0.5 s)
    _, a_end = lag_filter(np.repeat(u, 20, axis=0), tau, T / 20)
    np.testing.assert_allclose(comp.a, a_end, rtol=1e-12)
    # once caught up, the drives deliver the wanted acceleration again
    np.testing.assert_allclose(comp.mean, 0.6 * A_MAX, rtol=1e-9)


def test_no_lag_is_the_identity():
    comp = LagCompensator(0.0, T, A_MAX)
    w = np.array([0.01, -0.2, 0.3])
    np.testing.assert_array_equal(comp.command(w), w)


# ------------------------------------------------------------- design model and context
def test_context_carries_the_true_crane_and_the_data_sheet_design_model():
    env, ctx = field_context()
    u = env.unwrapped
    d = u.episode.drawn
    crane = ctx.field_crane
    assert crane.stiffness_factors == {k.removeprefix("stiffness_"): d[k]
                                       for k in rnd.STIFFNESS_KEYS}  # fmt: skip
    assert crane.effects == dof_effects(d, u.core.params)
    assert crane.drive_lag_tau == d["drive_lag_tau"]
    assert crane.damping["structural"] == d["zeta_s"]
    assert crane.damping["pendulum"] == d["zeta_p"]
    # the design model is still the data sheet without extensions
    assert ctx.model.params.c_tz == u.core.params.c_tz
    assert ctx.model.n_m == 10


def test_design_model_carries_the_calibrated_factors_and_the_extensions():
    _, ctx = field_context()
    sheet = ctx.model.params
    base = {"c_tx": 1.1, "c_ty": 0.9, "c_tz": 1.05, "c_jy": 0.8, "i_zz_j": 0.7}
    joint = {"c_tx": 1.08, "c_ty": 0.91, "c_tz": 1.2, "c_jy": 0.85, "i_zz_j": 0.75}
    findings = [
        {"effect": "structural_damping", "parameters": {"zeta_s": {"value": 0.004}}},
        {
            "effect": "slewing_compliance",
            "parameters": {"c_slew": {"value": 2.5e8}},
            "joint_calibration": {"factors": {k: {"value": v} for k, v in joint.items()}},
        },
        {"effect": "drive_lag", "parameters": {"tau": {"value": 0.3}}},
    ]
    effects = {"structural_damping": {"zeta_s": 0.004},
               "slewing_compliance": {"c_slew": 2.5e8, "d_slew": 0.0},
               "drive_lag": {"tau": 0.3}}  # fmt: skip
    diag = diagnosis_summary(report_dict(base, findings), effects)
    assert diag["stiffness_factors"] == joint  # the accepted gear's joint calibration
    assert diag["accepted"] == ["structural_damping", "slewing_compliance", "drive_lag"]
    model = design_model(ctx, diag)
    assert isinstance(model, ExtendedCraneModel)
    assert model.n_m == 13 and not model.frozen[11]  # delta_s free
    assert math.isclose(model.params.c_tz, sheet.c_tz * 1.2, rel_tol=1e-12)
    assert math.isclose(model.params.i_zz_j, sheet.i_zz_j * 0.75, rel_tol=1e-12)
    assert model.zeta_s == 0.004 and model.tau == 0.0  # the lag is compensated, not modelled
    assert np.abs(model.D).max() > 0.0  # eq. (40) set at the start
    assert model.op.payload_mass == ctx.model.op.payload_mass  # the load cell's reading
    # nothing accepted: the calibrated data sheet, plain model
    plain = design_model(ctx, diagnosis_summary(report_dict(base, [], "none"), {}))
    assert type(plain).__name__ == "CraneModel" and plain.n_m == 10
    assert math.isclose(plain.params.c_tx, sheet.c_tx * 1.1, rel_tol=1e-12)


def seeded(policy: IdentifiedLQRPolicy, ctx, diagnosis: dict) -> None:
    """Store ``diagnosis`` as the cache entry of ``ctx``'s crane."""
    key = policy.cache.key(ctx.field_crane, policy.settings)
    policy.cache.put(key, ctx.field_crane, policy.settings, diagnosis)


def lag_diagnosis(tau: float) -> dict:
    """A diagnosis that found a drive lag only, the data sheet's stiffnesses."""
    ones = {k: 1.0 for k in ("c_tx", "c_ty", "c_tz", "c_jy", "i_zz_j")}
    return {"verdict": "explained", "accepted": ["drive_lag"],
            "effects": {"drive_lag": {"tau": tau}}, "stiffness_factors": ones,
            "held_out": {}}  # fmt: skip


def test_cached_diagnosis_is_read_and_the_true_crane_does_not_reach_the_design(tmp_path):
    """A cached crane runs no diagnosis (the ``diagnoses`` counter), and the design
    depends on the diagnosis only: two cranes with different true structures but the
    same diagnosis get the same gains, equal to the nominal LQR's where the diagnosis
    is the data sheet."""
    env, ctx = field_context()
    pol = IdentifiedLQRPolicy(cache_dir=tmp_path)
    seeded(pol, ctx, lag_diagnosis(0.3))
    pol.reset(ctx)
    pol.reset(ctx)
    assert pol.diagnoses == 0
    assert pol.lag.tau == 0.3
    K1 = pol.lqr.schedule["K"].copy()
    # another true crane (stiffer, softer gear), same diagnosis
    crane2 = dataclasses.replace(
        ctx.field_crane,
        stiffness_factors={k: 0.5 for k in ctx.field_crane.stiffness_factors},
        effects={**ctx.field_crane.effects, "slewing_compliance": {"c_slew": 1e7}},
    )
    ctx2 = dataclasses.replace(ctx, field_crane=crane2)
    seeded(pol, ctx2, lag_diagnosis(0.3))
    pol.reset(ctx2)
    assert pol.diagnoses == 0
    np.testing.assert_array_equal(pol.lqr.schedule["K"], K1)
    nominal = make_baseline("LQR")
    nominal.reset(ctx)
    np.testing.assert_allclose(K1, nominal.schedule["K"], rtol=1e-9, atol=1e-12)
    # a different crane without an entry is a cache miss
    key2 = DiagnosisCache.key(crane2, pol.settings)
    assert key2 != DiagnosisCache.key(ctx.field_crane, pol.settings)
    assert DiagnosisCache(tmp_path / "empty").get(key2) is None


def test_extended_design_plans_and_acts(tmp_path):
    """The LQR designed on an extended model (all three extra DOFs): its nonlinear plan
    converges on the 13-DOF model and the first actions are finite and bounded."""
    env, ctx = field_context()
    truth_like = {"rope_elasticity": {"ea_per_fall": 4.5e6, "n_falls": 2.0, "l_rope0": 0.0},
                  "slewing_compliance": {"c_slew": 2.0e8, "d_slew": 0.0},
                  "jib_radial_bending": {"ei_y_factor": 0.7}}  # fmt: skip
    pol = IdentifiedLQRPolicy(cache_dir=tmp_path)
    diag = lag_diagnosis(0.2)
    diag["effects"].update(truth_like)
    seeded(pol, ctx, diag)
    pol.reset(ctx)
    assert pol.lqr.plan is not None and pol.lqr.plan.ok, pol.lqr.plan and pol.lqr.plan.reason
    obs, info = env.reset(seed=1000)  # the same episode again, from its start
    for _ in range(20):
        a = pol.act(obs, info)
        assert a.shape == (3,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        obs, _, term, trunc, info = env.step(a)


def test_registered_by_name_not_in_the_default_set(tmp_path):
    assert "LQR-identified" in EXTRA_BASELINE_NAMES
    assert "LQR-identified" not in BASELINE_NAMES
    pol = make_baseline("LQR-identified")
    assert isinstance(pol, IdentifiedLQRPolicy) and pol.name == "LQR-identified"
    _, ctx = field_context()
    with pytest.raises(ValueError, match="field_crane"):
        IdentifiedLQRPolicy(cache_dir=tmp_path).reset(dataclasses.replace(ctx, field_crane=None))


# ------------------------------------------------------------------- end to end (slow)
@pytest.mark.slow
def test_field_episode_end_to_end(tmp_path):
    """One field episode: a real (small) campaign and diagnosis at the first reset, none
    at the second (cache), and the episode arrives."""
    from agents.evaluate import run_episode

    env = gym.make("crane_env/CraneTransport-v0", randomization="field")
    pol = IdentifiedLQRPolicy(cache_dir=tmp_path, n_experiments=6, duration=15.0)
    r1 = run_episode(env, pol, 1000)
    assert pol.diagnoses == 1
    assert set(pol.diagnosis) >= {"verdict", "accepted", "effects", "stiffness_factors"}
    r2 = run_episode(env, pol, 1000)
    assert pol.diagnoses == 1
    assert r1.success and r2.success
    assert r1.residual_sway_m == r2.residual_sway_m
