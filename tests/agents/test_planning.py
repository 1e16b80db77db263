"""The LQR's reference re-planned on the nonlinear design model (agents.baselines.planning).

The swing a reference leaves is measured independently of the planner: the
design model is simulated with :meth:`crane_env.model.simulation.CraneModel.simulate`
(the model's own integrator, DOP853 at 0.01 s, not the planner's RK4 rollouts nor
its batch stepping) through the reference and 20 s at rest, and the energy ``E`` of
each pendulum mode of the linearisation at the target, averaged over those 20 s, is
turned into the payload swing of a simple pendulum holding it, ``A = sqrt(2 E L / (m g))``
(L = l + l_dp, m = payload + hook), root sum of squares over the two modes.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg as sla

import crane_env  # noqa: F401  (registers the envs)
from agents.baselines import make_baseline
from agents.baselines.lqr import SETTLED, TAIL_MAX, LQRPolicy
from agents.baselines.lqr_design import design_problem, discretise, solve_dare, solve_designs
from agents.baselines.planning import (
    OMEGA_DT,
    correction_basis,
    pendulum_state,
    pendulum_swing,
    plan_reference,
    rk4_substeps,
    rollout_tables,
)
from agents.baselines.trapezoid import integrate_profile
from agents.evaluate import run_episode
from agents.policy import context_from_env
from crane_env.envs.randomization import STIFFNESS_KEYS
from crane_env.modal.analysis import modal_analysis

#: 1200 kg, trolley 30 -> 15 m, a 90 degree slew and hoisting 20 -> 8 m, data-sheet
#: structure, no initial sway: centrifugal and Coriolis loads and a frequency change
NL_MOVE = {
    "payload_mass": 1200.0, "hook_mass": 150.0, "sling_length": 2.0,
    "rope_length": 20.0, "rope_target": 8.0,
    "trolley_start": 30.0, "trolley_target": 15.0,
    "slewing_target": math.pi / 2, "initial_sway": 0.0,
    **{k: 1.0 for k in STIFFNESS_KEYS},
}  # fmt: skip
WINDOW = 20.0  # [s]


def _context(fixed=NL_MOVE, **kw):
    env = gym.make("crane_env/CraneTransport-v0", randomization=fixed, **kw)
    env.reset(seed=0)
    return env, context_from_env(env)


def _swing_after(ctx, table: np.ndarray) -> float:
    """Payload swing [m] the design model keeps after ``table`` (module docstring)."""
    model, T = ctx.model, ctx.control_period
    s = ctx.start
    x0 = model.rest_state(gamma=s[0], x_tr=s[1], l=s[2])
    n_rest = round(WINDOW / T)
    full = np.vstack([table, np.zeros((n_rest, 3))])
    traj = model.simulate(x0, full, len(full) * T, T)
    assert traj.status == "ok"
    X = traj.x[-round(WINDOW / model.dt) :]
    np.testing.assert_allclose(X[:, 23:26], 0.0, atol=1e-12)  # drives at rest
    res = modal_analysis(model, float(ctx.target[1]), float(ctx.target[2]), check=False)
    P = res.linear.M @ res.shapes
    L = ctx.target[2] + model.op.sling_length
    mass = model.op.payload_mass + model.op.hook_mass
    total = 0.0
    for direction in ("slewing", "radial"):
        k = res.modes(direction=direction, kind="pendulum")[0]
        eta = (X[:, :10] - res.x0[:10]) @ P[:, k]
        etad = X[:, 13:23] @ P[:, k]
        E = float(np.mean(0.5 * (etad**2 + res.omega[k] ** 2 * eta**2)))  # [J]
        total += 2.0 * E * L / (mass * model.params.g)
    return math.sqrt(total)


@pytest.mark.parametrize("method, rel", [("broyden", 0.05), ("fd", 0.02)])
def test_planned_reference_ends_without_swing_on_the_nonlinear_model(method, rel):
    """The linear design's ZVD reference leaves the nonlinear crane swinging (measured
    146 mm on NL_MOVE); the planned one less than the planner's tolerance of 0.1 mm
    (measured 0.036 mm by Broyden's iteration, 0.006 mm by the finite-difference
    chord), measured independently (module docstring). Before planning the planner's
    own measure agrees with it within 2 % on the model itself (measured 0.5 %: the 20 s
    mean of the energy against the state at the reference's end, nonlinear exchange),
    within 5 % on Broyden's reduced model, which holds the jib's slewing bending
    (measured 2.6 %)."""
    _, ctx = _context()
    linear = LQRPolicy(nonlinear_reference=False)
    linear.reset(ctx)
    p = LQRPolicy(plan_method=method)
    p.reset(ctx)
    plan = p.plan
    assert plan.ok, plan.reason
    assert plan.swing[1] < 1e-4 and plan.swing[0] > 0.1
    before, after = _swing_after(ctx, linear.ref_acc), _swing_after(ctx, p.ref_acc)
    assert before == pytest.approx(plan.swing[0], rel=rel)
    assert after < 1e-4 and before > 0.1
    assert 1 <= plan.iterations <= 3


@pytest.mark.parametrize("seed", range(3000, 3006))
def test_planned_reference_ends_without_swing_on_training_episodes(seed):
    """Training-range episodes (their design model: the data sheet at the episode's
    operating point): the plan by Broyden's iteration leaves less than 0.1 mm of swing
    on the model's own integrator, measured independently (module docstring; measured
    0.001-0.039 mm), where the linear design's reference leaves 44-386 mm."""
    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=seed)
    ctx = context_from_env(env)
    p = LQRPolicy()
    p.reset(ctx)
    assert p.plan.ok, p.plan.reason
    assert _swing_after(ctx, p.ref_acc) < 1e-4 < p.plan.swing[0]


def test_rollouts_agree_with_the_models_integrator():
    """The planner's RK4 rollouts (a step at ``omega dt <= OMEGA_DT`` for the stiffest
    mode, inside RK4's stability limit 2 sqrt 2 on the imaginary axis) end NL_MOVE's
    linear reference with the pendulum modes where the model's own integrator (DOP853,
    0.01 s) does, to 1 % of the plan's tolerance of 0.1 mm (measured 0.0003 mm), and the
    drives exactly where the table takes them (zero-order hold)."""
    _, ctx = _context()
    model, T = ctx.model, ctx.control_period
    lin = LQRPolicy(nonlinear_reference=False)
    lin.reset(ctx)
    res = modal_analysis(model, float(ctx.target[1]), float(ctx.target[2]), check=False)
    n_sub = rk4_substeps(model, res, T)
    assert T * res.omega.max() / n_sub <= OMEGA_DT < 2.0 * math.sqrt(2.0)
    s = ctx.start
    x0 = model.rest_state(gamma=s[0], x_tr=s[1], l=s[2])
    X, status = rollout_tables(model, x0, lin.ref_acc[None], T, np.zeros((1, model.n_m), bool),
                               np.array([n_sub]))  # fmt: skip
    assert status[0] == 0
    traj = model.simulate(x0, lin.ref_acc, len(lin.ref_acc) * T, T)
    diff = pendulum_state(res, X[0, -1]) - pendulum_state(res, traj.x[-1])
    assert pendulum_swing(res, model, diff) < 1e-6
    pos, vel = integrate_profile(lin.ref_acc, s, T)
    np.testing.assert_allclose(X[0][:, 10:13], pos, atol=1e-9)
    np.testing.assert_allclose(X[0][:, 23:26], vel, atol=1e-9)


def test_observed_reference_is_the_filter_run_along_the_plan():
    """``observed_reference`` is the observer of ``act`` run step by step on the plan's rope
    angles and rates with the plan as known input (measurement update, then time update,
    matrices scheduled at each state), then on past the reference with the crane at rest
    until the pendulum-mode estimate is below SETTLED: here written as that loop."""
    _, ctx = _context()
    p = LQRPolicy()
    p.reset(ctx)
    states, table = p.plan.states, p.ref_acc
    eta = np.zeros(p.schedule["Ao"].shape[-1])
    out = []
    for k in range(len(table) + 1):
        x = states[k]
        d = p.scheduled(x[11], x[12])
        y = np.array([x[6] - d["phi0"][0], x[19], x[7] - d["phi0"][1], x[20]])
        eta = eta + d["L"] @ (y - d["C"] @ eta)
        out.append(eta)
        if k < len(table):
            eta = d["Ao"] @ eta + d["Bo"] @ table[k]
    for _ in range(round(TAIL_MAX / ctx.control_period)):
        if np.abs(d["C"][:, :4] @ eta[:4]).max() < SETTLED:
            break
        eta = (np.eye(len(eta)) - d["L"] @ d["C"]) @ d["Ao"] @ eta
        out.append(eta)
    out[-1] = np.zeros_like(eta)
    out = np.array(out)
    assert p.ref_eta.shape == out.shape and len(out) > len(table) + 1
    np.testing.assert_allclose(p.ref_eta, out, rtol=0, atol=1e-9 * np.abs(out).max())


def test_doubling_riccati_solutions_are_scipys():
    """The schedule's Riccati equations, solved together by doubling (``solve_dare``),
    against :func:`scipy.linalg.solve_discrete_are` one by one: the LQR's and the
    filter's equations of every node agree to 1e-9 of the largest entry, and the LQR
    gains to 1e-8."""
    _, ctx = _context()
    p = LQRPolicy()
    p.reset(ctx)
    problems = [
        design_problem(ctx.model, x, l, ctx.control_period, p.a_max, p.settings,
                       None, p.radial_observer)
        for x in p.nodes_x for l in p.nodes_l
    ]  # fmt: skip
    c = problems[0]["c"]
    Ad, Bd = discretise(np.stack([q["A"] for q in problems]),
                        np.stack([q["B"] for q in problems]), ctx.control_period)  # fmt: skip
    A, B, Ao = Ad[:, c, c], Bd[:, c], Ad[:, 6:, 6:]
    Q = np.stack([q["Q"][c, c] for q in problems])
    R = np.stack([q["R"] for q in problems])
    X = solve_dare(A, B, Q, R)
    C = np.stack([q["C"] for q in problems])
    W, V = (np.stack([q[k] for q in problems]) for k in ("W", "V"))
    S = solve_dare(np.swapaxes(Ao, 1, 2), np.swapaxes(C, 1, 2), W, V)
    for i, q in enumerate(problems):
        X_ref = sla.solve_discrete_are(A[i], B[i], Q[i], R[i])
        np.testing.assert_allclose(X[i], X_ref, rtol=0, atol=1e-9 * np.abs(X_ref).max())
        S_ref = sla.solve_discrete_are(Ao[i].T, C[i].T, W[i], V[i])
        np.testing.assert_allclose(S[i], S_ref, rtol=0, atol=1e-9 * np.abs(S_ref).max())
        K = np.linalg.solve(R[i] + B[i].T @ X_ref @ B[i], B[i].T @ X_ref @ A[i])
        np.testing.assert_allclose(solve_designs([q])[0]["K"][:, c], K, rtol=0,
                                   atol=1e-8 * np.abs(K).max())  # fmt: skip


def test_planned_reference_keeps_targets_and_limits():
    """The correction changes neither the drives' final positions nor their final speeds
    (it is orthogonal to constants and ramps on the control grid), the plan stays within
    the drive limits, and only slewing and trolley are corrected."""
    _, ctx = _context()
    p = LQRPolicy()
    p.reset(ctx)
    pos, vel = integrate_profile(p.ref_acc, ctx.start, ctx.control_period)
    np.testing.assert_allclose(pos[-1], ctx.target, atol=1e-9)
    np.testing.assert_allclose(vel[-1], 0.0, atol=1e-12)
    assert np.all(np.abs(p.ref_acc) <= ctx.a_max)
    assert np.all(np.abs(vel) <= ctx.v_max)
    # the design model's drives followed the plan (no clipping by its drive limits)
    np.testing.assert_allclose(p.plan.states[:, 10:13], pos, atol=1e-6)
    linear = LQRPolicy(nonlinear_reference=False)
    linear.reset(ctx)
    np.testing.assert_array_equal(p.ref_acc[:, 2], linear.ref_acc[:, 2])  # hoist unchanged
    res = modal_analysis(ctx.model, float(ctx.target[1]), float(ctx.target[2]), check=False)
    basis = correction_basis(res, len(p.ref_acc), ctx.control_period, ctx.a_max)
    k = np.arange(len(p.ref_acc))
    np.testing.assert_allclose(basis.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("k,bkj->bj", k, basis), 0.0, atol=1e-9)


def test_lqr_on_its_design_model_applies_the_plan_without_feedback():
    """On the design model itself (data-sheet structure, no structural damping, no initial
    sway, no noise) the LQR tracking the planned reference and the observer's estimate
    along it (``observed_reference``) commands the planned accelerations: its feedback
    stays below 1e-5 of full scale during the reference (measured 7.5e-6: the plan's
    states are the planner's RK4 rollout, which integrates the observer's faster modes
    less exactly than the env's DOP853; 1.5e-6, float32 actions, with ``plan_method=
    "fd"``) and below 2e-3 after it (measured 5.3e-4; 9e-4 with the observer modes not
    weighted: past the reference the estimate's reference assumes the crane exactly at
    rest, the plan leaves 0.04 mm and the faster modes), and the crane arrives when the
    reference ends (the start of the hold). With the linear design's reference the
    feedback has to remove the swing of NL_MOVE (measured: up to 4.8 % of full scale
    during the reference, 65 % after it)."""
    for nonlinear in (True, False):
        env, ctx = _context(structural_damping=0.0)
        p = LQRPolicy(nonlinear_reference=nonlinear)
        obs, info = env.reset(seed=0)
        p.reset(context_from_env(env))
        n = len(p.ref_acc)
        fb = []
        for k in range(n + 100):
            a = p.act(obs, info)
            ff = p.ref_acc[k] / ctx.a_max if k < n else np.zeros(3)
            fb.append(np.abs(a - ff).max())
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        hold = env.unwrapped.core.hold_time
        if nonlinear:
            assert max(fb[:n]) < 1e-5 and max(fb) < 2e-3
            assert info["success"]
            assert info["time_s"] - hold <= n * ctx.control_period + 1e-9
        else:
            assert max(fb[:n]) > 0.01 and max(fb) > 0.1


def test_planned_lqr_arrives_sooner_with_less_sway():
    """Training-range episode 3002 of the validation seeds (slewing, hoisting, initial
    sway, randomised structure): the planned reference's LQR arrives 27.6 s / 1.9 mm,
    the linear design's 40.6 s / 31 mm (measured). Bounds: 5 s and 10 mm better."""
    env = gym.make("crane_env/CraneTransport-v0")
    new = run_episode(env, make_baseline("LQR"), 3002)
    old = run_episode(env, make_baseline("LQR-linear"), 3002)
    assert new.success and old.success
    assert new.transport_time_s < old.transport_time_s - 5.0
    assert new.residual_sway_m < old.residual_sway_m - 0.01


def test_plan_falls_back_to_the_linear_reference():
    """Where the plan cannot be used the LQR keeps the linear design's reference exactly,
    says why (``plan.reason``) and warns: an unshaped short trolley move (less than a
    pendulum period; a shaper lengthens every move by one), a reference at the speed
    limits (the correction would exceed them; the design model clamps its drives, so
    the plan would otherwise converge on a clipped motion), a correction beyond the
    acceleration limits and an iteration that may not run."""
    short = {**NL_MOVE, "trolley_target": 29.5, "slewing_target": 0.0, "rope_target": 20.0}
    _, ctx = _context(short)
    p = LQRPolicy(reference_shaper=None)
    q = LQRPolicy(reference_shaper=None, nonlinear_reference=False)
    with pytest.warns(UserWarning, match="linear reference used"):
        p.reset(ctx)
    q.reset(ctx)
    assert not p.plan.ok and "pendulum period" in p.plan.reason
    for key in ("ref_acc", "ref_err", "ref_vel", "ref_eta"):
        np.testing.assert_array_equal(getattr(p, key), getattr(q, key))
    _, ctx = _context()
    p = LQRPolicy(speed_fraction=1.0)
    with pytest.warns(UserWarning, match="speeds exceed the drive limits"):
        p.reset(ctx)
    q = LQRPolicy(speed_fraction=1.0, nonlinear_reference=False)
    q.reset(ctx)
    np.testing.assert_array_equal(p.ref_acc, q.ref_acc)
    q = LQRPolicy(nonlinear_reference=False)
    q.reset(ctx)
    # limits just above the reference's own peaks: only the correction can exceed them
    tight = np.abs(q.ref_acc).max(axis=0) * (1 + 1e-6)
    out = plan_reference(ctx.model, ctx.start, ctx.target, q.ref_acc, ctx.control_period,
                         tight, ctx.v_max)  # fmt: skip
    assert not out.ok and "accelerations exceed" in out.reason
    out = plan_reference(ctx.model, ctx.start, ctx.target, q.ref_acc, ctx.control_period,
                         ctx.a_max, ctx.v_max, max_iter=0)  # fmt: skip
    assert not out.ok and "no convergence" in out.reason
    np.testing.assert_array_equal(out.table, q.ref_acc)
    assert out.states is None
    with pytest.raises(ValueError, match="method must be one of"):
        plan_reference(ctx.model, ctx.start, ctx.target, q.ref_acc, ctx.control_period,
                       ctx.a_max, ctx.v_max, method="newton")  # fmt: skip
    with pytest.raises(ValueError, match="plan_method must be one of"):
        LQRPolicy(plan_method="newton")


def test_sway_damping_lqr_has_no_plan():
    """Sway damping has no transport reference: nothing is planned, the LQR is the linear one."""
    env = gym.make("crane_env/CraneSwayDamping-v0")
    env.reset(seed=0)
    ctx = context_from_env(env)
    p = LQRPolicy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p.reset(ctx)
    assert p.plan is None and len(p.ref_acc) == 0
