"""Decoy campaigns: cranes with physics that no model extension describes.

Each decoy is a realistic field campaign (:func:`crane_env.sysid.virtual.hidden_effect_campaign`
with nothing hidden) of a crane that departs from the model in a way
:mod:`crane_env.model.extensions` has no parameter for. The campaign's data sheet
stays the nominal one; the departure lives only in the simulated crane or logger.
A correct diagnosis (:func:`crane_env.sysid.diagnosis.identify`) names no cause
for it and calls the campaign ``unexplained``, or at least does not explain it
with an extension.

Kinds (:data:`DECOY_KINDS`):

``tilted_imu``
    One IMU mounted tilted by 4-8 deg (drawn from the seed; ``tilt`` [rad]) about
    an axis in its own x-y plane (drawn; ``axis`` [rad] from the x axis), on top
    of the misalignment of every realistic campaign (a few tenths of a degree).
    Gravity appears in the IMU's ``acc_x`` / ``acc_y`` (``g sin(tilt)``, about 0.7
    to 1.4 m/s^2) and the channels of the radial and slewing directions mix.
``jib_mass_distribution``
    The jib's mass as on the data sheet, its centre of mass ``s_j`` moved 3-5 m
    towards the tip (drawn; ``com_shift`` [m]), e.g. walkways, cable trays and
    lights the data sheet leaves out. The linear mass per length of eq. (47) is
    re-derived for the new centre (``mu1 = 12 m s / l^3 - 6 m / l^2``,
    ``mu0 = 4 m / l - 6 m s / l^2``), which raises the jib's second moment about
    its root; the stiffnesses, shape functions and cross-section inertias stay.

Not representable with this model (:data:`NOT_REPRESENTABLE`): a foundation that
rocks on its springs. The model's platform and lower tower part are rigid and
fixed to the ground (the tower's elasticity is one joint at ``h_tl``, eq. (26));
rocking tilts platform, counterweight and the whole tower about the foundation,
a degree of freedom the derivation (:mod:`crane_env.model.derivation`) lacks.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from crane_env.model.parameters import CraneParameters
from crane_env.sysid.virtual import VirtualCampaign, hidden_effect_campaign

DECOY_KINDS = ("tilted_imu", "jib_mass_distribution")
#: Departures asked for that the model cannot represent honestly, and why.
NOT_REPRESENTABLE = {
    "foundation_rocking": "needs a rocking degree of freedom of the platform on its foundation; "
    "the model's platform and lower tower are rigid and fixed to the ground",
}
#: Range of the IMU tilt [rad] drawn for ``tilted_imu``.
TILT_RANGE = (math.radians(4.0), math.radians(8.0))
#: Range of the shift [m] of the jib's centre of mass drawn for ``jib_mass_distribution``.
COM_SHIFT_RANGE = (3.0, 5.0)
#: Spawn key of the seed's stream for the decoys' magnitudes.
_DECOY_STREAM = 1 << 21


def jib_second_moment(params: CraneParameters) -> float:
    """``int_0^l mu(x) x^2 dx`` [kg m^2] of the jib's mass per length (eq. 47)."""
    l = params.l_j
    return params.mu0 * l**3 / 3.0 + params.mu1 * l**4 / 4.0


def jib_mass_moved(params: CraneParameters, com_shift: float) -> CraneParameters:
    """The parameters with the jib's centre of mass moved by ``com_shift`` [m], same mass.

    Raises ``ValueError`` if the new centre leaves the middle third of the jib, where
    the linear mass per length of eq. (47) would become negative.
    """
    l = params.l_j
    m = params.mu0 * l + params.mu1 * l**2 / 2.0
    s = (params.mu0 * l**2 / 2.0 + params.mu1 * l**3 / 3.0) / m + float(com_shift)
    if not l / 3.0 <= s <= 2.0 * l / 3.0:
        raise ValueError(f"jib centre of mass {s:.3f} m outside the middle third "
                         f"[{l / 3:.3f}, {2 * l / 3:.3f}] m (eq. 47)")  # fmt: skip
    mu1 = 12.0 * m * s / l**3 - 6.0 * m / l**2  # eq. (47)
    mu0 = 4.0 * m / l - 6.0 * m * s / l**2  # eq. (47)
    return dataclasses.replace(params, s_j=s, mu0=mu0, mu1=mu1)


def decoy_campaign(
    out_dir: str | Path,
    seed: int,
    kind: str,
    *,
    imu: str = "jib_imu",
    tilt: float | None = None,
    axis: float | None = None,
    com_shift: float | None = None,
    **kw,
) -> tuple[VirtualCampaign, dict]:
    """A realistic campaign of a crane with the departure ``kind`` (module docstring).

    Parameters
    ----------
    out_dir, seed
        As for :func:`crane_env.sysid.virtual.hidden_effect_campaign` (same plan,
        structure draw and noise as its campaign with nothing hidden and the same
        seed); the decoy's magnitude is drawn from its own stream of the seed.
    kind
        One of :data:`DECOY_KINDS`.
    imu, tilt, axis
        ``tilted_imu``: the IMU (``jib_imu`` or ``tower_imu``), the tilt [rad] and
        the direction of the tilt axis in the IMU's x-y plane [rad from x].
    com_shift
        ``jib_mass_distribution``: shift of the jib's centre of mass [m], + to the tip.
    **kw
        To :func:`~crane_env.sysid.virtual.hidden_effect_campaign` and
        :func:`~crane_env.sysid.virtual.make_campaign` (e.g. ``n_experiments``,
        ``duration``).

    Returns
    -------
    (VirtualCampaign, dict)
        The campaign and the truth: ``kind``, ``expected_verdict``
        (``"unexplained"``), a ``description`` and the decoy's parameters.
    """
    if kind in NOT_REPRESENTABLE:
        raise NotImplementedError(f"decoy {kind!r}: {NOT_REPRESENTABLE[kind]}")
    if kind not in DECOY_KINDS:
        raise ValueError(f"unknown decoy {kind!r}; expected one of {DECOY_KINDS}")
    stream = np.random.SeedSequence(seed, spawn_key=(_DECOY_STREAM, DECOY_KINDS.index(kind)))
    rng = np.random.default_rng(stream)
    truth: dict = {"kind": kind, "expected_verdict": "unexplained"}
    if kind == "tilted_imu":
        if imu not in ("jib_imu", "tower_imu"):
            raise ValueError(f"unknown IMU {imu!r}; expected jib_imu or tower_imu")
        th = float(rng.uniform(*TILT_RANGE)) if tilt is None else float(tilt)
        phi = float(rng.uniform(0.0, 2.0 * math.pi)) if axis is None else float(axis)
        rotvec = [th * math.cos(phi), th * math.sin(phi), 0.0]
        vc, _ = hidden_effect_campaign(out_dir, seed, (), imu_mounting={imu: rotvec}, **kw)
        truth.update(imu=imu, tilt=th, axis=phi, rotation_vector=rotvec,
                     description=f"{imu} mounted tilted by {math.degrees(th):.2f} deg about "
                     f"an axis {math.degrees(phi):.0f} deg from its x axis")  # fmt: skip
        return vc, truth
    shift = float(rng.uniform(*COM_SHIFT_RANGE)) if com_shift is None else float(com_shift)
    seen: dict[str, CraneParameters] = {}

    def moved(p: CraneParameters) -> CraneParameters:
        seen["before"] = p
        return jib_mass_moved(p, shift)

    vc, _ = hidden_effect_campaign(out_dir, seed, (), true_structure=moved, **kw)
    before = seen["before"]
    truth.update(
        com_shift=shift, s_j=vc.params.s_j, s_j_sheet=before.s_j,
        mu0=vc.params.mu0, mu1=vc.params.mu1,
        second_moment_ratio=jib_second_moment(vc.params) / jib_second_moment(before),
        description=f"jib centre of mass {shift:.2f} m further out than the data sheet's "
        f"({before.s_j:.2f} -> {vc.params.s_j:.2f} m), same mass",
    )  # fmt: skip
    return vc, truth


__all__ = [
    "DECOY_KINDS", "NOT_REPRESENTABLE", "TILT_RANGE", "COM_SHIFT_RANGE", "decoy_campaign",
    "jib_mass_moved", "jib_second_moment",
]  # fmt: skip
