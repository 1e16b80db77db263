"""Reward, termination and observation of the rows of a vector env, batched.

:class:`BatchTask` computes for many cranes at once what
:meth:`crane_env.envs.core.TaskCore.evaluate` and
:meth:`crane_env.envs.core.TaskCore.observe` compute for one: the modal-energy
groups of all rows in one compiled call (:class:`crane_env.modal.energy.EnergyRows`),
the reward terms and the arrival check in another, the default observation
in a third, and the infos as columns (:func:`crane_env.envs.infos.stack_columns`).
The kernels repeat the single-crane arithmetic operation by operation (the
same order of additions, the squares through the C library's ``pow`` as
Python's ``**``), so the vector env stays bit for bit equal to N single envs;
``tests/envs/test_vector_batch.py`` checks it against the per-row route.

The per-row route stays for what is rare or unusual: a reset row, a row
whose integration failed, the ``full_state`` observation (only its reward is
batched) and reward weights that are not floats (an ``int`` success bonus
would be an ``int`` reward term; :attr:`BatchTask.enabled` is then False).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from crane_env.envs.infos import Column
from crane_env.envs.observation import default_obs_rows
from crane_env.modal.energy import EnergyRows
from crane_env.model.coordinates import Q_NAMES, QA, QA_DOT

if TYPE_CHECKING:
    from crane_env.envs.core import Episode, TaskCore

#: Reward terms in the order of ``info["reward_terms"]`` (and of their sum).
TERM_NAMES = ("progress", "time", "pendulum", "structural", "setpoint", "drive_speed",
              "action", "action_rate", "success", "arrival_sway", "failure")  # fmt: skip

_L = QA.start + 2  # rope length l [m]
_GAMMA_DOT, _X_TR_DOT, _L_DOT = range(QA_DOT.start, QA_DOT.stop)
_Q_V1, _Q_V2 = Q_NAMES.index("q_v1"), Q_NAMES.index("q_v2")


@njit(cache=True)
def _max(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a


@njit(cache=True)
def _min(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a``."""
    return b if b < a else a


@njit(cache=True)
def _rewards_kernel(rows, X, pts, target_point, target, actions, groups, w, prm, transport,
                    two, last, distance, hold, steps, terms, reward, horiz_out, dist_out,
                    done, jib, time_s):  # fmt: skip
    """Reward terms, arrival and episode bookkeeping of the rows ``rows`` (TaskCore.evaluate).

    ``w``: the weights in :data:`TERM_NAMES` order (without failure); ``prm``: control
    period [s], the three speed limits, position [m] and sway [m] tolerance, hold
    time [s], the drive-rest thresholds' scale; ``two`` = 2.0 at run time, so that
    the squares go through ``pow`` as Python's ``**`` does. ``last``, ``distance``,
    ``hold`` and ``steps`` are updated in place.
    """
    dt, v0, v1, v2 = prm[0], prm[1], prm[2], prm[3]
    tol_pos, tol_sway, hold_time, rest = prm[4], prm[5], prm[6], prm[7]
    for j in range(rows.size):
        k = rows[j]
        e_struct, sway = groups[k, 1], groups[k, 2]
        dx = pts[k, 0, 5] - target_point[k, 0]
        dy = pts[k, 1, 5] - target_point[k, 1]
        dz = pts[k, 2, 5] - target_point[k, 2]
        horiz = math.sqrt(dx * dx + dy * dy)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        a0 = _min(_max(actions[k, 0], -1.0), 1.0)
        a1 = _min(_max(actions[k, 1], -1.0), 1.0)
        a2 = _min(_max(actions[k, 2], -1.0), 1.0)
        l0, l1, l2 = last[k, 0], last[k, 1], last[k, 2]
        effort = (a0 * a0 + a1 * a1 + a2 * a2) / 3.0
        rate = (math.pow(a0 - l0, two) + math.pow(a1 - l1, two) + math.pow(a2 - l2, two)) / 3.0
        x = X[k]
        speed2 = (
            math.pow(x[_GAMMA_DOT] / v0, two) + math.pow(x[_X_TR_DOT] / v1, two)
            + math.pow(x[_L_DOT] / v2, two)
        ) / 3.0  # fmt: skip
        t = terms[k]
        t[0] = w[0] * (distance[k] - dist)
        t[1] = -w[1] * dt
        t[2] = -w[2] * sway * sway * dt
        t[3] = -w[3] * _max(e_struct, 0.0) / 100.0 * dt
        t[4] = -w[4] * dist * dist * dt
        t[5] = -w[5] * speed2 * dt
        t[6] = -w[6] * effort * dt
        t[7] = -w[7] * rate * dt
        t[8] = 0.0
        t[9] = 0.0
        t[10] = 0.0
        distance[k] = dist
        last[k, 0], last[k, 1], last[k, 2] = a0, a1, a2
        arrived = (
            horiz < tol_pos
            and abs(x[_L] - target[k, 2]) < tol_pos
            and sway < tol_sway
            and abs(x[_GAMMA_DOT]) < 1e-3 * rest
            and abs(x[_X_TR_DOT]) < 1e-2 * rest
        )
        hold[k] = hold[k] + dt if arrived else 0.0
        steps[k] += 1
        if transport and hold[k] >= hold_time - 1e-9:
            done[k] = True
            t[8] = w[8]
            t[9] = -w[9] * sway / tol_sway
        r = 0.0
        for m in range(11):
            r = r + t[m]
        reward[k] = r
        horiz_out[k] = horiz
        dist_out[k] = dist
        jib[k] = x[_Q_V1] + x[_Q_V2]
        time_s[k] = steps[k] * dt


class BatchTask:
    """The rows of a vector env: their episodes' tables and the batched step logic.

    Parameters
    ----------
    core
        The task (weights, tolerances, observation bounds) all rows share.
    n
        Number of rows.
    """

    def __init__(self, core: TaskCore, n: int) -> None:
        self.core = core
        self.n = int(n)
        w = core.weights
        weights = [w["progress"], w["time"], w["pendulum"], w["structural"],
                   w.get("setpoint", 0.0), w.get("drive_speed", 0.0), w["action"],
                   w["action_rate"], w["success"], w["arrival_sway"]]  # fmt: skip
        #: True if the rows' rewards are batched: every weight is a float (another type
        #: would change the types, or the precision, of the terms TaskCore.evaluate makes)
        self.enabled = all(isinstance(v, float) for v in weights)
        self.weights = np.array([float(v) for v in weights])
        self.params = np.array(
            [core.control_period, *core.v_max, core.tol_pos, core.tol_sway, core.hold_time,
             core.rest_speed_scale],
            dtype=np.float64,
        )
        self.energy = EnergyRows(self.n)
        n_obs = len(core.obs_low)
        self.target = np.zeros((self.n, 3))  # [rad, m, m]
        self.target_point = np.zeros((self.n, 3))  # [m]
        self.payload = np.zeros(self.n)  # [kg] the load cell's reading
        self.noise_sd = np.zeros((self.n, n_obs))
        self.noisy = np.zeros(self.n, dtype=bool)
        #: (N, 3) clipped normalised actions of the last :meth:`evaluate` (its rows)
        self.last_action = np.zeros((self.n, 3))
        self._two = 2.0

    def set_episode(self, i: int, ep: Episode) -> None:
        """Row ``i`` starts episode ``ep``: copy what the batched kernels read of it."""
        self.energy.set_row(i, ep.energy)
        self.target[i] = ep.target
        self.target_point[i] = ep.target_point
        self.payload[i] = ep.payload_reading
        self.noisy[i] = ep.noise_sd is not None
        if ep.noise_sd is not None:
            self.noise_sd[i] = ep.noise_sd

    def evaluate(
        self,
        episodes: list[Episode],
        rows: np.ndarray,
        actions: np.ndarray,
        X: np.ndarray,
        pts: np.ndarray,
        n_sat: np.ndarray,
        applied: np.ndarray,
        lag: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Column]]:
        """:meth:`TaskCore.evaluate` of the rows ``rows`` (integrated without failure).

        ``actions`` (N, 3) are the normalised actions as given, ``X`` (N, n_x) the
        states after the step, ``pts`` (N, 3, 6) their points [m], ``n_sat``,
        ``applied`` and ``lag`` the kernel's outputs. Updates the episodes as
        :meth:`TaskCore.evaluate` does. Returns per row (N; only ``rows`` set)
        the reward, terminated and the step count, and the infos as columns for
        :func:`crane_env.envs.infos.stack_columns`.
        """
        n = self.n
        core = self.core  # the arrival tolerances as they are now (a curriculum sets them)
        self.params[4:8] = (core.tol_pos, core.tol_sway, core.hold_time, core.rest_speed_scale)
        eps = [episodes[i] for i in rows.tolist()]
        last = np.zeros((n, 3))
        distance = np.zeros(n)
        hold = np.zeros(n)
        steps = np.zeros(n, dtype=np.int64)
        if eps:
            last[rows] = [ep.last_action for ep in eps]
            distance[rows] = [ep.distance for ep in eps]
            hold[rows] = [ep.hold for ep in eps]
            steps[rows] = [ep.steps for ep in eps]
        groups = self.energy.groups(X, rows).copy()
        terms = np.zeros((n, len(TERM_NAMES)))
        reward = np.zeros(n)
        horiz = np.zeros(n)
        dist = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        jib = np.zeros(n)
        time_s = np.zeros(n)
        _rewards_kernel(
            rows, X, pts, self.target_point, self.target, actions, groups, self.weights,
            self.params, self.core.task == "transport", self._two, last, distance, hold,
            steps, terms, reward, horiz, dist, done, jib, time_s,
        )  # fmt: skip
        for ep, s, d, h, a, t in zip(
            eps, steps[rows].tolist(), distance[rows].tolist(), hold[rows].tolist(),
            last[rows].tolist(), done[rows].tolist(), strict=True,
        ):  # fmt: skip
            ep.steps, ep.distance, ep.hold, ep.last_action = s, d, h, tuple(a)
            if t:
                ep.done_reason = "arrived"
        self.last_action = last
        cols: dict[str, Column] = {
            "saturated": (n_sat > 0, None),
            "applied_acceleration": (applied, None),
        }
        if lag is not None:
            cols["drive_lag_state"] = (lag.copy(), None)
        cols["reward_terms"] = {k: (terms[:, m], None) for m, k in enumerate(TERM_NAMES)}
        reason = np.full(n, None, dtype=object)
        reason[done] = "arrived"
        cols.update({
            "success": (done, None),
            "is_success": (done, None),
            "distance_m": (dist, None),
            "horizontal_error_m": (horiz, None),
            "sway_m": (groups[:, 2], None),
            "pendulum_energy_j": (groups[:, 0], None),
            "structural_energy_j": (groups[:, 1], None),
            "jib_tip_deflection_m": (jib, None),
            "time_s": (time_s, None),
            "termination_reason": (reason, done),
        })  # fmt: skip
        return reward, done, steps, cols

    def observe(
        self,
        episodes: list[Episode],
        rows: np.ndarray,
        X: np.ndarray,
        pts: np.ndarray,
        sens: np.ndarray,
        rngs: list[np.random.Generator],
        obs: np.ndarray,
    ) -> None:
        """:meth:`TaskCore.observe` of the rows ``rows`` into ``obs[rows]`` (float32).

        Call after :meth:`evaluate` of the same rows (their last actions). The
        noise of row ``i`` comes from ``rngs[i]`` or its episode's own
        generator, one draw per row as in the single env.
        """
        core = self.core
        if core.full_state:  # rare: the single-crane route
            for i in rows.tolist():
                ep = episodes[i]
                obs[i] = core.observe(ep, pts[i], sens[i], rngs[i])
            return
        out = np.empty((rows.size, len(core.obs_low)))
        default_obs_rows(rows, X, self.target, sens, self.payload, self.last_action, out)
        noisy = np.flatnonzero(self.noisy[rows])
        if noisy.size:
            z = np.empty((noisy.size, out.shape[1]))
            for j, i in enumerate(rows[noisy].tolist()):
                ep = episodes[i]
                z[j] = (rngs[i] if ep.rng is None else ep.rng).standard_normal(out.shape[1:])
            out[noisy] += self.noise_sd[rows[noisy]] * z
        np.clip(out, core.obs_low, core.obs_high, out=out)
        obs[rows] = out.astype(np.float32)
