"""The default observation vector, for one crane and for the rows of a vector env.

Compiled kernels shared by :meth:`crane_env.envs.core.TaskCore.observe` (one
crane) and :class:`crane_env.envs.batch_reward.BatchTask` (the rows of a
vector env): both run the same code, so their observations are bit for bit
equal. The layout is :data:`crane_env.envs.core.OBS_FIELDS`; noise and
clipping to the bounds are applied by the callers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crane_env.model.coordinates import QA, QA_DOT, ROPE_ANGLES, ROPE_RATES

# state indices (crane_env.model.coordinates): drive positions and speeds, rope angles
# and their rates
_GAMMA, _X_TR, _L = range(QA.start, QA.stop)
_GAMMA_DOT, _X_TR_DOT, _L_DOT = range(QA_DOT.start, QA_DOT.stop)
_PHI_X, _PHI_Y = range(ROPE_ANGLES.start, ROPE_ANGLES.stop)
_PHI_X_DOT, _PHI_Y_DOT = range(ROPE_RATES.start, ROPE_RATES.stop)


def noise_vector(noise: dict[str, float]) -> np.ndarray:
    """Standard deviations of the default observation's noise (OBS_FIELDS order).

    ``noise`` maps the sensor kinds (``encoder``, ``speed``, ``rope_angle``,
    ``rope_rate``, ``gyro``, ``load_cell``) to standard deviations [rad, m, rad/s,
    m/s, kg]; missing kinds are noise-free, the last three entries (last action) too.
    """
    keys = ("encoder", "speed", "encoder", "encoder", "speed", "encoder", "encoder", "speed",
            "rope_angle", "rope_angle", "rope_rate", "rope_rate")  # fmt: skip
    return np.array(
        [noise.get(k, 0.0) for k in keys]
        + [noise.get("gyro", 0.0)] * 6
        + [noise.get("load_cell", 0.0), 0.0, 0.0, 0.0]
    )


@njit(cache=True)
def default_obs(x, target, sens, payload_mass, last_action, out):
    """The default observation vector (see OBS_FIELDS) into ``out``, before noise and clipping.

    ``x`` is the state, ``target`` (3) the drive targets [rad, m, m], ``sens`` (12)
    the IMU signals of :func:`crane_env.model.kernels.observe_batch`,
    ``payload_mass`` [kg] the load cell's reading and ``last_action`` (3) the
    last clipped, normalised action.
    """
    out[0] = (x[_GAMMA] - target[0] + math.pi) % (2.0 * math.pi) - math.pi
    out[1] = x[_GAMMA_DOT]
    out[2] = x[_X_TR]
    out[3] = x[_X_TR] - target[1]
    out[4] = x[_X_TR_DOT]
    out[5] = x[_L]
    out[6] = x[_L] - target[2]
    out[7] = x[_L_DOT]
    out[8] = x[_PHI_X]
    out[9] = x[_PHI_Y]
    out[10] = x[_PHI_X_DOT]
    out[11] = x[_PHI_Y_DOT]
    for i in range(3):
        out[12 + i] = sens[i]
        out[15 + i] = sens[6 + i]
        out[19 + i] = last_action[i]
    out[18] = payload_mass


@njit(cache=True)
def default_obs_rows(rows, X, target, sens, payload_mass, last_action, out):
    """:func:`default_obs` of the rows ``rows`` of a batch, into ``out[j]`` for ``rows[j]``.

    ``X`` (N, n_x), ``target`` (N, 3), ``sens`` (N, 12), ``payload_mass`` (N,) and
    ``last_action`` (N, 3) are indexed by row; ``out`` is (len(rows), 22).
    """
    for j in range(rows.size):
        k = rows[j]
        default_obs(X[k], target[k], sens[k], payload_mass[k], last_action[k], out[j])
