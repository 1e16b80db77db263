"""One interface for RL policies and classical baselines.

A policy sees what the env gives every controller (observation and info)
plus, at the start of an episode, the episode description a crane's control
system knows from its configuration: the data sheet, the operating point
(payload from the load cell, hook, sling), start and target. Baselines use it
to design their profiles and gains on the shared linearisation; RL policies
ignore it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from crane_env.model.coordinates import QA
from crane_env.model.simulation import CraneModel


@dataclass(frozen=True)
class EpisodeContext:
    """What a controller knows about an episode before it starts (SI units)."""

    model: CraneModel  # design model: data-sheet parameters at the episode's operating point
    start: np.ndarray  # (3,) gamma [rad], x_tr [m], l [m] at t = 0
    target: np.ndarray  # (3,) drive targets
    control_period: float  # [s]
    a_max: np.ndarray  # (3,) drive acceleration limits the action is scaled by
    v_max: np.ndarray  # (3,) drive speed limits
    task: str  # "transport" or "sway_damping"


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
    )


def context_from_env(env) -> EpisodeContext:
    """The :class:`EpisodeContext` of the episode just started by ``env.reset()``."""
    u = env.unwrapped
    return context_from_episode(u.core, u.episode)
