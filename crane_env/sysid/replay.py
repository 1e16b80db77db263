"""Time-domain replay of one experiment, and the drive model's residuals.

Each experiment is simulated from its known initial state with its own drive
motion -- the ``*_cmd`` columns where logged, else the accelerations of the drive
encoders -- and compared with the measured IMU, rope-angle and drive signals:
per channel group ``z = rms(residual) / sqrt(noise^2 + (floor rms(signal))^2)``,
bias removed (:mod:`crane_env.sysid.diagnosis`, module docstring). ``free_decay``
records are not replayed (their initial disturbance is unknown).

For the level check (:func:`crane_env.sysid.level.level_check`) the replay also
returns, per IMU, the mean over the record of the measured minus the replayed
specific force in the IMU's x and y axes (``ReplayResult.offsets``).
"""

from __future__ import annotations

import math

import numpy as np

from crane_env.model.coordinates import N_X, QA, QA_DOT, ROPE_ANGLES, SLING_ANGLES
from crane_env.model.extensions import build_model
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.sysid.schema import CMD_COLUMNS
from crane_env.sysid.terms import (
    LEVEL_CHANNELS,
    REPLAY_FLOOR,
    REPLAY_GROUPS,
    ExperimentState,
    ReplayResult,
    dof_effects,
)

#: Drive encoder speeds, in the order of the drive coordinates q_a.
_VEL = ("gamma_dot", "x_tr_dot", "l_dot")
#: Absolute floor of each replay group's residual [rad/s, m/s^2, rad, m/s].
_ABS_FLOOR = {"jib_gyro": 1e-5, "jib_acc": 1e-4, "tower_gyro": 1e-5, "tower_acc": 1e-4,
              "sway": 1e-5, "drives": 1e-4}  # fmt: skip


def replay_experiment(ed: ExperimentState, effects: dict, params: CraneParameters,
                      s_jib: float, s_tower: float) -> ReplayResult | None:  # fmt: skip
    """Replay of ``ed`` on the model of ``params`` with ``effects`` (None: not replayable).

    ``s_jib``, ``s_tower``: the IMU positions [m] (:meth:`Campaign.sensor_positions`).
    """
    from crane_env.sysid.excitations import relative_equilibrium

    e = ed.exp
    if not ed.replayable:
        return None
    cols = [c for c in ("gamma", "x_tr", "l", *_VEL, *CMD_COLUMNS) if e.has(c)]
    tg, data, _ = e.resample(columns=cols)
    if len(tg) < 3:
        return None
    dt_s = float(tg[1] - tg[0])
    per = max(1, round(dt_s / 0.01))
    dt_model = dt_s / per
    op_pl = e.operating_point()
    op_h = OperatingPoint(0.0, e.hook_mass, e.sling_length)
    g0, xt0, l0 = data["gamma"][0], data["x_tr"][0], data["l"][0]
    v0 = np.array([data[c][0] for c in _VEL])
    dof = dof_effects(effects)
    if dof:  # stiff extra DOFs: a step within the integrator's stability (README)
        dt_stable = build_model(params, op_pl, dof).stable_step(xt0, l0)
        per = max(per, math.ceil(dt_s / dt_stable - 1e-9))
        dt_model = dt_s / per
    if e.excitation == "set_down":
        model = build_model(params, op_h, effects, dt_model)
        x0 = build_model(params, op_pl, dof).rest_state(g0, xt0, l0)
        x0[SLING_ANGLES] = 0.0
    elif e.excitation == "lift_off":
        model = build_model(params, op_pl, effects, dt_model)
        x0 = model.rest_state(g0, xt0, l0)
        xh = build_model(params, op_h, dof).rest_state(g0, xt0, l0)
        x0[: SLING_ANGLES.start] = xh[: SLING_ANGLES.start]
        x0[N_X:] = xh[N_X:]  # extra DOFs of the extended variant as under the hook alone
    elif e.excitation == "emergency_stop" and abs(v0[0]) > 0:
        model = build_model(params, op_pl, effects, dt_model)
        x0 = relative_equilibrium(model, xt0, l0, float(v0[0]))
        x0[QA.start] = g0
    else:
        model = build_model(params, op_pl, effects, dt_model)
        x0 = model.rest_state(g0, xt0, l0)
    x0[QA_DOT] = v0
    if ed.has_cmd:
        table = np.column_stack([data[c][:-1] for c in CMD_COLUMNS])
        filt = True
    else:
        table = np.column_stack([np.diff(data[c]) / dt_s for c in _VEL])
        filt = False
    vmax = np.max(np.abs(np.column_stack([data[c] for c in _VEL])), axis=0)
    model.lim = model.lim.copy()
    model.lim[:, 1] = np.maximum(model.lim[:, 1], np.max(np.abs(table), axis=0) * 1.000001)
    model.lim[:, 0] = np.maximum(model.lim[:, 0], vmax * 1.000001 + 1e-9)
    t_end = dt_s * len(table)
    if hasattr(model, "effects"):
        tr = model.simulate(x0, table, t_end, dt_s, filter_commands=filt)
    else:
        tr = model.simulate(x0, table, t_end, dt_s)
    idx = np.clip(np.rint((e.t - tg[0]) / dt_s).astype(int) * per, 0, len(tr.t) - 1)
    if tr.status != "ok" or len(tr.t) < len(table) * per + 1:
        return ReplayResult(e.id, {}, {}, np.full(1, 1e3), e.t, {}, tr.status)
    A = np.vstack([tr.a, tr.a[-1:]])
    S = np.empty((len(idx), 12))
    for r, i in enumerate(idx):
        s = model.sensors(tr.x[i], A[i], s_jib, s_tower)
        S[r] = np.concatenate([s["jib_gyro"], s["jib_acc"], s["tower_gyro"], s["tower_acc"]])
    sim: dict[str, np.ndarray] = {}
    names = [c for g in ("jib_gyro", "jib_acc", "tower_gyro", "tower_acc")
             for c in REPLAY_GROUPS[g]]  # fmt: skip
    for j, c in enumerate(names):
        sim[c] = S[:, j]
    phi_x, phi_y = range(ROPE_ANGLES.start, ROPE_ANGLES.stop)
    sim["sway_x"], sim["sway_y"] = tr.x[idx, phi_x], tr.x[idx, phi_y]
    for c, j in zip(_VEL, range(QA_DOT.start, QA_DOT.stop), strict=True):
        sim[c] = tr.x[idx, j]
    nrmse, z, scaled = {}, {}, []
    for g, chans in REPLAY_GROUPS.items():
        chans = tuple(c for c in chans if e.has(c))
        if not chans or (g == "drives" and not ed.has_cmd):
            continue  # encoder-driven replay reproduces the drives by construction
        num = den_sig = den = 0.0
        res_g = []
        for c in chans:
            y = e.column(c)
            r = y - sim[c]
            if g != "drives":
                r = r - r.mean()  # unknown constant bias
            yc = y - y.mean()
            num += float(r @ r)
            den_sig += float(yc @ yc)
            n = len(y)
            den += n * (ed.noise.get(c, 0.0) ** 2 + ed.floor.get(c, REPLAY_FLOOR) ** 2
                        * float(yc @ yc) / n + _ABS_FLOOR[g] ** 2)  # fmt: skip
            res_g.append(r)
        nrmse[g] = math.sqrt(num / den_sig) if den_sig > 0 else 0.0
        z[g] = math.sqrt(num / den)
        scaled.append(np.concatenate(res_g) / math.sqrt(den))
    offsets = {}
    for imu, (cx, cy) in LEVEL_CHANNELS.items():  # the level check: gravity in x and y
        if e.has(cx) and e.has(cy):
            o = (float(np.mean(e.column(cx) - sim[cx])), float(np.mean(e.column(cy) - sim[cy])))
            offsets[imu] = o
    return ReplayResult(e.id, nrmse, z, np.concatenate(scaled) if scaled else np.zeros(0),
                        e.t, sim, offsets=offsets)  # fmt: skip


def drive_residuals(ed: ExperimentState, params: CraneParameters, tau: float) -> np.ndarray:
    """Scaled residuals of the drive encoder speeds for commands lagged by ``tau`` [s].

    The drives are decoupled from the structure in the model (the drive
    coordinates follow the applied accelerations), so the drive model alone
    -- lag, then the limits of :func:`crane_env.model.kernels.drive_accel` --
    predicts them; normalised like the replay's ``drives`` group (the sum
    of squares is that group's ``z^2``).
    """
    from crane_env.model import kernels
    from crane_env.model.extensions import lag_filter

    e = ed.exp
    tg, data, _ = e.resample(columns=[*CMD_COLUMNS, *_VEL, "x_tr", "l", "gamma"])
    dt_s = float(tg[1] - tg[0])
    per = max(1, round(dt_s / 0.01))
    dt = dt_s / per
    u = np.repeat(np.column_stack([data[c][:-1] for c in CMD_COLUMNS]), per, axis=0)
    a, _ = lag_filter(u, tau, dt)
    lim = build_model(params, e.operating_point()).lim.copy()
    vmax = np.max(np.abs(np.column_stack([data[c] for c in _VEL])), axis=0)
    lim[:, 1] = np.maximum(lim[:, 1], np.max(np.abs(u), axis=0) * 1.000001)
    lim[:, 0] = np.maximum(lim[:, 0], vmax * 1.000001 + 1e-9)
    x = np.zeros(N_X)
    x[QA] = [data["gamma"][0], data["x_tr"][0], data["l"][0]]
    x[QA_DOT] = [data[c][0] for c in _VEL]
    v = np.empty((len(tg), 3))
    v[0] = x[QA_DOT]
    b = np.empty(3)
    for k in range(len(a)):
        kernels.drive_accel(x, a[k], lim, dt, b)
        x[QA] += x[QA_DOT] * dt + 0.5 * b * dt * dt
        x[QA_DOT] += b * dt
        if (k + 1) % per == 0:
            v[(k + 1) // per] = x[QA_DOT]
    idx = np.clip(np.rint((e.t - tg[0]) / dt_s).astype(int), 0, len(tg) - 1)
    res, den = [], 0.0
    for j, c in enumerate(_VEL):
        y = e.column(c)
        yc = y - y.mean()
        res.append(y - v[idx, j])
        den += len(y) * (ed.noise.get(c, 0.0) ** 2 + REPLAY_FLOOR**2 * float(yc @ yc) / len(y)
                         + _ABS_FLOOR["drives"] ** 2)  # fmt: skip
    return np.concatenate(res) / math.sqrt(den)


__all__ = ["replay_experiment", "drive_residuals"]
