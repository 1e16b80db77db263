"""The per-episode crane model of the field ranges: extensions drawn per episode.

The field ranges of :mod:`crane_env.envs.randomization` draw the parameters of
the model extensions (:mod:`crane_env.model.extensions`) per episode. This
module turns an episode's draws into what the task core builds:

* :func:`dof_effects`: the extensions that add degrees of freedom (rope
  stretch, slewing-gear twist, vertical jib bending) with the drawn values;
  the model is the extended kernel variant with all of them free. The drive
  lag and the two damping ratios need no model of their own: the task core
  runs the lag per episode and sets the modal damping (eq. 40) of the
  episode's model.
* :func:`episode_parameters`: with the jib's vertical bending resolved, the
  beta spring is the guying alone (:func:`crane_env.model.extensions.guying_only`);
  the episode's ``stiffness_c_jy`` factor then scales that guying stiffness
  ``c_g``, so that every stiffness factor acts.
* :func:`common_step`: one integrator step for every episode of a range, the
  stable step (:meth:`crane_env.model.simulation.CraneModel.stable_step`) of
  the stiffest corner of the range (highest stiffnesses, lightest payload and
  hook, shortest rope, over the trolley travel). By Rayleigh's principle the
  highest natural frequency grows with every stiffness and falls with every
  mass, so no episode of the range is stiffer than that corner. One step for
  all episodes lets a vector env step episodes with different extensions in
  one compiled batch (the batch has one step).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from crane_env.envs import randomization as rnd
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import DEFAULT_DT

__all__ = ["common_step", "dof_effects", "episode_parameters"]


def dof_effects(drawn: Mapping[str, float], params: CraneParameters) -> dict[str, dict[str, float]]:
    """The drawn extensions that add degrees of freedom, as ``effects`` of
    :func:`crane_env.model.extensions.build_model`.

    Parameters
    ----------
    drawn
        The episode's draws (or a range's bounds): ``c_slew`` [N m/rad],
        ``ea_per_fall`` [N], ``ei_y_factor`` [-], each where present.
    params
        The data sheet's parameters: the rope's falls (``rope_falls``).

    Returns
    -------
    dict
        ``{extension name: {parameter: value}}``.
    """
    out: dict[str, dict[str, float]] = {}
    if "ea_per_fall" in drawn:
        out["rope_elasticity"] = {
            "ea_per_fall": float(drawn["ea_per_fall"]),
            "n_falls": float(params.rope_falls),
        }
    if "c_slew" in drawn:
        out["slewing_compliance"] = {"c_slew": float(drawn["c_slew"])}
    if "ei_y_factor" in drawn:
        out["jib_radial_bending"] = {"ei_y_factor": float(drawn["ei_y_factor"])}
    return out


def episode_parameters(params: CraneParameters, drawn: Mapping[str, float]) -> CraneParameters:
    """The episode's parameters with the guying stiffness scaled (module docstring).

    Parameters
    ----------
    params
        The data sheet's parameters with the episode's stiffness factors applied.
    drawn
        The episode's draws: ``ei_y_factor`` (the jib's vertical bending is resolved)
        and ``stiffness_c_jy``.

    Returns
    -------
    CraneParameters
        ``params`` with the guying ``c_g`` (``params.diagnostics``) times the episode's
        ``stiffness_c_jy`` where ``ei_y_factor`` is drawn; otherwise ``params`` itself.
    """
    c_g = (params.diagnostics or {}).get("c_g")
    if "ei_y_factor" not in drawn or not c_g:
        return params
    diag = {**params.diagnostics, "c_g": float(c_g) * drawn.get("stiffness_c_jy", 1.0)}
    return dataclasses.replace(params, diagnostics=diag)


def _corner(spec: Any, high: bool, cap: float) -> float:
    """The upper (or lower) end of one entry."""
    if isinstance(spec, Mapping):
        v = spec["high" if high else "low"]
        return cap if v == "load_chart" else float(v)
    return float(spec)


def common_step(
    table: Mapping[str, Any],
    params: CraneParameters,
    effects: Mapping[str, Mapping[str, float]],
    n_trolley: int = 5,
) -> float:
    """One integrator step [s] for every episode of ``table``: ``DEFAULT_DT / n``
    with the smallest ``n`` that is stable at the range's stiffest corner.

    Parameters
    ----------
    table
        A randomisation table that draws extensions with extra degrees of freedom.
    params
        The data sheet's parameters.
    effects
        The env's own extensions with extra degrees of freedom (held for every episode).
    n_trolley
        Trolley positions over the travel at which the corner is checked.

    Returns
    -------
    float
        The step [s].
    """
    from crane_env.model.extensions import build_model

    scales = {k.removeprefix("stiffness_"): _corner(table[k], True, 1.0)
              for k in rnd.STIFFNESS_KEYS if k in table}  # fmt: skip
    stiff = {k: _corner(table[k], True, 0.0) for k in ("c_slew", "ea_per_fall", "ei_y_factor")
             if k in table}  # fmt: skip
    stiff["stiffness_c_jy"] = scales.get("c_jy", 1.0)
    p = episode_parameters(params.scaled(1.0, **scales), stiff)
    cap = params.max_payload(params.trolley.max_position)
    op = OperatingPoint(
        max(_corner(table["payload_mass"], False, cap), 0.0),
        _corner(table["hook_mass"], False, 0.0),
        _corner(table["sling_length"], False, 0.0),
    )
    model = build_model(p, op, {**effects, **dof_effects(stiff, params)}, DEFAULT_DT)
    tr = params.trolley
    step = min(
        model.stable_step(float(x), params.hoist.min_position)
        for x in np.linspace(tr.min_position, tr.max_position, n_trolley)
    )
    return DEFAULT_DT / math.ceil(DEFAULT_DT / step - 1e-9)
