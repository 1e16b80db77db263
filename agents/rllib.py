"""RLlib backend: ``train.py --engine rllib`` (PPO) and the :class:`RLlibPolicy` adapter.

The run folder has the layout of the stable-baselines3 runs
(:mod:`agents.train`), under ``<log-folder>/ppo_rllib/<EnvName>_<seed>[-k]``:

* ``config.yml`` (hyperparameters used, with ``engine: rllib``), ``args.yml``,
  ``command.txt``;
* ``checkpoints/ckpt-<steps>/`` full RLlib algorithm checkpoints (written to a
  temporary folder, then renamed) and ``checkpoints/last.json``, the pointer
  replaced atomically (``--resume`` continues from it);
* ``best_module/`` (RLModule + ``obs_filter.npz``, the observation
  normalisation) from the periodic deterministic evaluation on the held-out
  range, its history in ``eval/evaluations.npz`` (as SB3's ``EvalCallback``);
* ``final_module/`` the same at the end; ``training.json``.

``python -m agents.evaluate --run FOLDER`` loads ``best_module`` (else
``final_module``) with :class:`RLlibPolicy`: deterministic actions (the mean
of the Gaussian) computed with torch in the calling process; Ray need not be
running for that.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.runs import (
    HYPERPARAMS,
    apply_overrides,
    checkpoint_pointer,
    checkpoint_set,
    env_kwargs_of,
    load_hyperparams,
    load_yaml,
    parse_env_kwargs,
    record_run,
    run_config,
    run_folder,
    staged_dir,
)
from crane_env.util.atomic import atomic_write_bytes, atomic_write_text
from crane_env.util.raytools import connect, require_ray

ENV_NAME = "crane_env_rllib"  # RLlib registry name of the env creator
FILTER_FILE = "obs_filter.npz"
_FIXED = ("n_timesteps", "num_env_runners", "num_envs_per_env_runner", "normalize",
          "env_kwargs", "eval_freq", "eval_episodes", "save_freq", "model",
          "rollout_fragment_length", "engine", "algo")  # fmt: skip


def env_creator(env_config: dict) -> Any:
    """RLlib env creator: ``gymnasium.make(env_config["env_id"], **rest)`` (registers the envs)."""
    import gymnasium as gym

    import crane_env  # noqa: F401  (registers the ids in the worker process)

    cfg = dict(env_config)
    env_id = cfg.pop("env_id")
    return gym.make(env_id, **cfg)


def _mean_std_filter() -> Any:
    """Env-to-module connector factory: RLlib's running mean/std observation filter."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return lambda env, spaces=None, device=None: MeanStdFilter(clip_by_value=10.0)


def build_config(env_id: str, seed: int, config: dict) -> Any:
    """The ``PPOConfig`` of a run ``config`` (as written to ``config.yml``)."""
    require_ray("train.py --engine rllib", "ray.rllib")
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, env_creator)
    training = {k: v for k, v in config.items() if k not in _FIXED}
    env_config = {"env_id": env_id, **config["env_kwargs"]}
    env_config.setdefault("randomization", "train")
    runner_kwargs: dict[str, Any] = {
        "num_env_runners": int(config["num_env_runners"]),
        "num_envs_per_env_runner": int(config["num_envs_per_env_runner"]),
        "rollout_fragment_length": config.get("rollout_fragment_length", "auto"),
        "num_cpus_per_env_runner": 1,
    }
    if config["normalize"]:
        runner_kwargs["env_to_module_connector"] = _mean_std_filter()
    cfg = (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(**runner_kwargs)
        .learners(num_learners=0)
        .training(**training)
        .rl_module(model_config=dict(config.get("model") or {}))
        .debugging(seed=int(seed), log_level="ERROR")
        .reporting(min_sample_timesteps_per_iteration=0)
    )
    return cfg


def _find_filter(env_runner) -> Any | None:
    """The MeanStdFilter connector of a (local) env runner, or None."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    pipe = getattr(env_runner, "_env_to_module", None)
    stack = [pipe] if pipe is not None else []
    while stack:
        c = stack.pop()
        if isinstance(c, MeanStdFilter):
            return c
        stack.extend(getattr(c, "connectors", []) or [])
    return None


def filter_stats(algo) -> dict[str, np.ndarray] | None:
    """Observation mean / std / clip of the algorithm's MeanStdFilter (merged over runners)."""
    from ray.rllib.utils.filter import RunningStat

    f = _find_filter(algo.env_runner)
    if f is None:
        return None
    state = f.get_state()  # {agent id: filter state}; single-agent: the key None
    agent = state[None] if None in state else next(iter(state.values()))
    stats = [RunningStat.from_state(s) for s in agent["running_stats"]]
    if len(stats) != 1:
        raise ValueError(f"MeanStdFilter of {len(stats)} observation components; "
                         "the crane envs have one Box observation")  # fmt: skip
    rs = stats[0]
    return {
        "mean": np.asarray(rs.mean, dtype=np.float64),
        "std": np.asarray(rs.std, dtype=np.float64),
        "clip": np.float64(agent["clip_by_value"] or 0.0),
        "eps": np.float64(1e-8),  # RLlib's SMALL_NUMBER
    }


def save_policy(algo, target: Path) -> None:
    """RLModule + observation filter into ``target`` (atomically: temp folder, rename)."""
    with staged_dir(target) as tmp:
        algo.get_module().save_to_path(str((tmp / "module").resolve()))
        stats = filter_stats(algo)
        if stats is not None:
            np.savez(tmp / FILTER_FILE, **stats)


def save_checkpoint(algo, folder: Path, num_timesteps: int) -> Path:
    """Full algorithm checkpoint ``ckpt-<steps>`` and the ``last.json`` pointer (atomic)."""
    with checkpoint_set(folder, num_timesteps) as tmp:
        algo.save_to_path(str(tmp.resolve()))
    return folder / f"ckpt-{num_timesteps}"


def last_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """(checkpoint folder, step count) of the newest consistent RLlib checkpoint, or None."""
    ptr = checkpoint_pointer(folder)
    if ptr is None or not (ptr[0] / "rllib_checkpoint.json").exists():
        return None
    return ptr


def save_history(path: Path, timesteps: list, results: list, lengths: list) -> None:
    """``eval/evaluations.npz`` in the layout of SB3's ``EvalCallback`` (atomically)."""
    buf = io.BytesIO()
    np.savez(buf, timesteps=np.array(timesteps), results=np.array(results),
             ep_lengths=np.array(lengths))  # fmt: skip
    atomic_write_bytes(path, buf.getvalue())


class RLlibPolicy:
    """A trained RLlib PPO policy from a run folder (RLModule + observation filter).

    ``which="best"`` takes ``best_module/`` if present, else ``final_module/``.
    Deterministic actions: the distribution's deterministic sample (the mean).
    """

    def __init__(
        self, folder: str | os.PathLike, name: str | None = None, which: str = "best"
    ) -> None:
        folder = Path(folder)
        order = ("best_module", "final_module") if which == "best" else ("final_module",)
        path = next((folder / p for p in order if (folder / p / "module").exists()), None)
        if path is None:
            raise FileNotFoundError(f"no best_module/ or final_module/ in {folder}")
        require_ray("loading an RLlib policy", "ray.rllib")
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        self.path = path
        self.module = RLModule.from_checkpoint(str((path / "module").resolve()))
        self.module.eval()
        self._torch = torch
        self._dist = self.module.get_inference_action_dist_cls()
        self.stats = None
        if (path / FILTER_FILE).exists():
            with np.load(path / FILTER_FILE) as z:
                self.stats = {k: z[k] for k in z.files}
        self.env_kwargs = env_kwargs_of(run_config(folder))
        self.name = name or f"ppo_rllib:{folder.name}"

    def __getstate__(self) -> dict:  # shipped to Ray workers: torch module pickles as is
        d = dict(self.__dict__)
        d.pop("_torch", None)
        return d

    def __setstate__(self, d: dict) -> None:
        import torch

        self.__dict__.update(d)
        self._torch = torch

    def reset(self, context) -> None:  # noqa: D102 - RL policies ignore the context
        pass

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the module saw it in training (MeanStdFilter, clipped)."""
        o = np.asarray(obs, dtype=np.float64)
        s = self.stats
        if s is None:
            return o
        o = (o - s["mean"]) / (s["std"] + s["eps"])
        if float(s["clip"]) > 0:
            o = np.clip(o, -float(s["clip"]), float(s["clip"]))
        return o

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """Deterministic action in [-1, 1]^3."""
        torch = self._torch
        o = torch.from_numpy(self.normalise(obs).astype(np.float32)[None])
        with torch.no_grad():
            out = self.module.forward_inference({"obs": o})
            dist = self._dist.from_logits(out["action_dist_inputs"])
            a = dist.to_deterministic().sample()
        return np.clip(a.numpy()[0].astype(np.float32), -1.0, 1.0)


def evaluate_module(policy: RLlibPolicy, env_id: str, env_kwargs: dict, episodes: int,
                    seed: int) -> tuple[list[float], list[int]]:  # fmt: skip
    """Returns and lengths of ``episodes`` deterministic held-out episodes (EvalCallback-like)."""
    import gymnasium as gym

    import crane_env  # noqa: F401

    kw = dict(env_kwargs)
    kw["randomization"] = "held_out"
    env = gym.make(env_id, **kw)
    rets, lens = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, n = 0.0, 0
        while True:
            obs, r, term, trunc, info = env.step(policy.act(obs, info))
            total += float(r)
            n += 1
            if term or trunc:
                break
        rets.append(total)
        lens.append(n)
    env.close()
    return rets, lens


class _LivePolicy(RLlibPolicy):
    """:class:`RLlibPolicy` around the algorithm being trained (for the periodic evaluation)."""

    def __init__(self, algo) -> None:  # noqa: D107 - no files involved
        import torch

        self.module = algo.get_module()
        self._torch = torch
        self._dist = self.module.get_inference_action_dist_cls()
        self.stats = filter_stats(algo)
        self.name = "live"
        self.env_kwargs = {}


def train_rllib(args: argparse.Namespace, argv: list[str]) -> Path:
    """One (or a resumed) RLlib PPO run in the SB3 run-folder layout; returns its folder."""
    import crane_env

    if args.env not in crane_env.ENV_IDS:
        raise ValueError(f"unknown env {args.env!r}; registered: {', '.join(crane_env.ENV_IDS)}")
    if args.algo != "ppo":
        raise ValueError(f"--engine rllib trains ppo only, not {args.algo!r}")
    require_ray("train.py --engine rllib", "ray.rllib")
    folder = run_folder(args.log_folder, "ppo_rllib", args.env, args.seed, args.resume)
    ckpt = folder / "checkpoints"
    if args.resume and (folder / "config.yml").exists():
        config = load_yaml((folder / "config.yml").read_text())
    else:
        hp = load_hyperparams("ppo", args.env, args.hyperparams or HYPERPARAMS / "ppo_rllib.yml")
        hp = apply_overrides(hp, getattr(args, "set", None))

        def take(key: str, cli, default):
            v = hp.pop(key, default)
            return cli if cli is not None else v

        config = {
            "engine": "rllib",
            "algo": "ppo",
            "n_timesteps": int(take("n_timesteps", args.n_timesteps, 400_000)),
            "num_env_runners": int(take("num_env_runners", args.num_env_runners, 0)),
            "num_envs_per_env_runner": int(take("num_envs_per_env_runner", args.n_envs, 8)),
            "normalize": bool(hp.pop("normalize", True)),
            "env_kwargs": {**(hp.pop("env_kwargs", None) or {}),
                           **parse_env_kwargs(args.env_kwargs)},
            "eval_freq": int(take("eval_freq", args.eval_freq, 20_000)),
            "eval_episodes": int(take("eval_episodes", args.eval_episodes, 10)),
            "save_freq": int(take("save_freq", args.save_freq, 20_000)),
            **hp,
        }  # fmt: skip
        sb3_only = sorted({"residual", "policy_kwargs", "policy"} & set(config))
        if sb3_only:
            raise ValueError(
                f"--engine rllib: {sb3_only} are stable-baselines3 settings (residual agents "
                "and policy_kwargs are SB3 only); remove them or use --engine sb3"
            )
    if args.resume:  # as with SB3: the recorded config, with a new total or runner count
        if args.n_timesteps is not None:
            config["n_timesteps"] = int(args.n_timesteps)
        if args.num_env_runners is not None:  # e.g. resumed on another cluster
            config["num_env_runners"] = int(args.num_env_runners)
    if config["num_env_runners"] < 0:
        raise ValueError(f"--num-env-runners must be >= 0, got {config['num_env_runners']}")
    for key in ("n_timesteps", "num_envs_per_env_runner", "eval_freq", "eval_episodes",
                "save_freq"):  # fmt: skip
        if config[key] < 1:
            raise ValueError(f"{key} must be >= 1, got {config[key]}")
    record_run(folder, args, argv, config)

    connect(args.address)
    import torch

    torch.set_num_threads(1)
    algo = build_config(args.env, args.seed, config).build_algo()
    done = 0
    last = last_checkpoint(ckpt) if args.resume else None
    if last is not None:
        algo.restore_from_path(str(last[0].resolve()))
        done = last[1]
        print(f"resuming {folder} at {done} of {config['n_timesteps']} steps", flush=True)
    history = folder / "eval" / "evaluations.npz"
    ev_t: list[int] = []
    ev_r: list[list[float]] = []
    ev_l: list[list[int]] = []
    if last is not None and history.exists():
        with np.load(history) as h:
            ev_t, ev_r, ev_l = list(h["timesteps"]), [list(r) for r in h["results"]], [
                list(r) for r in h["ep_lengths"]]  # fmt: skip
    best = max((float(np.mean(r)) for r in ev_r), default=-np.inf)
    next_eval = (done // config["eval_freq"] + 1) * config["eval_freq"]
    next_save = (done // config["save_freq"] + 1) * config["save_freq"]
    t0 = time.perf_counter()
    it = 0
    while done < config["n_timesteps"]:
        result = algo.train()
        it += 1
        n = int(result.get("env_runners", {}).get("num_env_steps_sampled", 0))
        if n <= 0:
            raise RuntimeError(f"RLlib iteration {it} sampled no env steps: {result}")
        done += n
        if done >= next_eval or done >= config["n_timesteps"]:
            next_eval = (done // config["eval_freq"] + 1) * config["eval_freq"]
            rets, lens = evaluate_module(_LivePolicy(algo), args.env, config["env_kwargs"],
                                         config["eval_episodes"], args.seed + 10_000)
            ev_t.append(done)
            ev_r.append(rets)
            ev_l.append(lens)
            save_history(history, ev_t, ev_r, ev_l)
            if float(np.mean(rets)) > best:
                best = float(np.mean(rets))
                save_policy(algo, folder / "best_module")
        if done >= next_save:
            next_save = (done // config["save_freq"] + 1) * config["save_freq"]
            save_checkpoint(algo, ckpt, done)
    wall = time.perf_counter() - t0
    save_checkpoint(algo, ckpt, done)
    save_policy(algo, folder / "final_module")
    info = {"num_timesteps": done, "wall_time_s": wall, "seed": args.seed, "algo": "ppo",
            "engine": "rllib", "env": args.env, "iterations": it,
            "num_env_runners": config["num_env_runners"]}  # fmt: skip
    atomic_write_text(folder / "training.json", json.dumps(info, indent=2))
    print(f"trained ppo (RLlib) on {args.env}: {done} steps in {wall:.0f} s -> {folder}")
    algo.stop()
    return folder


__all__ = ["RLlibPolicy", "build_config", "env_creator", "evaluate_module", "train_rllib"]
