"""Gymnasium environments: API contract, determinism, randomisation, vector env."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import crane_env
from crane_env.envs import randomization as rnd
from crane_env.envs.core import DEFAULT_WEIGHTS

IDS = crane_env.ENV_IDS


@pytest.fixture(scope="module", params=IDS)
def env_id(request):
    return request.param


def _rollout(env, seed, n, actions=None):
    obs, info = env.reset(seed=seed)
    out = [obs]
    rewards = []
    rng = np.random.default_rng(seed)
    for i in range(n):
        a = actions[i] if actions is not None else rng.uniform(-1, 1, 3).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), info


def test_gymnasium_env_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no unexpected warnings
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_sb3_env_checker(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)
    env.close()


def test_same_seed_same_rollout(env_id):
    a, ra, _ = _rollout(gym.make(env_id), 3, 30)
    b, rb, _ = _rollout(gym.make(env_id), 3, 30)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    c, _, _ = _rollout(gym.make(env_id), 4, 30)
    assert not np.array_equal(a[0], c[0])


def test_pickle_round_trip(env_id):
    env = gym.make(env_id)
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    a, ra, _ = _rollout(env, 5, 10)
    b, rb, _ = _rollout(clone, 5, 10)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)


def test_reward_terms_sum_to_reward(env_id):
    env = gym.make(env_id)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        assert sum(info["reward_terms"].values()) == pytest.approx(r, rel=1e-12, abs=1e-15)
        assert np.isfinite(r)


def test_observations_in_space_and_finite(env_id):
    env = gym.make(env_id, sensor_noise=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for _ in range(50):
        obs, *_ = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert env.observation_space.contains(obs)


def test_randomization_within_declared_bounds(env_id):
    env = gym.make(env_id, randomization="held_out")
    table = env.unwrapped.core.randomization
    params = env.unwrapped.core.params
    for seed in range(12):
        _, info = env.reset(seed=seed)
        drawn = info["randomization"]
        for key, spec in table.items():
            if isinstance(spec, dict):
                hi = spec["high"]
                if hi == "load_chart":
                    xs = [
                        drawn["trolley_start"],
                        drawn.get("trolley_target", drawn["trolley_start"]),
                    ]
                    hi = min(params.max_payload(x) for x in xs)
                assert spec["low"] - 1e-12 <= drawn[key] <= hi + 1e-12, key
        assert drawn["payload_mass"] <= params.max_payload(drawn["trolley_start"]) + 1e-9


def test_reset_options_fix_values():
    env = gym.make("crane_env/CraneTransport-v0")
    _, info = env.reset(seed=0, options={"payload_mass": 700.0, "rope_length": 12.0})
    assert info["randomization"]["payload_mass"] == 700.0
    assert env.unwrapped.episode.x[12] == pytest.approx(12.0)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"payload": 1.0})
    with pytest.raises(ValueError, match="load chart"):
        env.reset(options={"payload_mass": 3900.0, "trolley_start": 38.0})


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="randomization"):
        gym.make("crane_env/CraneTransport-v0", randomization={"nonsense": 1.0})
    with pytest.raises(ValueError, match="low"):
        gym.make(
            "crane_env/CraneTransport-v0", randomization={"rope_length": {"low": 9, "high": 3}}
        )
    with pytest.raises(ValueError, match="reward weight"):
        gym.make("crane_env/CraneTransport-v0", reward_weights={"speed": 1.0})


def test_truncation_at_time_limit():
    env = gym.make("crane_env/CraneSwayDamping-v0", max_episode_steps=15)
    env.reset(seed=0)
    truncs = []
    for _ in range(15):
        _, _, term, trunc, _ = env.step(np.zeros(3, np.float32))
        assert not term
        truncs.append(trunc)
    assert truncs == [False] * 14 + [True]


def test_non_finite_action_raises():
    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], np.float32))


def test_blow_up_terminates_without_nan():
    """An unstable integration (step far beyond the stability limit) ends the episode cleanly."""
    env = gym.make("crane_env/CraneSwayDamping-v0", dt=0.1)  # omega_max dt ~ 12: unstable
    env.reset(seed=0)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(np.ones(3, np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term:
            break
    assert term and info["termination_reason"].startswith("numerical instability")


#: A gentle transport move that arrives (test_transport_arrives_with_trapezoid_moves).
ARRIVAL = {
    "initial_sway": 0.0,
    "slewing_target": 0.3,
    "trolley_start": 10.0,
    "trolley_target": 20.0,
    "rope_length": 10.0,
    "rope_target": 10.0,
}


def _arrival_actions(env) -> np.ndarray:
    """Normalised actions of the ARRIVAL move for the episode ``env`` was just reset to:
    accelerate and brake for one pendulum period each, (almost) no residual sway."""
    from crane_env.model.profiles import move

    core = env.unwrapped.core
    ep = env.unwrapped.episode
    period = 2 * np.pi * np.sqrt((10.0 + ep.op.sling_length) / 9.81)
    lim = ep.model.lim.copy()
    lim[:, 1] = [0.002, 0.05, 0.05]
    lim[:, 0] = lim[:, 1] * period
    table = move(900, 0.1, lim, slew=0.3, trolley=10.0)
    return (table / core.a_max).astype(np.float32)


def test_transport_arrives_with_trapezoid_moves():
    """A gentle move (acceleration phases of one pendulum period) arrives: success, terminated."""
    env = gym.make(
        "crane_env/CraneTransport-v0", randomization=ARRIVAL, reward_weights={"arrival_sway": 20.0}
    )
    env.reset(seed=0)
    core = env.unwrapped.core
    successes = []
    for a in _arrival_actions(env):
        _, r, term, trunc, info = env.step(a)
        successes.append(info["is_success"])
        if term or trunc:
            break
    assert term and info["success"] and info["termination_reason"] == "arrived"
    assert successes[-1] is True and not any(successes[:-1])  # SB3's success flag
    assert info["reward_terms"]["success"] > 0
    # the once-on-arrival sway penalty: 20 per sway tolerance of the sway left at arrival
    assert 0 < info["sway_m"] < core.tol_sway
    assert info["reward_terms"]["arrival_sway"] == pytest.approx(
        -20.0 * info["sway_m"] / core.tol_sway, rel=1e-12
    )
    assert core.weights["arrival_sway"] == 20.0
    assert DEFAULT_WEIGHTS["transport"]["arrival_sway"] == 0.0  # off unless asked for


def test_is_success_on_the_final_step_of_every_episode():
    """``info["is_success"]`` (read by SB3's Monitor and EvalCallback at the episode's end):
    True on arrival, False at truncation, in the single env, the vector env and SB3's view."""
    from crane_env.envs.vector import make_sb3_vec_env

    env = gym.make("crane_env/CraneTransport-v0", randomization=ARRIVAL)
    env.reset(seed=0)
    actions = _arrival_actions(env)
    venv = make_sb3_vec_env("crane_env/CraneTransport-v0", n_envs=1, seed=0,
                            randomization=ARRIVAL)  # fmt: skip
    venv.reset()
    for a in actions:
        venv.step_async(a[None])
        _, _, dones, infos = venv.step_wait()
        if dones[0]:
            break
    assert dones[0] and infos[0]["is_success"] and not infos[0]["TimeLimit.truncated"]
    # truncated episodes: is_success False on their last step
    env = gym.make("crane_env/CraneSwayDamping-v0", max_episode_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, trunc, info = env.step(np.zeros(3, np.float32))
    assert trunc and info["is_success"] is False
    venv = gym.make_vec("crane_env/CraneTransport-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", max_episode_steps=3)  # fmt: skip
    venv.reset(seed=0)
    for _ in range(3):
        *_, trunc, info = venv.step(np.zeros((2, 3), np.float32))
    assert trunc.all() and info["_is_success"].all() and not info["is_success"].any()


def test_sway_metrics_of_the_env():
    """payload_sway / residual_sway of the env are the metrics of crane_env.envs.metrics on
    its current state; the residual-sway window leaves the episode as it was."""
    from crane_env.envs import metrics

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=3)
    for _ in range(20):
        env.step(np.array([0.0, 1.0, 0.0], np.float32))
    u = env.unwrapped
    x0 = u.episode.x.copy()
    assert u.payload_sway() == metrics.payload_sway(u.points) > 0.0
    speeds: list = []
    resid = u.residual_sway(speeds=speeds)
    np.testing.assert_array_equal(u.episode.x, x0)
    assert resid == metrics.residual_sway(u.core, u.episode) > 0.0
    assert len(speeds) == round(metrics.RESIDUAL_WINDOW_S / u.core.control_period)
    assert np.abs(speeds[-1]).max() < 1e-3  # the drives braked to rest


@pytest.mark.parametrize("noise", [False, True])
def test_vector_env_matches_single_envs(env_id, noise):
    """Sub-env i of a vector env seeded s equals a single env seeded s + i (noise included)."""
    n, steps = 3, 12
    venv = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", sensor_noise=noise
    )
    obs_v, _ = venv.reset(seed=10)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    vobs, vrew = [obs_v], []
    for t in range(steps):
        o, r, *_ = venv.step(actions[t])
        vobs.append(o)
        vrew.append(r)
    vobs, vrew = np.array(vobs), np.array(vrew)
    for i in range(n):
        obs, rew, _ = _rollout(gym.make(env_id, sensor_noise=noise), 10 + i, steps, actions[:, i])
        np.testing.assert_array_equal(vobs[:, i], obs)
        np.testing.assert_array_equal(vrew[:, i], rew)


def test_vector_env_autoreset_and_truncation():
    venv = gym.make_vec(
        "crane_env/CraneSwayDamping-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        max_episode_steps=5,
    )
    venv.reset(seed=0)
    for _t in range(5):
        _, _, term, trunc, _ = venv.step(np.zeros((2, 3), np.float32))
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, info = venv.step(np.zeros((2, 3), np.float32))  # next-step autoreset
    np.testing.assert_array_equal(rew, 0.0)
    assert not (term | trunc).any() and "randomization" in info


def test_sb3_vec_env_adapter():
    from stable_baselines3.common.vec_env import VecEnv

    from crane_env.envs.vector import make_sb3_vec_env

    venv = make_sb3_vec_env("crane_env/CraneSwayDamping-v0", n_envs=2, seed=0, max_episode_steps=4)
    assert isinstance(venv, VecEnv)
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    for _ in range(4):
        venv.step_async(np.zeros((2, 3), np.float32))
        obs, rew, dones, infos = venv.step_wait()
    assert dones.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert infos[0]["terminal_observation"].shape == obs[0].shape


def test_randomization_presets_are_valid():
    for task, presets in rnd.PRESETS.items():
        for name in presets:
            table = rnd.resolve(task, name)
            assert {"payload_mass", "hook_mass", "sling_length", *rnd.STIFFNESS_KEYS} <= set(table)
    held, train = rnd.TRANSPORT_HELD_OUT, rnd.TRANSPORT_TRAIN
    assert held["payload_mass"]["low"] > train["payload_mass"]["low"]
    assert held["rope_length"]["low"] >= train["rope_length"]["high"]


def test_observe_kernel_matches_model_points():
    """The batched observation kernel gives the same Newtonian points as CraneModel.points."""
    from crane_env.model import kernels
    from crane_env.model.simulation import CraneModel

    m = CraneModel()
    x = m.rest_state(gamma=1.1, x_tr=22.0, l=9.0)
    x[6] = 0.05
    pts = np.zeros((1, 3, 6))
    sens = np.zeros((1, 12))
    kernels.observe_batch(m.variant_index, x[None], m.p[None], np.array([[40.0, 27.0]]), pts, sens)
    ref = m.points(x)
    for j, name in enumerate(("tower_top", "jib_root", "jib_tip", "trolley", "hook", "payload")):
        np.testing.assert_allclose(pts[0, :, j], ref[name], rtol=1e-14, atol=1e-12)
    s = m.sensors(x, s_jib=40.0, s_tower=27.0)
    np.testing.assert_allclose(sens[0, 0:3], s["jib_gyro"], atol=1e-15)


def test_record_video(tmp_path):
    """rgb_array frames are fast and valid enough for Gymnasium's RecordVideo."""
    from gymnasium.wrappers import RecordVideo

    env = gym.make("crane_env/CraneSwayDamping-v0", render_mode="rgb_array", max_episode_steps=20)
    env = RecordVideo(
        env, str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    for _ in range(20):
        *_, term, trunc, _ = env.step(np.zeros(3, np.float32))
        if term or trunc:
            break
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_sway_amplitude_uses_current_rope_length():
    """The sway at the *current* rope length, against the exact modal decomposition there:
    a rope angle th with the lower pendulum in line (at rest) puts eta_k = (Phi^T M dq)_k
    in mode k, which swings the payload by |J phi_k| |eta_k|; the sway is their root sum
    of squares. Tolerance 2 %: the env's (8, 8) basis interpolated off its nodes (~1 %).
    The in-line displacement itself, th (l + l_dp), is within 10 % (it is mostly the
    pendulum mode; the double-pendulum part moves the payload the other way)."""
    from crane_env import modal
    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=0, options={"rope_length": 5.0, "initial_sway": 0.0})
    u = env.unwrapped
    ep = u.episode
    model = ep.model
    for length in (5.0, 22.0):
        ep.x = model.rest_state(x_tr=ep.x[11], l=length)
        ep.x[6] = 0.01  # 0.01 rad tangential rope angle, lower pendulum in line
        ep.x[8] = 0.01
        s = u.core.sway_amplitude(ep)
        assert s == ep.energy.groups(ep.x)[2]
        r = modal.modal_analysis(model, float(ep.x[11]), length, check=False)
        eta = r.shapes.T @ r.linear.M @ (ep.x[:10] - r.x0[:10])
        swing = np.linalg.norm(modal.sway_jacobian(model, r.x0) @ r.shapes, axis=0)
        assert s == pytest.approx(np.linalg.norm(swing * eta), rel=0.02)
        assert s == pytest.approx(0.01 * (length + ep.op.sling_length), rel=0.1)


def test_stacked_infos_match_gymnasium_add_info():
    """The vector env's one-pass info stacking equals Gymnasium's row-by-row _add_info."""
    from gymnasium.vector import VectorEnv

    from crane_env.envs.infos import stack_infos as _stack_infos

    rows = [
        {"a": 1.5, "b": True, "c": np.arange(3.0), "d": {"e": 2.0}, "s": "x"},
        {},
        {"a": -2.0, "b": False, "c": np.ones(3), "d": {"e": 1.0}, "s": "y"},
    ]
    ref: dict = {}
    dummy = VectorEnv()
    dummy.num_envs = 3
    for i, r in enumerate(rows):
        ref = dummy._add_info(ref, r, i)
    got = _stack_infos(rows)
    assert set(got) == set(ref)
    for k in ref:
        if isinstance(ref[k], dict):
            for kk in ref[k]:
                np.testing.assert_array_equal(got[k][kk], ref[k][kk])
        else:
            np.testing.assert_array_equal(got[k], ref[k])
