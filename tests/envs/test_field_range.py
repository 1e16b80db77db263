"""The field ranges: per-episode model extensions, load-cell bias, noise, single = vector."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import crane_env
from crane_env.envs import randomization as rnd
from crane_env.envs.core import DEFAULT_NOISE

TRANSPORT, SWAY = crane_env.ENV_IDS
#: Operating point and extensions of the physics tests (the rest drawn from the seed).
FIX = {
    "trolley_start": 20.0, "trolley_target": 30.0, "rope_length": 15.0, "rope_target": 15.0,
    "initial_sway": 0.0, "payload_mass": 1000.0, "c_slew": 2e8, "ea_per_fall": 5e6,
    "ei_y_factor": 1.0, "zeta_s": 0.0, "zeta_p": 0.0, "drive_lag_tau": 0.0,
    "load_cell_bias": 0.04,
}  # fmt: skip


@pytest.fixture(scope="module")
def field_env():
    env = gym.make(TRANSPORT, randomization="field")
    yield env
    env.close()


def _interval(spec):
    return (spec["low"], spec["high"]) if isinstance(spec, dict) else (spec, spec)


@pytest.mark.parametrize("task", ["transport", "sway_damping"])
def test_field_presets_are_valid_and_disjoint_from_training(task):
    """Every entry passes the validation; field_train draws the same entries within
    field's bounds, every interval narrower at both ends (the payload from 200 kg; the
    lift-off draw is a coin, not a condition), from another seed stream."""
    field, train = rnd.resolve(task, "field"), rnd.resolve(task, "field_train")
    for table in (field, train):
        for key, spec in table.items():
            assert rnd.validate_entry(key, spec) == spec, key
        assert set(rnd.FIELD_KEYS) <= set(table)
    assert set(field) == set(train)
    assert (field["seed_stream"], train["seed_stream"]) == (1, 2)
    for key, spec in field.items():
        if not isinstance(spec, dict) or key == "lift_off":
            continue
        (lo, hi), (tlo, thi) = _interval(spec), _interval(train[key])
        assert lo < tlo, key
        assert (hi == thi == "load_chart") or thi < hi, key
    assert field["drive_lag_tau"] == {"low": 0.0, "high": 0.5}
    assert field["c_slew"] == {"low": 1e8, "high": 4e8}
    assert field["ea_per_fall"] == {"low": 3e6, "high": 6e6}
    assert field["load_cell_bias"] == {"low": -0.05, "high": 0.05}
    assert all(field[k] == {"low": 0.75, "high": 1.25} for k in rnd.STIFFNESS_KEYS)


@pytest.mark.parametrize("env_id", crane_env.ENV_IDS)
def test_draws_within_bounds_and_independent_streams(env_id):
    """Draws stay within their bounds (payload within the load chart) and are reported;
    field and field_train episodes of one seed come from independent streams: the draws'
    relative positions in their intervals differ (one stream would give the same)."""
    envs = {r: gym.make(env_id, randomization=r) for r in ("field", "field_train")}
    params = envs["field"].unwrapped.core.params
    rel = {r: [] for r in envs}
    for seed in range(4):
        for r, env in envs.items():
            _, info = env.reset(seed=seed)
            drawn = info["randomization"]
            table = env.unwrapped.core.randomization
            assert "seed_stream" not in drawn and set(table) - {"seed_stream"} == set(drawn)
            for key, spec in table.items():
                if not isinstance(spec, dict):
                    continue
                lo, hi = spec["low"], spec["high"]
                if hi == "load_chart":
                    x0 = drawn["trolley_start"]
                    hi = min(params.max_payload(x) for x in (x0, drawn.get("trolley_target", x0)))
                assert lo - 1e-12 <= drawn[key] <= hi + 1e-12, key
                if key in rnd.FIELD_KEYS:
                    rel[r].append((drawn[key] - lo) / (hi - lo))
            assert info["load_cell_payload"] == pytest.approx(
                drawn["payload_mass"] * (1 + drawn["load_cell_bias"]), rel=1e-15
            )
    assert np.abs(np.subtract(rel["field"], rel["field_train"])).min() > 1e-6


def test_drive_lag_delays_the_drive(field_env):
    """A trolley command held from rest through the lag: the speed is the first-order
    response v(t) = a (t - tau (1 - exp(-t / tau))) (tau = 0.4 s), without it v = a t."""
    core = field_env.unwrapped.core
    i_v = 24  # x_tr_dot in the state
    action = np.array([0.0, 0.5, 0.0], np.float32)
    a = 0.5 * core.a_max[1]  # [m/s^2]
    t = core.control_period * np.arange(1, 11)
    for tau in (0.4, 0.0):
        field_env.reset(seed=1, options={**FIX, "drive_lag_tau": tau})
        v = []
        for _ in t:
            field_env.step(action)
            v.append(field_env.unwrapped.episode.x[i_v])
        expected = a * (t - tau * (1 - np.exp(-t / tau))) if tau else a * t
        np.testing.assert_allclose(v, expected, rtol=1e-9, atol=1e-12)
    assert expected[-1] == pytest.approx(a * 1.0)


def test_soft_slewing_gear_lowers_the_torsion(field_env):
    """The slewing gear is a spring in series with the tower's torsion: with the
    gear's compliance 1/c_slew, 1/w^2 of the torsion mode grows linearly
    (1/w^2 = 1/w_rigid^2 + J/c_slew; within 2 %: the platform's own inertia and the
    coupled modes), w falls as the gear softens, and a slewing start twists the gear
    (peak of delta_s: twice the static J alpha / c_slew) in inverse proportion to c_slew."""
    from crane_env.modal.analysis import modal_analysis

    u = field_env.unwrapped
    w, peak = {}, {}
    for c in (1e10, 4e8, 1e8):
        field_env.reset(seed=2, options={**FIX, "c_slew": c})
        m = u.episode.model
        res = modal_analysis(m, 20.0, 15.0, check=False)
        w[c] = min(om for k, om in zip(res.kinds, res.omega, strict=True) if k == "tower_torsion")
        i = m.state_names.index("delta_s")
        twist = []
        for _ in range(12):  # full slewing acceleration from rest for 1.2 s
            field_env.step(np.array([1.0, 0.0, 0.0], np.float32))
            twist.append(abs(u.episode.x[i]))
        peak[c] = max(twist)
    assert w[1e8] < w[4e8] < w[1e10]
    y = {c: 1.0 / w[c] ** 2 for c in w}
    slope_ratio = (y[1e8] - y[1e10]) / (y[4e8] - y[1e10])
    assert slope_ratio == pytest.approx((1e-8 - 1e-10) / (2.5e-9 - 1e-10), rel=0.02)
    assert peak[1e8] / peak[4e8] == pytest.approx(4.0, rel=0.02)


def test_rope_stretch_and_jib_bending_follow_hookes_law(field_env):
    """At rest the rope stretches by the hook and payload weight over the reeving's
    stiffness n EA / l (true payload, not the load cell's reading), and the jib's vertical
    bending is inversely proportional to its bending stiffness."""
    u = field_env.unwrapped
    qw = {}
    for ei in (1.0, 0.5):
        field_env.reset(seed=3, options={**FIX, "ei_y_factor": ei})
        ep = u.episode
        names = ep.model.state_names
        qw[ei] = ep.x[names.index("q_w1")]
        n = u.core.params.rope_falls
        weight = (ep.op.payload_mass + ep.op.hook_mass) * u.core.params.g
        stretch = ep.x[names.index("rope_stretch")]
        assert stretch == pytest.approx(weight * 15.0 / (n * 5e6), rel=1e-9)
    assert qw[0.5] / qw[1.0] == pytest.approx(2.0, rel=1e-6)


def test_load_cell_bias_reaches_the_design_model_not_the_simulation(field_env):
    """The controller's design model gets the load cell's (biased) reading and the data
    sheet's structure; the simulated crane carries the true payload; the observation
    reads the biased load cell plus its noise."""
    from agents.policy import context_from_env
    from crane_env.model.kernels import IDX_M_PL

    obs, info = field_env.reset(seed=4, options=FIX)
    u = field_env.unwrapped
    ep, ctx = u.episode, context_from_env(field_env)
    assert ep.op.payload_mass == ep.model.p[IDX_M_PL] == 1000.0
    assert ctx.model.op.payload_mass == ctx.model.p[IDX_M_PL] == pytest.approx(1040.0)
    assert info["randomization"]["load_cell_bias"] == 0.04
    assert ctx.model.params == u.core.params and ctx.model.extra is None  # nominal data sheet
    reading = [obs[18]]
    for _ in range(40):
        obs, *_ = field_env.step(np.zeros(3, np.float32))
        reading.append(obs[18])
    sd = DEFAULT_NOISE["load_cell"]  # [kg] the field ranges' noise: the default
    assert np.std(reading) > 0.5 * sd
    assert abs(np.mean(reading) - 1040.0) < 4 * sd / math.sqrt(len(reading))


def test_drawn_damping_ratios_reach_the_model(field_env):
    """The drawn modal damping ratios are those of the episode's damping matrix (eq. 40)."""
    from crane_env.modal.analysis import modal_analysis
    from crane_env.model.extensions import PENDULUM_KINDS, projected_damping_ratios

    field_env.reset(seed=5, options={**FIX, "zeta_s": 0.02, "zeta_p": 0.008})
    m = field_env.unwrapped.episode.model
    res = modal_analysis(m, 20.0, 15.0, check=False)
    z = projected_damping_ratios(res, m.D)
    for kind, zeta in zip(res.kinds, z, strict=True):
        assert zeta == pytest.approx(0.008 if kind in PENDULUM_KINDS else 0.02, rel=1e-6)


@pytest.mark.parametrize("env_id", crane_env.ENV_IDS)
def test_vector_env_matches_single_envs_and_no_nan(env_id):
    """Sub-env i of a field vector env seeded s is a single env seeded s + i, through an
    autoreset (each row draws its own extensions, drive lag included); observations are
    finite and in the observation space."""
    n, steps = 3, 9
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        randomization="field", max_episode_steps=4)  # fmt: skip
    obs, info = venv.reset(seed=10)
    assert len(set(info["randomization"]["drive_lag_tau"])) == n
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    vobs, vrew = [obs], []
    for t in range(steps):
        obs, rew, *_ = venv.step(actions[t])
        vobs.append(obs)
        vrew.append(rew)
    vobs, vrew = np.array(vobs), np.array(vrew)
    assert np.isfinite(vobs).all()
    space = venv.unwrapped.single_observation_space
    for i in range(n):
        env = gym.make(env_id, randomization="field", max_episode_steps=4)
        sobs, srew = [env.reset(seed=10 + i)[0]], []
        done = False
        for t in range(steps):
            if done:  # the vector env's next-step autoreset
                sobs.append(env.reset()[0])
                srew.append(0.0)
                done = False
                continue
            o, r, term, trunc, _ = env.step(actions[t, i])
            sobs.append(o)
            srew.append(r)
            done = term or trunc
        np.testing.assert_array_equal(vobs[:, i], np.array(sobs))
        np.testing.assert_array_equal(vrew[:, i], np.array(srew))
        assert all(space.contains(o) for o in sobs)


def test_sb3_vec_env_runs_the_field_range():
    """make_sb3_vec_env takes the field range: its first observations are the single envs'."""
    from crane_env.envs.vector import make_sb3_vec_env

    venv = make_sb3_vec_env(TRANSPORT, n_envs=2, seed=7, randomization="field_train")
    obs = venv.reset()
    for i in range(2):
        env = gym.make(TRANSPORT, randomization="field_train")
        np.testing.assert_array_equal(obs[i], env.reset(seed=7 + i)[0])
    venv.step_async(np.zeros((2, 3), np.float32))
    obs, rew, dones, infos = venv.step_wait()
    assert np.isfinite(obs).all() and np.isfinite(rew).all()


def test_field_keys_are_drawn_after_the_others():
    """A training table with a field key added draws the training range's episode (same
    draws, same initial state) plus the new key: the new keys come last."""
    plain = gym.make(TRANSPORT)
    lagged = gym.make(TRANSPORT, randomization={"drive_lag_tau": {"low": 0.1, "high": 0.3}})
    _, a = plain.reset(seed=6)
    _, b = lagged.reset(seed=6)
    assert {k: v for k, v in b["randomization"].items() if k != "drive_lag_tau"} == a[
        "randomization"
    ]
    assert 0.1 <= b["randomization"]["drive_lag_tau"] <= 0.3
    np.testing.assert_array_equal(plain.unwrapped.episode.x, lagged.unwrapped.episode.x)


@pytest.mark.parametrize(
    ("randomization", "kwargs", "match"),
    [
        ({"c_slew_stiffness": 1e8}, {}, "unknown randomization key"),
        ({"c_slew": {"low": 4e8, "high": 1e8}}, {}, "low"),
        ({"c_slew": {"low": 1e8, "high": 1e12}}, {}, "outside its bounds"),
        ({"drive_lag_tau": -0.1}, {}, "outside its bounds"),
        ({"load_cell_bias": {"low": -0.05, "high": "load_chart"}}, {}, "load_chart"),
        ({"ea_per_fall": {"low": 3e6}}, {}, "exactly 'low' and 'high'"),
        ({"zeta_s": float("nan")}, {}, "must be a number"),
        ({"seed_stream": 1.5}, {}, "seed_stream"),
        ("field", {"effects": {"drive_lag": {"tau": 0.2}}}, "drawn per episode"),
        ("nonsense", {}, "preset must be one of"),
    ],
)
def test_bad_range_specs_raise_clear_errors(randomization, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(TRANSPORT, randomization=randomization, **kwargs)


def test_bad_reset_options_raise(field_env):
    with pytest.raises(ValueError, match="unknown reset option"):
        field_env.reset(seed=0, options={"seed_stream": 3})
    with pytest.raises(ValueError, match="outside its bounds"):
        field_env.reset(seed=0, options={"ei_y_factor": 1000.0})
