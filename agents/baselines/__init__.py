"""Classical baselines with the RL policies' interface (:class:`agents.policy.Policy`).

* :class:`TrapezoidPolicy`: operator-style time-optimal trapezoids, no sway control.
* :class:`ShaperPolicy`: ZV, ZVD, EI input shapers on the trapezoids, designed on
  the rigid pendulum frequency or on the elastic model's modal frequencies.
* :class:`LQRPolicy`: gain-scheduled LQR on the shared linearisation, tracking a
  ZVD-shaped trapezoid reference and the swing it causes (two-degree-of-freedom),
  re-planned on the nonlinear design model so that it ends without swing
  (:mod:`agents.baselines.planning`), its filter started from the first
  measurement in transport (``observer_init``); the observer modes weighted in its
  design (``observer_weight``); ``"LQR-linear"``: the linear design's reference, a
  filter started at rest and the observer modes not weighted.
* :class:`IdentifiedLQRPolicy` (``"LQR-identified"``): the LQR designed on the
  diagnosis of a commissioning campaign recorded on the episode's true crane
  (:mod:`agents.baselines.identified`), drive lag compensated. Slow at its first
  reset per crane (a diagnosis, then cached), so only built when named.

:func:`baseline_policies` returns one of each (the evaluation's default set);
:func:`make_baseline` builds one by name (``"trapezoid"``, ``"ZV-rigid"``, ...,
``"EI-modal"``, ``"LQR"``, ``"LQR-linear"``, and ``"LQR-identified"``, which is in
:data:`EXTRA_BASELINE_NAMES`, not in the default set).
"""

from __future__ import annotations

from agents.baselines.identified import IdentifiedLQRPolicy
from agents.baselines.lqr import LQRPolicy
from agents.baselines.shapers import (
    FREQUENCY_SOURCES,
    SHAPERS,
    GridShaper,
    ShaperPolicy,
    grid_shaper,
    vibration_ratio,
)
from agents.baselines.trapezoid import TrapezoidPolicy

BASELINE_NAMES = (
    ("trapezoid",)
    + tuple(f"{s}-{src}" for src in FREQUENCY_SOURCES for s in SHAPERS)
    + ("LQR-linear", "LQR")
)
#: baselines built only when named (not in the default set: a diagnosis per crane)
EXTRA_BASELINE_NAMES = ("LQR-identified",)


def make_baseline(name: str):
    """A fresh baseline policy by name (:data:`BASELINE_NAMES`, :data:`EXTRA_BASELINE_NAMES`)."""
    if name == "trapezoid":
        return TrapezoidPolicy()
    if name == "LQR":
        return LQRPolicy()
    if name == "LQR-identified":
        return IdentifiedLQRPolicy()
    if name == "LQR-linear":
        return LQRPolicy(
            nonlinear_reference=False, observer_init=False, observer_weight=0.0, name="LQR-linear"
        )
    shaper, _, source = name.partition("-")
    if shaper in SHAPERS and source in FREQUENCY_SOURCES:
        return ShaperPolicy(shaper, source)
    known = list(BASELINE_NAMES + EXTRA_BASELINE_NAMES)
    raise ValueError(f"unknown baseline {name!r}; known: {known}")


def baseline_policies() -> list:
    """All baselines of :data:`BASELINE_NAMES`, freshly constructed."""
    return [make_baseline(n) for n in BASELINE_NAMES]


__all__ = [
    "BASELINE_NAMES",
    "EXTRA_BASELINE_NAMES",
    "IdentifiedLQRPolicy",
    "GridShaper",
    "LQRPolicy",
    "ShaperPolicy",
    "TrapezoidPolicy",
    "baseline_policies",
    "grid_shaper",
    "make_baseline",
    "vibration_ratio",
]
