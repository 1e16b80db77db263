"""Gain-scheduled LQR baseline: tracks a shaped, nonlinearly planned reference and its swing.

The design (reduced modal model, discrete LQR, steady-state Kalman filter of the
pendulum and observer modes, gain schedule over trolley position and rope
length) is :mod:`agents.baselines.lqr_design`. This module is the policy: at
reset it designs the schedule and the episode's reference, at every control
period it filters the measured rope angles and applies

.. math:: u = a_{ref} - K (z - z_{ref}), \\qquad
   \\text{action} = \\mathrm{clip}(u / a_{max}, -1, 1),

with ``z = [e_gamma, e_x, e_l, de_gamma, de_x, de_l, eta_s, deta_s, eta_r,
deta_r, (observer modes)]`` the drive errors relative to the target, their
rates and the estimated modal state, ``K`` interpolated bilinearly at the
measured ``x_tr`` and ``l``. The reference ``(e_ref, de_ref, a_ref)`` is a
trapezoid using ``accel_fraction`` / ``speed_fraction`` of the drive limits,
ZVD-shaped on the modal pendulum frequencies
(:func:`agents.baselines.shapers.shape_profiles`) and re-planned on the
nonlinear design model so that it ends without swing
(:func:`agents.baselines.planning.plan_reference`); its modal part ``z_ref`` is
the observer's estimate along that plan (:meth:`LQRPolicy.observed_reference`)
or the design model's modal response to it (:meth:`LQRPolicy.modal_response`,
``eta+ = Ao eta + Bo a_ref``). After the reference ends the LQR regulates to
the target at rest. Weights: Bryson's rule in metres at the payload
(:func:`agents.baselines.lqr_design.weights`).

The design notes and their measurements are in ``docs/agents.md``.
"""

from __future__ import annotations

import math
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from agents.baselines.lqr_design import (
    RADIAL_SEPARATION,
    DesignSettings,
    PackedSchedule,
    closed_loop,
    closed_loop_eigenvalues,
    design,
    design_schedule,
    discretise,
    interpolate,
    reduced_model,
)
from agents.baselines.planning import METHODS as PLAN_METHODS
from agents.baselines.planning import PlannedReference, plan_reference
from agents.baselines.shapers import SHAPERS, shape_profiles
from agents.baselines.trapezoid import integrate_profile, stack_profiles, trapezoid_profiles
from agents.policy import EpisodeContext
from crane_env.modal.analysis import ModalResult, modal_analysis
from crane_env.modal.energy import ModalEnergy
from crane_env.model.coordinates import Q_NAMES, ROPE_ANGLES, ROPE_RATES
from crane_env.model.simulation import CraneModel

__all__ = [
    "MAX_MODAL", "N_STATE_FEATURES", "OBS_ERR", "OBS_L", "OBS_PHI", "OBS_PHID", "OBS_VEL",
    "OBS_XTR", "RADIAL_SEPARATION", "SHIFT_OMEGA", "SHIFT_ZETA", "LQRPolicy", "closed_loop",
    "closed_loop_eigenvalues", "discretise", "reduced_model",
]  # fmt: skip

#: Observation indices (crane_env.envs.core.OBS_FIELDS) the LQR uses.
OBS_ERR = (0, 3, 6)  # gamma_error [rad], x_tr_error [m], l_error [m]
OBS_VEL = (1, 4, 7)  # gamma_dot [rad/s], x_tr_dot [m/s], l_dot [m/s]
OBS_PHI = (8, 9)  # phi_x, phi_y [rad]
OBS_PHID = (10, 11)  # phi_x_dot, phi_y_dot [rad/s]
OBS_XTR, OBS_L = 2, 5
#: |predicted rope angle or rate| [rad, rad/s] beyond which the observer has diverged
OBSERVER_BOUND = 10.0
#: modal coordinates :meth:`LQRPolicy.state_features` has room for: the two pendulum
#: modes and at most three observer modes (slewing torsion and double pendulum, radial
#: double pendulum)
MAX_MODAL = 5
#: length of :meth:`LQRPolicy.state_features`
N_STATE_FEATURES = 7 + 4 * MAX_MODAL
#: natural frequency [rad/s] and damping ratio of the reference shift's return to the
#: nominal reference (:meth:`LQRPolicy.shift_reference`): critically damped, a shift
#: left alone is back within 2 % of its peak 15 s after the peak
SHIFT_OMEGA, SHIFT_ZETA = 0.4, 1.0
#: pendulum-mode rope angle [rad] (and rate [rad/s]) below which the observer's estimate
#: along the planned reference counts as settled after the reference ends; at most
#: TAIL_MAX [s] (LQRPolicy.observed_reference)
SETTLED, TAIL_MAX = 1e-5, 60.0
#: State indices of the trolley position and rope length [m], the upper rope angles [rad]
#: and their rates [rad/s] (crane_env.model.coordinates).
X_TR, ROPE = Q_NAMES.index("x_tr"), Q_NAMES.index("l")
PHI_X, PHI_Y = range(ROPE_ANGLES.start, ROPE_ANGLES.stop)
PHI_X_DOT, PHI_Y_DOT = range(ROPE_RATES.start, ROPE_RATES.stop)


def filter_decay(
    Phi: np.ndarray, C: np.ndarray, eta: np.ndarray, n_max: int, block: int = 32
) -> np.ndarray:
    """The free decay ``eta_j = Phi^j eta`` (j = 1, 2, ...) of an estimate until it has settled.

    Stops at the first ``eta_j`` whose pendulum-mode rope angles and rates ``C
    eta_j[:4]`` (``C`` (4, 4)) are all below :data:`SETTLED`, or after ``n_max`` steps;
    nothing if ``eta`` has settled already. Returns the rows ``eta_1 ... eta_J`` (J,
    len(eta)), computed ``block`` steps at a time from the stacked powers of ``Phi``.
    """
    m = len(eta)

    def settled(E: np.ndarray) -> np.ndarray:
        return np.abs(E[:, :4] @ C.T).max(axis=1) < SETTLED

    if n_max <= 0 or settled(eta[None])[0]:
        return np.empty((0, m))
    powers = [Phi]
    for _ in range(1, min(block, n_max)):
        powers.append(Phi @ powers[-1])
    P = np.stack(powers)
    chunks = []
    done = 0
    while done < n_max:
        E = (P @ eta)[: n_max - done]
        ok = settled(E)
        if ok.any():
            chunks.append(E[: int(np.argmax(ok)) + 1])
            break
        chunks.append(E)
        done += len(E)
        eta = E[-1]
    return np.vstack(chunks)


class LQRPolicy:
    """Gain-scheduled discrete LQR tracking a shaped reference and its swing (module docstring).

    Parameters
    ----------
    accel_fraction, speed_fraction
        Share of the drive acceleration and speed limits the reference uses.
    sway_weight
        Payload sway displacement [m] that costs as much as 1 m of position error.
    position_weight, speed_weight
        Position error [m] and speed [m/s] scales of Bryson's rule.
    n_trolley, n_rope
        Scheduling grid nodes over the episode's trolley and rope ranges.
    observer_modes
        Carry the torsion and double-pendulum modes in the observer (module
        docstring); False: the pendulum modes only.
    reference_shaper
        ``"ZV"``, ``"ZVD"`` or ``"EI"``: shape the reference's slewing and trolley
        trapezoids on the modal pendulum frequencies; None: plain trapezoids.
    modal_reference
        Track the design model's modal response to the reference (module
        docstring); False: zero pendulum reference.
    nonlinear_reference
        Re-plan the shaped reference on the nonlinear design model so that it
        ends without swing (:func:`agents.baselines.planning.plan_reference`), and
        track the observer's estimate along that plan as modal reference
        (:meth:`observed_reference`; with ``modal_reference`` False the plan is
        used with a zero pendulum reference); False: the linear design's reference
        and modal response (:meth:`modal_response`).
    observer_init
        Start the filter from the first measured rope angles, read as the two
        pendulum modes displaced at rest (least squares; their rates and the
        observer modes at zero), instead of from rest: the
        slow steady-state filter sees 0.7 % of an initial rope angle at the first
        step (``tests/agents/test_baselines.py``), and the feedback then never removes
        most of it. Right for a crane that starts with its drives at rest and its
        ropes swinging together (the transport task); not where the sling or the
        jib also start moving on their own (sway damping), whose rope angles it
        would misread as pendulum sway. None (default): on for transport, off for
        sway damping (measurements in ``docs/agents.md``).
    observer_weight
        Cost of the observer modes' payload swing relative to the pendulum modes'
        (``docs/agents.md``); 0: estimated, not fed back (their gains zero), as in
        ``"LQR-linear"``.
    plan_method
        Iteration of the nonlinear plan (``method`` of
        :func:`agents.baselines.planning.plan_reference`): ``"broyden"`` or ``"fd"``.
    name
        Policy name.

    Attributes
    ----------
    nodes_x, nodes_l
        Scheduling grid [m] after :meth:`reset`.
    schedule
        Per grid node (n_trolley, n_rope, ...): ``K`` (3, 6 + 2 m) LQR gains, ``L``,
        ``Ao``, ``Bo``, ``C`` of the pendulum observer, ``phi0`` rope angles at rest.
    spectral_radius
        (n_trolley, n_rope) largest closed-loop eigenvalue modulus of the design model.
    ref_acc, ref_err, ref_vel, ref_eta
        The episode's reference after :meth:`reset`: (n, 3) accelerations, (n + 1, 3)
        drive errors and speeds, (n_e + 1, 2 m) modal state, n_e >= n
        (:meth:`modal_response`, or :meth:`observed_reference`, which goes on past
        the drives' reference until the estimate has settled).
    plan
        The episode's :class:`agents.baselines.planning.PlannedReference` (None
        without ``nonlinear_reference`` or a reference); where it is not ``ok`` the
        linear reference is used, with a warning.
    """

    def __init__(
        self,
        accel_fraction: float = 0.6,
        speed_fraction: float = 0.9,
        sway_weight: float = 0.1,
        position_weight: float = 1.0,
        speed_weight: float = 1.0,
        n_trolley: int = 3,
        n_rope: int = 5,
        process_noise: float = 0.01,
        angle_noise: float = 0.1,
        rate_noise: float = 0.1,
        observer_modes: bool = True,
        reference_shaper: str | None = "ZVD",
        modal_reference: bool = True,
        nonlinear_reference: bool = True,
        observer_init: bool | None = None,
        observer_weight: float = 1.0,
        plan_method: str = "broyden",
        name: str = "LQR",
    ) -> None:
        if reference_shaper is not None and reference_shaper not in SHAPERS:
            raise ValueError(
                f"reference_shaper must be one of {SHAPERS} or None, got {reference_shaper!r}"
            )
        self.name = name
        self.reference_shaper = reference_shaper
        self.modal_reference = bool(modal_reference)
        self.nonlinear_reference = bool(nonlinear_reference)
        if plan_method not in PLAN_METHODS:
            raise ValueError(f"plan_method must be one of {PLAN_METHODS}, got {plan_method!r}")
        self.plan_method = plan_method
        self.accel_fraction = accel_fraction
        self.speed_fraction = speed_fraction
        self.sway_weight = float(sway_weight)
        self.position_weight = float(position_weight)
        self.speed_weight = float(speed_weight)
        self.n_trolley = int(n_trolley)
        self.n_rope = int(n_rope)
        self.process_noise = float(process_noise)
        self.angle_noise = float(angle_noise)
        self.rate_noise = float(rate_noise)
        self.observer_modes = bool(observer_modes)
        self.observer_init = None if observer_init is None else bool(observer_init)
        self.observer_weight = float(observer_weight)
        if not (self.observer_weight >= 0 and math.isfinite(self.observer_weight)):
            raise ValueError(f"observer_weight must be finite and >= 0, got {observer_weight!r}")
        self._init_filter = False  # observer_init for the episode (reset)
        self._k = 0
        self._last: tuple | None = None  # what state_features() reports (set by act())

    # ---------------------------------------------------------------- design
    @property
    def settings(self) -> DesignSettings:
        """The weights and noise levels of the design (:mod:`agents.baselines.lqr_design`)."""
        return DesignSettings(
            sway_weight=self.sway_weight, position_weight=self.position_weight,
            speed_weight=self.speed_weight, process_noise=self.process_noise,
            angle_noise=self.angle_noise, rate_noise=self.rate_noise,
            observer_modes=self.observer_modes, observer_weight=self.observer_weight,
        )  # fmt: skip

    def design(
        self, model: CraneModel, x_tr: float, l: float, T: float,
        reference: dict[str, np.ndarray] | None = None, radial: bool = True,
        res: ModalResult | None = None,
    ) -> dict:  # fmt: skip
        """Discrete LQR and modal observer at one operating point, with this policy's
        settings and the episode's acceleration limits (after :meth:`reset`):
        :func:`agents.baselines.lqr_design.design`."""
        return design(model, x_tr, l, T, self.a_max, self.settings, reference, radial, res)

    @property
    def a_max(self) -> np.ndarray:
        """Drive acceleration limits of the current episode (slewing [rad/s^2],
        trolley [m/s^2], hoist [m/s^2]): an action of 1 is this acceleration."""
        if not hasattr(self, "_a_max"):
            raise RuntimeError("LQRPolicy.a_max is set by reset(context); call reset first")
        return self._a_max

    def reset(self, context: EpisodeContext) -> None:
        """Design the reference and the gain schedule of the episode.

        The nonlinear plan (:func:`agents.baselines.planning.plan_reference`, its
        simulations compiled and without the GIL) runs in a worker thread while the
        schedule is designed: on two free cores the reset takes about the longer of
        the two, not their sum (``benchmarks/bench_lqr.py``).
        """
        self._a_max = np.asarray(context.a_max, float)
        self._T = T = context.control_period
        auto = context.task == "transport"
        self._init_filter = auto if self.observer_init is None else self.observer_init
        model = context.model
        p = model.params
        s, t = np.asarray(context.start, float), np.asarray(context.target, float)
        xs = sorted((s[1], t[1]))
        ls = sorted((s[2], t[2]))
        xs = (max(xs[0], p.trolley.min_position), min(xs[1], p.trolley.max_position))
        ls = (max(ls[0], p.hoist.min_position), min(ls[1], p.hoist.max_position))
        nx = self.n_trolley if xs[1] - xs[0] > 0.5 else 1
        nl = self.n_rope if ls[1] - ls[0] > 0.5 else 1
        self.nodes_x = np.linspace(xs[0], xs[1], nx)
        self.nodes_l = np.geomspace(ls[0], ls[1], nl)
        profiles = trapezoid_profiles(context, self.accel_fraction, self.speed_fraction)
        if self.reference_shaper is not None:
            profiles, _ = shape_profiles(context, profiles, self.reference_shaper, "modal")
        table = stack_profiles(profiles)
        self.plan: PlannedReference | None = None
        analyses: dict = {}  # modal analyses keyed (x_tr, l): the target's, the nodes'
        # the plan (compiled rollouts, without the GIL) runs in a worker thread while the
        # schedule is designed; neither depends on the other
        with ThreadPoolExecutor(max_workers=1) as pool:
            planning = None
            if self.nonlinear_reference and len(table):
                end = (float(t[1]), float(t[2]))
                analyses[end] = modal_analysis(model, *end, check=False)
                planning = pool.submit(plan_reference, model, s, t, table, T, self._a_max,
                                       context.v_max, res=analyses[end],
                                       method=self.plan_method)  # fmt: skip
            self.schedule, self.spectral_radius, self.radial_observer = design_schedule(
                model, self.nodes_x, self.nodes_l, T, self._a_max, self.settings, analyses
            )
            for v in self.schedule.values():  # fixed for the episode (the packed copy)
                v.setflags(write=False)
            self._packed = PackedSchedule(self.schedule)  # the per-step interpolation
            if planning is not None:
                self.plan = planning.result()
        if self.plan is not None:
            if self.plan.ok:
                table = self.plan.table
            else:
                warnings.warn(f"{self.name}: linear reference used, the nonlinear plan failed "
                              f"({self.plan.reason})", stacklevel=2)  # fmt: skip
        if self.plan is not None and self.plan.ok:
            pos, vel = self.plan.positions, self.plan.speeds
        else:
            pos, vel = integrate_profile(table, s, T)
        err = pos - t
        err[:, 0] = (err[:, 0] + np.pi) % (2.0 * np.pi) - np.pi
        self.ref_acc = table
        self.ref_err = err
        self.ref_vel = vel
        if self.plan is not None and self.plan.ok and self.modal_reference:
            self.ref_eta = self.observed_reference(self.plan.states, table)
        else:
            self.ref_eta = self.modal_response(table, pos)
        # predicted modal state [eta_s, deta_s, eta_r, deta_r, observer modes...]
        self.eta = np.zeros(self.schedule["Ao"].shape[-1])
        self.observer_resets = 0  # restarts of a diverged observer in this episode
        self._post = None  # (posterior eta, Ao, Bo) of the last act(), for applied()
        self._last = None
        self._k = 0
        # reference shift (shift_reference): drive offsets [rad, m, m], their rates and
        # the modal response to them; all zero unless a residual agent shifts the reference
        self.shift = np.zeros((2, 3))
        self.shift_eta = np.zeros_like(self.eta)

    def modal_response(self, table: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Modal reference: the design model's modes driven by the reference (module docstring).

        ``table`` (n, 3) reference accelerations, ``pos`` (n + 1, 3) reference drive
        positions [rad, m, m]. Returns (n + 1, 2 m): the modal state ``[eta_s,
        deta_s, eta_r, deta_r, ...]`` at every control instant, from rest, through
        the discrete modal dynamics ``eta+ = Ao eta + Bo a`` scheduled at the
        reference's trolley position and rope length; the last row (the reference
        at rest) is zero. All zero if ``modal_reference`` is off.
        """
        n = len(table)
        out = np.zeros((n + 1, self.schedule["Ao"].shape[-1]))
        if not self.modal_reference or n < 2:
            return out
        d = self.scheduled(pos[: n - 1, 1], pos[: n - 1, 2], keys=("Ao", "Bo"))
        forced = np.einsum("kij,kj->ki", d["Bo"], table[: n - 1])
        for k in range(n - 1):
            out[k + 1] = d["Ao"][k] @ out[k] + forced[k]
        return out

    def observed_reference(self, states: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Modal reference of a planned reference: the observer's own estimate along it.

        ``states`` (n + 1, n_x) of the nominal design model driven by ``table``
        (n, 3) [rad/s^2, m/s^2, m/s^2] from rest (:attr:`plan`). The modal observer of
        :meth:`act` runs on the rope angles and rates of these states with ``table``
        as known input, and on past the reference with the crane at rest on its
        target (the plan left the pendulum modes at rest), until its pendulum-mode
        estimate has settled (:data:`SETTLED`) or :data:`TAIL_MAX` s have passed. The
        slow filter lags the swing of the planned motion (measured: 3.5 mrad of
        estimated swing at the end of a reference that left none) and its estimate
        decays by about 0.7 % per step, so the tail usually runs the whole
        :data:`TAIL_MAX`; the filter in the episode has the same lag, which the
        reference thereby accounts for. On the
        design model started at rest the LQR's modal deviation ``z[6:]`` is then zero
        along the reference (and nearly so after it), and its command is the planned
        feedforward: the swing the nonlinear crane has along the plan (centrifugal
        deflection, the filter's lag behind it) is not fed back. Returns (n_e + 1,
        2 m), posterior estimates at the control instants; the last row (the
        reference at rest) is zero.
        """
        n = len(table)
        d = self.scheduled(states[:, X_TR], states[:, ROPE])  # (n + 1, ...) per matrix
        y = np.column_stack([states[:, PHI_X] - d["phi0"][:, 0], states[:, PHI_X_DOT],
                             states[:, PHI_Y] - d["phi0"][:, 1], states[:, PHI_Y_DOT]])  # fmt: skip
        m2 = d["Ao"].shape[-1]
        # measurement update eta + L (y - C eta) = (I - L C) eta + L y, time update Ao eta + Bo a
        Pe = np.eye(m2) - d["L"] @ d["C"]
        Ly = np.einsum("kij,kj->ki", d["L"], y)
        forced = np.einsum("kij,kj->ki", d["Bo"][:n], table)
        out = np.empty((n + 1, m2))
        eta = np.zeros(m2)
        for k in range(n + 1):
            eta = Pe[k] @ eta + Ly[k]
            out[k] = eta
            if k < n:
                eta = d["Ao"][k] @ eta + forced[k]
        # past the reference: the crane at rest on its target (y = 0; the plan left its
        # pendulum modes at rest), the estimate decays by the filter's own dynamics
        # eta_j = (Pe Ao)^j eta, in blocks of powers, until settled
        tail = filter_decay(Pe[n] @ d["Ao"][n], d["C"][n][:, :4], eta, round(TAIL_MAX / self._T))
        out = np.vstack([out, tail])
        out[-1] = 0.0
        return out

    # ------------------------------------------------------------------- act
    def scheduled(
        self, x_tr: float | np.ndarray, l: float | np.ndarray, keys: tuple[str, ...] | None = None
    ) -> dict[str, np.ndarray]:
        """Design matrices interpolated bilinearly at (x_tr, l) [m] (clamped to the grid).

        ``x_tr``, ``l`` scalars, or arrays of one shape ``s``: every matrix then gets
        the leading shape ``s``. ``keys``: only these entries of the schedule.
        """
        packed = getattr(self, "_packed", None)
        if (keys is None and np.ndim(x_tr) == 0 and np.ndim(l) == 0 and packed is not None
                and packed.source is self.schedule):  # fmt: skip
            return packed.at(self.nodes_x, self.nodes_l, x_tr, l)
        return interpolate(self.schedule, self.nodes_x, self.nodes_l, x_tr, l, keys)

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """Normalised drive accelerations for the current observation."""
        o = np.asarray(obs, float)
        k = self._k
        self._k += 1
        n = len(self.ref_acc)
        kk = min(k, n)
        a_ref = self.ref_acc[k] if k < n else np.zeros(3)
        shifted = self._shifted()
        if shifted:  # the shift's own return to the nominal reference (shift_reference)
            a_ref = a_ref + self._shift_return()
        d = self.scheduled(o[OBS_XTR], o[OBS_L])
        y = np.array([o[OBS_PHI[0]] - d["phi0"][0], o[OBS_PHID[0]],
                      o[OBS_PHI[1]] - d["phi0"][1], o[OBS_PHID[1]]])  # fmt: skip
        if k == 0 and self._init_filter:
            # the first measured rope angles read as the two pendulum modes displaced
            # at rest (the crane starts with its drives at rest; a single rate sample
            # would mostly be sensor noise, so the rates start at zero)
            eta = np.zeros_like(self.eta)
            pos = np.linalg.lstsq(d["C"][0::2, 0:4:2], y[0::2], rcond=None)[0]
            eta[0:4:2] = pos
        else:
            with np.errstate(invalid="ignore", over="ignore"):  # a divergence is handled below
                eta = self.eta + d["L"] @ (y - d["C"] @ self.eta)  # measurement update
        if not (np.all(np.isfinite(eta)) and np.max(np.abs(d["C"] @ eta)) < OBSERVER_BOUND):
            # a diverged estimate (never seen in tests; see closed_loop) must not reach the
            # crane: restart the filter from the measurement, count it and warn once
            self.observer_resets += 1
            if self.observer_resets == 1:
                warnings.warn(f"{self.name}: modal observer diverged, restarted", stacklevel=2)
            eta = d["L"] @ y
        z = np.empty(6 + len(eta))
        z[0:3] = o[list(OBS_ERR)] - self.ref_err[kk]
        z[0] = (z[0] + np.pi) % (2.0 * np.pi) - np.pi
        z[3:6] = o[list(OBS_VEL)] - self.ref_vel[kk]
        z[6:] = eta - self.ref_eta[min(k, len(self.ref_eta) - 1)]
        if shifted:
            z[0:3] -= self.shift[0]
            z[0] = (z[0] + np.pi) % (2.0 * np.pi) - np.pi
            z[3:6] -= self.shift[1]
            z[6:] -= self.shift_eta
        u = a_ref - d["K"] @ z
        action = np.clip(u / self._a_max, -1.0, 1.0).astype(np.float32)  # as the env receives it
        self._post = (eta, d["Ao"], d["Bo"])
        self._last = (z, eta, d["C"], max(n - k, 0) * self._T)
        self.eta = d["Ao"] @ eta + d["Bo"] @ (action * self._a_max)  # time update
        return action

    def _shifted(self) -> bool:
        """Whether a residual agent has shifted the reference (shift_reference)."""
        return bool(self.shift.any() or self.shift_eta.any())

    def _shift_return(self) -> np.ndarray:
        """Acceleration [rad/s^2, m/s^2, m/s^2] that returns the shift to zero by itself."""
        w, zeta = SHIFT_OMEGA, SHIFT_ZETA
        return -(w * w) * self.shift[0] - 2.0 * zeta * w * self.shift[1]

    def shift_reference(self, acceleration: np.ndarray) -> None:
        """Shift the reference by ``acceleration`` [rad/s^2, m/s^2, m/s^2] over the step
        of the last :meth:`act`.

        For a residual agent that acts on the reference (:mod:`agents.residual`,
        ``acts_on: reference``): the reference becomes the nominal one plus an offset
        ``d`` with ``d_dd = acceleration - w^2 d - 2 zeta w d_d`` (``w, zeta =``
        :data:`SHIFT_OMEGA`, :data:`SHIFT_ZETA`: the offset returns to the nominal
        reference when the agent stops pushing), and its pendulum-mode part gets
        the design model's response to ``d_dd`` (``eta+ = Ao eta + Bo d_dd``, as
        :meth:`modal_response`). The LQR then tracks the shifted reference, with
        ``d_dd`` as feedforward, instead of pulling the crane back to the nominal
        one. Zero accelerations from rest leave the LQR exactly as it is.
        """
        if self._post is None:
            raise RuntimeError(
                "LQRPolicy.shift_reference() needs a preceding act() in this episode"
            )
        acc = np.asarray(acceleration, dtype=np.float64)
        if acc.shape != (3,) or not np.all(np.isfinite(acc)):
            raise ValueError(f"shift_reference: expected 3 finite accelerations, got {acc!r}")
        if not (acc.any() or self._shifted()):
            return
        T = self._T
        dd = acc + self._shift_return()  # constant over the step (ZOH, as the drives)
        _, Ao, Bo = self._post
        self.shift_eta = Ao @ self.shift_eta + Bo @ dd
        self.shift[0] += T * self.shift[1] + 0.5 * T * T * dd
        self.shift[1] += T * dd

    def state_features(self) -> np.ndarray:
        """The controller's view of the crane at the last :meth:`act`, as a fixed-size vector.

        For a residual agent (:mod:`agents.residual`, ``base_state``), which sees
        the observation but not the reference nor the filter. (:data:`N_STATE_FEATURES`,)
        entries:

        - ``[0:6]`` tracking errors ``z[0:6]``: drive positions and speeds minus the
          reference [rad, m, m, rad/s, m/s, m/s];
        - ``[6]`` time until the reference ends [s] (0 after it);
        - ``[7 : 7 + 2 MAX_MODAL]`` the filtered modal state ``(eta_k, deta_k)`` per
          coordinate (pendulum modes, then observer modes), each scaled by its
          rope-angle entry in its own direction: the rope angle [rad] and rate
          [rad/s] the coordinate carries (independent of the mode's sign);
        - ``[7 + 2 MAX_MODAL :]`` the same for the deviation from the modal
          reference, ``z[6:]``.

        "Reference" is the one the LQR tracks: shifted, if a residual agent shifts
        it (:meth:`shift_reference`). Coordinates the episode's design does not
        have are zero.
        """
        if self._last is None:
            raise RuntimeError("LQRPolicy.state_features() needs a preceding act() in this episode")
        z, eta, C, left = self._last
        m = len(eta) // 2
        if m > MAX_MODAL:  # pragma: no cover - reduced_model has at most 5 coordinates
            raise ValueError(f"{m} modal coordinates, state_features has room for {MAX_MODAL}")
        g = np.where(np.abs(C[0, 0::2]) >= np.abs(C[2, 0::2]), C[0, 0::2], C[2, 0::2])
        est = eta.reshape(m, 2) * g[:, None]
        dev = z[6:].reshape(m, 2) * g[:, None]
        out = np.zeros(N_STATE_FEATURES)
        out[0:6] = z[0:6]
        out[6] = left
        out[7 : 7 + 2 * m] = est.ravel()
        out[7 + 2 * MAX_MODAL : 7 + 2 * MAX_MODAL + 2 * m] = dev.ravel()
        return out

    def unplanned_sway(self, x: np.ndarray, energy: ModalEnergy) -> float:
        """Payload sway [m] of the crane state ``x`` that the planned reference does not have.

        For reward shaping in simulation (:mod:`agents.residual`, ``shaping``): ``x``
        is the simulated crane's true state at the observation of the last
        :meth:`act`, ``energy`` its modal basis (the episode's
        :class:`crane_env.modal.energy.ModalEnergy`). The deviation of its unactuated
        coordinates and rates from the nominal design model's along the plan at the
        same instant (:attr:`plan` ``.states``) is measured in the two pendulum modes
        the plan controls (the lowest one in each direction) as the env measures sway
        (:meth:`crane_env.modal.energy.ModalEnergy.mode_sways`: the payload swing each mode's
        energy stands for, root sum of squares), about the position of rest at the
        crane's trolley position and rope length. (The faster modes are left out
        while the plan runs: the plan's undamped design model keeps swinging in them
        where the damped crane does not.) Once the reference has ended the plan is the
        target at rest, and this is the env's own sway of ``x``, all modes (the
        plan's pendulum modes end at rest; what its double-pendulum mode, which
        the plan does not shape, still swings is not part of the plan). An initial
        rope angle ``theta`` counts as about ``theta (l + l_dp)``; on the design
        model without one this is the (small) difference the feedback makes. 0
        without a plan (the linear reference, sway damping).
        """
        if self._last is None:
            raise RuntimeError("LQRPolicy.unplanned_sway() needs a preceding act() in this episode")
        if self.plan is None or not self.plan.ok:
            return 0.0
        x = np.asarray(x, dtype=np.float64)
        k = self._k - 1  # the control instant of the last act()
        if k >= len(self.plan.states) - 1:  # the plan is over: its target at rest
            return float(energy.sway(x))
        qm, qdm = energy.model.qm_index, energy.model.qdm_index
        rest = energy.rest(float(x[X_TR]), float(x[ROPE]))
        ref = self.plan.states[k]
        if ref.size < x.size:  # a crane with extra DOFs (appended) the design model lacks:
            ref = np.concatenate([ref, np.zeros(x.size - ref.size)])
            extra = qm >= self.plan.states.shape[1]  # the plan has them at rest
            ref[qm[extra]] = rest[extra]
        dev = x.copy()
        dev[qm] = rest + x[qm] - ref[qm]
        dev[qdm] = x[qdm] - ref[qdm]
        s = energy.mode_sways(dev)[energy.lowest_pendulum_modes(float(x[X_TR]), float(x[ROPE]))]
        return float(np.sqrt(np.sum(s**2)))

    def applied(self, action: np.ndarray) -> None:
        """Redo the observer's time update with the action actually applied.

        For a controller that adds to this policy's command (the residual agents
        of :mod:`agents.residual`): the filter must predict with the drive
        accelerations the crane received, not with the ones the LQR proposed.
        """
        if self._post is None:
            raise RuntimeError("LQRPolicy.applied() needs a preceding act() in this episode")
        eta, Ao, Bo = self._post
        a = np.clip(np.asarray(action, float), -1.0, 1.0)
        self.eta = Ao @ eta + Bo @ (a * self._a_max)
