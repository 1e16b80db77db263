"""Domain randomisation declared as data (safe-control-gym style).

Each entry is either ``{"low": a, "high": b}`` (uniform draw) or a fixed
number. ``payload_mass`` may use ``"high": "load_chart"``: the largest payload
the load chart allows over the episode's trolley positions. Units: SI
(kg, m, rad); ``stiffness_*`` are dimensionless factors on the structural
stiffnesses derived from the data sheet.

Override per env with ``randomization={...}`` (merged into the named preset)
or per episode with ``reset(options={...})`` (a number fixes the value, a
``{"low", "high"}`` dict redraws it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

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

PRESETS = {
    "transport": {"train": TRANSPORT_TRAIN, "held_out": TRANSPORT_HELD_OUT},
    "sway_damping": {"train": SWAY_TRAIN, "held_out": SWAY_HELD_OUT},
}


def resolve(task: str, preset: str | Mapping[str, Any] = "train", overrides=None) -> dict[str, Any]:
    """The randomisation table of a task: a named preset merged with overrides."""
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
    for key, spec in (overrides or {}).items():
        if key not in table:
            raise ValueError(f"unknown randomization key {key!r}; known: {sorted(table)}")
        table[key] = validate_spec(key, spec)
    return table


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
