"""agents.evaluate through the vector env: the same records as the serial route."""

from __future__ import annotations

import io
import json
import threading

import gymnasium as gym
import numpy as np

import crane_env  # noqa: F401
from agents import evaluate as ev
from agents.baselines import make_baseline
from crane_env.envs.metrics import residual_sway

TRANSPORT = "crane_env/CraneTransport-v0"


def test_vector_route_equals_serial_episode_for_episode():
    """Baselines and the shipped residual agent, 3 episodes each on 2 slots (slots take
    the next pending episode of any policy, then park): every episode, trace included,
    equals the serial one; the episodes end by arrival and by the step limit."""
    pre = ev.SB3Policy(ev.PRETRAINED / "CraneTransport-v0")
    kw = {"episodes": 3, "seed": 1000, "ranges": ("train",), "keep_traces": True,
          "env_kwargs": {**pre.env_kwargs, "max_episode_steps": 300}, "quiet": True}  # fmt: skip

    def policies():
        return [make_baseline("trapezoid"), make_baseline("LQR"),
                ev.SB3Policy(ev.PRETRAINED / "CraneTransport-v0")]  # fmt: skip

    serial, st = ev.evaluate(policies(), TRANSPORT, vector=0, **kw)
    vector, vt = ev.evaluate(policies(), TRANSPORT, vector=2, **kw)
    assert vector == serial
    assert st.keys() == vt.keys()
    for key in st:
        assert vt[key] == st[key]  # EpisodeResult by EpisodeResult, traces included
    episodes = [r for res in st.values() for r in res]
    assert any(r.success for r in episodes) and not all(r.success for r in episodes)
    assert st[("LQR", "train")][0].trace["sway"]


def test_residual_sway_batch_equals_the_serial_metric():
    """Windows started at different steps, more episodes than rows (the overflow is
    measured serially): the batch gives the metric's value bit for bit."""
    env = gym.make(TRANSPORT)
    u = env.unwrapped
    pool = ev.ResidualSwayBatch(u.core, capacity=2)
    expected = {}
    for j in range(3):
        env.reset(seed=20 + j)
        for _ in range(15 + 10 * j):
            env.step(np.array([0.3, 1.0, -0.5], np.float32))
        expected[j] = residual_sway(u.core, u.episode)
        pool.add(j, u.episode)
        for _ in range(7):
            pool.step()  # the windows overlap, offset by 7 periods
    assert 2 in pool.done and 0 not in pool.done  # the third did not fit: measured at once
    pool.drain()
    assert pool.done == expected
    assert all(v > 0.0 for v in expected.values())


class LockedTrapezoid:
    """A trapezoid baseline that cannot be deep-copied (it holds a lock)."""

    def __init__(self) -> None:
        self.inner = make_baseline("trapezoid")
        self.name = "locked-trapezoid"
        self.lock = threading.Lock()
        self.resets = 0

    def reset(self, context) -> None:
        self.resets += 1
        self.inner.reset(context)

    def act(self, obs, info):
        return self.inner.act(obs, info)


def test_policies_that_cannot_be_copied_run_serially():
    kw = {"episodes": 2, "seed": 5, "ranges": ("held_out",), "quiet": True,
          "env_kwargs": {"max_episode_steps": 60}}  # fmt: skip
    locked = LockedTrapezoid()
    assert ev.slot_copy(locked) is None
    vector, _ = ev.evaluate([locked, make_baseline("ZV-rigid")], TRANSPORT, vector=4, **kw)
    assert locked.resets == 2  # the episodes ran on the instance itself
    serial, _ = ev.evaluate([make_baseline("trapezoid"), make_baseline("ZV-rigid")], TRANSPORT,
                            vector=0, **kw)  # fmt: skip
    assert [dict(r, policy=None) for r in vector] == [dict(r, policy=None) for r in serial]


def test_spawned_sb3_policy_shares_the_model_not_the_base_controller():
    pol = ev.SB3Policy(ev.PRETRAINED / "CraneTransport-v0")
    twin = pol.spawn()
    assert twin.model is pol.model and twin.name == pol.name
    assert twin.residual is not pol.residual and twin.residual.spec == pol.residual.spec
    assert twin.residual.base is not pol.residual.base


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_cli_serial_and_vector_print_the_same_json_and_quiet_silences_the_bar(
    capsys, monkeypatch
):
    args = ["--policies", "trapezoid", "ZV-modal", "--episodes", "2", "--ranges", "train",
            "--json", "--env-kwargs", "max_episode_steps:80"]  # fmt: skip
    assert ev.main([*args, "--serial"]) == 0
    serial = json.loads(capsys.readouterr().out)
    assert ev.main([*args, "--vector", "3"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) == serial
    assert captured.err == ""  # stderr is not a terminal: no bar
    for extra, drawn in (([], True), (["--quiet"], False)):
        term = Terminal()
        monkeypatch.setattr("sys.stderr", term)
        assert ev.main([*args, "--vector", "2", *extra]) == 0
        assert ("episodes: 100% [" in term.getvalue()) is drawn
        assert json.loads(capsys.readouterr().out) == serial
    monkeypatch.undo()
    assert ev.main([*args, "--vector", "-1"]) == 2
    assert "vector must be >= 0" in capsys.readouterr().err


def test_vector_route_with_the_drive_lag():
    """The lag runs in the vector env; its residual-sway windows go to the serial metric."""
    effects = {"drive_lag": {"tau": 0.3}}
    kw = {"episodes": 2, "seed": 11, "ranges": ("train",), "quiet": True,
          "env_kwargs": {"max_episode_steps": 60, "effects": effects}}  # fmt: skip
    serial, _ = ev.evaluate([make_baseline("ZVD-modal")], TRANSPORT, vector=0, **kw)
    vector, _ = ev.evaluate([make_baseline("ZVD-modal")], TRANSPORT, vector=2, **kw)
    assert vector == serial
