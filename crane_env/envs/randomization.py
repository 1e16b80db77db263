"""Domain randomisation declared as data (safe-control-gym style).

Each entry is either ``{"low": a, "high": b}`` (uniform draw) or a fixed
number. ``payload_mass`` may use ``"high": "load_chart"``: the largest payload
the load chart allows over the episode's trolley positions. Units: SI
(kg, m, rad); ``stiffness_*`` are dimensionless factors on the structural
stiffnesses derived from the data sheet.

Override per env with ``randomization={...}`` (merged into the named preset)
or per episode with ``reset(options={...})`` (a number fixes the value, a
``{"low", "high"}`` dict redraws it).

The field ranges (``"field"``, ``"field_train"``) add per-episode draws of the
model extensions (:data:`EFFECT_KEYS`), a load-cell bias and the sensor
noise (:data:`FIELD_KEYS`); any table may carry them. They are drawn after
every other entry (and after the initial sway's phases), in the order of
:data:`FIELD_KEYS`, so a table without them draws exactly as before.
``seed_stream`` (an integer, not a draw) makes the episodes of a range, their
observation noise included, come from their own random stream
(:func:`stream_generator`): ``field`` and ``field_train`` episodes of one seed
are independent.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

STIFFNESS_KEYS = (
    "stiffness_c_tx",
    "stiffness_c_ty",
    "stiffness_c_tz",
    "stiffness_c_jy",
    "stiffness_i_zz_j",
)

_COMMON: dict[str, Any] = {
    "hook_mass": {"low": 120.0, "high": 180.0},  # [kg]
    "sling_length": {"low": 1.0, "high": 3.0},  # l_dp [m]
    **{k: {"low": 0.85, "high": 1.15} for k in STIFFNESS_KEYS},  # about +-15 %
}

#: Training range of CraneTransport-v0.
TRANSPORT_TRAIN: dict[str, Any] = {
    "payload_mass": {"low": 100.0, "high": "load_chart"},  # [kg]
    "rope_length": {"low": 5.0, "high": 22.0},  # l at the start [m]
    "rope_target": {"low": 5.0, "high": 22.0},  # l at the target [m]
    "trolley_start": {"low": 5.0, "high": 35.0},  # [m]
    "trolley_target": {"low": 5.0, "high": 35.0},  # [m]
    "slewing_target": {"low": -math.pi / 2, "high": math.pi / 2},  # relative to the start [rad]
    "initial_sway": {"low": 0.0, "high": 0.01},  # rope angle amplitude [rad]
    **_COMMON,
}

#: Held-out evaluation range of CraneTransport-v0: heavier payloads, longer ropes,
#: larger structural deviations, longer trolley travel than in training.
TRANSPORT_HELD_OUT: dict[str, Any] = {
    **TRANSPORT_TRAIN,
    "payload_mass": {"low": 800.0, "high": "load_chart"},
    "rope_length": {"low": 22.0, "high": 28.0},
    "rope_target": {"low": 22.0, "high": 28.0},
    "trolley_start": {"low": 3.0, "high": 38.5},
    "trolley_target": {"low": 3.0, "high": 38.5},
    **{k: {"low": 0.8, "high": 1.2} for k in STIFFNESS_KEYS},
}

#: Training range of CraneSwayDamping-v0 (the crane starts swinging and vibrating).
SWAY_TRAIN: dict[str, Any] = {
    "payload_mass": {"low": 100.0, "high": "load_chart"},
    "rope_length": {"low": 5.0, "high": 22.0},
    "trolley_start": {"low": 5.0, "high": 35.0},
    "initial_sway": {"low": 0.02, "high": 0.08},  # [rad]
    "initial_sling_sway": {"low": 0.0, "high": 0.03},  # lower pendulum [rad]
    "jib_deflection": {"low": -0.05, "high": 0.05},  # initial q_v1, slewing bending [m]
    "lift_off": {
        "low": 0.0,
        "high": 1.0,
    },  # probability-like draw: > 0.5 starts unloaded (lift-off)
    **_COMMON,
}

SWAY_HELD_OUT: dict[str, Any] = {
    **SWAY_TRAIN,
    "payload_mass": {"low": 800.0, "high": "load_chart"},
    "rope_length": {"low": 22.0, "high": 28.0},
    "trolley_start": {"low": 3.0, "high": 38.5},
    **{k: {"low": 0.8, "high": 1.2} for k in STIFFNESS_KEYS},
}

#: Field-range keys of the model extensions (:mod:`crane_env.model.extensions`):
#: randomisation key -> (extension, parameter); bounds are the extension's.
EFFECT_KEYS: dict[str, tuple[str, str]] = {
    "drive_lag_tau": ("drive_lag", "tau"),  # [s]
    "c_slew": ("slewing_compliance", "c_slew"),  # [N m/rad]
    "ea_per_fall": ("rope_elasticity", "ea_per_fall"),  # [N]
    "ei_y_factor": ("jib_radial_bending", "ei_y_factor"),  # [-]
    "zeta_s": ("structural_damping", "zeta_s"),  # [-]
    "zeta_p": ("pendulum_damping", "zeta_p"),  # [-]
}
#: Per-episode keys of the field ranges, in their draw order (after all others):
#: the extensions, the load cell's bias relative to the payload [-] (the load cell
#: reads ``payload_mass (1 + load_cell_bias)``) and a factor [-] on the sensor
#: noise's standard deviations (the env's ``sensor_noise``, else the default noise).
FIELD_KEYS = (*EFFECT_KEYS, "load_cell_bias", "sensor_noise")
#: Bounds of the two keys that are not extension parameters.
_OWN_BOUNDS = {"load_cell_bias": (-0.5, 0.5), "sensor_noise": (0.0, 100.0)}
#: Entries that the first draw loop of an episode skips (drawn later, or not a draw).
LATE_KEYS = ("payload_mass", *FIELD_KEYS, "seed_stream")

#: Operating entries of the field ranges: the union of the training and held-out ranges.
_FIELD_OPERATION: dict[str, Any] = {
    "payload_mass": {"low": 100.0, "high": "load_chart"},
    "rope_length": {"low": 5.0, "high": 28.0},
    "trolley_start": {"low": 3.0, "high": 38.5},
    **{k: {"low": 0.75, "high": 1.25} for k in STIFFNESS_KEYS},  # +-25 %
}
#: Per-episode model of the field ranges (a real crane: its drives lag, its slewing gear,
#: rope and jib are elastic, its load cell is off by a few per cent, its sensors are noisy).
_FIELD_MODEL: dict[str, Any] = {
    "drive_lag_tau": {"low": 0.0, "high": 0.5},  # [s] frequency-converter drives
    "c_slew": {"low": 1.0e8, "high": 4.0e8},  # [N m/rad] slewing gear, always compliant
    "ea_per_fall": {"low": 3.0e6, "high": 6.0e6},  # [N] steel rope, per fall
    "ei_y_factor": {"low": 0.5, "high": 1.0},  # [-] on E I_yy,j, vertical jib bending
    "zeta_s": {"low": 0.0, "high": 0.03},  # [-] structural modes
    "zeta_p": {"low": 0.0, "high": 0.01},  # [-] pendulum modes
    "load_cell_bias": {"low": -0.05, "high": 0.05},  # [-] of the payload
    "sensor_noise": 1.0,  # [-] the default noise
}


def narrowed(table: Mapping[str, Any], fraction: float,
             keep: tuple[str, ...] = ()) -> dict[str, Any]:  # fmt: skip
    """A copy of ``table`` with every interval narrowed by ``fraction`` of its width at
    both ends (``"load_chart"`` upper bounds and the entries in ``keep`` unchanged).

    Parameters
    ----------
    table
        Randomisation table (entries as in the module docstring).
    fraction
        Share of each interval's width cut off at each end, in [0, 0.5).
    keep
        Keys left as they are.

    Returns
    -------
    dict
        The narrowed table.
    """
    if not 0.0 <= fraction < 0.5:
        raise ValueError(f"fraction must be in [0, 0.5), got {fraction}")
    out = dict(table)
    for key, spec in table.items():
        if key in keep or not isinstance(spec, Mapping) or spec["high"] == "load_chart":
            continue
        cut = fraction * (spec["high"] - spec["low"])
        lo, hi = (float(f"{v:.12g}") for v in (spec["low"] + cut, spec["high"] - cut))
        out[key] = {"low": lo, "high": hi}
    return out


#: Field range of CraneTransport-v0: the union of the training and held-out operating
#: ranges, +-25 % stiffness, the per-episode model extensions, load-cell bias and noise.
TRANSPORT_FIELD: dict[str, Any] = {
    **TRANSPORT_TRAIN,
    **_FIELD_OPERATION,
    "rope_target": {"low": 5.0, "high": 28.0},
    "trolley_target": {"low": 3.0, "high": 38.5},
    **_FIELD_MODEL,
    "seed_stream": 1,
}
#: Training counterpart of TRANSPORT_FIELD: every interval 10 % of its width narrower at
#: both ends, the payload from 200 kg, its own seed stream.
TRANSPORT_FIELD_TRAIN: dict[str, Any] = {
    **narrowed(TRANSPORT_FIELD, 0.1),
    "payload_mass": {"low": 200.0, "high": "load_chart"},
    "seed_stream": 2,
}
SWAY_FIELD: dict[str, Any] = {**SWAY_TRAIN, **_FIELD_OPERATION, **_FIELD_MODEL, "seed_stream": 1}
SWAY_FIELD_TRAIN: dict[str, Any] = {
    **narrowed(SWAY_FIELD, 0.1, keep=("lift_off",)),
    "payload_mass": {"low": 200.0, "high": "load_chart"},
    "seed_stream": 2,
}

PRESETS = {
    "transport": {"train": TRANSPORT_TRAIN, "held_out": TRANSPORT_HELD_OUT,
                  "field": TRANSPORT_FIELD, "field_train": TRANSPORT_FIELD_TRAIN},
    "sway_damping": {"train": SWAY_TRAIN, "held_out": SWAY_HELD_OUT,
                     "field": SWAY_FIELD, "field_train": SWAY_FIELD_TRAIN},
}  # fmt: skip


def resolve(task: str, preset: str | Mapping[str, Any] = "train", overrides=None) -> dict[str, Any]:
    """The randomisation table of a task: a named preset merged with overrides.

    Parameters
    ----------
    task
        ``"transport"`` or ``"sway_damping"``.
    preset
        A name of :data:`PRESETS` (``"train"``, ``"held_out"``, ``"field"``,
        ``"field_train"``) or a dict of overrides of ``"train"``.
    overrides
        Entries that replace the preset's; the keys of :data:`FIELD_KEYS` and
        ``seed_stream`` may be added to any preset.

    Returns
    -------
    dict
        The validated table.

    Raises
    ------
    ValueError
        Unknown task, preset or key, or an entry out of its bounds.
    """
    if task not in PRESETS:
        raise ValueError(f"unknown task {task!r}")
    if isinstance(preset, str):
        if preset not in PRESETS[task]:
            raise ValueError(
                f"randomization preset must be one of {sorted(PRESETS[task])}, got {preset!r}"
            )
        table = dict(PRESETS[task][preset])
    else:
        table = dict(PRESETS[task]["train"])
        overrides = {**dict(preset), **(overrides or {})}
    known = {*table, *FIELD_KEYS, "seed_stream"}
    for key, spec in (overrides or {}).items():
        if key not in known:
            raise ValueError(f"unknown randomization key {key!r}; known: {sorted(known)}")
        table[key] = validate_entry(key, spec)
    return table


def validate_entry(key: str, spec: Any) -> Any:
    """:func:`validate_spec`, then the bounds of a field key (:data:`FIELD_KEYS`) and the
    type of ``seed_stream`` (a non-negative integer).

    Parameters
    ----------
    key
        The entry's name.
    spec
        A number or ``{"low": a, "high": b}`` (``seed_stream``: an integer).

    Returns
    -------
    float, dict or int
        The validated entry.
    """
    if key == "seed_stream":
        if isinstance(spec, bool) or not isinstance(spec, (int, np.integer)) or spec < 0:
            raise ValueError(f"randomization['seed_stream'] must be an integer >= 0, got {spec!r}")
        return int(spec)
    out = validate_spec(key, spec)
    if key in FIELD_KEYS:
        lo_b, hi_b = field_bounds(key)
        lo, hi = (out["low"], out["high"]) if isinstance(out, dict) else (out, out)
        if hi == "load_chart":
            raise ValueError(f"randomization[{key!r}]: 'load_chart' bounds only payload_mass")
        if not lo_b <= lo <= hi <= hi_b:
            raise ValueError(
                f"randomization[{key!r}] = {spec!r} outside its bounds [{lo_b:g}, {hi_b:g}]"
            )
    return out


def field_bounds(key: str) -> tuple[float, float]:
    """Allowed range of a field key.

    Parameters
    ----------
    key
        One of :data:`FIELD_KEYS`.

    Returns
    -------
    tuple of float
        ``(low, high)``: the extension parameter's bounds, or the key's own.
    """
    if key in EFFECT_KEYS:
        from crane_env.model.extensions import get_extension

        ext, name = EFFECT_KEYS[key]
        return next(p.bounds for p in get_extension(ext).parameters if p.name == name)
    return _OWN_BOUNDS[key]


def drawn_extensions(table: Mapping[str, Any]) -> set[str]:
    """The extensions a randomisation table draws per episode.

    Parameters
    ----------
    table
        A randomisation table.

    Returns
    -------
    set of str
        Names of the extensions (:data:`EFFECT_KEYS`) whose parameters it holds.
    """
    return {EFFECT_KEYS[k][0] for k in table if k in EFFECT_KEYS}


def drawn_damping(drawn: Mapping[str, float]) -> dict[str, float]:
    """The modal damping ratios an episode drew.

    Parameters
    ----------
    drawn
        The episode's draws (``zeta_s``, ``zeta_p`` where present).

    Returns
    -------
    dict
        The ratios [-] by the mode groups of :func:`crane_env.modal.damping.apply_damping`
        (``structural``, ``pendulum``).
    """
    names = {"zeta_s": "structural", "zeta_p": "pendulum"}
    return {names[k]: float(drawn[k]) for k in names if k in drawn}


def stream_generator(rng: np.random.Generator, stream: int) -> np.random.Generator:
    """The generator of one episode of a range with ``seed_stream``: seeded from one draw
    of ``rng`` together with ``stream``, so ranges of different streams draw independent
    episodes (and observation noise) from the same env seed, single and vector envs alike.

    Parameters
    ----------
    rng
        The env's generator (one integer is drawn from it).
    stream
        The range's ``seed_stream``.

    Returns
    -------
    numpy.random.Generator
        The episode's generator.
    """
    return np.random.default_rng([int(rng.integers(2**63)), int(stream)])


def validate_spec(key: str, spec: Any) -> Any:
    """Check one entry: a finite number or ``{"low": a, "high": b}`` with a <= b."""
    if isinstance(spec, Mapping):
        if set(spec) != {"low", "high"}:
            raise ValueError(
                f"randomization[{key!r}] must have exactly 'low' and 'high', got {dict(spec)}"
            )
        lo, hi = spec["low"], spec["high"]
        if hi == "load_chart":
            if not (isinstance(lo, (int, float)) and math.isfinite(lo)):
                raise ValueError(f"randomization[{key!r}]['low'] must be a finite number")
            return {"low": float(lo), "high": "load_chart"}
        for v in (lo, hi):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(
                    f"randomization[{key!r}] bounds must be finite numbers, got {dict(spec)}"
                )
        if lo > hi:
            raise ValueError(f"randomization[{key!r}]: low {lo} > high {hi}")
        return {"low": float(lo), "high": float(hi)}
    if isinstance(spec, bool) or not isinstance(spec, (int, float)) or not math.isfinite(spec):
        raise ValueError(
            f"randomization[{key!r}] must be a number or {{'low', 'high'}}, got {spec!r}"
        )
    return float(spec)
