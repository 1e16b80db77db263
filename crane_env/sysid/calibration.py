"""Stiffness calibration from measured structural frequencies (paper eq. 54).

The structural stiffnesses (tower joint ``c_tx``, ``c_ty``, ``c_tz``, jib
guying ``c_jy``, jib bending ``I_zz,j``) are scaled by factors ``k`` that a
bounded nonlinear least-squares fit (``scipy.optimize.least_squares``, trust
region reflective) adjusts to the measured natural frequencies of the
structure; pendulum frequencies are left out, as in the paper.

Two residuals, selectable with ``method``:

``"frequency"`` (default, robust)
    ``r_j = (f_model,j - f_meas,j) / sigma_j``: the model mode that continues
    the measured one, found by direction and kind (the measurement's kind if
    known, else the structural mode of that direction nearest in frequency at
    the start values), at the measurement's operating point.

``"determinant"`` (eq. 54 literally)
    ``r_j = det(K_lin - w_j^2 M_lin) / det(K_lin) / s_j`` over the block of
    the measurement's direction (the radial and slewing blocks decouple at
    rest, so the full determinant is their product), i.e.
    ``prod_i (1 - w_j^2 / w_i^2)``, divided by the constant
    ``s_j = |prod_{i != k} (1 - w_j^2 / w_i^2)|`` over the other modes at the
    start values, which makes ``r_j ~ 2 (f_model - f_meas) / f`` near the
    solution and the problem well-conditioned. Zero at *any* model mode, so it
    needs start values close enough that the mode order does not change
    (the paper's advice: heavy payload, long rope).

Uncertainty: the covariance of the factors is ``(J^T J)^-1`` of the weighted
residuals at the solution (``absolute_sigma``: the measurement standard
deviations are taken as known) or ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (N - p)``;
95 % intervals are ``k +- 1.96 sigma_k`` (clipped to the bounds).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel

STIFFNESS_NAMES = ("c_tx", "c_ty", "c_tz", "c_jy", "i_zz_j")
STRUCTURAL_KINDS = ("tower_bending", "tower_torsion", "jib_radial", "jib_slewing_bending")
DEFAULT_BOUNDS = (0.3, 3.0)


class CalibrationError(ValueError):
    """The calibration cannot be posed (too few measurements, unknown names...)."""


@dataclass(frozen=True)
class FrequencyMeasurement:
    """One measured natural frequency of the structure with its operating point. SI units."""

    payload_mass: float  # [kg] (0: hook only)
    hook_mass: float  # [kg]
    sling_length: float  # l_dp [m]
    rope_length: float  # l [m]
    trolley_position: float  # x_tr [m]
    direction: str  # 'radial' | 'slewing'
    frequency: float  # [Hz]
    std: float = math.nan  # standard error [Hz]; NaN: unknown
    kind: str | None = None  # model mode kind, if known
    source: str = ""  # experiment id / table row

    def operating_point(self) -> OperatingPoint:
        """Payload, hook and sling as an :class:`OperatingPoint`."""
        return OperatingPoint(self.payload_mass, self.hook_mass, self.sling_length)

    def key(self) -> tuple:
        """Operating point key (measurements at one point share a modal analysis)."""
        return (self.payload_mass, self.hook_mass, self.sling_length, self.rope_length,
                self.trolley_position)  # fmt: skip


@dataclass
class CalibrationResult:
    """Calibrated stiffness factors with 95 % intervals, residuals and the new parameters."""

    params: CraneParameters  # calibrated parameters
    factors: dict[str, float]  # factor per stiffness name (held ones: their fixed value)
    ci95: dict[str, tuple[float, float]]  # fitted names only
    std: dict[str, float]  # standard error per fitted name
    fixed: tuple[str, ...]  # names held fixed
    residuals: np.ndarray  # weighted residuals at the solution
    frequency_residuals: np.ndarray  # f_model - f_meas [Hz] per measurement
    measurements: list[FrequencyMeasurement]
    method: str
    cost: float
    success: bool
    message: str
    covariance: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    jacobian: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    extra: dict[str, float] = field(default_factory=dict)  # jointly fitted extension values
    extra_ci95: dict[str, tuple[float, float]] = field(default_factory=dict)  # log-normal
    names_fitted: tuple[str, ...] = ()  # order of the covariance's rows: factors, extras

    def correlation(self, a: str, b: str) -> float:
        """Correlation of two fitted names (factors or extras) at the solution."""
        i, j = self.names_fitted.index(a), self.names_fitted.index(b)
        c = self.covariance
        d = math.sqrt(max(c[i, i] * c[j, j], 1e-300))
        return float(c[i, j] / d)

    def to_dict(self) -> dict:
        """JSON-ready summary (``{"value": x, "ci95": [lo, hi]}`` per name)."""
        out = {}
        for n, v in self.factors.items():
            d = {"value": float(v)}
            if n in self.ci95:
                d["ci95"] = [float(x) for x in self.ci95[n]]
            out[n] = d
        rms = float(np.sqrt(np.mean(self.frequency_residuals**2)))
        return {"method": self.method, "factors": out, "fixed": list(self.fixed),
                "rms_frequency_error_hz": rms, "success": self.success}  # fmt: skip


# ============================================================ measurements
def _modal(params: CraneParameters, m: FrequencyMeasurement, factory=CraneModel):
    from crane_env.modal.analysis import modal_analysis

    model = factory(params, m.operating_point())
    return modal_analysis(model, m.trolley_position, m.rope_length, check=False)


def _nearest(res, m: FrequencyMeasurement, kinds: Sequence[str]) -> int:
    idx = [i for i in range(res.n_modes)
           if res.directions[i] == m.direction and res.kinds[i] in kinds]  # fmt: skip
    if not idx:
        raise CalibrationError(f"no {m.direction} mode of kind {list(kinds)} at {m.key()}")
    f = res.frequency_hz[idx]
    return idx[int(np.argmin(np.abs(np.log(f / m.frequency))))]


def _continued(res, m: FrequencyMeasurement, kind: str) -> int:
    """The mode of kind ``kind`` nearest to ``m``, else the nearest of its direction.

    Kinds are assigned by energy share, so where two modes veer (the tower's torsion
    next to a double pendulum at a light payload) a trial point of the fit can label
    both alike; the measured mode is then continued by the nearest mode of its
    direction instead of failing the calibration.
    """
    try:
        return _nearest(res, m, (kind,))
    except CalibrationError:
        return _nearest(res, m, tuple(res.kinds))


def structural_measurements(
    table, params: CraneParameters, rel_std: float | None = None
) -> tuple[list[FrequencyMeasurement], list[int]]:
    """Structural entries of a ``frequencies.csv`` table, classified by the nominal model.

    Each row is assigned the kind of the model mode of its direction nearest in
    frequency; rows nearest to a pendulum mode are left out (eq. 54 neglects
    them). Returns the measurements and the file rows left out.

    Parameters
    ----------
    table
        :class:`crane_env.sysid.frequencies.FrequencyTable`.
    params
        Nominal structure (start values of the calibration).
    rel_std
        Relative standard error assigned to every frequency (default: unknown).
    """
    out, dropped = [], []
    cache: dict[tuple, object] = {}
    for i in range(len(table)):
        m = FrequencyMeasurement(
            float(table.payload_mass[i]), float(table.hook_mass[i]), float(table.sling_length[i]),
            float(table.rope_length[i]), float(table.trolley_position[i]), table.direction[i],
            float(table.frequency[i]),
            std=float(table.frequency[i]) * rel_std if rel_std else math.nan,
            source=f"{table.path}, row {table.rows[i]}",
        )  # fmt: skip
        if m.key() not in cache:
            cache[m.key()] = _modal(params, m)
        res = cache[m.key()]
        k = _nearest(res, m, tuple(res.kinds))
        if res.kinds[k] in STRUCTURAL_KINDS:
            out.append(_replace(m, kind=res.kinds[k]))
        else:
            dropped.append(table.rows[i])
    return out, dropped


def _replace(m: FrequencyMeasurement, **kw) -> FrequencyMeasurement:
    import dataclasses

    return dataclasses.replace(m, **kw)


def structural_matches(estimates, modal, direction: str, rel_tol: float = 0.25) -> list:
    """Estimates of one direction that belong to structural modes of the model.

    Every estimate is assigned to *all* the model's modes of ``direction``
    (:func:`crane_env.sysid.estimators.match_modes`), and those assigned to a structural
    kind are kept. Matching against the structural modes alone would let a
    structural mode that the model misplaces take a pendulum mode's estimate (a
    double pendulum next to the jib's radial mode, e.g. after a soft rope has
    lowered the latter), and the calibration would then fit the pendulum.
    """
    from crane_env.sysid.estimators import match_modes

    return [m for m in match_modes(estimates, modal, direction, rel_tol=rel_tol)
            if m.kind in STRUCTURAL_KINDS]  # fmt: skip


def campaign_measurements(
    campaign,
    params: CraneParameters | None = None,
    rel_tol: float = 0.25,
    min_snr: float = 10.0,
    excitations: Sequence[str] | None = None,
) -> list[FrequencyMeasurement]:
    """Structural frequencies identified in every experiment of a campaign.

    :func:`crane_env.sysid.estimators.experiment_modes` per experiment and direction,
    matched to the nominal model's structural modes (:func:`structural_matches`,
    ``rel_tol``); the standard error
    of each estimate becomes the measurement's ``std``. Experiments without a
    long enough free-vibration window are skipped (a ``UserWarning`` names them).
    """
    from crane_env.modal.analysis import modal_analysis
    from crane_env.sysid.estimators import experiment_modes, window_position

    params = campaign.load_parameters() if params is None else params
    out = []
    for exp in campaign.experiments:
        if excitations is not None and exp.excitation not in excitations:
            continue
        op = exp.modal_operating_point()
        x_tr, l = window_position(exp)
        res = modal_analysis(CraneModel(params, op), x_tr, l, check=False)
        for d in ("radial", "slewing"):
            try:
                est = experiment_modes(exp, d, min_snr=min_snr)
            except ValueError as e:
                warnings.warn(f"calibration: experiment {exp.id!r} skipped: {e}", stacklevel=2)
                break
            for mt in structural_matches(est, res, d, rel_tol=rel_tol):
                out.append(FrequencyMeasurement(
                    op.payload_mass, op.hook_mass, op.sling_length, l, x_tr, d,
                    mt.estimate.frequency, mt.estimate.frequency_std, mt.kind, exp.id,
                ))  # fmt: skip
    return out


# ============================================================ calibration
def _scaled(params: CraneParameters, names: Sequence[str], k: np.ndarray,
            fixed: dict[str, float]) -> CraneParameters:  # fmt: skip
    return params.scaled(**dict(zip(names, (float(v) for v in k), strict=True)), **fixed)


def _block(res, direction: str) -> tuple[np.ndarray, np.ndarray]:
    from crane_env.modal.analysis import HOOK_ONLY_FROZEN, RADIAL_DOFS, SLEWING_DOFS

    dofs = RADIAL_DOFS if direction == "radial" else SLEWING_DOFS
    hook_only = res.operating_point.get("payload_mass", 1.0) == 0.0
    idx = [i for i in dofs if not (hook_only and i in HOOK_ONLY_FROZEN)]
    ix = np.ix_(idx, idx)
    return res.linear.K[ix], res.linear.M[ix]


def _det_ratio(K: np.ndarray, M: np.ndarray, w: float) -> float:
    """det(K - w^2 M) / det(K), eq. (54) normalised (= prod_i (1 - w^2 / w_i^2))."""
    s1, l1 = np.linalg.slogdet(K - w * w * M)
    s0, l0 = np.linalg.slogdet(K)
    return float(s1 * s0 * math.exp(l1 - l0))


def calibrate(
    params: CraneParameters,
    measurements: Sequence[FrequencyMeasurement],
    names: Sequence[str] = STIFFNESS_NAMES,
    bounds: tuple[float, float] = DEFAULT_BOUNDS,
    method: str = "frequency",
    x0: Sequence[float] | None = None,
    absolute_sigma: bool | None = None,
    default_rel_std: float = 0.01,
    sensitivity_tol: float = 1e-3,
    model_factory=None,
    loss: str = "linear",
    f_scale: float = 1.0,
    extra: Mapping[str, tuple[float, float, float]] | None = None,
    assignment: str = "kind",
) -> CalibrationResult:
    """Calibrate structural stiffness factors to measured frequencies (eq. 54).

    Parameters
    ----------
    params
        Nominal structure; the factors multiply its stiffnesses.
    measurements
        Structural frequencies (see :func:`structural_measurements`,
        :func:`campaign_measurements`); pendulum kinds are refused.
    names
        Stiffnesses to fit, among :data:`STIFFNESS_NAMES`.
    bounds
        ``(lower, upper)`` bounds of every factor.
    method
        ``"frequency"`` or ``"determinant"`` (see module docstring).
    x0
        Start factors (default 1).
    absolute_sigma
        Treat the measurements' ``std`` as known (default: True when every
        measurement has one). Measurements without ``std`` get
        ``default_rel_std * f``.
    sensitivity_tol
        Factors to which no measured frequency is sensitive (column norm of the
        unweighted relative sensitivities ``d ln f / d k`` below this fraction
        of the largest, e.g. no measured mode depends on them) are held at
        their start value with a ``UserWarning``.
    model_factory
        ``(params, operating point) -> CraneModel`` (default :class:`CraneModel`),
        e.g. a model with extensions (:func:`crane_env.model.extensions.model_factory`)
        for a joint calibration; ``"frequency"`` method only.
    extra
        Parameters of a model extension fitted jointly with the factors:
        ``name -> (start, lower, upper)``, fitted in their logarithm (positive,
        spanning decades). ``model_factory`` is then called as
        ``model_factory(params, operating point, {name: value})``. A mechanism that
        trades off with a stiffness (a slewing-gear spring in series with the
        tower's torsion) is only separated from it when both are fitted together;
        the covariance carries their correlation.
    assignment
        ``"kind"``: each measurement follows the model mode of the kind it was
        matched to at the start (continued by frequency where two modes veer);
        ``"nearest"``: at every evaluation it takes the nearest structural mode of
        its direction, so that a measurement handed to the wrong structural mode at
        a start far from the solution (a crane 20 % off its data sheet) moves to its
        own as the fit approaches it.
    loss, f_scale
        Loss of ``scipy.optimize.least_squares`` on the weighted residuals (default
        least squares; e.g. ``"soft_l1"`` with ``f_scale`` a few standard errors
        limits what a single mistaken estimate can pull). The covariance then uses
        the loss-weighted Jacobian (outliers down-weighted).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Unknown names, no measurements, or fewer measurements than factors to fit.
    """
    names = tuple(names)
    unknown = set(names) - set(STIFFNESS_NAMES)
    if unknown:
        raise CalibrationError(f"unknown stiffness name(s) {sorted(unknown)}; {STIFFNESS_NAMES}")
    if assignment not in ("kind", "nearest"):
        raise CalibrationError(f"assignment must be 'kind' or 'nearest', got {assignment!r}")
    if method not in ("frequency", "determinant"):
        raise CalibrationError(f"method must be 'frequency' or 'determinant', got {method!r}")
    factory = CraneModel if model_factory is None else model_factory
    if model_factory is not None and method != "frequency":
        raise CalibrationError("a model_factory needs method='frequency'")
    extra = dict(extra or {})
    if extra and model_factory is None:
        raise CalibrationError("extra parameters need a model_factory(params, op, extra)")
    x_names = tuple(extra)
    x_lo = np.log([extra[n][1] for n in x_names]) if extra else np.zeros(0)
    x_hi = np.log([extra[n][2] for n in x_names]) if extra else np.zeros(0)
    u = np.log([extra[n][0] for n in x_names]) if extra else np.zeros(0)
    u = np.clip(u, x_lo + 1e-9, x_hi - 1e-9)
    ext_factory = factory

    def with_extra(uu: np.ndarray):
        """The model factory at extension parameters ``exp(uu)``."""
        if not x_names:
            return ext_factory
        vals = {n: float(v) for n, v in zip(x_names, np.exp(uu), strict=True)}
        return lambda p, o: ext_factory(p, o, vals)

    factory = with_extra(u)
    meas = list(measurements)
    if not meas:
        raise CalibrationError("no measured structural frequencies to calibrate to")
    for m in meas:
        if m.kind is not None and m.kind not in STRUCTURAL_KINDS:
            raise CalibrationError(
                f"measurement {m.source or m.key()} is a {m.kind} mode: eq. (54) uses "
                "structural frequencies only"
            )
        if m.direction not in ("radial", "slewing"):
            raise CalibrationError(f"measurement {m.source}: unknown direction {m.direction!r}")
    if len(meas) < len(names):
        raise CalibrationError(
            f"{len(meas)} measured frequencies cannot determine {len(names)} stiffness factors "
            f"{list(names)}: measure more modes / operating points or fit fewer names"
        )
    lo, hi = map(float, bounds)
    if not 0 < lo < 1 < hi:
        raise CalibrationError(f"bounds must satisfy 0 < lower < 1 < upper, got {bounds}")
    k0 = np.ones(len(names)) if x0 is None else np.asarray(x0, dtype=float)
    k0 = np.clip(k0, lo * (1 + 1e-9), hi * (1 - 1e-9))
    f_meas = np.array([m.frequency for m in meas])
    has_std = np.array([np.isfinite(m.std) and m.std > 0 for m in meas])
    sig = np.where(has_std, [m.std for m in meas], default_rel_std * f_meas)
    if absolute_sigma is None:
        absolute_sigma = bool(has_std.all())
    keys = sorted({m.key() for m in meas})
    groups = {key: [j for j, m in enumerate(meas) if m.key() == key] for key in keys}

    # Mode identity per measurement, from the start values.
    p_start = _scaled(params, names, k0, {})
    kinds: list[tuple[int, str]] = []
    for _, js in groups.items():
        res = _modal(p_start, meas[js[0]], factory)
        for j in js:
            m = meas[j]
            kinds.append((j, m.kind or res.kinds[_nearest(res, m, STRUCTURAL_KINDS)]))
    kind_of = dict(kinds)
    scale = np.ones(len(meas))

    def update_scale(p: CraneParameters) -> None:
        """s_j = |prod over the other modes (1 - w_j^2 / w_i^2)| at parameters p."""
        for _, js in groups.items():
            res = _modal(p, meas[js[0]], factory)
            for j in js:
                K, M = _block(res, meas[j].direction)
                w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)
                w = 2 * np.pi * meas[j].frequency
                i_k = _nearest(res, meas[j], (kind_of[j],))
                near = int(np.argmin(np.abs(w2 - res.omega[i_k] ** 2)))
                scale[j] = abs(float(np.prod(1.0 - w * w / np.delete(w2, near))))

    if method == "determinant":
        update_scale(p_start)

    def model_freqs(p: CraneParameters) -> tuple[np.ndarray, list]:
        f = np.empty(len(meas))
        results = []
        for _, js in groups.items():
            res = _modal(p, meas[js[0]], factory)
            results.append((js, res))
            for j in js:
                i = (_nearest(res, meas[j], STRUCTURAL_KINDS) if assignment == "nearest"
                     else _continued(res, meas[j], kind_of[j]))  # fmt: skip
                f[j] = res.frequency_hz[i]
        return f, results

    def residual(k: np.ndarray, free: np.ndarray, kfix: np.ndarray) -> np.ndarray:
        nonlocal factory
        kk = kfix.copy()
        nk = int(free.sum())
        kk[free] = k[:nk]
        p = _scaled(params, names, kk, {})
        if method == "frequency":
            if x_names:
                factory = with_extra(k[nk:] if len(k) > nk else u)
            f, _ = model_freqs(p)
            return (f - f_meas) / sig
        r = np.empty(len(meas))
        for _, js in groups.items():
            res = _modal(p, meas[js[0]], factory)
            for j in js:
                K, M = _block(res, meas[j].direction)
                r[j] = _det_ratio(K, M, 2 * np.pi * meas[j].frequency) / scale[j]
        # r ~ 2 df / f near the solution: weight like the frequency residual
        return r * f_meas / (2.0 * sig)

    all_free = np.ones(len(names), dtype=bool)
    # Sensitivity check at the start: hold factors nothing depends on.
    # unweighted relative sensitivities d ln f / d k: with the weights, a factor that only a
    # loosely measured mode depends on would look insensitive next to precise estimates of
    # other modes (standard errors in one campaign span 1e-6 to 1e-2 Hz)
    J0 = _jac(lambda k: residual(k, all_free, k0), k0) * (sig / f_meas)[:, None]
    col = np.linalg.norm(J0, axis=0)
    insensitive = col < sensitivity_tol * max(col.max(), 1e-300)
    fixed_names = tuple(n for n, b in zip(names, insensitive, strict=True) if b)
    if fixed_names:
        warnings.warn(
            f"calibration: no measured frequency depends on {list(fixed_names)}; held at their "
            "start values", stacklevel=2,
        )  # fmt: skip
    free = ~insensitive
    if not free.any():
        raise CalibrationError("no stiffness factor influences the measured frequencies")
    if free.sum() > len(meas):
        raise CalibrationError(
            f"{len(meas)} measured frequencies cannot determine {int(free.sum())} factors"
        )
    k = k0.copy()
    nx = len(x_names)
    lo_v = np.r_[np.full(int(free.sum()), lo), x_lo]
    hi_v = np.r_[np.full(int(free.sum()), hi), x_hi]
    # The determinant form is re-solved with the scale s_j updated at the solution (the
    # other modes move with the stiffnesses), so that r_j ~ 2 df / f holds where it counts.
    for _ in range(3 if method == "determinant" else 1):
        sol = least_squares(
            residual, np.r_[k[free], u], args=(free, k0), bounds=(lo_v, hi_v), method="trf",
            x_scale=1.0, diff_step=1e-5, xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=200,
            loss=loss, f_scale=f_scale,
        )  # fmt: skip
        nk = int(free.sum())
        moved = np.max(np.abs(sol.x[:nk] - k[free]))
        k[free] = sol.x[:nk]
        u = sol.x[nk:]
        if method == "determinant":
            update_scale(_scaled(params, names, k, {}))
            if moved < 1e-6:
                break
    if method == "determinant":  # Jacobian with the final scale
        sol.jac = _jac(lambda kk: residual(kk, free, k0), k[free])
        sol.fun = residual(k[free], free, k0)
    J = sol.jac
    n, p = len(meas), int(free.sum()) + nx
    rss = float(sol.fun @ sol.fun)
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(J.T @ J)
    if not absolute_sigma:
        cov = cov * (rss / max(1, n - p))
    std_all = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    std, std_u = std_all[: p - nx], std_all[p - nx :]
    fit_names = [nm for nm, b in zip(names, free, strict=True) if b]
    ci = {nm: (max(lo, float(k[i] - 1.959964 * s)), min(hi, float(k[i] + 1.959964 * s)))
          for nm, i, s in zip(fit_names, np.flatnonzero(free), std, strict=True)}  # fmt: skip
    x_val = {n: float(v) for n, v in zip(x_names, np.exp(u), strict=True)}
    x_ci = {n: (float(np.exp(max(x_lo[i], u[i] - min(1.959964 * std_u[i], 50.0)))),
                float(np.exp(min(x_hi[i], u[i] + min(1.959964 * std_u[i], 50.0)))))
            for i, n in enumerate(x_names)}  # fmt: skip
    p_cal = _scaled(params, names, k, {})
    factory = with_extra(u)
    f_model, _ = model_freqs(p_cal)
    return CalibrationResult(
        params=p_cal,
        factors={nm: float(v) for nm, v in zip(names, k, strict=True)},
        ci95=ci,
        std={nm: float(s) for nm, s in zip(fit_names, std, strict=True)},
        fixed=fixed_names,
        residuals=np.asarray(sol.fun),
        frequency_residuals=f_model - f_meas,
        measurements=[_replace(m, kind=kind_of[j]) for j, m in enumerate(meas)],
        method=method,
        cost=float(0.5 * sol.fun @ sol.fun),
        success=bool(sol.success),
        message=str(sol.message),
        covariance=cov,
        jacobian=J,
        extra=x_val,
        extra_ci95=x_ci,
        names_fitted=(*fit_names, *x_names),
    )


def _jac(fun, k: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Forward-difference Jacobian (relative step ``h``)."""
    f0 = fun(k)
    J = np.empty((len(f0), len(k)))
    for i in range(len(k)):
        kp = k.copy()
        kp[i] += h * max(abs(k[i]), 1.0)
        J[:, i] = (fun(kp) - f0) / (kp[i] - k[i])
    return J


def synthetic_measurements(
    params: CraneParameters,
    points: Sequence[dict],
    factors: dict[str, float] | None = None,
    rel_noise: float = 0.0,
    seed: int = 0,
    kinds: Sequence[str] = STRUCTURAL_KINDS,
) -> list[FrequencyMeasurement]:
    """Model structural frequencies at operating points, for tests and studies.

    ``points``: dicts with ``payload_mass, hook_mass, sling_length, rope_length,
    trolley_position``; ``factors`` scale the true stiffnesses; ``rel_noise``
    adds Gaussian noise of that relative standard deviation (also the ``std``).
    """
    rng = np.random.default_rng(seed)
    p = params.scaled(**(factors or {}))
    out = []
    for pt in points:
        m0 = FrequencyMeasurement(
            pt["payload_mass"],
            pt["hook_mass"],
            pt["sling_length"],
            pt["rope_length"],
            pt["trolley_position"],
            "radial",
            1.0,
        )
        res = _modal(p, m0)
        for i in range(res.n_modes):
            if res.kinds[i] not in kinds:
                continue
            f = float(res.frequency_hz[i])
            noisy = f * (1.0 + rel_noise * rng.normal()) if rel_noise > 0 else f
            out.append(_replace(m0, direction=res.directions[i], frequency=noisy,
                                std=f * rel_noise if rel_noise > 0 else math.nan,
                                kind=res.kinds[i], source="synthetic"))  # fmt: skip
    return out


__all__ = [
    "FrequencyMeasurement", "CalibrationResult", "CalibrationError", "calibrate",
    "structural_measurements", "campaign_measurements", "synthetic_measurements",
    "structural_matches",
    "STIFFNESS_NAMES", "DEFAULT_BOUNDS",
]  # fmt: skip
