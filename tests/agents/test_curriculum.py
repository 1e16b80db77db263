"""Arrival-tolerance curriculum (agents.curriculum) and learning curves (agents.curves)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.curriculum import CurriculumSpec, curriculum_callback, set_tolerances

ENV = "crane_env/CraneTransport-v0"


def test_spec_parses_and_interpolates_linearly():
    spec = CurriculumSpec.from_config(
        {"position_tolerance": [1.0, 0.3], "sway_tolerance": [0.3, 0.1], "steps": 1000}
    )
    assert spec.at(0) == {"position_tolerance": 1.0, "sway_tolerance": 0.3}
    mid = spec.at(500)
    assert mid["position_tolerance"] == pytest.approx(0.65)
    assert mid["sway_tolerance"] == pytest.approx(0.2)
    assert spec.at(10**6) == {"position_tolerance": 0.3, "sway_tolerance": 0.1}
    assert CurriculumSpec.from_config(spec.to_config()) == spec
    assert CurriculumSpec.from_config(None) is None


@pytest.mark.parametrize("config, match", [
    ({"position_tolerance": [1.0, 0.3]}, "steps"),
    ({"position_tolerance": [1.0, 0.3], "steps": 0}, "steps"),
    ({"position_tolerance": [1.0], "steps": 10}, r"\[start, end\]"),
    ({"position_tolerance": [1.0, -0.3], "steps": 10}, "positive"),
    ({"speed_tolerance": [1.0, 0.3], "steps": 10}, "unknown"),
    ({"move_scale": [0.1, 1.5], "steps": 10}, r"\(0, 1\]"),
    ({"steps": 10}, "at least one"),
    ([1, 2], "mapping"),
])  # fmt: skip
def test_spec_rejects_bad_blocks(config, match):
    with pytest.raises(ValueError, match=match):
        CurriculumSpec.from_config(config)


def _zero_action_episodes(tolerances: dict | None, n_steps: int) -> np.ndarray:
    """Done flags of 2 cranes held still (zero acceleration) for n_steps control periods."""
    from agents.train import make_env

    venv = make_env(ENV, 2, 3, {}, normalize=True)
    if tolerances is not None:
        set_tolerances(venv, tolerances)
    venv.reset()
    done = np.zeros(2, bool)
    for _ in range(n_steps):
        _, _, d, infos = venv.step(np.zeros((2, 3), np.float32))
        done |= d & np.array([bool(i.get("is_success")) for i in infos])
    venv.close()
    return done


def test_loose_tolerances_make_a_crane_at_rest_arrive():
    """A crane held at its start is far from the target: it never arrives at the env's
    tolerances, and arrives within the hold time once the tolerances exceed the distance
    (the arrival check reads the tolerances set through the SB3 wrapper stack)."""
    import gymnasium as gym

    env = gym.make(ENV)
    hold = env.unwrapped.core.hold_time / env.unwrapped.core.control_period
    env.close()
    n = int(np.ceil(hold)) + 2
    assert not _zero_action_episodes(None, n).any()
    assert _zero_action_episodes({"position_tolerance": 500.0, "sway_tolerance": 50.0}, n).all()


def test_callback_sets_the_schedule_at_each_rollout():
    from stable_baselines3 import PPO

    from agents.train import make_env

    venv = make_env(ENV, 2, 0, {}, normalize=True)
    spec = CurriculumSpec.from_config(
        {"position_tolerance": [2.0, 0.3], "sway_tolerance": [0.5, 0.1], "steps": 512}
    )
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256, callback=curriculum_callback(spec))
    core = venv.get_attr("core", indices=[0])[0]
    last_rollout = 256 - 2 * 64  # the last rollout started at 128 steps
    assert core.tol_pos == pytest.approx(spec.at(last_rollout)["position_tolerance"])
    assert core.tol_sway == pytest.approx(spec.at(last_rollout)["sway_tolerance"])
    venv.close()


def _moving_trolley_arrives(rest_speed_scale: float, n_steps: int) -> np.ndarray:
    """Arrivals of 2 cranes whose trolley keeps accelerating slowly, at tolerances larger
    than any distance: only the drive-rest thresholds can keep them from arriving."""
    from agents.train import make_env

    venv = make_env(ENV, 2, 3, {}, normalize=True)
    set_tolerances(venv, {"position_tolerance": 500.0, "sway_tolerance": 50.0,
                          "rest_speed_scale": rest_speed_scale})  # fmt: skip
    venv.reset()
    done = np.zeros(2, bool)
    push = np.tile(np.array([0.0, 0.05, 0.0], np.float32), (2, 1))
    for _ in range(n_steps):
        _, _, d, infos = venv.step(push)
        done |= d & np.array([bool(i.get("is_success")) for i in infos])
    venv.close()
    return done


def test_rest_speed_scale_loosens_the_drive_rest_condition():
    """A trolley speeding up past 1e-2 m/s never counts as at rest; with the thresholds
    scaled by 1000 (10 m/s) it does, and the crane arrives after the hold time."""
    n = 60  # 6 s: the hold time (3 s) twice
    assert not _moving_trolley_arrives(1.0, n).any()
    assert _moving_trolley_arrives(1000.0, n).all()


def test_move_scale_shortens_the_move_toward_the_same_target():
    """Same seed, same draws: the target of a move at scale 0.25 lies a quarter of the way
    from the start to the target at scale 1, in every drive coordinate."""
    from agents.train import make_env
    from crane_env.model.coordinates import QA

    starts, targets = [], []
    for scale in (1.0, 0.25):
        venv = make_env(ENV, 3, 11, {}, normalize=False)
        set_tolerances(venv, {"move_scale": scale})
        venv.reset()
        eps = venv.get_attr("episodes", indices=[0])[0]
        starts.append(np.array([ep.x[QA] for ep in eps]))
        targets.append(np.array([ep.target for ep in eps]))
        venv.close()
    np.testing.assert_array_equal(starts[0], starts[1])
    np.testing.assert_allclose(targets[1] - starts[1], 0.25 * (targets[0] - starts[0]),
                               rtol=1e-12, atol=1e-12)  # fmt: skip
    assert np.all(np.abs(targets[0] - starts[0])[:, 1] > 0.1)  # real trolley moves


def test_gated_curriculum_holds_until_enough_arrive():
    """With a gate no untrained agent reaches (every crane must arrive), the stage stays at
    the start however many steps pass; without it the same schedule moves with the clock."""
    from stable_baselines3 import PPO

    from agents.train import make_env

    cfg = {"position_tolerance": [2.0, 0.3], "steps": 256}
    for gate, expected in ((1.0, 2.0), (None, 0.3)):
        venv = make_env(ENV, 2, 0, {}, normalize=True)
        spec = CurriculumSpec.from_config({**cfg, **({} if gate is None else {"gate": gate})})
        assert CurriculumSpec.from_config(spec.to_config()) == spec
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0,
                    device="cpu")  # fmt: skip
        model.learn(total_timesteps=512, callback=curriculum_callback(spec))
        assert venv.get_attr("core", indices=[0])[0].tol_pos == pytest.approx(expected)
        venv.close()
    with pytest.raises(ValueError, match="gate"):
        CurriculumSpec.from_config({**cfg, "gate": 1.5})


def test_resume_continues_a_gated_curriculum_at_its_stage(tmp_path):
    """Tolerances so loose that every episode arrives: the gate opens at every rollout
    after the first (256 transitions each), so 1024 steps end at stage 768. Resumed to
    1536 steps, the stage goes on from the checkpoint's 768 (the first rollout after
    the resume does not advance: SB3 keeps no success buffer) to 1024; from the start
    again it would end at 256."""
    import json

    from agents import train
    from agents.runs import checkpoint_pointer

    hp = tmp_path / "ppo.yml"
    hp.write_text(
        "default:\n  n_timesteps: 1024\n  policy: MlpPolicy\n  normalize: true\n"
        "  n_steps: 128\n  batch_size: 128\n  n_epochs: 1\n"
        "  curriculum: {position_tolerance: [500.0, 0.3], sway_tolerance: [50.0, 0.1],"
        " rest_speed_scale: [1000.0, 1.0], steps: 100000, gate: 0.5}\n"
    )
    args = ["--hyperparams", str(hp), "-f", str(tmp_path), "--n-envs", "2", "--no-progress",
            "--no-final-eval", "--eval-freq", "100000", "--save-freq", "512"]  # fmt: skip

    def stage() -> float:
        ckpt = tmp_path / "ppo" / "CraneTransport-v0_0" / "checkpoints"
        folder, _ = checkpoint_pointer(ckpt)
        return json.loads((folder / "curriculum.json").read_text())["stage"]

    assert train.main(args) == 0
    assert stage() == 768.0
    assert train.main([*args, "-n", "1536", "--resume"]) == 0
    assert stage() == 1024.0
