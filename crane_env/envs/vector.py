"""N cranes in one compiled call: a Gymnasium ``VectorEnv`` and an SB3 ``VecEnv`` adapter.

``gymnasium.make_vec("crane_env/CraneTransport-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` builds :class:`CraneVectorEnv`:
each sub-environment draws its own episode (own parameters, operating point,
modal basis) from its own generator, and the physics of all N advances in one
call of :func:`crane_env.model.kernels.integrate_batch` (with the ``drive_lag``
effect :func:`crane_env.model.kernels.integrate_batch_lagged`, one lag state and
time constant per row, the lag zeroed when the row resets). Seeded with ``seed``,
sub-env ``i`` behaves exactly like a single env reset with ``seed + i``.

The field ranges draw the model extensions per episode
(:mod:`crane_env.envs.field`): every episode of such a range is the extended
kernel variant with the same integrator step, so a row that resets replaces
its parameter vector (extra stiffnesses included), damping matrix and drive
lag time constant in the batch, and the batch stays one compiled call.

After the physics, the rows that integrated without failure get their reward,
observation and infos from compiled calls over all rows
(:class:`crane_env.envs.batch_reward.BatchTask`, infos stacked as columns by
:func:`crane_env.envs.infos.stack_columns`), bit for bit what
:class:`crane_env.envs.core.TaskCore` gives row by row; reset rows and failed
rows take the per-row route.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from crane_env.envs import metrics
from crane_env.envs.batch_reward import BatchTask
from crane_env.envs.core import TaskCore
from crane_env.envs.infos import stack_columns
from crane_env.model import kernels as _k
from crane_env.model.coordinates import N_X
from crane_env.model.simulation import BatchModel, n_substeps

#: Task core attributes :meth:`CraneVectorEnv.configure_task` sets: the arrival
#: tolerances [m], the scale of the drive-rest thresholds [-], the share of the
#: drawn move [-].
TASK_ATTRIBUTES = ("tol_pos", "tol_sway", "rest_speed_scale", "move_scale")


class CraneVectorEnv(VectorEnv):
    """``num_envs`` cranes of one task, stepped together (see module docstring).

    Parameters
    ----------
    num_envs
        Number of sub-environments.
    task
        ``"transport"`` or ``"sway_damping"``.
    max_episode_steps
        Truncation (the single envs get it from ``TimeLimit``).
    autoreset_mode
        ``AutoresetMode.NEXT_STEP`` (Gymnasium's default) or ``SAME_STEP`` (the
        final observation and info go to ``infos["final_obs"]`` (object array) and
        ``infos["final_info"]``; ``infos`` then holds the reset info of those rows;
        the finished episodes, their final state included, are in
        :attr:`final_episodes` until the next step).
    **kwargs
        As for the single envs (``crane``, ``randomization``, ``control_period``, ...).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "transport",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        crane: str | None = None,
        **kwargs: Any,
    ) -> None:
        from crane_env.datasheet.structure import load_parameters

        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported: use NEXT_STEP or SAME_STEP")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.core = TaskCore(task, load_parameters(crane), **kwargs)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.single_observation_space = spaces.Box(
            self.core.obs_low, self.core.obs_high, dtype=np.float32
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self.episodes: list = [None] * num_envs
        #: row -> the episode that ended at the last step (same-step autoreset)
        self.final_episodes: dict = {}
        self._batch: BatchModel | None = None
        self.X = np.zeros((num_envs, N_X))  # resized to the model's state at the first episode
        self._pts = np.zeros((num_envs, 3, 6))
        self._sens = np.zeros((num_envs, 12))
        self._S = np.tile(self.core.imu, (num_envs, 1))
        self._done = np.zeros(num_envs, dtype=bool)
        #: rows stopped by :meth:`park` (they draw no new episode)
        self.parked = np.zeros(num_envs, dtype=bool)
        self._obs = np.zeros((num_envs, len(self.core.obs_low)), dtype=np.float32)
        lagged = self.core.lagged
        # drive lag: per-row lag output [rad/s^2, m/s^2, m/s^2] and time constant [s]
        self._lag = np.zeros((num_envs, 3)) if lagged else None
        self._tau = np.zeros(num_envs) if lagged else None
        # the rows' reward, observation and infos in compiled calls over all rows
        self._rows = BatchTask(self.core, num_envs)

    # ------------------------------------------------------------------ helpers
    def _new_episode(self, i: int, options: dict | None) -> None:
        if self.parked[i]:
            return
        ep = self.core.new_episode(self._rngs[i], options)
        self.episodes[i] = ep
        if self._batch is None:
            self._batch = BatchModel([ep.model] * self.num_envs)
            self.n_substeps = n_substeps(self.core.control_period, ep.model.dt)
            if self.X.shape[1] != ep.model.n_x:  # extended variant: 32 states
                self.X = np.zeros((self.num_envs, ep.model.n_x))
        else:
            self._batch.set_model(i, ep.model)
        self.X[i] = ep.x
        if self._lag is not None:
            self._lag[i] = ep.lag  # zero: drives at rest
            self._tau[i] = ep.tau  # the env's, or the episode's draw (field ranges)
        self._rows.set_episode(i, ep)

    def _kernel_observe(self) -> None:
        """Points and IMU signals of all rows in one compiled call; sync the episode states."""
        b = self._batch
        _k.observe_batch(b.variant_index, self.X, b.P, self._S, self._pts, self._sens)
        # each episode gets its row of a copy (its own state, not the batch's buffer)
        for ep, x in zip(self.episodes, self.X.copy(), strict=True):
            ep.x = x
        if self._lag is not None:
            for ep, lag in zip(self.episodes, self._lag.copy(), strict=True):
                ep.lag = lag

    def _observe_rows(self, rows) -> None:
        self._kernel_observe()
        for i in rows:
            ep = self.episodes[i]
            self._obs[i] = self.core.observe(ep, self._pts[i], self._sens[i], self._rngs[i])

    def _reset_info(self, i: int) -> dict:
        return self.core.reset_info(self.episodes[i])

    # ---------------------------------------------------------------------- API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset all sub-environments (``seed + i`` for sub-env ``i`` when ``seed`` is an int);
        parked rows (:meth:`park`) run again."""
        if seed is not None:
            seeds = (
                [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self.parked[:] = False
        infos: dict = {}
        for i in range(self.num_envs):
            self._new_episode(i, options)
        self._observe_rows(range(self.num_envs))
        for i in range(self.num_envs):
            infos = self._add_info(infos, self._reset_info(i), i)
        self._done[:] = False
        return self._obs.copy(), infos

    def step(self, actions):
        """Step all sub-environments; autoreset as in ``metadata["autoreset_mode"]``."""
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError("actions must be finite")
        n = self.num_envs
        self.final_episodes = {}
        rewards = np.zeros(n)
        terms = np.zeros(n, dtype=bool)
        truncs = np.zeros(n, dtype=bool)
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        resetting = np.flatnonzero(self._done) if next_step else np.zeros(0, dtype=int)
        for i in resetting:
            self._new_episode(i, None)
        status = np.zeros(n, dtype=np.int64)
        status[resetting] = -1  # skipped by the kernel
        A = np.clip(actions, -1.0, 1.0) * self.core.a_max
        X_prev = self.X.copy()
        b = self._batch
        applied = np.zeros((n, 3))
        n_sat = np.zeros(n, dtype=np.int64)
        if self._lag is None:
            _k.integrate_batch(
                b.variant_index, self.X, A, b.P, b.D, b.F, b.lim, b.dt, self.n_substeps, applied,
                status, n_sat, b.tab_a, b.tab_b,
            )  # fmt: skip
        else:
            lag_prev = self._lag.copy()
            _k.integrate_batch_lagged(
                b.variant_index, self.X, A, self._lag, self._tau, b.P, b.D, b.F, b.lim, b.dt,
                self.n_substeps, applied, status, n_sat, b.tab_a, b.tab_b,
            )  # fmt: skip
        failed = (status != _k.OK) & (status != -1)
        self.X[failed] = X_prev[failed]  # as a single env: keep the last finite state
        if self._lag is not None:
            self._lag[failed] = lag_prev[failed]
        self._kernel_observe()
        # per-row dicts: the reset rows and the rows TaskCore evaluates one by one (failed
        # integration, or unbatched weights); the other rows go through the batched route
        row_info: dict[int, dict] = {}
        for i in resetting:  # one observation (one noise draw) per row and step, as a single env
            ep = self.episodes[i]
            self._obs[i] = self.core.observe(ep, self._pts[i], self._sens[i], self._rngs[i])
            row_info[int(i)] = self._reset_info(i)
        batched = (status == _k.OK) if self._rows.enabled else np.zeros(n, dtype=bool)
        single = status != -1
        single[batched] = False
        for i in np.flatnonzero(single).tolist():
            ep = self.episodes[i]
            r, term, info = self.core.evaluate(
                ep, actions[i], self._pts[i], int(status[i]), n_sat[i], applied[i]
            )
            self._obs[i] = self.core.observe(ep, self._pts[i], self._sens[i], self._rngs[i])
            trunc = self.max_episode_steps is not None and ep.steps >= self.max_episode_steps
            rewards[i], terms[i], truncs[i] = r, term, trunc
            row_info[i] = info
        cols: dict = {}
        rows = np.flatnonzero(batched)
        if rows.size:
            r, term, steps, cols = self._rows.evaluate(
                self.episodes, rows, actions, self.X, self._pts, n_sat, applied, self._lag
            )
            self._rows.observe(
                self.episodes, rows, self.X, self._pts, self._sens, self._rngs, self._obs
            )
            rewards[rows], terms[rows] = r[rows], term[rows]
            if self.max_episode_steps is not None:
                truncs[rows] = steps[rows] >= self.max_episode_steps
        self._done = terms | truncs
        obs = self._obs.copy()
        infos: dict = {}
        if not next_step and self._done.any():  # same-step autoreset (Gymnasium's layout)
            done = np.flatnonzero(self._done)
            final_obs = np.full(n, None, dtype=object)
            final_dicts = {i: row_info[i] for i in done.tolist() if i in row_info}
            final_info = stack_columns(n, cols, batched & self._done, final_dicts)
            for i in done:
                final_obs[i] = obs[i].copy()
                self.final_episodes[int(i)] = self.episodes[i]
                self._new_episode(i, None)
            self._kernel_observe()
            for i in done.tolist():
                ep = self.episodes[i]
                self._obs[i] = self.core.observe(ep, self._pts[i], self._sens[i], self._rngs[i])
                row_info[i] = self._reset_info(i)
            batched = batched & ~self._done
            infos["final_obs"] = final_obs
            infos["_final_obs"] = self._done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = self._done.copy()
            obs = self._obs.copy()
            self._done[:] = False
        infos.update(stack_columns(n, cols, batched, row_info))
        self._done[self.parked] = True  # parked rows stay done
        return obs, rewards, terms, truncs, infos

    # ------------------------------------------------------------ row control
    def seed_next(self, i: int, seed: int) -> None:
        """Row ``i``'s next episode is the one a single env draws with ``reset(seed=seed)``
        (at its next autoreset, or at the next :meth:`reset` without a seed)."""
        self._rngs[i] = seeding.np_random(seed)[0]

    def park(self, i: int) -> None:
        """Stop row ``i`` now, until the next :meth:`reset`: it stays done, draws no new
        episode and the kernels skip it (a batch of runs of unequal length parks each
        row whose last episode has ended). Next-step autoreset only: in same-step mode
        a finished row is reset within the step that ends it.

        Raises ``ValueError`` in same-step mode.
        """
        if self.autoreset_mode != AutoresetMode.NEXT_STEP:
            raise ValueError("park needs the NEXT_STEP autoreset mode")
        self.parked[i] = True
        self._done[i] = True

    def payload_sway(self, i: int) -> float:
        """Payload sway [m] of row ``i`` at its last observation
        (:func:`crane_env.envs.metrics.payload_sway`, as the single env's)."""
        return metrics.payload_sway(self._pts[i])

    def configure_task(self, **values: float) -> None:
        """Set task attributes shared by every row (:data:`TASK_ATTRIBUTES`).

        The arrival check reads the tolerances and the drive-rest scale at every
        step; ``move_scale`` applies from each row's next reset on. A method
        rather than attribute access so that it reaches envs in other processes
        (``env_method``, :mod:`agents.sharded`). Raises ``ValueError`` on an
        unknown name or a value that is not a positive finite number.
        """
        for name, value in values.items():
            if name not in TASK_ATTRIBUTES:
                raise ValueError(
                    f"configure_task: unknown attribute {name!r}; one of {TASK_ATTRIBUTES}"
                )
            v = float(value)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(
                    f"configure_task: {name} must be positive and finite, got {value!r}"
                )
            setattr(self.core, name, v)

    def render(self):
        """Frames of all sub-environments (``rgb_array``)."""
        if self.render_mode != "rgb_array":
            return None
        from crane_env.envs.render import CraneRenderer

        if not hasattr(self, "_renderer"):
            self._renderer = CraneRenderer(self.episodes[0].model)
        return tuple(
            self._renderer.render(ep.model, ep.x, target=ep.target_point) for ep in self.episodes
        )


class CraneTransportVectorEnv(CraneVectorEnv):
    """Vector version of ``crane_env/CraneTransport-v0``."""

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(num_envs, task="transport", **kwargs)


class CraneSwayDampingVectorEnv(CraneVectorEnv):
    """Vector version of ``crane_env/CraneSwayDamping-v0``."""

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(num_envs, task="sway_damping", **kwargs)


def make_sb3_vec_env(
    env_id: str = "crane_env/CraneTransport-v0", n_envs: int = 8, seed: int | None = None, **kwargs
):
    """An SB3 ``VecEnv`` stepping ``n_envs`` cranes in one compiled call (needs SB3)."""
    try:
        from stable_baselines3.common.vec_env.base_vec_env import VecEnv
    except ImportError as exc:  # pragma: no cover - depends on the installation
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "stable-baselines3 is not installed: pip install 'crane-env[train]'"
        ) from exc
    import gymnasium as gym

    spec = gym.spec(env_id)
    task = {"CraneTransport": "transport", "CraneSwayDamping": "sway_damping"}[spec.name]
    max_steps = kwargs.pop("max_episode_steps", spec.max_episode_steps)
    inner = CraneVectorEnv(
        n_envs,
        task=task,
        max_episode_steps=max_steps,
        autoreset_mode=AutoresetMode.SAME_STEP,
        **{**spec.kwargs, **kwargs},
    )

    class _Adapter(VecEnv):
        """SB3 view of :class:`CraneVectorEnv` (same-step autoreset, list of infos)."""

        def __init__(self) -> None:
            self.inner = inner  # before VecEnv.__init__, which queries render_mode
            super().__init__(n_envs, inner.single_observation_space, inner.single_action_space)
            self._seed = seed
            self._actions = None

        def reset(self):
            obs, infos = self.inner.reset(seed=self._seed)
            self._seed = None
            self.reset_infos = [info_row(infos, i) for i in range(self.num_envs)]
            return obs

        def step_async(self, actions) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self):
            obs, rew, term, trunc, infos = self.inner.step(self._actions)
            done = term | trunc
            rows = _rows(infos, self.num_envs)
            finals = _rows(infos["final_info"], self.num_envs) if done.any() else None
            out = []
            for i in range(self.num_envs):
                if done[i]:
                    info = finals[i]
                    info["terminal_observation"] = infos["final_obs"][i]
                    info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                    self.reset_infos[i] = rows[i]
                else:
                    info = rows[i]
                out.append(info)
            return obs, rew.astype(np.float32), term | trunc, out

        def close(self) -> None:
            self.inner.close()

        def seed(self, seed=None):
            self._seed = seed
            return [None if seed is None else seed + i for i in range(self.num_envs)]

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.inner, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None) -> None:
            setattr(self.inner, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [
                getattr(self.inner, method_name)(*args, **kwargs)
                for _ in self._get_indices(indices)
            ]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

        def _get_indices(self, indices):
            if indices is None:
                return range(self.num_envs)
            return [indices] if isinstance(indices, int) else indices

    return _Adapter()


def _rows(infos: dict, n: int) -> list[dict]:
    """``[info_row(infos, i) for i in range(n)]`` in one pass over the keys (same dicts, same
    values: numpy scalars and row views of the stacked arrays)."""
    out: list[dict] = [{} for _ in range(n)]
    for k, v in infos.items():
        if k.startswith("_") or k in ("final_obs", "final_info"):
            continue
        mask = infos.get("_" + k)
        vals = _rows(v, n) if isinstance(v, dict) else list(v)
        for i in range(n) if mask is None else np.flatnonzero(mask).tolist():
            out[i][k] = vals[i]
    return out


def info_row(infos: dict, i: int) -> dict:
    """Info of sub-env ``i`` from Gymnasium's dict-of-arrays vector info, as a single
    env's info: the entries whose mask ``_key`` marks row ``i``, nested dicts row by
    row; the masks and the same-step autoreset's ``final_obs`` / ``final_info`` left out."""
    out = {}
    for k, v in infos.items():
        if k.startswith("_") or k in ("final_obs", "final_info"):
            continue
        mask = infos.get("_" + k)
        if mask is not None and not mask[i]:
            continue
        out[k] = info_row(v, i) if isinstance(v, dict) else v[i]
    return out
