"""The residual-sway metric of many finished episodes at once (:class:`ResidualSwayBatch`).

The vector route of :func:`agents.evaluate.evaluate` measures the residual sway
of its episodes (:func:`crane_env.envs.metrics.residual_sway`: the drives braked
to rest for :data:`crane_env.envs.metrics.RESIDUAL_WINDOW_S`) in one compiled
batch instead of one episode after another, with the same numbers.
"""

from __future__ import annotations

import numpy as np

from crane_env.envs import metrics
from crane_env.envs.metrics import RESIDUAL_WINDOW_S, residual_sway
from crane_env.model import kernels
from crane_env.model.coordinates import QA_DOT
from crane_env.model.simulation import BatchModel

__all__ = ["ResidualSwayBatch"]


class ResidualSwayBatch:
    """:func:`crane_env.envs.metrics.residual_sway` of many finished episodes at once.

    Each episode added takes a free row of one :class:`BatchModel`; every
    :meth:`step` brakes all rows for one control period in one compiled call and
    measures their sway as the serial metric does (bit for bit: the same brake
    command, integrator and points kernel per row); :attr:`done` holds the ended
    windows' sway by key. Episodes with a drive lag (the ``drive_lag`` effect or a
    field range's draw), and any added while every row is busy, are measured at
    once by the serial metric.
    """

    def __init__(self, core, capacity: int) -> None:
        self.core, self.capacity, self.batch = core, capacity, None
        self.periods = round(RESIDUAL_WINDOW_S / core.control_period)
        self.keys: list = [None] * capacity
        self.busy = np.zeros(capacity, dtype=bool)
        self.left = np.zeros(capacity, dtype=np.int64)
        self.resid = np.zeros(capacity)
        self.done: dict = {}  # key -> residual sway [m] of the windows that have ended

    def add(self, key, ep) -> None:
        """Start the residual-sway window of episode ``ep`` (at its end) under ``key``."""
        free = np.flatnonzero(~self.busy)
        if ep.lag is not None or len(free) == 0:
            self.done[key] = residual_sway(self.core, ep)
            return
        i = int(free[0])
        if self.batch is None:
            self.batch = BatchModel([ep.model] * self.capacity)
            self.X = np.tile(ep.x, (self.capacity, 1))
            self.S = np.tile(self.core.imu, (self.capacity, 1))
            self.pts = np.zeros((self.capacity, 3, 6))
            self.sens = np.zeros((self.capacity, 12))
        else:
            self.batch.set_model(i, ep.model)
        self.X[i] = ep.x
        self.keys[i], self.busy[i], self.left[i], self.resid[i] = key, True, self.periods, 0.0

    def step(self) -> None:
        """One control period of braking for every busy row."""
        if not self.busy.any():
            return
        core, b, dt = self.core, self.batch, self.core.control_period
        brake = np.clip(-self.X[:, QA_DOT] / dt, -core.a_max, core.a_max)
        brake[~self.busy] = 0.0
        status = np.where(self.busy, kernels.OK, -1).astype(np.int64)
        prev = self.X.copy()
        b.step(self.X, brake, dt, status)
        failed = self.busy & (status != kernels.OK)
        self.X[failed] = prev[failed]  # the metric stops at the last finite state
        kernels.observe_batch(b.variant_index, self.X, b.P, self.S, self.pts, self.sens)
        for i in np.flatnonzero(self.busy):
            if not failed[i]:
                self.resid[i] = max(self.resid[i], metrics.payload_sway(self.pts[i]))
                self.left[i] -= 1
            if failed[i] or self.left[i] == 0:
                self.done[self.keys[i]] = float(self.resid[i])
                self.busy[i] = False

    def drain(self) -> None:
        """Step until every window has ended."""
        while self.busy.any():
            self.step()
