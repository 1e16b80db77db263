"""The virtual crane's instruments: sampled columns of a simulated run, noise, bias, gaps.

IMU signals are :meth:`crane_env.model.simulation.CraneModel.sensors` at the
campaign's sensor positions (angular rate and specific force in the sensor's own
axes); ``sway_x`` / ``sway_y`` are the rope angles ``phi_x`` / ``phi_y``; the drive
columns are the drive states ``gamma, x_tr, l`` and their rates. Each measured
column gets a constant bias (drawn per record) and white Gaussian noise; the
``*_cmd`` columns are the controller's commands and stay exact.

Two loggers, chosen by the arguments of :func:`record_columns`:

* the **ideal** one (:data:`DEFAULT_NOISE`, :data:`DEFAULT_BIAS`): IMUs and rope
  angle sampled from the integrator steps with bias and noise, drive columns
  exact, IMU axes exactly along the structure's;
* the **realistic** one (:data:`REALISTIC_NOISE`, :data:`REALISTIC_BIAS`,
  :data:`ENCODER_RESOLUTION`, an anti-alias ``cutoff`` and IMU ``rotations``): the
  analog channels (IMUs, rope angle) are computed at every integrator step, get
  their white noise there, pass the logger's causal Butterworth low-pass
  (:func:`anti_alias_sos`, started in its steady state) and are then sampled;
  each IMU's axes are turned by a fixed small rotation (mounting misalignment);
  the encoders (``gamma, x_tr, l``) are quantised to their resolution after
  noise and bias; the drive speeds carry the converter's noise and bias.

The noise standard deviations are those of the *recorded* column: white noise at
the integrator step is scaled by the filter's noise gain. :func:`drop_rows`
removes runs of rows (gaps in ``t``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping

import numpy as np

from crane_env.model.coordinates import QA, QA_DOT, ROPE_ANGLES
from crane_env.sysid.excitations import SimulatedRun
from crane_env.sysid.schema import CMD_COLUMNS, DRIVE_COLUMNS, IMU_COLUMNS, SWAY_COLUMNS

#: White noise standard deviation per channel group [rad/s, m/s^2, rad]. MEMS IMUs of the
#: industrial class: gyro noise density about 0.002 deg/s/sqrt(Hz) and accelerometer
#: noise density about 100 micro-g/sqrt(Hz) over a 20-25 Hz logger bandwidth give
#: 2e-4 rad/s and 5e-3 m/s^2 rms; a rope angle sensor resolves about 0.05 deg.
DEFAULT_NOISE = {"gyro": 2e-4, "acc": 5e-3, "sway": 1e-3}
#: Standard deviation of the constant per-channel bias [rad/s, m/s^2, rad]: the turn-on
#: bias repeatability and temperature drift of a MEMS IMU calibrated at installation
#: (0.03 deg/s, 2 milli-g), and the zero of a rope angle sensor (0.1 deg).
DEFAULT_BIAS = {"gyro": 5e-4, "acc": 2e-2, "sway": 2e-3}
#: Noise of the drive columns as a crane's converters and encoders report them [rad, rad/s,
#: m, m/s]. Slewing angle: absolute encoder on the slewing pinion, play of the gear
#: (5e-5 rad, 2 mm at the jib tip). Trolley position and rope length: winch drum
#: encoders, rope slip and drum layering (1 mm). Speeds: the converters' speed
#: estimates, ripple of about 0.1-0.25 % of the drive's maximum speed
#: (0.084 rad/s, 1 m/s, 0.8 m/s on the reference crane).
DRIVE_NOISE = {"gamma": 5e-5, "gamma_dot": 2e-4, "x_tr": 1e-3, "x_tr_dot": 1e-3,
               "l": 1e-3, "l_dot": 1e-3}  # fmt: skip
#: Per-record bias of the drive columns [rad, rad/s, m, m/s]: the encoders' referencing
#: (an arbitrary slewing zero, trolley rope stretch, the rope length on the drum
#: layer) and a speed offset of about 0.05 % of the maximum speed.
DRIVE_BIAS = {"gamma": 2e-3, "gamma_dot": 5e-5, "x_tr": 1e-2, "x_tr_dot": 5e-4,
              "l": 2e-2, "l_dot": 5e-4}  # fmt: skip
#: Encoder quanta [rad, m]: a 16-bit slewing encoder geared to the ring (1e-4 rad,
#: 4 mm at the jib tip), 1 mm on the trolley and hoist drums.
ENCODER_RESOLUTION = {"gamma": 1e-4, "x_tr": 1e-3, "l": 1e-3}
#: Realistic logger: every measured column noisy and biased.
REALISTIC_NOISE = {**DEFAULT_NOISE, **DRIVE_NOISE}
REALISTIC_BIAS = {**DEFAULT_BIAS, **DRIVE_BIAS}
#: Ideal logger: the drive columns exact (keys present so that they can be switched on).
IDEAL_NOISE = {**DEFAULT_NOISE, **{k: 0.0 for k in DRIVE_NOISE}}
IDEAL_BIAS = {**DEFAULT_BIAS, **{k: 0.0 for k in DRIVE_BIAS}}
#: Order of the logger's anti-alias Butterworth low-pass.
FILTER_ORDER = 4
#: Anti-alias cutoff as a fraction of the sample rate (20 Hz at 50 Hz).
CUTOFF_FRACTION = 0.4
#: State indices of DRIVE_COLUMNS: gamma, gamma_dot, x_tr, x_tr_dot, l, l_dot.
_DRIVE_STATE = tuple(j for pair in zip(range(QA.start, QA.stop), range(QA_DOT.start, QA_DOT.stop),
                                       strict=True) for j in pair)  # fmt: skip
_IMUS = ("jib_imu", "tower_imu")


def noise_spec(spec, default: dict) -> dict:
    """Noise or bias standard deviations per channel group from a spec.

    ``spec``: ``None`` (all zero), a dict of some of ``default``'s keys (the others
    keep their defaults) or a number (a factor on every default).
    """
    if spec is None:
        return {k: 0.0 for k in default}
    if isinstance(spec, Mapping):
        unknown = set(spec) - set(default)
        if unknown:
            raise ValueError(
                f"unknown noise/bias key(s) {sorted(unknown)}; allowed {list(default)}"
            )
        return {**default, **{k: float(v) for k, v in spec.items()}}
    return {k: float(spec) * v for k, v in default.items()}  # a scale of the defaults


@functools.lru_cache(maxsize=16)
def anti_alias_sos(cutoff: float, fs: float, order: int = FILTER_ORDER) -> np.ndarray:
    """Second-order sections of the logger's digital Butterworth low-pass.

    ``cutoff`` [Hz] at the rate ``fs`` [Hz] of the simulation steps (bilinear
    transform with pre-warping, :func:`scipy.signal.butter`).
    """
    from scipy.signal import butter

    if not (0.0 < cutoff < 0.5 * fs):
        raise ValueError(f"anti-alias cutoff {cutoff} Hz must lie in (0, {0.5 * fs:g}) Hz "
                         f"(half the simulation rate {fs:g} Hz)")  # fmt: skip
    return butter(order, cutoff, fs=fs, output="sos")


@functools.lru_cache(maxsize=16)
def noise_gain(cutoff: float, fs: float, order: int = FILTER_ORDER) -> float:
    """rms gain of :func:`anti_alias_sos` on white noise: ``sqrt(sum h_k^2)``."""
    from scipy.signal import sosfilt

    imp = np.zeros(max(64, int(40 * fs / cutoff)))
    imp[0] = 1.0
    return float(math.sqrt(np.sum(sosfilt(anti_alias_sos(cutoff, fs, order), imp) ** 2)))


def low_pass(y: np.ndarray, cutoff: float, fs: float, y0: float | None = None) -> np.ndarray:
    """Causal anti-alias filter of a signal at the simulation rate ``fs`` [Hz].

    The filter starts in its steady state for the constant input ``y0`` (default
    ``y[0]``): the logger has been running before the record starts.
    """
    from scipy.signal import sosfilt, sosfilt_zi

    sos = anti_alias_sos(cutoff, fs)
    zi = sosfilt_zi(sos) * (y[0] if y0 is None else y0)
    return sosfilt(sos, y, zi=zi)[0]


def rotation_matrix(rotvec) -> np.ndarray:
    """Rotation matrix of a rotation vector [rad] (axis times angle, Rodrigues)."""
    v = np.asarray(rotvec, dtype=float)
    th = float(np.linalg.norm(v))
    if th == 0.0:
        return np.eye(3)
    k = v / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def sensor_signals(run: SimulatedRun, rows: np.ndarray, s_jib: float, s_tower: float,
                   rotations: Mapping[str, np.ndarray] | None = None) -> np.ndarray:  # fmt: skip
    """IMU signals (len(rows), 12) in IMU_COLUMNS order at the run's ``rows``.

    ``rotations``: per IMU (``jib_imu``, ``tower_imu``) the 3x3 matrix whose columns
    are the IMU's axes in the structure's sensor frame; a vector ``v`` then reads
    ``R^T v``.
    """
    S = np.empty((len(rows), 12))
    for r, i in enumerate(rows):
        s = run.model.sensors(run.x[i], run.a[i], s_jib, s_tower)
        S[r] = np.concatenate([s["jib_gyro"], s["jib_acc"], s["tower_gyro"], s["tower_acc"]])
    for k, imu in enumerate(_IMUS):
        R = (rotations or {}).get(imu)
        if R is not None:
            for c in (6 * k, 6 * k + 3):  # gyro, acc
                S[:, c : c + 3] = S[:, c : c + 3] @ np.asarray(R)
    return S


def record_columns(run: SimulatedRun, s_jib: float, s_tower: float, sample_rate: float,
                   rng: np.random.Generator, noise: dict, bias: dict, sway: bool = True,
                   cmd: bool = False, *, resolution: Mapping[str, float] | None = None,
                   cutoff: float | None = None, rotations: Mapping[str, np.ndarray] | None = None,
                   drawn: dict | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """Sampled measurement columns of a run: drives, IMUs (+ bias and noise), sway, cmd.

    Parameters
    ----------
    noise, bias
        Standard deviations per channel group (``gyro``, ``acc``, ``sway`` and the
        drive columns' names, see :data:`REALISTIC_NOISE`); drive keys missing or 0:
        that column exact.
    resolution
        Encoder quanta [rad, m] by column (``gamma``, ``x_tr``, ``l``).
    cutoff
        Anti-alias low-pass cutoff [Hz] of the analog channels (IMUs, rope angle);
        ``None`` or 0: sampled from the integrator steps without a filter.
    rotations
        IMU axes per sensor (:func:`sensor_signals`).
    drawn
        If given, receives the bias drawn for each column.
    """
    every = round(1.0 / sample_rate / run.model.dt)
    if every < 1 or abs(every * run.model.dt * sample_rate - 1.0) > 1e-9:
        raise ValueError(
            f"the sample period 1/{sample_rate} s is not a multiple of the step {run.model.dt} s"
        )
    idx = np.arange(0, len(run.t), every)
    fs = 1.0 / run.model.dt
    filtered = bool(cutoff)
    rows = np.arange(len(run.t)) if filtered else idx
    gain = noise_gain(float(cutoff), fs) if filtered else 1.0
    drawn = {} if drawn is None else drawn
    x = run.x[idx]
    cols: dict[str, np.ndarray] = {"t": run.t[idx]}
    for name, j in zip(DRIVE_COLUMNS, _DRIVE_STATE, strict=True):
        cols[name] = x[:, j].copy()

    def analog(clean: np.ndarray, kind: str) -> tuple[float, np.ndarray]:
        b = rng.normal(0.0, bias[kind]) if bias[kind] > 0 else 0.0
        w = rng.normal(0.0, noise[kind] / gain, len(rows)) * (noise[kind] > 0)
        if filtered:
            return b, low_pass(clean + b + w, float(cutoff), fs, clean[0] + b)[idx]
        return b, clean + b + w

    S = sensor_signals(run, rows, s_jib, s_tower, rotations)
    for j, name in enumerate(IMU_COLUMNS):
        drawn[name], cols[name] = analog(S[:, j], "gyro" if "gyro" in name else "acc")
    if cmd and run.cmd is not None:
        for j, name in enumerate(CMD_COLUMNS):
            cols[name] = run.cmd[idx, j].copy()
    if sway:
        for name, j in zip(SWAY_COLUMNS, range(ROPE_ANGLES.start, ROPE_ANGLES.stop), strict=True):
            drawn[name], cols[name] = analog(run.x[rows, j], "sway")
    for name in DRIVE_COLUMNS:  # encoders and converter speeds (not filtered by the logger)
        sb, sn = bias.get(name, 0.0), noise.get(name, 0.0)
        q = (resolution or {}).get(name, 0.0)
        if sb <= 0 and sn <= 0 and q <= 0:
            continue
        b = rng.normal(0.0, sb) if sb > 0 else 0.0
        v = cols[name] + b + (rng.normal(0.0, sn, len(idx)) if sn > 0 else 0.0)
        cols[name] = q * np.round(v / q) if q > 0 else v
        drawn[name] = b
    return cols


def drop_rows(cols: dict[str, np.ndarray], rng: np.random.Generator, n_gaps: int,
              length: tuple[int, int] = (2, 10)) -> dict[str, np.ndarray]:  # fmt: skip
    """Remove ``n_gaps`` random runs of rows (gaps in t), away from the record's ends."""
    n = len(cols["t"])
    keep = np.ones(n, dtype=bool)
    for _ in range(n_gaps):
        k = int(rng.integers(length[0], length[1] + 1))
        start = int(rng.integers(n // 10, max(n // 10 + 1, n - n // 10 - k)))
        keep[start : start + k] = False
    return {c: v[keep] for c, v in cols.items()}


__all__ = [
    "record_columns", "drop_rows", "noise_spec", "sensor_signals", "anti_alias_sos",
    "noise_gain", "low_pass", "rotation_matrix", "DEFAULT_NOISE", "DEFAULT_BIAS",
    "DRIVE_NOISE", "DRIVE_BIAS", "ENCODER_RESOLUTION", "REALISTIC_NOISE", "REALISTIC_BIAS",
    "IDEAL_NOISE", "IDEAL_BIAS", "FILTER_ORDER", "CUTOFF_FRACTION",
]  # fmt: skip
