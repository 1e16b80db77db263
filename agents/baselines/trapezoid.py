"""Operator-style time-optimal trapezoidal drive profiles (no sway control).

All three drives (slewing, trolley, hoist) start together at t = 0 and move
time-optimally on the control grid from the episode's start to its target
(:func:`crane_env.model.profiles.trapezoid`: each drive arrives at rest exactly on
its target, accelerations ``<= a_max``, coasting speed ``<= v_max``); after
the profile the commands are zero. This is what an operator with a joystick
at full deflection does, and the baseline every sway controller has to beat.
"""

from __future__ import annotations

import numpy as np

from agents.policy import EpisodeContext, drive_distances
from crane_env.model.profiles import trapezoid

#: Drive order of actions, profiles and contexts.
DRIVES = ("slew", "trolley", "hoist")


def trapezoid_profiles(
    context: EpisodeContext,
    accel_fraction: float | np.ndarray = 1.0,
    speed_fraction: float | np.ndarray = 1.0,
) -> list[np.ndarray]:
    """Time-optimal acceleration sequence of each drive from start to target.

    Parameters
    ----------
    context
        Episode description (start, target, limits, control period).
    accel_fraction, speed_fraction
        Fractions (scalar or one per drive, in (0, 1]) of ``a_max`` and
        ``v_max`` the profile may use (1: the data-sheet limits).

    Returns
    -------
    list of numpy.ndarray
        Per drive, accelerations [rad/s^2, m/s^2, m/s^2] per control interval.
    """
    fa = np.broadcast_to(np.asarray(accel_fraction, float), (3,))
    fv = np.broadcast_to(np.asarray(speed_fraction, float), (3,))
    if np.any(fa <= 0) or np.any(fa > 1) or np.any(fv <= 0) or np.any(fv > 1):
        raise ValueError("accel_fraction and speed_fraction must lie in (0, 1]")
    dist = drive_distances(context)
    return [
        trapezoid(
            float(dist[i]),
            float(context.v_max[i] * fv[i]),
            float(context.a_max[i] * fa[i]),
            context.control_period,
        )
        for i in range(3)
    ]


def stack_profiles(profiles: list[np.ndarray]) -> np.ndarray:
    """Pad per-drive sequences with zeros to one ``(n, 3)`` table."""
    n = max((len(p) for p in profiles), default=0)
    table = np.zeros((n, 3))
    for i, p in enumerate(profiles):
        table[: len(p), i] = p
    return table


def integrate_profile(
    table: np.ndarray, start: np.ndarray, interval: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact drive positions and speeds at the grid points of a held-acceleration table.

    Parameters
    ----------
    table
        ``(n, 3)`` accelerations held over each interval.
    start
        ``(3,)`` drive positions at t = 0 (at rest).
    interval
        Control interval [s].

    Returns
    -------
    pos, vel
        ``(n + 1, 3)`` positions [rad, m, m] and speeds at ``t = k interval``.
    """
    n = len(table)
    pos = np.empty((n + 1, 3))
    vel = np.empty((n + 1, 3))
    pos[0] = start
    vel[0] = 0.0
    for k in range(n):
        a = table[k]
        pos[k + 1] = pos[k] + vel[k] * interval + 0.5 * a * interval**2
        vel[k + 1] = vel[k] + a * interval
    return pos, vel


class ProfilePolicy:
    """Play a precomputed ``(n, 3)`` acceleration table open loop, then zeros.

    Subclasses set :attr:`table` in :meth:`reset`. Actions are the table
    divided by ``a_max`` and clipped to [-1, 1] (a no-op for in-limit tables).
    """

    name = "profile"

    def __init__(self) -> None:
        self.table = np.zeros((0, 3))
        self._a_max = np.ones(3)
        self._k = 0

    def _set_table(self, context: EpisodeContext, table: np.ndarray) -> None:
        self.table = np.asarray(table, float).reshape(-1, 3)
        self._a_max = np.asarray(context.a_max, float)
        self._k = 0

    @property
    def duration(self) -> float:
        """Number of non-zero-command intervals (profile length) [intervals]."""
        return len(self.table)

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """Next row of the table, normalised to [-1, 1] (zeros after the profile)."""
        k = self._k
        self._k += 1
        if k >= len(self.table):
            return np.zeros(3, dtype=np.float32)
        return np.clip(self.table[k] / self._a_max, -1.0, 1.0).astype(np.float32)


class TrapezoidPolicy(ProfilePolicy):
    """Simultaneous time-optimal trapezoids of slewing, trolley and hoist (no sway control).

    Parameters
    ----------
    accel_fraction, speed_fraction
        Fraction of the acceleration and speed limits used (1: time-optimal).
    name
        Policy name in evaluation tables.
    """

    def __init__(
        self, accel_fraction: float = 1.0, speed_fraction: float = 1.0, name: str = "trapezoid"
    ) -> None:
        super().__init__()
        self.name = name
        self.accel_fraction = accel_fraction
        self.speed_fraction = speed_fraction

    def reset(self, context: EpisodeContext) -> None:
        """Design the three trapezoids of the episode."""
        profiles = trapezoid_profiles(context, self.accel_fraction, self.speed_fraction)
        self._set_table(context, stack_profiles(profiles))
