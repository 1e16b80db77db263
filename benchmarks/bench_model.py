"""Benchmarks of the compiled model, side by side with the straightforward route.

Run: ``crane-env bench [--json] [--quick]`` from a source checkout, or
``python benchmarks/bench_model.py [--quick]`` (``python -m benchmarks.bench_model``);
the figures go into the README (Benchmarks).

``crane-env bench --json`` prints one JSON object (see README, "Benchmarks"):

* ``rhs_us``: one right-hand side (generated M, B_u, k + Cholesky solve), timed
  inside compiled code; ``rhs_python_us`` the same called from Python.
* ``step_us``: one fixed integrator step (12 right-hand sides for DOP853).
* ``realtime_factor``: simulated seconds per wall second for one crane,
  stepped in 0.1 s control intervals (one Python call per interval, as an env does).
* ``batch``: the same for N cranes stepped together in one compiled call.
* ``baseline_speedup``: wall time of ``sympy.lambdify`` (numpy, with CSE) +
  ``scipy.integrate.solve_ivp`` (DOP853) reaching the same payload accuracy on
  the same manoeuvre, divided by ours.
* ``cold_start_s`` / ``warm_start_s``: a fresh process from import to the first
  simulated interval, with an empty / a filled numba cache.
* ``modal_sweep``: seconds for a sweep of 1000 operating points (rest position,
  linearisation, eigenproblem, labels, MAC tracking).
* ``env``: Gymnasium env steps per second (one env, the vector env with
  N = 64), the bare physics over the same simulated time, the env's overhead
  relative to it, and ``Pendulum-v1`` as a reference line.
* ``vector_speedup``: env steps per second of the vector env (N = 64, all
  cores) over the single env's, measured side by side in this run
  (:func:`benchmarks.bench_vector.bench_vector`, all its figures under ``vector_env``).
* ``residual_train_steps_per_s``, ``..._workers``, ``..._serial`` and
  ``..._fd_serial``: residual PPO of the shipped transport settings end to end,
  in one process with the batch on all cores (``train.py``'s default), with the
  cranes in one worker process per core, on one thread, and on one thread with
  the LQR's plan by finite differences (:func:`benchmarks.bench_vector.bench_residual_train`,
  details under ``residual_train``; ``train_steps=0``: not run, None).
* ``lqr_reset_ms`` (and ``lqr_reset_ms_fd``): the LQR's reset,
  ``benchmarks.bench_lqr.lqr_reset_ms`` (None with ``lqr_reset_note`` where that
  function is missing).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

from crane_env.model import kernels
from crane_env.model.parameters import OperatingPoint
from crane_env.model.reference import LambdifiedModel, solve_ivp_reference
from crane_env.model.simulation import BatchModel, CraneModel


@njit(cache=True)
def _repeat_rhs(variant, x, a, p, D, n):
    M = np.empty((10, 10))
    B = np.empty((10, 3))
    k = np.empty(10)
    out = np.empty(10)
    frozen = np.zeros(10, dtype=np.bool_)
    acc = 0.0
    for i in range(n):
        x[0] += 1e-12 * (i & 1)  # keep the loop from being hoisted
        kernels.accel_m(variant, x[:13], x[13:], a, p, D, frozen, M, B, k, out)
        acc += out[6]
    return acc


def _best(f, repeat: int = 5) -> float:
    """Best wall time [s] of ``repeat`` calls of ``f()``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def _manoeuvre(n: int, interval: float) -> np.ndarray:
    """Slew and trolley acceleration table [rad/s^2, m/s^2] of the comparison manoeuvre."""
    t = np.arange(n) * interval
    a = np.zeros((n, 3))
    a[:, 0] = np.where(t < 4.0, 0.02, np.where((t >= 6) & (t < 10), -0.02, 0.0))
    a[:, 1] = np.where(t < 2.0, 0.3, np.where((t >= 6) & (t < 8), -0.3, 0.0))
    return a


_START_SNIPPET = (
    "import time; t0 = time.perf_counter();"
    "from crane_env.model.simulation import CraneModel;"
    "m = CraneModel(); x = m.rest_state(); m.step(x, [0.01, 0.1, 0.0], 0.1);"
    "print(time.perf_counter() - t0)"
)


def _start_time(cache_dir: str) -> float:
    """Seconds from import to the first simulated interval, in a fresh process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", _START_SNIPPET], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def run(
    quick: bool = False, starts: bool = True, train_steps: int | None = None,
    lqr_episodes: int | None = None,
) -> dict:  # fmt: skip
    """Run all benchmarks and return the figures (see module docstring).

    ``train_steps``: transitions of each residual training run (default 2048, quick
    128 on 2 envs; 0 skips it); ``lqr_episodes``: episodes of the LQR reset timing
    (default 10, quick 2).
    """
    model = CraneModel(operating_point=OperatingPoint(600.0, 150.0, 2.0))
    x0 = model.rest_state(x_tr=30.0, l=20.0)
    a = np.array([0.01, 0.1, 0.0])
    res: dict = {"dt": model.dt, "method": model.method}

    n_rhs = 20_000 if quick else 200_000
    xw = x0.copy()
    _repeat_rhs(model.variant_index, xw, a, model.p, model.D, 10)
    res["rhs_us"] = (
        _best(lambda: _repeat_rhs(model.variant_index, xw, a, model.p, model.D, n_rhs))
        / n_rhs
        * 1e6
    )
    model.accelerations(x0, a)
    n_py = 2000
    res["rhs_python_us"] = (
        _best(lambda: [model.accelerations(x0, a) for _ in range(n_py)]) / n_py * 1e6
    )

    n_steps = 2000 if quick else 20_000
    model.step(x0, a, model.dt)
    res["step_us"] = _best(lambda: model.step(x0, a, n_steps * model.dt), 3) / n_steps * 1e6

    sim_s = 10.0 if quick else 60.0
    n_int = round(sim_s / 0.1)

    def one_crane():
        x = x0.copy()
        for _ in range(n_int):
            x, _ = model.step(x, a, 0.1)

    res["realtime_factor"] = sim_s / _best(one_crane, 3)

    res["batch"] = []
    for n in (16, 256):
        rng = np.random.default_rng(0)
        models = [
            CraneModel(model.params, OperatingPoint(rng.uniform(100, 1200), 150.0, 2.0))
            for _ in range(n)
        ]
        batch = BatchModel(models)
        X0 = np.stack([m.rest_state(x_tr=30.0, l=20.0) for m in models])
        A = np.tile(a, (n, 1))
        batch.step(X0.copy(), A, 0.1)
        n_b = max(5, round((2.0 if quick else 10.0) / 0.1 * 16 / n))

        def run_batch(batch=batch, X0=X0, A=A, n_b=n_b):
            X = X0.copy()
            for _ in range(n_b):
                batch.step(X, A, 0.1)

        wall = _best(run_batch, 3)
        res["batch"].append({"n": n, "realtime_factor": n * n_b * 0.1 / wall})

    # straightforward route at the same payload accuracy
    interval = 0.5
    t_cmp = 10.0
    table = _manoeuvre(round(t_cmp / interval), interval)
    _, x_ref = solve_ivp_reference(model, x0, table, interval, rtol=1e-12, atol=1e-13)

    def payload(X):
        return np.array([model.points(x)["payload"] for x in X])

    p_ref = payload(x_ref)
    tr = model.simulate(x0, table, t_cmp, interval)
    per = round(interval / model.dt)
    err_ours = float(np.max(np.linalg.norm(payload(tr.x[::per]) - p_ref, axis=1)))
    target = max(err_ours, 1e-6)  # [m]
    wall_ours = _best(lambda: model.simulate(x0, table, t_cmp, interval), 3)
    lam = LambdifiedModel(model, cse=True)
    lam.derivative(x0, table[0])
    for rtol in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        t0 = time.perf_counter()
        _, x_b = lam.simulate(x0, table, interval, rtol=rtol, atol=rtol * 1e-2)
        wall_b = time.perf_counter() - t0
        err_b = float(np.max(np.linalg.norm(payload(x_b) - p_ref, axis=1)))
        if err_b <= target:
            break
    res["baseline"] = {
        "route": "sympy.lambdify(numpy, cse=True) + scipy solve_ivp DOP853",
        "rtol": rtol,
        "payload_error_m": err_b,
        "wall_s": wall_b,
        "realtime_factor": t_cmp / wall_b,
    }
    res["payload_error_m"] = err_ours
    res["baseline_speedup"] = wall_b / wall_ours
    from benchmarks.bench_modal import bench_sweep

    res["modal_sweep"] = bench_sweep(100 if quick else 1000)
    res["env"] = run_env(n_steps=300 if quick else 2000, vec_steps=10 if quick else 60)
    res.update(run_agents(quick, train_steps, lqr_episodes))
    if starts:
        with tempfile.TemporaryDirectory() as d:
            res["cold_start_s"] = _start_time(d)
            res["warm_start_s"] = _start_time(d)
    return res


def run_agents(
    quick: bool = False, train_steps: int | None = None, lqr_episodes: int | None = None
) -> dict:
    """The vector env's speed-up, residual training and the LQR reset (module docstring)."""
    from benchmarks import bench_lqr
    from benchmarks.bench_vector import QUICK, bench_residual_train, bench_vector

    vec = bench_vector(**(QUICK if quick else {}))
    out: dict = {"vector_speedup": vec["vector_speedup"], "vector_env": vec}
    steps = (128 if quick else 2048) if train_steps is None else int(train_steps)
    if steps > 0:
        out.update(bench_residual_train(steps, n_envs=2 if quick else None,
                                        rounds=1 if quick else 3))  # fmt: skip
    else:
        out.update({f"residual_train_steps_per_s{k}": None
                    for k in ("", "_workers", "_serial", "_fd_serial")})  # fmt: skip
    lqr_reset_ms = getattr(bench_lqr, "lqr_reset_ms", None)
    if lqr_reset_ms is None:
        out.update(lqr_reset_ms=None, lqr_reset_ms_fd=None,
                   lqr_reset_note="benchmarks.bench_lqr has no lqr_reset_ms")  # fmt: skip
    else:
        lqr = lqr_reset_ms(lqr_episodes or (2 if quick else 10))
        out.update(lqr_reset_ms=lqr["lqr_reset_ms"], lqr_reset_ms_fd=lqr.get("lqr_reset_ms_fd"),
                   lqr_reset=lqr)  # fmt: skip
    return out


def main(
    quick: bool = False, as_json: bool = True, train_steps: int | None = None
) -> int:  # fmt: skip
    """Run the benchmarks and print the figures (one JSON object with ``as_json``)."""
    res = run(quick=quick, train_steps=train_steps)
    if as_json:
        print(json.dumps(res, indent=2, allow_nan=False))
    else:
        for k, v in res.items():
            print(f"{k:>18}: {v}")
    return 0


def run_env(n_steps: int = 1000, n_vec: int = 64, vec_steps: int = 60) -> dict:
    """Env steps per second: single env, vector env, the bare physics, and Pendulum-v1.

    All in one run on the same machine. ``overhead_fraction`` is the env's own
    per-step cost (observation, reward, bookkeeping, wrappers) relative to the
    physics over the same simulated time, within one episode; ``reset_ms`` is
    the cost of a reset (drawing the episode, building its model and modal
    basis), reported separately and also amortised over a full episode.
    """
    import gymnasium as gym

    import crane_env  # noqa: F401  (registers the envs)

    env = gym.make("crane_env/CraneTransport-v0")
    env.reset(seed=0)
    a = np.array([0.3, 0.5, 0.1], dtype=np.float32)
    for _ in range(50):
        env.step(a)

    def env_loop():
        env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            env.step(a)  # n_steps < max_episode_steps: no reset inside the timed loop
        return time.perf_counter() - t0

    def reset_loop():
        for i in range(10):
            env.reset(seed=i)

    core = env.unwrapped.core
    model = env.unwrapped.episode.model
    per = round(core.control_period / model.dt)
    x0 = env.unwrapped.episode.x.copy()
    cmd = core.command(a)

    def physics_loop():
        x = x0.copy()
        for _ in range(n_steps):
            model.advance(x, cmd, per)

    t_env = min(env_loop() for _ in range(3))
    t_phys = _best(physics_loop, 3)
    t_reset = _best(reset_loop, 2) / 10
    venv = gym.make_vec(
        "crane_env/CraneTransport-v0", num_envs=n_vec, vectorization_mode="vector_entry_point"
    )
    venv.reset(seed=0)
    A = np.tile(a, (n_vec, 1))
    venv.step(A)

    def vec_loop():
        for _ in range(vec_steps):
            venv.step(A)

    t_vec = _best(vec_loop, 3)
    pend = gym.make("Pendulum-v1")
    pend.reset(seed=0)
    pa = np.zeros(1, np.float32)

    def pend_loop():
        for _ in range(n_steps):
            pend.step(pa)

    t_pend = _best(pend_loop, 3)
    return {
        "env_steps_per_s": n_steps / t_env,
        "vector_env_steps_per_s": n_vec * vec_steps / t_vec,
        "vector_n": n_vec,
        "physics_steps_per_s": n_steps / t_phys,
        "overhead_fraction": (t_env - t_phys) / t_phys,
        "reset_ms": t_reset * 1e3,
        "reset_amortised_fraction": t_reset / (1200 * t_phys / n_steps),
        "pendulum_v1_steps_per_s": n_steps / t_pend,
        "control_period_s": core.control_period,
    }


if __name__ == "__main__":
    if __package__ in (None, ""):  # run as a script: make the package `benchmarks` importable
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main(quick="--quick" in sys.argv, as_json=True))
