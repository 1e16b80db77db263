"""The vector env's batched rows: reward, observation and infos equal the per-row route.

The vector env evaluates the rows that integrated without failure in compiled
calls over all rows (:mod:`crane_env.envs.batch_reward`) and stacks their infos
as columns (:func:`crane_env.envs.infos.stack_columns`). Everything it returns
must be bit for bit what :meth:`TaskCore.evaluate` and :meth:`TaskCore.observe`
give row by row, and what N single envs give: on the field ranges, with resets
in the middle of a batch (some rows arrive early, the others run to the time
limit) and in both autoreset modes.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import crane_env
from crane_env.envs.infos import stack_columns, stack_infos
from crane_env.envs.vector import CraneVectorEnv, _rows, info_row
from crane_env.modal.energy import EnergyRows, ModalEnergy

TRANSPORT, SWAY = crane_env.ENV_IDS
#: Arrival after 3 steps at rest (generous tolerances): rows held still end early.
EARLY = {"position_tolerance": 100.0, "sway_tolerance": 10.0, "hold_time": 0.3,
         "reward_weights": {"arrival_sway": 2.0}}  # fmt: skip
STILL = (0, 2)  # rows given zero actions: they arrive, reset, arrive again
N, STEPS, MAX_STEPS = 4, 16, 7


def _same(a, b, path: str = "") -> None:
    """Equal values of equal types, floats and arrays bit for bit, dict keys in order."""
    assert type(a) is type(b), f"{path}: {type(a)} != {type(b)}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{path}: keys {list(a)} != {list(b)}"
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), path
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a.ravel(), b.ravel(), strict=True)):
                _same(x, y, f"{path}[{i}]")
        else:
            assert a.tobytes() == b.tobytes(), f"{path}: {a} != {b}"
    elif isinstance(a, (float, np.floating)):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _equal(a, b, path: str = "") -> None:
    """A vector env's row (numpy scalars) equals a single env's info (Python scalars):
    the same keys, floats and arrays bit for bit."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), f"{path}: {set(a) ^ set(b)}"
        for k in b:
            _equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(b, np.ndarray):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), f"{path}: {a} != {b}"
    elif isinstance(b, (bool, np.bool_)):
        assert isinstance(a, (bool, np.bool_)) and bool(a) == bool(b), path
    elif isinstance(b, (float, np.floating)):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _actions(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(-1.3, 1.3, (STEPS, N, 3))  # beyond the bounds: the clipping counts
    a[:, STILL] = 0.0
    return a.astype(np.float32)  # as a policy gives them (the single env gets the same)


def _run(venv: CraneVectorEnv, actions: np.ndarray) -> list:
    out = [venv.reset(seed=21)]
    for a in actions:
        res = venv.step(a)
        eps = [(ep.steps, ep.distance, ep.hold, ep.last_action, ep.done_reason) for ep in
               venv.episodes]  # fmt: skip
        out.append((res, eps, sorted(venv.final_episodes)))
    return out


@pytest.mark.parametrize(
    ("task", "randomization", "mode", "extra"),
    [
        ("transport", "field", AutoresetMode.NEXT_STEP, {}),
        ("transport", "field_train", AutoresetMode.SAME_STEP, {}),
        ("sway_damping", "field", AutoresetMode.SAME_STEP, {}),
        ("transport", "train", AutoresetMode.SAME_STEP, {"sensor_noise": True}),
        ("transport", "held_out", AutoresetMode.NEXT_STEP, {"full_state": True}),
    ],
)
def test_batched_rows_equal_the_per_row_route(task, randomization, mode, extra):
    """Everything a step returns (observations, rewards, flags, infos with their key
    order, dtypes and masks, final observations and infos) and the episodes' own
    bookkeeping, with the batched route and with TaskCore row by row."""
    kw = {**EARLY, **extra, "randomization": randomization, "max_episode_steps": MAX_STEPS,
          "autoreset_mode": mode}  # fmt: skip
    actions = _actions(np.random.default_rng(3))
    batched = CraneVectorEnv(N, task=task, **kw)
    per_row = CraneVectorEnv(N, task=task, **kw)
    per_row._rows.enabled = False  # every row through TaskCore.evaluate / observe
    got, ref = _run(batched, actions), _run(per_row, actions)
    _same(got, ref)
    if task == "transport":  # the test covers arrivals in the middle of a batch
        terminated = np.array([r[0][2] for r in got[1:]])
        assert terminated[:, STILL].any()
        assert (terminated.any(axis=1) & ~terminated.all(axis=1)).any()  # ends mid-batch


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_field_vector_env_equals_single_envs_through_resets(mode):
    """Row i of a field-range vector env seeded s is a single env seeded s + i: its
    observation, reward, flags and info at every step, across early arrivals and
    time limits, in both autoreset modes (the reset's info and observation where a
    single env resets)."""
    actions = _actions(np.random.default_rng(4))
    venv = CraneVectorEnv(N, task="transport", randomization="field",
                          max_episode_steps=MAX_STEPS, autoreset_mode=mode, **EARLY)  # fmt: skip
    vobs, vinfo = venv.reset(seed=30)
    steps = [venv.step(a) for a in actions]
    for i in range(N):
        env = gym.make(TRANSPORT, randomization="field", max_episode_steps=MAX_STEPS, **EARLY)
        obs, info = env.reset(seed=30 + i)
        np.testing.assert_array_equal(vobs[i], obs)
        _equal(info_row(vinfo, i), info)
        done = False
        for t, (o, r, term, trunc, inf) in enumerate(steps):
            if done and mode == AutoresetMode.NEXT_STEP:  # the vector env resets this step
                obs, info = env.reset()
                assert (r[i], term[i], trunc[i]) == (0.0, False, False)
                want_obs, want_info, done = obs, info, False
            else:
                obs, rew, s_term, s_trunc, info = env.step(actions[t, i])
                assert np.float64(r[i]).tobytes() == np.float64(rew).tobytes()
                assert (term[i], trunc[i]) == (s_term, s_trunc)
                done = s_term or s_trunc
                want_obs, want_info = obs, info
                if done and mode == AutoresetMode.SAME_STEP:
                    np.testing.assert_array_equal(inf["final_obs"][i], obs)
                    _equal(info_row(inf["final_info"], i), info, f"final_info {t}")
                    want_obs, want_info = env.reset()
                    done = False
            np.testing.assert_array_equal(o[i], want_obs)
            _equal(info_row(inf, i), want_info, f"step {t}")
    ends = np.array([s[2] | s[3] for s in steps])
    assert ends[:, STILL].sum() > ends[:, [1, 3]].sum() > 0  # early arrivals and time limits


def test_sb3_rows_equal_row_by_row_extraction():
    """The SB3 adapter's per-row infos (one pass, :func:`_rows`) are the row-by-row
    extraction's, final infos of rows that end included."""
    venv = CraneVectorEnv(N, task="transport", max_episode_steps=MAX_STEPS,
                          autoreset_mode=AutoresetMode.SAME_STEP, **EARLY)  # fmt: skip
    venv.reset(seed=5)
    ended = 0
    for a in _actions(np.random.default_rng(6)):
        *_, infos = venv.step(a)
        for part in (infos, infos.get("final_info")):
            if part is not None:
                _same(_rows(part, N), [info_row(part, i) for i in range(N)])
        ended += "final_info" in infos
    assert ended >= 2


def _values(n_keys: int, rng: np.random.Generator) -> dict:
    kinds = [lambda: bool(rng.integers(2)), lambda: float(rng.normal()),
             lambda: rng.normal(size=2), lambda: str(rng.integers(9)),
             lambda: int(rng.integers(5))]  # fmt: skip
    return {f"k{j}": kinds[j % len(kinds)] for j in range(n_keys)}


def test_stack_columns_equals_stack_infos_of_the_rows():
    """Random mixes of column rows (with optional keys and a nested dict) and dict rows
    (other keys, other orders, nested dicts): the columns stack to what the rows as
    dicts stack to, key order, dtypes and masks included."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 7))
        make = _values(6, rng)
        kinds = rng.integers(0, 3, n)  # 0: empty, 1: column row, 2: dict row
        col_rows = kinds == 1
        names = list(make)
        optional = {k: rng.random(n) < 0.5 for k in rng.choice(names, 2, replace=False)}
        columns: dict = {}
        for k in names:
            vals = [make[k]() for _ in range(n)]
            arr = np.empty(n, dtype=object) if isinstance(vals[0], str) else None
            if arr is not None:
                arr[:] = vals
            else:
                arr = np.array(vals)
            columns[k] = (arr, optional.get(k))
        columns["nested"] = {"a": (rng.normal(size=n), None), "b": (rng.normal(size=n), None)}
        rows: list[dict] = []
        dict_rows = {}
        for i in range(n):
            if kinds[i] == 1:
                row = {}
                for k, c in columns.items():
                    if isinstance(c, dict):
                        row[k] = {s: c2[0][i] for s, c2 in c.items()}
                    elif c[1] is None or c[1][i]:
                        row[k] = c[0][i]
                rows.append(row)
            elif kinds[i] == 2:
                keys = list(rng.permutation(names))[: int(rng.integers(0, len(names) + 1))]
                row = {k: make[k]() for k in keys}
                if rng.random() < 0.5:
                    row["nested"] = {"b": float(rng.normal()), "c": True}
                if rng.random() < 0.3:
                    row["extra"] = "x"
                rows.append(row)
                dict_rows[i] = row
            else:
                rows.append({})
        if not any(rows):
            continue
        _same(stack_columns(n, columns, col_rows, dict_rows), stack_infos(rows))


def test_energy_rows_equal_modal_energy_groups():
    """One compiled call over rows with their own bases (base and extended variants,
    other grid sizes: the tables grow) gives each row what its ModalEnergy gives."""
    from crane_env.envs.core import TaskCore

    rng = np.random.default_rng(2)
    cores = [TaskCore("transport", randomization=r, modal_grid=g)
             for r, g in (("train", (8, 8)), ("field", (8, 8)), ("train", (4, 6)))]  # fmt: skip
    episodes = [c.new_episode(np.random.default_rng(s)) for s, c in enumerate(cores)]
    episodes.append(cores[1].new_episode(np.random.default_rng(9)))
    n_x = max(ep.model.n_x for ep in episodes)
    table = EnergyRows(len(episodes))
    for i, ep in enumerate(episodes):
        table.set_row(i, ep.energy)
    X = np.zeros((len(episodes), n_x))
    for _ in range(20):
        for i, ep in enumerate(episodes):
            x = ep.model.rest_state(x_tr=rng.uniform(0, 45), l=rng.uniform(1, 40))
            x[: ep.model.n_x] += rng.normal(size=ep.model.n_x) * 0.02
            X[i, : ep.model.n_x] = x
        rows = np.flatnonzero(rng.random(len(episodes)) < 0.8)
        out = table.groups(X, rows)
        for i in rows:
            ep = episodes[i]
            assert isinstance(ep.energy, ModalEnergy)
            want = np.array(ep.energy.groups(X[i, : ep.model.n_x]))
            assert out[i].tobytes() == want.tobytes()


def test_seed_next_and_park_control_single_rows():
    """``seed_next`` makes a row's next episode the single env's ``reset(seed=...)``;
    a parked row stays done with its last episode and no new one; ``reset`` runs it again."""
    venv = CraneVectorEnv(2, max_episode_steps=3, **EARLY)
    venv.reset(seed=0)
    venv.seed_next(1, 77)
    for _ in range(4):  # the rows end at the step limit, the next step resets them
        venv.step(np.zeros((2, 3)))
    single = gym.make(TRANSPORT, **EARLY).unwrapped
    single.reset(seed=77)
    np.testing.assert_array_equal(venv.episodes[1].x, single.episode.x)
    np.testing.assert_array_equal(venv.episodes[1].target, single.episode.target)
    venv.park(0)
    ep = venv.episodes[0]
    x_parked = ep.x.copy()
    for _ in range(8):
        *_, infos = venv.step(np.ones((2, 3)))
        assert venv.episodes[0] is ep and venv.parked[0]
    np.testing.assert_array_equal(venv.episodes[0].x, x_parked)  # not integrated while parked
    assert 0.0 <= venv.payload_sway(1) < 10.0
    venv.reset(seed=1)
    assert not venv.parked.any() and venv.episodes[0] is not ep
    same_step = CraneVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, **EARLY)
    with pytest.raises(ValueError, match="NEXT_STEP"):  # a finished row resets in its step
        same_step.park(0)
