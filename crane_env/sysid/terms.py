"""The diagnosis' comparisons: floors, gates, modal terms, replay results, chi-square.

Shared by every step of :mod:`crane_env.sysid.diagnosis` (its module docstring
defines the normalised residuals and the robust chi-square these constants enter).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from crane_env.model.extensions import REGISTRY
from crane_env.sysid.schema import Experiment

FREQ_FLOOR = 0.003  # relative model-error floor of a frequency [-]
DAMPING_FLOOR_ABS = 1e-3  # absolute floor of a damping ratio [-]
DAMPING_FLOOR_REL = 0.25  # relative floor of a model damping ratio [-] (see below)
#: Damping ratios identified from free decays scatter by tens of per cent between records
#: of one mode (noise over the few periods a damped structural mode lasts, close modes,
#: amplitude dependence): the relative floor is a quarter of the model's ratio.
REPLAY_FLOOR = 0.05  # relative model-error floor of a replayed signal [-]
#: Floor of an IMU's mean horizontal specific force against the model's (the level check)
#: [m/s^2]: an accelerometer's zero offset (about 5 mg, 0.05 m/s^2, for an industrial MEMS
#: IMU) and a mounting tolerance of 0.5 deg (g sin 0.5 deg = 0.086 m/s^2) in quadrature.
LEVEL_FLOOR = 0.1
#: IMU -> its accelerometer channels in its own horizontal axes (the level check).
LEVEL_CHANNELS: dict[str, tuple[str, str]] = {
    "jib_imu": ("jib_acc_x", "jib_acc_y"), "tower_imu": ("tower_acc_x", "tower_acc_y"),
}  # fmt: skip
MATCH_GATE = 0.03  # estimates further than this from a model mode are not scored [-]
DIAG_GATE = 0.15  # ... and not shown in the frequency diagnostics [-]
#: eq. (54): estimates re-matched at the calibrated model within this (two MATCH_GATEs) [-]
REMATCH_GATE = 0.06
MIN_SNR = 10.0
SIGNIFICANCE = 0.999
UNEXPLAINED_FACTOR = 1.5
MIN_GAIN = 0.10  # smallest relative held-out gain of an accepted extension
OUTLIER = 5.0  # a normalised residual counts at most this much in the held-out chi2
NOMINAL_TOKEN = -1  # cache token of the nominal parameters (DiagnosisState.using)
#: eq. (54) in the diagnosis: robust, like the extension fits (a mistaken estimate, e.g. a
#: nonlinear combination frequency next to a structural mode, must not pull the stiffnesses)
CALIBRATION_LOSS = {"loss": "soft_l1", "f_scale": OUTLIER / 2}
#: Replayed channels by group; each group is one replay term per experiment.
REPLAY_GROUPS: dict[str, tuple[str, ...]] = {
    "jib_gyro": ("jib_gyro_x", "jib_gyro_y", "jib_gyro_z"),
    "jib_acc": ("jib_acc_x", "jib_acc_y", "jib_acc_z"),
    "tower_gyro": ("tower_gyro_x", "tower_gyro_y", "tower_gyro_z"),
    "tower_acc": ("tower_acc_x", "tower_acc_y", "tower_acc_z"),
    "sway": ("sway_x", "sway_y"),
    "drives": ("gamma_dot", "x_tr_dot", "l_dot"),
}


def direction_channels(e: Experiment, direction: str) -> tuple[str, ...]:
    """IMU channels of ``direction`` plus the rope-sway channel when the record has it."""
    from crane_env.sysid.estimators import DIRECTION_CHANNELS, SWAY_CHANNEL

    chans = DIRECTION_CHANNELS[direction]
    return (*chans, SWAY_CHANNEL[direction]) if e.has(SWAY_CHANNEL[direction]) else chans


# ================================================================ data
@dataclass
class ModalTerm:
    """One identified mode matched to a model mode of the calibrated base model."""

    exp_id: str
    direction: str
    kind: str
    f_meas: float  # [Hz]
    f_std: float
    z_meas: float  # [-]
    z_std: float
    f_model: float  # [Hz]
    sens: dict[str, float]  # d zeta_model / d zeta_{structural, pendulum}
    payload: float
    trolley: float
    rope: float
    scored: bool  # within MATCH_GATE
    mode: int = -1  # index of the model mode
    f_extra: float = 0.0  # extra uncertainty seen on the base model's own replay [Hz]
    z_extra: float = 0.0  # ... of the damping ratio [-]

    @property
    def rel_error(self) -> float:
        """(f_meas - f_model) / f_model."""
        return (self.f_meas - self.f_model) / self.f_model

    def zeta_model(self, effects: dict) -> float:
        """Model damping ratio of this mode with ``effects``."""
        zs = effects.get("structural_damping", {}).get("zeta_s", 0.0)
        zp = effects.get("pendulum_damping", {}).get("zeta_p", 0.0)
        return zs * self.sens["structural"] + zp * self.sens["pendulum"]

    def residuals(self, effects: dict) -> tuple[float, float]:
        """Normalised frequency and damping residuals."""
        sf = math.sqrt(self.f_std**2 + (FREQ_FLOOR * self.f_model) ** 2 + self.f_extra**2)
        rf = (self.f_meas - self.f_model) / sf
        zm = self.zeta_model(effects)
        sz = math.sqrt(self.z_std**2 + DAMPING_FLOOR_ABS**2 + (DAMPING_FLOOR_REL * zm) ** 2
                       + self.z_extra**2)  # fmt: skip
        return rf, (self.z_meas - zm) / sz


@dataclass
class ReplayResult:
    """Replay of one experiment: per group NRMSE and z, sample residuals, signals."""

    exp_id: str
    nrmse: dict[str, float]
    z: dict[str, float]
    scaled: np.ndarray  # sample residuals / sqrt(denominator): sum of squares = sum z^2
    t: np.ndarray
    signals: dict[str, np.ndarray]  # simulated channel values at the measured times
    status: str = "ok"
    #: IMU -> mean (measured - replayed) specific force in its x and y axes [m/s^2]
    offsets: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass
class ExperimentState:
    """One experiment in the diagnosis: its split, modal terms, noise and replay floors."""

    exp: Experiment
    split: str
    terms: list[ModalTerm] = field(default_factory=list)
    has_cmd: bool = False
    replayable: bool = False
    noise: dict[str, float] = field(default_factory=dict)
    floor: dict[str, float] = field(default_factory=dict)  # relative replay floor per channel
    notes: list[str] = field(default_factory=list)


# ============================================================ helpers
def dof_effects(effects: dict) -> dict:
    """The effects that add degrees of freedom (``affects == "frequencies"``)."""
    return {k: v for k, v in effects.items() if REGISTRY[k].affects == "frequencies"}


def split_ids(ids: Sequence[str]) -> tuple[list[str], list[str]]:
    """Deterministic calibration / held-out split: ids sorted, taken alternately."""
    s = sorted(ids)
    return s[0::2], s[1::2]


def chi2(terms: dict[str, np.ndarray]) -> tuple[float, int]:
    """Robust sum of squares (each ``|r|`` capped at ``OUTLIER``) and number of terms."""
    c = sum(float(np.sum(np.minimum(np.abs(v), OUTLIER) ** 2)) for v in terms.values())
    return c, sum(len(v) for v in terms.values())


def outliers(terms: dict[str, np.ndarray]) -> int:
    """Number of terms beyond ``OUTLIER`` standard errors."""
    return int(sum(np.sum(np.abs(v) > OUTLIER) for v in terms.values()))


def json_ready(v):
    """JSON-ready copy: numpy scalars to floats, non-finite to None."""
    if isinstance(v, dict):
        return {str(k): json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.ndarray):
        return json_ready(v.tolist())
    return v
