"""``LQR-identified``: the LQR designed on what a commissioning campaign's diagnosis finds.

A crane on site departs from its data sheet (:mod:`crane_env.envs.field`): its
drives lag, its slewing gear twists, its rope stretches, its jib bends
vertically, its modes are damped and every stiffness is off by up to 25 %. The
nominal :class:`agents.baselines.lqr.LQRPolicy` designs on the data sheet. This
policy does what a crane maker would do at commissioning:

1. **Campaign.** Record a realistic measurement campaign on the episode's true
   crane (:attr:`agents.policy.EpisodeContext.field_crane`) with the virtual
   instrumented crane (:func:`crane_env.sysid.virtual.make_campaign`: noise, bias,
   misalignment, the logger's filter; a field campaign's plan of lift-offs,
   emergency stops and set-downs, :func:`crane_env.sysid.virtual.field_plan`),
   seeded from the crane's description, so the campaign is reproducible.
2. **Diagnosis.** :func:`crane_env.sysid.diagnosis.identify` on it, from the files'
   content alone: the stiffness factors of eq. (54), the accepted extensions with
   their fitted values (:func:`agents.baselines.commissioning.diagnosis_summary`
   keeps what the design needs).
3. **Design model** (:func:`design_model`): the data sheet with the calibrated
   stiffness factors (those of the last accepted extension's joint calibration
   where one was accepted), the accepted extensions with extra degrees of freedom
   (rope stretch, gear twist, vertical jib bending) and the fitted modal damping
   (eq. 40), at the episode's operating point with the load cell's payload. The
   true crane never enters it.
4. **LQR** on that model (:class:`agents.baselines.lqr.LQRPolicy`, unchanged): its
   modal analysis, gain schedule, observer (pendulum and observer modes) and
   nonlinear plan all run on the calibrated, extended model, so the extra
   degrees of freedom move and couple the modes it designs on (a compliant gear
   lowers the torsion the filter carries; the vertical jib bending and the rope
   stretch shift the radial modes). The reduced model keeps the pendulum and
   observer modes only: the rope bounce and the vertical jib bending have no
   coordinate of their own in the LQR's state (the rope angles hardly see them),
   and its modes are undamped; the fitted damping acts in the nonlinear plan's
   simulations (the model's damping matrix), not in the gains.
5. **Drive lag compensated** (:class:`LagCompensator`): with a fitted lag
   ``tau a' + a = u`` the LQR's command is the acceleration the drives should
   deliver; the compensator sends the command under which the lagged drives
   reach it at the end of the control period (deadbeat inverse of the exact
   first-order lag under zero-order hold), bounded by the drive limits, so the
   lag of ``tau`` becomes a delay of about half a period; the LQR's filter is
   told the mean acceleration the lagged drives deliver.

Where the diagnosis accepts nothing, this is the nominal LQR on the calibrated
data sheet. A range without field entries works as well: the campaign is then
recorded on the episode's randomised structure with the env's damping.

The campaign, the diagnosis and their cache are
:mod:`agents.baselines.commissioning`: a diagnosis takes minutes, so its summary is
stored per crane (:class:`agents.baselines.commissioning.DiagnosisCache`; folder
``cache_dir``, else ``$CRANE_ENV_IDENTIFIED_CACHE``, else
``~/.cache/crane_env/identified``), and a repeated evaluation runs no diagnosis.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from agents.baselines.commissioning import DiagnosisCache, run_diagnosis
from agents.baselines.lqr import LQRPolicy
from agents.policy import EpisodeContext, FieldCrane
from crane_env.model.extensions import DOF_EXTENSIONS, build_model, get_extension
from crane_env.model.parameters import CraneParameters
from crane_env.model.simulation import CraneModel

__all__ = [
    "DAMPING_EXTENSIONS", "IdentifiedLQRPolicy", "LagCompensator", "design_model", "drive_lag",
]  # fmt: skip

#: extensions that set the modal damping (eq. 40) of the design model
DAMPING_EXTENSIONS = ("structural_damping", "pendulum_damping")


# ------------------------------------------------------------ lag compensation
class LagCompensator:
    r"""Inverse of a first-order drive lag ``tau a' + a = u`` over zero-order-hold periods.

    With ``u_k`` held over a control period ``T`` [s] and the lag output ``a_k`` at
    its start, the lag's exact response is ``a(t) = u_k + (a_k - u_k) exp(-t / tau)``,

    .. math:: a_{k+1} = \alpha a_k + (1 - \alpha) u_k, \qquad
       \bar a_k = u_k + (a_k - u_k) \beta, \qquad
       \alpha = e^{-T/\tau}, \ \beta = \frac{\tau}{T} (1 - \alpha),

    ``bar a_k`` the mean over the period (the discretisation of
    :func:`crane_env.model.extensions.lag_filter`). :meth:`command` returns the
    deadbeat command ``u_k = (a_w - alpha a_k) / (1 - alpha)``, clipped to the drive
    limits ``+-a_max``: unclipped, the drives deliver the wanted acceleration ``a_w``
    at the end of the period, and the period's mean is ``g a_w + (1 - g) a_{k-1}``
    with ``g = (1 - beta) / (1 - alpha)`` (about 0.5): the lag of ``tau`` becomes a
    delay of about half a control period. (Matching the period's mean instead needs
    ``u_k = (a_w - beta a_k) / (1 - beta)``, whose lag state rings at ``-0.92`` per
    period for ``tau = 0.4`` s: commands alternating for seconds.) The lag state is
    propagated with the command sent, so after a clipped period the next one starts
    from the true lag output; :attr:`mean` is the mean the drives deliver, for the
    LQR's filter.

    Parameters
    ----------
    tau
        Time constant [s] (0: no lag, the command is the wanted acceleration).
    T
        Control period [s].
    a_max
        (3,) drive acceleration limits [rad/s^2, m/s^2, m/s^2].
    """

    def __init__(self, tau: float, T: float, a_max: np.ndarray) -> None:
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"tau must be a finite time constant >= 0 s, got {tau!r}")
        self.tau = float(tau)
        self.T = float(T)
        self.a_max = np.asarray(a_max, dtype=float)
        if self.tau > 0.0:
            self.alpha = math.exp(-self.T / self.tau)
            self.beta = self.tau / self.T * (1.0 - self.alpha)
        else:
            self.alpha = self.beta = 0.0
        self.reset()

    def reset(self, a0: np.ndarray | None = None) -> None:
        """Set the lag output [rad/s^2, m/s^2, m/s^2] (zero: drives at rest)."""
        self.a = np.zeros(3) if a0 is None else np.asarray(a0, dtype=float).copy()
        self.mean = self.a.copy()

    def command(self, wanted: np.ndarray) -> np.ndarray:
        """The command [rad/s^2, m/s^2, m/s^2] over the next period that brings the lag
        output to ``wanted`` at its end; updates the lag state and :attr:`mean`."""
        w = np.asarray(wanted, dtype=float)
        u = w if self.tau <= 0.0 else (w - self.alpha * self.a) / (1.0 - self.alpha)
        u = np.clip(u, -self.a_max, self.a_max)
        self.mean = u + (self.a - u) * self.beta
        self.a = self.alpha * self.a + (1.0 - self.alpha) * u
        return u


# ---------------------------------------------------------------- design model
def design_model(context: EpisodeContext, diagnosis: dict) -> CraneModel:
    """The calibrated, extended design model of a diagnosis (module docstring, step 3).

    Parameters
    ----------
    context
        The episode: its data-sheet design model gives the parameters and the
        operating point (the load cell's payload, hook, sling); the true crane
        (``context.field_crane``) is not used.
    diagnosis
        :func:`agents.baselines.commissioning.diagnosis_summary` (``stiffness_factors``,
        ``effects``).

    Returns
    -------
    CraneModel
        The data sheet scaled by the calibrated factors, with the accepted extensions
        that add degrees of freedom and the accepted damping extensions (eq. 40, set
        at the episode's start), without the drive lag (compensated on the command,
        :class:`LagCompensator`). A plain :class:`CraneModel` where no such extension
        was accepted.
    """
    sheet = context.model.params
    factors = {k: float(v) for k, v in diagnosis.get("stiffness_factors", {}).items()}
    params = sheet.scaled(**factors) if factors else sheet
    effects = {n: dict(p) for n, p in diagnosis.get("effects", {}).items()
               if n in DOF_EXTENSIONS or n in DAMPING_EXTENSIONS}  # fmt: skip
    for n in effects:
        get_extension(n).require()
    model = build_model(params, context.model.op, effects, context.model.dt)
    if any(n in DAMPING_EXTENSIONS for n in effects):
        start = np.asarray(context.start, float)
        model.set_damping_position(float(start[1]), float(start[2]))
    return model


def drive_lag(diagnosis: dict) -> float:
    """The diagnosed drive lag's time constant [s] (0 where none was accepted)."""
    return float(diagnosis.get("effects", {}).get("drive_lag", {}).get("tau", 0.0))


# ---------------------------------------------------------------------- policy
class IdentifiedLQRPolicy:
    """The LQR on the diagnosed, calibrated and extended model, drive lag compensated.

    Parameters
    ----------
    cache_dir
        Folder of the diagnosis cache
        (:class:`agents.baselines.commissioning.DiagnosisCache`; None: the default).
    n_experiments, duration
        The commissioning campaign: experiments of the field plan and record length
        [s] (10 of 20 s; a diagnosis of it takes about 2 minutes on a free core, most of
        it in the joint fits of the frequency extensions).
    workers
        Processes of the diagnosis.
    compensate_lag
        Compensate a diagnosed drive lag (:class:`LagCompensator`).
    name
        Policy name.
    **lqr_options
        Passed to :class:`agents.baselines.lqr.LQRPolicy`.

    Attributes
    ----------
    diagnoses
        Number of diagnoses this policy has run (cache misses); a cached crane adds none.
    diagnosis
        The episode's :func:`agents.baselines.commissioning.diagnosis_summary` after
        :meth:`reset`.
    lqr
        The episode's LQR (designed on :func:`design_model`).
    """

    def __init__(self, cache_dir: str | os.PathLike | None = None, n_experiments: int = 10,
                 duration: float = 20.0, workers: int = 1, compensate_lag: bool = True,
                 name: str = "LQR-identified", **lqr_options) -> None:  # fmt: skip
        self.name = name
        self.cache = DiagnosisCache(cache_dir)
        self.n_experiments = int(n_experiments)
        self.duration = float(duration)
        self.workers = int(workers)
        self.compensate_lag = bool(compensate_lag)
        self.lqr_options = dict(lqr_options)
        self.diagnoses = 0
        self.diagnosis: dict | None = None
        self.lqr: LQRPolicy | None = None
        self.lag: LagCompensator | None = None

    @property
    def settings(self) -> dict:
        """The campaign's settings (part of the cache key)."""
        return {"n_experiments": self.n_experiments, "duration": self.duration,
                "plan": "field_plan", "realistic": True}  # fmt: skip

    def diagnose(self, crane: FieldCrane, params: CraneParameters) -> dict:
        """The crane's diagnosis summary: from the cache, else recorded and diagnosed
        (a campaign in a temporary folder, seeded from the crane's key) and stored."""
        key = self.cache.key(crane, self.settings)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        seed = int(key[:8], 16)
        with tempfile.TemporaryDirectory(prefix="crane_identified_") as tmp:
            out = run_diagnosis(crane, params, seed, Path(tmp) / "campaign",
                                self.n_experiments, self.duration, self.workers)  # fmt: skip
        self.diagnoses += 1
        self.cache.put(key, crane, self.settings, out)
        return out

    def reset(self, context: EpisodeContext) -> None:
        """Diagnose the episode's crane (or read the cache), design the LQR on the result."""
        crane = context.field_crane
        if crane is None:
            raise ValueError(
                f"{self.name} needs the episode's crane to record its campaign on "
                "(EpisodeContext.field_crane, filled by agents.policy.context_from_episode)"
            )
        self.diagnosis = self.diagnose(crane, context.model.params)
        model = design_model(context, self.diagnosis)
        self.lqr = LQRPolicy(name=self.name, **self.lqr_options)
        self.lqr.reset(dataclasses.replace(context, model=model))
        tau = drive_lag(self.diagnosis) if self.compensate_lag else 0.0
        self.lag = LagCompensator(tau, context.control_period, context.a_max)

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """The LQR's command through the lag compensation, normalised to [-1, 1]^3."""
        if self.lqr is None or self.lag is None:
            raise RuntimeError(f"{self.name}: call reset(context) before act()")
        wanted = np.asarray(self.lqr.act(obs, info), float) * self.lag.a_max
        u = self.lag.command(wanted)
        if self.lag.tau > 0.0:  # the filter predicts with what the lagged drives deliver
            self.lqr.applied(self.lag.mean / self.lag.a_max)
        return np.clip(u / self.lag.a_max, -1.0, 1.0).astype(np.float32)
