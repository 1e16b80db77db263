"""Training envs over worker processes, so that every core steps cranes.

The vector env steps its cranes' physics in one compiled call over all cores
(:mod:`crane_env.model.kernels`), but the work around it is Python on one core,
row after row: each reset's episode draw and modal-energy set-up, a residual
agent's LQR design at every reset and its command at every step. In a residual
PPO run that is most of the rollout's wall time. :class:`ShardedVecEnv` splits
the N rows over W worker processes; each holds the vector env of its rows (in
the residual wrapper when configured) and runs its compiled kernels on one
thread, so W workers keep W cores busy while the learner waits for the rollout.

Row ``i`` of a sharded env is row ``i`` of the unsharded one: worker ``w``
holds rows ``a_w .. b_w - 1``, built by
:func:`crane_env.envs.vector.make_sb3_vec_env` with ``seed + a_w``, and the
vector env seeds its row ``j`` with ``seed + j``. With the same seed a
sharded env therefore gives the same episodes, observations, rewards and infos
as the unsharded env bit for bit, autoresets included (tested); the worker
count changes the wall time only.

Messages are pickled over pipes (``forkserver`` start method where the
platform has it, else ``spawn``). An exception in a worker is raised in the
caller with a note naming the worker, its rows and the worker's traceback; a
worker that dies is reported with its exit code. Either, during a step, closes
the env: the other workers' rows have moved on and the batch is out of step.
Actions are checked (shape, finite) before any worker gets them.

Each worker's env numbers its rows from 0 and holds its own task core: a
setting all rows share (``env_method("configure_task", ...)``, ``set_attr``)
reaches every row only with ``indices=None``; the env methods that take a row
number (:data:`ROW_METHODS`) are refused.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import traceback
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ROW_METHODS", "ShardedVecEnv", "split_rows", "usable_cores"]

#: Env methods whose arguments name a row of the env (refused by ``env_method``).
ROW_METHODS = ("seed_next", "park", "payload_sway")


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - platforms without sched_getaffinity
        return os.cpu_count() or 1


def split_rows(n_envs: int, workers: int) -> list[tuple[int, int]]:
    """Rows ``[a, b)`` of each worker: ``n_envs`` rows in ``workers`` contiguous blocks
    whose sizes differ by at most one (the first blocks take the remainder).

    Raises ``ValueError`` unless ``1 <= workers <= n_envs``.
    """
    if not 1 <= workers <= n_envs:
        raise ValueError(f"workers must be in 1..n_envs={n_envs}, got {workers}")
    size, extra = divmod(n_envs, workers)
    out, a = [], 0
    for w in range(workers):
        b = a + size + (1 if w < extra else 0)
        out.append((a, b))
        a = b
    return out


def _build(env_id: str, n_envs: int, seed: int | None, env_kwargs: dict,
           residual: dict | None, gamma: float | None):  # fmt: skip
    """The unsharded stack of one worker: the SB3 adapter, in the residual wrapper."""
    from agents.residual import ResidualSpec, ResidualVecEnv
    from crane_env.envs.vector import make_sb3_vec_env

    venv = make_sb3_vec_env(env_id, n_envs=n_envs, seed=seed, **env_kwargs)
    spec = ResidualSpec.from_config(residual)
    if spec is not None:
        venv = ResidualVecEnv(venv, spec, gamma=gamma)
    return venv


def _warm_up(build: dict) -> None:
    """One reset and step of a one-row copy: loads the compiled kernels before timing."""
    venv = _build(**{**build, "n_envs": 1, "seed": 0})
    venv.reset()
    venv.step(np.zeros((1, 3), np.float32))
    venv.close()


def _pack(exc: BaseException) -> tuple[Any, str]:
    """An exception for the pipe: the object itself where it pickles, and its traceback."""
    tb = "".join(traceback.format_exception(exc))
    try:
        pickle.dumps(exc)
    except Exception:  # noqa: BLE001 - any unpicklable exception becomes a RuntimeError
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc, tb


def _worker(conn, build: dict, warm_up: bool) -> None:
    """Serve one shard: build its env, then answer commands until ``close``."""
    try:
        from crane_env.model import kernels

        kernels.set_threads(1)  # the workers are the parallelism
        if warm_up:
            _warm_up(build)
        venv = _build(**build)
        conn.send(("ok", (venv.observation_space, venv.action_space)))
    except BaseException as exc:  # noqa: BLE001 - reported to the caller
        conn.send(("error", _pack(exc)))
        conn.close()
        return
    while True:
        try:
            cmd, arg = conn.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if cmd == "step":
                venv.step_async(arg)
                obs, rew, done, infos = venv.step_wait()
                out = (obs, rew, done, infos, venv.reset_infos)
            elif cmd == "reset":
                obs = venv.reset()
                out = (obs, venv.reset_infos)
            elif cmd == "seed":
                out = venv.seed(arg)
            elif cmd == "get_attr":
                out = venv.get_attr(arg[0], indices=arg[1])
            elif cmd == "set_attr":
                out = venv.set_attr(arg[0], arg[1], indices=arg[2])
            elif cmd == "env_method":
                name, args, kwargs, idx = arg
                out = venv.env_method(name, *args, indices=idx, **kwargs)
            elif cmd == "env_is_wrapped":
                out = venv.env_is_wrapped(arg[0], indices=arg[1])
            elif cmd == "close":
                venv.close()
                conn.send(("ok", None))
                break
            else:
                raise ValueError(f"ShardedVecEnv worker: unknown command {cmd!r}")
            conn.send(("ok", out))
        except Exception as exc:  # noqa: BLE001 - reported to the caller
            conn.send(("error", _pack(exc)))
    conn.close()


#: Modules the fork server imports once, so that each worker starts with them loaded.
PRELOAD = ["agents.sharded", "agents.residual", "crane_env.envs.vector"]


def _context():
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)  # takes effect when the server starts
    return ctx


def _sb3_vec_env_base():
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    return VecEnv


class ShardedVecEnv(_sb3_vec_env_base()):
    """SB3 ``VecEnv`` of ``n_envs`` cranes split over ``workers`` processes.

    Parameters
    ----------
    env_id, n_envs, seed, env_kwargs
        As for :func:`crane_env.envs.vector.make_sb3_vec_env` (row ``i`` seeded
        ``seed + i``).
    workers
        Worker processes (``1 .. n_envs``); rows split by :func:`split_rows`.
    residual, gamma
        The run's ``residual:`` block and discount, as for
        :func:`agents.residual.ResidualVecEnv` (each worker wraps its rows).
    warm_up
        Each worker first runs one step of a one-row copy, so that loading the
        compiled kernels happens here rather than in the first timed step.

    ``get_attr``, ``set_attr`` and ``env_method`` reach the rows' envs in the
    workers (attribute values come back as copies); the task attributes of the
    curriculum go through ``env_method("configure_task", ...)``.
    """

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int | None,
        env_kwargs: dict | None = None,
        workers: int = 2,
        residual: dict | None = None,
        gamma: float | None = None,
        warm_up: bool = False,
    ) -> None:
        self.blocks = split_rows(int(n_envs), int(workers))
        ctx = _context()
        self._conns, self._procs = [], []
        self.closed = False
        try:
            for a, b in self.blocks:
                build = {
                    "env_id": env_id,
                    "n_envs": b - a,
                    "seed": None if seed is None else seed + a,
                    "env_kwargs": dict(env_kwargs or {}),
                    "residual": residual,
                    "gamma": gamma,
                }
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child, build, warm_up), daemon=True)
                self._conns.append(parent)
                proc.start()
                self._procs.append(proc)
                child.close()
            spaces = self._gather(range(len(self.blocks)))
        except BaseException:
            self._terminate()
            raise
        obs_space, act_space = spaces[0]
        super().__init__(int(n_envs), obs_space, act_space)
        self._actions: np.ndarray | None = None
        self.reset_infos = [{} for _ in range(self.num_envs)]

    # ------------------------------------------------------------ messaging
    def _where(self, w: int) -> str:
        a, b = self.blocks[w]
        return f"ShardedVecEnv worker {w} (rows {a}..{b - 1})"

    def _lost(self, w: int, exc: BaseException) -> RuntimeError:
        """Worker ``w``'s pipe broke: the env is closed (its rows are out of step)."""
        self._procs[w].join(timeout=1.0)
        self._terminate()
        err = RuntimeError(
            f"{self._where(w)} exited unexpectedly (exit code {self._procs[w].exitcode}); "
            "the ShardedVecEnv is closed"
        )
        err.__cause__ = exc
        return err

    def _send(self, w: int, msg) -> None:
        if self.closed:
            raise RuntimeError("ShardedVecEnv is closed")
        try:
            self._conns[w].send(msg)
        except (BrokenPipeError, ConnectionResetError, EOFError, OSError) as exc:
            raise self._lost(w, exc) from exc

    def _gather(self, workers, fatal: bool = False) -> list:
        """Replies of ``workers`` in order; after reading all of them, the first error.

        ``fatal``: an error leaves the workers' rows out of step with each other (a
        step), so the env is closed before the error is raised.
        """
        out, error = [], None
        for w in workers:
            try:
                status, payload = self._conns[w].recv()
            except (EOFError, ConnectionResetError, BrokenPipeError, OSError) as exc:
                raise self._lost(w, exc) from exc
            if status == "error" and error is None:
                exc, tb = payload
                exc.add_note(f"raised in {self._where(w)}:\n{tb}")
                error = exc
            out.append(payload)
        if error is not None:
            if fatal:
                self._terminate()
                error.add_note("the ShardedVecEnv is closed: its workers' rows are out of step")
            raise error
        return out

    def _call(self, cmd: str, args: Sequence) -> list:
        """Send ``(cmd, args[w])`` to every worker; their replies in worker order."""
        for w, arg in enumerate(args):
            self._send(w, (cmd, arg))
        return self._gather(range(len(self.blocks)))

    def _by_worker(self, indices) -> list[list[int] | None]:
        """Local row indices per worker of the global ``indices`` (None: no rows)."""
        local: list[list[int] | None] = [None] * len(self.blocks)
        for i in self._get_indices(indices):
            i = int(i)
            if not 0 <= i < self.num_envs:
                raise IndexError(f"ShardedVecEnv: row {i} outside 0..{self.num_envs - 1}")
            w = next(k for k, (a, b) in enumerate(self.blocks) if a <= i < b)
            local[w] = (local[w] or []) + [i - self.blocks[w][0]]
        return local

    def _per_row(self, cmd: str, make_arg, indices) -> list:
        """``cmd`` on the workers holding ``indices``; results in the order of ``indices``."""
        local = self._by_worker(indices)
        busy = [w for w, idx in enumerate(local) if idx is not None]
        for w in busy:
            self._send(w, (cmd, make_arg(local[w])))
        results = dict(zip(busy, self._gather(busy), strict=True))
        queues = {w: iter(results[w]) for w in busy}
        order = [int(i) for i in self._get_indices(indices)]
        by_row = {}
        for w in busy:
            for j in local[w]:
                by_row[self.blocks[w][0] + j] = next(queues[w])
        return [by_row[i] for i in order]

    # ---------------------------------------------------------------- VecEnv
    def reset(self):
        replies = self._call("reset", [None] * len(self.blocks))
        self.reset_infos = [info for _, infos in replies for info in infos]
        return np.concatenate([obs for obs, _ in replies])

    def step_async(self, actions) -> None:
        a = np.asarray(actions)
        if a.shape[:1] != (self.num_envs,):
            raise ValueError(f"actions must have {self.num_envs} rows, got shape {a.shape}")
        if not np.all(np.isfinite(a)):  # before any row moves, as the one-process env
            raise ValueError("actions must be finite")
        for w, (lo, hi) in enumerate(self.blocks):
            self._send(w, ("step", a[lo:hi]))
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("ShardedVecEnv.step_wait without step_async")
        self._actions = None
        replies = self._gather(range(len(self.blocks)), fatal=True)
        obs = np.concatenate([r[0] for r in replies])
        rew = np.concatenate([r[1] for r in replies])
        done = np.concatenate([r[2] for r in replies])
        infos = [info for r in replies for info in r[3]]
        self.reset_infos = [info for r in replies for info in r[4]]
        return obs, rew, done, infos

    def seed(self, seed: int | None = None):
        args = [None if seed is None else seed + a for a, _ in self.blocks]
        return [s for part in self._call("seed", args) for s in part]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return self._per_row("get_attr", lambda idx: (attr_name, idx), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._per_row("set_attr", lambda idx: (attr_name, value, idx), indices)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        """The method on the env of each row in ``indices`` (None: every row).

        Each worker's env holds its rows with their own local numbering, and what
        its rows share (the task attributes of ``configure_task``) is per worker:
        call shared settings with ``indices=None``. Methods that take a row number
        (:data:`ROW_METHODS`) are refused: their numbers would be a worker's.
        """
        if method_name in ROW_METHODS:
            raise ValueError(f"ShardedVecEnv.env_method: {method_name!r} takes a row number, "
                             "which would be local to a worker; not available sharded")  # fmt: skip
        return self._per_row(
            "env_method", lambda idx: (method_name, method_args, method_kwargs, idx), indices
        )

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._per_row("env_is_wrapped", lambda idx: (wrapper_class, idx), indices)

    def close(self) -> None:
        if self.closed:
            return
        for conn in self._conns:
            try:
                conn.send(("close", None))
                if conn.poll(10.0):
                    conn.recv()
            except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
                pass  # already gone: nothing left to close
        self._terminate()

    def _terminate(self) -> None:
        """Close the pipes (a worker waiting for a command ends), then the processes."""
        self.closed = True
        for conn in self._conns:
            conn.close()
        for proc in self._procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5.0)
