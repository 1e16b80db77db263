"""Gymnasium environments of the elastic self-erecting tower crane."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from crane_env.envs import metrics
from crane_env.envs.core import OBS_FIELDS, TaskCore
from crane_env.model import kernels as _k
from crane_env.model.simulation import n_substeps


def _obs_table(fields) -> str:
    rows = ["| index | observation | unit | low | high |", "|---|---|---|---|---|"]
    for i, (n, u, lo, hi) in enumerate(fields):
        rows.append(f"| {i} | {n} | {u} | {lo:g} | {hi:g} |")
    return "\n".join(rows)


class CraneEnv(gym.Env[np.ndarray, np.ndarray], EzPickle):
    """One crane, one task: base of :class:`CraneTransportEnv` and :class:`CraneSwayDampingEnv`."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}
    task = "transport"

    def __init__(
        self,
        render_mode: str | None = None,
        crane: str | None = None,
        randomization: str | dict = "train",
        control_period: float = 0.1,
        reward_weights: dict[str, float] | None = None,
        full_state: bool = False,
        sensor_noise: bool | dict[str, float] = False,
        imu_positions: tuple[float, float] | None = None,
        position_tolerance: float = 0.3,
        sway_tolerance: float = 0.1,
        hold_time: float = 3.0,
        dt: float | None = None,
        modal_grid: tuple[int, int] = (8, 8),
        structural_damping: float = 0.01,
        effects: dict[str, dict[str, float]] | None = None,
    ) -> None:
        task_kwargs = {
            "randomization": randomization,
            "control_period": control_period,
            "reward_weights": reward_weights,
            "full_state": full_state,
            "sensor_noise": sensor_noise,
            "imu_positions": imu_positions,
            "position_tolerance": position_tolerance,
            "sway_tolerance": sway_tolerance,
            "hold_time": hold_time,
            "dt": dt,
            "modal_grid": modal_grid,
            "structural_damping": structural_damping,
            "effects": effects,
        }
        EzPickle.__init__(self, render_mode=render_mode, crane=crane, **task_kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        from crane_env.datasheet.structure import load_parameters

        self.core = TaskCore(self.task, load_parameters(crane), **task_kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / control_period)}
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)
        self.episode = None
        self._pts = np.zeros((1, 3, 6))
        self._sens = np.zeros((1, 12))
        self._renderer = None

    # ----------------------------------------------------------------- helpers
    def _observe_kernels(self) -> None:
        """Points and IMU signals of the current state into ``_pts``/``_sens`` (one call)."""
        self._X1[0] = self.episode.x
        _k.observe_batch(self.variant_index, self._X1, self._P1, self._S1, self._pts, self._sens)

    def _observe(self) -> np.ndarray:
        self._observe_kernels()
        return self.core.observe(self.episode, self._pts[0], self._sens[0], self.np_random)

    def _reset_info(self) -> dict[str, Any]:
        return self.core.reset_info(self.episode)

    # ------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``options`` fixes or redraws randomised values (see randomization)."""
        super().reset(seed=seed)
        self.episode = self.core.new_episode(self.np_random, options)
        m = self.episode.model
        self.n_substeps = n_substeps(self.core.control_period, m.dt)
        self.variant_index = m.variant_index
        self._X1 = np.empty((1, m.n_x))
        self._P1 = m.p[None, :]
        self._S1 = self.core.imu[None, :]
        obs = self._observe()
        if self.render_mode == "human":
            self.render()
        return obs, self._reset_info()

    def step(self, action):
        """Apply drive accelerations (normalised to [-1, 1]) for one control period."""
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        ep = self.episode
        a_cmd = self.core.command(action)
        # on a blow-up ep.x keeps the last finite state for the observation
        status, n_sat, applied = self.core.advance(ep, a_cmd, self.n_substeps)
        if status == _k.OK:
            self._observe_kernels()
        reward, terminated, info = self.core.evaluate(
            ep, action, self._pts[0], status, n_sat, applied
        )
        obs = self.core.observe(ep, self._pts[0], self._sens[0], self.np_random)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    # --------------------------------------------------------------- metrics
    @property
    def points(self) -> np.ndarray:
        """(3, 6) positions [m] of :data:`crane_env.model.coordinates.POINT_NAMES` at the
        last observation (a copy; after a numerical failure, of the last finite state)."""
        return self._pts[0].copy()

    def payload_sway(self) -> float:
        """Horizontal distance [m] of the payload from the point below the trolley at the
        last observation (:func:`crane_env.envs.metrics.payload_sway`)."""
        return metrics.payload_sway(self._pts[0])

    def residual_sway(self, speeds: list | None = None) -> float:
        """Largest payload swing [m] while the drives brake to rest after the current state
        (:func:`crane_env.envs.metrics.residual_sway`; the episode is left as it was)."""
        if self.episode is None:
            raise RuntimeError("call reset() before residual_sway()")
        return metrics.residual_sway(self.core, self.episode, speeds)

    def render(self):
        """``rgb_array``: a (H, W, 3) frame; ``human``: show it in a window."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; set render_mode at construction"
            )
            return None
        if self.episode is None:
            raise RuntimeError("call reset() before render()")
        from crane_env.envs.render import CraneRenderer

        ep = self.episode
        if self._renderer is None:
            self._renderer = CraneRenderer(ep.model)
        frame = self._renderer.render(ep.model, ep.x, target=ep.target_point)
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


_COMMON_DOC = """
## Action Space

`Box(-1, 1, (3,), float32)`: commanded drive accelerations, scaled by the data
sheet's limits: slewing `gamma_ddot` (0.02 rad/s^2 on the reference crane),
trolley `x_tr_ddot` (0.4 m/s^2) and hoist `l_ddot` (0.5 m/s^2; positive lowers
the hook). Held for one control period (0.1 s by default). The drive model
enforces speed and position limits; when it cuts a command,
`info["saturated"]` is True and `info["applied_acceleration"]` holds what was
applied (the mean over the control period). With the `drive_lag` effect the
drives follow the command through a first-order lag of time constant `tau`
[s] before those limits (`info["applied_acceleration"]` is then the lagged,
limited mean; the lag output, zero at every reset, is
`info["drive_lag_state"]` [rad/s^2, m/s^2, m/s^2]). A non-finite action
raises `ValueError`.

## Observation Space

`Box(low, high, float32)` with finite bounds; values are clipped into them.
What an industrial anti-sway controller measures (`full_state=False`):

{table}

`full_state=True` gives the 26 model coordinates and rates (gamma as the
error to the target), the targets and payload, hook and sling instead.
`sensor_noise=True` (or a dict of standard deviations, keys `encoder`,
`speed`, `rope_angle`, `rope_rate`, `gyro`, `load_cell`) adds Gaussian noise
drawn from `self.np_random`.

## Rewards

Per step: `progress` (metres of payload approach to the target) - `time`
- `pendulum` (squared payload sway amplitude: per mode, the payload swing
relative to the trolley that the mode's energy stands for, summed in squares;
a simple pendulum of length L holding E swings by sqrt(2 E L / (m g)), a
double-pendulum mode, which mostly swings the hook, by much less, and a
structural mode by the small rope angle it carries; `info["sway_m"]`) -
`structural` (modal structural energy per 100 J) -
`setpoint` (squared distance to the set point) - `drive_speed` (squared drive
speeds relative to their limits; both sway damping only) - `action`
- `action_rate` + `success` (once, on arrival) - `arrival_sway` (once, on
arrival: the sway left then, per sway tolerance; weight 0 by
default) + `failure` (-10 on numerical instability). Weights are the
`reward_weights` kwarg; every term is in `info["reward_terms"]` and the
terms sum to the reward. The modal energies come from
:class:`crane_env.modal.energy.ModalEnergy` (one linearisation shared with the modal
analysis and the baselines).

## Randomisation

Declared as data in :mod:`crane_env.envs.randomization`: payload mass
(within the load chart), hook mass, rope and sling length, trolley start and
target, slewing target, five structural stiffness factors (+-15 %), initial
sway. `randomization="held_out"` selects the held-out evaluation range
(heavier payloads, longer ropes, +-20 % stiffness); `"field"` and
`"field_train"` (its narrower training counterpart, on its own seed stream)
also draw per episode the model extensions (drive lag, slewing-gear, rope
and vertical jib elasticity, modal damping), +-25 % stiffness, a load-cell
bias (the observed payload is the biased reading, the simulation carries
the true one) and switch the sensor noise on (docs/envs.md); a dict
overrides single entries; `reset(options={{...}})` fixes values for one
episode. Drawn values are in `info["randomization"]`.

## Episode End

Truncation by `TimeLimit` (`max_episode_steps`). Termination with
`info["termination_reason"]`: `"arrived"` (transport only) or
`"numerical instability: ..."`: a blow-up never yields NaN observations.

## Arguments

`render_mode`, `crane` (data-sheet path, default: embedded reference),
`randomization`, `control_period` [s], `reward_weights`, `full_state`,
`sensor_noise`, `imu_positions` (jib IMU from the jib root, tower IMU from the
tower foot [m]; default jib tip and tower top), `position_tolerance` [m],
`sway_tolerance` [m], `hold_time` [s], `dt` (integrator step [s]), `modal_grid`
(trolley x rope nodes of the interpolated modal basis behind the energy terms,
over the whole trolley travel and hoist range; default (8, 8), see the README
for its accuracy), `structural_damping` (modal damping ratio of the structural
modes, eq. (40), default 0.01; the paper's model itself is undamped), `effects`
(model extensions of `crane_env.model.extensions` by name with their parameters, e.g.
`{{"rope_elasticity": {{"ea_per_fall": 2e6}}, "pendulum_damping": {{"zeta_p": 0.01}}}}`:
`structural_damping` (overrides the argument of that name), `pendulum_damping`,
`drive_lag` (`{{"drive_lag": {{"tau": 0.3}}}}`: first-order lag of the drive
accelerations, see the action space) and the three that add degrees of
freedom; `full_state` still reports the 26 base states and no lag state).

## Version History

* v0: initial version.
"""


class CraneTransportEnv(CraneEnv):
    """Move the payload to a target and hold it there with little residual sway.

    The episode starts at rest (with a small random initial sway) at slewing
    angle 0 and a random trolley position and rope length, and ends
    (terminated, `"arrived"`) once the payload has stayed within
    `position_tolerance` of the target point (horizontally; rope length
    likewise), with the payload sway amplitude (`info["sway_m"]`) below
    `sway_tolerance` and the slewing and trolley drives at rest (below 1e-3
    rad/s and 0.01 m/s), for `hold_time` seconds.
    """

    task = "transport"


class CraneSwayDampingEnv(CraneEnv):
    """Damp payload sway and structural vibration while staying near the set point.

    The crane starts swinging and vibrating: random rope and sling angles, a
    random slewing deflection of the jib, and in about half of the episodes
    the structure still deflected as before a lift-off (the payload's weight
    arrives at t = 0). The set point is the start position of the drives.
    Only truncated by the time limit (or terminated on numerical instability).
    """

    task = "sway_damping"


for _cls in (CraneTransportEnv, CraneSwayDampingEnv):
    _cls.__doc__ = (_cls.__doc__ or "") + _COMMON_DOC.format(table=_obs_table(OBS_FIELDS))
