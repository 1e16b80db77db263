"""Drive-limit bound of a transport: the shortest time the drives' limits allow.

Each drive (slewing, trolley, hoist) is a double integrator whose speed and
acceleration the simulation clips to the data sheet's limits
(:func:`crane_env.model.kernels.drive_accel`; the env scales its normalised
actions by the same acceleration limits). From rest to rest over a travel
``d`` no drive is faster than the bang-coast-bang profile at full
acceleration and full speed: ``t = 2 sqrt(d / a)`` when ``d < v^2 / a`` (a
triangle, full speed never reached), else ``t = d / v + v / a``. The drives
move simultaneously, so an episode's bound is the largest of the three times.

The bound ignores the sway, the control grid and the env's arrival criterion:
it is the time to bring every drive exactly onto its target, at rest. The env
counts a transport as arrived from the first step of a hold window in which
the payload is within ``position_tolerance`` (0.3 m) of its target point
horizontally and the rope length within 0.3 m of its target, with slewing and
trolley at rest but not necessarily the hoist
(:meth:`crane_env.envs.core.TaskCore.evaluate`). A transport time can
therefore be shorter than the bound by the time the drives need for their
last stretch inside the tolerance: about 1 s when the hoist is the slowest
drive (it may still move at arrival), more for a slewing move at a small radius,
where 0.3 m is a larger angle. ``transport time / bound`` says how far a
controller still is from what the drives can do: 1 is the drives' limit, the
surplus the time the sway control (or its lack) costs.
"""

from __future__ import annotations

import math

import numpy as np

from agents.policy import EpisodeContext, drive_distances

__all__ = ["drive_limit_bound", "drive_times", "time_over_bound", "trapezoid_time"]


def trapezoid_time(distance: float, v_max: float, a_max: float) -> float:
    """Duration of the fastest rest-to-rest move of one drive over ``distance``.

    Parameters
    ----------
    distance
        Signed travel [m or rad]; the sign does not matter.
    v_max, a_max
        Speed [m/s or rad/s] and acceleration [m/s^2 or rad/s^2] limits (> 0).

    Returns
    -------
    float
        ``2 sqrt(|d| / a_max)`` for a triangular move (``|d| < v_max^2 / a_max``),
        else ``|d| / v_max + v_max / a_max`` [s]; 0 for zero travel.
    """
    for name, v in (("v_max", v_max), ("a_max", a_max)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not math.isfinite(distance):
        raise ValueError(f"distance must be finite, got {distance}")
    d = abs(distance)
    if d >= v_max * v_max / a_max:  # reaches full speed: accelerate, coast, decelerate
        return d / v_max + v_max / a_max
    return 2.0 * math.sqrt(d / a_max)  # triangle: accelerate half way, decelerate


def drive_times(context: EpisodeContext) -> np.ndarray:
    """Fastest rest-to-rest move time of each drive from the episode's start to its target.

    Parameters
    ----------
    context
        Episode description: start, target and the drive limits ``v_max``
        [rad/s, m/s, m/s] and ``a_max`` [rad/s^2, m/s^2, m/s^2].

    Returns
    -------
    numpy.ndarray
        ``(3,)`` times [s] of slewing (the shortest way round), trolley and hoist.
    """
    dist = drive_distances(context)
    return np.array(
        [trapezoid_time(float(dist[i]), float(context.v_max[i]), float(context.a_max[i]))
         for i in range(3)]
    )  # fmt: skip


def drive_limit_bound(context: EpisodeContext) -> float | None:
    """The episode's drive-limit bound: the slowest drive's fastest move [s].

    Parameters
    ----------
    context
        Episode description (:func:`agents.policy.context_from_episode`).

    Returns
    -------
    float or None
        ``max(drive_times(context))`` [s] for a transport task (0 when every
        drive starts on its target); None for a task without a transport
        (sway damping).
    """
    if context.task != "transport":
        return None
    return float(drive_times(context).max())


def time_over_bound(transport_time_s: float, bound_s: float | None) -> float | None:
    """Transport time relative to the drive-limit bound.

    Parameters
    ----------
    transport_time_s
        The episode's transport time [s].
    bound_s
        Its drive-limit bound [s] (:func:`drive_limit_bound`), or None.

    Returns
    -------
    float or None
        ``transport_time_s / bound_s``; None without a bound or with a zero
        bound (nothing to move: no ratio).
    """
    if bound_s is None or bound_s <= 0.0:
        return None
    return transport_time_s / bound_s
