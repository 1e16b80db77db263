"""Diagnosis of a measurement campaign: what the model gets wrong, the cause, the gain.

``crane-env identify CAMPAIGN_DIR --json report.json --report report.md --plots DIR``
(:func:`identify`, :mod:`crane_env.cli.identify`; ``--ray ADDRESS`` fans the
per-experiment work and the extension fits out as Ray tasks, same report):

1. **Estimates.** Every experiment's free-vibration window
   (:func:`crane_env.sysid.estimators.free_window`) gives natural frequencies and
   damping ratios per direction with standard errors
   (:func:`crane_env.sysid.estimators.experiment_modes`, IMU channels of the
   direction plus the rope angle sensor where logged).
2. **Split.** Experiments sorted by id, alternately into a *calibration* and a
   *held-out* split (deterministic).
3. **Base model.** Stiffness factors calibrated by eq. (54)
   (:func:`crane_env.sysid.calibration.calibrate`, robust loss) on the structural
   frequencies of the calibration split (estimates assigned to all the model's
   modes, :func:`crane_env.sysid.calibration.structural_matches`, so a pendulum's
   estimate is not fitted as a structural mode); then, on every experiment,
   per mode and direction: frequency error against payload, trolley position
   and rope length, damping error, and **time-domain replay** error (each
   experiment simulated from its
   known initial state with its own drive motion -- the ``*_cmd`` columns
   where logged, else the accelerations of the drive encoders -- and compared
   with the measured IMU, rope-angle and drive signals: normalised RMS error
   per channel group, bias removed). ``free_decay`` records are not replayed
   (their initial disturbance is unknown).
4. **Extensions.** Each available extension of :mod:`crane_env.model.extensions`
   is fitted (base stiffnesses held) on the calibration split -- modal
   damping extensions to the identified damping ratios, ``drive_lag`` to the
   replay of the experiments with drive commands -- and scored on the
   held-out split (extensions with new degrees of freedom: see "Frequency
   extensions" below). Greedy forward selection: the candidate with the lowest
   held-out error is accepted if it lowers the held-out chi-square by more
   than the ``SIGNIFICANCE`` quantile of chi-square(k) *and* improves the BIC
   on the calibration split; then the others are tried on top of it. A
   candidate that does not improve the calibration BIC is not scored on the
   held-out split (it cannot be accepted).

Frequency extensions (``affects == "frequencies"``: rope_elasticity,
slewing_compliance, jib_radial_bending) add modes and move modes beyond the
base model's gate, so the base model's matched terms alone cannot see them.
Their frequency terms run over a common *universe* of estimates: the base
model's scored terms plus every estimate that the compared models match
within ``MATCH_GATE`` (modes of the model with the effects at the window
position); an estimate a model does not match counts as an ``OUTLIER`` miss
for that model. Fit: scan of the main parameter (log grid over its bounds,
universe over all grid points), at the diagnosis' stiffnesses and at the data
sheet's; from each of the lowest local minima, the eq. (54) stiffness factors
and the main parameter in one least squares
(:func:`crane_env.sysid.fitting.joint_fit`): the base calibration may have
absorbed part of the effect (a slewing-gear spring in series with the tower's
torsion lowers the torsion frequency as a smaller ``c_tz`` does), and only the
joint fit separates the two, by the modes that only the mechanism has (the
gear's own mode) and by how the frequencies move over the operating points.
The start with the largest calibration gain wins; its joint stiffnesses become
the diagnosis' parameters if the extension is accepted. Whether the mechanism
or the stiffness factor explains the data is decided on the held-out split
(the mechanism with its joint stiffnesses against the base calibration), and
the report shows the trade-off: the factors re-calibrated at multiples of the
fitted value, with the calibration chi-square of each
(:func:`crane_env.sysid.fitting.tradeoff_profile`), and the correlations of
the main parameter with the factors. Held parameters (``fit=False``, data
sheet) are not fitted.

Held-out error. Every comparison is a normalised residual ``r``:

* frequency: ``(f_meas - f_model) / sqrt(s_f^2 + (FREQ_FLOOR f_model)^2)``
  (estimator standard error plus a 0.3 % model-error floor);
* damping: ``(zeta_meas - zeta_model) / sqrt(s_z^2 + DAMPING_FLOOR_ABS^2 +
  (DAMPING_FLOOR_REL zeta_model)^2)``;
* replay, per experiment and channel group: ``z = rms(residual) /
  sqrt(noise^2 + (floor rms(signal))^2)`` (noise per channel from a
  Savitzky-Golay residual; ``floor`` is ``REPLAY_FLOOR`` for the drive encoders
  and, for the oscillatory IMU and rope-angle channels, the phase error that
  the 0.3 % frequency floor accumulates over the record,
  :func:`crane_env.sysid.estimation.phase_floor`).

``chi2 = sum min(|r|, OUTLIER)^2`` over ``N`` terms (a single bad estimate,
e.g. a mode the estimator mistakes in one record, counts as a 5-sigma miss and
no more); the reported error is ``sqrt(chi2 / N)``
(about 1 when the model explains the data within its uncertainty). Verdict, with
``Q`` the ``SIGNIFICANCE`` quantile of chi-square(N): ``none`` if no extension
is accepted and ``chi2 <= UNEXPLAINED_FACTOR Q`` (a note flags ``chi2 > Q``
as marginal); ``explained`` if extensions were accepted and the final
``chi2 <= UNEXPLAINED_FACTOR Q`` with ``N`` the final model's terms (a model with
new degrees of freedom is scored over the estimates it matches as well); else
``unexplained`` (the residual stays
well above the uncertainty). An ``unexplained`` campaign names no cause: the
extensions accepted on the way lowered the misfit without explaining it, and
the report lists them apart (``partial``), as a crane whose physics the library
lacks would otherwise get its closest extension named. The level check of every
IMU (:mod:`crane_env.sysid.level`: its static reading against the model's gravity
projection) must pass as well; a sensor that fails it makes the campaign
``unexplained`` with a note naming it.

Nonlinearity and estimator bias: every replayable experiment's base-model
replay (noise-free) is analysed with the same estimator and window; per mode,
the difference between what the estimator recovers and the linear model adds
to that term's uncertainty, and modes it cannot recover are not scored (large
sway after an emergency stop shifts frequencies by percents). A free decay (not
replayed) gets the same from the linear model's free response with the
record's modal amplitudes (a least-squares fit of the model's natural
frequencies to the record): two close modes, e.g. the tower's torsion next to
a double pendulum at a light payload, bias each other's estimates. The same
correction, on the nominal model, weights the eq. (54) calibrations.

Modal damping matrices are evaluated at the record's initial position of
rest (as the simulator does) and projected onto the modes at the window
position (:func:`crane_env.model.extensions.projected_damping_ratios`); modes are
linear-model modes at the window position (:func:`crane_env.sysid.estimators.window_position`).

Where the steps are: :mod:`~crane_env.sysid.estimation` (estimates, noise floors,
modal terms, bias), :mod:`~crane_env.sysid.replay` (replay), :mod:`~crane_env.sysid.fitting`
(eq. (54) calibrations, extension fits), :mod:`~crane_env.sysid.selection` (held-out
scoring, selection, verdict), :mod:`~crane_env.sysid.report` (Markdown note, figures,
:func:`~crane_env.sysid.report.write_outputs`); floors, gates and the residual terms in
:mod:`~crane_env.sysid.terms`, the run's data and caches in :mod:`~crane_env.sysid.state`.
This module runs them in order (:class:`Diagnosis`, :func:`identify`).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

from crane_env.model.extensions import REGISTRY, available_extensions, get_extension
from crane_env.sysid import estimation, fitting, selection
from crane_env.sysid.campaign import Campaign, CampaignError, read_campaign
from crane_env.sysid.level import level_check, level_notes
from crane_env.sysid.state import DiagnosisState
from crane_env.sysid.terms import (
    DAMPING_FLOOR_ABS,
    DAMPING_FLOOR_REL,
    FREQ_FLOOR,
    MATCH_GATE,
    MIN_SNR,
    REPLAY_FLOOR,
    SIGNIFICANCE,
    ModalTerm,
    ReplayResult,
    chi2,
    json_ready,
    outliers,
    split_ids,
)
from crane_env.util.threads import blas_threads


class IdentificationError(ValueError):
    """The campaign cannot be diagnosed (too few usable experiments or modes)."""


# ========================================================== diagnosis
class Diagnosis(DiagnosisState):
    """One diagnosis run (see :func:`identify`): its state and its steps, in order.

    :meth:`estimate`, :meth:`calibrate`, :meth:`build_terms`, :meth:`select`;
    the state, the caches and the model evaluations are those of
    :class:`~crane_env.sysid.state.DiagnosisState`.
    """

    def __init__(self, campaign: Campaign, extensions: Sequence[str] | None = None,
                 min_snr: float = MIN_SNR) -> None:  # fmt: skip
        nominal = campaign.load_parameters()
        names = list(extensions) if extensions is not None else available_extensions()
        for n in names:
            get_extension(n).require()
        if len(campaign.experiments) < 2:
            raise IdentificationError(
                f"{campaign.path or 'campaign'}: {len(campaign.experiments)} experiment(s); the "
                "diagnosis needs at least 2 (a calibration and a held-out split)"
            )
        super().__init__(campaign, nominal, names, min_snr)

    def estimate(self) -> None:
        """Identified modes, noise and replay floors of every experiment (once)."""
        ids = list(self.exps)
        for eid, out in zip(ids, self.map(estimation.estimate_task, ids, "estimate"),
                            strict=True):  # fmt: skip
            ed = self.exps[eid]
            ed.has_cmd, ed.replayable = out["has_cmd"], out["replayable"]
            ed.notes.extend(out["notes"])
            ed.noise.update(out["noise"])
            ed.floor.update(out["floor"])
            self.estimates[eid] = out["estimates"]

    def calibrate(self) -> None:
        """Eq. (54) on the calibration split's structural frequencies."""
        fitting.calibrate_base(self)

    def build_terms(self) -> None:
        """Modal terms of every experiment against the calibrated base model."""
        self.scored_cache.clear()
        ids = list(self.exps)
        for eid, (terms, rep) in zip(ids, self.map(estimation.terms_task, ids, "build_terms"),
                                     strict=True):  # fmt: skip
            self.exps[eid].terms = terms
            if rep is not None:
                self.replay_cache[self.replay_key(eid, {})] = rep[0]

    def select(self) -> tuple[list[dict], dict, list[dict]]:
        """Greedy forward selection; returns findings, final effects and all candidates."""
        return selection.select(self)

    def base_summary(self) -> dict:
        """Errors of the calibrated base model on every experiment."""
        return selection.base_summary(self)


# ============================================================== public API
@dataclass
class IdentifyResult:
    """What :func:`identify` found: ``report`` is the report.json content."""

    report: dict
    diagnosis: Diagnosis
    effects: dict
    seconds: float


def identify(campaign: str | os.PathLike | Campaign, extensions: Sequence[str] | None = None,
             min_snr: float = MIN_SNR, threads: int | None = 1, ray_address: str | None = None,
             max_retries: int = 2, quiet: bool = True, workers: int = 1
             ) -> IdentifyResult:  # fmt: skip
    """Diagnose a campaign (module docstring): verdict, findings, base model errors.

    Parameters
    ----------
    campaign
        Campaign directory (read and validated by :func:`crane_env.sysid.campaign.read_campaign`)
        or a :class:`Campaign`.
    extensions
        Extensions to try (default: every available one).
    min_snr
        Smallest amplitude / standard error of a used modal estimate.
    threads
        BLAS threads during the diagnosis (:func:`crane_env.util.threads.blas_threads`;
        None: unchanged).
    ray_address
        Fan the per-experiment work (modal estimates, modal terms, replays) and the
        extension fits out as Ray tasks: ``"local"`` (a local instance), ``"auto"``
        or ``"ray://host:10001"`` (:func:`crane_env.util.raytools.connect`). The report is the
        serial one.
    max_retries
        Retries of a failed Ray task; one that still fails raises
        :class:`crane_env.util.raytools.RayTaskFailed` (nothing is dropped).
    workers
        Processes for the per-experiment work and the extension fits (forked copies
        of the diagnosis, :mod:`crane_env.util.forkmap`; POSIX). The report is the
        serial one. 1: all in this process.
    quiet
        No progress bars (False: one per step on standard error when it is a
        terminal; ``crane-env identify`` draws them unless ``--quiet``).

    Returns
    -------
    IdentifyResult

    Raises
    ------
    FileNotFoundError
        No ``campaign.toml``.
    crane_env.sysid.campaign.CampaignError
        Malformed campaign (file, experiment id and row named).
    IdentificationError
        Fewer than two experiments, or no mode scored in the held-out split.
    NotImplementedError
        A requested extension is not available yet.
    """
    for n in extensions or ():
        get_extension(n).require()  # before reading anything
    fan_out = None
    if ray_address is not None:
        from crane_env.util.raytools import connect

        connect(ray_address)
        fan_out = {"max_retries": int(max_retries)}
    with blas_threads(threads):
        return _identify(campaign, extensions, min_snr, threads, fan_out, quiet, workers)


def _identify(campaign, extensions, min_snr, threads=1, fan_out=None,
              quiet=True, workers=1) -> IdentifyResult:  # fmt: skip
    from scipy.stats import chi2 as chi2_dist

    t0 = time.perf_counter()
    camp = campaign if isinstance(campaign, Campaign) else read_campaign(campaign)
    dg = Diagnosis(camp, extensions, min_snr)
    dg.threads = threads
    dg.ray_tasks = fan_out
    dg.workers = max(1, int(workers))
    dg.quiet = quiet
    dg.estimate()
    dg.calibrate()
    dg.build_terms()
    # a static reading no extension changes: checked on the base replays (cached by now)
    level = level_check(dg, {})
    held = dg.split["held_out"]
    base_terms = dg.terms(held, {})
    c0, n0 = chi2(base_terms)
    if n0 == 0:
        raise IdentificationError(
            f"{camp.path or 'campaign'}: nothing to score in the held-out split {held} (no mode "
            "identified within the gate and no replayable experiment)"
        )
    findings, effects, candidates = dg.select()
    c1, n1 = chi2(dg.terms(held, effects))
    verdict, limit = selection.verdict(dg, findings, c0, n0, c1, n1)
    out_findings = [selection.finding_entry(dg, f) for f in findings]
    if not all(c["passed"] for c in level.values()):
        verdict = "unexplained"  # a sensor's static reading no model effect explains
        dg.notes.extend(level_notes(level))
    partial: list[dict] = []
    if verdict == "unexplained" and out_findings:
        # the extended model still misses the data: what was accepted lowered the misfit
        # but is not named as the cause (a crane with physics outside the library would
        # otherwise get its closest extension named with confidence)
        partial, out_findings = out_findings, []
    base = dg.base_summary()
    e0 = math.sqrt(c0 / n0)
    e1 = math.sqrt(c1 / max(n1, 1))
    base.update({
        "held_out": {"error": e0, "chi2": c0, "n_terms": n0, "chi2_limit": limit,
                     "final_error": e1, "final_chi2": c1, "final_n_terms": n1,
                     "final_chi2_limit": float(chi2_dist.ppf(SIGNIFICANCE, max(n1, 1))),
                     "outliers": outliers(dg.terms(held, effects)),
                     "terms": {k: len(v) for k, v in base_terms.items()}},
        "level_check": level,
        "split": dg.split,
        "candidates": candidates,
        "unavailable_extensions": {n: "not yet available: needs extra degrees of freedom in the "
                                   "derivation"
                                   for n, e in REGISTRY.items() if not e.available},
        "floors": {"frequency_relative": FREQ_FLOOR, "damping_absolute": DAMPING_FLOOR_ABS,
                   "damping_relative": DAMPING_FLOOR_REL, "replay_relative": REPLAY_FLOOR,
                   "match_gate": MATCH_GATE, "significance": SIGNIFICANCE},
        "notes": dg.notes + [f"{eid}: {n}" for eid, ed in dg.exps.items() for n in ed.notes],
        "campaign": camp.path, "n_experiments": len(camp.experiments),
    })  # fmt: skip
    report = json_ready({"verdict": verdict, "findings": out_findings, "partial": partial,
                         "base": base})
    json.dumps(report, allow_nan=False)  # guard: no NaN anywhere
    return IdentifyResult(report, dg, effects, time.perf_counter() - t0)


# ============================================================ acceptance
def diagnosis_failures(report: dict, effects: dict, rel_tol: float = 0.2) -> list[str]:
    """Why a diagnosis fails the acceptance test (empty list: it passes).

    ``effects`` are the hidden ones (``{name: {parameter: true value}}``, e.g. from
    :func:`crane_env.sysid.virtual.hidden_effect_campaign`). With none hidden the verdict
    must be ``none``; otherwise ``explained``, naming exactly the hidden effects, each
    given parameter within ``rel_tol`` of its true value and inside its own 95 %
    interval, and each with a positive held-out gain.
    """
    found = {f["effect"]: f for f in report["findings"]}
    if not effects:
        return [] if report["verdict"] == "none" and not found else [
            f"verdict {report['verdict']} naming {sorted(found)} (want none)"]  # fmt: skip
    out = []
    if report["verdict"] != "explained":
        out.append(f"verdict {report['verdict']} (want explained)")
    if set(found) != set(effects):
        out.append(f"named {sorted(found)} (want {sorted(effects)})")
    for name, vals in effects.items():
        f = found.get(name)
        if f is None:
            continue
        for p, true in vals.items():
            est = f["parameters"][p]["value"]
            lo, hi = f["parameters"][p]["ci95"]
            if not abs(est - true) <= rel_tol * abs(true):
                out.append(f"{name}: {p} = {est:.4g}, true {true:.4g} "
                           f"({est / true:.2f} x)")  # fmt: skip
            if not lo <= est <= hi:
                out.append(f"{name}: {p} = {est:.4g} outside its interval [{lo:.4g}, {hi:.4g}]")
        h = f["held_out"]
        if not (h["relative_gain"] > 0 and h["after"] < h["before"]):
            out.append(f"{name}: held-out gain {h['relative_gain']:.3g}")
        if not f["evidence"]:
            out.append(f"{name}: no evidence text")
    return out


__all__ = [
    "identify", "IdentifyResult", "IdentificationError", "Diagnosis", "ModalTerm",
    "ReplayResult", "split_ids", "diagnosis_failures", "FREQ_FLOOR", "REPLAY_FLOOR",
    "MATCH_GATE", "SIGNIFICANCE", "CampaignError",
]  # fmt: skip
