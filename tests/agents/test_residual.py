"""Residual agents (agents/residual.py): composition with the LQR, wrapper and policy agree."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import crane_env  # noqa: F401
from agents.baselines import make_baseline
from agents.policy import context_from_env
from agents.residual import ResidualController, ResidualSpec, ResidualVecEnv
from crane_env.envs.vector import make_sb3_vec_env

ENV = "crane_env/CraneTransport-v0"


def _lqr_actions(seed: int, n: int, residual=None, spec=None) -> np.ndarray:
    """Applied actions of the LQR (optionally with a residual policy) on one single env."""
    env = gym.make(ENV)
    obs, info = env.reset(seed=seed)
    if spec is None:
        pol = make_baseline("LQR")
        pol.reset(context_from_env(env))
    else:
        ctl = ResidualController(spec)
        ctl.reset(context_from_env(env))
    out = []
    for k in range(n):
        if spec is None:
            a = pol.act(obs, info)
        else:
            ctl.observe(obs, info)
            a = ctl.combine(residual(k))
        out.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.array(out)


def test_zero_residual_is_the_lqr_exactly():
    """Wrapper with zero agent action = LQR on the single env, bit for bit (2 rows)."""
    n_steps = 150
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=2, seed=7), ResidualSpec())
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    applied = []
    for _ in range(n_steps):
        venv.step_async(np.zeros((2, 3)))
        obs, _, done, infos = venv.step_wait()
        assert not done.any()
        applied.append([i["applied_action"] for i in infos])
    venv.close()
    applied = np.array(applied)
    for i in range(2):
        ref = _lqr_actions(7 + i, n_steps)
        np.testing.assert_array_equal(applied[:, i], ref)
        assert np.abs(ref).max() > 0.1  # the LQR does drive the crane


def test_residual_observation_carries_the_base_command():
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=1, seed=3), ResidualSpec())
    obs = venv.reset()
    inner = venv.venv.inner.single_observation_space.shape[0]
    assert obs.shape == (1, inner + 3)
    np.testing.assert_array_equal(obs[0, inner:], venv.controllers[0].base_action)
    assert venv.observation_space.contains(obs[0])


def test_base_state_observation_is_the_lqr_state_and_keeps_the_closed_loop():
    """With ``base_state`` the agent sees obs, base command and the LQR's state features;
    a zero residual still reproduces the LQR bit for bit."""
    from agents.baselines.lqr import N_STATE_FEATURES

    spec = ResidualSpec(base_state=True)
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=1, seed=7), spec)
    obs = venv.reset()
    inner = venv.venv.inner.single_observation_space.shape[0]
    assert spec.n_extra == 3 + N_STATE_FEATURES
    assert obs.shape == (1, inner + 3 + N_STATE_FEATURES) == (1, venv.observation_space.shape[0])
    applied = []
    for _ in range(60):
        base = venv.controllers[0].base
        np.testing.assert_array_equal(obs[0, inner + 3 :], base.state_features().astype(np.float32))
        assert np.all(np.isfinite(obs)) and venv.observation_space.contains(obs[0])
        venv.step_async(np.zeros((1, 3)))
        obs, _, _, infos = venv.step_wait()
        applied.append(infos[0]["applied_action"])
    venv.close()
    np.testing.assert_array_equal(np.array(applied), _lqr_actions(7, 60))


def _push_trolley(acts_on: str, n_push: int, n: int, seed: int = 6):
    """Trolley positions [m] under the LQR with a full trolley residual for the first
    ``n_push`` steps, and the controller (its reference shift). No initial sway: the
    LQR's answer to one (its filter starts from the first measurement) would take the
    trolley drive to its limit at the start, and the push would not all be applied."""
    env = gym.make(ENV, randomization={"initial_sway": 0.0})
    obs, info = env.reset(seed=seed)
    ctl = ResidualController(ResidualSpec(scale=0.25, acts_on=acts_on))
    ctl.reset(context_from_env(env))
    xs, shifts = [], []
    for k in range(n):
        o = ctl.observe(obs, info)
        assert o.shape == (len(obs) + ctl.spec.n_extra,) and np.all(np.isfinite(o))
        a = ctl.combine(np.array([0.0, 1.0 if k < n_push else 0.0, 0.0]))
        obs, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
        xs.append(env.unwrapped.episode.x[11])
        shifts.append(ctl.base.shift[0, 1])
    env.close()
    return np.array(xs), np.array(shifts), ctl


def test_reference_residual_moves_the_crane_the_lqr_follows():
    """``acts_on: reference``: the LQR tracks the shifted reference, so a trolley push
    moves the trolley by the shift; an additive residual is mostly cancelled by the LQR.
    A shift left alone returns to the nominal reference (critically damped)."""
    from agents.baselines.lqr import SHIFT_OMEGA

    n_push, n = 20, 220  # 2 s of 0.25 full-scale trolley acceleration, then 20 s
    x0, _, _ = _push_trolley("action", 0, n)  # the LQR alone
    x_act, _, _ = _push_trolley("action", n_push, n)
    x_ref, shift, ctl = _push_trolley("reference", n_push, n)
    T = float(ctl.base._T)  # [s] control period
    a_max = float(ctl.base._a_max[1])  # [m/s^2] trolley acceleration limit
    # the shift is the ZOH double integral of the push and its critically damped return
    w, zeta = SHIFT_OMEGA, 1.0
    d = np.zeros(2)
    expect = []
    for k in range(n):
        dd = (0.25 * a_max if k < n_push else 0.0) - w * w * d[0] - 2 * zeta * w * d[1]
        d = np.array([d[0] + T * d[1] + 0.5 * T * T * dd, d[1] + T * dd])
        expect.append(d[0])
    # (driven by the applied float32 action minus the base command: float32 rounding)
    np.testing.assert_allclose(shift, expect, rtol=1e-6, atol=1e-9)
    # a real move: about 0.5 * 0.25 a_max (2 s)^2 = 0.2 m before the return sets in
    assert 0.1 < shift.max() < 0.25
    # the crane follows the shift: the LQR's tracking error of a smooth reference (its
    # bandwidth ~1 rad/s against the shift's 0.4 rad/s) stays under 1 % of the shift
    sl = slice(n_push, 3 * n_push)
    moved = x_ref[sl] - x0[sl]
    np.testing.assert_array_less(np.abs(moved - shift[sl]), 0.01 * np.abs(shift[sl]))
    # the additive residual is pulled back by the LQR: under half that displacement
    assert np.all(np.abs(x_act[sl] - x0[sl]) < 0.5 * np.abs(moved))
    # critically damped return, no overshoot; back near the LQR's own path (within 5 % of
    # the shift's peak: the swing the push started is still being damped)
    peak = np.abs(shift).max()
    assert abs(shift[-1]) < 0.01 * peak and shift.min() > -1e-3 * peak
    np.testing.assert_allclose(x_ref[-1], x0[-1], atol=0.05 * peak)


@pytest.mark.parametrize("base_state", [False, True])
def test_reference_residual_zero_is_the_lqr_exactly(base_state):
    spec = ResidualSpec(acts_on="reference", base_state=base_state)
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=1, seed=7), spec)
    obs = venv.reset()
    inner = venv.venv.inner.single_observation_space.shape[0]
    assert obs.shape == (1, inner + spec.n_extra) == (1, inner + 3 + 27 * base_state + 6)
    applied = []
    for _ in range(60):
        venv.step_async(np.zeros((1, 3)))
        obs, _, _, infos = venv.step_wait()
        applied.append(infos[0]["applied_action"])
        assert not obs[0, -6:].any()  # no shift
    venv.close()
    np.testing.assert_array_equal(np.array(applied), _lqr_actions(7, 60))


def test_shift_reference_checks_its_input():
    env = gym.make(ENV)
    obs, info = env.reset(seed=0)
    pol = make_baseline("LQR")
    pol.reset(context_from_env(env))
    with pytest.raises(RuntimeError, match="preceding act"):
        pol.shift_reference(np.zeros(3))
    pol.act(obs, info)
    with pytest.raises(ValueError, match="3 finite accelerations"):
        pol.shift_reference(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="3 finite accelerations"):
        pol.shift_reference(np.zeros(2))


@pytest.mark.parametrize(
    "spec",
    [ResidualSpec(scale=0.5), ResidualSpec(scale=0.5, base_state=True, acts_on="reference")],
)
def test_controller_and_wrapper_compose_the_same_nonzero_residual(spec):
    """A deterministic non-zero residual: training wrapper and evaluation controller agree."""

    def residual(k: int) -> np.ndarray:
        return np.array([np.sin(0.05 * k), -0.5, np.cos(0.03 * k)])

    n = 80
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=1, seed=11), spec)
    venv.reset()
    applied = []
    for k in range(n):
        venv.step_async(residual(k)[None])
        _, _, _, infos = venv.step_wait()
        applied.append(infos[0]["applied_action"])
    ref = _lqr_actions(11, n, residual=residual, spec=spec)
    np.testing.assert_array_equal(np.array(applied), ref)
    lqr = _lqr_actions(11, n)
    assert np.abs(ref - lqr).max() > 0.1  # the residual changed the closed loop


def test_observer_uses_the_applied_action():
    """The LQR's pendulum filter predicts with the action the crane got, not its own."""
    env = gym.make(ENV)
    obs, info = env.reset(seed=2)
    ctl = ResidualController(ResidualSpec(scale=1.0))
    ctl.reset(context_from_env(env))
    ctl.observe(obs, info)
    eta, Ao, Bo = ctl.base._post
    a = ctl.combine(np.array([1.0, -1.0, 0.5]))
    np.testing.assert_allclose(ctl.base.eta, Ao @ eta + Bo @ (a.astype(float) * ctl.base._a_max))
    assert np.all(np.abs(a) <= 1.0)


def test_autoreset_redesigns_the_base_controller():
    """After an episode ends the next one's controller is designed on the new episode."""
    venv = ResidualVecEnv(
        make_sb3_vec_env(ENV, n_envs=1, seed=4, max_episode_steps=5), ResidualSpec()
    )
    venv.reset()
    first = venv.controllers[0].base.ref_err.copy()
    for _ in range(5):
        venv.step_async(np.zeros((1, 3)))
        obs, _, done, infos = venv.step_wait()
    assert done[0]
    assert infos[0]["terminal_observation"].shape == obs[0].shape
    assert venv.controllers[0].base._k == 1  # fresh episode: one observation so far
    assert not np.array_equal(venv.controllers[0].base.ref_err, first)


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"base": "PID", "scale": 0.5}, "unknown base"),
        ({"base": "LQR", "scale": 0.0}, r"scale must be a number in \(0, 2\]"),
        ({"base": "LQR", "scale": "big"}, "scale must be"),
        ({"bse": "LQR"}, "unknown key"),
        ({"base": "LQR", "scale": 0.5, "base_state": "yes"}, "base_state must be true or false"),
        ({"base": "LQR", "scale": 0.5, "acts_on": "hoist"}, "acts_on must be one of"),
        ([1, 2], "expected a mapping"),
    ],
)
def test_residual_spec_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        ResidualSpec.from_config(spec)


def test_residual_spec_round_trip():
    assert ResidualSpec.from_config(None) is None
    s = ResidualSpec.from_config({"base": "LQR", "scale": 0.25})
    assert ResidualSpec.from_config(s.to_config()) == s
    assert "base_state" not in s.to_config()  # configs written before the option read the same
    b = ResidualSpec.from_config({"base": "LQR", "scale": 0.25, "base_state": True})
    assert b.base_state and b.to_config()["base_state"] is True
    assert ResidualSpec.from_config(b.to_config()) == b
    r = ResidualSpec.from_config({"base": "LQR", "scale": 0.25, "acts_on": "reference"})
    assert r.to_config()["acts_on"] == "reference" and "acts_on" not in s.to_config()
    assert ResidualSpec.from_config(r.to_config()) == r


def test_residual_spec_number_checks():
    assert ResidualSpec(scale=np.float32(0.25)).scale == 0.25
    with pytest.raises(ValueError, match="scale must be"):
        ResidualSpec(scale=True)
    with pytest.raises(ValueError, match="missing key"):
        ResidualSpec.from_config({"base": "LQR"})


def test_lqr_applied_needs_an_act_first():
    env = gym.make(ENV)
    env.reset(seed=0)
    pol = make_baseline("LQR")
    pol.reset(context_from_env(env))
    with pytest.raises(RuntimeError, match="preceding act"):
        pol.applied(np.zeros(3))


def test_wrapper_forwards_reset_infos():
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=2, seed=1), ResidualSpec())
    venv.reset()
    assert len(venv.reset_infos) == 2 and "target" in venv.reset_infos[0]


def test_shipped_transport_agent_is_a_residual_on_the_lqr():
    """The shipped policy loads as a residual agent with the residual block of this
    repository's ``ppo.yml`` and arrives in a documented episode."""
    import yaml

    from agents.evaluate import PRETRAINED, SB3Policy, run_episode

    pol = SB3Policy(PRETRAINED / "CraneTransport-v0")
    hp = yaml.safe_load((PRETRAINED.parent / "hyperparams" / "ppo.yml").read_text())
    spec = ResidualSpec.from_config(hp[ENV]["residual"])
    expected = ResidualSpec("LQR", 0.25, shaping=("potential", 20.0))
    assert pol.residual is not None and pol.residual.spec == spec == expected
    env = gym.make(ENV, **pol.env_kwargs)
    n_obs = env.observation_space.shape[0] + 3
    assert pol.obs_rms.mean.shape == (n_obs,)
    res = run_episode(env, pol, seed=1000)  # the first episode of docs/evaluation/transport
    assert res.success and res.residual_sway_m < 0.1


def test_fade_hands_the_crane_to_the_base_controller_near_the_target():
    """fade = (d_in, d_out): factor 0 inside d_in, 1 beyond d_out, linear between; inside
    d_in any residual gives the LQR's action exactly."""
    from agents.residual import fade_factor, target_distance

    obs = np.zeros(22)
    obs[2] = 20.0  # x_tr [m]
    obs[0], obs[3], obs[6] = 0.3 / 20.0 / 5.0, 0.4 / 5.0, 0.0  # 0.06 m tangential, 0.08 m
    assert target_distance(obs) == pytest.approx(0.1)
    assert fade_factor(None, obs) == 1.0
    assert fade_factor((0.2, 0.6), obs) == 0.0
    assert fade_factor((0.0, 0.4), obs) == pytest.approx(0.25)
    assert fade_factor((0.0, 0.05), obs) == 1.0
    spec = ResidualSpec(scale=1.0, fade=(1e3, 2e3))  # the whole episode inside d_in
    lqr = _lqr_actions(11, 40)
    pushed = _lqr_actions(11, 40, residual=lambda k: np.ones(3), spec=spec)
    assert np.array_equal(lqr, pushed)


@pytest.mark.parametrize("fade", [[0.6, 0.3], [-0.1, 0.3], [0.3], "near", [True, 1.0]])
def test_residual_fade_errors(fade):
    with pytest.raises(ValueError, match=r"residual.fade must be \[d_in, d_out\]"):
        ResidualSpec.from_config({"base": "LQR", "scale": 0.5, "fade": fade})


def test_residual_spec_round_trip_with_fade():
    s = ResidualSpec.from_config({"base": "LQR", "scale": 0.5, "fade": [0.3, 0.6]})
    assert s.fade == (0.3, 0.6)
    assert s.to_config() == {"base": "LQR", "scale": 0.5, "fade": [0.3, 0.6]}
    assert ResidualSpec.from_config(s.to_config()) == s
    assert "fade" not in ResidualSpec().to_config()  # older run configs stay as they were


# ------------------------------------------------------------------ reward shaping
def _lqr_episode_start(randomization: dict, seed: int, base: str = "LQR"):
    env = gym.make(ENV, randomization=randomization)
    obs, info = env.reset(seed=seed)
    pol = make_baseline(base)
    pol.reset(context_from_env(env))
    return env, pol, obs, info


@pytest.mark.parametrize("theta", [0.0, 0.01])
def test_unplanned_sway_known_answers(theta):
    """At the start the crane is where the plan is, plus the initial rope angle theta
    (upper and sling rope together): the unplanned sway is theta (l + l_dp), to small-angle
    and basis-interpolation accuracy, and 0 without one; after the reference it is the env's
    own sway of the state; the linear reference has no plan and gives 0."""
    from crane_env.envs.randomization import STIFFNESS_KEYS

    nominal = {k: 1.0 for k in STIFFNESS_KEYS}  # the design model's structure
    env, pol, obs, info = _lqr_episode_start({**nominal, "initial_sway": theta}, seed=2)
    ep = env.unwrapped.episode
    a = pol.act(obs, info)
    L = ep.x[12] + ep.model.op.sling_length
    s0 = pol.unplanned_sway(ep.x, ep.energy)
    # small angle: the modal sway of a rope angle theta is L sin(theta) to O(theta^2)
    assert s0 == pytest.approx(theta * L, rel=1e-2, abs=1e-6)
    n = len(pol.plan.states)
    values = []
    for _ in range(n + 20):
        obs, _, term, trunc, info = env.step(a)
        a = pol.act(obs, info)
        values.append(pol.unplanned_sway(ep.x, ep.energy))
        assert not (term or trunc)
    assert values[-1] == ep.energy.sway(ep.x) and np.all(np.isfinite(values))
    if theta == 0.0:  # the design model's structure: the crane follows the plan, up to
        # the env's structural damping (1 %), which the design model has not (0.8 mm seen)
        assert max(values[: n - 2]) < 2e-3  # values[i]: control instant i + 1
    env.close()
    env, lin, obs, info = _lqr_episode_start({"initial_sway": theta}, seed=2, base="LQR-linear")
    lin.act(obs, info)
    assert lin.unplanned_sway(env.unwrapped.episode.x, env.unwrapped.episode.energy) == 0.0
    with pytest.raises(RuntimeError, match="preceding act"):
        make_baseline("LQR").unplanned_sway(ep.x, ep.energy)


def test_unplanned_sway_on_a_crane_with_extra_dofs():
    """A crane with the rope, slewing-gear and jib DOFs the design model lacks (the
    field ranges): the plan has them at rest, so at the start (crane at its position of
    rest plus the initial rope angle theta) the unplanned sway is theta (l + l_dp) as on
    the nominal crane, and it stays finite and small along the plan on stiff extras."""
    from crane_env.envs.randomization import STIFFNESS_KEYS

    nominal = {k: 1.0 for k in STIFFNESS_KEYS}
    theta = 0.01
    effects = {"slewing_compliance": {"c_slew": 3e9},
               "rope_elasticity": {"ea_per_fall": 6e6, "n_falls": 2.0}}  # fmt: skip
    env = gym.make(ENV, randomization={**nominal, "initial_sway": theta}, effects=effects)
    obs, info = env.reset(seed=2)
    ep = env.unwrapped.episode
    assert ep.x.size > 26  # the extended state
    pol = make_baseline("LQR")
    pol.reset(context_from_env(env))
    assert pol.plan.states.shape[1] == 26  # the design model: no extra DOFs
    a = pol.act(obs, info)
    L = ep.x[12] + ep.model.op.sling_length
    assert pol.unplanned_sway(ep.x, ep.energy) == pytest.approx(theta * L, rel=2e-2)
    values = []
    for _ in range(len(pol.plan.states) // 2):
        obs, _, term, trunc, info = env.step(a)
        a = pol.act(obs, info)
        values.append(pol.unplanned_sway(ep.x, ep.energy))
    assert np.all(np.isfinite(values)) and max(values) < 5 * theta * L
    env.close()


def _shaped_run(kind: str, gamma: float | None, n: int, seed: int = 5, steps: int | None = 40):
    spec = ResidualSpec(scale=0.25, shaping={kind: 20.0})
    venv = ResidualVecEnv(
        make_sb3_vec_env(ENV, n_envs=1, seed=seed, max_episode_steps=steps), spec, gamma=gamma
    )
    venv.reset()
    phi = [float(venv._phi[0])]  # Phi of each episode's first state
    rows = []
    for _ in range(n):
        venv.step_async(np.zeros((1, 3)))
        _, rew, done, infos = venv.step_wait()
        i = infos[0]
        rows.append((float(rew[0]), i["reward_terms"].get("shaping"), bool(done[0]),
                     i["applied_action"], i.get("shaping_potential"),
                     bool(i.get("TimeLimit.truncated", False))))  # fmt: skip
        if done[0]:
            phi.append(float(venv._phi[0]))
            if len(phi) > 2:
                break
    venv.close()
    return phi, rows


def test_potential_shaping_telescopes_and_leaves_the_closed_loop():
    """An episode that ends by arrival: with gamma = 1 its shaping terms sum to -Phi(s_0)
    exactly (Phi = 0 at its end), so the return changes by a constant per episode; the
    rewards are the unshaped ones plus the terms; the actions those of the unshaped run."""
    phi, shaped = _shaped_run("potential", 1.0, 1000, steps=None)
    _, plain = _shaped_run("potential", None, len(shaped), steps=None)
    ends = [k for k, r in enumerate(shaped) if r[2]]
    assert ends and not shaped[ends[0]][5]  # arrived, not cut by a step limit
    assert phi[0] < -1.0  # the training range's initial sway (seed 5) is there to remove
    assert all(p[1] is None for p in plain)  # no gamma (evaluation env): no shaping
    first = np.array([r[1] for r in shaped[: ends[0] + 1]])
    assert shaped[ends[0]][4] == 0.0
    assert first.sum() == pytest.approx(-phi[0], rel=1e-9)
    expected = [p[0] + r[1] for p, r in zip(plain, shaped, strict=True)]
    np.testing.assert_allclose([r[0] for r in shaped], expected, rtol=1e-6, atol=1e-5)  # float32
    np.testing.assert_array_equal(np.array([r[3] for r in shaped]), [p[3] for p in plain])


def test_potential_shaping_across_truncations():
    """gamma = 0.9 over two episodes cut by the step limit: every term is gamma Phi(s') -
    Phi(s), Phi(s') of the final state where the episode is cut (the agent bootstraps the
    value there; nonzero: sway is left), and the next episode starts from its own Phi."""
    g = 0.9
    phi, rows = _shaped_run("potential", g, 80, steps=40)
    assert [k for k, r in enumerate(rows) if r[2]] == [39, 79] and all(r[5] for r in rows if r[2])
    prev, ep = phi[0], 0
    for k, (_, f, done, _, pot, _) in enumerate(rows):
        assert f == pytest.approx(g * pot - prev, rel=1e-12, abs=1e-12), k
        if done:
            assert pot < 0.0
            ep += 1
            prev = phi[ep]
        else:
            prev = pot
    assert phi[1] != phi[0]


def test_penalty_shaping_is_the_unplanned_sway_per_step():
    """The penalty is -w s_u / 0.1 m dt after every step (on a truncated episode's last one
    of its final state)."""
    spec = ResidualSpec(scale=0.25, shaping={"penalty": 20.0})
    venv = ResidualVecEnv(make_sb3_vec_env(ENV, n_envs=1, seed=5, max_episode_steps=30), spec,
                          gamma=0.99)  # fmt: skip
    venv.reset()
    ep_dt = venv.venv.inner.core.control_period
    for k in range(30):
        venv.step_async(np.zeros((1, 3)))
        _, _, done, infos = venv.step_wait()
        f = infos[0]["reward_terms"]["shaping"]
        if done[0]:
            assert k == 29 and infos[0]["TimeLimit.truncated"]
            assert f == pytest.approx(infos[0]["shaping_potential"] * ep_dt, rel=1e-12) and f < 0
            break
        ep = venv.venv.inner.episodes[0]
        s_u = venv.controllers[0].unplanned_sway(ep.x, ep.energy)
        assert s_u > 0.0 and f == pytest.approx(-20.0 * s_u / 0.1 * ep_dt, rel=1e-12)
    venv.close()


@pytest.mark.parametrize(
    "shaping",
    [{"potential": -1.0}, {"bonus": 1.0}, {"potential": 1.0, "penalty": 1.0}, 3.0,
     {"potential": True}, ("potential", float("inf"))],
)  # fmt: skip
def test_residual_shaping_errors(shaping):
    with pytest.raises(ValueError, match="residual.shaping must be"):
        ResidualSpec.from_config({"base": "LQR", "scale": 0.5, "shaping": shaping})


def test_residual_shaping_needs_the_planned_lqr():
    with pytest.raises(ValueError, match="needs the planned reference"):
        ResidualSpec.from_config(
            {"base": "LQR-linear", "scale": 0.5, "shaping": {"potential": 20.0}}
        )


def test_residual_spec_round_trip_with_shaping():
    s = ResidualSpec.from_config({"base": "LQR", "scale": 0.25, "shaping": {"potential": 20}})
    assert s.shaping == ("potential", 20.0)
    assert s.to_config()["shaping"] == {"potential": 20.0}
    assert ResidualSpec.from_config(s.to_config()) == s
    assert "shaping" not in ResidualSpec().to_config()
    venv = make_sb3_vec_env(ENV, n_envs=1, seed=5)
    with pytest.raises(ValueError, match="gamma must be in"):
        ResidualVecEnv(venv, s, gamma=0.0)
    venv.close()
