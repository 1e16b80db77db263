"""Benchmarks of the modal analysis and the modal identification.

* :func:`bench_sweep`: wall time per operating point of a modal sweep.
* :func:`bench_modal_call`: one ``modal_analysis(build_model(params, op, effects), ...)``
  call, the identification's pattern (a model per operating point and parameter set).
* :func:`bench_fit`: :func:`~crane_env.sysid.spectral.fit_damped_sinusoids` with the
  analytic variable-projection Jacobian side by side with forward differences, on a
  record like a field sample's free decay (50 s at 50 Hz, six channels, six modes).
"""

from __future__ import annotations

import time

import numpy as np

from crane_env.datasheet.structure import load_parameters
from crane_env.modal import modal_analysis, sweep
from crane_env.model.extensions import build_model
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.sysid.spectral import fit_damped_sinusoids, select_order


def bench_sweep(n: int = 1000, params: CraneParameters | None = None, repeat: int = 3) -> dict:
    """Time a sweep of ``n`` operating points (10 payloads x n/10 trolley positions).

    Returns ``{"points": N, "seconds": best wall time [s], "us_per_point": ...}``;
    the first (compile/warm-up) run is not counted.
    """
    if params is None:
        params = load_parameters()
    n_pl = 10 if n >= 10 else 1
    n_tr = max(1, n // n_pl)
    payload = np.linspace(100.0, 1000.0, n_pl)
    trolley = np.linspace(params.trolley.min_position, params.trolley.max_position, n_tr)
    sweep(params, payload[:1], trolley[:2], 20.0)  # warm-up
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        r = sweep(params, payload, trolley, 20.0, above_chart="flag")
        best = min(best, time.perf_counter() - t)
    pts = len(r.payload)
    return {"points": pts, "seconds": best, "us_per_point": best / pts * 1e6}


def bench_modal_call(n: int = 500, params: CraneParameters | None = None, repeat: int = 3) -> dict:
    """Microseconds per ``modal_analysis(build_model(...), x_tr, l, check=False)`` call.

    ``n`` calls over 5 payloads x 5 trolley positions, for the base model and for
    the extended model with the three extra DOFs (best of ``repeat``).
    """
    if params is None:
        params = load_parameters()
    points = [(OperatingPoint(pl, 150.0, 2.0), x) for pl in (100.0, 300.0, 600.0, 1000.0, 1500.0)
              for x in (5.0, 15.0, 25.0, 30.0, 35.0)]  # fmt: skip
    dof = {"rope_elasticity": {}, "slewing_compliance": {}, "jib_radial_bending": {}}
    out = {}
    for name, effects in (("base", None), ("extended", dof)):
        modal_analysis(build_model(params, points[0][0], effects), 30.0, 20.0, check=False)
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            for i in range(n):
                op, x_tr = points[i % len(points)]
                modal_analysis(build_model(params, op, effects), x_tr, 20.0, check=False)
            best = min(best, time.perf_counter() - t)
        out[f"{name}_us_per_call"] = best / n * 1e6
    return out


def free_decay(seed: int = 0, T: float = 50.0, fs: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Six channels of six lightly damped modes, offsets and white noise (SNR ~ 20-2000)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T, 1.0 / fs)
    f = np.array([0.50, 0.71, 1.07, 1.21, 1.34, 1.55])
    zeta = np.array([2e-3, 1e-3, 5e-3, 1e-3, 3e-3, 1e-4])
    wn = 2 * np.pi * f
    amp = rng.uniform(0.05, 1.0, (6, 6))
    phase = rng.uniform(0.0, 2 * np.pi, (6, 6))
    e = np.exp(-(zeta * wn) * t[:, None])
    wd = wn * np.sqrt(1 - zeta**2)
    Y = np.stack([(e * amp[c] * np.cos(wd * t[:, None] + phase[c])).sum(axis=1)
                  for c in range(6)], axis=1)  # fmt: skip
    return t, Y + rng.uniform(-1, 1, 6) + 0.02 * rng.standard_normal(Y.shape)


def bench_fit(repeat: int = 3, seed: int = 0) -> dict:
    """Seconds per fit, analytic Jacobian and forward differences, and their agreement.

    ``max_df_over_std``: largest frequency difference between the two in units of
    the standard error (what the optimiser's tolerance leaves open).
    """
    t, Y = free_decay(seed)
    dt = t[1] - t[0]
    poles, _ = select_order(t, Y / Y.std(axis=0), 8, 0.0, 0.49 / dt)
    out, fits = {"modes": len(poles)}, {}
    for jac in ("analytic", "2-point"):
        best = np.inf
        for _ in range(repeat):
            s = time.perf_counter()
            fits[jac] = fit_damped_sinusoids(t, Y, poles, jacobian=jac)
            best = min(best, time.perf_counter() - s)
        out[f"{jac}_s"] = best
    out["speedup"] = out["2-point_s"] / out["analytic_s"]
    a, b = fits["analytic"].modes, fits["2-point"].modes
    out["max_df_over_std"] = max(abs(x.frequency - y.frequency) / y.frequency_std
                                 for x, y in zip(a, b, strict=True))  # fmt: skip
    return out


if __name__ == "__main__":  # pragma: no cover
    print({"sweep": bench_sweep(), "modal_call": bench_modal_call(), "fit": bench_fit()})
