"""Per-experiment figures of a diagnosis: the measured spectra with the model's modes
marked, and the replays overlaid on the record.

:func:`experiment_figure` draws one experiment: per direction (radial, slewing)
the amplitude spectrum of the free-vibration window (every channel of the
direction, each scaled to its own peak, summed), with the natural frequencies of
the calibrated base model and of the extended model (the accepted extensions
with their joint stiffnesses) marked; beside them the replay of the strongest
gyro channel of each IMU, measured against base and extended model. It is what
an engineer looks at first: which peak the model misses, and whether the
extension puts a mode on it. :func:`write_experiment_figures` writes one PNG per
experiment (called by :func:`crane_env.sysid.report.write_plots`).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from crane_env.util.atomic import atomic_write_bytes

#: Channels whose replay is drawn, one per IMU (the strongest of each group).
REPLAY_SHOWN = ("jib_gyro", "tower_gyro")


def _model_modes(dg, eid: str, effects: dict, params) -> list[tuple[float, str, str]]:
    """``(frequency [Hz], direction, kind)`` of the model with ``effects`` at the window."""
    from crane_env.sysid.estimation import modal_at_window
    from crane_env.sysid.terms import dof_effects

    res = modal_at_window(params, dg.exps[eid].exp, dof_effects(effects))
    return [(float(f), d, k) for f, d, k in zip(res.frequency_hz, res.directions, res.kinds,
                                                strict=True)]  # fmt: skip


def direction_spectrum(exp, direction: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Summed peak-normalised amplitude spectra of a direction's channels in the free window."""
    from crane_env.sysid.estimators import free_window
    from crane_env.sysid.spectral import fft_spectrum
    from crane_env.sysid.terms import direction_channels

    win = free_window(exp)
    if win.stop - win.start < 16:
        return None
    fs = 1.0 / exp.nominal_dt
    total, freq = None, None
    for c in direction_channels(exp, direction):
        if not exp.has(c):
            continue
        f, a = fft_spectrum(exp.column(c)[win], fs)
        a = a / max(float(a[f > 0.05].max()) if np.any(f > 0.05) else 1.0, 1e-300)
        total = a if total is None else total + a
        freq = f
    return None if total is None else (freq, total)


def experiment_figure(res, eid: str, plt):
    """The figure of one experiment (module docstring); ``res`` an ``IdentifyResult``."""
    dg = res.diagnosis
    e = dg.exps[eid].exp
    base_params = dg.calibration.params if dg.calibration is not None else dg.nominal
    base = _model_modes(dg, eid, {}, base_params)
    ext = _model_modes(dg, eid, res.effects, dg.params) if res.effects else None
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), squeeze=False)
    fmax = 0.45 / e.nominal_dt
    for i, d in enumerate(("radial", "slewing")):
        ax = axes[i, 0]
        sp = direction_spectrum(e, d)
        if sp is not None:
            f, a = sp
            keep = (f > 0.02) & (f < fmax)
            ax.semilogy(f[keep], a[keep], color="0.25", lw=0.8, label="measured")
        for fm, dm, k in base:
            if dm == d and fm < fmax:
                ax.axvline(fm, color="C0", ls="--", lw=0.9)
                ax.text(fm, 1.0, k, rotation=90, fontsize=6, color="C0", va="top")
        if ext is not None:
            for fm, dm, _ in ext:
                if dm == d and fm < fmax:
                    ax.axvline(fm, color="C3", ls=":", lw=1.2)
        ax.set_xscale("log")
        ax.set_ylabel(f"{d}: amplitude / peak [-]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"{d} spectrum of the free window; base model (dashed)"
                     + (", extended (dotted)" if ext is not None else ""), fontsize=8)
    axes[1, 0].set_xlabel("frequency [Hz]", fontsize=8)
    rep_b = rep_x = None
    if dg.exps[eid].replayable:
        with dg.using(base_params, 0):
            rep_b = dg.replay(eid, {})
        rep_x = dg.replay(eid, res.effects) if res.effects else None
    for i, g in enumerate(REPLAY_SHOWN):
        ax = axes[i, 1]
        if rep_b is None or not rep_b.signals:
            ax.text(0.5, 0.5, "not replayed (initial disturbance unknown)" if not
                    dg.exps[eid].replayable else "replay failed", ha="center",
                    transform=ax.transAxes, fontsize=8)  # fmt: skip
            continue
        from crane_env.sysid.terms import REPLAY_GROUPS

        chans = [c for c in REPLAY_GROUPS[g] if e.has(c) and c in rep_b.signals]
        if not chans:
            continue
        c = max(chans, key=lambda c: np.std(e.column(c)))
        y = e.column(c)
        ax.plot(e.t, y, color="0.3", lw=0.7, label="measured")
        ax.plot(e.t, rep_b.signals[c] + float(np.mean(y - rep_b.signals[c])), color="C0",
                lw=0.9, label="base model")  # fmt: skip
        if rep_x is not None and rep_x.signals and c in rep_x.signals:
            ax.plot(e.t, rep_x.signals[c] + float(np.mean(y - rep_x.signals[c])), color="C3",
                    lw=0.9, ls="--", label="extended model")  # fmt: skip
        ax.set_ylabel(f"{c} [rad/s]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="upper right")
    axes[1, 1].set_xlabel("t [s]", fontsize=8)
    fig.suptitle(f"{eid} ({dg.exps[eid].split} split): "
                 f"{', '.join(sorted(res.effects)) or 'no extension accepted'}", fontsize=10)
    fig.tight_layout()
    return fig


def write_experiment_figures(res, directory: str | os.PathLike, plt) -> list[Path]:
    """One PNG per experiment, ``experiment_<id>.png`` (atomic)."""
    out = []
    for eid in res.diagnosis.exps:
        fig = experiment_figure(res, eid, plt)
        p = Path(directory) / f"experiment_{eid}.png"
        buf = io.BytesIO()
        fig.savefig(buf, dpi=100, format="png")
        plt.close(fig)
        atomic_write_bytes(p, buf.getvalue())
        out.append(p)
    return out


__all__ = ["experiment_figure", "write_experiment_figures", "direction_spectrum",
           "REPLAY_SHOWN"]  # fmt: skip
