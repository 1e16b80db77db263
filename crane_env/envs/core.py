"""Task logic shared by the single and the vector environments.

Nothing here knows Gymnasium: :class:`TaskCore` draws an episode from a
random generator, builds its crane model and modal-energy basis, turns a
state into an observation and computes reward and termination. The single
env (:mod:`crane_env.envs.crane`) and the vector env
(:mod:`crane_env.envs.vector`) call the same functions, so that a vector env
steps exactly like N single envs with the same seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from crane_env.envs import randomization as rnd
from crane_env.envs.observation import default_obs, noise_vector
from crane_env.modal.energy import ModalEnergy
from crane_env.model import kernels as _k
from crane_env.model.coordinates import N_X, Q_NAMES, QA, QA_DOT, ROPE_ANGLES
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel

TASKS = ("transport", "sway_damping")

# state indices (crane_env.model.coordinates): drive positions and speeds, rope and sling
# angles, the jib's slewing bending coordinates
_GAMMA, _X_TR, _L = range(QA.start, QA.stop)
_GAMMA_DOT, _X_TR_DOT, _L_DOT = range(QA_DOT.start, QA_DOT.stop)
_PHI_X, _PHI_Y = range(ROPE_ANGLES.start, ROPE_ANGLES.stop)
_PSI_X, _PSI_Y = Q_NAMES.index("psi_x"), Q_NAMES.index("psi_y")
_Q_V1, _Q_V2 = Q_NAMES.index("q_v1"), Q_NAMES.index("q_v2")

#: Default observation: (name, unit, low, high). See the env docstrings.
OBS_FIELDS: tuple[tuple[str, str, float, float], ...] = (
    ("gamma_error", "rad", -math.pi, math.pi),
    ("gamma_dot", "rad/s", -0.5, 0.5),
    ("x_tr", "m", 0.0, 50.0),
    ("x_tr_error", "m", -50.0, 50.0),
    ("x_tr_dot", "m/s", -5.0, 5.0),
    ("l", "m", 0.0, 50.0),
    ("l_error", "m", -50.0, 50.0),
    ("l_dot", "m/s", -5.0, 5.0),
    ("phi_x", "rad", -1.0, 1.0),
    ("phi_y", "rad", -1.0, 1.0),
    ("phi_x_dot", "rad/s", -5.0, 5.0),
    ("phi_y_dot", "rad/s", -5.0, 5.0),
    ("jib_gyro_x", "rad/s", -1.0, 1.0),
    ("jib_gyro_y", "rad/s", -1.0, 1.0),
    ("jib_gyro_z", "rad/s", -1.0, 1.0),
    ("tower_gyro_x", "rad/s", -1.0, 1.0),
    ("tower_gyro_y", "rad/s", -1.0, 1.0),
    ("tower_gyro_z", "rad/s", -1.0, 1.0),
    ("payload_mass", "kg", 0.0, 10000.0),
    ("last_action_slew", "-", -1.0, 1.0),
    ("last_action_trolley", "-", -1.0, 1.0),
    ("last_action_hoist", "-", -1.0, 1.0),
)
#: Extra fields of the ``full_state`` observation (after the 26-state, gamma as error).
FULL_EXTRA = (
    ("gamma_target", "rad", -10 * math.pi, 10 * math.pi),
    ("x_tr_target", "m", 0.0, 50.0),
    ("l_target", "m", 0.0, 50.0),
    ("payload_mass", "kg", 0.0, 10000.0),
    ("hook_mass", "kg", 0.0, 1000.0),
    ("sling_length", "m", 0.0, 10.0),
)
_STATE_BOUND = np.array(
    [0.5, 0.5, 0.5, 0.5, 5.0, 5.0, 1.5, 1.5, 1.5, 1.5, math.pi, 50.0, 50.0]
    + [5.0] * 10
    + [0.5, 5.0, 5.0]
)

#: Default sensor noise (standard deviations) when ``sensor_noise=True``.
DEFAULT_NOISE = {
    "encoder": 1e-4,  # drive positions [rad or m]
    "speed": 1e-3,  # drive speeds [rad/s or m/s]
    "rope_angle": 2e-3,  # rope angle sensor [rad]
    "rope_rate": 5e-3,  # its rates [rad/s]
    "gyro": 2e-4,  # IMU angular rates [rad/s]
    "load_cell": 20.0,  # payload mass [kg]
}

DEFAULT_WEIGHTS = {
    "transport": {
        "progress": 1.0,  # per metre of payload approach to the target
        "time": 0.2,  # per second
        "pendulum": 2.0,  # per second at 1 m payload sway amplitude (squared)
        "structural": 0.1,  # per second at 100 J structural energy
        "action": 0.01,  # per second at full drive effort (squared)
        "action_rate": 0.05,  # per second at a full-scale change per step (squared)
        "success": 50.0,  # once, on arrival
        # once, on arrival: penalty per sway tolerance of the sway left at that moment
        "arrival_sway": 0.0,
    },
    "sway_damping": {
        "progress": 0.0,
        "time": 0.0,
        "pendulum": 1.0,
        "structural": 0.05,
        "setpoint": 0.5,  # per second at 1 m payload distance from the set point (squared)
        "drive_speed": 1.0,  # per second at full drive speed (squared, mean of the drives)
        "action": 0.01,
        "action_rate": 0.05,
        "success": 0.0,
        "arrival_sway": 0.0,
    },
}


@dataclass
class Episode:
    """One episode of one sub-environment."""

    drawn: dict[str, float]  # randomised values (SI)
    params: CraneParameters
    op: OperatingPoint
    model: CraneModel
    energy: ModalEnergy
    target: np.ndarray  # (3,) gamma, x_tr, l [rad, m, m]
    target_point: np.ndarray  # (3,) payload target in the Newtonian frame [m]
    x: np.ndarray  # (26,) state
    steps: int = 0
    hold: float = 0.0  # [s] time the arrival condition has held
    last_action: tuple[float, float, float] = (0.0, 0.0, 0.0)  # normalised, clipped
    distance: float = 0.0  # [m] payload to target at the previous step
    done_reason: str = ""
    #: (3,) drive-lag output [rad/s^2, m/s^2, m/s^2] (``drive_lag`` effect; zero at the
    #: reset: drives at rest); None without the effect
    lag: np.ndarray | None = None
    tau: float | None = None  # [s] the drive lag's time constant (None: no lag)
    #: [kg] payload the load cell reports, without its noise (None: the true payload)
    load_cell: float | None = None
    #: standard deviations of the observation noise (None: no noise)
    noise_sd: np.ndarray | None = None
    #: the episode's own generator (``seed_stream``), also for its noise; None: the env's
    rng: np.random.Generator | None = None

    @property
    def payload_reading(self) -> float:
        """[kg] The payload the load cell reports (its bias, not its noise)."""
        return self.op.payload_mass if self.load_cell is None else self.load_cell


class TaskCore:
    """Configuration and logic of one task (see the env docstrings for the meaning)."""

    def __init__(
        self,
        task: str = "transport",
        params: CraneParameters | None = None,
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
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if params is None:
            from crane_env.datasheet.structure import load_parameters

            params = load_parameters()
        self.task = task
        self.params = params
        self.randomization = rnd.resolve(task, randomization)
        if not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(
                f"control_period must be a positive number of seconds, got {control_period}"
            )
        self.control_period = float(control_period)
        self.dt = dt
        base = DEFAULT_WEIGHTS[task]
        unknown = set(reward_weights or {}) - set(base)
        if unknown:
            raise ValueError(f"unknown reward weight(s) {sorted(unknown)}; known: {sorted(base)}")
        self.weights = {**base, **(reward_weights or {})}
        self.full_state = bool(full_state)
        if self.full_state and sensor_noise:
            raise ValueError("sensor_noise applies to the default observation; full_state is exact")
        if sensor_noise is True:
            self.noise = dict(DEFAULT_NOISE)
        elif not sensor_noise:
            self.noise = None
        else:
            unknown = set(sensor_noise) - set(DEFAULT_NOISE)
            if unknown:
                raise ValueError(
                    f"unknown sensor_noise key(s) {sorted(unknown)}; known: {sorted(DEFAULT_NOISE)}"
                )
            self.noise = {**{k: 0.0 for k in DEFAULT_NOISE}, **sensor_noise}
        self.imu = np.array(
            imu_positions if imu_positions is not None else (params.l_j, params.h_tl + params.h_tu),
            float,
        )
        self._noise_sd = noise_vector(self.noise or {})
        # the field ranges' sensor_noise entry scales these (the env's noise, else the default)
        self._field_noise_sd = noise_vector(self.noise or DEFAULT_NOISE)
        if len(modal_grid) != 2 or min(modal_grid) < 2:
            raise ValueError(f"modal_grid must be two node counts >= 2, got {modal_grid}")
        self.modal_grid = (int(modal_grid[0]), int(modal_grid[1]))
        if not (math.isfinite(structural_damping) and 0.0 <= structural_damping < 1.0):
            raise ValueError(f"structural_damping must be in [0, 1), got {structural_damping}")
        self.structural_damping = float(structural_damping)
        from crane_env.model.extensions import DOF_EXTENSIONS, validate_effects

        effects = validate_effects(effects)
        # drive lag: time constant [s] of the compiled lagged step (None: no lag); the lag
        # state lives in each episode (Episode.lag), the episode's model is left as it is
        self.drive_lag_tau: float | None = (
            effects["drive_lag"]["tau"] if "drive_lag" in effects else None
        )
        # damping extensions set the modal damping ratios (eq. 40) of the episode's model
        self.damping = {"structural": self.structural_damping}
        if "structural_damping" in effects:  # overrides the argument
            self.structural_damping = self.damping["structural"] = effects[
                "structural_damping"
            ]["zeta_s"]
        if "pendulum_damping" in effects:
            self.damping["pendulum"] = effects["pendulum_damping"]["zeta_p"]
        # the ones that add degrees of freedom go to extensions.build_model
        self.effects = {k: v for k, v in effects.items() if k in DOF_EXTENSIONS}
        # extensions drawn per episode (field ranges): not also fixed by effects=
        drawn_ext = rnd.drawn_extensions(self.randomization)
        if drawn_ext & set(effects):
            raise ValueError(
                f"effects {sorted(drawn_ext & set(effects))} are drawn per episode by the "
                "randomization table: set them in one place"
            )
        #: True if the episodes have a drive lag (effects= or a drawn drive_lag_tau)
        self.lagged = self.drive_lag_tau is not None or "drive_lag" in drawn_ext
        # drawn extra DOFs: one integrator step for the whole range (crane_env.envs.field)
        self._drawn_dofs = bool(drawn_ext & set(DOF_EXTENSIONS))
        self._range_dt = dt
        if dt is None and self._drawn_dofs:
            from crane_env.envs.field import common_step

            self._range_dt = common_step(self.randomization, params, self.effects)
        self.tol_pos = float(position_tolerance)
        self.tol_sway = float(sway_tolerance)
        self.hold_time = float(hold_time)
        #: Scale of the arrival's drive-rest thresholds (slewing 1e-3 rad/s, trolley
        #: 1e-2 m/s), and the share of the drawn move (start to target) a transport
        #: episode asks for: 1 for the task as specified; a training curriculum
        #: (agents.curriculum) changes them between episodes
        self.rest_speed_scale = 1.0
        self.move_scale = 1.0
        self.v_max = (params.slewing.max_speed, params.trolley.max_speed, params.hoist.max_speed)
        self.a_max = np.array(
            [
                params.slewing.max_acceleration,
                params.trolley.max_acceleration,
                params.hoist.max_acceleration,
            ]
        )
        fields = OBS_FIELDS
        if self.full_state:
            from crane_env.model.simulation import STATE_NAMES

            units = ["rad"] * 4 + ["m"] * 2 + ["rad"] * 4 + ["rad", "m", "m"]
            units += [u + "/s" for u in units]
            fields = (
                tuple(
                    (("gamma_error" if n == "gamma" else n), u, -b, b)
                    for n, u, b in zip(STATE_NAMES, units, _STATE_BOUND, strict=True)
                )
                + FULL_EXTRA
            )
        self.obs_fields = fields
        self.obs_low = np.array([f[2] for f in fields], dtype=np.float32)
        self.obs_high = np.array([f[3] for f in fields], dtype=np.float32)

    # ------------------------------------------------------------------ draws
    def _draw(
        self, rng: np.random.Generator, key: str, spec: Any, cap: float | None = None
    ) -> float:
        if isinstance(spec, dict):
            hi = cap if spec["high"] == "load_chart" else spec["high"]
            lo = min(spec["low"], hi)
            return float(rng.uniform(lo, hi))
        return float(spec)

    def new_episode(self, rng: np.random.Generator, options: dict | None = None) -> Episode:
        """Draw an episode (all draws from ``rng``, in a fixed order) and build its model.

        Order: the table's entries (payload mass last), the initial sway's phases, then
        the field keys present (:data:`crane_env.envs.randomization.FIELD_KEYS`); with a
        ``seed_stream`` all of them from :func:`crane_env.envs.randomization.stream_generator`.
        """
        table = dict(self.randomization)
        for key, spec in (options or {}).items():
            if key not in table or key == "seed_stream":
                known = sorted(set(table) - {"seed_stream"})
                raise ValueError(f"unknown reset option {key!r}; known: {known}")
            table[key] = rnd.validate_entry(key, spec)
        stream = None
        if "seed_stream" in table:
            rng = stream = rnd.stream_generator(rng, table["seed_stream"])
        p = self.params
        tr_lo, tr_hi = p.trolley.min_position, p.trolley.max_position
        l_lo, l_hi = p.hoist.min_position, p.hoist.max_position
        d: dict[str, float] = {}
        order = [k for k in table if k not in rnd.LATE_KEYS]
        for key in order:
            d[key] = self._draw(rng, key, table[key])
        x_start = float(np.clip(d["trolley_start"], tr_lo, tr_hi))
        x_target = float(np.clip(d.get("trolley_target", x_start), tr_lo, tr_hi))
        cap = min(p.max_payload(x_start), p.max_payload(x_target))
        d["payload_mass"] = self._draw(rng, "payload_mass", table["payload_mass"], cap)
        if d["payload_mass"] > cap + 1e-9:
            raise ValueError(
                f"payload_mass {d['payload_mass']} kg exceeds the load chart ({cap:.0f} kg at "
                f"{max(x_start, x_target)} m)"
            )
        phases = (  # [rad] directions of the initial sway and sling sway (sway damping)
            rng.uniform(0.0, 2.0 * math.pi),
            rng.uniform(0.0, 2.0 * math.pi) if self.task == "sway_damping" else 0.0,
        )
        for key in rnd.FIELD_KEYS:  # after every other draw: see the randomization module
            if key in table:
                d[key] = self._draw(rng, key, table[key])
        scales = {k.removeprefix("stiffness_"): d[k] for k in rnd.STIFFNESS_KEYS}
        params = p.scaled(1.0, **scales)
        op = OperatingPoint(d["payload_mass"], d["hook_mass"], d["sling_length"])
        kw = {} if self.dt is None else {"dt": self.dt}
        effects = self.effects
        if self._drawn_dofs:  # extra DOFs drawn per episode: the range's one step
            from crane_env.envs.field import dof_effects, episode_parameters

            effects = {**effects, **dof_effects(d, p)}
            params = episode_parameters(params, d)
            kw = {"dt": self._range_dt}
        if effects:
            from crane_env.model.extensions import build_model

            model = build_model(params, op, effects, **kw)
            if not kw:  # stiff extra DOFs: a divisor of the default step that is stable
                dt0 = model.dt
                n = math.ceil(dt0 / model.stable_step(x_start, l_lo) - 1e-9)
                if n > 1:
                    model = build_model(params, op, effects, dt0 / n)
        else:
            model = CraneModel(params, op, **kw)
        l0 = float(np.clip(d["rope_length"], l_lo, l_hi))
        if self.task == "transport":
            target = np.array(
                [d["slewing_target"], x_target, float(np.clip(d["rope_target"], l_lo, l_hi))]
            )
            if self.move_scale != 1.0:  # a shorter move toward the same target
                start = np.array([0.0, x_start, l0])
                target = start + self.move_scale * (target - start)
        else:
            target = np.array([0.0, x_start, l0])
        # the modal basis covers the whole trolley travel and hoist range: a policy may go anywhere
        grid = self.modal_grid
        energy = ModalEnergy(model=model, n_trolley=grid[0], n_rope=grid[1])
        damping = {**self.damping, **rnd.drawn_damping(d)}  # drawn ones override the env's
        if any(z > 0.0 for z in damping.values()):  # modal damping, eq. (40)
            from crane_env.modal.damping import apply_damping

            apply_damping(model, x_start, l0, damping)
            model.D = model.D + getattr(model, "gear_damping", 0.0)  # slewing_compliance
        x = self._initial_state(phases, model, d, x_start, l0)
        rest_t = model.rest_state(gamma=target[0], x_tr=target[1], l=target[2])
        target_point = model.points(rest_t)["payload"]
        if "sensor_noise" in d and not self.full_state:  # the full state is exact
            noise_sd = self._field_noise_sd * d["sensor_noise"]
        else:
            noise_sd = self._noise_sd if self.noise is not None else None
        ep = Episode(
            drawn=d,
            params=params,
            op=op,
            model=model,
            energy=energy,
            target=target,
            target_point=target_point,
            x=x,
            lag=np.zeros(3) if self.lagged else None,
            tau=d.get("drive_lag_tau", self.drive_lag_tau),
            load_cell=(
                d["payload_mass"] * (1.0 + d["load_cell_bias"]) if "load_cell_bias" in d else None
            ),
            noise_sd=noise_sd,
            rng=stream,
        )
        ep.distance = self._distance(ep, model.points(x)["payload"])
        return ep

    def _initial_state(
        self, phases: tuple[float, float], model: CraneModel, d: dict, x_tr: float, l: float
    ) -> np.ndarray:
        if (
            self.task == "sway_damping"
            and d.get("lift_off", 0.0) > 0.5
            and model.op.payload_mass > 0
        ):
            # lift-off: the structure is still deflected as by the hook alone (same DOFs)
            hook_only = OperatingPoint(0.0, model.op.hook_mass, model.op.sling_length)
            unloaded = CraneModel(model.params, hook_only, model.kinematics, extra=model.extra)
            x = unloaded.rest_state(x_tr=x_tr, l=l)
        else:
            x = model.rest_state(x_tr=x_tr, l=l)
        sway = d.get("initial_sway", 0.0)
        ang, ang2 = phases  # [rad] directions of the initial sway and sling sway
        x[_PHI_X] += sway * math.cos(ang)
        x[_PHI_Y] += sway * math.sin(ang)
        if self.task == "sway_damping":
            s2 = d.get("initial_sling_sway", 0.0)
            if model.op.payload_mass > 0:
                x[_PSI_X] += x[_PHI_X] + s2 * math.cos(ang2)
                x[_PSI_Y] += x[_PHI_Y] + s2 * math.sin(ang2)
            x[_Q_V1] += d.get("jib_deflection", 0.0)
        elif model.op.payload_mass > 0:
            x[_PSI_X] += x[_PHI_X]
            x[_PSI_Y] += x[_PHI_Y]
        return x

    # --------------------------------------------------------------- per step
    def _distance(self, ep: Episode, payload: np.ndarray) -> float:
        return float(np.linalg.norm(payload - ep.target_point))

    def command(self, action: np.ndarray) -> np.ndarray:
        """Drive accelerations [rad/s^2, m/s^2, m/s^2] for a normalised action in [-1, 1]."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            a = a.reshape(-1)
            if a.shape != (3,):
                raise ValueError(f"action must have 3 entries, got shape {np.shape(action)}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a}")
        return np.minimum(np.maximum(a, -1.0), 1.0) * self.a_max

    def advance(self, ep: Episode, a_cmd: np.ndarray, n_steps: int) -> tuple[int, int, np.ndarray]:
        """Integrate the episode's model ``n_steps`` integrator steps with commands ``a_cmd``.

        ``ep.x`` (and with the ``drive_lag`` effect ``ep.lag``) advance only if
        the status is OK: on a blow-up they keep their last finite values.
        Returns ``(status code, saturated steps, mean applied accelerations (3)
        [rad/s^2, m/s^2, m/s^2])``, as :meth:`crane_env.model.simulation.CraneModel.advance`.
        """
        m = ep.model
        x_new = ep.x.copy()
        if ep.lag is None:
            status, n_sat, applied = m.advance(x_new, a_cmd, n_steps)
        else:
            lag = ep.lag.copy()
            applied = np.empty(3)
            status, n_sat = _k.integrate_lagged(
                m.variant_index, x_new, a_cmd, lag, ep.tau, m.p, m.D, m.frozen, m.lim,
                m.dt, n_steps, applied, m.tab_a, m.tab_b,
            )  # fmt: skip
            if status == _k.OK:
                ep.lag = lag
        if status == _k.OK:
            ep.x = x_new
        return status, n_sat, applied

    def reset_info(self, ep: Episode) -> dict[str, Any]:
        """Info of a reset (single env and each reset row of the vector env)."""
        info: dict[str, Any] = {
            "randomization": dict(ep.drawn),
            "target": ep.target.copy(),
            "target_point": ep.target_point.copy(),
            "payload_mass": ep.op.payload_mass,
        }
        if ep.load_cell is not None:  # field ranges: what the load cell reports [kg]
            info["load_cell_payload"] = ep.load_cell
        if ep.lag is not None:
            info["drive_lag_state"] = ep.lag.copy()
        return info

    def observe(
        self, ep: Episode, pts: np.ndarray, sens: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Observation (float32, clipped to its bounds) from the state and kernel outputs.

        The noise comes from ``rng`` (the env's), or from the episode's own generator
        (``ep.rng``, a range with a ``seed_stream``).
        """
        x = ep.x
        out = np.empty(len(self.obs_low))
        if self.full_state:
            out[:N_X] = x[:N_X]  # the base states (extended variant: extra DOFs not observed)
            out[N_X : N_X + 3] = ep.target
            out[N_X + 3 :] = (ep.op.payload_mass, ep.op.hook_mass, ep.op.sling_length)
            out[_GAMMA] = (x[_GAMMA] - ep.target[0] + math.pi) % (2.0 * math.pi) - math.pi
        else:
            default_obs(x, ep.target, sens, ep.payload_reading, ep.last_action, out)
            if ep.noise_sd is not None:
                out += ep.noise_sd * (rng if ep.rng is None else ep.rng).standard_normal(out.shape)
        np.clip(out, self.obs_low, self.obs_high, out=out)
        return out.astype(np.float32)

    def _speed2(self, x: np.ndarray) -> float:
        """Mean squared drive speed relative to the speed limits."""
        v = self.v_max
        return float(
            ((x[_GAMMA_DOT] / v[0]) ** 2 + (x[_X_TR_DOT] / v[1]) ** 2 + (x[_L_DOT] / v[2]) ** 2)
            / 3.0
        )

    def sway_amplitude(self, ep: Episode, *, x: np.ndarray | None = None) -> float:
        """Payload sway amplitude [m] of the episode's state (or of ``x``).

        Root sum of squares over the modes of the payload swing (horizontal,
        relative to the trolley) that each mode's energy stands for
        (:meth:`crane_env.modal.energy.ModalEnergy.groups`). For a simple pendulum of
        length L carrying m at energy E this is ``sqrt(2 E L / (m g))``.
        """
        return ep.energy.groups(ep.x if x is None else x)[2]

    def evaluate(
        self,
        ep: Episode,
        action: np.ndarray,
        pts: np.ndarray,
        status: int,
        n_sat: int,
        applied: np.ndarray,
    ) -> tuple[float, bool, dict]:
        """Reward, termination and info after a control step (state already in ``ep.x``)."""
        w = self.weights
        dt = self.control_period
        ep.steps += 1
        info: dict[str, Any] = {"saturated": bool(n_sat > 0), "applied_acceleration": applied}
        if ep.lag is not None:  # drive_lag: the lag output after the step (before the limits)
            info["drive_lag_state"] = ep.lag.copy()
        if status != _k.OK:
            ep.done_reason = f"numerical instability: {_k.STATUS_TEXT[status]}"
            terms = {
                k: 0.0
                for k in (
                    "progress",
                    "time",
                    "pendulum",
                    "structural",
                    "setpoint",
                    "drive_speed",
                    "action",
                    "action_rate",
                    "success",
                    "arrival_sway",
                )
            }
            terms["failure"] = -10.0
            info.update(reward_terms=terms, termination_reason=ep.done_reason, success=False,
                        is_success=False)  # fmt: skip
            return float(sum(terms.values())), True, info
        x = ep.x
        e_pend, e_struct, sway = ep.energy.groups(x)  # [J], [J], [m]
        tp = ep.target_point
        dx, dy, dz = pts[0, 5] - tp[0], pts[1, 5] - tp[1], pts[2, 5] - tp[2]
        horiz = math.sqrt(dx * dx + dy * dy)  # [m]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)  # [m]
        a0, a1, a2 = (min(max(float(v), -1.0), 1.0) for v in action)  # normalised, clipped
        l0, l1, l2 = ep.last_action
        effort = (a0 * a0 + a1 * a1 + a2 * a2) / 3.0
        rate = ((a0 - l0) ** 2 + (a1 - l1) ** 2 + (a2 - l2) ** 2) / 3.0
        terms = {
            "progress": w["progress"] * (ep.distance - dist),
            "time": -w["time"] * dt,
            "pendulum": -w["pendulum"] * sway * sway * dt,
            "structural": -w["structural"] * max(e_struct, 0.0) / 100.0 * dt,
            "setpoint": -w.get("setpoint", 0.0) * dist * dist * dt,
            "drive_speed": -w.get("drive_speed", 0.0) * self._speed2(x) * dt,
            "action": -w["action"] * effort * dt,
            "action_rate": -w["action_rate"] * rate * dt,
            "success": 0.0,
            "arrival_sway": 0.0,
            "failure": 0.0,
        }
        ep.distance = dist
        ep.last_action = (a0, a1, a2)
        arrived = (
            horiz < self.tol_pos
            and abs(x[_L] - ep.target[2]) < self.tol_pos
            and sway < self.tol_sway
            and abs(x[_GAMMA_DOT]) < 1e-3 * self.rest_speed_scale
            and abs(x[_X_TR_DOT]) < 1e-2 * self.rest_speed_scale
        )
        ep.hold = ep.hold + dt if arrived else 0.0
        terminated = False
        success = False
        if self.task == "transport" and ep.hold >= self.hold_time - 1e-9:
            terminated = success = True
            terms["success"] = w["success"]
            terms["arrival_sway"] = -w["arrival_sway"] * sway / self.tol_sway
            ep.done_reason = "arrived"
        info.update(
            reward_terms=terms,
            success=success,
            is_success=success,  # SB3's Monitor / EvalCallback success rate
            distance_m=dist,
            horizontal_error_m=horiz,
            sway_m=sway,
            pendulum_energy_j=e_pend,
            structural_energy_j=e_struct,
            jib_tip_deflection_m=float(ep.x[_Q_V1] + ep.x[_Q_V2]),
            time_s=ep.steps * dt,
        )
        if terminated:
            info["termination_reason"] = ep.done_reason
        return float(sum(terms.values())), terminated, info
