"""Modal analysis of the linearised crane (paper Section 4).

* :mod:`~crane_env.modal.analysis`: modes of one operating point (:func:`modal_analysis`,
  :class:`ModalResult`, :func:`state_space`, :func:`modal_damping_matrix`).
* :mod:`~crane_env.modal.sweeps`: tracked modes over a grid of operating points
  (:func:`sweep`, :class:`SweepResult`, :class:`SweepPath`, :func:`track_modes`,
  :func:`parse_range`).
* :mod:`~crane_env.modal.tracking`: mode tracks along a parameter with refinement and
  crossing/veering decisions (:func:`follow_modes`, :class:`ModeSet`, :class:`Tracks`,
  :class:`Approach`).
* :mod:`~crane_env.modal.energy`: modal energies for reward shaping (:class:`ModalEnergy`,
  :func:`sway_jacobian`).
* :mod:`~crane_env.modal.damping`: modal damping by mode kind (:func:`damping_ratios`,
  :func:`apply_damping`; not imported here).
* :mod:`~crane_env.modal.ranges`: working-range checks (:func:`check_operating_point`).
* :mod:`~crane_env.modal.plots`: figures (matplotlib, optional; not imported here).
"""

from crane_env.modal.analysis import (
    DOF_GROUPS,
    HOOK_ONLY_FROZEN,
    KINDS,
    PENDULUM_KINDS,
    RADIAL_DOFS,
    SLEWING_DOFS,
    ModalResult,
    active_dofs,
    generalized_eigh,
    mac,
    modal_analysis,
    modal_damping_matrix,
    normalized_frequency,
    pendulum_length,
    reference_frequencies,
    rest_state,
    state_space,
)
from crane_env.modal.energy import INTERPOLATION_TOLERANCE, ModalEnergy, grid_cell, sway_jacobian
from crane_env.modal.ranges import OperatingRangeError, check_operating_point
from crane_env.modal.sweeps import SweepPath, SweepResult, parse_range, sweep, track_modes
from crane_env.modal.tracking import MIXED, Approach, ModeSet, Tracks, follow_modes

__all__ = [
    "ModalResult", "SweepResult", "ModalEnergy", "OperatingRangeError", "modal_analysis",
    "sweep", "track_modes", "mac", "generalized_eigh", "modal_damping_matrix", "state_space",
    "normalized_frequency", "pendulum_length", "check_operating_point", "rest_state",
    "parse_range", "INTERPOLATION_TOLERANCE", "reference_frequencies",
    "active_dofs", "KINDS", "DOF_GROUPS", "RADIAL_DOFS", "SLEWING_DOFS", "sway_jacobian",
    "HOOK_ONLY_FROZEN", "PENDULUM_KINDS", "grid_cell", "SweepPath", "MIXED", "Approach",
    "ModeSet", "Tracks", "follow_modes",
]  # fmt: skip
