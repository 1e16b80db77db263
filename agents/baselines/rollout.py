"""Compiled rollouts of drive tables on one crane model, for the reference planner.

:func:`rollouts` drives one crane (:class:`crane_env.model.simulation.CraneModel`'s
parameter vector, damping, drive limits) from one initial state through N tables
of drive accelerations, each held over a control period, in one compiled call:
each rollout has its own frozen DOFs and its own integrator step, so that a
reduced model (some structural DOFs held, a longer step) and the full one run
side by side. The step is :func:`crane_env.model.kernels.integrate`, with its
drive model (limits, clamping) and status codes; only the loop over the control
periods is moved out of Python (:mod:`agents.baselines.planning` calls it a few
times per episode on tables of a few hundred periods).

The functions are ``cache=True``: numba's on-disk cache is invalidated by a
change of this file, not of the kernels it inlines (a documented limitation of
numba's caching, shared by :mod:`crane_env.model.kernels` and the generated
kernels): after a change of :func:`crane_env.model.kernels.integrate` or of the
model's generated kernels, delete this folder's ``__pycache__``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crane_env.model.kernels import OK, integrate


@njit(cache=True, nogil=True)
def rollout(variant, x0, table, p, D, frozen, lim, dt, n_sub, tab_a, tab_b, out):
    """States ``out`` (n + 1, n_x) at the control instants of ``table`` (n, 3) from ``x0``.

    ``n_sub`` integrator steps of ``dt`` [s] per row of ``table`` [rad/s^2, m/s^2,
    m/s^2]; ``frozen`` (n_m) DOFs held. Returns the integrator status
    (:data:`crane_env.model.kernels.OK` or the first failure; the rows after a
    failure repeat the last state reached).
    """
    x = x0.copy()
    a_mean = np.empty(3)
    out[0] = x
    for k in range(table.shape[0]):
        status, _ = integrate(variant, x, table[k], p, D, frozen, lim, dt, n_sub, a_mean,
                              tab_a, tab_b)  # fmt: skip
        out[k + 1] = x
        if status != OK:
            for j in range(k + 2, out.shape[0]):
                out[j] = x
            return status
    return OK


@njit(cache=True, nogil=True)
def rollouts(variant, x0, tables, p, D, frozen, lim, dt, n_sub, tab_a, tab_b, out, status):
    """:func:`rollout` of each of ``tables`` (N, n, 3) with its own ``frozen[i]`` (N, n_m),
    ``dt[i]`` [s] and ``n_sub[i]``; states into ``out`` (N, n + 1, n_x), status into
    ``status`` (N)."""
    for i in range(tables.shape[0]):
        status[i] = rollout(variant, x0, tables[i], p, D, frozen[i], lim, dt[i], n_sub[i],
                            tab_a, tab_b, out[i])  # fmt: skip
