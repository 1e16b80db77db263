"""The diagnosis' outputs: the Markdown validation note, the figures, report.json.

:func:`write_outputs` writes what ``crane-env identify`` asks for, each file
atomically (:mod:`crane_env.util.atomic`); :func:`markdown_report` and
:func:`write_plots` are its parts.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from crane_env.model.extensions import REGISTRY
from crane_env.sysid.diagnosis import IdentifyResult
from crane_env.sysid.terms import (
    DAMPING_FLOOR_ABS,
    DAMPING_FLOOR_REL,
    DIAG_GATE,
    FREQ_FLOOR,
    MATCH_GATE,
    REPLAY_FLOOR,
    SIGNIFICANCE,
)
from crane_env.util.atomic import atomic_write_bytes, atomic_write_text


def markdown_report(res: IdentifyResult) -> str:
    """The validation note (Markdown) of a diagnosis."""
    r = res.report
    b = r["base"]
    dg = res.diagnosis
    L = [f"# Model validation note: {Path(b['campaign'] or 'campaign').name}", ""]
    verdict_text = {
        "none": "The calibrated base model explains the measurements within their uncertainty; "
        "no model extension improves the prediction of held-out experiments significantly.",
        "explained": "The base model misses effects that the measurements show; the extended "
        "model below explains the held-out experiments within their uncertainty.",
        "unexplained": "The measurements disagree with the model beyond their uncertainty, and "
        "no available extension removes the disagreement. Treat the model as not validated.",
    }[r["verdict"]]
    L += [f"**Verdict: {r['verdict']}.** {verdict_text}", ""]
    ho = b["held_out"]
    L += ["## Data", "",
          f"{b['n_experiments']} experiments; calibration split "
          f"{len(b['split']['calibration'])}, held-out split {len(b['split']['held_out'])} "
          "(ids sorted, taken alternately).", ""]  # fmt: skip
    L += ["## Base model", ""]
    cal = b["calibration"]
    if cal is not None:
        L += ["Stiffness factors calibrated by eq. (54) on the calibration split:", "",
              "| stiffness | factor | 95 % CI |", "|---|---|---|"]  # fmt: skip
        for n, d in cal["factors"].items():
            ci = d.get("ci95")
            L.append(f"| {n} | {d['value']:.4f} | "
                     + (f"{ci[0]:.4f} to {ci[1]:.4f} |" if ci else "held |"))  # fmt: skip
        L.append("")
    else:
        L += ["No calibration was possible; nominal stiffnesses are used.", ""]
    L += ["### What the base model gets wrong", "",
          "Frequency error per mode (measured minus model, relative) and the slope of the error "
          "against payload [1/kg], trolley position [1/m] and rope length [1/m]; damping ratios "
          "identified (weighted mean) against the base model's zero damping:", "",
          f"(n: matched within {100 * DIAG_GATE:.0f} %, scored: within {100 * MATCH_GATE:.0f} % "
          "and recovered from the model's own replay; the others are listed, not scored)", "",
          "| direction | mode | n (scored) | rms error | max error | slope payload | "
          "slope trolley | slope rope | measured damping |",
          "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for m in b["modes"]:
        s = m["slopes"]

        def fmt(v):
            return f"{v:.2e}" if v is not None else "-"

        L.append(f"| {m['direction']} | {m['kind']} | {m['n']} ({m['n_scored']}) | "
                 f"{100 * m['rms_relative_error']:.2f} % | "
                 f"{100 * m['max_abs_relative_error']:.2f} % | {fmt(s.get('payload'))} | "
                 f"{fmt(s.get('trolley'))} | {fmt(s.get('rope'))} | "
                 f"{m['mean_measured_damping']:.4f} |")  # fmt: skip
    L.append("")
    if b["replay_nrmse"]:
        L += ["Time-domain replay (each experiment simulated with its own drive motion), mean "
              "normalised RMS error per channel group:", "",
              "| group | NRMSE |", "|---|---|"]  # fmt: skip
        L += [f"| {g} | {v:.3f} |" for g, v in b["replay_nrmse"].items()]
        L.append("")
    L += [f"On the held-out split the base model's normalised error is {ho['error']:.3g} over "
          f"{ho['n_terms']} comparisons (chi2 {ho['chi2']:.1f}; the measurement uncertainty "
          f"explains up to {ho['chi2_limit']:.1f} at {100 * SIGNIFICANCE:.1f} %).", ""]  # fmt: skip
    L += ["## Candidate causes", "",
          "| effect | on top of | parameters | held-out error before -> after | gain | dAIC | "
          "dBIC | accepted |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in b["candidates"]:
        on = ", ".join(c["on_top_of"]) or "base"
        if not c["applicable"]:
            L.append(f"| {c['effect']} | {on} | not applicable: {c['reason']} | | | | | no |")
            continue
        pv = ", ".join(f"{n} = {v:.4g}" for n, v in c["values"].items())
        h = c["held_out"]
        if h is None:
            L.append(f"| {c['effect']} | {on} | {pv} | not scored: {c['reason']} | | "
                     f"{c['delta_aic']:.1f} | {c['delta_bic']:.1f} | no |")  # fmt: skip
            continue
        L.append(f"| {c['effect']} | {on} | {pv} | {h['before']:.3g} -> {h['after']:.3g} | "
                 f"{100 * h['relative_gain']:.1f} % | {c['delta_aic']:.1f} | "
                 f"{c['delta_bic']:.1f} | {'yes' if c['significant'] else 'no'} |")  # fmt: skip
    L.append("")
    for n in b["unavailable_extensions"]:
        L.append(f"- `{n}`: not tested (needs extra degrees of freedom in the derivation).")
    L.append("")
    L += ["## Findings", ""]
    if r.get("partial"):
        L += ["No cause named with confidence: the extended model still misses the data. "
              "These extensions lowered the held-out misfit without explaining it (treat "
              "them as leads, not as the cause):", ""]
        for f in r["partial"]:
            h = f["held_out"]
            main = REGISTRY[f["effect"]].main_parameter
            L.append(f"- `{f['effect']}` ({main} = {f['parameters'][main]['value']:.4g}): "
                     f"held-out error {h['before']:.3g} -> {h['after']:.3g}")
        L.append("")
    elif not r["findings"]:
        L += [
            "No cause named."
            + (
                " The residual is within the measurement uncertainty."
                if r["verdict"] == "none"
                else " The residual stays above the uncertainty."
            ),
            "",
        ]
    for f in r["findings"]:
        ext = REGISTRY[f["effect"]]
        L += [f"### {f['effect']}", "", f["evidence"] + ".", "",
              "| parameter | value | 95 % CI | unit |", "|---|---|---|---|"]  # fmt: skip
        for p in ext.parameters:
            d = f["parameters"][p.name]
            L.append(f"| {p.name} | {d['value']:.4g} | {d['ci95'][0]:.4g} to "
                     f"{d['ci95'][1]:.4g} | {p.unit} |")  # fmt: skip
        h = f["held_out"]
        L += ["", f"Gain on the held-out split: {100 * h['relative_gain']:.1f} % "
              f"({h['before']:.3g} -> {h['after']:.3g}).", ""]  # fmt: skip
        L += tradeoff_lines(f, ext.main_parameter)
    if r["findings"] or r.get("partial"):
        L += [
            f"Extended model on the held-out split: normalised error {ho['final_error']:.3g} "
            f"(chi2 {ho['final_chi2']:.1f} over {ho['final_n_terms']} comparisons, limit "
            f"{ho['final_chi2_limit']:.1f}).",
            "",
        ]
    if b["notes"]:
        L += ["## Notes", ""] + [f"- {n}" for n in b["notes"]] + [""]
    L += [f"_Diagnosis time {res.seconds:.1f} s; floors: frequency {100 * FREQ_FLOOR:.1f} %, "
          f"damping {DAMPING_FLOOR_ABS:g} + {100 * DAMPING_FLOOR_REL:.0f} %, replay "
          f"{100 * REPLAY_FLOOR:.0f} %._", ""]  # fmt: skip
    del dg
    return "\n".join(L)


def tradeoff_lines(f: dict, main: str) -> list[str]:
    """Markdown of a frequency extension's joint stiffnesses and trade-off profile."""
    prof = f.get("profile") or []
    if not prof:
        return []
    names = list(prof[-1]["factors"]) or list(prof[0]["factors"])
    corr = f.get("correlation", {})
    strong = [f"{n} ({corr[n]:+.2f})" for n in names if abs(corr.get(n, 0.0)) >= 0.5]
    L = ["Stiffness factor or mechanism: the factors re-calibrated (eq. 54) with "
         f"{main} held at multiples of its fitted value, and the calibration split's "
         "frequency chi-square; the last row is the base model, whose factors absorb what "
         "they can." + (f" {main} correlates with " + ", ".join(strong) + "."
                        if strong else ""),
         "", f"| {main} | " + " | ".join(names) + " | chi2 |",
         "|---" * (len(names) + 2) + "|"]  # fmt: skip
    for r in prof:
        v = "base model" if r.get(main) is None else f"{r[main]:.4g}"
        cells = [f"{r['factors'][n]:.4f}" if n in r["factors"] else "-" for n in names]
        L.append(f"| {v} | " + " | ".join(cells) + f" | {r['chi2']:.1f} |")
    return L + [""]


def write_plots(res: IdentifyResult, directory: str | os.PathLike) -> list[Path]:
    """Frequency-error (Fig. 3/4 style) and damping figures, and one figure per experiment
    (:mod:`crane_env.sysid.figures`: spectra with the model's modes, replays); PNG, atomic."""
    from crane_env.modal.plots import pyplot

    plt = pyplot()
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    dg = res.diagnosis
    terms = [t for ed in dg.exps.values() for t in ed.terms]
    written = []

    def save(fig, name):
        p = out_dir / name
        buf = io.BytesIO()
        fig.savefig(buf, dpi=110, format="png")
        atomic_write_bytes(p, buf.getvalue())
        plt.close(fig)
        written.append(p)

    kinds = sorted({t.kind for t in terms})
    colour = {k: f"C{i}" for i, k in enumerate(kinds)}
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), squeeze=False)
    for i, d in enumerate(("radial", "slewing")):
        for j, (var, label) in enumerate((("payload", "payload mass [kg]"),
                                          ("trolley", "trolley position [m]"),
                                          ("rope", "rope length [m]"))):  # fmt: skip
            ax = axes[i, j]
            for k in kinds:
                ts = [t for t in terms if t.direction == d and t.kind == k]
                if not ts:
                    continue
                ax.errorbar([getattr(t, var) for t in ts], [100 * t.rel_error for t in ts],
                            yerr=[200 * t.f_std / t.f_model for t in ts], fmt="s", ms=4,
                            color=colour[k], label=k)  # fmt: skip
            ax.axhspan(-100 * FREQ_FLOOR, 100 * FREQ_FLOOR, color="0.9")
            ax.axhline(0.0, color="0.5", lw=0.8)
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel(f"{d}: f_meas / f_model - 1 [%]", fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0 and any(t.direction == d for t in terms):
                ax.legend(fontsize=6)
    fig.suptitle("Frequency error of the calibrated base model (grey band: 0.3 % floor)")
    fig.tight_layout()
    save(fig, "frequency_errors.png")

    # Fig. 4 style: frequencies over the trolley position at the commonest payload and rope
    try:
        from crane_env.modal.plots import plot_sweep
        from crane_env.modal.sweeps import sweep
        from crane_env.sysid.frequencies import FrequencyTable

        pts = {(t.payload, t.rope) for t in terms}
        if pts:
            m, l = max(pts, key=lambda p: sum((t.payload, t.rope) == p for t in terms))
            sel = [t for t in terms if (t.payload, t.rope) == (m, l)]
            e0 = dg.exps[sel[0].exp_id].exp
            tab = FrequencyTable(
                "measured", np.array([t.payload for t in sel]),
                np.full(len(sel), e0.hook_mass), np.array([t.rope for t in sel]),
                np.full(len(sel), e0.sling_length), np.array([t.trolley for t in sel]),
                tuple(t.direction for t in sel), np.array([t.f_meas for t in sel]),
                np.array([t.z_meas for t in sel]), tuple(range(len(sel))),
            )  # fmt: skip
            tr = dg.params.trolley
            xs = np.linspace(tr.min_position, tr.max_position, 30)
            sw = sweep(dg.params, m, xs, l, e0.hook_mass, e0.sling_length)
            fig = plot_sweep(sw, tab, g=dg.params.g)
            save(fig, "figure4_trolley.png")
    except Exception as exc:  # pragma: no cover - a figure must not fail the diagnosis
        dg.notes.append(f"figure4_trolley.png not drawn: {exc}")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k in kinds:
        ts = [t for t in terms if t.kind == k]
        ax.errorbar([t.f_meas for t in ts], [t.z_meas for t in ts],
                    yerr=[2 * t.z_std for t in ts], fmt="o", ms=4, color=colour[k],
                    label=f"measured {k}")  # fmt: skip
        ax.plot([t.f_model for t in ts], [t.zeta_model(res.effects) for t in ts], "x",
                color=colour[k], ms=7)  # fmt: skip
    ax.axhline(0.0, color="0.5", lw=0.8, label="base model")
    ax.set_xscale("log")
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_ylabel("damping ratio [-]")
    ax.set_title("Damping: measured (2 sigma) and extended model (x)", fontsize=10)
    ax.legend(fontsize=6)
    fig.tight_layout()
    save(fig, "damping.png")

    from crane_env.sysid.figures import write_experiment_figures

    written += write_experiment_figures(res, out_dir, plt)
    return written


def write_outputs(res: IdentifyResult, json_path: str | os.PathLike | None = None,
                  report_path: str | os.PathLike | None = None,
                  plots_dir: str | os.PathLike | None = None) -> None:  # fmt: skip
    """Write report.json, report.md and the figures (each file atomically)."""
    if plots_dir is not None:
        write_plots(res, plots_dir)
    if json_path is not None:
        atomic_write_text(json_path, json.dumps(res.report, indent=2, allow_nan=False) + "\n")
    if report_path is not None:
        atomic_write_text(report_path, markdown_report(res))


__all__ = ["markdown_report", "tradeoff_lines", "write_plots", "write_outputs"]
