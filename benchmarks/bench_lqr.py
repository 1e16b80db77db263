"""Cost of the LQR's reset with the reference planned on the nonlinear model, side by side.

Run: ``python benchmarks/bench_lqr.py [N]`` (N training-range episodes of
CraneTransport-v0, seeds 3000...; default 20). For each episode, in the same
process, on the same context and interleaved: one env reset,
``LQRPolicy(nonlinear_reference=False).reset`` (the linear design's reference),
``LQRPolicy().reset`` (the plan by Broyden's iteration,
:func:`agents.baselines.planning.plan_reference`), ``LQRPolicy(plan_method="fd")
.reset`` (the plan by the chord iteration with the finite-difference Jacobian on
the model's own integrator), both plans alone, and with ``--episodes`` a whole LQR
episode. One BLAS thread, as the command lines run the policies
(:func:`agents.runs.command_threads`). Prints a Markdown table of medians [ms].

:func:`lqr_reset_ms` is the entry point for ``crane-env bench --json``.
"""

from __future__ import annotations

import statistics
import sys
import time

import gymnasium as gym

import crane_env  # noqa: F401  (registers the envs)
from agents.baselines.lqr import LQRPolicy
from agents.baselines.planning import plan_reference
from agents.evaluate import run_episode
from agents.policy import context_from_env
from crane_env.util.threads import blas_threads

ROWS = {
    "env_reset_ms": "env reset",
    "lqr_reset_ms_linear": "LQR reset, linear reference",
    "lqr_reset_ms": "LQR reset, planned reference (Broyden)",
    "lqr_reset_ms_fd": "LQR reset, planned reference (finite-difference chord)",
    "lqr_reset_cpu_ms": "LQR reset, planned reference (Broyden), CPU time of all threads",
    "lqr_reset_cpu_ms_fd": "LQR reset, planned reference (finite-difference chord), CPU time",
    "plan_ms": "plan alone (Broyden)",
    "plan_ms_fd": "plan alone (finite-difference chord)",
    "episode_ms": "LQR episode, planned reference (wall)",
    "iterations": "iterations (Broyden)",
    "iterations_fd": "iterations (finite-difference chord)",
}


def _ms(f, *args, **kwargs) -> tuple[float, object]:
    """Wall time [ms] of one call ``f(*args, **kwargs)``, and its result."""
    t0 = time.perf_counter()
    out = f(*args, **kwargs)
    return 1e3 * (time.perf_counter() - t0), out


def _wall_cpu_ms(f, *args) -> tuple[float, float]:
    """Wall time and CPU time of the process (all its threads) [ms] of one call ``f(*args)``."""
    c0, t0 = time.process_time(), time.perf_counter()
    f(*args)
    return 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0)


def lqr_reset_ms(n: int = 20, episodes: bool = False, first_seed: int = 3000) -> dict[str, float]:
    """Medians over ``n`` training-range episodes (seeds ``first_seed`` ...): wall times [ms]
    and iteration counts, keys of :data:`ROWS`.

    ``lqr_reset_ms`` is the LQR's reset with the plan by Broyden's iteration (the
    default), ``lqr_reset_ms_fd`` the same reset with the finite-difference chord
    iteration, timed alternately on the same contexts; ``lqr_reset_cpu_ms(_fd)`` the
    CPU time of the same calls, the plan's worker thread included (on a busy machine
    the wall time is about this; on two free cores less). About 1 s per episode, most
    of it the chord iteration; ``episodes``: also a whole LQR episode (``episode_ms``,
    about 0.5 s each).
    """
    env = gym.make("crane_env/CraneTransport-v0")
    rows: dict[str, list[float]] = {k: [] for k in ROWS if episodes or k != "episode_ms"}
    with blas_threads(1):
        env.reset(seed=first_seed)
        LQRPolicy().reset(context_from_env(env))  # compiles or loads the rollout kernels
        for seed in range(first_seed, first_seed + n):
            rows["env_reset_ms"].append(_ms(env.reset, seed=seed)[0])
            ctx = context_from_env(env)
            lin = LQRPolicy(nonlinear_reference=False)
            rows["lqr_reset_ms_linear"].append(_ms(lin.reset, ctx)[0])
            for key, method in (("", "broyden"), ("_fd", "fd")):
                wall, cpu = _wall_cpu_ms(LQRPolicy(plan_method=method).reset, ctx)
                rows["lqr_reset_ms" + key].append(wall)
                rows["lqr_reset_cpu_ms" + key].append(cpu)
                ms, plan = _ms(plan_reference, ctx.model, ctx.start, ctx.target, lin.ref_acc,
                               ctx.control_period, ctx.a_max, ctx.v_max, method=method)  # fmt: skip
                rows["plan_ms" + key].append(ms)
                rows["iterations" + key].append(plan.iterations)
            if episodes:
                rows["episode_ms"].append(_ms(run_episode, env, LQRPolicy(), seed)[0])
    return {k: float(statistics.median(v)) for k, v in rows.items()}


def main(n: int = 20, episodes: bool = False) -> dict[str, float]:
    """Time the resets (and episodes) on ``n`` episodes; print the table, return the medians."""
    out = lqr_reset_ms(n, episodes)
    print(f"| median over {n} training-range episodes (seeds 3000-{2999 + n}) | ms |")
    print("|---|---|")
    for k, v in out.items():
        print(f"| {ROWS[k]} | {v:g} |" if k.startswith("iter") else f"| {ROWS[k]} | {v:.1f} |")
    return out


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(int(args[0]) if args else 20, episodes="--episodes" in sys.argv)
