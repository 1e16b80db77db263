"""Classical baselines: shaper algebra, drive limits, and physics-level checks in the env.

Residual sway is measured on the *true* episode model after all drives have
stopped: the states over a 20 s window (> 2 pendulum periods) are projected
on the modes of the linearisation at the final operating point, and the
energy ``E`` of the lowest slewing (or radial) pendulum mode is turned into
the equivalent payload sway amplitude ``A = sqrt(2 E L / (m g))`` [m] (a
simple pendulum of length L = l + l_dp and mass m = payload + hook holding
E; the env's ``info["sway_m"]`` adds every mode's payload swing in squares).
The structure is undamped, so the modal energy after arrival is constant up
to nonlinear exchange; the window mean removes that ripple.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import crane_env  # noqa: F401  (registers the envs)
from agents.baselines import BASELINE_NAMES, make_baseline
from agents.baselines.lqr import LQRPolicy
from agents.baselines.shapers import (
    ShaperPolicy,
    ei,
    grid_shaper,
    vibration_ratio,
    zv,
    zvd,
)
from agents.baselines.trapezoid import TrapezoidPolicy, integrate_profile
from agents.policy import Policy, context_from_env
from crane_env.envs.randomization import STIFFNESS_KEYS
from crane_env.modal.analysis import modal_analysis

#: The issue's reference operating point: 1200 kg at 30 m, 20 m rope, 90 degree slew.
ISSUE_POINT = {
    "payload_mass": 1200.0, "hook_mass": 150.0, "sling_length": 2.0,
    "rope_length": 20.0, "rope_target": 20.0,
    "trolley_start": 30.0, "trolley_target": 30.0,
    "slewing_target": math.pi / 2, "initial_sway": 0.0,
    **{k: 1.0 for k in STIFFNESS_KEYS},
}  # fmt: skip
WINDOW = 20.0  # [s] measuring window after the drives stop


def _env(fixed: dict):
    return gym.make(
        "crane_env/CraneTransport-v0", randomization=fixed, hold_time=1e6, max_episode_steps=10**5
    )


def residual_sway(policy, fixed: dict, direction: str = "slewing") -> float:
    """Equivalent residual sway amplitude [m] of one pendulum direction (module docstring)."""
    env = _env(fixed)
    obs, info = env.reset(seed=0)
    ctx = context_from_env(env)
    policy.reset(ctx)
    ep = env.unwrapped.episode
    n_move = len(policy.table)
    X = []
    for k in range(n_move + round(WINDOW / ctx.control_period)):
        a = policy.act(obs, info)
        assert np.all(np.abs(a) <= 1.0)
        obs, _, term, _, info = env.step(a)
        assert not term and "sway_m" in info
        if k >= n_move:
            X.append(ep.x.copy())
    X = np.array(X)
    assert np.allclose(X[:, 23:26], 0.0)  # drives at rest over the window
    np.testing.assert_allclose(X[-1, 11:13], ctx.target[1:], atol=1e-9)
    m = ep.model
    res = modal_analysis(m, float(X[0, 11]), float(X[0, 12]), check=False)
    P = res.linear.M @ res.shapes
    k = res.modes(direction=direction, kind="pendulum")[0]
    eta = (X[:, :10] - res.x0[:10]) @ P[:, k]
    etad = X[:, 13:23] @ P[:, k]
    E = 0.5 * (etad**2 + res.omega[k] ** 2 * eta**2)  # [J]
    L = X[0, 12] + m.op.sling_length
    mass = m.op.payload_mass + m.op.hook_mass
    return math.sqrt(2.0 * float(E.mean()) * L / (mass * m.params.g))


# ------------------------------------------------------------------ shaper algebra
@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_shaper_sequences(zeta):
    w = 0.66  # [rad/s]
    for t, a in (zv(w, zeta), zvd(w, zeta), ei(w, zeta)):
        assert np.all(a > 0) and a.sum() == pytest.approx(1.0, abs=1e-15)
        assert np.all(np.diff(t) > 0) and t[0] == 0.0
    # ZV and ZVD: zero residual vibration at the design frequency (analytic, to rounding)
    assert vibration_ratio(*zv(w, zeta), w, zeta) < 1e-14
    assert vibration_ratio(*zvd(w, zeta), w, zeta) < 1e-14
    # ZVD: zero derivative too (central difference of V at +-0.1 %: O(h^2) = 1e-6)
    h = 1e-3 * w
    t, a = zvd(w, zeta)
    assert (vibration_ratio(t, a, w + h, zeta) - vibration_ratio(t, a, w - h, zeta)) / (
        2 * h
    ) == pytest.approx(0.0, abs=1e-2)
    if zeta == 0.0:
        # the textbook formulas: V_ZV(r) = |cos(pi r / 2)|, V_ZVD = cos^2, r = omega / omega_d
        r = np.linspace(0.5, 1.5, 11)
        np.testing.assert_allclose(
            vibration_ratio(*zv(w), r * w), np.abs(np.cos(np.pi * r / 2)), atol=1e-12
        )
        np.testing.assert_allclose(
            vibration_ratio(*zvd(w), r * w), np.cos(np.pi * r / 2) ** 2, atol=1e-12
        )
        # EI: 5 % at the design frequency, <= 5 % over a band wider than ZVD's
        t, a = ei(w)
        assert vibration_ratio(t, a, w) == pytest.approx(0.05, abs=1e-12)
        band = np.linspace(0.81, 1.19, 39) * w  # EI's 5 % band: about +-19.5 %
        assert np.all(vibration_ratio(t, a, band) <= 0.05 + 1e-12)
        assert np.max(vibration_ratio(*zvd(w), band)) > 0.05


@pytest.mark.parametrize("kind", ["ZV", "ZVD", "EI"])
@pytest.mark.parametrize("w", [0.6638, 1.18, 2.0])
def test_grid_shapers(kind, w):
    T = 0.1
    sh = grid_shaper(kind, w, T)
    assert sh.delays.dtype.kind == "i" and sh.delays[0] == 0
    assert np.all(sh.amps > 0) and sh.amps.sum() == pytest.approx(1.0, abs=1e-14)
    cont = {"ZV": zv, "ZVD": zvd, "EI": ei}[kind](w)
    # on-grid design: at most one (ZV) or two (ZVD, EI) intervals longer than continuous
    assert cont[0][-1] <= sh.duration <= cont[0][-1] + 2 * T + 1e-12
    if kind in ("ZV", "ZVD"):
        assert sh.vibration_ratio(w) < 1e-12  # exact on the grid, no rounding error
        assert sh.design_error == 0.0
    else:
        # linear fractional delay: |dV| <= sum_j A_j f(1-f)(w T)^2 / 2 <= (w T)^2 / 8
        assert sh.design_error <= (w * T) ** 2 / 8 + 1e-15
        assert sh.vibration_ratio(w) == pytest.approx(0.05, abs=(w * T) ** 2 / 8)
    # shaping a unit step keeps the final value and the bounds
    y = sh.shape(np.ones(100))
    assert np.all((y >= 0) & (y <= 1 + 1e-15)) and y[99] == pytest.approx(1.0)


def test_policies_share_the_interface():
    for name in BASELINE_NAMES:
        p = make_baseline(name)
        assert isinstance(p, Policy) and p.name == name


def test_profiles_respect_limits_and_reach_target():
    fixed = {**ISSUE_POINT, "trolley_target": 10.0, "rope_target": 8.0,
             "slewing_target": -1.2}  # fmt: skip
    env = _env(fixed)
    env.reset(seed=0)
    ctx = context_from_env(env)
    for p in [TrapezoidPolicy()] + [ShaperPolicy(s, f) for s in ("ZV", "ZVD", "EI")
                                    for f in ("rigid", "modal")]:  # fmt: skip
        p.reset(ctx)
        assert np.all(np.abs(p.table) <= ctx.a_max * (1 + 1e-12))
        pos, vel = integrate_profile(p.table, ctx.start, ctx.control_period)
        assert np.all(np.abs(vel) <= ctx.v_max * (1 + 1e-12))
        np.testing.assert_allclose(pos[-1], ctx.target, atol=1e-9)
        np.testing.assert_allclose(vel[-1], 0.0, atol=1e-12)
    # in the env the trapezoid's drives end exactly on target, at rest
    p = TrapezoidPolicy()
    obs, info = env.reset(seed=0)
    p.reset(ctx)
    for _ in range(len(p.table)):
        obs, _, _, _, info = env.step(p.act(obs, info))
    assert not info["saturated"]
    np.testing.assert_allclose(obs[[0, 3, 6, 1, 4, 7]], 0.0, atol=1e-5)  # float32 obs


# ---------------------------------------------------------------- physics checks
def test_zv_on_modal_slewing_frequency_beats_rigid_issue_point():
    """The issue's check at its operating point (full speed: 0.084 rad/s, 2.5 m/s at 30 m).

    Measured: unshaped 2.99 m, ZV-rigid 0.471 m, ZV-modal 0.449 m. The modal
    slewing pendulum is 0.59 % below sqrt(g / (l + l_dp)) here, so the linear
    frequency-error residual of ZV-rigid is only |cos(pi r / 2)| = 0.9 % of
    the unshaped sway (about 3 cm); both shapers keep about 0.45 m from the
    rotating-frame terms (centripetal x_tr gamma_dot^2 = 0.21 m/s^2,
    Coriolis) that no shaper designed on the linearisation at rest cancels.
    The margin modal < rigid is 5 %, deterministic.
    """
    unshaped = residual_sway(TrapezoidPolicy(), ISSUE_POINT)
    rigid = residual_sway(ShaperPolicy("ZV", "rigid"), ISSUE_POINT)
    modal = residual_sway(ShaperPolicy("ZV", "modal"), ISSUE_POINT)
    assert modal < rigid < unshaped / 3
    assert unshaped > 2.0  # [m] a 90 degree slew at full speed leaves metres of sway


def test_zv_on_modal_slewing_frequency_beats_rigid_where_elasticity_matters():
    """Heavy payload (load-chart limit at 30 m), short rope, half slewing speed.

    The slewing pendulum is 2.4 % below the rigid frequency at 1900 kg, 30 m,
    l = 5 m (ZV-rigid's linear residual: 3.8 % of unshaped); half speed cuts
    the rotating-frame terms (~ gamma_dot^2) to a quarter. Measured: unshaped
    1.47 m, ZV-rigid 0.128 m, ZV-modal 0.028 m: the modal design wins by 4.6x.
    """
    fixed = {**ISSUE_POINT, "payload_mass": 1900.0, "rope_length": 5.0, "rope_target": 5.0}
    unshaped = residual_sway(TrapezoidPolicy(speed_fraction=0.5), fixed)
    rigid = residual_sway(ShaperPolicy("ZV", "rigid", speed_fraction=0.5), fixed)
    modal = residual_sway(ShaperPolicy("ZV", "modal", speed_fraction=0.5), fixed)
    assert modal < 0.5 * rigid
    assert rigid < unshaped / 3


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_zvd_and_ei_robust_to_frequency_error(scale):
    """Shapers designed 20 % off the modal slewing frequency, issue point.

    Measured (x0.8 / x1.2): ZV 0.681 / 1.095 m, ZVD 0.356 / 0.488 m, EI
    0.249 / 0.366 m. Linear theory: V_ZV = 0.31 / 0.26, V_ZVD = 0.10 / 0.07.
    """
    zv_ = residual_sway(ShaperPolicy("ZV", "modal", frequency_scale=scale), ISSUE_POINT)
    zvd_ = residual_sway(ShaperPolicy("ZVD", "modal", frequency_scale=scale), ISSUE_POINT)
    ei_ = residual_sway(ShaperPolicy("EI", "modal", frequency_scale=scale), ISSUE_POINT)
    assert zvd_ < 0.7 * zv_
    assert ei_ < 0.7 * zv_


def test_lqr_design_is_stable():
    env = _env({**ISSUE_POINT, "trolley_target": 10.0, "rope_target": 8.0})
    env.reset(seed=0)
    for w in (0.0, 1.0):
        p = LQRPolicy(observer_weight=w)
        p.reset(context_from_env(env))
        assert p.spectral_radius.shape == (3, 5)
        if w == 0.0:  # drives and pendulum modes, discrete: |z| < 1 with margin
            assert np.all(p.spectral_radius < 0.995)
        else:  # the observer modes too (near 7 rad/s here, undamped in the design
            # model): lightly damped, measured 0.9-2.8e-3 1/s, but damped
            assert np.all(np.log(p.spectral_radius) / 0.1 < -5e-4)
    d = p.design(context_from_env(env).model, 20.0, 10.0, 0.1)
    assert np.max(np.abs(np.linalg.eigvals(d["Ao"] - d["Ao"] @ d["L"] @ d["C"]))) < 1.0


#: Trolley 30 -> 10 m and a 45 degree slew at a fixed 20 m rope, data-sheet structure.
TWO_DOF_MOVE = {**ISSUE_POINT, "trolley_target": 10.0, "slewing_target": math.pi / 4}


def _tracking(policy: LQRPolicy) -> tuple[float, float, float]:
    """Largest drive deviation from the reference [m at the payload: x_tr e_gamma, e_x],
    reference duration [s] and arrival time [s] of ``policy`` on TWO_DOF_MOVE."""
    env = gym.make("crane_env/CraneTransport-v0", randomization=TWO_DOF_MOVE)
    obs, info = env.reset(seed=0)
    policy.reset(context_from_env(env))
    n, k, dev = len(policy.ref_acc), 0, 0.0
    while True:
        if k < n:
            e = obs[[0, 3]] - policy.ref_err[k, :2]
            dev = max(dev, abs(e[0]) * obs[2], abs(e[1]))
        obs, _, term, trunc, info = env.step(policy.act(obs, info))
        k += 1
        if term or trunc:
            assert info["success"], info.get("termination_reason")
            return dev, n * 0.1, info["time_s"] - env.unwrapped.core.hold_time


def test_lqr_modal_reference_keeps_the_crane_on_its_reference():
    """Two-degree-of-freedom reference (module docstring of agents.baselines.lqr), on the
    linear design's reference (the planned one: tests/agents/test_planning.py): with the
    design model's modal response as pendulum reference, the feedback no longer holds the
    payload back against the swing the reference accelerations must cause. Measured:
    largest deviation from the reference 0.22 m (3.7 m with a zero pendulum reference),
    arrival (start of the hold) 1.0 s after the 35.5 s reference ended (20.4 s later with a
    zero pendulum reference). The bound 3 s is a third of the pendulum period (9 s): the
    arrival is not a settling of the swing afterwards."""
    dev, t_ref, t_arr = _tracking(LQRPolicy(nonlinear_reference=False))
    dev0, _, t_arr0 = _tracking(LQRPolicy(modal_reference=False, nonlinear_reference=False))
    assert dev < 0.1 * dev0 and dev < 0.5
    assert t_arr < t_ref + 3.0 < t_arr0


def test_lqr_shaped_reference_ends_with_the_pendulum_at_rest():
    """The ZVD-shaped reference leaves the design model's pendulum modes (nearly) at rest
    when it ends, so that the reference's return to zero swing there is consistent;
    unshaped, they keep a swing of the order of their peak. Amplitude of each pendulum
    mode ``sqrt(eta^2 + (deta / omega)^2)`` after the reference's last acceleration
    relative to its peak: measured 3.5 % (slewing: ZVD residual for the slewing pendulum's
    frequency change as the trolley moves 30 -> 10 m) and 0.0 % (radial: its frequency
    hardly moves) shaped, 48 % and 100 % unshaped."""
    env = gym.make("crane_env/CraneTransport-v0", randomization=TWO_DOF_MOVE)
    env.reset(seed=0)
    ctx = context_from_env(env)
    res = modal_analysis(ctx.model, float(ctx.target[1]), float(ctx.target[2]), check=False)
    ratios, policies = {}, {}
    for shaper in ("ZVD", None):
        p = LQRPolicy(reference_shaper=shaper, nonlinear_reference=False)
        p.reset(ctx)
        n = len(p.ref_acc)
        # the state after the last reference step (the policy's last row is the target at rest)
        d = p.scheduled(ctx.target[1], ctx.target[2])
        eta = np.vstack([p.ref_eta[:n], d["Ao"] @ p.ref_eta[n - 1] + d["Bo"] @ p.ref_acc[n - 1]])
        out = []
        for j, direction in enumerate(("slewing", "radial")):
            w = res.omega[res.modes(direction=direction, kind="pendulum")[0]]
            amp = np.hypot(eta[:, 2 * j], eta[:, 2 * j + 1] / w)
            out.append(amp[-1] / amp.max())
        ratios[shaper], policies[shaper] = out, p
    assert max(ratios["ZVD"]) < 0.1
    assert min(ratios[None]) > 0.3
    p = policies["ZVD"]  # starts from rest, ends on the drive targets at rest
    assert np.all(p.ref_eta[0] == 0.0) and np.all(p.ref_eta[-1] == 0.0)
    np.testing.assert_allclose(p.ref_err[-1], 0.0, atol=1e-9)
    np.testing.assert_allclose(p.ref_vel[-1], 0.0, atol=1e-12)
    assert len(p.ref_acc) > len(policies[None].ref_acc)  # the shaper lengthens the move


def test_lqr_modal_reference_is_the_design_models_response():
    """At a fixed trolley position and rope length (slew only: a one-node schedule) the
    modal reference is the zero-order-hold response of the continuous reduced model
    (``reduced_model``) to the reference accelerations, row k at control instant k,
    integrated independently by ``scipy.signal.cont2discrete`` (matrix exponential); a
    shift by one step would differ by the modes' change per step (up to 5 % of the peak)."""
    import scipy.signal as sig

    from agents.baselines.lqr_design import reduced_model

    env = gym.make("crane_env/CraneTransport-v0", randomization=ISSUE_POINT)
    env.reset(seed=0)
    ctx = context_from_env(env)
    p = LQRPolicy(nonlinear_reference=False)
    p.reset(ctx)
    assert p.nodes_x.size == 1 and p.nodes_l.size == 1
    x, l, T = float(p.nodes_x[0]), float(p.nodes_l[0]), ctx.control_period
    A, B, *_ = reduced_model(ctx.model, x, l, True, None, p.radial_observer)
    Ad, Bd, *_ = sig.cont2discrete((A, B, np.eye(len(A)), np.zeros((len(A), 3))), T, "zoh")
    n = len(p.ref_acc)
    z = np.zeros((n, len(A)))
    for k in range(n - 1):
        z[k + 1] = Ad @ z[k] + Bd @ p.ref_acc[k]
    peak = np.abs(z[:, 6:]).max()
    np.testing.assert_allclose(p.ref_eta[:n], z[:, 6:], rtol=0, atol=1e-9 * peak)
    # the reference drive errors are the double integrators' part of the same response
    np.testing.assert_allclose(p.ref_err[:n] - p.ref_err[0], z[:, 0:3], atol=1e-9)


def test_lqr_schedule_interpolates_arrays_as_scalars():
    """``scheduled`` on arrays of operating points (the modal reference's path) gives
    each point's scalar interpolation, clamped outside the grid, for every key."""
    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=3)
    p = LQRPolicy()
    p.reset(context_from_env(env))
    xs = np.array([p.nodes_x[0] - 1.0, *np.linspace(p.nodes_x[0], p.nodes_x[-1], 4)])
    ls = np.array([*np.linspace(p.nodes_l[0], p.nodes_l[-1], 4), p.nodes_l[-1] + 2.0])
    many = p.scheduled(xs, ls)
    for i, (x, l) in enumerate(zip(xs, ls, strict=True)):
        one = p.scheduled(float(x), float(l))
        for k in p.schedule:
            np.testing.assert_allclose(many[k][i], one[k], rtol=1e-14, atol=1e-300)
    np.testing.assert_array_equal(p.scheduled(xs[0], ls[-1])["K"], p.schedule["K"][0, -1])


def test_packed_schedule_is_the_interpolation_bit_for_bit():
    """The per-step path (one interpolation of the packed matrices) against
    ``interpolate`` per matrix, inside, on and outside the grid, and on a grid of one
    rope node."""
    from agents.baselines.lqr_design import PackedSchedule, interpolate

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=3)
    p = LQRPolicy()
    p.reset(context_from_env(env))
    rng = np.random.default_rng(0)
    xs = [*rng.uniform(p.nodes_x[0] - 2.0, p.nodes_x[-1] + 2.0, 20), p.nodes_x[1]]
    ls = [*rng.uniform(p.nodes_l[0] - 2.0, p.nodes_l[-1] + 2.0, 20), p.nodes_l[-1]]
    one_rope = {k: v[:, :1] for k, v in p.schedule.items()}
    for sched, nodes_l in ((p.schedule, p.nodes_l), (one_rope, p.nodes_l[:1])):
        packed = PackedSchedule(sched)
        for x, l in zip(xs, ls, strict=True):
            got = packed.at(p.nodes_x, nodes_l, x, l)
            ref = interpolate(sched, p.nodes_x, nodes_l, x, l)
            assert got.keys() == ref.keys()
            for k in ref:
                assert got[k].shape == ref[k].shape and np.array_equal(got[k], ref[k]), k
    d = p.scheduled(xs[0], ls[0])  # the policy's own per-step call takes the packed path
    assert len({id(v.base) for v in d.values()}) == 1 and d["K"].base is not None


def test_lqr_a_max_is_the_episodes_drive_limits():
    """``a_max`` (what the residual's reference shift converts with) is the episode's
    limits after ``reset`` and a clear error before it."""
    p = LQRPolicy()
    with pytest.raises(RuntimeError, match="reset"):
        _ = p.a_max
    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=3)
    ctx = context_from_env(env)
    p.reset(ctx)
    np.testing.assert_array_equal(p.a_max, np.asarray(ctx.a_max, float))
    assert np.all(p.a_max > 0.0)


def test_lqr_rejects_an_unknown_reference_shaper():
    with pytest.raises(ValueError, match="reference_shaper"):
        LQRPolicy(reference_shaper="ZVDD")


def test_lqr_state_features_report_its_tracking_and_modal_state():
    """``state_features``: tracking errors = observation - reference, the time left on the
    reference, and each modal coordinate as the rope angle it carries (sign-free)."""
    from agents.baselines.lqr import N_STATE_FEATURES, OBS_ERR, OBS_VEL

    env = gym.make("crane_env/CraneTransport-v0")
    obs, info = env.reset(seed=4)
    p = LQRPolicy()
    p.reset(context_from_env(env))
    with pytest.raises(RuntimeError, match="preceding act"):
        p.state_features()
    n, T = len(p.ref_acc), env.unwrapped.core.control_period
    lefts = []
    for k in range(n + 20):
        a = p.act(obs, info)
        f = p.state_features()
        assert f.shape == (N_STATE_FEATURES,) and np.all(np.isfinite(f))
        err = obs[list(OBS_ERR)] - p.ref_err[k if k < n else n]
        err[0] = (err[0] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(f[0:3], err, atol=1e-12)
        np.testing.assert_allclose(f[3:6], obs[list(OBS_VEL)] - p.ref_vel[min(k, n)], atol=1e-12)
        lefts.append(f[6])
        _check_modal_features(p, f)
        obs, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
    np.testing.assert_allclose(lefts[:n], T * np.arange(n, 0, -1), rtol=1e-12)
    assert not np.any(lefts[n:])
    assert np.abs(np.array(lefts)).max() > 10.0  # a reference of more than 10 s
    # flipping the sign of a modal coordinate's basis leaves the features unchanged
    z, eta, C, left = p._last
    flip = np.ones(len(eta))
    flip[0:2] = -1.0
    p._last = (np.concatenate([z[:6], z[6:] * flip]), eta * flip, C * flip, left)
    np.testing.assert_allclose(p.state_features(), f, rtol=1e-14, atol=1e-300)


def test_lqr_observer_init_reads_the_initial_sway():
    """The crane starts at rest with a rope angle theta (upper and sling rope together):
    with ``observer_init`` the filter's first estimate carries exactly the measured rope
    angles in the two pendulum modes (rates zero), so it sees the initial sway at once;
    the steady-state filter alone, tuned slow, sees a small part of it (measured 0.7 %)."""
    from agents.baselines.lqr import OBS_PHI

    seen = {}
    for init in (False, True):
        env = gym.make("crane_env/CraneTransport-v0", randomization={"initial_sway": 0.01})
        obs, info = env.reset(seed=3)
        p = LQRPolicy(observer_init=init)
        p.reset(context_from_env(env))
        p.act(obs, info)
        eta, _, _ = p._post
        d = p.scheduled(obs[2], obs[5])
        y = np.array([obs[OBS_PHI[0]] - d["phi0"][0], obs[10], obs[OBS_PHI[1]] - d["phi0"][1],
                      obs[11]])  # fmt: skip
        assert np.hypot(y[0], y[2]) == pytest.approx(0.01, rel=0.02)  # the drawn sway [rad]
        seen[init] = d["C"] @ eta
        if init:
            assert not eta[4:].any()  # the observer modes start at rest
            np.testing.assert_allclose(seen[init], y, atol=1e-12)
        env.close()
    assert np.hypot(seen[False][0], seen[False][2]) < 0.05 * 0.01
    # default: on in transport, off in sway damping (sling and jib start moving there)
    for task, on in (("Transport", True), ("SwayDamping", False)):
        env_id = f"crane_env/Crane{task}-v0"
        env = gym.make(env_id)
        env.reset(seed=0)
        p = LQRPolicy()
        p.reset(context_from_env(env))
        assert p._init_filter is on, env_id
        env.close()


def _check_modal_features(p: LQRPolicy, f: np.ndarray) -> None:
    """The modal entries of ``f = p.state_features()`` against the filter itself: per rope
    angle (phi_x, phi_y) and rate, the entries of the coordinates in that direction add
    up to what the filter's estimate predicts for the sensor (``C @ eta``; a coordinate's
    entry in the other direction is zero), and the deviation entries likewise to
    ``C @ (z[6:])``; entries of absent coordinates are zero."""
    from agents.baselines.lqr import MAX_MODAL

    eta, _, _ = p._post  # the filtered (posterior) estimate act() used
    z, _, C, _ = p._last
    m = len(eta) // 2
    rows = np.where(np.abs(C[0, 0::2]) >= np.abs(C[2, 0::2]), 0, 2)
    assert np.all(C[2 - rows, 2 * np.arange(m)] == 0.0)  # each coordinate lives in one direction
    for vec, o in ((eta, 7), (z[6:], 7 + 2 * MAX_MODAL)):
        pred = C @ vec  # [phi_x, phi_x_dot, phi_y, phi_y_dot] the coordinates carry
        ent = f[o : o + 2 * m].reshape(m, 2)
        for r in (0, 2):
            sel = rows == r
            scale = np.abs(pred[r : r + 2]).max() + 1e-300
            np.testing.assert_allclose(ent[sel].sum(axis=0), pred[r : r + 2], atol=1e-12 * scale)
        assert not f[o + 2 * m : o + 2 * MAX_MODAL].any()  # absent coordinates are zero


def test_lqr_state_features_follow_a_shifted_reference():
    """With a residual acting on the reference, the modal estimate is still the filter's
    (C @ eta) and the deviation is measured against the shifted reference."""
    from agents.residual import ResidualController, ResidualSpec

    env = gym.make("crane_env/CraneTransport-v0")
    obs, info = env.reset(seed=6)
    ctl = ResidualController(ResidualSpec(scale=0.25, base_state=True, acts_on="reference"))
    ctl.reset(context_from_env(env))
    for k in range(60):
        ctl.observe(obs, info)
        _check_modal_features(ctl.base, ctl.base.state_features())
        if k > 20:
            assert np.abs(ctl.base.shift_eta).max() > 0  # the reference's swing is shifted
        a = ctl.combine(np.array([0.0, 1.0 if k < 20 else 0.0, 0.0]))
        obs, _, _, _, info = env.step(a)


def _lqr_episode(env, seed: int) -> dict:
    """Run the LQR on one episode of ``env`` until it ends; the last step's info."""
    obs, info = env.reset(seed=seed)
    p = LQRPolicy()
    p.reset(context_from_env(env))
    while True:
        obs, _, term, trunc, info = env.step(p.act(obs, info))
        if term or trunc:
            return info


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lqr_transports_with_less_sway_than_trapezoid(seed):
    """Training-range episodes: the LQR arrives (env success) with little residual sway.

    Measured (seeds 0, 1, 2): LQR arrives (end of the hold) after 29.3 / 42.2 / 37.4 s
    with info["sway_m"] 0.020 / 0.022 / 0.007 m (40.3 / 49.6 / 40.2 s, 0.007 / 0.021 /
    0.011 m with the linear design's reference); the trapezoid (16.0 / 26.7 / 24.2 s)
    leaves 0.74 / 3.73 / 2.79 m (mean over 10 s after its profile).
    """
    env = gym.make("crane_env/CraneTransport-v0", max_episode_steps=1500)
    info = _lqr_episode(env, seed)
    assert info["success"], info.get("termination_reason")
    lqr_sway = info["sway_m"]
    obs, info = env.reset(seed=seed)
    t = TrapezoidPolicy()
    t.reset(context_from_env(env))
    sway = []
    for k in range(len(t.table) + 100):
        obs, _, term, _, info = env.step(t.act(obs, info))
        if k >= len(t.table):
            sway.append(info["sway_m"])
    assert lqr_sway < 0.1 < np.mean(sway)


def test_lqr_closed_loop_on_the_full_model_needs_the_observer_modes():
    """Training-range episode seed 5019 (payload 475 kg, hook 145 kg, sling 2.8 m, rope
    19.4 -> 8.2 m): on the full linearisation of its true (randomised) structure with the
    env's 1 % structural damping, the pendulum-only observer drives the double-pendulum /
    torsion pair near 4 rad/s unstable (measured growth 0.049 1/s at the start node, 0.011
    1/s at the target); carrying those modes in the observer removes the growth (< 1e-3 1/s
    at the target, 0.0065 1/s at the worst node). Thresholds: 0.03 1/s doubles an amplitude
    within 23 s (an episode); 1e-3 1/s is below 1 % structural damping's decay (~0.04 1/s)."""
    from agents.baselines.lqr_design import closed_loop

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=5019)
    ctx, ep = context_from_env(env), env.unwrapped.episode
    T = ctx.control_period
    growth = {}
    for obs_modes in (False, True):
        p = LQRPolicy(observer_modes=obs_modes)
        p.reset(ctx)
        growth[obs_modes] = [
            math.log(closed_loop(p.scheduled(x, l), ep.model, x, l, T, ep.model.D)[0]) / T
            for x, l in ((ctx.start[1], ctx.start[2]), (ctx.target[1], ctx.target[2]))
        ]
    assert growth[False][0] > 0.03 and growth[False][1] > 0.005
    assert growth[True][0] < 0.01 and growth[True][1] < 1e-3


def test_lqr_arrives_where_the_pendulum_only_observer_timed_out():
    """Same episode: with the observer modes the LQR meets the sway tolerance and arrives
    (the pendulum-only design sat at the target for 60 s while the double pendulum grew
    from 0.14 to 0.23 m of sway in the env's former, energy-equivalent measure, and timed
    out at 120 s)."""
    info = _lqr_episode(gym.make("crane_env/CraneTransport-v0"), 5019)
    assert info["success"], info.get("termination_reason")
    assert info["time_s"] < 100.0


def test_lqr_observer_weight_damps_the_double_pendulum():
    """Training-range episode seed 3000: the paper's double pendulum (hook and payload)
    has no damping, so with the observer modes only estimated (observer_weight 0) its
    closed-loop pair near 3 rad/s on the full linearisation of the randomised plant
    stays on the unit circle (|growth| < 1e-3 1/s, numerics). Weighted (the default),
    the LQR damps it faster than 1 % structural damping would at that frequency
    (0.01 x 3 rad/s = 0.03 1/s; measured 0.036-0.042 1/s), at the start and the target;
    and no closed-loop mode grows."""
    from agents.baselines.lqr_design import closed_loop_eigenvalues

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=3000)
    ctx, ep = context_from_env(env), env.unwrapped.episode
    T = ctx.control_period
    for w in (0.0, 1.0):
        p = LQRPolicy(observer_weight=w)
        p.reset(ctx)
        for x, l in ((ctx.start[1], ctx.start[2]), (ctx.target[1], ctx.target[2])):
            ev = closed_loop_eigenvalues(p.scheduled(x, l), ep.model, x, l, T, ep.model.D)
            growth, omega = np.log(np.abs(ev)) / T, np.abs(np.angle(ev)) / T
            pair = growth[(omega > 2.5) & (omega < 3.5)]
            assert pair.size >= 2
            if w == 0.0:
                assert abs(pair.max()) < 1e-3, (x, l, pair.max())
            else:
                assert pair.max() < -0.03, (x, l, pair.max())
                assert growth.max() < 1e-3, (x, l, growth.max())


def test_lqr_observer_weight_without_payload():
    """Hook only: the observer carries the tower torsion alone (m = 3 coordinates); the
    weight gives it gains (zero without), and the closed loop on the full linearisation
    does not grow (|growth| < 1e-3 1/s; measured ~1e-14: the undamped hook pendulum)."""
    from agents.baselines.lqr_design import closed_loop

    env = _env({**ISSUE_POINT, "payload_mass": 0.0, "trolley_target": 10.0, "rope_target": 8.0})
    env.reset(seed=0)
    ctx, ep = context_from_env(env), env.unwrapped.episode
    for w in (0.0, 1.0):
        p = LQRPolicy(observer_weight=w)
        p.reset(ctx)
        K = p.schedule["K"]
        assert K.shape[-1] == 6 + 2 * 3
        assert (np.abs(K[..., 10:]).max() > 1e-4) == (w > 0)
        for x, l in ((ctx.start[1], ctx.start[2]), (ctx.target[1], ctx.target[2])):
            rho, _ = closed_loop(p.scheduled(x, l), ep.model, x, l, ctx.control_period, ep.model.D)
            assert math.log(rho) / ctx.control_period < 1e-3


def test_lqr_observer_weight_is_checked():
    with pytest.raises(ValueError, match="observer_weight"):
        LQRPolicy(observer_weight=-1.0)
    with pytest.raises(ValueError, match="observer_weight"):
        LQRPolicy(observer_weight=float("nan"))


@pytest.mark.parametrize("seed", [6013, 6029])
def test_lqr_interpolated_observer_is_stable_between_nodes(seed):
    """Heavy-payload training episodes (1317 kg, 2160 kg) where the radial double
    pendulum veers with the jib's radial bending: with it in the observer the
    interpolated filter between scheduling nodes was unstable on the full model
    (measured growth 6.5 and 3.7 1/s); the LQR now leaves it out there (radial_separated).
    Checked on a 3 x 5 grid between the nodes: growth below 0.005 1/s."""
    from agents.baselines.lqr_design import closed_loop

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=seed)
    ctx, ep = context_from_env(env), env.unwrapped.episode
    p = LQRPolicy()
    p.reset(ctx)
    assert not p.radial_observer
    T = ctx.control_period
    for x in np.linspace(p.nodes_x[0], p.nodes_x[-1], 3):
        for l in np.geomspace(p.nodes_l[0], p.nodes_l[-1], 5):
            rho, _ = closed_loop(p.scheduled(x, l), ep.model, x, l, T, ep.model.D)
            assert math.log(rho) / T < 0.005, (x, l)


def test_lqr_restarts_a_diverged_observer():
    env = _env({**ISSUE_POINT, "trolley_target": 10.0, "rope_target": 8.0})
    obs, info = env.reset(seed=0)
    p = LQRPolicy()
    p.reset(context_from_env(env))
    p.act(obs, info)
    p.eta[:] = np.inf
    with pytest.warns(UserWarning, match="observer diverged"):
        a = p.act(obs, info)
    assert np.all(np.isfinite(a)) and p.observer_resets == 1
