"""Training envs over worker processes (agents.sharded): the same rows as one process."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.curriculum import set_tolerances  # noqa: E402
from agents.sharded import ShardedVecEnv, split_rows  # noqa: E402
from agents.train import make_env  # noqa: E402

ENV = "crane_env/CraneTransport-v0"
RESIDUAL = {"base": "LQR", "scale": 0.25, "shaping": {"potential": 20.0}}
# episodes of 25 control periods: every row ends (truncated) and resets in the run
KWARGS = {"max_episode_steps": 25, "reward_weights": {"arrival_sway": 20.0}}


def test_split_rows():
    assert split_rows(5, 2) == [(0, 3), (3, 5)]
    assert split_rows(8, 8) == [(k, k + 1) for k in range(8)]
    assert split_rows(3, 1) == [(0, 3)]
    for bad in (0, 4):
        with pytest.raises(ValueError, match="workers must be in 1..n_envs=3"):
            split_rows(3, bad)


def _assert_same(a, b, path="") -> None:
    """Equal bit for bit, recursively (the monitor's wall-clock ``episode.t`` aside)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if not (k == "t" and path.endswith("episode")):
                _assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{k}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and np.array_equal(x, y), (path, a, b)


def _run(workers: int, n_steps: int = 60):
    venv = make_env(ENV, 5, 7, KWARGS, normalize=False, residual=RESIDUAL, gamma=0.99,
                    workers=workers)  # fmt: skip
    rng = np.random.default_rng(3)
    out = [venv.seed(11), venv.reset(), list(venv.reset_infos)]
    for _ in range(n_steps):
        obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (5, 3)).astype(np.float32))
        out.append((obs, rew, done, infos, list(venv.venv.reset_infos)))
    venv.close()
    return out


def test_sharded_rows_equal_one_process_bit_for_bit():
    """Five residual cranes with reward shaping in one process and split 3 + 2 over two
    workers: seeds, observations, shaped rewards, dones, infos (terminal observations,
    shaping potentials, monitor episodes) and reset infos agree bit for bit over 60
    steps in which every row autoresets twice."""
    one, two = _run(1), _run(2)
    dones = sum(int(step[2].sum()) for step in one[3:])
    assert dones == 10  # 60 steps of episodes of 25: two ends per row
    _assert_same(one, two)


@pytest.fixture(scope="module")
def sharded():
    venv = ShardedVecEnv(ENV, 3, 0, KWARGS, workers=2, residual=RESIDUAL, gamma=0.99)
    yield venv
    venv.close()


def test_attributes_and_methods_reach_the_workers(sharded):
    assert sharded.num_envs == 3 and sharded.blocks == [(0, 2), (2, 3)]
    assert sharded.get_attr("num_envs", indices=[2, 0]) == [1, 2]  # the rows' own envs
    set_tolerances(sharded, {"position_tolerance": 2.5, "sway_tolerance": 0.4})
    cores = sharded.get_attr("core")
    assert [(c.tol_pos, c.tol_sway) for c in cores] == [(2.5, 0.4)] * 3
    assert sharded.env_is_wrapped(object) == [False] * 3


def test_worker_errors_name_the_worker(sharded):
    with pytest.raises(ValueError, match="unknown attribute 'tol_x'") as err:
        sharded.env_method("configure_task", tol_x=1.0, indices=[2])
    assert "ShardedVecEnv worker 1 (rows 2..2)" in "\n".join(err.value.__notes__)
    sharded.reset()
    bad = np.zeros((3, 3), np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        sharded.step(bad)
    with pytest.raises(ValueError, match="actions must have 3 rows"):
        sharded.step_async(np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="row number"):  # its numbers would be a worker's
        sharded.env_method("park", 0, indices=[2])
    obs, *_ = sharded.step(np.zeros((3, 3), np.float32))  # the env still serves
    assert obs.shape == (3, sharded.observation_space.shape[0]) and np.all(np.isfinite(obs))


def test_a_worker_that_cannot_build_its_env_is_an_error():
    with pytest.raises(ValueError, match="randomization") as err:
        ShardedVecEnv(ENV, 2, 0, {"randomization": "nowhere"}, workers=2)
    assert "ShardedVecEnv worker" in "\n".join(err.value.__notes__)


def test_closed_env_refuses_commands():
    venv = ShardedVecEnv(ENV, 2, 0, KWARGS, workers=2)
    venv.close()
    assert all(not p.is_alive() for p in venv._procs)
    with pytest.raises(RuntimeError, match="closed"):
        venv.reset()
    venv.close()  # closing twice is fine


def test_a_dead_worker_closes_the_env():
    """A worker killed between steps: the next step names it and its exit code, and the
    env is closed (its other rows would be out of step), its processes gone."""
    import os
    import signal

    venv = ShardedVecEnv(ENV, 2, 0, KWARGS, workers=2)
    venv.reset()
    os.kill(venv._procs[1].pid, signal.SIGKILL)
    venv._procs[1].join(timeout=10.0)
    with pytest.raises(RuntimeError, match=r"worker 1 \(rows 1..1\) exited unexpectedly"):
        venv.step(np.zeros((2, 3), np.float32))
    assert venv.closed and all(not p.is_alive() for p in venv._procs)
    with pytest.raises(RuntimeError, match="closed"):
        venv.get_attr("num_envs")
