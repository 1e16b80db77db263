"""Env steps per second of the vector env against the single env, for 1 and 2 threads.

Run: ``python benchmarks/bench_vector.py [--quick] [--train]`` from a source checkout
(``python -m benchmarks.bench_vector``); prints one JSON object:

* ``single_env_steps_per_s``: ``gymnasium.make("crane_env/CraneTransport-v0")``,
  random actions.
* ``vector``: per thread count, env steps per second of
  ``gymnasium.make_vec(..., num_envs=64, vectorization_mode="vector_entry_point")``
  with random actions (``env_steps_per_s``, ``step_ms`` per vector step) and its
  ratio to the single env (``speedup_over_single``).
* ``vector_speedup``: the vector env on all cores (:func:`kernels.max_threads`)
  over the single env.
* ``batch_physics``: the bare batch physics of the same 64 cranes (their
  models, states and commands, one control period per call), crane steps per
  second: :func:`kernels.integrate_batch_serial` and, per thread count,
  :func:`kernels.integrate_batch`; ``observe_ms`` one
  :func:`kernels.observe_batch` (serial) of the 64 states.
* ``amdahl``: the decomposition below, with the measured parts.

:func:`bench_residual_train` (``--train``, and ``crane-env bench --json``) times
the residual PPO of the shipped transport settings end to end: in one process
with the batch on all cores (``train.py``'s default), with the cranes in one
worker process per core, on one thread, and on one thread with the LQR's plan
by finite differences (``residual_train_steps_per_s``, ``..._workers``,
``..._serial`` and ``..._fd_serial``).

All figures come from one process and one run; the measurements of the single
env, the vector env at each thread count and the physics are interleaved in
``rounds`` and the best round of each is kept, which evens out the load of a
shared machine. The timed steps stay within episodes (the vector env's rows
all start together and run 1200 steps); resets, about 28 ms each, are not timed.

Scaling law on paper
--------------------
One vector step of N envs costs

    T(p) = T_s + T_par / p,

with ``T_s`` the serial part (the Python env logic per row: action scaling,
the episode bookkeeping, the observation's noise and scaling, the reward,
the infos, the autoresets, and the compiled points and IMU signals,
:func:`kernels.observe_batch`, about 0.5 us a row) and ``T_par`` the part the
kernels spread over ``p`` threads (the physics, :func:`kernels.integrate_batch`
or :func:`kernels.integrate_batch_lagged`). With the parallel fraction
``f = T_par / T(1)``, Amdahl's law gives the vector env's speedup over its own
one-thread rate, ``S(p) = 1 / ((1 - f) + f / p)``, bounded by ``1 / (1 - f)``
however many cores; its rate over the single env's is ``S(p)`` times the
one-thread ratio (about 1: on one thread a row of the vector env costs what a
single env step costs). ``amdahl`` reports ``T_s`` (``serial_ms``: ``T(1)``
minus the bare physics on one thread), ``T_par`` (``parallel_ms``),
``f``, ``S(p)`` predicted for p = 2, 4, 8, 16 and its limit, the measured
``S(2)``, and the predicted ``vector_speedup`` for those core counts. The
figures assume the cranes divide evenly over the threads (N a multiple of
p; each crane's cost is about the same) and the cores are free; the Python
part, ``T_s``, grows with N like the parallel part, so ``f`` does not depend
on N once N is much larger than p.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np

import crane_env  # noqa: F401  (registers the envs)
from crane_env.model import kernels
from crane_env.model.batch import BatchModel

ENV_ID = "crane_env/CraneTransport-v0"


def _timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def _amdahl(p: int, f: float) -> float:
    return 1.0 / ((1.0 - f) + f / p)


def bench_vector(
    n_envs: int = 64,
    n_steps: int = 100,
    threads: tuple[int, ...] = (1, 2),
    n_single: int = 1000,
    rounds: int = 3,
    seed: int = 0,
) -> dict:
    """Vector env against single env, 1 and 2 threads side by side (module docstring).

    ``n_steps`` vector steps (``n_envs * n_steps`` env steps) per timed window
    and thread count, ``n_single`` single-env steps per window, ``rounds``
    interleaved rounds (best kept). Thread counts above :func:`kernels.max_threads`
    are left out. Returns the figures as a JSON-ready dict.
    """
    threads = tuple(t for t in threads if 1 <= t <= kernels.max_threads())
    rng = np.random.default_rng(seed)
    env = gym.make(ENV_ID)
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point")
    max_steps = env.spec.max_episode_steps
    if n_single >= max_steps or n_steps >= max_steps:
        raise ValueError(f"timed windows must be shorter than an episode ({max_steps} steps)")
    single_actions = rng.uniform(-1, 1, (n_single, 3)).astype(np.float32)
    vec_actions = rng.uniform(-1, 1, (n_steps, n_envs, 3)).astype(np.float32)

    venv.reset(seed=seed)
    inner = venv.unwrapped
    for a in vec_actions[:5]:  # warm-up (compiles if the cache is cold)
        venv.step(a)
    used = 5

    def single_window() -> float:
        env.reset(seed=seed)
        env.step(single_actions[0])

        def loop():
            for a in single_actions:
                env.step(a)

        return _timed(loop)

    def vec_window(t: int) -> float:
        nonlocal used
        if used + n_steps >= max_steps:
            venv.reset(seed=seed)
            used = 0
        used += n_steps

        def loop():
            for a in vec_actions:
                venv.step(a)

        with kernels.use_threads(t):
            return _timed(loop)

    # the bare physics and observation of the same cranes, states and commands
    models = [ep.model for ep in inner.episodes]
    batch = BatchModel(models)
    X0 = np.ascontiguousarray(inner.X.copy())
    cmds = np.ascontiguousarray(np.clip(vec_actions, -1, 1) * inner.core.a_max, dtype=np.float64)
    S = np.ascontiguousarray(np.tile(inner.core.imu, (n_envs, 1)))
    pts, sens = np.zeros((n_envs, 3, 6)), np.zeros((n_envs, 12))
    args = (batch.variant_index, batch.P, batch.D, batch.F, batch.lim, batch.dt)

    def physics_window(kernel, t: int) -> float:
        X = X0.copy()
        applied = np.zeros((n_envs, 3))
        status, n_sat = np.zeros(n_envs, np.int64), np.zeros(n_envs, np.int64)
        v, P, D, F, lim, dt = args

        def loop():
            for A in cmds:
                kernel(v, X, A, P, D, F, lim, dt, inner.n_substeps, applied, status, n_sat,
                       batch.tab_a, batch.tab_b)  # fmt: skip

        with kernels.use_threads(t):
            return _timed(loop)

    def observe_window() -> float:
        def loop():
            for _ in range(n_steps):
                kernels.observe_batch(batch.variant_index, X0, batch.P, S, pts, sens)

        return _timed(loop)

    best: dict[str, float] = {}

    def keep(key: str, t: float) -> None:
        best[key] = min(best.get(key, np.inf), t)

    physics_window(kernels.integrate_batch, threads[-1])  # warm-up
    for _ in range(rounds):
        keep("single", single_window())
        for t in threads:
            keep(f"vec{t}", vec_window(t))
        keep("phys_serial", physics_window(kernels.integrate_batch_serial, 1))
        for t in threads:
            keep(f"phys{t}", physics_window(kernels.integrate_batch, t))
        keep("observe", observe_window())
    env.close()
    venv.close()

    single_rate = n_single / best["single"]
    vector = {
        str(t): {
            "env_steps_per_s": n_envs * n_steps / best[f"vec{t}"],
            "step_ms": best[f"vec{t}"] / n_steps * 1e3,
            "speedup_over_single": n_envs * n_steps / best[f"vec{t}"] / single_rate,
        }
        for t in threads
    }
    physics = {
        "serial_steps_per_s": n_envs * n_steps / best["phys_serial"],
        "parallel_steps_per_s": {
            str(t): n_envs * n_steps / best[f"phys{t}"] for t in threads
        },
        "parallel_speedup": best["phys_serial"] / best[f"phys{threads[-1]}"],
        "observe_ms": best["observe"] / n_steps * 1e3,
    }
    # Amdahl: T(1) = T_s + T_par; T_par = the physics on one thread
    t1 = best[f"vec{threads[0]}"] / n_steps if threads[0] == 1 else None
    amdahl: dict = {}
    if t1 is not None:
        # the same one-thread work twice (serial kernel, parallel kernel on one thread)
        t_phys = min(best["phys_serial"], best.get("phys1", np.inf))
        t_par = t_phys / n_steps
        f = min(t_par / t1, 1.0)
        ratio1 = vector["1"]["speedup_over_single"]
        amdahl = {
            "vector_step_ms_1_thread": t1 * 1e3,
            "serial_ms": (t1 - t_par) * 1e3,
            "parallel_ms": t_par * 1e3,
            "parallel_fraction": f,
            "predicted_speedup": {str(p): _amdahl(p, f) for p in (2, 4, 8, 16)},
            "speedup_limit": 1.0 / (1.0 - f) if f < 1.0 else None,
            "predicted_vector_speedup": {str(p): ratio1 * _amdahl(p, f) for p in (2, 4, 8, 16)},
        }
        if "2" in vector:
            amdahl["measured_speedup_2"] = best["vec1"] / best["vec2"]
    all_cores = str(max(threads))
    return {
        "env_id": ENV_ID,
        "n_envs": n_envs,
        "threads": list(threads),
        "max_threads": kernels.max_threads(),
        "threading_layer": numba.threading_layer(),
        "single_env_steps_per_s": single_rate,
        "vector": vector,
        "vector_speedup": vector[all_cores]["env_steps_per_s"] / single_rate,
        "vector_speedup_threads": int(all_cores),
        "batch_physics": physics,
        "amdahl": amdahl,
        "rounds": rounds,
        "n_steps": n_steps,
        "n_single": n_single,
    }


#: ``bench_vector`` keyword arguments of a quick run.
QUICK = {"n_steps": 20, "n_single": 200, "rounds": 1}


def bench_residual_train(
    steps: int = 2048, n_envs: int | None = None, seed: int = 0, rounds: int = 3
) -> dict:
    """Residual PPO on the LQR, end to end, on four routes side by side.

    The shipped transport settings (``agents/hyperparams/ppo.yml``: residual block,
    env kwargs, network, ``n_envs``, learning rate, epochs, minibatch, KL stop), as
    :func:`agents.train.train` builds them (the vector env in the residual wrapper and
    ``VecNormalize``, one torch thread, one BLAS thread), with ``n_steps`` shortened so
    that the run is one rollout of ``steps`` transitions and one update. Timed:
    ``model.learn`` (the first reset with its LQR designs, the rollout, the update) on

    * ``threads``: ``train.py``'s default, one process, the batch kernels on all cores
      (:func:`kernels.max_threads`);
    * ``workers``: the cranes in one worker process per usable core
      (:class:`agents.sharded.ShardedVecEnv`, ``train.py --workers 0``; their start-up
      and kernel loading before the timing, as the in-process routes' warm-up);
    * ``serial``: one process inside :func:`kernels.use_threads` ``(1)``;
    * ``fd_serial``: the route without the cheap plan, one thread and the LQR's
      reference planned by finite differences on the nonlinear model
      (``plan_method="fd"``; the references differ within the plan's tolerance).

    Same seed throughout, so the first three give the same episodes and updates bit
    for bit. The routes run in turn ``rounds`` times and each keeps its fastest run,
    so that no route carries the machine's warm-up. ``n_envs`` overrides the
    settings' (quick runs).
    """
    import torch
    from stable_baselines3 import PPO

    from agents.runs import command_threads, load_hyperparams
    from agents.sharded import usable_cores
    from agents.train import make_env

    hp = load_hyperparams("ppo", ENV_ID)
    n_envs = int(n_envs or hp.pop("n_envs"))
    hp.pop("n_envs", None)
    for key in ("n_timesteps", "eval_freq", "eval_episodes", "save_freq"):
        hp.pop(key, None)
    normalize, env_kwargs = hp.pop("normalize"), hp.pop("env_kwargs", None) or {}
    residual, policy = hp.pop("residual"), hp.pop("policy", "MlpPolicy")
    hp["n_steps"] = max(steps // n_envs, 1)
    hp["batch_size"] = min(int(hp["batch_size"]), hp["n_steps"] * n_envs)
    gamma = float(hp.get("gamma", 0.99))
    workers = min(usable_cores(), n_envs)
    # route -> (worker processes, kernel threads in this process)
    routes = {"threads": (1, kernels.max_threads()), "workers": (workers, 1),
              "serial": (1, 1), "fd_serial": (1, 1)}  # fmt: skip
    wall: dict[str, float] = {}
    with command_threads():
        torch.set_num_threads(1)
        warm = make_env(ENV_ID, 1, seed, env_kwargs, normalize, residual=residual, gamma=gamma)
        warm.reset()  # loads the kernels and torch before the timed runs
        warm.step(np.zeros((1, 3), np.float32))
        warm.close()
        for _ in range(max(int(rounds), 1)):
            for name, (procs, t) in routes.items():
                venv = make_env(ENV_ID, n_envs, seed, env_kwargs, normalize, residual=residual,
                                gamma=gamma, workers=procs, warm_up=True)  # fmt: skip
                if name == "fd_serial":  # the route before the cheap plan: finite differences
                    for c in _residual_controllers(venv):
                        c.base.plan_method = "fd"
                model = PPO(policy, venv, seed=seed, device="cpu", verbose=0, **hp)
                with kernels.use_threads(t):
                    w = _timed(lambda model=model: model.learn(total_timesteps=steps))
                wall[name] = min(w, wall.get(name, np.inf))
                done = int(model.num_timesteps)
                venv.close()
    return {
        "residual_train_steps_per_s": done / wall["threads"],
        "residual_train_steps_per_s_workers": done / wall["workers"],
        "residual_train_steps_per_s_serial": done / wall["serial"],
        "residual_train_steps_per_s_fd_serial": done / wall["fd_serial"],
        "residual_train": {
            "env_id": ENV_ID,
            "residual": residual,
            "steps": done,
            "n_envs": n_envs,
            "n_steps": hp["n_steps"],
            "batch_size": hp["batch_size"],
            "n_epochs": hp.get("n_epochs"),
            "workers": workers,
            "threads": {name: t for name, (_, t) in routes.items()},
            "rounds": max(int(rounds), 1),
            "wall_s": wall,
            "parallel_speedup": wall["serial"] / wall["threads"],
            "workers_speedup": wall["serial"] / wall["workers"],
            "speedup_over_fd_serial": wall["fd_serial"] / wall["threads"],
        },
    }


def _residual_controllers(venv) -> list:
    """The per-crane controllers of the residual wrapper inside ``venv``'s wrappers."""
    v = venv
    while not hasattr(v, "controllers"):
        v = v.venv
    return v.controllers


def main(quick: bool = False, train: bool = False) -> int:
    """Run :func:`bench_vector` (and with ``train`` :func:`bench_residual_train`); print JSON."""
    res = bench_vector(**(QUICK if quick else {}))
    if train:
        quick_run = {"steps": 128, "n_envs": 2, "rounds": 1}
        res.update(bench_residual_train(**(quick_run if quick else {})))
    print(json.dumps(res, indent=2, allow_nan=False))
    return 0


if __name__ == "__main__":
    if __package__ in (None, ""):  # run as a script: make the package `benchmarks` importable
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main(quick="--quick" in sys.argv, train="--train" in sys.argv))
