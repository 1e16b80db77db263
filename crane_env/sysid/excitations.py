"""The virtual crane's excitations: one record simulated at one operating point.

:func:`simulate_experiment` runs one of the campaign format's excitations
(``docs/measurements.md``) on :class:`crane_env.model.simulation.CraneModel` (or a
model with extensions, through ``factory``); :mod:`crane_env.sysid.recording`
samples the run into measurement columns and :func:`crane_env.sysid.virtual.make_campaign`
writes the campaign.

* ``lift_off``: starts from the rest position of the hook-only model (the
  payload rests on the ground); at t = 0 the model switches to the one with the
  payload, which hangs at rest under the hook while the structure is still in
  the hook-only position. **The payload's weight moves onto the structure
  instantly** (a step load; a real lift-off takes a fraction of a second, which
  excites the higher structural modes somewhat less).
* ``set_down``: the reverse: from the rest position with the payload, at t = 0
  the model switches to the hook-only model (the weight leaves instantly).
* ``emergency_stop``: steady slewing at ``slewing_speed`` (the relative
  equilibrium of the rotating crane, so no start-up sway), braking at t = 0 with
  the data sheet's ``drives.slewing.emergency_deceleration`` (the drive-limit
  array is widened for it, as in :mod:`crane_env.model.scenarios`).
* ``free_decay``: every linear mode of the rest position excited with a seeded
  random phase and energy, drives at rest.
* ``maneuver``: simultaneous time-optimal trapezoid moves of the three drives
  (seeded distances), commanded accelerations logged in ``*_cmd``.

Modal damping ratios per mode kind (eq. 40): :func:`crane_env.modal.damping.damping_ratios`,
:func:`crane_env.modal.damping.apply_damping`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from crane_env.modal.damping import STRUCTURAL_KINDS, apply_damping, damping_ratios
from crane_env.model import profiles
from crane_env.model.coordinates import N_X, QA, QA_DOT, SLING_ANGLES
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel
from crane_env.sysid.schema import EXCITATIONS


# =========================================================== simulation
def relative_equilibrium(model: CraneModel, x_tr: float, l: float, rate: float) -> np.ndarray:
    """State of steady slewing at ``rate`` [rad/s]: q_ddot_m = 0 with q_dot_m = 0 (Newton)."""
    x = model.rest_state(0.0, x_tr, l)
    x[QA_DOT.start] = rate  # slewing speed
    act = np.flatnonzero(~model.frozen)  # rows of q_m that move
    free = model.qm_index[act]  # their state indices
    for _ in range(30):
        f = model.accelerations(x, (0.0, 0.0, 0.0))[act]
        if np.max(np.abs(f)) < 1e-12:
            break
        J = np.empty((len(free), len(free)))
        for j, i in enumerate(free):
            h = 1e-7
            xp = x.copy()
            xp[i] += h
            J[:, j] = (model.accelerations(xp, (0.0, 0.0, 0.0))[act] - f) / h
        dq = np.linalg.solve(J, -f)
        x[free] += dq
        if np.max(np.abs(dq)) < 1e-13:
            break
    return x


def _modal_kick(model: CraneModel, x0: np.ndarray, rng: np.random.Generator,
                e_pend: float, e_struct: float) -> np.ndarray:  # fmt: skip
    """Rest state plus every linear mode with a random energy [J] and phase."""
    from crane_env.modal.analysis import modal_analysis

    _, x_tr, l = (float(v) for v in x0[QA])
    res = modal_analysis(model, x_tr, l, check=False)
    x = x0.copy()
    for i in range(res.n_modes):
        e = e_pend if res.kinds[i] in ("pendulum", "double_pendulum") else e_struct
        e *= rng.uniform(0.3, 1.0)
        w = res.omega[i]
        amp = math.sqrt(2.0 * e) / w  # mass-normalised shapes: E = w^2 a^2 / 2
        ph = rng.uniform(0.0, 2 * np.pi)
        x[model.qm_index] += res.shapes[:, i] * amp * math.cos(ph)
        x[model.qdm_index] += res.shapes[:, i] * amp * w * math.sin(ph)
    return x


@dataclass
class SimulatedRun:
    """One simulated record at the integrator step."""

    model: CraneModel
    t: np.ndarray
    x: np.ndarray
    a: np.ndarray  # applied accelerations per step (n,)
    cmd: np.ndarray | None  # commanded accelerations per step (n,)
    status: str


def _simulate(model: CraneModel, x0: np.ndarray, table: np.ndarray, interval: float,
              lim: np.ndarray | None = None) -> SimulatedRun:  # fmt: skip
    saved = model.lim
    if lim is not None:
        model.lim = lim
    try:
        tr = model.simulate(x0, table, len(table) * interval, interval)
    finally:
        model.lim = saved
    a = np.vstack([tr.a, tr.a[-1:] if len(tr.a) else np.zeros((1, 3))])
    per = round(interval / model.dt)
    cmd = np.repeat(table, per, axis=0)
    cmd = np.vstack([cmd, cmd[-1:]])[: len(tr.t)]
    return SimulatedRun(model, tr.t, tr.x, a, cmd, tr.status)


def simulate_experiment(
    excitation: str,
    params: CraneParameters,
    point: Mapping[str, float],
    duration: float,
    rng: np.random.Generator,
    factory: Callable[[OperatingPoint], CraneModel],
    damping: Mapping[str, float] | float | None = None,
    slewing_speed: float | None = None,
    interval: float = 0.1,
    free_decay_energy: tuple[float, float] = (30.0, 20.0),
) -> tuple[SimulatedRun, dict]:
    """Simulate one excitation at one operating point; returns the run and its metadata."""
    x_tr, l = point["trolley_position"], point["rope_length"]
    op = OperatingPoint(point["payload_mass"], point["hook_mass"], point["sling_length"])
    hook_op = OperatingPoint(0.0, point["hook_mass"], point["sling_length"])
    n = round(duration / interval)
    if n < 1 or abs(n * interval - duration) > 1e-9 * max(1.0, duration):
        raise ValueError(f"duration {duration} s must be a multiple of {interval} s")
    table = np.zeros((n, 3))
    meta: dict = {"slewing_speed": 0.0}
    lim = None
    if excitation in ("lift_off", "set_down"):
        if op.payload_mass <= 0:
            raise ValueError(f"{excitation} needs a payload")
        m_pl, m_h = factory(op), factory(hook_op)
        rest_pl, rest_h = m_pl.rest_state(0.0, x_tr, l), m_h.rest_state(0.0, x_tr, l)
        if excitation == "lift_off":
            model = m_pl
            x0 = rest_pl.copy()
            # structure and rope as before; payload at rest under the hook
            x0[: SLING_ANGLES.start] = rest_h[: SLING_ANGLES.start]
            x0[N_X:] = rest_h[N_X:]  # extended variant: rope stretch, gear twist, jib bending
        else:
            model = m_h
            x0 = rest_pl.copy()
            x0[SLING_ANGLES] = 0.0  # frozen lower pendulum of the hook-only model
        apply_damping(model, x_tr, l, damping)
    elif excitation == "emergency_stop":
        model = factory(op)
        apply_damping(model, x_tr, l, damping)
        v = model.lim[0, 0] if slewing_speed is None else float(slewing_speed)
        decel = model.params.slewing.emergency_deceleration
        if not math.isfinite(decel):
            raise ValueError("the data sheet gives no drives.slewing.emergency_deceleration")
        lim = model.lim.copy()
        lim[0, 1] = max(lim[0, 1], decel)
        lim[0, 0] = max(lim[0, 0], abs(v))
        n_brake = math.ceil(abs(v) / decel / interval - 1e-9)
        if n_brake > n:
            raise ValueError(f"an emergency stop needs more than {n_brake * interval} s")
        table[:n_brake, 0] = -v / (n_brake * interval)
        x0 = relative_equilibrium(model, x_tr, l, v)
        meta["slewing_speed"] = float(v)
    elif excitation == "free_decay":
        model = factory(op)
        apply_damping(model, x_tr, l, damping)
        x0 = _modal_kick(model, model.rest_state(0.0, x_tr, l), rng, *free_decay_energy)
    elif excitation == "maneuver":
        model = factory(op)
        apply_damping(model, x_tr, l, damping)
        x0 = model.rest_state(0.0, x_tr, l)
        p = model.params
        slew = rng.uniform(0.2, 0.8) * rng.choice([-1.0, 1.0])
        tr_lo, tr_hi = p.trolley.min_position + 1.0, p.trolley.max_position - 1.0
        # stay within the load chart: only move the trolley inwards if the payload needs it
        hi_ok = max(x for x in np.linspace(tr_lo, tr_hi, 200)
                    if op.payload_mass <= p.max_payload(x))  # fmt: skip
        target = rng.uniform(tr_lo, min(tr_hi, hi_ok))
        ho_lo, ho_hi = p.hoist.min_position + 1.0, p.hoist.max_position - 1.0
        hoist = float(np.clip(l + rng.uniform(-4.0, 4.0), ho_lo, ho_hi)) - l
        # shrink the moves until they end within the first half of the record
        # (the second half is a free decay, usable for identification too)
        k = 1.0
        while True:
            try:
                table = profiles.move(n // 2, interval, model.lim, slew=k * slew,
                                      trolley=k * (target - x_tr), hoist=k * hoist)  # fmt: skip
                break
            except ValueError:
                k *= 0.8
                if k < 1e-3:
                    raise
        table = np.vstack([table, np.zeros((n - n // 2, 3))])
        slew, target, hoist = k * slew, x_tr + k * (target - x_tr), k * hoist
        meta["description"] = (
            f"maneuver: slew {slew:.3f} rad, trolley to {target:.2f} m, rope by {hoist:+.2f} m"
        )
    else:
        raise ValueError(f"unknown excitation {excitation!r}; expected one of {EXCITATIONS}")
    run = _simulate(model, x0, table, interval, lim)
    if run.status != "ok":
        raise RuntimeError(f"{excitation} at {dict(point)}: simulation failed ({run.status})")
    return run, meta


__all__ = [
    "SimulatedRun", "simulate_experiment", "relative_equilibrium", "damping_ratios",
    "apply_damping", "STRUCTURAL_KINDS",
]  # fmt: skip
