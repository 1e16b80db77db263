"""Natural frequencies and damping ratios of an experiment's records (paper Section 4).

The estimates themselves -- FFT peaks, matrix pencil with BIC order selection,
nonlinear least squares of damped sinusoids with standard errors -- are in
:mod:`crane_env.sysid.spectral` (importable from here too). This module applies
them to an experiment of a campaign: :func:`experiment_modes` takes the
free-vibration window (:func:`free_window`, after the drives came to rest) and
the channels of one direction (:data:`RADIAL_CHANNELS`, :data:`SLEWING_CHANNELS`,
from the sensor geometry: radial motion lies in the tower-jib x-z plane, so it
turns the IMUs about their y axes and accelerates them along x and z; slewing
motion turns them about x and z and accelerates them along y), and
:func:`match_modes` assigns the estimates to the model's modes of that
direction by frequency.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from crane_env.sysid.schema import gap_segments
from crane_env.sysid.spectral import (
    ModeEstimate,
    SinusoidFit,
    estimate_modes,
    fft_peaks,
    fft_spectrum,
    fit_damped_sinusoids,
    matrix_pencil,
    select_order,
)

#: Channels that see the radial direction (tower-jib plane): rotation about y, x/z acceleration.
RADIAL_CHANNELS = (
    "jib_gyro_y", "tower_gyro_y", "jib_acc_x", "jib_acc_z", "tower_acc_x", "tower_acc_z",
)  # fmt: skip
#: Channels that see the slewing direction: rotation about x and z, y acceleration.
SLEWING_CHANNELS = (
    "jib_gyro_z", "jib_gyro_x", "tower_gyro_z", "tower_gyro_x", "jib_acc_y", "tower_acc_y",
)  # fmt: skip
DIRECTION_CHANNELS = {"radial": RADIAL_CHANNELS, "slewing": SLEWING_CHANNELS}
#: Rope angle sensor channel per direction (optional columns).
SWAY_CHANNEL = {"radial": "sway_y", "slewing": "sway_x"}
STRUCTURAL_KINDS = ("tower_bending", "tower_torsion", "jib_radial", "jib_slewing_bending")
PENDULUM_KINDS = ("pendulum", "double_pendulum")


#: Drive speed columns and the position encoder each one differentiates.
SPEED_POSITION = {"gamma_dot": "gamma", "x_tr_dot": "x_tr", "l_dot": "l"}
#: A speed sample counts as moving beyond REST_SIGMAS x its noise level at rest.
REST_SIGMAS = 6.0


def noise_level(x: np.ndarray) -> tuple[float, float]:
    """Robust centre and standard deviation of a signal's last quarter.

    Median and 1.4826 x the median absolute deviation: a logger's bias and white
    noise where the signal is at rest there, unaffected by a few outliers.
    """
    tail = np.asarray(x, float)[-max(len(x) // 4, 10) :]
    centre = float(np.median(tail))
    return centre, 1.4826 * float(np.median(np.abs(tail - centre)))


def _tail_rests(exp, speed: str, tol: float) -> bool:
    """Whether the drive of ``speed`` is at rest over the record's last quarter.

    A speed reading's bias is indistinguishable from slow motion, so the
    position encoder decides: its slope over the tail must be within five
    standard errors of zero (and below ``tol`` for noise-free records).
    """
    pos = SPEED_POSITION[speed]
    if not exp.has(pos):
        return True
    n = len(exp)
    tail = slice(n - max(n // 4, 10), n)
    t, x = exp.t[tail], exp.column(pos)[tail]
    if len(t) < 3 or np.ptp(t) <= 0:
        return True
    coef, res, *_ = np.polyfit(t - t.mean(), x, 1, full=True)
    dof = max(len(t) - 2, 1)
    sigma = math.sqrt(float(res[0]) / dof) if len(res) else 0.0
    se = sigma / math.sqrt(float(np.sum((t - t.mean()) ** 2)))
    return abs(float(coef[0])) <= max(5.0 * se, tol)


def free_window(exp, settle: float = 0.0, tol: float = 1e-6) -> slice:
    """Index slice of an experiment after its drives have come to rest.

    A drive is moving while its commanded acceleration (where recorded) exceeds
    ``tol`` or while its measured speed departs from its value at rest by more
    than :data:`REST_SIGMAS` x its noise level (:func:`noise_level`; ``tol`` for
    noise-free records). The speeds still count where commands are recorded: a
    lagging drive moves on after its command ended. A drive whose position
    encoder still moves over the record's tail never comes to rest (empty
    window). ``settle`` [s] more are skipped (e.g. a drive lag).
    """
    n = len(exp)
    moving = np.zeros(n, dtype=bool)
    for c in ("gamma_ddot_cmd", "x_tr_ddot_cmd", "l_ddot_cmd"):
        if exp.has(c):
            moving |= np.abs(exp.column(c)) > tol
    for c in SPEED_POSITION:
        if not exp.has(c):
            continue
        if not _tail_rests(exp, c, tol):
            return slice(n, n)
        x = exp.column(c)
        centre, sigma = noise_level(x)
        moving |= np.abs(x - centre) > max(tol, REST_SIGMAS * sigma)
    idx = np.flatnonzero(moving)
    start = 0 if len(idx) == 0 else int(idx[-1]) + 1
    if settle > 0 and start < n:
        start = int(np.searchsorted(exp.t, exp.t[start] + settle))
    return slice(start, n)


def window_position(exp, window: slice | None = None) -> tuple[float, float]:
    """Trolley position and rope length [m] at the start of the analysis window.

    Read from the ``x_tr`` and ``l`` columns (default window :func:`free_window`),
    so that the model's modes are computed where the crane actually vibrated.
    """
    win = free_window(exp) if window is None else window
    i = min(win.start or 0, len(exp) - 1)
    return float(exp.column("x_tr")[i]), float(exp.column("l")[i])


def experiment_modes(
    exp,
    direction: str,
    channels: Sequence[str] | None = None,
    fmin: float = 0.0,
    fmax: float | None = None,
    max_modes: int = 8,
    window: slice | None = None,
    min_duration: float = 5.0,
    use_gaps: str = "masked",
    **kwargs,
) -> list[ModeEstimate]:
    """Identified modes of one direction from an experiment's IMU channels.

    Parameters
    ----------
    exp
        :class:`crane_env.sysid.campaign.Experiment`.
    direction
        ``"radial"`` or ``"slewing"``; selects :data:`DIRECTION_CHANNELS`.
    channels
        Override the channel list (must be columns of the record).
    window
        Index slice to analyse (default :func:`free_window`: after the drives stopped).
    min_duration
        Shortest usable window [s]; shorter raises ``ValueError``.
    use_gaps
        ``"masked"``: fit all samples of the window (gaps are absent samples;
        the pencil runs on the longest gap-free piece); ``"longest"``: only the
        longest gap-free piece.
    **kwargs
        Passed to :func:`estimate_modes` (``zeta_max``, ``min_snr``, ``covariance``...).

    Returns
    -------
    list of ModeEstimate
        With ``direction`` set, sorted by frequency.
    """
    if direction not in DIRECTION_CHANNELS:
        raise ValueError(f"direction must be 'radial' or 'slewing', got {direction!r}")
    chans = tuple(channels) if channels is not None else DIRECTION_CHANNELS[direction]
    win = free_window(exp) if window is None else window
    t = exp.t[win]
    Y = np.column_stack([exp.column(c)[win] for c in chans])
    segs = gap_segments(t, exp.nominal_dt)
    longest = max(segs, key=lambda s: s.stop - s.start)
    if use_gaps == "longest":
        t, Y = t[longest], Y[longest]
        longest = slice(0, len(t))
    elif use_gaps != "masked":
        raise ValueError(f"use_gaps must be 'masked' or 'longest', got {use_gaps!r}")
    if len(t) < 2 or t[longest][-1] - t[longest][0] < min_duration:
        raise ValueError(
            f"experiment {exp.id!r}: free-vibration window too short "
            f"({(t[-1] - t[0]) if len(t) > 1 else 0.0:.2f} s < {min_duration} s)"
        )
    est = estimate_modes(t, Y, chans, fmin, fmax, max_modes, segment=longest, **kwargs)
    return [dataclasses.replace(e, direction=direction) for e in est]


# ================================================================ matching
@dataclass(frozen=True)
class ModeMatch:
    """An estimate assigned to a model mode."""

    estimate: ModeEstimate
    mode: int  # index into the ModalResult
    kind: str
    direction: str
    model_frequency: float  # [Hz]

    @property
    def relative_error(self) -> float:
        """(f_measured - f_model) / f_model."""
        return (self.estimate.frequency - self.model_frequency) / self.model_frequency


def match_modes(
    estimates: Sequence[ModeEstimate],
    modal,
    direction: str,
    kinds: Sequence[str] | None = None,
    rel_tol: float = 0.15,
) -> list[ModeMatch]:
    """Assign estimates of one direction to the model's modes of that direction.

    A linear assignment minimises the summed ``|ln(f_est / f_model)|`` over the
    model modes of ``direction`` (and ``kinds``, default all); pairs further
    apart than ``rel_tol`` (relative) are left unmatched.

    Parameters
    ----------
    estimates
        Identified modes (their own ``direction`` is not checked).
    modal
        :class:`crane_env.modal.analysis.ModalResult` at the experiment's operating point.
    direction
        ``"radial"`` or ``"slewing"``.
    kinds
        Restrict to these mode kinds (e.g. :data:`STRUCTURAL_KINDS`).

    Returns
    -------
    list of ModeMatch
        Sorted by model frequency.
    """
    idx = [
        i
        for i in range(modal.n_modes)
        if modal.directions[i] == direction and (kinds is None or modal.kinds[i] in kinds)
    ]
    if not idx or not estimates:
        return []
    fm = modal.frequency_hz[idx]
    fe = np.array([e.frequency for e in estimates])
    C = np.abs(np.log(fe[:, None] / fm[None, :]))
    gate = math.log1p(rel_tol)
    # One "unmatched" column per estimate at the gate cost: an estimate outside the gate
    # never displaces a close pair (rectangular assignment would force every row).
    pad = np.full((len(fe), len(fe)), gate)
    Cp = np.hstack([np.where(C <= gate, C, 10.0 * gate + 1.0), pad])
    rows, cols = linear_sum_assignment(Cp)
    out = []
    for r, c in zip(rows, cols, strict=True):
        if c < len(fm) and C[r, c] <= gate:
            i = idx[c]
            out.append(ModeMatch(estimates[r], i, modal.kinds[i], direction, float(fm[c])))
    return sorted(out, key=lambda m: m.model_frequency)


__all__ = [
    "ModeEstimate", "ModeMatch", "SinusoidFit", "fft_spectrum", "fft_peaks", "matrix_pencil",
    "select_order", "fit_damped_sinusoids", "estimate_modes", "experiment_modes", "free_window",
    "match_modes", "window_position", "RADIAL_CHANNELS", "SLEWING_CHANNELS",
    "DIRECTION_CHANNELS", "SWAY_CHANNEL",
    "STRUCTURAL_KINDS", "PENDULUM_KINDS",
]  # fmt: skip
