"""The diagnosis' fits: eq. (54) calibrations and the model extensions' parameters.

* :func:`calibrate_base`: the base model's stiffness factors, eq. (54) on the
  calibration split's structural frequencies (robust loss).
* :func:`fit`: one extension on the calibration split with others held --
  modal damping to the identified damping ratios, ``drive_lag`` to the drive
  encoders, frequency extensions (new degrees of freedom) by
  :func:`fit_frequencies`: a log-grid scan of the main parameter
  (:func:`grid_starts`), then from its minima the eq. (54) factors and the main
  parameter in one least squares (:func:`joint_fit`), and the trade-off profile
  (:func:`tradeoff_profile`, eq. (54) re-calibrated by :func:`joint_calibration`).

Every eq. (54) fit here re-matches the estimates at its result and repeats until
the matched set settles (:func:`settled_calibration`).

The method is described in :mod:`crane_env.sysid.diagnosis`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from crane_env.model.extensions import build_model, get_extension
from crane_env.sysid.estimation import (
    calibration_extras,
    calibration_measurements,
    modal_at_window,
)
from crane_env.sysid.replay import drive_residuals
from crane_env.sysid.state import DiagnosisState
from crane_env.sysid.terms import (
    CALIBRATION_LOSS,
    DIAG_GATE,
    FREQ_FLOOR,
    MATCH_GATE,
    NOMINAL_TOKEN,
    OUTLIER,
    REMATCH_GATE,
    dof_effects,
)


def split_modes(dg: DiagnosisState, params, dof: dict | None = None) -> dict:
    """Experiment id -> modes at the window position, for the calibration split."""
    return {eid: modal_at_window(params, dg.exps[eid].exp, dof)
            for eid in dg.split["calibration"]}  # fmt: skip


def settled_calibration(dg: DiagnosisState, meas: list, run, modes_of, gate: float):
    """Eq. (54) until the matched estimates settle (at most three fits).

    ``run(meas, previous result or None)`` fits (it may raise ``CalibrationError``);
    ``modes_of(result)`` gives the modes at which the estimates are re-matched,
    within ``gate``. Stops when the matched set is unchanged, or when it would
    leave fewer estimates than factors.
    """

    def key(ms: list) -> list:
        return [(m.source, m.frequency, m.kind) for m in ms]

    cal = None
    for _ in range(3):
        cal = run(meas, cal)
        new = calibration_measurements(dg, modes_of(cal), rel_tol=gate)
        if key(new) == key(meas) or len(new) < len(cal.factors):
            break
        meas = new
    return cal


def factors_of(cal) -> list[float]:
    """A calibration's factors as a start vector (``x0``)."""
    return [cal.factors[n] for n in cal.factors]


def split_cost(dg: DiagnosisState, params, dof: dict | None = None) -> float:
    """Robust frequency chi-square of the calibration split at ``params`` (eq. 54's fit).

    Every estimate of the split that the nominal model's own response reproduces
    (:func:`crane_env.sysid.estimation.calibration_extras`) counts: matched to a mode
    of the model (with the DOF extensions ``dof``) of its direction within
    ``MATCH_GATE`` it adds ``min(|r|, OUTLIER)^2``, unmatched ``OUTLIER^2``; ``r`` is
    the frequency residual over its standard error, the bias seen on the model's own
    response and the ``FREQ_FLOOR`` model-error floor. The same set of estimates for
    every ``params``, so that calibrations of different starts and assignments are
    compared on one scale.
    """
    from crane_env.sysid.estimators import match_modes

    if dg.cal_extras is None:
        dg.cal_extras = calibration_extras(dg)
    total = 0.0
    for eid, res in split_modes(dg, params, dof).items():
        for d, est in dg.estimates[eid].items():
            fm = {}
            for mt in match_modes(est, res, d, rel_tol=MATCH_GATE):
                fm[next(j for j, m in enumerate(est) if m is mt.estimate)] = mt.model_frequency
            for i, s in enumerate(est):
                extra = dg.cal_extras.get((eid, d, i), 0.0)
                if extra is None:
                    continue
                if i not in fm:
                    total += OUTLIER**2
                    continue
                sf = math.sqrt(s.frequency_std**2 + (FREQ_FLOOR * fm[i]) ** 2 + extra**2)
                total += min(abs(s.frequency - fm[i]) / sf, OUTLIER) ** 2
    return total


def calibrate_base(dg: DiagnosisState) -> None:
    """Eq. (54) on the calibration split's structural frequencies.

    The estimates are matched to the data sheet's modes within a wide gate (the
    built crane may differ from its data sheet by tens of per cent in a stiffness),
    then re-matched at the calibrated model within ``REMATCH_GATE``
    (:func:`settled_calibration`): an estimate that the wide gate gave to the wrong
    mode (two close modes biasing each other in a damped record) is hundreds of
    standard errors off and would pull even a robust loss.

    Two more calibrations with the nearest-mode assignment (each estimate follows
    the nearest structural mode of its direction while the factors move), from the
    data sheet and from the first result: with every stiffness up to 20 % off, the
    wide gate can hand a spurious estimate to a mode whose own estimate lies beyond
    it, and the kind-following fit then stays there. The calibration with the lowest
    :func:`split_cost` is the base model. The extension fits use the same
    assignment (:func:`joint_fit`); a base calibration weaker than theirs would let
    a mechanism fitted at its bound (a rigid rope, a rigid gear) gain by its
    re-calibrated stiffnesses alone.
    """
    from crane_env.sysid.calibration import CalibrationError, calibrate

    caught: list = []

    def runner(assignment: str, x0: list[float] | None):
        def run(meas, prev):
            with warnings.catch_warnings(record=True) as w:
                warnings.simplefilter("always")
                out = calibrate(dg.nominal, meas,
                                x0=x0 if prev is None else factors_of(prev),
                                **CALIBRATION_LOSS, assignment=assignment)  # fmt: skip
            caught[:] = w
            return out

        return run

    def settle(assignment: str, at, x0: list[float] | None):
        meas = calibration_measurements(dg, split_modes(dg, at))
        return settled_calibration(dg, meas, runner(assignment, x0),
                                   lambda c: split_modes(dg, c.params), REMATCH_GATE)  # fmt: skip

    try:
        first = settle("kind", dg.nominal, None)
    except CalibrationError as exc:
        dg.notes.append(f"calibration not possible ({exc}); nominal stiffnesses used")
        dg.calibration = None
        dg.params = dg.nominal
        return
    warned = list(caught)
    best = (split_cost(dg, first.params), first, warned)
    for at, x0 in ((dg.nominal, None), (first.params, factors_of(first))):
        try:
            c = settle("nearest", at, x0)
        except CalibrationError:
            continue
        cost = split_cost(dg, c.params)
        if cost < best[0]:
            best = (cost, c, list(caught))
    _, result, warned = best
    for w in warned:
        dg.notes.append(f"calibration: {w.message}")
    dg.calibration = result
    dg.params = result.params


def joint_calibration(dg: DiagnosisState, dof: dict, x0: list[float] | None = None):
    """Eq. (54) on the calibration split with the DOF extensions ``dof`` in the model.

    The base calibration (without them) absorbs part of what they do, e.g. a soft
    rope's shift of the jib's radial mode; returns ``(params, calibration)`` or None.

    The estimates are matched to the modes of the model with ``dof`` at the
    calibration's start (the nominal stiffnesses), not at the base calibration's:
    that one has absorbed the effect already, so with the effect added it counts it
    twice and can put e.g. the jib's radial mode below a double pendulum, whose
    estimate it would then take. After the fit they are re-matched at the result
    (gate ``DIAG_GATE``: the fitted model is close, and a wide gate lets the
    assignment prefer two poor pairs to one good pair and an unmatched estimate) and
    the fit repeated until the matched set settles (:func:`settled_calibration`).
    """
    from crane_env.sysid.calibration import CalibrationError, calibrate

    def run(meas, prev):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return calibrate(dg.nominal, meas, x0=x0 if prev is None else factors_of(prev),
                             **CALIBRATION_LOSS,
                             model_factory=lambda p, o: build_model(p, o, dof))  # fmt: skip

    try:
        cal = settled_calibration(dg, calibration_measurements(dg, split_modes(dg, dg.nominal,
                                                                               dof)),
                                  run, lambda c: split_modes(dg, c.params, dof),
                                  DIAG_GATE)  # fmt: skip
    except CalibrationError:
        return None
    return cal.params, cal


def joint_fit(dg: DiagnosisState, name: str, fixed: dict, start: dict,
              x0: list[float] | None = None):  # fmt: skip
    """Eq. (54) with frequency extension ``name``'s main parameter fitted jointly.

    The stiffness factors and the main parameter (in its logarithm) are one least
    squares problem, so that a mechanism in series with a stiffness (a
    slewing-gear spring with the tower's torsion) is separated from that stiffness
    by the modes that only the mechanism has (the gear's own mode) and by the
    operating points, and the covariance carries their correlation. Estimates are
    matched with the extension at ``start`` at the stiffnesses where that start was
    found (``x0``: the base calibration's factors, None: the data sheet's), then
    re-matched at the result within ``REMATCH_GATE`` until the matched set settles
    (a wide gate hands estimates of a stiffness 20 % off to the wrong mode, hundreds
    of standard errors away). Returns the :class:`~crane_env.sysid.calibration.CalibrationResult`
    (``extra`` holds the main parameter) or None.
    """
    from crane_env.sysid.calibration import STIFFNESS_NAMES, CalibrationError, calibrate

    ext = get_extension(name)
    main = ext.fitted[0]
    base = {**ext.defaults(), **start}
    lo, hi = max(main.bounds[0], 1e-12), main.bounds[1]

    def dof_at(v: float) -> dict:
        return dof_effects({**fixed, name: {**base, main.name: float(v)}})

    v0 = float(np.clip(base[main.name], lo, hi))

    def run(meas, prev):
        v = v0 if prev is None else prev.extra[main.name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return calibrate(dg.nominal, meas, x0=x0 if prev is None else factors_of(prev),
                             **CALIBRATION_LOSS, extra={main.name: (v, lo, hi)},
                             assignment="nearest",
                             model_factory=lambda p, o, x: build_model(p, o, dof_at(
                                 x[main.name])))  # fmt: skip

    # matched where the start was found: at the data sheet's stiffnesses, or at ``x0``
    at = dg.nominal if x0 is None else dg.nominal.scaled(
        **dict(zip(STIFFNESS_NAMES, (float(v) for v in x0), strict=True)))  # fmt: skip
    try:
        return settled_calibration(
            dg, calibration_measurements(dg, split_modes(dg, at, dof_at(v0))), run,
            lambda c: split_modes(dg, c.params, dof_at(c.extra[main.name])), REMATCH_GATE)
    except CalibrationError:
        return None


#: Main-parameter multiples at which :func:`tradeoff_profile` re-calibrates.
PROFILE_STEPS = (0.25, 0.5, 1.0, 2.0, 4.0)


def tradeoff_profile(dg: DiagnosisState, name: str, fixed: dict, values: dict,
                     x0: list[float] | None = None) -> list[dict]:  # fmt: skip
    """The stiffness factors against the extension's main parameter (eq. 54 at each).

    At :data:`PROFILE_STEPS` multiples of the fitted value (within the parameter's
    bounds) the stiffnesses are
    re-calibrated with the extension held, and the calibration split's frequency
    chi-square is evaluated on one common set of estimates; the last row is the
    base model (no extension: every factor free to absorb it). An engineer reads
    from it which factor trades off with the mechanism and what each side costs.
    """
    ext = get_extension(name)
    main = ext.main_parameter
    cal = dg.split["calibration"]
    lo, hi = next(p.bounds for p in ext.parameters if p.name == main)
    rows, effs, seen = [], [], set()
    for step in PROFILE_STEPS:
        v = float(np.clip(values[main] * step, max(lo, 1e-12), hi))
        if round(math.log(v), 6) in seen:  # clipped onto a bound already profiled
            continue
        seen.add(round(math.log(v), 6))
        vals = {**values, main: v}
        j = joint_calibration(dg, dof_effects({**fixed, name: vals}), x0=x0)
        if j is None:
            continue
        effs.append(({**fixed, name: vals}, j[0], dg.new_token(), j[1]))
    effs.append((fixed, dg.params, dg.params_token, dg.calibration))  # the factors alone
    keys: dict[str, set] = {eid: set(dg.universe(eid, [fixed])) for eid in cal}
    for eff, params, token, _ in effs:
        with dg.using(params, token):
            for eid in cal:
                keys[eid] |= set(dg.matched(eid, eff))
    for eff, params, token, c in effs:
        with dg.using(params, token):
            r = [dg.freq_residual(eid, k, eff) for eid in cal for k in sorted(keys[eid])]
        rows.append({
            main: eff.get(name, {}).get(main) if name in eff else None,
            "factors": {} if c is None else {n: float(v) for n, v in c.factors.items()},
            "chi2": float(np.sum(np.minimum(np.abs(r), OUTLIER) ** 2)), "n": len(r),
        })  # fmt: skip
    return rows


def fit_frequencies(dg: DiagnosisState, name: str, fixed: dict) -> dict | None:
    """Fit a frequency extension jointly with the eq. (54) stiffness factors.

    From every start of :func:`grid_starts`, :func:`joint_fit` (factors and the
    main parameter in one least squares, warm-started at the base calibration's
    factors for the starts scanned there, at the data sheet's for the others); the
    start with the largest calibration gain on a common set of estimates wins. Its
    joint stiffnesses come back in the fit's ``"_joint"`` entry, which
    :func:`crane_env.sysid.selection.select` keeps in ``dg.joint_fits[name]`` (so a
    Ray task copy works too) and which become the diagnosis' parameters when the
    extension is accepted.
    """
    starts = grid_starts(dg, name, fixed)
    if not starts:
        return None
    if dg.calibration is None:
        return fit_frequency_extension(dg, name, fixed, start=starts[0][0])
    ext = get_extension(name)
    main = ext.main_parameter
    cal_ids = dg.split["calibration"]
    base_x0 = [dg.calibration.factors[n] for n in dg.calibration.factors]
    fits = []
    for st, at_calibrated in starts:
        c = joint_fit(dg, name, fixed, st, x0=base_x0 if at_calibrated else None)
        if c is None:
            continue
        vals = {**ext.defaults(), **st, main: c.extra[main]}
        fits.append((c, vals, dg.new_token()))
    if not fits:
        return None
    # one universe: the base model's terms, and every estimate that a fitted model or
    # the model without the mechanism at the fit's stiffnesses matches
    keys: dict[str, set] = {eid: set(dg.universe(eid, [fixed])) for eid in cal_ids}
    for c, vals, token in fits:
        with dg.using(c.params, token):
            for eid in cal_ids:
                keys[eid] |= set(dg.matched(eid, {**fixed, name: vals}))
                keys[eid] |= set(dg.matched(eid, fixed))

    def cost(effects: dict) -> float:
        r = [dg.freq_residual(eid, k, effects) for eid in cal_ids for k in sorted(keys[eid])]
        return float(np.sum(np.minimum(np.abs(r), OUTLIER) ** 2))

    c0 = cost(fixed)
    best = None
    for c, vals, token in fits:
        with dg.using(c.params, token):
            c1 = cost({**fixed, name: vals})
        if best is None or c1 < best[0]:
            best = (c1, c, vals, token)
    c1, c, vals, token = best
    # the gain must be the mechanism's: against the better of the base calibration and
    # the fit's own stiffnesses without the mechanism (a mechanism fitted at its bound,
    # e.g. a rigid rope, gains nothing but the re-calibration)
    with dg.using(c.params, token):
        c0 = min(c0, cost(fixed))
    n = sum(len(v) for v in keys.values())
    k = 1 + len(c.std)
    lo_ci, hi_ci = c.extra_ci95[main]
    ci = {p: [float(v), float(v)] for p, v in vals.items()}
    ci[main] = [lo_ci, hi_ci]
    std = dict.fromkeys(vals, 0.0)
    std[main] = float(vals[main] * math.log(hi_ci / lo_ci) / (2 * 1.959964))
    corr = {f: c.correlation(main, f) for f in c.std}
    out = {
        "effect": name, "values": vals, "ci95": ci, "std": std, "k": k,
        "calibration_chi2": {"before": c0, "after": c1, "n": n},
        "delta_aic": c1 - c0 + 2 * k, "delta_bic": c1 - c0 + k * math.log(max(n, 2)),
        "joint_calibration": c.to_dict(), "correlation": corr,
    }  # fmt: skip
    if out["delta_bic"] < 0:  # a candidate: show what it trades off against
        out["profile"] = tradeoff_profile(dg, name, fixed, vals,
                                          x0=factors_of(c))  # fmt: skip
    out["_joint"] = (c.params, token)  # popped by select(): not part of the report
    return out


def grid_starts(dg: DiagnosisState, name: str, fixed: dict, n_starts: int = 2
                ) -> list[tuple[dict, bool]]:  # fmt: skip
    """Local minima of log-grid scans of the main parameter (lowest cost first), each
    as ``(start, scanned at the diagnosis' stiffnesses)``.

    Two scans, ``n_starts`` minima from each: at the diagnosis' stiffnesses and at
    the data sheet's (the joint calibration's start). The base calibration may have
    absorbed part of the effect (a soft rope's lowering of the jib's radial mode
    into c_jy), and the effect on top of it then moves the absorbing mode out of the
    gate, so that the scan at the calibrated stiffnesses shows no minimum at the
    true value (rope_elasticity, seed 9 of the survey).
    """
    ext = get_extension(name)
    cal = dg.split["calibration"]
    fitted = [p.name for p in ext.fitted]
    lo, hi = ext.fitted[0].bounds
    defaults = ext.defaults()
    # fine enough that some point lies within MATCH_GATE of every mode it moves
    grid = np.geomspace(max(lo, 1e-12), hi, 97)
    cands = [{**defaults, fitted[0]: float(g)} for g in grid]
    effs = [{**fixed, name: c} for c in cands]

    def cost(e: dict, keys: list) -> float:
        r = [dg.freq_residual(eid, k, e) for eid, k in keys]
        return float(np.sum(np.minimum(np.abs(r), OUTLIER) ** 2))

    def minima() -> list[dict]:
        keys = [(eid, k) for eid in cal for k in dg.universe(eid, [fixed, *effs])]
        if not keys:
            return []
        costs = np.array([cost(e, keys) for e in effs])
        c = np.r_[np.inf, costs, np.inf]
        out = [(costs[i], cands[i]) for i in range(len(costs))
               if c[i + 1] < c[i] and c[i + 1] <= c[i + 2]]  # fmt: skip
        # a grid point lands within MATCH_GATE of a new mode but rarely within the
        # OUTLIER * FREQ_FLOOR (1.5 %) where the match pays off, least of all of the new
        # modes of several records at once: also every value that puts a mode of the
        # extended model exactly on an estimate the base model does not explain
        # (interpolated between the grid points that bracket it)
        roots = []
        for eid in cal:
            for d, i in set(k for e2, k in keys if e2 == eid) - set(dg.base_scored(eid)):
                fe = dg.estimates[eid][d][i].frequency
                lf = [np.log(res.frequency_hz[[j for j in range(res.n_modes)
                                               if res.directions[j] == d]] / fe)
                      for res in (dg.modes_with(eid, e) for e in effs)]  # fmt: skip
                for j in range(len(grid) - 1):
                    a, b = lf[j], lf[j + 1]
                    if len(a) != len(b):
                        continue
                    for m in np.flatnonzero(a * b < 0):
                        w = a[m] / (a[m] - b[m])
                        roots.append(round(float((1 - w) * np.log10(grid[j])
                                                 + w * np.log10(grid[j + 1])), 4))  # fmt: skip
        for r in sorted(set(roots)):
            cand = {**defaults, fitted[0]: float(np.clip(10.0**r, lo, hi))}
            out.append((cost({**fixed, name: cand}, keys), cand))
        out.sort(key=lambda t: t[0])
        return [c for _, c in out] or [cands[int(np.argmin(costs))]]

    def distinct(cs: list[dict], have: list[dict]) -> list[dict]:
        """The first ``n_starts`` of ``cs`` more than 5 % from each other and ``have``."""
        new: list[dict] = []
        for c in cs:
            if len(new) == n_starts:
                break
            if all(abs(math.log(c[fitted[0]] / h[fitted[0]])) > 0.05 for h in have + new):
                new.append(c)
        return new

    starts = distinct(minima(), [])
    n_cal = len(starts)
    if dg.calibration is not None:
        with dg.using(dg.nominal, NOMINAL_TOKEN):
            starts += distinct(minima(), starts)
    return [(st, i < n_cal) for i, st in enumerate(starts)]


def fit_frequency_extension(dg: DiagnosisState, name: str, fixed: dict, start: dict
                            ) -> dict | None:  # fmt: skip
    """Fit frequency extension ``name`` on the calibration split from ``start``
    (:mod:`crane_env.sysid.diagnosis`, "Frequency extensions")."""
    from scipy.optimize import least_squares

    ext = get_extension(name)
    cal = dg.split["calibration"]
    fitted = [p.name for p in ext.fitted]
    lo = np.array([p.bounds[0] for p in ext.fitted])
    hi = np.array([p.bounds[1] for p in ext.fitted])
    defaults = ext.defaults()

    def effects_of(th: np.ndarray) -> dict:
        th = np.clip(th, lo, hi)  # exp(log(x)) may round just outside
        vals = {**defaults, **dict(zip(fitted, (float(v) for v in th), strict=True))}
        return {**fixed, name: vals}

    # log grid fine enough that some point lies within MATCH_GATE of every mode it moves
    th0 = np.array([start[n] for n in fitted])
    ul, uh = np.log(lo), np.log(hi)
    u0 = np.clip(np.log(th0), ul + 1e-9, uh - 1e-9)
    # refine in log space on the estimates the current point matches (nearest modes),
    # re-matching until the matched set settles
    best_keys: list = []
    for _ in range(3):
        new = [(eid, k) for eid in cal
               for k in dg.universe(eid, [effects_of(np.exp(u0))])]  # fmt: skip
        if new == best_keys:
            break
        best_keys = new
        if not best_keys:
            return None

        def resid(u, keys=best_keys):
            eff = effects_of(np.exp(u))
            return np.array([dg.freq_residual(eid, k, eff, nearest=True)
                             for eid, k in keys])  # fmt: skip

        sol = least_squares(resid, u0, bounds=(ul, uh), method="trf", diff_step=1e-4,
                            xtol=1e-10, ftol=1e-10, max_nfev=40, loss="soft_l1",
                            f_scale=OUTLIER / 2)  # fmt: skip
        u0 = np.clip(sol.x, ul + 1e-9, uh - 1e-9)
    th = np.exp(sol.x)
    r = resid(sol.x)
    k = len(fitted)
    J = np.empty((len(r), k))
    for i in range(k):
        h = 1e-5 if sol.x[i] + 1e-5 <= uh[i] else -1e-5
        up = sol.x.copy()
        up[i] += h
        J[:, i] = (resid(up) - r) / h
    keep = np.abs(r) <= OUTLIER
    Jk, rk = (J[keep], r[keep]) if keep.sum() > k else (J, r)
    try:
        cov = np.linalg.inv(Jk.T @ Jk)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(Jk.T @ Jk)
    cov *= max(1.0, float(rk @ rk) / max(1, len(rk) - k))
    std_u = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    vals = effects_of(th)[name]
    ci = {n: [float(vals[n]), float(vals[n])] for n in vals}
    std = dict.fromkeys(vals, 0.0)
    for i, n in enumerate(fitted):  # log-normal interval of the fitted parameters
        z = min(1.959964 * std_u[i], 50.0)  # an unidentifiable parameter spans its bounds
        ci[n] = [float(max(lo[i], th[i] * math.exp(-z))),
                 float(min(hi[i], th[i] * math.exp(z)))]  # fmt: skip
        std[n] = float(th[i] * std_u[i])
    fin = effects_of(th)
    keys = [(eid, kk) for eid in cal for kk in dg.universe(eid, [fixed, fin])]
    r0 = np.array([dg.freq_residual(eid, kk, fixed) for eid, kk in keys])
    r1 = np.array([dg.freq_residual(eid, kk, fin) for eid, kk in keys])
    c_base = float(np.sum(np.minimum(np.abs(r0), OUTLIER) ** 2))
    c_ext = float(np.sum(np.minimum(np.abs(r1), OUTLIER) ** 2))
    n_obs = len(keys)
    return {
        "effect": name, "values": vals, "ci95": ci, "std": std,
        "calibration_chi2": {"before": c_base, "after": c_ext, "n": n_obs},
        "delta_aic": c_ext - c_base + 2 * k,
        "delta_bic": c_ext - c_base + k * math.log(max(n_obs, 2)), "k": k,
    }  # fmt: skip


def fit(dg: DiagnosisState, name: str, fixed: dict) -> dict | None:
    """Fit extension ``name`` on the calibration split with ``fixed`` effects held."""
    from scipy.optimize import least_squares

    ext = get_extension(name)
    cal = dg.split["calibration"]
    if ext.affects == "frequencies":
        return fit_frequencies(dg, name, fixed)
    if ext.needs and not any(all(dg.exps[i].exp.has(c) for c in ext.needs) for i in cal):
        return None
    pnames = [p.name for p in ext.parameters]
    lo, hi = ext.bounds()

    def effects_of(th: np.ndarray) -> dict:
        return {**fixed, name: dict(zip(pnames, (float(v) for v in th), strict=True))}

    if ext.affects == "damping":

        def resid(th):
            return dg.terms(cal, effects_of(th), replay=False)["damping"]

        x0 = np.array([p.default for p in ext.parameters])
        diff_step = 1e-4
    elif ext.affects == "drives":
        ids = [i for i in cal if dg.exps[i].has_cmd]
        if not ids:
            return None

        def resid(th):
            return np.concatenate([drive_residuals(dg.exps[i], dg.params, float(th[0]))
                                   for i in ids])  # fmt: skip

        # coarse scan of the time constant, then least squares from the best point
        grid = np.concatenate([[0.0], np.geomspace(0.01, hi[0], 12)])
        cs = [float(np.sum(resid(np.array([g])) ** 2)) for g in grid]
        x0 = np.array([grid[int(np.argmin(cs))]])
        diff_step = 1e-3
    else:  # pragma: no cover - unavailable extensions are refused earlier
        return None
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    # robust loss for the modal terms (one mistaken estimate must not pull the fit)
    loss = "soft_l1" if ext.affects == "damping" else "linear"
    sol = least_squares(resid, x0, bounds=(lo, hi), method="trf", diff_step=diff_step,
                        xtol=1e-10, ftol=1e-10, max_nfev=60, loss=loss,
                        f_scale=OUTLIER / 2)  # fmt: skip
    r_all = resid(sol.x)
    k = len(pnames)
    if ext.affects == "damping":
        # raw Jacobian (the robust loss scales sol.jac); covariance from the inliers
        J = np.empty((len(r_all), k))
        for i in range(k):
            h = 1e-6 * max(1.0, abs(sol.x[i]))
            th = sol.x.copy()
            th[i] = th[i] + h if th[i] + h <= hi[i] else th[i] - h
            J[:, i] = (resid(th) - r_all) / (th[i] - sol.x[i])
        keep = np.abs(r_all) <= OUTLIER
        if keep.sum() > k:
            J, r = J[keep], r_all[keep]
        else:
            r = r_all
        m = len(r)
    else:
        J, r = sol.jac, r_all
        m = len(ids)  # drives: one term per record
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(J.T @ J)
    cov *= max(1.0, float(r @ r) / max(1, m - k))
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    vals = {n: float(v) for n, v in zip(pnames, sol.x, strict=True)}
    ci = {n: [float(max(lo[i], sol.x[i] - 1.959964 * std[i])),
              float(min(hi[i], sol.x[i] + 1.959964 * std[i]))]
          for i, n in enumerate(pnames)}  # fmt: skip
    # information criteria on the fitted terms of the calibration split
    if ext.affects == "damping":
        r0 = dg.terms(cal, fixed, replay=False)["damping"]
    else:
        r0 = resid(np.zeros(k))
    c_base = float(np.sum(np.minimum(np.abs(r0), OUTLIER) ** 2))
    c_ext = float(np.sum(np.minimum(np.abs(r_all), OUTLIER) ** 2))
    n_obs = len(r_all) if ext.affects == "damping" else m
    return {
        "effect": name, "values": vals, "ci95": ci, "std": dict(zip(pnames, std.tolist(),
                                                                   strict=True)),
        "calibration_chi2": {"before": c_base, "after": c_ext, "n": n_obs},
        "delta_aic": c_ext - c_base + 2 * k, "delta_bic": c_ext - c_base + k * math.log(
            max(n_obs, 2)), "k": k,
    }  # fmt: skip


__all__ = [
    "calibrate_base", "joint_calibration", "joint_fit", "tradeoff_profile", "fit",
    "split_modes", "settled_calibration", "factors_of",
    "fit_frequencies", "grid_starts", "fit_frequency_extension", "PROFILE_STEPS",
]  # fmt: skip
