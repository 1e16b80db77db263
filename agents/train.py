"""Train sway-suppression agents with stable-baselines3 (rl-baselines3-zoo style).

``python train.py`` (the README's main job) trains PPO on
``crane_env/CraneTransport-v0`` with the hyperparameters in
``agents/hyperparams/ppo.yml`` and ends with the evaluation table of the
trained policy against the classical baselines.

Run folder ``<log-folder>/<algo>/<EnvName>_<seed>/`` (``-2``, ``-3``, ... appended
when it exists; ``--resume`` continues the newest one):

* ``config.yml`` (hyperparameters used), ``args.yml`` (parsed arguments),
  ``command.txt`` (the command line);
* ``tb/`` TensorBoard logs; ``checkpoints/`` (written atomically, with the
  ``VecNormalize`` statistics and the step count); ``best_model.zip`` from the
  ``EvalCallback`` on the validation range (``eval_randomization``: ``held_out``,
  or ``field_train`` on its own seeds for an agent trained on ``field_train``; the
  same episodes at every evaluation: :func:`same_episodes_eval_callback`), its
  history in ``eval/evaluations.npz`` and ``eval/sway.npz``; ``final_model.zip``
  and ``vecnormalize.pkl``; ``evaluation.json`` / ``evaluation.md`` at the end.

A ``curriculum:`` block anneals the arrival tolerances of the training envs
(:mod:`agents.curriculum`).

``--resume`` continues an interrupted run from its last checkpoint.
``--set key:value`` overrides single hyperparameters (sweeps use it).
``--engine rllib`` trains RLlib's PPO instead, with ``--num-env-runners`` and
``--address`` (:mod:`agents.rllib`; same layout under ``<log-folder>/ppo_rllib/``).
"""

from __future__ import annotations

import argparse
import io
import json
import pickle
import sys
import time
from pathlib import Path

from agents.curriculum import CurriculumSpec, curriculum_callback, set_tolerances
from agents.runs import (
    ALGOS,
    DEFAULT_ENV,
    ENGINES,
    apply_overrides,
    checkpoint_pointer,
    checkpoint_set,
    command_threads,
    load_hyperparams,
    load_yaml,
    parse_env_kwargs,
    record_run,
    run_folder,
)
from agents.sharded import usable_cores
from crane_env.util.atomic import atomic_write_bytes, atomic_write_text

#: File of a checkpoint set holding the curriculum's progress (``curriculum_cb.state()``).
CURRICULUM_STATE = "curriculum.json"

__all__ = ["build_parser", "main", "make_env", "save_checkpoint", "last_checkpoint", "train"]


def make_env(
    env_id: str,
    n_envs: int,
    seed: int,
    env_kwargs: dict,
    normalize: bool,
    randomization: str = "train",
    training: bool = True,
    residual: dict | None = None,
    gamma: float = 0.99,
    workers: int = 1,
    warm_up: bool = False,
):
    """SB3 VecEnv (N cranes in one compiled call), optionally wrapped in VecNormalize.

    ``residual``: the run's ``residual:`` block ({base, scale}); the agent then
    learns a correction of that controller (:mod:`agents.residual`), with its
    reward shaping (``shaping``) in training only. ``gamma``: the agent's
    discount (reward normalisation, potential shaping). ``workers`` > 1: the
    cranes (and their residual wrappers) in that many worker processes
    (:class:`agents.sharded.ShardedVecEnv`, capped at ``n_envs``; the same
    results as one process, bit for bit); ``warm_up``: the workers load their
    compiled kernels before returning.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from agents.residual import ResidualSpec, ResidualVecEnv
    from crane_env.envs.vector import make_sb3_vec_env

    kwargs = dict(env_kwargs)
    if not training:  # evaluation always on the held-out range, whatever training used
        kwargs["randomization"] = randomization
    else:
        kwargs.setdefault("randomization", randomization)
    workers = min(int(workers), n_envs)
    if workers > 1:
        from agents.sharded import ShardedVecEnv

        venv = ShardedVecEnv(env_id, n_envs, seed, kwargs, workers=workers, residual=residual,
                             gamma=gamma if training else None, warm_up=warm_up)  # fmt: skip
    else:
        venv = make_sb3_vec_env(env_id, n_envs=n_envs, seed=seed, **kwargs)
        spec = ResidualSpec.from_config(residual)
        if spec is not None:
            venv = ResidualVecEnv(venv, spec, gamma=gamma if training else None)
    venv = VecMonitor(venv)
    if normalize:
        venv = VecNormalize(
            venv, training=training, norm_obs=True, norm_reward=training, gamma=gamma
        )
    return venv


class AtomicCheckpoint:
    """SB3 callback factory: save model + VecNormalize + step count atomically every N steps.

    ``extra``: a callable returning ``{file name: JSON-able object}`` written into
    each set (:func:`save_checkpoint`).
    """

    def __new__(cls, folder: Path, save_freq: int, extra=None):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Cb(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.folder = folder
                self.save_freq = save_freq
                self._last = 0

            def _on_step(self) -> bool:
                if self.num_timesteps - self._last >= self.save_freq:
                    self._last = self.num_timesteps
                    save_checkpoint(self.model, self.folder, None if extra is None else extra())
                return True

        return _Cb()


def save_checkpoint(model, folder: Path, extra: dict | None = None) -> None:
    """Write a checkpoint set atomically (:func:`agents.runs.checkpoint_set`).

    The model, its ``VecNormalize`` statistics, (off-policy algorithms) the
    replay buffer and the JSON files of ``extra`` (``{file name: object}``, e.g.
    the curriculum's stage) go into a fresh ``ckpt-<steps>/`` folder; then
    ``last.json``, the pointer to it, is replaced atomically; older sets are
    removed. A crash at any point leaves the previous consistent set in place.
    """
    with checkpoint_set(folder, int(model.num_timesteps)) as tmp:
        for name, obj in (extra or {}).items():
            (tmp / name).write_text(json.dumps(obj, allow_nan=False))
        model.save(tmp / "model.zip")
        venv = model.get_vec_normalize_env()
        if venv is not None:
            venv.save(tmp / "vecnormalize.pkl")
        if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
            model.save_replay_buffer(tmp / "replay_buffer.pkl")


def last_checkpoint(folder: Path) -> Path | None:
    """The folder of the newest consistent checkpoint set, or None."""
    ptr = checkpoint_pointer(folder)
    if ptr is None:
        return None
    return ptr[0] if (ptr[0] / "model.zip").exists() else None


def save_model(model, path: Path) -> None:
    """``model.save`` written atomically to ``path`` (a zip file)."""
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())


def save_vecnormalize(venv, path: Path) -> None:
    """``VecNormalize.save`` written atomically (the same pickle, read by ``VecNormalize.load``)."""
    atomic_write_bytes(path, pickle.dumps(venv))


def same_episodes_eval_callback(eval_env, eval_seed: int, **kwargs):
    """SB3 ``EvalCallback`` that evaluates on the same held-out episodes every time.

    The stock callback continues the evaluation env's episode stream, so each
    evaluation sees other randomised cranes and the "best" model is partly the
    one that drew the easiest ones (transport episodes differ far more between
    themselves than a residual agent's corrections change them). Reseeding the
    env with ``eval_seed`` before every evaluation makes the evaluations paired:
    same cranes, same initial sway, deterministic policy, so the mean rewards in
    ``eval/evaluations.npz`` differ only by what the policy does.

    Besides the stock history (returns, lengths, ``is_success``), every
    evaluation's payload sway amplitude at each episode's last step
    (``info["sway_m"]`` [m]) goes to ``eval/sway.npz`` (``timesteps``, ``sway``,
    written atomically): the learning curves of :mod:`agents.curves`.
    """
    import numpy as np
    from stable_baselines3.common.callbacks import EvalCallback

    class _Cb(EvalCallback):
        evaluations_sway: list

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self.eval_env.seed(eval_seed)
                self._sway_buffer: list[float] = []
            out = super()._on_step()
            if due and self.log_path is not None:
                self.evaluations_sway.append(self._sway_buffer)
                buf = io.BytesIO()
                np.savez(buf, timesteps=np.asarray(self.evaluations_timesteps),
                         sway=np.asarray(self.evaluations_sway, dtype=float))  # fmt: skip
                atomic_write_bytes(Path(self.log_path).parent / "sway.npz", buf.getvalue())
            return out

        def _log_success_callback(self, locals_, globals_) -> None:
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                self._sway_buffer.append(float(locals_["info"]["sway_m"]))

    cb = _Cb(eval_env, **kwargs)
    cb.evaluations_sway = []
    return cb


class SaveVecNormalizeOnBest:
    """``callback_on_new_best``: save the VecNormalize statistics that go with best_model.zip."""

    def __new__(cls, path: Path):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Cb(BaseCallback):
            def _on_step(self) -> bool:
                venv = self.model.get_vec_normalize_env()
                if venv is not None:
                    save_vecnormalize(venv, path)
                return True

        return _Cb()


EXAMPLES = """\
examples:
  python train.py                # PPO on crane_env/CraneTransport-v0, then the evaluation table
  python train.py --algo sac --env crane_env/CraneSwayDamping-v0 -n 200000 --seed 1
  python train.py --resume       # continue an interrupted run
  python train.py --set learning_rate:1e-4 policy_kwargs.net_arch:[64,64]
  python train.py --engine rllib --num-env-runners 2 --address auto
"""


def build_parser() -> argparse.ArgumentParser:
    """Command line of ``train.py`` (``python -m agents.train``)."""
    ap = argparse.ArgumentParser(
        description="Train a sway-suppression agent (stable-baselines3 or RLlib) into a run "
        "folder <log-folder>/<algo>/<EnvName>_<seed>, then evaluate it against the baselines.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    ap.add_argument("--algo", choices=ALGOS, default="ppo", help="algorithm (default: ppo)")
    ap.add_argument("--env", default=DEFAULT_ENV,
                    help=f"registered env id (default: {DEFAULT_ENV})")
    ap.add_argument("-n", "--n-timesteps", type=int, default=None,
                    help="training steps (default: the yml value)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the run (default: 0)")
    ap.add_argument("--n-envs", type=int, default=None,
                    help="parallel cranes (SB3: one compiled call; rllib: envs per env runner)")
    ap.add_argument("--workers", type=int, default=1,
                    help="SB3: worker processes stepping the cranes (default 1: in this "
                    "process; 0: one per usable core; at most --n-envs; same results)")
    ap.add_argument("-f", "--log-folder", default="logs", help="root of the run folders (logs)")
    ap.add_argument("--env-kwargs", nargs="*", default=None, metavar="KEY:VALUE",
                    help="env kwargs, values as YAML (e.g. control_period:0.2)")
    ap.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    ap.add_argument("--eval-freq", type=int, default=None, help="steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=None,
                    help="held-out episodes per evaluation")
    ap.add_argument("--save-freq", type=int, default=None, help="steps between checkpoints")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-final-eval", action="store_true", help="skip the evaluation table")
    ap.add_argument("--final-eval-episodes", type=int, default=10,
                    help="episodes per range of the final evaluation (default: 10)")
    ap.add_argument("--hyperparams", type=Path, default=None,
                    help="another yml file (default: agents/hyperparams/<algo>.yml)")
    ap.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    ap.add_argument("--set", nargs="*", default=None, metavar="KEY:VALUE",
                    help="override hyperparameters of the yml file (dotted keys for nested "
                    "blocks, e.g. learning_rate:1e-4 policy_kwargs.net_arch:[64,64])")  # fmt: skip
    ap.add_argument("--engine", choices=ENGINES, default="sb3",
                    help="sb3 (stable-baselines3, default) or rllib (Ray RLlib PPO; "
                    "pip install 'crane-env[ray]')")  # fmt: skip
    ap.add_argument("--num-env-runners", type=int, default=None,
                    help="rllib: remote env-runner actors (default from the yml: 0)")
    ap.add_argument("--address", default=None,
                    help="rllib: Ray cluster (local, auto, ray://host:10001; default: a local one)")
    return ap


def train(args: argparse.Namespace, argv: list[str]) -> Path:
    """Run (or resume) one training run; returns its folder."""
    import torch
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    import crane_env  # noqa: F401

    if args.env not in crane_env.ENV_IDS:
        raise ValueError(f"unknown env {args.env!r}; registered: {', '.join(crane_env.ENV_IDS)}")
    folder = run_folder(args.log_folder, args.algo, args.env, args.seed, args.resume)
    ckpt = folder / "checkpoints"
    hp = apply_overrides(load_hyperparams(args.algo, args.env, args.hyperparams),
                         getattr(args, "set", None))  # fmt: skip
    if args.resume and (folder / "config.yml").exists():
        hp = load_yaml((folder / "config.yml").read_text())
    n_timesteps = int(args.n_timesteps if args.n_timesteps is not None else hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    n_envs = int(args.n_envs if args.n_envs is not None else hp.pop("n_envs", 8))
    hp.pop("n_envs", None)
    normalize = bool(hp.pop("normalize", True))
    env_kwargs = {**(hp.pop("env_kwargs", None) or {}), **parse_env_kwargs(args.env_kwargs)}
    eval_freq = int(args.eval_freq or hp.pop("eval_freq", 20_000))
    hp.pop("eval_freq", None)
    eval_episodes = int(args.eval_episodes or hp.pop("eval_episodes", 10))
    hp.pop("eval_episodes", None)
    save_freq = int(args.save_freq or hp.pop("save_freq", 20_000))
    hp.pop("save_freq", None)
    from agents.residual import ResidualSpec

    spec = ResidualSpec.from_config(hp.pop("residual", None))
    residual = None if spec is None else spec.to_config()
    curriculum = CurriculumSpec.from_config(hp.pop("curriculum", None))
    # validation episodes for the best checkpoint: the held-out range, or for an agent
    # trained on field_train, field_train's bounds on their own seed stream (the field
    # range stays for the final evaluation)
    default_eval = "field_train" if env_kwargs.get("randomization") == "field_train" else "held_out"
    eval_randomization = str(hp.pop("eval_randomization", default_eval))
    config = {
        "n_timesteps": n_timesteps,
        "n_envs": n_envs,
        "normalize": normalize,
        "env_kwargs": env_kwargs,
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "save_freq": save_freq,
        "eval_randomization": eval_randomization,
        **({} if residual is None else {"residual": residual}),
        **({} if curriculum is None else {"curriculum": curriculum.to_config()}),
        **hp,
    }
    record_run(folder, args, argv, config)

    gamma = float(hp.get("gamma", 0.99))
    workers = int(getattr(args, "workers", 1))
    if workers < 0:
        raise ValueError(f"--workers must be 0 (one per usable core) or positive, got {workers}")
    workers = workers or usable_cores()
    venv = make_env(args.env, n_envs, args.seed, env_kwargs, normalize, residual=residual,
                    gamma=gamma, workers=workers)  # fmt: skip
    eval_env = make_env(
        args.env,
        min(n_envs, 4),
        args.seed + 10_000,
        env_kwargs,
        normalize,
        randomization=eval_randomization,
        training=False,
        residual=residual,
        workers=workers,
    )
    try:  # the envs' worker processes end with the run, however it ends
        cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[args.algo]
        done = 0
        last = last_checkpoint(ckpt) if args.resume else None
        if last is not None:
            if normalize and (last / "vecnormalize.pkl").exists():
                venv = VecNormalize.load(str(last / "vecnormalize.pkl"), venv.venv)
            model = cls.load(
                last / "model.zip", env=venv, device=args.device, tensorboard_log=str(folder / "tb")
            )
            if (last / "replay_buffer.pkl").exists():
                model.load_replay_buffer(last / "replay_buffer.pkl")
            done = int(model.num_timesteps)
            print(f"resuming {folder} at {done} of {n_timesteps} steps", flush=True)
        else:
            kwargs = {k: v for k, v in hp.items() if k != "policy"}
            if "action_noise" in kwargs:
                kwargs["action_noise"] = _action_noise(kwargs.pop("action_noise"))
            model = cls(
                hp.get("policy", "MlpPolicy"), venv, seed=args.seed, device=args.device,
                tensorboard_log=str(folder / "tb"), verbose=0, **kwargs,
            )  # fmt: skip
        remaining = max(0, n_timesteps - done)
        eval_cb = same_episodes_eval_callback(
            eval_env, args.seed + 10_000, n_eval_episodes=eval_episodes,
            eval_freq=max(eval_freq // n_envs, 1),
            best_model_save_path=str(folder), log_path=str(folder / "eval"), deterministic=True,
            verbose=0,
            callback_on_new_best=SaveVecNormalizeOnBest(folder / "best_vecnormalize.pkl"),
        )  # fmt: skip
        history = folder / "eval" / "evaluations.npz"
        if last is not None and history.exists():  # keep the evaluation history and best score
            import numpy as np

            h = np.load(history)
            eval_cb.evaluations_timesteps = list(h["timesteps"])
            eval_cb.evaluations_results = [list(r) for r in h["results"]]
            eval_cb.evaluations_length = [list(r) for r in h["ep_lengths"]]
            if "successes" in h:  # info["is_success"] of the evaluation episodes
                eval_cb.evaluations_successes = [list(r) for r in h["successes"]]
            if len(h["results"]):
                eval_cb.best_mean_reward = float(np.max(np.mean(h["results"], axis=1)))
            if (folder / "eval" / "sway.npz").exists():
                with np.load(folder / "eval" / "sway.npz") as sw:
                    eval_cb.evaluations_sway = [list(r) for r in sw["sway"]]
        curriculum_cb = None if curriculum is None else curriculum_callback(curriculum)
        if curriculum_cb is not None and last is not None and (last / CURRICULUM_STATE).exists():
            try:
                curriculum_cb.restore(json.loads((last / CURRICULUM_STATE).read_text()))
            except ValueError as exc:  # JSONDecodeError is a ValueError
                raise ValueError(f"{last / CURRICULUM_STATE}: {exc}") from exc
        extra = (None if curriculum_cb is None
                 else (lambda: {CURRICULUM_STATE: curriculum_cb.state()}))  # fmt: skip
        callbacks = CallbackList(
            [AtomicCheckpoint(ckpt, max(save_freq // n_envs, 1) * n_envs, extra), eval_cb]
            + ([] if curriculum_cb is None else [curriculum_cb])
        )
        if curriculum is not None:  # the first episodes (drawn before any callback) at the stage
            set_tolerances(venv, curriculum.at(curriculum_cb.stage))
        t0 = time.perf_counter()
        if remaining:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                reset_num_timesteps=done == 0,
                progress_bar=not args.no_progress,
                tb_log_name="run",
            )
        wall = time.perf_counter() - t0
        save_checkpoint(model, ckpt, None if extra is None else extra())
        save_model(model, folder / "final_model.zip")
        if normalize:
            save_vecnormalize(model.get_vec_normalize_env(), folder / "vecnormalize.pkl")
        info = {
            "num_timesteps": int(model.num_timesteps),
            "wall_time_s": wall,
            "seed": args.seed,
            "algo": args.algo,
            "env": args.env,
        }
        atomic_write_text(folder / "training.json", json.dumps(info, indent=2))
        print(
            f"trained {args.algo} on {args.env}: {model.num_timesteps} steps in {wall:.0f} s"
            f" -> {folder}"
        )
    finally:
        venv.close()
        eval_env.close()
    return folder


def _action_noise(spec: dict):
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    return NormalActionNoise(np.zeros(3), float(spec.get("sigma", 0.1)) * np.ones(3))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``train.py`` and ``python -m agents.train``; returns the exit status.

    Trains (:func:`train`, or :func:`agents.rllib.train_rllib` with ``--engine
    rllib``), then prints and writes the evaluation table of the run
    (:func:`agents.evaluate.main`: every baseline on the training and held-out
    ranges, ``evaluation.md``; for the transport task also the run against the LQR
    on the ``field`` range, ``evaluation_field.md``) unless ``--no-final-eval``.
    Status 2 on a usage or configuration error.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    with command_threads():
        try:
            if args.engine == "rllib":
                from agents.rllib import train_rllib

                folder = train_rllib(args, argv)
            else:
                if args.address is not None or args.num_env_runners is not None:
                    raise ValueError("--address and --num-env-runners need --engine rllib")
                folder = train(args, argv)
        except (ValueError, FileNotFoundError, ImportError) as exc:
            print(f"train.py: error: {exc}", file=sys.stderr)
            return 2
        if args.no_final_eval:
            return 0
        from agents import evaluate

        status = evaluate.main(["--run", str(folder), "--env", args.env,
                                "--episodes", str(args.final_eval_episodes),
                                "--out", str(folder / "evaluation")])  # fmt: skip
        if status != 0 or "transport" not in args.env.lower():
            return status
        # the field range: the agent against the LQR on cranes that depart from their data
        # sheet (drive lag, compliances, damping, stiffness errors, a load-cell bias)
        return evaluate.main(["--run", str(folder), "--env", args.env, "--policies", "LQR",
                              "--ranges", "field", "--compare", "LQR",
                              "--episodes", str(args.final_eval_episodes),
                              "--out", str(folder / "evaluation_field")])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
