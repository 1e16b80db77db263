"""The campaign format's definitions: columns, ``campaign.toml`` keys, records.

The format is documented in ``docs/measurements.md``; :mod:`crane_env.sysid.campaign`
reads and writes it. This module holds what both sides share: the column and key
tables, :class:`CampaignError`, the in-memory records (:class:`Experiment`,
:class:`Campaign`, :class:`Sensor`) and the gap detection (:func:`find_gaps`,
:func:`gap_segments`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from crane_env.model.parameters import G_DEFAULT, CraneParameters, OperatingPoint

CAMPAIGN_FILE = "campaign.toml"
EXCITATIONS = ("lift_off", "set_down", "emergency_stop", "free_decay", "maneuver")
SENSORS = ("jib_imu", "tower_imu")
DRIVE_COLUMNS = ("gamma", "gamma_dot", "x_tr", "x_tr_dot", "l", "l_dot")
IMU_COLUMNS = tuple(
    f"{s}_{k}_{a}" for s in ("jib", "tower") for k in ("gyro", "acc") for a in "xyz"
)
GYRO_COLUMNS = tuple(c for c in IMU_COLUMNS if "_gyro_" in c)
ACC_COLUMNS = tuple(c for c in IMU_COLUMNS if "_acc_" in c)
REQUIRED_COLUMNS = ("t", *DRIVE_COLUMNS, *IMU_COLUMNS)
CMD_COLUMNS = ("gamma_ddot_cmd", "x_tr_ddot_cmd", "l_ddot_cmd")
SWAY_COLUMNS = ("sway_x", "sway_y")
OPTIONAL_COLUMNS = (*CMD_COLUMNS, *SWAY_COLUMNS)
ALL_COLUMNS = (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)
#: a step in t above GAP_FACTOR x the nominal sample period marks missing rows.
GAP_FACTOR = 1.5

#: Keys of ``campaign.toml`` and their types: top level, ``[sensors.*]``, ``[[experiment]]``.
TOP_REQUIRED_KEYS = {"crane": str, "sample_rate": float, "sensors": dict, "experiment": list}
TOP_OPTIONAL_KEYS = {"description": str}
SENSOR_KEYS = {"position": float}
EXPERIMENT_REQUIRED_KEYS = {
    "id": str,
    "file": str,
    "excitation": str,
    "payload_mass": float,
    "hook_mass": float,
    "rope_length": float,
    "sling_length": float,
    "trolley_position": float,
}
EXPERIMENT_OPTIONAL_KEYS = {"slewing_speed": float, "description": str}


#: What :func:`~crane_env.sysid.campaign.read_campaign` does with values beyond the limits.
OUTLIER_MODES = ("error", "flag")

# ----------------------------------------------------- plausibility limits
#: [rad/s] |angular rate| of an IMU: slewing and structural vibration stay far below 1 rad/s.
GYRO_LIMIT = 10.0
#: [m/s^2] |specific force| of an IMU: gravity plus vibration stays far below 5 g.
ACC_LIMIT = 5.0 * G_DEFAULT
#: [rad] |rope angle|: a rope under tension hangs below the trolley.
SWAY_LIMIT = math.pi / 2
#: Drive speeds up to this factor times the data sheet's ``max_speed``.
SPEED_FACTOR = 2.0
#: Commanded accelerations up to this factor times the data sheet's largest
#: acceleration of the drive (``max_acceleration`` or ``emergency_deceleration``).
ACCELERATION_FACTOR = 2.0
#: [m] Encoder bias and noise allowed on the trolley and rope positions.
POSITION_MARGIN = 1.0


@dataclass(frozen=True)
class ColumnLimit:
    """Plausibility limit of a CSV column group: ``low <= value <= high``, SI units.

    A value beyond it is physically impossible for the crane (a sensor fault or
    a unit error), not a measurement; ``reason`` says why in one line.
    """

    group: str
    columns: tuple[str, ...]
    low: float  # [SI unit of the columns]
    high: float  # [SI unit of the columns]
    unit: str
    reason: str
    low_open: bool = False  # the value must exceed ``low`` (not equal it)

    def violated(self, v: np.ndarray) -> np.ndarray:
        """Boolean mask of the values outside the limit."""
        below = v <= self.low if self.low_open else v < self.low
        return below | (v > self.high)

    def describe(self) -> str:
        """The interval, e.g. ``(0, 31] m``."""
        return f"{'(' if self.low_open else '['}{self.low:.6g}, {self.high:.6g}] {self.unit}"


def column_limits(params: CraneParameters | None = None) -> tuple[ColumnLimit, ...]:
    """The plausibility limits of the CSV columns.

    The sensor limits are fixed numbers; the drive limits come from the data
    sheet (``params``) and are left out without one. ``gamma`` has no limit:
    the slewing ring turns without end.
    """
    out = [
        ColumnLimit("gyro", GYRO_COLUMNS, -GYRO_LIMIT, GYRO_LIMIT, "rad/s",
                    "slewing and vibration of the structure stay far below 1 rad/s"),
        ColumnLimit("acc", ACC_COLUMNS, -ACC_LIMIT, ACC_LIMIT, "m/s^2",
                    "gravity plus vibration of the structure stays far below 5 g"),
        ColumnLimit("sway", SWAY_COLUMNS, -SWAY_LIMIT, SWAY_LIMIT, "rad",
                    "a rope under tension hangs below the trolley"),
    ]  # fmt: skip
    if params is None:
        out.append(ColumnLimit("rope_length", ("l",), 0.0, math.inf, "m",
                               "a rope has a positive length", low_open=True))  # fmt: skip
        return tuple(out)
    drives = (("slewing", "gamma", "rad/s", "rad/s^2"), ("trolley", "x_tr", "m/s", "m/s^2"),
              ("hoist", "l", "m/s", "m/s^2"))  # fmt: skip
    for name, col, v_unit, a_unit in drives:
        d = getattr(params, name)
        v = SPEED_FACTOR * d.max_speed
        out.append(ColumnLimit(f"{name}_speed", (f"{col}_dot",), -v, v, v_unit,
                               f"the {name} drive cannot run at {SPEED_FACTOR:g} x its "
                               f"max_speed {d.max_speed:g} {v_unit}"))  # fmt: skip
        a_max = max(d.max_acceleration, np.nan_to_num(d.emergency_deceleration))
        a = ACCELERATION_FACTOR * a_max
        out.append(ColumnLimit(f"{name}_command", (f"{col}_ddot_cmd",), -a, a, a_unit,
                               f"the {name} drive cannot accelerate at {ACCELERATION_FACTOR:g}"
                               f" x its largest acceleration {a_max:g} {a_unit}"))  # fmt: skip
    m = POSITION_MARGIN
    out.append(ColumnLimit("trolley_position", ("x_tr",), -m, params.l_j + m, "m",
                           f"the trolley runs on the {params.l_j:g} m jib "
                           f"(+ {m:g} m for encoder bias)"))  # fmt: skip
    out.append(ColumnLimit("rope_length", ("l",), 0.0, params.hoist.max_position + m, "m",
                           f"the drum holds {params.hoist.max_position:g} m of rope "
                           f"(+ {m:g} m for encoder bias)", low_open=True))  # fmt: skip
    return tuple(out)


class CampaignError(ValueError):
    """A malformed campaign; the message names file, experiment id and row."""


@dataclass(frozen=True)
class Sensor:
    """An IMU of the campaign: name (``jib_imu`` / ``tower_imu``) and position [m]."""

    name: str
    position: float  # jib: from the jib root along the jib; tower: from the tower foot [m]


@dataclass
class Experiment:
    """One record: metadata of ``[[experiment]]`` plus its time series. SI units.

    Attributes
    ----------
    data
        Column name -> (n,) float array, in file order (``columns``).
    rows
        (n,) line number of each sample in the CSV file (header = 1).
    gaps
        ``(t_before, t_after)`` [s] of every gap (missing rows) in ``t``.
    nominal_dt
        Nominal sample period [s]: ``1 / sample_rate`` of the campaign.
    """

    id: str
    file: str
    excitation: str
    payload_mass: float  # [kg] after lift-off / before set-down
    hook_mass: float  # [kg]
    rope_length: float  # l at the start [m]
    sling_length: float  # l_dp [m]
    trolley_position: float  # x_tr at the start [m]
    slewing_speed: float = 0.0  # [rad/s] before an emergency stop
    description: str = ""
    columns: tuple[str, ...] = ()
    data: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int), repr=False)
    gaps: list[tuple[float, float]] = field(default_factory=list)
    nominal_dt: float = 0.02
    path: str = ""

    # ------------------------------------------------------------ access
    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self.data["t"]

    def __len__(self) -> int:
        return len(self.data.get("t", ()))

    def column(self, name: str) -> np.ndarray:
        """One column by name (``KeyError`` with the available names otherwise)."""
        try:
            return self.data[name]
        except KeyError:
            raise KeyError(
                f"experiment {self.id!r} has no column {name!r}; has {self.columns}"
            ) from None

    def has(self, name: str) -> bool:
        """Whether the record holds column ``name``."""
        return name in self.data

    def metadata(self) -> dict:
        """The ``[[experiment]]`` keys as a dict (what the writer puts in the TOML)."""
        out = {k: getattr(self, k) for k in (*EXPERIMENT_REQUIRED_KEYS, "slewing_speed")}
        if self.description:
            out["description"] = self.description
        return out

    # ----------------------------------------------------- operating point
    def operating_point(self) -> OperatingPoint:
        """Payload, hook and sling of the metadata (``payload_mass`` as recorded)."""
        return OperatingPoint(self.payload_mass, self.hook_mass, self.sling_length)

    def modal_operating_point(self) -> OperatingPoint:
        """Operating point the crane vibrates at during the record.

        After a ``set_down`` the structure carries the hook only (payload 0);
        after a ``lift_off`` and in all other excitations the payload hangs on it.
        """
        m = 0.0 if self.excitation == "set_down" else self.payload_mass
        return OperatingPoint(m, self.hook_mass, self.sling_length)

    # ---------------------------------------------------------------- gaps
    def segments(self, min_samples: int = 2) -> list[slice]:
        """Gap-free pieces of the record as index slices (at least ``min_samples`` long)."""
        return [s for s in gap_segments(self.t, self.nominal_dt) if s.stop - s.start >= min_samples]

    def longest_segment(self) -> slice:
        """Index slice of the longest gap-free piece."""
        segs = gap_segments(self.t, self.nominal_dt)
        return max(segs, key=lambda s: (s.stop - s.start, -s.start))

    def resample(
        self, dt: float | None = None, columns: Sequence[str] | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        """Uniform time grid with linear interpolation and a validity mask.

        Parameters
        ----------
        dt
            Grid step [s] (default the nominal sample period).
        columns
            Columns to resample (default all but ``t``).

        Returns
        -------
        t, data, mask
            Grid (m,) [s]; column -> (m,) values; ``mask`` (m,) False for grid
            points inside a gap (their values are interpolated across the gap and
            must not be used as measurements).
        """
        dt = self.nominal_dt if dt is None else float(dt)
        t = self.t
        n = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        grid = t[0] + dt * np.arange(n)
        cols = [c for c in self.columns if c != "t"] if columns is None else list(columns)
        data = {c: np.interp(grid, t, self.column(c)) for c in cols}
        mask = np.ones(n, dtype=bool)
        for a, b in self.gaps:
            mask &= ~((grid > a + 1e-9) & (grid < b - 1e-9))
        return grid, data, mask

    def with_data(self, data: dict[str, np.ndarray]) -> Experiment:
        """Copy with other time series (gaps recomputed, rows renumbered)."""
        cols = tuple(c for c in ALL_COLUMNS if c in data)
        n = len(data["t"])
        e = dataclasses.replace(
            self,
            columns=cols,
            data={c: np.asarray(data[c], dtype=float) for c in cols},
            rows=np.arange(2, n + 2),
        )
        e.gaps = find_gaps(e.t, e.nominal_dt)
        return e


@dataclass
class Campaign:
    """A measurement campaign: crane, sensors and experiments (see module docstring)."""

    crane: str  # absolute path of the crane data sheet
    sample_rate: float  # nominal [Hz]
    sensors: dict[str, Sensor]
    experiments: list[Experiment]
    description: str = ""
    path: str = ""  # campaign directory ("" for one built in memory)
    #: Values beyond the limits that ``read_campaign(..., outliers="flag")`` let
    #: through, one line each: file, experiment id, key or column, rows, value,
    #: limit, and what the reader did.
    flags: list[str] = field(default_factory=list)

    def experiment(self, exp_id: str) -> Experiment:
        """The experiment with id ``exp_id``."""
        for e in self.experiments:
            if e.id == exp_id:
                return e
        raise KeyError(f"no experiment {exp_id!r}; have {[e.id for e in self.experiments]}")

    @property
    def ids(self) -> list[str]:
        """Experiment ids in file order."""
        return [e.id for e in self.experiments]

    def load_parameters(self) -> CraneParameters:
        """Structural parameters derived from the campaign's crane data sheet."""
        from crane_env.datasheet.structure import load_parameters

        return load_parameters(self.crane)

    def sensor_positions(self) -> tuple[float, float]:
        """``(s_jib, s_tower)`` [m], the arguments of :meth:`CraneModel.sensors`."""
        return self.sensors["jib_imu"].position, self.sensors["tower_imu"].position

    def gap_report(self) -> dict[str, list[tuple[float, float]]]:
        """Experiment id -> its gaps (only experiments that have gaps)."""
        return {e.id: list(e.gaps) for e in self.experiments if e.gaps}


# ===================================================================== gaps
def find_gaps(t: np.ndarray, nominal_dt: float) -> list[tuple[float, float]]:
    """``(t_before, t_after)`` of every step in ``t`` above ``GAP_FACTOR * nominal_dt``."""
    d = np.diff(t)
    idx = np.flatnonzero(d > GAP_FACTOR * nominal_dt)
    return [(float(t[i]), float(t[i + 1])) for i in idx]


def gap_segments(t: np.ndarray, nominal_dt: float) -> list[slice]:
    """Index slices of the gap-free pieces of ``t`` (every sample in exactly one piece).

    A step above ``GAP_FACTOR * nominal_dt`` ends a piece (:func:`find_gaps`).
    """
    d = np.diff(t)
    cuts = np.flatnonzero(d > GAP_FACTOR * nominal_dt) + 1
    edges = [0, *cuts.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


__all__ = [
    "Campaign", "CampaignError", "Experiment", "Sensor", "find_gaps", "gap_segments",
    "EXCITATIONS", "SENSORS", "REQUIRED_COLUMNS", "OPTIONAL_COLUMNS", "ALL_COLUMNS",
    "IMU_COLUMNS", "DRIVE_COLUMNS", "CMD_COLUMNS", "SWAY_COLUMNS", "GAP_FACTOR",
    "GYRO_COLUMNS", "ACC_COLUMNS", "OUTLIER_MODES", "GYRO_LIMIT", "ACC_LIMIT", "SWAY_LIMIT",
    "SPEED_FACTOR", "ACCELERATION_FACTOR", "POSITION_MARGIN", "ColumnLimit", "column_limits",
    "CAMPAIGN_FILE", "TOP_REQUIRED_KEYS", "TOP_OPTIONAL_KEYS", "SENSOR_KEYS",
    "EXPERIMENT_REQUIRED_KEYS", "EXPERIMENT_OPTIONAL_KEYS",
]  # fmt: skip
