"""Metrics of an episode measured on the simulated crane: payload sway and residual sway.

The evaluation of policies (:mod:`agents.evaluate`) reports them; the envs give
them for their current episode (:meth:`crane_env.envs.crane.CraneEnv.payload_sway`,
:meth:`crane_env.envs.crane.CraneEnv.residual_sway`). Both measure the payload's
horizontal displacement from the point below the trolley, from the kernels'
point positions, not the modal estimate of the reward (``info["sway_m"]``).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from crane_env.model import kernels as _k
from crane_env.model.coordinates import POINT_NAMES, QA_DOT

#: [s] simulated after the episode, drives braked to rest, to measure residual sway
RESIDUAL_WINDOW_S = 20.0
_TROLLEY = POINT_NAMES.index("trolley")
_PAYLOAD = POINT_NAMES.index("payload")


def payload_sway(points: np.ndarray) -> float:
    """Horizontal distance [m] of the payload from the point below the trolley.

    ``points``: (3, 6) positions of :data:`crane_env.model.coordinates.POINT_NAMES`
    in the Newtonian frame [m], as :func:`crane_env.model.kernels.observe_batch`
    returns them for one crane.
    """
    dx = points[0, _PAYLOAD] - points[0, _TROLLEY]
    dy = points[1, _PAYLOAD] - points[1, _TROLLEY]
    return float(math.hypot(dx, dy))


def residual_sway(core, ep, speeds: list | None = None) -> float:
    """Largest payload swing [m] while the drives are braked to rest for RESIDUAL_WINDOW_S.

    ``core``: the env's :class:`crane_env.envs.core.TaskCore`, ``ep`` its
    :class:`crane_env.envs.core.Episode` (typically at the end of the episode).
    The drives get the command that stops them within a control period
    (clipped to the acceleration limits) through the env's own integration
    (:meth:`crane_env.envs.core.TaskCore.advance`). With the ``drive_lag``
    effect the brake acts through the lag, as in the episode, and counts the
    speed the lag state will still add (``tau a_lag``): ``-(v + tau a_lag) / T``
    brings the drive to rest without reversing. Works on a copy; the episode
    is left as it was. ``speeds``, if given, gets the drive speeds (3) after
    every control period [rad/s, m/s, m/s].
    """
    ep = copy.copy(ep)  # advance() replaces ep.x / ep.lag, never writes into them
    model = ep.model
    dt = core.control_period
    per = round(dt / model.dt)
    resid = 0.0
    pts = np.zeros((1, 3, 6))
    sens = np.zeros((1, 12))
    for _ in range(round(RESIDUAL_WINDOW_S / dt)):
        v = ep.x[QA_DOT] if ep.lag is None else ep.x[QA_DOT] + ep.tau * ep.lag
        brake = np.clip(-v / dt, -core.a_max, core.a_max)
        status, _, _ = core.advance(ep, brake, per)
        if status != _k.OK:
            break
        _k.observe_batch(model.variant_index, ep.x[None], model.p[None], core.imu[None], pts, sens)
        resid = max(resid, payload_sway(pts[0]))
        if speeds is not None:
            speeds.append(ep.x[QA_DOT].copy())
    return resid
