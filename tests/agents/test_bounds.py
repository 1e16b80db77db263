"""The drive-limit bound (agents.bounds) and its columns in the evaluation records."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import crane_env  # noqa: F401
from agents import evaluate as ev
from agents.baselines import make_baseline
from agents.bounds import drive_limit_bound, drive_times, time_over_bound, trapezoid_time
from agents.policy import EpisodeContext, context_from_env
from agents.report import EpisodeResult, markdown_table, summarize
from crane_env.model.profiles import trapezoid

TRANSPORT = "crane_env/CraneTransport-v0"
#: data-sheet limits: slewing [rad/s, rad/s^2], trolley and hoist [m/s, m/s^2]
V_MAX = np.array([0.084, 1.0, 0.8])
A_MAX = np.array([0.02, 0.4, 0.5])
#: a transport that only hoists (no slewing, no trolley travel, no initial sway)
HOIST_ONLY = {"slewing_target": 0.0, "trolley_start": 20.0, "trolley_target": 20.0,
              "rope_length": 10.0, "rope_target": 20.0, "initial_sway": 0.0}  # fmt: skip


def context(start, target, task: str = "transport") -> EpisodeContext:
    """An episode description with the data sheet's drive limits (no design model)."""
    return EpisodeContext(
        model=None, start=np.asarray(start, float), target=np.asarray(target, float),
        control_period=0.1, a_max=A_MAX, v_max=V_MAX, task=task,
    )  # fmt: skip


def test_triangle_when_short_trapezoid_when_long():
    """Below v^2 / a the drive never reaches full speed: t = 2 sqrt(d / a); above it
    t = d / v + v / a; the two agree at d = v^2 / a; the sign does not matter."""
    assert trapezoid_time(1.0, 1.0, 0.4) == pytest.approx(2.0 * math.sqrt(1.0 / 0.4))
    assert trapezoid_time(-1.0, 1.0, 0.4) == trapezoid_time(1.0, 1.0, 0.4)
    assert trapezoid_time(10.0, 1.0, 0.4) == pytest.approx(10.0 + 2.5)
    d = 1.0**2 / 0.4
    assert trapezoid_time(d * (1 - 1e-12), 1.0, 0.4) == pytest.approx(2.0 * 1.0 / 0.4)
    assert trapezoid_time(d, 1.0, 0.4) == pytest.approx(2.0 * 1.0 / 0.4)
    assert trapezoid_time(0.0, 1.0, 0.4) == 0.0
    for bad in ((1.0, 0.0, 0.4), (1.0, 1.0, -1.0), (math.nan, 1.0, 0.4)):
        with pytest.raises(ValueError):
            trapezoid_time(*bad)


def test_the_grid_profiles_of_the_trapezoid_baseline_are_never_faster():
    """The baseline's profiles (rounded up to the 0.1 s grid) last at least the bound,
    and less than two intervals per phase more."""
    for d in (0.01, 0.3, 1.0, 2.5, 7.0, 30.0):
        t = trapezoid_time(d, 1.0, 0.4)
        n = len(trapezoid(d, 1.0, 0.4, 0.1))
        assert t - 1e-9 <= n * 0.1 < t + 0.3


def test_bound_is_the_slowest_drive_slewing_in_radians_the_shortest_way():
    """Slewing 0.3 rad (a triangle: 0.3 < 0.084^2 / 0.02 = 0.353 rad), trolley 10 m
    (trapezoid), hoist 1 m (triangle): the bound is the trolley's 12.5 s; a slewing
    target of 2 pi - 0.1 rad is 0.1 rad away; nothing to move: 0."""
    ctx = context([0.0, 10.0, 15.0], [0.3, 20.0, 16.0])
    times = drive_times(ctx)
    assert times == pytest.approx([2.0 * math.sqrt(0.3 / 0.02), 10.0 + 2.5,
                                   2.0 * math.sqrt(1.0 / 0.5)])  # fmt: skip
    assert drive_limit_bound(ctx) == pytest.approx(12.5)
    wrapped = drive_times(context([0.0, 10.0, 15.0], [2.0 * math.pi - 0.1, 10.0, 15.0]))
    assert wrapped == pytest.approx([2.0 * math.sqrt(0.1 / 0.02), 0.0, 0.0])
    assert drive_limit_bound(context([0.5, 10.0, 15.0], [0.5, 10.0, 15.0])) == 0.0
    assert drive_limit_bound(context([0.0, 10.0, 15.0], [0.0, 10.0, 15.0], "sway_damping")) is None


def test_ratio_is_none_without_a_bound_or_with_a_zero_one():
    assert time_over_bound(30.0, 20.0) == pytest.approx(1.5)
    assert time_over_bound(0.1, 0.0) is None
    assert time_over_bound(60.0, None) is None


def test_the_bound_uses_the_limits_the_simulation_enforces():
    """The episode description's limits are the episode model's drive limits."""
    env = gym.make(TRANSPORT)
    env.reset(seed=3)
    ctx = context_from_env(env)
    lim = env.unwrapped.episode.model.lim
    np.testing.assert_array_equal(ctx.v_max, lim[:, 0])
    np.testing.assert_array_equal(ctx.a_max, lim[:, 1])
    np.testing.assert_array_equal(ctx.a_max, env.unwrapped.core.a_max)  # action scaling
    env.close()


def test_no_policy_beats_the_bound_on_randomised_episodes():
    """Trapezoid and LQR on three training episodes: every transport time is at least
    the episode's bound, the records carry the bound and the ratio, finite."""
    pols = [make_baseline("trapezoid"), make_baseline("LQR")]
    records, traces = ev.evaluate(pols, TRANSPORT, episodes=3, seed=1000, ranges=("train",),
                                  vector=0, quiet=True)  # fmt: skip
    bounds = [r.drive_limit_bound_s for r in traces[("LQR", "train")]]
    assert all(b > 5.0 for b in bounds)
    for res in traces.values():
        assert [r.drive_limit_bound_s for r in res] == bounds  # the same episodes
        for r in res:
            assert r.transport_time_s >= r.drive_limit_bound_s
            assert r.time_over_bound == pytest.approx(r.transport_time_s / r.drive_limit_bound_s)
    lqr = traces[("LQR", "train")]
    assert all(r.success for r in lqr)
    for rec in records:
        assert rec["drive_limit_bound_s"] == pytest.approx(np.mean(bounds))
        assert math.isfinite(rec["time_over_bound"]) and rec["time_over_bound"] >= 1.0
        assert rec["time_over_bound_worst"] >= rec["time_over_bound"]
    json.dumps(records, allow_nan=False)


def test_arrival_tolerance_lets_a_hoist_move_arrive_before_the_bound():
    """The arrival criterion holds with the rope within 0.3 m of its target, the hoist
    still moving: the trapezoid's 10 m hoist move arrives about 1 s before the bound
    (documented; the bound ignores the tolerance)."""
    env = gym.make(TRANSPORT, randomization=HOIST_ONLY)
    res = ev.run_episode(env, make_baseline("trapezoid"), seed=1)
    env.close()
    assert res.success
    assert res.drive_limit_bound_s == pytest.approx(10.0 / 0.8 + 0.8 / 0.5)
    assert 0.5 < res.drive_limit_bound_s - res.transport_time_s < 1.2
    assert res.time_over_bound < 1.0


def test_nothing_to_move_has_a_zero_bound_and_no_ratio():
    """Start on the target: bound 0, ratio None, left out of the mean ratio; a range
    with no ratio at all shows '-'."""
    env = gym.make(TRANSPORT, randomization={**HOIST_ONLY, "rope_target": 10.0})
    res = ev.run_episode(env, make_baseline("trapezoid"), seed=1)
    env.close()
    assert res.success and res.drive_limit_bound_s == 0.0 and res.time_over_bound is None
    moved = EpisodeResult(2, True, 30.0, 0.01, 0.1, 0.0, 0.1, 300, drive_limit_bound_s=20.0,
                          time_over_bound=1.5)  # fmt: skip
    rec = summarize("p", "train", [res, moved])
    assert rec["drive_limit_bound_s"] == pytest.approx(10.0)
    assert rec["time_over_bound"] == rec["time_over_bound_worst"] == pytest.approx(1.5)
    alone = summarize("p", "train", [res])
    assert alone["drive_limit_bound_s"] == 0.0 and alone["time_over_bound"] is None
    assert "| 0.0 | - |" in markdown_table([alone])
    json.dumps([rec, alone], allow_nan=False)


def test_cli_json_and_table_carry_the_bound_and_sway_damping_has_none(capsys):
    """--json records have the fields (finite on transport, null in sway damping);
    the table shows '-' for sway damping."""
    args = ["--policies", "trapezoid", "--episodes", "1", "--ranges", "train", "--serial",
            "-q", "--env-kwargs", "max_episode_steps:50"]  # fmt: skip
    assert ev.main([*args, "--json"]) == 0
    (rec,) = json.loads(capsys.readouterr().out)
    assert rec["drive_limit_bound_s"] > 0.0 and rec["time_over_bound"] > 0.0
    assert math.isfinite(rec["time_over_bound"]) and math.isfinite(rec["time_over_bound_worst"])
    sway = [*args, "--env", "crane_env/CraneSwayDamping-v0"]
    assert ev.main([*sway, "--json"]) == 0
    (rec,) = json.loads(capsys.readouterr().out)
    assert rec["drive_limit_bound_s"] is None and rec["time_over_bound"] is None
    assert ev.main(sway) == 0
    table = capsys.readouterr().out
    assert "| bound [s] | time / bound |" in table
    assert "| - | - |" in table
