"""One interface for RL policies and classical baselines.

A policy sees what the env gives every controller (observation and info)
plus, at the start of an episode, the episode description a crane's control
system knows from its configuration: the data sheet, the operating point
(payload from the load cell, hook, sling), start and target. Baselines use it
to design their profiles and gains on the shared linearisation; RL policies
ignore it.

The context also carries the episode's *true* crane (:class:`FieldCrane`:
stiffness factors, model extensions, damping, drive lag), which no controller
may design on. It stands for the crane on site: only a policy that records a
commissioning campaign on it (:class:`agents.baselines.identified.IdentifiedLQRPolicy`,
through the virtual instrumented crane) reads it, and designs on what the
diagnosis of that campaign finds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from crane_env.model.coordinates import QA
from crane_env.model.simulation import CraneModel


@dataclass(frozen=True)
class FieldCrane:
    """The true crane of an episode, as a commissioning campaign would meet it (SI units).

    Not a design model: a controller must not design on it. It describes the
    crane that a measurement campaign is recorded on (the virtual instrumented
    crane, :func:`crane_env.sysid.virtual.make_campaign`); what a controller may
    use is what the diagnosis of that campaign finds.
    """

    #: true factors on the data sheet's stiffnesses (c_tx, c_ty, c_tz, c_jy, i_zz_j) [-];
    #: with the jib's vertical bending resolved, ``c_jy`` scales the guying stiffness
    #: (:func:`crane_env.envs.field.episode_parameters`)
    stiffness_factors: dict[str, float]
    #: model extensions with extra degrees of freedom, ``{name: {parameter: value}}``
    #: (:func:`crane_env.model.extensions.build_model`)
    effects: dict[str, dict[str, float]]
    #: modal damping ratios (eq. 40) by mode group (``structural``, ``pendulum``) [-]
    damping: dict[str, float]
    drive_lag_tau: float  # first-order lag of the drives [s]; 0: none
    hook_mass: float  # [kg]
    sling_length: float  # l_dp [m]

    def describe(self) -> dict:
        """A JSON-ready description (sorted keys, floats), e.g. to key a cache."""
        return {
            "stiffness_factors": {k: float(v) for k, v in sorted(self.stiffness_factors.items())},
            "effects": {n: {k: float(v) for k, v in sorted(p.items())}
                        for n, p in sorted(self.effects.items())},
            "damping": {k: float(v) for k, v in sorted(self.damping.items())},
            "drive_lag_tau": float(self.drive_lag_tau),
            "hook_mass": float(self.hook_mass),
            "sling_length": float(self.sling_length),
        }  # fmt: skip


@dataclass(frozen=True)
class EpisodeContext:
    """What a controller knows about an episode before it starts (SI units).

    ``field_crane`` is the episode's true crane (:class:`FieldCrane`), never a design
    model: only for recording a commissioning campaign on it (module docstring).
    """

    model: CraneModel  # design model: data-sheet parameters at the episode's operating point
    start: np.ndarray  # (3,) gamma [rad], x_tr [m], l [m] at t = 0
    target: np.ndarray  # (3,) drive targets
    control_period: float  # [s]
    a_max: np.ndarray  # (3,) drive acceleration limits the action is scaled by
    v_max: np.ndarray  # (3,) drive speed limits
    task: str  # "transport" or "sway_damping"
    field_crane: FieldCrane | None = None  # the true crane: for a campaign, not for design


def drive_distances(context: EpisodeContext) -> np.ndarray:
    """Signed travel of each drive from the episode's start to its target.

    Parameters
    ----------
    context
        Episode description (start and target).

    Returns
    -------
    numpy.ndarray
        ``(3,)`` travel [rad, m, m]; the slewing travel the shortest way round,
        in [-pi, pi).
    """
    dist = np.asarray(context.target, float) - np.asarray(context.start, float)
    dist[0] = (dist[0] + np.pi) % (2.0 * np.pi) - np.pi  # shortest slewing way [rad]
    return dist


@runtime_checkable
class Policy(Protocol):
    """``reset`` once per episode, then ``act`` once per control period."""

    name: str

    def reset(self, context: EpisodeContext) -> None:
        """Prepare for an episode (design profiles, schedule gains)."""

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """Normalised action in [-1, 1]^3 for the current observation."""


def context_from_episode(core, ep) -> EpisodeContext:
    """The :class:`EpisodeContext` of episode ``ep`` of a task core (single or vector env).

    The design model uses the *data sheet's* stiffnesses, not the episode's
    randomised ones, and no model extension: a controller does not know the true
    structure. Its payload is the load cell's reading (:attr:`Episode.payload_reading
    <crane_env.envs.core.Episode.payload_reading>`: with the bias of the field
    ranges, without the per-observation noise), not the true mass.

    ``field_crane`` is filled with the episode's true crane (:func:`field_crane`),
    for a policy that records a commissioning campaign on it.
    """
    if ep.steps != 0:
        raise RuntimeError("an episode context must be taken right after the reset")
    p = core.params
    v_max = np.array([p.slewing.max_speed, p.trolley.max_speed, p.hoist.max_speed])
    op = ep.op
    if ep.payload_reading != op.payload_mass:  # the load cell's bias (field ranges)
        op = dataclasses.replace(op, payload_mass=ep.payload_reading)
    return EpisodeContext(
        model=CraneModel(p, op),
        start=ep.x[QA].copy(),
        target=ep.target.copy(),
        control_period=core.control_period,
        a_max=core.a_max.copy(),
        v_max=v_max,
        task=core.task,
        field_crane=field_crane(core, ep),
    )


def field_crane(core, ep) -> FieldCrane:
    """The true crane of episode ``ep`` of a task core (:class:`FieldCrane`).

    From the episode's draws (``ep.drawn``: stiffness factors, and in the field ranges
    the extensions' parameters, damping ratios and drive lag) and the core's own
    settings where the range draws nothing (its ``effects=``, its structural damping,
    its fixed drive lag). Ranges without field entries give the randomised structure
    with the env's modal damping and no extension.
    """
    from crane_env.envs import randomization as rnd
    from crane_env.envs.field import dof_effects

    d = ep.drawn
    factors = {k.removeprefix("stiffness_"): float(d[k]) for k in rnd.STIFFNESS_KEYS if k in d}
    effects = {n: dict(v) for n, v in getattr(core, "effects", {}).items()}
    effects.update(dof_effects(d, core.params))
    damping = {**getattr(core, "damping", {}), **rnd.drawn_damping(d)}
    tau = ep.tau if ep.tau is not None else 0.0
    return FieldCrane(
        stiffness_factors=factors, effects=effects,
        damping={k: float(v) for k, v in damping.items()}, drive_lag_tau=float(tau),
        hook_mass=float(ep.op.hook_mass), sling_length=float(ep.op.sling_length),
    )  # fmt: skip


def context_from_env(env) -> EpisodeContext:
    """The :class:`EpisodeContext` of the episode just started by ``env.reset()``."""
    u = env.unwrapped
    return context_from_episode(u.core, u.episode)
