"""Arrival-tolerance curriculum for agents trained without a base controller.

A transport episode succeeds once the payload holds within the position
tolerance of its target with the sway below the sway tolerance
(``position_tolerance`` 0.3 m, ``sway_tolerance`` 0.1 m by default,
:class:`crane_env.envs.crane.CraneEnv`). An agent that starts from random
actions rarely meets both, so the arrival bonus, the one reward that ends an
episode early, is almost never seen. The curriculum starts the *training*
envs at looser tolerances and narrows them linearly to the env's own over the
first ``steps`` training steps; the evaluation envs keep the env's tolerances
throughout, so the learning curves measure the real criterion.

Configured in a hyperparameter file as::

    curriculum:
      position_tolerance: [1.0, 0.3]   # [m] at step 0, at `steps` and after
      sway_tolerance: [0.3, 0.1]       # [m]
      steps: 500000
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["CurriculumSpec", "curriculum_callback", "set_tolerances"]

#: Tolerances a curriculum may anneal: config key -> task core attribute.
TOLERANCES = {"position_tolerance": "tol_pos", "sway_tolerance": "tol_sway"}


@dataclass(frozen=True)
class CurriculumSpec:
    """Linear schedules of the arrival tolerances over the first ``steps`` steps."""

    schedules: dict[str, tuple[float, float]]  # key -> (start, end) [m]
    steps: int

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | None) -> CurriculumSpec | None:
        """Parse a ``curriculum:`` block (module docstring); None stays None.

        Raises
        ------
        ValueError
            Unknown key, a schedule that is not two positive numbers, or
            ``steps`` not a positive integer.
        """
        if config is None:
            return None
        if not isinstance(config, Mapping):
            raise ValueError(f"curriculum must be a mapping, got {config!r}")
        unknown = set(config) - {*TOLERANCES, "steps"}
        if unknown:
            raise ValueError(
                f"curriculum: unknown key(s) {sorted(unknown)}; expected "
                f"{sorted(TOLERANCES)} and 'steps'"
            )
        steps = config.get("steps")
        if not isinstance(steps, int) or isinstance(steps, bool) or steps <= 0:
            raise ValueError(f"curriculum.steps must be a positive integer, got {steps!r}")
        schedules: dict[str, tuple[float, float]] = {}
        for key in TOLERANCES:
            if key not in config:
                continue
            value = config[key]
            try:
                start, end = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(
                    f"curriculum.{key} must be [start, end] in metres, got {value!r}"
                ) from None
            if not (start > 0 and end > 0):
                raise ValueError(f"curriculum.{key} must be positive, got {value!r}")
            schedules[key] = (start, end)
        if not schedules:
            raise ValueError(f"curriculum needs at least one of {sorted(TOLERANCES)}")
        return cls(schedules, steps)

    def to_config(self) -> dict[str, Any]:
        """The ``curriculum:`` block this spec was parsed from (run configs)."""
        return {**{k: list(v) for k, v in self.schedules.items()}, "steps": self.steps}

    def at(self, step: int) -> dict[str, float]:
        """Tolerances [m] at training step ``step`` (linear, then constant)."""
        frac = min(max(step / self.steps, 0.0), 1.0)
        return {k: a * (1.0 - frac) + b * frac for k, (a, b) in self.schedules.items()}


def set_tolerances(venv, tolerances: Mapping[str, float]) -> None:
    """Set arrival tolerances [m] on the task core of an SB3 vector env of this project.

    ``venv`` is the stack :func:`agents.train.make_env` builds (VecNormalize,
    VecMonitor, residual wrapper, the adapter of
    :func:`crane_env.envs.vector.make_sb3_vec_env`); every crane of the batch
    shares one task core, whose ``tol_pos`` / ``tol_sway`` the arrival check reads.
    """
    core = venv.get_attr("core", indices=[0])[0]
    for key, value in tolerances.items():
        setattr(core, TOLERANCES[key], float(value))


def curriculum_callback(spec: CurriculumSpec):
    """SB3 callback: before every rollout, the tolerances of ``spec`` at the step count."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Cb(BaseCallback):
        def _on_rollout_start(self) -> None:
            tol = spec.at(self.model.num_timesteps)
            set_tolerances(self.training_env, tol)
            for key, value in tol.items():
                self.logger.record(f"curriculum/{key}", value)

        def _on_training_start(self) -> None:
            self._on_rollout_start()

        def _on_step(self) -> bool:
            return True

    return _Cb()
