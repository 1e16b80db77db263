"""Side-by-side evaluation of RL policies and classical baselines.

``python -m agents.evaluate`` runs every policy on the same seeded set of
randomised episodes, on the training range and on the held-out range
(``--ranges`` also takes the field ranges, ``field`` and ``field_train``), and
reports per policy: transport time, residual payload sway after arrival
(amplitude of the payload's horizontal displacement from the point below the
trolley over 20 s after the episode, drives at rest), peak sway during the
episode, structural vibration (RMS of the jib tip's slewing deflection),
drive effort and success rate, as mean and worst case, and the transport time
relative to the episode's drive-limit bound (:mod:`agents.bounds`: the fastest
move the drive limits allow).

    python -m agents.evaluate --pretrained                   # shipped policy vs all baselines
    python -m agents.evaluate --run logs/ppo/CraneTransport-v0_0 --json
    python -m agents.evaluate --policies trapezoid ZV-modal LQR --episodes 20 --plots plots/
    python -m agents.evaluate --pretrained --policies LQR --compare LQR  # paired differences
    python -m agents.evaluate --run logs/ppo_rllib/CraneTransport-v0_0 --ray auto   # Ray tasks

Run folders of either engine (stable-baselines3 or RLlib, ``engine:`` in their
``config.yml``) are loaded with the matching adapter.

The episodes run through the compiled vector env (``--vector N`` slots): each slot
runs one episode (policy, seed) and then the next pending one, the residual-sway
windows in one batch (:class:`ResidualSwayBatch`); the records equal the serial
route's (``--serial``) episode for episode (:func:`evaluate`: what falls back to it).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
from collections import deque
from pathlib import Path

import numpy as np

from agents.bounds import drive_limit_bound
from agents.policy import EpisodeContext, context_from_env, context_from_episode
from agents.report import (
    ALL_RANGES,
    RANGES,
    EpisodeResult,
    EpisodeTally,
    comparison_table,
    markdown_table,
    paired_comparison,
    plots,
    summarize,
)
from agents.runs import (
    command_threads,
    env_kwargs_of,
    parse_env_kwargs,
    run_algo,
    run_config,
    run_engine,
)
from agents.sway_batch import ResidualSwayBatch
from crane_env.envs.metrics import RESIDUAL_WINDOW_S, residual_sway
from crane_env.envs.vector import CraneVectorEnv, info_row
from crane_env.model import kernels
from crane_env.util.atomic import atomic_write_text
from crane_env.util.progress import progress
from crane_env.util.raytools import RayTaskFailed

PRETRAINED = Path(__file__).with_name("pretrained")
#: Vector slots (episodes stepped together) of the default route on more than one core.
VECTOR_SLOTS = 16

__all__ = [
    "PRETRAINED", "RANGES", "RESIDUAL_WINDOW_S", "VECTOR_SLOTS", "EpisodeResult", "EpisodeTally",
    "ResidualSwayBatch", "SB3Policy", "build_parser", "build_policies",
    "evaluate", "load_run_policy", "main", "residual_sway", "run_engine", "run_episode",
    "slot_copy",
]  # fmt: skip


class SB3Policy:
    """A trained stable-baselines3 policy from a run folder (model + VecNormalize statistics).

    ``which="best"`` loads ``best_model.zip`` with ``best_vecnormalize.pkl`` (the
    ``EvalCallback``'s best), falling back to ``final_model.zip`` with
    ``vecnormalize.pkl`` where there is no best model (a run without evaluations);
    ``which="final"`` loads the final one. ``model_file``: the
    model actually loaded.
    """

    def __init__(
        self, folder: str | os.PathLike, name: str | None = None, which: str = "best"
    ) -> None:
        folder = Path(folder)
        path = folder / ("best_model.zip" if which == "best" else "final_model.zip")
        if not path.exists():  # no EvalCallback best (or a shipped final model only)
            path = folder / "final_model.zip"
        if not path.exists():
            raise FileNotFoundError(f"no best_model.zip or final_model.zip in {folder}")
        algo = run_algo(folder)
        from stable_baselines3 import PPO, SAC, TD3

        self.model_file = path  # the model actually loaded
        self.model = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo].load(path, device="cpu")
        self.obs_rms = None
        vn = folder / "vecnormalize.pkl"
        if path.name == "best_model.zip" and (folder / "best_vecnormalize.pkl").exists():
            vn = folder / "best_vecnormalize.pkl"  # the statistics saved with the best model
        config = run_config(folder)
        self.env_kwargs = env_kwargs_of(config)
        if vn.exists():
            import pickle

            with open(vn, "rb") as f:
                norm = pickle.load(f)
            self.obs_rms, self.clip, self.eps = norm.obs_rms, norm.clip_obs, norm.epsilon
        from agents.residual import ResidualController, ResidualSpec

        spec = ResidualSpec.from_config(config.get("residual"))
        self.residual = None if spec is None else ResidualController(spec)
        suffix = "" if spec is None else f"+{spec.base}"
        self.name = name or f"{algo}{suffix}:{folder.name}"

    def spawn(self) -> SB3Policy:
        """A copy for one more concurrent episode: the same model, its own base controller."""
        twin = copy.copy(self)
        if self.residual is not None:  # a fresh ResidualController of the same spec
            twin.residual = type(self.residual)(self.residual.spec)
        return twin

    def reset(self, context: EpisodeContext) -> None:
        """Plain RL policies ignore the context; residual ones design their base controller."""
        if self.residual is not None:
            self.residual.reset(context)

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """Deterministic action for the observation (composed with the base controller)."""
        if self.residual is None:
            return self._predict(obs)
        return self.residual.combine(self._predict(self.residual.observe(obs, info)))

    def _predict(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        if self.obs_rms is not None:
            o = np.clip(
                (o - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.eps),
                -self.clip,
                self.clip,
            )
        a, _ = self.model.predict(o.astype(np.float32), deterministic=True)
        return np.asarray(a, dtype=np.float32)


def load_run_policy(folder: str | os.PathLike, name: str | None = None):
    """The policy of a run folder, with the adapter of the engine that trained it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"no run folder {folder}")
    engine = run_engine(folder)
    if engine == "sb3":
        return SB3Policy(folder, name=name)
    if engine == "rllib":
        from agents.rllib import RLlibPolicy

        return RLlibPolicy(folder, name=name)
    raise ValueError(f"{folder}/config.yml: unknown engine {engine!r} (sb3 or rllib)")


def run_episode(env, policy, seed: int, keep_trace: bool = False) -> EpisodeResult:
    """One episode of ``policy`` in ``env`` (a gymnasium.make'd crane env)."""
    obs, info = env.reset(seed=seed)
    context = context_from_env(env)
    policy.reset(context)
    u = env.unwrapped
    tally = EpisodeTally(seed, context.control_period, keep_trace, drive_limit_bound(context))
    while True:
        a = np.clip(np.asarray(policy.act(obs, info), dtype=np.float32), -1.0, 1.0)
        obs, reward, term, trunc, info = env.step(a)
        tally.step(a, reward, u.payload_sway(), info)
        if term or trunc:
            break
    success = bool(info.get("success", False))
    return tally.result(success, u.core.hold_time, u.residual_sway())


def slot_vector_env(env_id: str, num_envs: int, randomization: str, env_kwargs: dict):
    """A :class:`crane_env.envs.vector.CraneVectorEnv` of ``num_envs`` rows (next-step
    autoreset; its rows' episodes chosen by ``seed_next``, stopped by ``park``) with what
    ``gymnasium.make(env_id, randomization=..., **env_kwargs)`` builds (the spec's kwargs
    and step limit)."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    kw = {**spec.kwargs, **env_kwargs, "randomization": randomization}
    max_steps = kw.pop("max_episode_steps", spec.max_episode_steps)
    task = load_env_creator(spec.entry_point).task
    return CraneVectorEnv(num_envs, task=task, max_episode_steps=max_steps, **kw)


def slot_copy(policy):
    """An independent copy of ``policy`` for one vector slot, or None (run it serially).

    SB3 policies share their model (:meth:`SB3Policy.spawn`); RLlib policies run
    serially; others (the baselines) are deep copies, and serially if they cannot
    be copied.
    """
    if isinstance(policy, SB3Policy):
        return policy.spawn()
    if type(policy).__module__ == "agents.rllib":
        return None
    try:
        return copy.deepcopy(policy)
    except (TypeError, copy.Error, AttributeError, RuntimeError):
        return None


class _Slot:
    """What one vector slot runs: a job (index into the jobs) and its episode."""

    job: int | None = None
    state = "idle"  # "run": in an episode; "reset": its row resets at the next step
    policy = tally = obs = info = action = None


def _vector_range(
    policies: list, ks: list[int], env_id: str, rng_name: str, episodes: int, seed: int,
    keep_traces: bool, env_kwargs: dict, slots: int, bar,
) -> dict:  # fmt: skip
    """Episodes of the policies ``ks`` on one range through the vector env.

    Returns ``{(k, i): EpisodeResult}`` for episode ``i`` (seed ``seed + i``).
    """
    jobs = [(k, seed + i, keep_traces and i == 0) for k in ks for i in range(episodes)]
    n = min(slots, len(jobs))
    venv = slot_vector_env(env_id, n, rng_name, env_kwargs)
    core = venv.core
    pending = deque(range(n, len(jobs)))
    copies: dict[tuple[int, int], object] = {}
    ended: dict[int, tuple[EpisodeTally, bool]] = {}
    pool = ResidualSwayBatch(core, n)
    slot = [_Slot() for _ in range(n)]

    def start(i: int, j: int, obs: np.ndarray, info: dict) -> None:
        k, s, keep = jobs[j]
        if (i, k) not in copies:
            copies[(i, k)] = slot_copy(policies[k])
        sl = slot[i]
        sl.job, sl.state, sl.policy = j, "run", copies[(i, k)]
        context = context_from_episode(core, venv.episodes[i])
        sl.policy.reset(context)
        sl.tally = EpisodeTally(s, core.control_period, keep, drive_limit_bound(context))
        sl.obs, sl.info = obs, info

    obs, infos = venv.reset(seed=[jobs[j][1] for j in range(n)])
    for i in range(n):
        start(i, i, obs[i], info_row(infos, i))
    actions = np.zeros((n, 3), dtype=np.float32)
    while any(sl.state != "idle" for sl in slot):
        for i, sl in enumerate(slot):
            if sl.state == "run":
                a = np.clip(np.asarray(sl.policy.act(sl.obs, sl.info), dtype=np.float32), -1, 1)
                sl.action = actions[i] = a
        obs, rew, term, trunc, infos = venv.step(actions)
        pool.step()
        for i, sl in enumerate(slot):
            if sl.state == "reset":  # the row's autoreset drew the job's episode
                start(i, sl.job, obs[i], info_row(infos, i))
                continue
            if sl.state != "run":
                continue
            info = info_row(infos, i)
            sl.tally.step(sl.action, rew[i], venv.payload_sway(i), info)
            sl.obs, sl.info = obs[i], info
            if term[i] or trunc[i]:
                ended[sl.job] = (sl.tally, bool(info.get("success", False)))
                pool.add(sl.job, venv.episodes[i])
                bar.update()
                if pending:
                    sl.job, sl.state = pending.popleft(), "reset"
                    venv.seed_next(i, jobs[sl.job][1])
                else:
                    sl.state = "idle"
                    venv.park(i)
    pool.drain()
    venv.close()
    return {(jobs[j][0], jobs[j][1] - seed): tally.result(ok, core.hold_time, pool.done[j])
            for j, (tally, ok) in ended.items()}  # fmt: skip


def evaluate(
    policies: list,
    env_id: str,
    episodes: int = 10,
    seed: int = 1000,
    ranges=RANGES,
    keep_traces: bool = False,
    env_kwargs: dict | None = None,
    ray_address: str | None = None,
    max_retries: int = 2,
    vector: int | None = None,
    quiet: bool = False,
):
    """Run every policy on the same seeded episodes; returns (records, traces).

    Episode ``i`` of every policy and range is seeded ``seed + i``. ``vector``: the
    number of vector slots (:func:`_vector_range`: the policies' episodes of a range
    share the slots; every slot has its own copy of each policy, :func:`slot_copy`);
    0 runs the episodes one after another in a single env; None (default):
    :data:`VECTOR_SLOTS` where the batch kernels have more than one thread
    (:func:`crane_env.model.kernels.max_threads`), else 0. Both routes give the same
    records. Serially in any case: RLlib policies and policies that cannot be
    copied, and envs with ``effects`` that add degrees of freedom (the field ranges'
    drawn degrees of freedom share one integrator step and take the vector route).

    With ``ray_address`` (``"local"``, ``"auto"``, ``"ray://host:10001"``) every
    episode is a Ray task (policies shipped once through the object store;
    a failed task is retried ``max_retries`` times, then reported as
    :class:`crane_env.util.raytools.RayTaskFailed`); the records equal the serial ones.
    ``quiet``: no progress bar (there is one on standard error when it is a terminal).
    """
    import gymnasium as gym

    import crane_env  # noqa: F401

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if vector is None:
        vector = VECTOR_SLOTS if kernels.max_threads() > 1 else 0
    if vector < 0:
        raise ValueError(f"vector must be >= 0 slots, got {vector}")
    env_kwargs = dict(env_kwargs or {})
    records, traces = [], {}
    if ray_address is not None:
        from crane_env.util.raytools import connect, ray_map

        connect(ray_address)
        jobs = [(r, k, seed + i, keep_traces and i == 0)
                for r in ranges for k in range(len(policies)) for i in range(episodes)]  # fmt: skip
        done = ray_map(_episode_task, jobs, shared=(policies, env_id, env_kwargs),
                       max_retries=max_retries, what="episode")  # fmt: skip
        results = dict(zip(jobs, done, strict=True))
        for rng_name in ranges:
            for k, pol in enumerate(policies):
                res = [results[(rng_name, k, seed + i, keep_traces and i == 0)]
                       for i in range(episodes)]  # fmt: skip
                records.append(summarize(pol.name, rng_name, res))
                traces[(pol.name, rng_name)] = res
        return records, traces
    from crane_env.model.extensions import DOF_EXTENSIONS

    # extra degrees of freedom choose a stable step per episode; one batch has one step
    extra_dofs = set(env_kwargs.get("effects") or {}) & set(DOF_EXTENSIONS)
    vec = [] if vector == 0 or extra_dofs else [
        k for k, p in enumerate(policies) if slot_copy(p) is not None]  # fmt: skip
    total = len(ranges) * len(policies) * episodes
    with progress(total=total, desc="episodes", quiet=quiet) as bar:
        for rng_name in ranges:
            bar.set_postfix(rng_name)
            res = {}
            if vec:
                res = _vector_range(policies, vec, env_id, rng_name, episodes, seed,
                                    keep_traces, env_kwargs, vector, bar)  # fmt: skip
            serial = [k for k in range(len(policies)) if k not in vec]
            env = gym.make(env_id, randomization=rng_name, **env_kwargs) if serial else None
            for k in serial:
                for i in range(episodes):
                    res[(k, i)] = run_episode(env, policies[k], seed + i, keep_traces and i == 0)
                    bar.update()
            if env is not None:
                env.close()
            for k, pol in enumerate(policies):
                episodes_k = [res[(k, i)] for i in range(episodes)]
                records.append(summarize(pol.name, rng_name, episodes_k))
                traces[(pol.name, rng_name)] = episodes_k
    return records, traces


_TASK_ENVS: dict[tuple, object] = {}  # per worker process: envs reused across episode tasks


def _episode_task(shared: tuple, job: tuple) -> EpisodeResult:
    """One episode as a Ray task: ``shared`` = (policies, env id, env kwargs)."""
    import gymnasium as gym

    import crane_env  # noqa: F401

    policies, env_id, env_kwargs = shared
    rng_name, k, seed, keep = job
    key = (env_id, rng_name, json.dumps(env_kwargs, sort_keys=True, default=str))
    if key not in _TASK_ENVS:
        _TASK_ENVS[key] = gym.make(env_id, randomization=rng_name, **env_kwargs)
    return run_episode(_TASK_ENVS[key], policies[k], seed, keep_trace=keep)


def build_policies(names: list[str], runs: list[str], pretrained: bool, env_id: str) -> list:
    """Baselines by name, SB3 policies from run folders, and the shipped policy."""
    from agents.baselines import make_baseline

    pols = [make_baseline(n) for n in names]
    for r in runs:
        pols.append(load_run_policy(r))
    if pretrained:
        folder = PRETRAINED / env_id.split("/")[-1]
        if not folder.exists():
            raise FileNotFoundError(f"no pretrained policy for {env_id} in {folder}")
        pol = SB3Policy(folder)
        pol.name = "pretrained-" + pol.name.split(":")[0]
        pols.append(pol)
    return pols


EXAMPLES = """\
examples:
  python -m agents.evaluate --pretrained                   # shipped policy vs all baselines
  python -m agents.evaluate --run logs/ppo/CraneTransport-v0_0 --json
  python -m agents.evaluate --policies trapezoid ZV-modal LQR --episodes 20 --plots plots/
  python -m agents.evaluate --pretrained --policies LQR --compare LQR  # paired differences
  python -m agents.evaluate --run logs/ppo_rllib/CraneTransport-v0_0 --ray auto
  python -m agents.evaluate --policies LQR --serial --quiet  # one episode after another
"""


def build_parser() -> argparse.ArgumentParser:
    """Command line of ``python -m agents.evaluate``."""
    from agents.baselines import BASELINE_NAMES, EXTRA_BASELINE_NAMES

    ap = argparse.ArgumentParser(
        prog="python -m agents.evaluate", description=__doc__.splitlines()[0]
        + " Every policy runs the same seeded episodes on each randomisation range.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    ap.add_argument("--env", default="crane_env/CraneTransport-v0",
                    help="registered env id (default: crane_env/CraneTransport-v0)")
    ap.add_argument("--policies", nargs="*", default=None, metavar="NAME",
                    help=f"baselines (default: all): {', '.join(BASELINE_NAMES)}; only when "
                    f"named: {', '.join(EXTRA_BASELINE_NAMES)}")
    ap.add_argument("--run", action="append", default=[], metavar="DIR",
                    help="run folder (SB3 or RLlib; repeatable)")
    ap.add_argument("--pretrained", action="store_true", help="include the shipped policy")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per range (default: 10)")
    ap.add_argument("--seed", type=int, default=1000, help="seed of the first episode (1000)")
    ap.add_argument("--ranges", nargs="*", default=list(RANGES), choices=ALL_RANGES,
                    help="randomisation ranges (default: train held_out; also field, "
                    "field_train: per-episode model extensions, load-cell bias, noise)")
    ap.add_argument("--json", action="store_true", help="print the records as JSON")
    ap.add_argument("--plots", metavar="DIR", default=None, help="write the figures into DIR")
    ap.add_argument("--out", metavar="PREFIX", default=None, help="write PREFIX.json and PREFIX.md")
    ap.add_argument("--compare", metavar="NAME", default=None,
                    help="also report episode-paired differences against this policy")
    ap.add_argument("--env-kwargs", nargs="*", default=None, metavar="KEY:VALUE",
                    help="env kwargs (RL runs bring their own from config.yml)")
    ap.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run the episodes as Ray tasks on a cluster: auto, "
                    "ray://host:10001, or local (start a local instance)")  # fmt: skip
    ap.add_argument("--max-retries", type=int, default=2,
                    help="retries of a failed Ray task before the run fails")
    ap.add_argument("--vector", type=int, default=None, metavar="N",
                    help=f"episodes stepped together in the compiled vector env (default: "
                    f"{VECTOR_SLOTS}, 0 on one core; 0: one after another, as --serial)")
    ap.add_argument("--serial", action="store_true",
                    help="run the episodes one after another (same records)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m agents.evaluate``; returns the exit status.

    0 on success, 2 on a usage or configuration error, 1 when a Ray task failed
    after its retries.
    """
    args = build_parser().parse_args(argv)
    with command_threads():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """The evaluation of the parsed command line (:func:`main`)."""
    from agents.baselines import BASELINE_NAMES

    try:
        names = BASELINE_NAMES if args.policies is None else args.policies
        pols = build_policies(list(names), args.run, args.pretrained, args.env)
        env_kwargs = {}
        for pol in pols:  # RL policies carry the env kwargs they were trained with
            kw = getattr(pol, "env_kwargs", {})
            if env_kwargs and kw and kw != env_kwargs:
                raise ValueError(
                    f"policies were trained on different env kwargs: {env_kwargs} vs {kw}"
                )
            env_kwargs = env_kwargs or kw
        env_kwargs.update(parse_env_kwargs(args.env_kwargs))
        names_seen = [p.name for p in pols]
        dup = sorted({n for n in names_seen if names_seen.count(n) > 1})
        if dup:
            raise ValueError(f"two policies share the name(s) {dup}: results would mix")
        if args.compare is not None and args.json and not args.out:
            raise ValueError(
                "--compare with --json: stdout keeps the list of records; add --out PREFIX "
                "to get the comparison as PREFIX.compare.json"
            )
        if args.compare is not None and args.compare not in [p.name for p in pols]:
            raise ValueError(
                f"--compare: {args.compare!r} is not among the policies "
                f"{[p.name for p in pols]}"
            )
        records, traces = evaluate(
            pols, args.env, args.episodes, args.seed, args.ranges,
            keep_traces=args.plots is not None, env_kwargs=env_kwargs,
            ray_address=args.ray, max_retries=args.max_retries,
            vector=0 if args.serial else args.vector, quiet=args.quiet,
        )  # fmt: skip
        paired = [] if args.compare is None else paired_comparison(traces, args.compare)
    except (ValueError, FileNotFoundError, KeyError, ImportError) as exc:
        print(f"agents.evaluate: error: {exc}", file=sys.stderr)
        return 2
    except RayTaskFailed as exc:  # a Ray task failed after its retries
        print(f"agents.evaluate: error: {exc}", file=sys.stderr)
        return 1
    table = markdown_table(records)
    if paired:
        table += "\n\n" + comparison_table(paired)
    text = json.dumps(records, indent=2, allow_nan=False)
    print(text if args.json else table)
    if args.out:
        atomic_write_text(Path(args.out + ".json"), text + "\n")
        atomic_write_text(Path(args.out + ".md"), table + "\n")
        if paired:
            atomic_write_text(
                Path(args.out + ".compare.json"),
                json.dumps(paired, indent=2, allow_nan=False) + "\n",
            )
    if args.plots:
        for p in plots(traces, records, args.plots):
            print(f"wrote {p}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
