"""Reader and writer of measurement campaigns (format: ``docs/measurements.md``).

A campaign is a directory with ``campaign.toml`` (crane, sensors, one
``[[experiment]]`` table per record) and one CSV time series per experiment.
Real campaigns and virtual ones (:mod:`crane_env.sysid.virtual`) share the format;
its column and key tables and the in-memory records are in
:mod:`crane_env.sysid.schema` (importable from here too).

Validation
----------
:func:`read_campaign` refuses, with a :class:`CampaignError` naming the file,
the experiment id and the row (line number in the file, header = 1):

* ``campaign.toml``: missing or unknown keys, wrong types, unknown excitation,
  duplicate experiment ids, out-of-range values, missing files, a data file
  outside the campaign directory;
* ``<experiment>.csv``: missing required / unknown / duplicate columns, a row
  with the wrong number of fields, a non-numeric or empty cell, NaN or
  infinite values, ``t`` not strictly increasing, no data rows;
* outliers: a sample beyond the plausibility limit of its column
  (:func:`~crane_env.sysid.schema.column_limits`), an operating point outside
  the data sheet (trolley travel, rope and sling range, load chart, slewing
  speed). ``outliers="flag"`` reads past them and names each one in
  :attr:`Campaign.flags`.

Nothing is silently dropped: blank lines (no fields at all) are the only rows
skipped (with ``outliers="flag"``, rows beyond the limits are dropped and
named). Missing rows (gaps in ``t``: a step above :data:`GAP_FACTOR` times
the nominal sample period) are not errors; they are detected and reported in
:attr:`Experiment.gaps`, and consumers work on :meth:`Experiment.segments`
(gap-free pieces) or :meth:`Experiment.resample` (uniform grid plus a mask
that is False inside gaps).

>>> from crane_env.sysid.campaign import read_campaign          # doctest: +SKIP
>>> c = read_campaign("runs/campaign")                    # doctest: +SKIP
>>> e = c.experiments[0]; e.column("jib_gyro_y"), e.gaps  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.sysid.schema import (
    ALL_COLUMNS,
    CAMPAIGN_FILE,
    CMD_COLUMNS,
    DRIVE_COLUMNS,
    EXCITATIONS,
    EXPERIMENT_OPTIONAL_KEYS,
    EXPERIMENT_REQUIRED_KEYS,
    GAP_FACTOR,
    IMU_COLUMNS,
    OPTIONAL_COLUMNS,
    OUTLIER_MODES,
    REQUIRED_COLUMNS,
    SENSOR_KEYS,
    SENSORS,
    SWAY_COLUMNS,
    TOP_OPTIONAL_KEYS,
    TOP_REQUIRED_KEYS,
    Campaign,
    CampaignError,
    ColumnLimit,
    Experiment,
    Sensor,
    column_limits,
    find_gaps,
    gap_segments,
)
from crane_env.util.atomic import replace_dir


# ================================================================== reading
def _where(path: str, exp_id: str | None = None, row: int | None = None) -> str:
    s = path
    if exp_id is not None:
        s += f", experiment {exp_id!r}"
    if row is not None:
        s += f", row {row}"
    return s


def _check_keys(table: dict, required: dict, optional: dict, where: str) -> None:
    missing = [k for k in required if k not in table]
    if missing:
        raise CampaignError(f"{where}: missing key(s) {missing}")
    unknown = sorted(set(table) - set(required) - set(optional))
    if unknown:
        raise CampaignError(
            f"{where}: unknown key(s) {unknown}; allowed {sorted({**required, **optional})}"
        )
    for k, typ in {**required, **optional}.items():
        if k not in table:
            continue
        v = table[k]
        if typ is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            if ok and not math.isfinite(v):
                raise CampaignError(f"{where}: key {k!r} must be finite, got {v}")
        else:
            ok = isinstance(v, typ)
        if not ok:
            raise CampaignError(
                f"{where}: key {k!r} must be {_TYPE_NAMES[typ]}, got {type(v).__name__} {v!r}"
            )


_TYPE_NAMES = {float: "a number", str: "a string", dict: "a table", list: "an array of tables"}


def read_campaign(
    directory: str | os.PathLike,
    check_crane: bool = True,
    load_data: bool = True,
    outliers: str = "error",
) -> Campaign:
    """Read and validate a campaign directory (or the path of its ``campaign.toml``).

    Parameters
    ----------
    directory
        Campaign directory, or its ``campaign.toml``.
    check_crane
        Load the crane data sheet and check the sensor positions against it
        (jib IMU on the jib ``[0, l_j]``, tower IMU on the elastic upper tower
        part ``[h_tl, h_tl + h_tu]``) and the operating points against the
        working ranges (trolley travel, rope range, sling range), the load chart
        and the slewing drive's speed; the drive limits of the CSV columns
        (:func:`~crane_env.sysid.schema.column_limits`) also come from it.
    load_data
        Read the CSV files (False: metadata only, files must still exist).
    outliers
        What to do with well-formed values beyond the limits (operating points
        outside the data sheet, samples beyond the plausibility limits):
        ``"error"`` raises; ``"flag"`` reads on and names each one in
        :attr:`Campaign.flags`. Flagged operating points keep their
        experiment; flagged samples are dropped (inside a record they become
        gaps), and an experiment left with fewer than two samples is
        excluded. Malformed files are errors in both modes.

    Returns
    -------
    Campaign

    Raises
    ------
    FileNotFoundError
        No ``campaign.toml``.
    CampaignError
        Anything malformed (message names file, experiment id, row, column or key).
    ValueError
        ``outliers`` is not one of ``"error"``, ``"flag"``.
    """
    if outliers not in OUTLIER_MODES:
        raise ValueError(f"outliers must be one of {OUTLIER_MODES}, got {outliers!r}")
    p = Path(directory)
    toml_path = p / CAMPAIGN_FILE if p.is_dir() else p
    if not toml_path.is_file():
        raise FileNotFoundError(f"campaign file not found: {toml_path}")
    root = toml_path.parent
    name = str(toml_path)
    try:
        with open(toml_path, "rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{name}: not valid TOML: {exc}") from None
    _check_keys(doc, TOP_REQUIRED_KEYS, TOP_OPTIONAL_KEYS, name)
    rate = float(doc["sample_rate"])
    if rate <= 0:
        raise CampaignError(f"{name}: sample_rate must be > 0 Hz, got {rate}")
    crane = (root / doc["crane"]).resolve()
    if not crane.is_file():
        raise CampaignError(f"{name}: crane data sheet {doc['crane']!r} not found ({crane})")
    sensors: dict[str, Sensor] = {}
    for s in SENSORS:
        if s not in doc["sensors"]:
            raise CampaignError(f"{name}: missing sensor table [sensors.{s}]")
    unknown = sorted(set(doc["sensors"]) - set(SENSORS))
    if unknown:
        raise CampaignError(f"{name}: unknown sensor(s) {unknown}; expected {list(SENSORS)}")
    for s in SENSORS:
        tab = doc["sensors"][s]
        if not isinstance(tab, dict):
            raise CampaignError(f"{name}: sensors.{s} must be a table")
        _check_keys(tab, SENSOR_KEYS, {}, f"{name}, [sensors.{s}]")
        sensors[s] = Sensor(s, float(tab["position"]))
    params = None
    if check_crane:
        from crane_env.datasheet.structure import load_parameters

        try:
            params = load_parameters(crane)
        except (ValueError, OSError) as exc:
            raise CampaignError(f"{name}: crane data sheet {str(crane)!r}: {exc}") from None
        check_sensor_positions(params, *(sensors[s].position for s in SENSORS), where=name)
    limits = column_limits(params)
    flags: list[str] = []
    experiments: list[Experiment] = []
    seen: set[str] = set()
    for i, tab in enumerate(doc["experiment"]):
        label = tab.get("id") if isinstance(tab, dict) and isinstance(tab.get("id"), str) else None
        where = f"{name}, experiment {label!r}" if label else f"{name}, [[experiment]] #{i + 1}"
        if not isinstance(tab, dict):
            raise CampaignError(f"{where}: must be a table")
        _check_keys(tab, EXPERIMENT_REQUIRED_KEYS, EXPERIMENT_OPTIONAL_KEYS, where)
        exp = _experiment_meta(tab, where, 1.0 / rate)
        if exp.id in seen:
            raise CampaignError(f"{where}: duplicate experiment id")
        seen.add(exp.id)
        if params is not None:
            problems = operating_point_problems(params, exp)
            if problems and outliers == "error":
                raise CampaignError(f"{where}: " + "; ".join(problems) + _HINT)
            flags += [f"{where}: {q}; experiment kept" for q in problems]
        csv_path = _data_path(root, exp.file, where)
        exp.path = str(csv_path)
        if not csv_path.is_file():
            raise CampaignError(f"{where}: data file {exp.file!r} not found ({csv_path})")
        if load_data and not _read_series(csv_path, exp, limits, outliers, flags):
            continue  # flagged as excluded
        experiments.append(exp)
    if not experiments:
        if flags:
            raise CampaignError(f"{name}: no experiment left after the flagged outliers: {flags}")
        raise CampaignError(f"{name}: no [[experiment]] tables")
    return Campaign(
        crane=str(crane),
        sample_rate=rate,
        sensors=sensors,
        experiments=experiments,
        description=doc.get("description", ""),
        path=str(root.resolve()),
        flags=flags,
    )


_HINT = (
    "; read_campaign(..., outliers='flag') or crane-env identify --flag-outliers reads past it "
    "and names it"
)


def _data_path(root: Path, file: str, where: str) -> Path:
    """The resolved data file of an experiment; it must lie inside the campaign directory."""
    if Path(file).is_absolute():
        raise CampaignError(
            f"{where}: key 'file' must be a path relative to the campaign directory, "
            f"got the absolute path {file!r}"
        )
    base = root.resolve()
    path = (base / file).resolve()  # follows symbolic links
    if not path.is_relative_to(base):
        raise CampaignError(
            f"{where}: key 'file' = {file!r} resolves to {str(path)!r}, outside the campaign "
            f"directory {str(base)!r}"
        )
    return path


def check_sensor_positions(
    params: CraneParameters, s_jib: float, s_tower: float, where: str = "sensors"
) -> None:
    """Raise :class:`CampaignError` unless the IMUs sit where the model can measure.

    The jib IMU must lie on the jib ``[0, l_j]``; the tower IMU on the elastic
    upper tower part ``[h_tl, h_tl + h_tu]`` (below the joint the model's tower
    is rigid and fixed, it would measure nothing).
    """
    if not 0.0 <= s_jib <= params.l_j:
        raise CampaignError(
            f"{where}: jib_imu position {s_jib} m outside the jib [0, {params.l_j}] m"
        )
    lo, hi = params.h_tl, params.h_tl + params.h_tu
    if not lo - 1e-9 <= s_tower <= hi + 1e-9:
        raise CampaignError(
            f"{where}: tower_imu position {s_tower} m must lie on the elastic upper tower "
            f"part [{lo:.6g}, {hi:.6g}] m (from the tower foot)"
        )


def _experiment_meta(tab: dict, where: str, nominal_dt: float) -> Experiment:
    exc = tab["excitation"]
    if exc not in EXCITATIONS:
        raise CampaignError(f"{where}: unknown excitation {exc!r}; expected one of {EXCITATIONS}")
    if not tab["id"].strip():
        raise CampaignError(f"{where}: empty id")
    if exc == "emergency_stop" and "slewing_speed" not in tab:
        raise CampaignError(f"{where}: an emergency_stop needs the key 'slewing_speed'")
    vals = {k: float(tab[k]) for k, typ in EXPERIMENT_REQUIRED_KEYS.items() if typ is float}
    for k in ("hook_mass", "rope_length", "sling_length"):
        if vals[k] <= 0:
            raise CampaignError(f"{where}: {k} must be > 0, got {vals[k]}")
    if vals["payload_mass"] < 0:
        raise CampaignError(f"{where}: payload_mass must be >= 0 kg, got {vals['payload_mass']}")
    if exc in ("lift_off", "set_down") and vals["payload_mass"] <= 0:
        raise CampaignError(f"{where}: a {exc} needs payload_mass > 0")
    try:
        OperatingPoint(vals["payload_mass"], vals["hook_mass"], vals["sling_length"])
    except ValueError as e:
        raise CampaignError(f"{where}: {e}") from None
    return Experiment(
        id=tab["id"],
        file=tab["file"],
        excitation=exc,
        slewing_speed=float(tab.get("slewing_speed", 0.0)),
        description=tab.get("description", ""),
        nominal_dt=nominal_dt,
        **vals,
    )


def operating_point_problems(params: CraneParameters, e: Experiment) -> list[str]:
    """Why an experiment's operating point lies outside the data sheet (empty: it does not).

    Checks the trolley travel, the rope and sling ranges, the load chart (the
    allowed payload at ``trolley_position``) and the slewing drive's
    ``max_speed``. Each entry names the key, the value and the limit.
    """
    tr, ho = params.trolley, params.hoist
    checks = (
        ("trolley_position", e.trolley_position, tr.min_position, tr.max_position),
        ("rope_length", e.rope_length, ho.min_position, ho.max_position),
        ("sling_length", e.sling_length, *params.sling_range),
    )
    out = [
        f"{k} {v} m outside the crane's range [{lo}, {hi}] m"
        for k, v, lo, hi in checks
        if not lo - 1e-9 <= v <= hi + 1e-9
    ]
    allowed = params.max_payload(e.trolley_position)  # [kg], load chart
    if e.payload_mass > allowed * (1.0 + 1e-9):
        top = max(m for _, m in params.load_chart)
        out.append(
            f"payload_mass {e.payload_mass} kg above the load chart's {allowed:.6g} kg at "
            f"trolley_position {e.trolley_position} m (maximum load {top:.6g} kg)"
        )
    v_max = params.slewing.max_speed  # [rad/s]
    if abs(e.slewing_speed) > v_max * (1.0 + 1e-9):
        out.append(
            f"slewing_speed {e.slewing_speed} rad/s beyond the slewing drive's max_speed "
            f"{v_max:.6g} rad/s"
        )
    return out


def _read_series(
    path: Path,
    exp: Experiment,
    limits: tuple[ColumnLimit, ...] = (),
    outliers: str = "error",
    flags: list[str] | None = None,
) -> bool:
    """Parse and validate one CSV into ``exp`` (data, columns, rows, gaps).

    Samples beyond ``limits`` raise, or with ``outliers="flag"`` are dropped and
    named in ``flags``. Returns False if the experiment is excluded (fewer than
    two samples within the limits).
    """
    name = str(path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise CampaignError(
                f"{_where(name, exp.id, 1)}: empty file, expected a header row"
            ) from None
        seen: set[str] = set()
        for h in header:
            if h in seen:
                raise CampaignError(f"{_where(name, exp.id, 1)}: duplicate column {h!r}")
            seen.add(h)
        missing = [c for c in REQUIRED_COLUMNS if c not in seen]
        if missing:
            raise CampaignError(f"{_where(name, exp.id, 1)}: missing required column(s) {missing}")
        unknown = [h for h in header if h not in ALL_COLUMNS]
        if unknown:
            raise CampaignError(
                f"{_where(name, exp.id, 1)}: unknown column(s) {unknown}; allowed {ALL_COLUMNS}"
            )
        values: list[list[str]] = []
        lines: list[int] = []
        ncol = len(header)
        for fields in reader:
            if not fields:
                continue  # blank line: holds no sample
            line = reader.line_num
            if len(fields) != ncol:
                raise CampaignError(
                    f"{_where(name, exp.id, line)}: {len(fields)} fields, the header has {ncol}"
                )
            values.append(fields)
            lines.append(line)
    if not values:
        raise CampaignError(f"{_where(name, exp.id)}: no data rows after the header")
    try:
        arr = np.array(values, dtype=float)
    except ValueError:
        arr = None
    if arr is None:  # locate the first bad cell
        for fields, line in zip(values, lines, strict=True):
            for h, v in zip(header, fields, strict=True):
                try:
                    float(v)
                except ValueError:
                    what = "empty cell" if not v.strip() else f"not a number: {v!r}"
                    raise CampaignError(
                        f"{_where(name, exp.id, line)}, column {h!r}: {what}"
                    ) from None
        raise CampaignError(f"{_where(name, exp.id)}: unreadable numbers")  # pragma: no cover
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        r, c = bad[0]
        raise CampaignError(
            f"{_where(name, exp.id, lines[r])}, column {header[c]!r}: value must be finite "
            f"(NaN / inf are not measurements), got {values[r][c].strip()!r}"
        )
    t = arr[:, header.index("t")]
    d = np.diff(t)
    nonmono = np.flatnonzero(d <= 0)
    if len(nonmono):
        r = int(nonmono[0]) + 1
        raise CampaignError(
            f"{_where(name, exp.id, lines[r])}, column 't': time must increase strictly "
            f"({t[r]!r} s follows {t[r - 1]!r} s)"
        )
    rows = np.array(lines, dtype=int)
    hits = _limit_hits(arr, header, limits)
    if hits and outliers == "error":
        j, lim, bad = min(hits, key=lambda h: (int(np.flatnonzero(h[2])[0]), h[0]))
        r = int(np.flatnonzero(bad)[0])
        raise CampaignError(
            f"{_where(name, exp.id, lines[r])}, column {header[j]!r}: {values[r][j].strip()} "
            f"{lim.unit} outside the plausible range {lim.describe()} ({lim.group}: "
            f"{lim.reason})" + _HINT
        )
    if hits:
        flags = [] if flags is None else flags
        drop = np.zeros(len(arr), dtype=bool)
        for j, lim, bad in hits:
            v = arr[bad, j]
            worst = v[np.argmax(np.abs(v))]
            flags.append(
                f"{_where(name, exp.id)}, column {header[j]!r}, {_rows(rows[bad])}: "
                f"{len(v)} sample(s) outside the plausible range {lim.describe()}, "
                f"extreme {worst:.6g} {lim.unit} ({lim.group}: {lim.reason}); dropped"
            )
            drop |= bad
        if np.count_nonzero(~drop) < 2:
            flags.append(
                f"{_where(name, exp.id)}: experiment excluded, {np.count_nonzero(~drop)} of "
                f"{len(arr)} samples within the plausibility limits"
            )
            return False
        arr, rows = arr[~drop], rows[~drop]
    exp.columns = tuple(header)
    exp.data = {h: np.ascontiguousarray(arr[:, j]) for j, h in enumerate(header)}
    exp.rows = rows
    exp.gaps = find_gaps(exp.data["t"], exp.nominal_dt)
    return True


def _limit_hits(
    arr: np.ndarray, header: list[str], limits: tuple[ColumnLimit, ...]
) -> list[tuple[int, ColumnLimit, np.ndarray]]:
    """``(column index, limit, mask of the rows beyond it)`` of every column with outliers."""
    out = []
    for lim in limits:
        for c in lim.columns:
            if c in header:
                j = header.index(c)
                bad = lim.violated(arr[:, j])
                if bad.any():
                    out.append((j, lim, bad))
    return out


def _rows(rows: np.ndarray, shown: int = 5) -> str:
    """``row 7`` / ``rows 7, 9, 12 and 40 more`` (line numbers in the file)."""
    if len(rows) == 1:
        return f"row {rows[0]}"
    head = ", ".join(str(r) for r in rows[:shown])
    return f"rows {head}" + (f" and {len(rows) - shown} more" if len(rows) > shown else "")


# ================================================================== writing
def _toml_value(v) -> str:
    if isinstance(v, bool):  # pragma: no cover - no boolean keys in the format
        return "true" if v else "false"
    if isinstance(v, (int, float, np.floating, np.integer)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"refusing to write a non-finite number {f} to campaign.toml")
        return repr(f)
    return json.dumps(str(v), ensure_ascii=False)  # a valid TOML basic string


def campaign_toml(campaign: Campaign, crane_ref: str) -> str:
    """Text of ``campaign.toml`` for ``campaign`` with ``crane = crane_ref``."""
    out = [f"crane = {_toml_value(crane_ref)}"]
    if campaign.description:
        out.append(f"description = {_toml_value(campaign.description)}")
    out.append(f"sample_rate = {_toml_value(campaign.sample_rate)}  # [Hz] nominal")
    for s in SENSORS:
        out += ["", f"[sensors.{s}]", f"position = {_toml_value(campaign.sensors[s].position)}"]
    for e in campaign.experiments:
        out += ["", "[[experiment]]"]
        out += [f"{k} = {_toml_value(v)}" for k, v in e.metadata().items()]
    return "\n".join(out) + "\n"


def write_campaign(
    directory: str | os.PathLike,
    campaign: Campaign,
    copy_crane: bool = False,
    overwrite: bool = False,
) -> Path:
    """Write a campaign atomically: built in a temporary directory, then renamed.

    Parameters
    ----------
    directory
        Target directory. Must not exist, be empty, or (with ``overwrite``) be
        a campaign directory, which is then replaced as a whole.
    campaign
        What to write; each experiment's ``file`` names its CSV (relative).
    copy_crane
        Copy the crane data sheet into the campaign (self-contained); otherwise
        ``crane`` is the data sheet's path relative to ``directory``.
    overwrite
        Replace an existing campaign directory.

    Returns
    -------
    pathlib.Path
        The campaign directory.
    """
    from crane_env.model.scenarios import write_csv

    target = Path(directory).resolve()
    if target.exists():
        if not target.is_dir():
            raise FileExistsError(f"{target} exists and is not a directory")
        if any(target.iterdir()):
            if not overwrite:
                raise FileExistsError(f"{target} is not empty (pass overwrite=True)")
            if not (target / CAMPAIGN_FILE).is_file():
                raise FileExistsError(f"refusing to replace {target}: it is not a campaign")
    ids = [e.id for e in campaign.experiments]
    if len(set(ids)) != len(ids):
        raise ValueError(f"duplicate experiment ids in {ids}")
    files = [e.file for e in campaign.experiments]
    if len(set(files)) != len(files):
        raise ValueError(f"two experiments share a file name in {files}")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    try:
        crane = Path(campaign.crane).resolve()
        if copy_crane:
            shutil.copyfile(crane, tmp / crane.name)
            ref = crane.name
        else:
            ref = os.path.relpath(crane, target)
        for e in campaign.experiments:
            rel = Path(e.file)
            if rel.is_absolute() or ".." in rel.parts:
                raise ValueError(f"experiment {e.id!r}: file must be a relative name, got {e.file}")
            cols = [c for c in e.columns if c in e.data] or [c for c in ALL_COLUMNS if c in e.data]
            missing = [c for c in REQUIRED_COLUMNS if c not in cols]
            if missing:
                raise ValueError(f"experiment {e.id!r}: missing required column(s) {missing}")
            write_csv(tmp / rel, cols, np.column_stack([e.data[c] for c in cols]))
        (tmp / CAMPAIGN_FILE).write_text(campaign_toml(campaign, ref), encoding="utf-8")
        replace_dir(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


__all__ = [
    "Campaign", "CampaignError", "Experiment", "Sensor", "read_campaign", "write_campaign",
    "find_gaps", "gap_segments", "check_sensor_positions", "campaign_toml", "EXCITATIONS",
    "operating_point_problems", "column_limits", "ColumnLimit", "OUTLIER_MODES",
    "SENSORS", "REQUIRED_COLUMNS", "OPTIONAL_COLUMNS", "ALL_COLUMNS", "IMU_COLUMNS",
    "DRIVE_COLUMNS", "CMD_COLUMNS", "SWAY_COLUMNS", "GAP_FACTOR", "CAMPAIGN_FILE",
]  # fmt: skip
