"""The level check: does each IMU's static reading agree with gravity on the model?

An IMU measures specific force; at the structure's rest position the model
predicts its projection of gravity onto the sensor's horizontal axes (a fraction
of a degree of tower and jib inclination under load), and during an experiment
the replay predicts it at every sample. Per replayed experiment and IMU, the mean
of the measured minus the replayed specific force in the sensor's x and y axes
(:attr:`crane_env.sysid.terms.ReplayResult.offsets`) gives
``z = |offset| / LEVEL_FLOOR``: a sensor's zero offset and the mounting tolerance
stay within the floor, an IMU mounted tilted by degrees does not
(``g sin 4 deg = 0.68 m/s^2``). No model extension changes this static reading,
so it is a check of its own rather than a term that the extensions compete on:
the IMU fails when ``sum min(z, OUTLIER)^2`` over its experiments exceeds
``UNEXPLAINED_FACTOR`` times the ``SIGNIFICANCE`` quantile of chi-square(n), and a
campaign with a failing IMU is ``unexplained`` (the records are not those of the
modelled crane with a level sensor), whatever the extensions explain.
"""

from __future__ import annotations

import math

import numpy as np

from crane_env.sysid.state import DiagnosisState
from crane_env.sysid.terms import LEVEL_FLOOR, OUTLIER, SIGNIFICANCE, UNEXPLAINED_FACTOR

G = 9.81  # [m/s^2]


def level_check(dg: DiagnosisState, effects: dict) -> dict[str, dict]:
    """Per IMU the level check over every replayed experiment (module docstring).

    ``effects``: the model the replays are taken from (the diagnosis uses the base
    model's, ``{}``, whose replays it has already made). Returns
    ``{imu: {"n", "chi2", "limit", "passed", "mean_offset" [m/s^2, x and y],
    "tilt_deg" (of the mean offset), "n_beyond_floor"}}``; an IMU without a
    replayed experiment is left out.
    """
    from scipy.stats import chi2 as chi2_dist

    offs: dict[str, list[tuple[float, float]]] = {}
    for eid, ed in dg.exps.items():
        rep = dg.replay(eid, effects) if ed.replayable else None
        if rep is None:
            continue
        for imu, o in rep.offsets.items():
            offs.setdefault(imu, []).append(o)
    out = {}
    for imu, os_ in sorted(offs.items()):
        o = np.array(os_)
        z = np.hypot(o[:, 0], o[:, 1]) / LEVEL_FLOOR
        c = float(np.sum(np.minimum(z, OUTLIER) ** 2))
        limit = float(chi2_dist.ppf(SIGNIFICANCE, len(z)))
        mean = o.mean(axis=0)
        out[imu] = {
            "n": len(z), "chi2": c, "limit": limit,
            "passed": bool(c <= UNEXPLAINED_FACTOR * limit),
            "mean_offset": [float(mean[0]), float(mean[1])],
            "tilt_deg": math.degrees(math.asin(min(float(np.hypot(*mean)) / G, 1.0))),
            "n_beyond_floor": int(np.sum(z > 1.0)),
        }  # fmt: skip
    return out


def level_notes(check: dict[str, dict]) -> list[str]:
    """One note per failing IMU for the report."""
    return [
        f"{imu}: its mean horizontal specific force differs from the model's by "
        f"{math.hypot(*c['mean_offset']):.2f} m/s^2 (a tilt of about {c['tilt_deg']:.1f} deg) "
        f"in {c['n_beyond_floor']} of {c['n']} replayed experiments, beyond the "
        f"{LEVEL_FLOOR} m/s^2 of sensor offset and mounting tolerance: check how the IMU is "
        "mounted; no model effect explains a static reading"
        for imu, c in check.items() if not c["passed"]
    ]  # fmt: skip


__all__ = ["level_check", "level_notes", "G"]
