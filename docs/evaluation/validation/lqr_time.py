"""Where the LQR's transport time goes (docs/evaluation/validation/README.md, third section).

    python docs/evaluation/validation/lqr_time.py            # both parts, ~3 min on one core

Part 1, the LQR in closed loop on the validation seeds 3000-3029 of each range:
when its reference ends, when the crane arrives (the start of the hold, as
``agents.evaluate.run_episode`` counts it) and the payload sway (the env's
``info["sway_m"]``) at the end of the reference.

Part 2, the reference accelerations alone, applied open loop (no feedback) on
training-range seeds 3000-3019, with reset options that fix the named draws:
the sway the reference leaves at its end.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import crane_env  # noqa: F401  (registers the envs)
from agents.baselines.lqr import LQRPolicy
from agents.policy import context_from_env

ENV = "crane_env/CraneTransport-v0"
NO_SWAY = {"initial_sway": 0.0}
FIXED_ROPE = {"rope_length": 15.0, "rope_target": 15.0}  # [m]
OPEN_LOOP_CASES = {
    "as drawn": {},
    "no initial sway": NO_SWAY,
    "no initial sway, no slewing": {**NO_SWAY, "slewing_target": 0.0},
    "no initial sway, rope fixed at 15 m": {**NO_SWAY, **FIXED_ROPE},
    "no initial sway, neither": {**NO_SWAY, "slewing_target": 0.0, **FIXED_ROPE},
}


def closed_loop(randomization: str, seeds: range) -> np.ndarray:
    """Per episode: reference end [s], arrival [s], sway at the reference end [m]."""
    env = gym.make(ENV, randomization=randomization)
    rows = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        pol = LQRPolicy()
        pol.reset(context_from_env(env))
        dt = env.unwrapped.core.control_period
        hold = env.unwrapped.core.hold_time
        n_ref, k, sway_end, success = len(pol.ref_acc), 0, float("nan"), False
        while True:
            obs, _, term, trunc, info = env.step(pol.act(obs, info))
            k += 1
            if k == n_ref:
                sway_end = info["sway_m"]
            if term or trunc:
                success = bool(info.get("success", False))
                break
        if not success:
            raise RuntimeError(f"LQR did not arrive in {randomization} episode {seed}")
        if not np.isfinite(sway_end):
            raise RuntimeError(f"episode {seed} ended before its reference ({n_ref} steps)")
        rows.append((n_ref * dt, k * dt - (hold - dt), sway_end))
    env.close()
    return np.array(rows)


def open_loop(options: dict, seeds: range) -> np.ndarray:
    """Per episode: sway [m] at the end of the reference applied without feedback."""
    env = gym.make(ENV)
    out = []
    for seed in seeds:
        env.reset(seed=seed, options=options)
        pol = LQRPolicy()
        ctx = context_from_env(env)
        pol.reset(ctx)
        a_max = np.asarray(ctx.a_max, dtype=float)
        info: dict = {}
        for a in pol.ref_acc:
            _, _, term, trunc, info = env.step((a / a_max).astype(np.float32))
            if term or trunc:
                break
        out.append(info["sway_m"])
    env.close()
    return np.array(out)


def main() -> None:
    print("| range | reference ends [s] | arrival [s] | arrival - reference end [s] "
          "mean / median / max | sway at reference end [mm] mean / max |")  # fmt: skip
    print("|---|---|---|---|---|")
    for rng in ("train", "held_out"):
        r = closed_loop(rng, range(3000, 3030))
        gap = r[:, 1] - r[:, 0]
        print(f"| {rng} | {r[:, 0].mean():.1f} | {r[:, 1].mean():.1f} | {gap.mean():.1f} / "
              f"{np.median(gap):.1f} / {gap.max():.1f} | {1e3 * r[:, 2].mean():.0f} / "
              f"{1e3 * r[:, 2].max():.0f} |")  # fmt: skip
    print()
    print("| reference applied open loop (training range, seeds 3000-3019) | "
          "sway at its end [mm] mean / max |")  # fmt: skip
    print("|---|---|")
    for name, options in OPEN_LOOP_CASES.items():
        s = open_loop(options, range(3000, 3020))
        print(f"| {name} | {1e3 * s.mean():.1f} / {1e3 * s.max():.1f} |")


if __name__ == "__main__":
    main()
