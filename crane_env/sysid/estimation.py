"""The diagnosis' estimates: modes per experiment, noise floors, modal terms, bias.

* :func:`estimate_experiment`: natural frequencies and damping ratios of one
  experiment per direction (:func:`crane_env.sysid.estimators.experiment_modes`),
  the noise of every replayed channel and its replay floor.
* :func:`experiment_terms`: the estimates matched to the calibrated base model's
  modes (:class:`~crane_env.sysid.terms.ModalTerm`), with the uncertainty that the
  base model's own response shows (:func:`bias_correct`).
* :func:`calibration_measurements`: the calibration split's structural
  frequencies for eq. (54), weighted by the same bias seen on the nominal model.
"""

from __future__ import annotations

import math

import numpy as np

from crane_env.model.extensions import modal_damping_basis, projected_damping_ratios
from crane_env.model.parameters import CraneParameters
from crane_env.model.simulation import CraneModel
from crane_env.sysid.schema import CMD_COLUMNS, Experiment
from crane_env.sysid.state import DiagnosisState
from crane_env.sysid.terms import (
    DIAG_GATE,
    FREQ_FLOOR,
    MATCH_GATE,
    NOMINAL_TOKEN,
    REPLAY_FLOOR,
    REPLAY_GROUPS,
    ExperimentState,
    ModalTerm,
    direction_channels,
)
from crane_env.util.threads import blas_threads


# ========================================================= noise floors
def noise_std(y: np.ndarray) -> float:
    """White-noise standard deviation from a Savitzky-Golay (11, 5) residual."""
    from scipy.signal import savgol_coeffs, savgol_filter

    if len(y) < 15:
        return 0.0
    h0 = savgol_coeffs(11, 5)[5]
    r = y - savgol_filter(y, 11, 5)
    return float(np.std(r[5:-5]) / math.sqrt(1.0 - h0))


def phase_floor(t: np.ndarray, y: np.ndarray, dt: float) -> float:
    """Relative replay floor of an oscillatory channel implied by the frequency floor.

    A relative frequency error ``FREQ_FLOOR`` at the channel's RMS frequency
    ``f_c = rms(y') / (2 pi rms(y))`` accumulates a phase error whose RMS over a
    record of length ``T`` is ``2 pi f_c FREQ_FLOOR T / sqrt(3)``; the floor is
    that (at least ``REPLAY_FLOOR``, at most 1).
    """
    from scipy.signal import savgol_filter

    yc = y - y.mean()
    s = float(np.sqrt(np.mean(yc**2)))
    if len(y) < 15 or s == 0.0:
        return REPLAY_FLOOR
    d = savgol_filter(y, 11, 5, deriv=1, delta=dt)
    fc = float(np.sqrt(np.mean(d**2))) / (2.0 * np.pi * s)
    T = float(t[-1] - t[0])
    return float(np.clip(2.0 * np.pi * fc * FREQ_FLOOR * T / math.sqrt(3.0), REPLAY_FLOOR, 1.0))


# ============================================================ estimates
def estimate_experiment(e: Experiment, min_snr: float) -> dict:
    """Modal estimates, noise and replay floors of one experiment.

    Returns ``{"has_cmd", "replayable", "notes", "noise", "floor", "estimates"}``
    (``estimates``: direction -> list of
    :class:`~crane_env.sysid.spectral.ModeEstimate`).
    """
    from crane_env.sysid.estimators import experiment_modes

    res: dict = {"has_cmd": all(e.has(c) for c in CMD_COLUMNS),
                 "replayable": e.excitation != "free_decay", "notes": [], "noise": {},
                 "floor": {}}  # fmt: skip
    if not res["replayable"]:
        res["notes"].append("free_decay: not replayed (initial disturbance unknown)")
    out = {}
    for d in ("radial", "slewing"):
        chans = direction_channels(e, d)
        try:
            out[d] = experiment_modes(e, d, channels=chans, min_snr=min_snr)
        except ValueError as exc:
            res["notes"].append(f"{d}: no modal estimates ({exc})")
            out[d] = []
    res["estimates"] = out
    for g, cols in REPLAY_GROUPS.items():
        for c in cols:
            if e.has(c):
                res["noise"][c] = noise_std(e.column(c))
                floor = phase_floor(e.t, e.column(c), e.nominal_dt)
                res["floor"][c] = REPLAY_FLOOR if g == "drives" else floor
    return res


def modal_at_window(params: CraneParameters, e: Experiment, dof: dict | None = None):
    """Modes of the model of ``params`` (with the DOF extensions ``dof``) at the record's
    window position."""
    from crane_env.modal.analysis import modal_analysis
    from crane_env.model.extensions import build_model
    from crane_env.sysid.estimators import window_position

    x_tr, l = window_position(e)
    op = e.modal_operating_point()
    model = build_model(params, op, dof) if dof else CraneModel(params, op)
    return modal_analysis(model, x_tr, l, check=False)


def modal_response(e: Experiment, res, win: slice) -> dict[str, np.ndarray]:
    """Free response of the linear model ``res`` with the amplitudes of record ``e``.

    Every IMU and rope-angle channel of the window is fitted (linear least squares)
    by a constant plus a cosine and a sine at each of the model's natural
    frequencies (undamped, as the base model); the fitted sum is the model's own
    free decay with the record's modal amplitudes and phases. Estimating it shows
    what the estimator makes of the model's modes over this window (two close modes,
    e.g. the tower's torsion next to a double pendulum, bias each other's frequency
    and damping estimates).
    """
    t = e.t[win] - e.t[win][0]
    w = 2.0 * np.pi * np.asarray(res.frequency_hz, dtype=float)
    B = np.column_stack([np.ones_like(t), np.cos(np.outer(t, w)), np.sin(np.outer(t, w))])
    out = {}
    for g, chans in REPLAY_GROUPS.items():
        if g == "drives":
            continue
        for c in chans:
            if e.has(c):
                y = e.column(c)
                coef, *_ = np.linalg.lstsq(B, y[win], rcond=None)
                sim = y.copy()
                sim[win] = B @ coef
                out[c] = sim
    return out


def apparent_modes(dg: DiagnosisState, eid: str, res) -> dict[str, dict[int, object]]:
    """Per direction, linear mode -> estimate from the model's own response (current params).

    The model's response (noise-free) goes through the same estimator and window as
    the measurement: the replay, or for a record that is not replayed (free decay,
    initial disturbance unknown) the linear model's free response with the record's
    modal amplitudes (:func:`modal_response`). A direction the estimator finds
    nothing in is left out; an empty dict means no response.
    """
    from crane_env.sysid.estimators import experiment_modes, free_window, match_modes

    e = dg.exps[eid].exp
    win = free_window(e)
    if dg.exps[eid].replayable:
        rep = dg.replay(eid, {})
        if rep is None or not rep.signals:
            return {}
        signals = rep.signals
    else:
        signals = modal_response(e, res, win)
    cols = {c: e.column(c) for c in e.columns}
    cols.update({c: v for c, v in signals.items() if c in cols})
    sim = e.with_data(cols)
    out = {}
    for d in ("radial", "slewing"):
        chans = direction_channels(e, d)
        try:
            est = experiment_modes(sim, d, channels=chans, min_snr=dg.min_snr, window=win)
        except ValueError:
            continue
        out[d] = {m.mode: m.estimate for m in match_modes(est, res, d, rel_tol=DIAG_GATE)}
    return out


def bias_correct(dg: DiagnosisState, ed: ExperimentState, res) -> None:
    """Uncertainty of the linear modal prediction, seen on the base model's own replay.

    Per linear mode the difference between the apparent frequency / damping of
    the model's own replay (:func:`apparent_modes`) and the linear one
    (amplitude-dependent frequencies after large sway, forced components,
    estimator bias) is added to that term's uncertainty. A mode the estimator
    cannot recover from the model's own response is dropped from the score.
    """
    app_d = apparent_modes(dg, ed.exp.id, res)
    for t in ed.terms:
        if t.direction not in app_d:
            continue
        app = app_d[t.direction]
        if t.mode in app:
            t.f_extra = abs(app[t.mode].frequency - t.f_model)
            t.z_extra = abs(app[t.mode].damping)
        else:
            t.scored = False


def experiment_terms(dg: DiagnosisState, eid: str) -> list[ModalTerm]:
    """Modal terms of one experiment (with the bias correction of its own replay)."""
    from crane_env.sysid.estimators import match_modes, window_position

    ed = dg.exps[eid]
    e = ed.exp
    res = modal_at_window(dg.params, e)
    xw, lw = window_position(e)
    model = CraneModel(dg.params, e.modal_operating_point())
    x0, l0 = float(e.column("x_tr")[0]), float(e.column("l")[0])
    basis = modal_damping_basis(model, x0, l0)
    sens = {k: projected_damping_ratios(res, D) for k, D in basis.items()}
    ed.terms = []
    for d, est in dg.estimates[eid].items():
        for mt in match_modes(est, res, d, rel_tol=DIAG_GATE):
            s = mt.estimate
            ed.terms.append(ModalTerm(
                eid, d, mt.kind, s.frequency, s.frequency_std, s.damping, s.damping_std,
                mt.model_frequency, {k: float(v[mt.mode]) for k, v in sens.items()},
                e.modal_operating_point().payload_mass, xw, lw,
                abs(mt.relative_error) <= MATCH_GATE, mt.mode,
            ))  # fmt: skip
    bias_correct(dg, ed, res)
    return ed.terms


# ====================================================== eq. (54) inputs
def calibration_extras(dg: DiagnosisState) -> dict[tuple[str, str, int], float | None]:
    """``(id, direction, estimate index) -> extra frequency uncertainty [Hz]`` for eq. (54).

    The bias correction of :func:`bias_correct`, on the nominal model, for the
    calibration split: the calibration must not fit an estimate that even the model's
    own replay does not reproduce (after an emergency stop with a light payload the
    jib's radial frequency can appear 10 % off its linear value). ``None``: the mode
    is not recovered from the replay (left out of the calibration).
    """
    from crane_env.sysid.estimators import match_modes

    out: dict[tuple[str, str, int], float | None] = {}
    ids = dg.split["calibration"]
    with dg.using(dg.nominal, NOMINAL_TOKEN):
        dg.prefetch_replays([(eid, {}) for eid in ids])
        for eid in ids:
            res = modal_at_window(dg.nominal, dg.exps[eid].exp)
            app_d = apparent_modes(dg, eid, res)
            for d, est in dg.estimates[eid].items():
                if d not in app_d:
                    continue
                for mt in match_modes(est, res, d, rel_tol=DIAG_GATE):
                    i = next(j for j, m in enumerate(est) if m is mt.estimate)
                    a = app_d[d].get(mt.mode)
                    out[(eid, d, i)] = (None if a is None
                                        else abs(a.frequency - mt.model_frequency))  # fmt: skip
    return out


def calibration_measurements(dg: DiagnosisState, modes: dict, rel_tol: float = 0.25) -> list:
    """Structural frequencies of the calibration split for eq. (54).

    ``modes``: experiment id -> modal result of the model the estimates are
    matched to (:func:`crane_env.sysid.calibration.structural_matches`, gate ``rel_tol``).
    Each standard error includes the bias seen on the nominal model's own response;
    estimates that response does not reproduce are left out
    (:func:`calibration_extras`). No model-error floor: weighting every mode alike
    (0.3 %) lets the slewing-gear and torsion stiffnesses trade off in the joint
    calibration (seed survey, ``benchmarks/identify_seeds.py``).
    """
    from crane_env.sysid.calibration import FrequencyMeasurement, structural_matches
    from crane_env.sysid.estimators import window_position

    if dg.cal_extras is None:
        dg.cal_extras = calibration_extras(dg)
    meas = []
    for eid, res in modes.items():
        e = dg.exps[eid].exp
        op = e.modal_operating_point()
        x_tr, l = window_position(e)
        for d, est in dg.estimates[eid].items():
            for mt in structural_matches(est, res, d, rel_tol=rel_tol):
                s = mt.estimate
                i = next(j for j, m in enumerate(est) if m is s)
                extra = dg.cal_extras.get((eid, d, i), 0.0)
                if extra is None:
                    continue
                meas.append(FrequencyMeasurement(
                    op.payload_mass, op.hook_mass, op.sling_length, l, x_tr, d,
                    s.frequency, math.hypot(s.frequency_std, extra), mt.kind,
                    eid))  # fmt: skip
    return meas


# ======================================================= fan-out tasks
# Module-level functions of (diagnosis copy, item): what one Ray task computes.
def estimate_task(dg: DiagnosisState, eid: str) -> dict:
    """One Ray task of the estimates: :func:`estimate_experiment` of ``eid``."""
    with blas_threads(dg.threads):
        return estimate_experiment(dg.exps[eid].exp, dg.min_snr)


def terms_task(dg: DiagnosisState, eid: str) -> tuple[list[ModalTerm], tuple | None]:
    """One Ray task of the modal terms: the terms of ``eid`` and its base replay, if made."""
    with blas_threads(dg.threads):
        terms = experiment_terms(dg, eid)
    key = dg.replay_key(eid, {})
    return terms, ((dg.replay_cache[key],) if key in dg.replay_cache else None)


__all__ = [
    "noise_std", "phase_floor", "estimate_experiment", "modal_at_window", "modal_response",
    "apparent_modes", "bias_correct", "experiment_terms", "calibration_extras",
    "calibration_measurements", "estimate_task", "terms_task",
]  # fmt: skip
