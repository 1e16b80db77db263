"""The diagnosis' choice: held-out scoring, greedy selection of extensions, verdict.

:func:`select` fits every remaining extension on the calibration split
(:func:`crane_env.sysid.fitting.fit`), scores it on the held-out split and
accepts the best significant one, then tries the others on top of it;
:func:`verdict` compares the final held-out chi-square with its quantile;
:func:`finding_entry` and :func:`base_summary` are the report's parts. The
criteria are described in :mod:`crane_env.sysid.diagnosis`.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np

from crane_env.model.extensions import REGISTRY, get_extension
from crane_env.sysid.fitting import fit
from crane_env.sysid.state import DiagnosisState
from crane_env.sysid.terms import (
    DAMPING_FLOOR_ABS,
    MIN_GAIN,
    SIGNIFICANCE,
    UNEXPLAINED_FACTOR,
    ModalTerm,
    chi2,
    dof_effects,
)
from crane_env.util.threads import blas_threads


def select(dg: DiagnosisState) -> tuple[list[dict], dict, list[dict]]:
    """Greedy forward selection; returns findings, final effects and all candidates."""
    from scipy.stats import chi2 as chi2_dist

    held = dg.split["held_out"]
    effects: dict = {}
    findings, candidates = [], []
    remaining = list(dg.extensions)
    #: frequency fits by (name, DOF effects held): an accepted damping or drive effect
    #: leaves them unchanged, so the next round reuses them
    freq_fits: dict[tuple[str, str], tuple] = {}

    def freq_key(name: str) -> tuple[str, str] | None:
        if get_extension(name).affects != "frequencies":
            return None
        return name, json.dumps(dof_effects(effects), sort_keys=True)

    while remaining:
        dg.prefetch_replays([(eid, effects) for eid in held])
        c0, n0 = chi2(dg.terms(held, effects))
        round_c = []
        todo = [n for n in remaining if freq_key(n) not in freq_fits]
        new = dict(zip(todo, dg.map(fit_task, [(n, effects) for n in todo], "fit"),
                       strict=True))  # fmt: skip
        fits = []
        for name in remaining:  # joint calibrations of the fits
            key = freq_key(name)
            if name in new:
                f = new[name]
                j = None if f is None else f.pop("_joint", None)
                if j is not None and dg.fans_out:  # tokens drawn in task copies collide
                    j = (j[0], dg.new_token())
                if key is not None:
                    freq_fits[key] = (copy.deepcopy(f), j)
            else:
                f, j = freq_fits[key]
                f = copy.deepcopy(f)
            fits.append(f)
            if j is None:
                dg.joint_fits.pop(name, None)
            else:
                dg.joint_fits[name] = j
        dg.prefetch_replays([(eid, {**effects, f["effect"]: f["values"]})
                               for f in fits if f is not None for eid in held])  # fmt: skip
        for name, f in zip(remaining, fits, strict=True):
            if f is None:
                candidates.append({"effect": name, "on_top_of": sorted(effects),
                                   "applicable": False,
                                   "reason": f"needs columns {list(get_extension(name).needs)}"
                                   " in the calibration split"})  # fmt: skip
                continue
            if f["delta_bic"] >= 0:  # cannot be accepted: not scored on the held-out split
                f.update({"on_top_of": sorted(effects), "applicable": True,
                          "held_out": None, "significant": False,
                          "reason": "no calibration gain (dBIC >= 0)"})  # fmt: skip
                candidates.append(f)
                continue
            eff = {**effects, name: f["values"]}
            c0_, n0_ = c0, n0
            if get_extension(name).affects == "frequencies":  # common universe
                t0 = dg.terms(held, effects)
                pj = dg.joint_fits.get(name, (dg.params, dg.params_token))
                keys = {eid: dg.universe(eid, [effects]) for eid in held}
                with dg.using(*pj):
                    t1 = dg.terms(held, eff)
                    t0j = dg.terms(held, effects)
                    for eid in held:
                        keys[eid] = sorted(set(keys[eid]) | set(dg.matched(eid, eff))
                                           | set(dg.matched(eid, effects)))  # fmt: skip
                    t1["frequency"] = np.array([dg.freq_residual(eid, k, eff)
                                                for eid in held for k in keys[eid]])
                    t0j["frequency"] = np.array([dg.freq_residual(eid, k, effects)
                                                 for eid in held for k in keys[eid]])
                t0["frequency"] = np.array([dg.freq_residual(eid, k, effects)
                                            for eid in held for k in keys[eid]])
                # the null is the better of the base calibration and the joint
                # stiffnesses without the mechanism: only the mechanism's gain counts
                c0_, n0_ = min(chi2(t0), chi2(t0j))
            else:
                t1 = dg.terms(held, eff)
            c1, n1 = chi2(t1)
            e0_ = math.sqrt(c0_ / max(n0_, 1))
            e1 = math.sqrt(c1 / max(n1, 1))
            thr = float(chi2_dist.ppf(SIGNIFICANCE, f["k"]))
            gain = (e0_ - e1) / e0_ if e0_ > 0 else 0.0
            ok = (c0_ - c1) > thr and f["delta_bic"] < 0 and gain > MIN_GAIN
            f.update({
                "on_top_of": sorted(effects), "applicable": True,
                "held_out": {"before": e0_, "after": e1, "relative_gain": gain,
                             "chi2_before": c0_, "chi2_after": c1, "n_terms": n1,
                             "threshold_delta_chi2": thr},
                "significant": bool(ok),
            })  # fmt: skip
            candidates.append(f)
            round_c.append(f)
        best = [f for f in round_c if f["significant"]]
        if not best:
            break
        b = min(best, key=lambda f: (f["held_out"]["chi2_after"], f["delta_bic"]))
        effects = {**effects, b["effect"]: b["values"]}
        if b["effect"] in dg.joint_fits:  # the joint calibration becomes the diagnosis'
            dg.params, dg.params_token = dg.joint_fits.pop(b["effect"])
            dg.notes.append(f"{b['effect']}: stiffnesses re-calibrated (eq. 54) with it")
        findings.append(b)
        remaining.remove(b["effect"])
    return findings, effects, candidates


def base_summary(dg: DiagnosisState) -> dict:
    """Errors of the calibrated base model on every experiment."""
    by: dict[tuple[str, str], list[ModalTerm]] = {}
    for ed in dg.exps.values():
        for t in ed.terms:
            by.setdefault((t.direction, t.kind), []).append(t)
    freq = []
    for (d, k), ts in sorted(by.items()):
        rel = np.array([t.rel_error for t in ts])
        z = np.array([t.z_meas for t in ts])
        zs = np.array([max(t.z_std, 1e-12) for t in ts])
        w = 1.0 / (zs**2 + DAMPING_FLOOR_ABS**2)
        row = {"direction": d, "kind": k, "n": len(ts), "n_scored": sum(t.scored for t in ts),
               "rms_relative_error": float(np.sqrt(np.mean(rel**2))),
               "max_abs_relative_error": float(np.max(np.abs(rel))),
               "mean_measured_damping": float(np.sum(w * z) / np.sum(w)),
               "mean_model_damping": 0.0, "slopes": {}}  # fmt: skip
        for var in ("payload", "trolley", "rope"):
            x = np.array([getattr(t, var) for t in ts])
            if np.unique(np.round(x, 6)).size >= 2:
                A = np.column_stack([np.ones_like(x), x - x.mean()])
                coef, *_ = np.linalg.lstsq(A, rel, rcond=None)
                row["slopes"][var] = float(coef[1])
        freq.append(row)
    replay = {}
    per_exp = {}
    for eid, ed in dg.exps.items():
        rep = dg.replay(eid, {}) if ed.replayable else None
        if rep is not None and rep.nrmse:
            per_exp[eid] = {"nrmse": rep.nrmse, "z": rep.z}
            for g, v in rep.nrmse.items():
                replay.setdefault(g, []).append(v)
    out = {
        "calibration": dg.calibration.to_dict() if dg.calibration is not None else None,
        "modes": freq,
        "replay_nrmse": {g: float(np.mean(v)) for g, v in replay.items()},
        "replay_per_experiment": per_exp,
    }
    return out


def verdict(dg: DiagnosisState, findings: list[dict], c0: float, n0: int,
            c1: float, n1: int | None = None) -> tuple[str, float]:  # fmt: skip
    """Verdict of the diagnosis and the held-out chi-square limit.

    ``c0`` over ``n0`` terms: the base model's held-out chi-square; ``c1`` over
    ``n1`` terms (default ``n0``): the final model's (a model with new degrees of
    freedom is scored over more estimates: those it matches as well). With ``Q(n)``
    the ``SIGNIFICANCE`` quantile of chi-square(n): ``none`` without findings and
    ``c0 <= UNEXPLAINED_FACTOR Q(n0)`` (a note in ``dg.notes`` flags ``c0 > Q(n0)``
    as marginal), ``explained`` with findings and ``c1 <= UNEXPLAINED_FACTOR Q(n1)``,
    else ``unexplained``. Returns ``(verdict, Q(n0))``.
    """
    from scipy.stats import chi2 as chi2_dist

    limit = float(chi2_dist.ppf(SIGNIFICANCE, n0))
    if not findings:
        out = "none" if c0 <= UNEXPLAINED_FACTOR * limit else "unexplained"
        if out == "none" and c0 > limit:
            dg.notes.append(
                f"marginal: held-out chi2 {c0:.1f} exceeds the {100 * SIGNIFICANCE:.1f} % "
                f"quantile {limit:.1f} but not {UNEXPLAINED_FACTOR} times it"
            )
    else:
        limit1 = float(chi2_dist.ppf(SIGNIFICANCE, n0 if n1 is None else n1))
        out = "explained" if c1 <= UNEXPLAINED_FACTOR * limit1 else "unexplained"
    return out, limit


def finding_entry(dg: DiagnosisState, f: dict) -> dict:
    """The report's entry of an accepted candidate ``f``: parameters, gain, evidence text."""
    ext = REGISTRY[f["effect"]]
    params = {n: {"value": f["values"][n], "ci95": f["ci95"][n]} for n in f["values"]}
    ho = f["held_out"]
    main = ext.main_parameter
    evidence = (
        f"{ext.description}: {main} = {f['values'][main]:.4g} (95 % CI "
        f"{f['ci95'][main][0]:.4g} to {f['ci95'][main][1]:.4g} {ext.parameters[0].unit}) "
        f"fitted on {len(dg.split['calibration'])} calibration experiments "
        f"(chi2 {f['calibration_chi2']['before']:.1f} -> {f['calibration_chi2']['after']:.1f}"
        f", dAIC {f['delta_aic']:.1f}, dBIC {f['delta_bic']:.1f}); on "
        f"{len(dg.split['held_out'])} held-out experiments the normalised error falls from "
        f"{ho['before']:.3g} to {ho['after']:.3g} (chi2 {ho['chi2_before']:.1f} -> "
        f"{ho['chi2_after']:.1f}, threshold {ho['threshold_delta_chi2']:.1f})"
    )
    out = {
        "effect": f["effect"], "parameters": params,
        "held_out": {"before": ho["before"], "after": ho["after"],
                     "relative_gain": ho["relative_gain"]},
        "evidence": evidence,
    }  # fmt: skip
    if "joint_calibration" in f:  # the stiffnesses fitted with it, and what trades off
        out["joint_calibration"] = f["joint_calibration"]
        out["correlation"] = f.get("correlation", {})
        out["profile"] = f.get("profile", [])
    return out


# ======================================================= fan-out task
def fit_task(dg: DiagnosisState, job: tuple[str, dict]) -> dict | None:
    """One Ray task of :func:`select`: fit extension ``name`` with ``fixed`` held."""
    name, fixed = job
    with blas_threads(dg.threads):
        return fit(dg, name, fixed)


__all__ = ["select", "base_summary", "verdict", "finding_entry", "fit_task"]
