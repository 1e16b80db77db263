"""The commissioning campaign of ``LQR-identified`` and the cache of its diagnoses.

:func:`run_diagnosis` records a realistic campaign on a crane's true structure
with the virtual instrumented crane (:func:`crane_env.sysid.virtual.make_campaign`,
a field campaign's plan, :func:`crane_env.sysid.virtual.field_plan`) and diagnoses
it (:func:`crane_env.sysid.diagnosis.identify`); :func:`diagnosis_summary` keeps
what the design of :mod:`agents.baselines.identified` needs, as JSON;
:class:`DiagnosisCache` stores it per crane (key: SHA-256 of the crane's
description, the campaign's settings and :data:`CACHE_VERSION`; folder
``$CRANE_ENV_IDENTIFIED_CACHE``, else ``~/.cache/crane_env/identified``; written
atomically), so that a repeated evaluation runs no diagnosis.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from agents.policy import FieldCrane
from crane_env.model.parameters import CraneParameters
from crane_env.util.atomic import atomic_write_text

__all__ = [
    "CACHE_ENV", "CACHE_VERSION", "DiagnosisCache", "default_cache_dir", "diagnosis_summary",
    "run_diagnosis",
]  # fmt: skip

#: bump when the campaign, the diagnosis or the summary changes what a cached entry means
CACHE_VERSION = 1
#: environment variable naming the cache folder
CACHE_ENV = "CRANE_ENV_IDENTIFIED_CACHE"


def default_cache_dir() -> Path:
    """``$CRANE_ENV_IDENTIFIED_CACHE``, else ``$XDG_CACHE_HOME/crane_env/identified``
    (``~/.cache/crane_env/identified``)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "crane_env" / "identified"


# ------------------------------------------------------------------- diagnosis
def diagnosis_summary(report: dict, effects: dict) -> dict:
    """What the design needs from a diagnosis: JSON-ready.

    Parameters
    ----------
    report
        :attr:`crane_env.sysid.diagnosis.IdentifyResult.report`.
    effects
        :attr:`crane_env.sysid.diagnosis.IdentifyResult.effects`: the accepted
        extensions with all their parameter values (held ones included).

    Returns
    -------
    dict
        ``verdict``; ``accepted``: the accepted extensions in the order of acceptance
        (named findings, or the ``partial`` ones of an ``unexplained`` verdict: they
        lowered the held-out error); ``effects``; ``stiffness_factors``: the base
        calibration's eq. (54) factors, replaced by the joint calibration of each
        accepted frequency extension in turn (the diagnosis' own final stiffnesses);
        ``held_out``: the held-out error before and after the extensions.
    """
    base = report["base"]
    cal = base.get("calibration") or {"factors": {}}
    factors = {k: float(v["value"]) for k, v in cal["factors"].items()}
    accepted = list(report.get("findings") or []) + list(report.get("partial") or [])
    for f in accepted:
        joint = f.get("joint_calibration")
        if joint:
            factors = {k: float(v["value"]) for k, v in joint["factors"].items()}
    ho = base.get("held_out", {})
    return {
        "verdict": report["verdict"],
        "accepted": [f["effect"] for f in accepted],
        "effects": {n: {k: float(v) for k, v in p.items()} for n, p in effects.items()},
        "stiffness_factors": factors,
        "held_out": {"error": ho.get("error"), "final_error": ho.get("final_error")},
    }


def run_diagnosis(
    crane: FieldCrane,
    params: CraneParameters,
    seed: int,
    folder: str | Path,
    n_experiments: int = 10,
    duration: float = 20.0,
    workers: int = 1,
) -> dict:
    """Record a campaign on ``crane`` and diagnose it; returns :func:`diagnosis_summary`.

    Parameters
    ----------
    crane
        The true crane (the campaign's hidden structure and effects).
    params
        The data sheet's parameters (the reference crane; the campaign carries the
        embedded data sheet, which the diagnosis starts from).
    seed
        Of the campaign's plan, noise, bias and misalignment.
    folder
        Where the campaign is written.
    n_experiments, duration
        Size of the campaign: experiments of the field plan, record length [s].
    workers
        Processes of the diagnosis (:func:`crane_env.sysid.diagnosis.identify`).

    Returns
    -------
    dict
        :func:`diagnosis_summary` with the diagnosis' ``seconds``; a campaign the
        diagnosis cannot score (:class:`crane_env.sysid.diagnosis.IdentificationError`)
        gives verdict ``failed`` with its ``error``, nothing accepted and no factors
        (the design is then the data sheet's).
    """
    from crane_env.envs.field import episode_parameters
    from crane_env.model.extensions import model_factory
    from crane_env.sysid.diagnosis import IdentificationError, identify
    from crane_env.sysid.virtual import field_plan, make_campaign

    effects = {n: dict(p) for n, p in crane.effects.items()}
    if crane.drive_lag_tau > 0.0:
        effects["drive_lag"] = {"tau": crane.drive_lag_tau}
    drawn = {"stiffness_c_jy": crane.stiffness_factors.get("c_jy", 1.0)}
    if "jib_radial_bending" in effects:  # the episode's c_jy scales the guying alone
        drawn["ei_y_factor"] = effects["jib_radial_bending"]["ei_y_factor"]
    plan = field_plan(params, np.random.default_rng(seed), n_experiments,
                      hook_mass=crane.hook_mass, sling_length=crane.sling_length)  # fmt: skip
    damping = {k: v for k, v in crane.damping.items() if v > 0.0} or None
    vc = make_campaign(
        folder, seed=seed, plan=plan, duration=duration, damping=damping,
        model_factory=model_factory(effects) if effects else None,
        stiffness_factors=crane.stiffness_factors,
        true_structure=lambda p: episode_parameters(p, drawn),
    )  # fmt: skip
    t0 = time.perf_counter()
    try:
        result = identify(vc.campaign, workers=workers)
    except IdentificationError as exc:  # nothing to design on: the data sheet
        return {"verdict": "failed", "error": str(exc), "accepted": [], "effects": {},
                "stiffness_factors": {}, "held_out": {},
                "seconds": time.perf_counter() - t0}  # fmt: skip
    out = diagnosis_summary(result.report, result.effects)
    out["seconds"] = float(result.seconds)
    return out


class DiagnosisCache:
    """Diagnosis summaries per crane, one JSON file per key, written atomically.

    ``folder`` None: :func:`default_cache_dir`. :meth:`key` hashes the crane's
    description with the campaign's settings and :data:`CACHE_VERSION`.
    """

    def __init__(self, folder: str | os.PathLike | None = None) -> None:
        self.folder = Path(folder).expanduser() if folder is not None else default_cache_dir()

    @staticmethod
    def key(crane: FieldCrane, settings: dict) -> str:
        """SHA-256 (hex) of the crane, the campaign settings and the cache version."""
        text = json.dumps({"version": CACHE_VERSION, "crane": crane.describe(),
                           "settings": settings}, sort_keys=True)  # fmt: skip
        return hashlib.sha256(text.encode()).hexdigest()

    def path(self, key: str) -> Path:
        """The entry's file."""
        return self.folder / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """The stored summary, or None (missing, or unreadable: then re-diagnosed)."""
        try:
            return json.loads(self.path(key).read_text())["diagnosis"]
        except (OSError, ValueError, KeyError):
            return None

    def put(self, key: str, crane: FieldCrane, settings: dict, diagnosis: dict) -> None:
        """Store ``diagnosis`` (with the crane and settings it belongs to)."""
        entry = {"version": CACHE_VERSION, "crane": crane.describe(), "settings": settings,
                 "diagnosis": diagnosis}  # fmt: skip
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path(key), json.dumps(entry, indent=1, allow_nan=False) + "\n")
