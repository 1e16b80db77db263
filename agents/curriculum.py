"""Arrival curriculum for agents trained without a base controller.

A transport episode succeeds once the payload holds within the position
tolerance of its target with the sway below the sway tolerance
(``position_tolerance`` 0.3 m, ``sway_tolerance`` 0.1 m by default,
:class:`crane_env.envs.crane.CraneEnv`) and the slewing and trolley drives at
rest (below 1e-3 rad/s and 1e-2 m/s) for the hold time. An agent that starts
from random actions rarely meets all of them, so the arrival bonus, the one
reward that ends an episode early, is almost never seen. The curriculum
starts the *training* envs easier and moves them linearly to the task as
specified over the first ``steps`` training steps: looser tolerances, a
larger scale of the drive-rest thresholds (``rest_speed_scale``), a shorter
move toward the drawn target (``move_scale``, the share of the drawn move).
The evaluation envs keep the task as specified throughout, so the learning
curves measure the real criterion.

Configured in a hyperparameter file as::

    curriculum:
      position_tolerance: [1.0, 0.3]   # [m] at step 0, at `steps` and after
      sway_tolerance: [0.3, 0.1]       # [m]
      rest_speed_scale: [20.0, 1.0]    # [-] times the drive-rest thresholds
      move_scale: [0.1, 1.0]           # [-] share of the drawn move
      steps: 500000
      gate: 0.5                        # optional: advance only while 50 % arrive

With ``gate`` the curriculum advances by the steps of a rollout only when at
least that share of the last 100 training episodes arrived (SB3's
``ep_success_buffer``), and holds its stage otherwise: the stage follows
what the agent has learned instead of the clock. Its progress (the gated
step count) goes into every checkpoint set of :mod:`agents.train`
(``curriculum.json``), so ``--resume`` continues at the stage reached; SB3
does not save the success buffer, so the first rollout after a resume does
not advance the stage.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["SCHEDULED", "CurriculumSpec", "curriculum_callback", "set_tolerances"]

#: What a curriculum may anneal: config key -> task core attribute.
SCHEDULED = {"position_tolerance": "tol_pos", "sway_tolerance": "tol_sway",
             "rest_speed_scale": "rest_speed_scale", "move_scale": "move_scale"}  # fmt: skip


@dataclass(frozen=True)
class CurriculumSpec:
    """Linear schedules over the first ``steps`` steps (or over ``steps`` gated steps)."""

    schedules: dict[str, tuple[float, float]]  # key -> (start, end) [m] or [-]
    steps: int
    gate: float | None = None  # share of arrivals a rollout needs to advance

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
        unknown = set(config) - {*SCHEDULED, "steps", "gate"}
        if unknown:
            raise ValueError(
                f"curriculum: unknown key(s) {sorted(unknown)}; expected "
                f"{sorted(SCHEDULED)}, 'steps' and 'gate'"
            )
        steps = config.get("steps")
        if not isinstance(steps, int) or isinstance(steps, bool) or steps <= 0:
            raise ValueError(f"curriculum.steps must be a positive integer, got {steps!r}")
        schedules: dict[str, tuple[float, float]] = {}
        for key in SCHEDULED:
            if key not in config:
                continue
            value = config[key]
            try:
                start, end = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(
                    f"curriculum.{key} must be [start, end], got {value!r}"
                ) from None
            if not (start > 0 and end > 0):
                raise ValueError(f"curriculum.{key} must be positive, got {value!r}")
            if key == "move_scale" and max(start, end) > 1.0:
                raise ValueError(f"curriculum.move_scale must be in (0, 1], got {value!r}")
            schedules[key] = (start, end)
        if not schedules:
            raise ValueError(f"curriculum needs at least one of {sorted(SCHEDULED)}")
        gate = config.get("gate")
        if gate is not None:
            if isinstance(gate, bool) or not isinstance(gate, (int, float)) or not 0 < gate <= 1:
                raise ValueError(f"curriculum.gate must be in (0, 1], got {gate!r}")
            gate = float(gate)
        return cls(schedules, steps, gate)

    def to_config(self) -> dict[str, Any]:
        """The ``curriculum:`` block this spec was parsed from (run configs)."""
        out = {**{k: list(v) for k, v in self.schedules.items()}, "steps": self.steps}
        return out if self.gate is None else {**out, "gate": self.gate}

    def at(self, step: float) -> dict[str, float]:
        """Values at (gated) training step ``step`` (linear, then constant)."""
        frac = min(max(step / self.steps, 0.0), 1.0)
        return {k: a * (1.0 - frac) + b * frac for k, (a, b) in self.schedules.items()}


def set_tolerances(venv, tolerances: Mapping[str, float]) -> None:
    """Set curriculum values (:data:`SCHEDULED` keys) on the task core of an SB3 vector env.

    ``venv`` is the stack :func:`agents.train.make_env` builds (VecNormalize,
    VecMonitor, residual wrapper, the adapter of
    :func:`crane_env.envs.vector.make_sb3_vec_env`, or the worker processes of
    :class:`agents.sharded.ShardedVecEnv`); the values reach every crane's task
    core through ``env_method("configure_task")``, and the arrival check and the
    next resets read them.
    """
    venv.env_method("configure_task", **{SCHEDULED[k]: float(v) for k, v in tolerances.items()})


def curriculum_callback(spec: CurriculumSpec):
    """SB3 callback: before every rollout, the values of ``spec`` at the step count."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Cb(BaseCallback):
        stage = 0.0  # gated steps so far
        last = None  # step count at the previous rollout start

        def state(self) -> dict[str, float]:
            """What a checkpoint keeps: the stage (gated steps so far)."""
            return {"stage": float(self.stage)}

        def restore(self, state: Mapping[str, Any]) -> None:
            """Continue from a checkpoint's :meth:`state`."""
            stage = state.get("stage") if isinstance(state, Mapping) else None
            if isinstance(stage, bool) or not isinstance(stage, (int, float)) or stage < 0:
                raise ValueError(f"curriculum state: stage must be a number >= 0, got {stage!r}")
            self.stage, self.last = float(stage), None

        def _on_rollout_start(self) -> None:
            now = self.model.num_timesteps
            if spec.gate is None:
                self.stage = float(now)
            elif self.last is not None:
                buf = self.model.ep_success_buffer
                if len(buf) and sum(buf) / len(buf) >= spec.gate:
                    self.stage += now - self.last
            self.last = now
            tol = spec.at(self.stage)
            set_tolerances(self.training_env, tol)
            for key, value in tol.items():
                self.logger.record(f"curriculum/{key}", value)

        def _on_training_start(self) -> None:
            self._on_rollout_start()

        def _on_step(self) -> bool:
            return True

    return _Cb()
