"""Modal damping by mode kind (eq. 40): ratios from a spec, applied to a model.

A damping spec names ratios per mode kind (:data:`crane_env.modal.analysis.KINDS`,
``"structural"``, ``"pendulum"``, ``"default"``) or one ratio for every mode;
:func:`damping_ratios` resolves it for the modes of an operating point and
:func:`apply_damping` sets the model's damping matrix ``D`` (eq. 40) from the
modes at that point. The env's damping options, its field ranges and the
virtual crane's campaigns all damp their models this way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from crane_env.model.extensions import STRUCTURAL_KINDS  # with the rope-stretch modes
from crane_env.model.simulation import CraneModel

__all__ = ["STRUCTURAL_KINDS", "apply_damping", "damping_ratios"]


def damping_ratios(kinds: Sequence[str], damping: Mapping[str, float] | float | None) -> np.ndarray:
    """Modal damping ratio per mode from a spec by kind.

    ``damping`` is a number (every mode) or a dict with keys among the mode
    kinds of :data:`crane_env.modal.analysis.KINDS`, ``"structural"`` (the four
    structural kinds), ``"pendulum"`` (both pendulum kinds unless
    ``"double_pendulum"`` is given) and ``"default"``; the most specific key wins.
    """
    from crane_env.modal.analysis import KINDS

    if damping is None:
        return np.zeros(len(kinds))
    if not isinstance(damping, Mapping):
        return np.full(len(kinds), float(damping))
    allowed = set(KINDS) | {"structural", "default"}
    unknown = set(damping) - allowed
    if unknown:
        raise ValueError(f"unknown damping key(s) {sorted(unknown)}; allowed {sorted(allowed)}")
    out = []
    for k in kinds:
        if k in damping:
            z = damping[k]
        elif k in STRUCTURAL_KINDS and "structural" in damping:
            z = damping["structural"]
        elif k == "double_pendulum" and "pendulum" in damping:
            z = damping["pendulum"]
        else:
            z = damping.get("default", 0.0)
        out.append(float(z))
    z = np.array(out)
    if not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1):
        raise ValueError(f"damping ratios must lie in [0, 1), got {z}")
    return z


def apply_damping(
    model: CraneModel, x_tr: float, l: float, damping: Mapping[str, float] | float | None
) -> np.ndarray:
    """Set ``model.D`` to the modal damping (eq. 40) at (x_tr, l); return the ratios."""
    from crane_env.modal.analysis import modal_analysis

    if damping is None:
        return np.zeros(0)
    res = modal_analysis(model, x_tr, l, check=False)
    z = damping_ratios(res.kinds, damping)
    res = modal_analysis(model, x_tr, l, damping_ratios=z, check=False)
    model.D = np.array(res.damping)
    return z
