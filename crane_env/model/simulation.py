"""The crane model: parameters + operating point -> fast, compiled simulation.

>>> from crane_env.model.simulation import CraneModel
>>> model = CraneModel()                       # embedded reference crane, 600 kg payload
>>> x0 = model.rest_state(x_tr=30.0, l=20.0)   # static equilibrium, eq. (38)
>>> x1, info = model.step(x0, [0.02, 0.0, 0.0], 0.1)   # slew with 0.02 rad/s^2 for 0.1 s

The physics lives in three stages: :mod:`crane_env.model.derivation` (sympy),
:mod:`crane_env.model.codegen` (generated numba kernels) and :mod:`crane_env.model.kernels`
(integrator and drive model). This module offers the Python interface of one
crane; :mod:`crane_env.model.packing` builds the kernels' inputs (parameter
vector, drive limits, frozen DOFs) and :mod:`crane_env.model.batch` steps N
cranes in one call. It knows nothing of Gymnasium.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from crane_env.model import generated_kernels as _gk
from crane_env.model import kernels as _k
from crane_env.model.batch import BatchModel
from crane_env.model.coordinates import (
    EXT_Q_M_NAMES,
    EXTENDED_KINEMATICS,
    KINEMATICS,
    N_A,
    N_M,
    N_P,
    N_Q,
    N_X,
    PARAM_NAMES,
    Q_NAMES,
    QA,
    QA_DOT,
    VARIANTS,
)
from crane_env.model.packing import (
    ExtraDofs,
    check_input,
    drive_limits,
    freeze_system,
    frozen_mask,
    jib_integrals,
    n_substeps,
    pack_parameters,
    psi_polynomials,
)
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.tableaux import TABLEAUX

#: [s] default integrator step of the default method (fixed-step DOP853, 8th order);
#: see README "Integrator" for the stability and accuracy argument.
DEFAULT_DT = 0.01
DEFAULT_METHOD = "dop853"
STATE_NAMES = Q_NAMES + tuple(n + "_dot" for n in Q_NAMES)
#: State of the extended variant: the base state, then the extra coordinates and rates.
EXT_STATE_NAMES = STATE_NAMES + EXT_Q_M_NAMES + tuple(n + "_dot" for n in EXT_Q_M_NAMES)
_P_INDEX = {n: i for i, n in enumerate(PARAM_NAMES)}
assert _P_INDEX["m_pl"] == _k.IDX_M_PL
assert tuple(_gk.VARIANTS) == VARIANTS


def _kernel(name: str, variant: str):
    if variant not in VARIANTS:
        raise ValueError(f"kinematics must be one of {KINEMATICS}, got {variant!r}")
    return getattr(_gk, f"{name}_{variant}")


@functools.lru_cache(maxsize=4)
def _state_indices(ne: int) -> tuple[np.ndarray, ...]:
    """Index arrays of :class:`CraneModel` for ``ne`` extra coordinates (copied per model)."""
    return (
        np.concatenate([np.arange(N_M), N_X + np.arange(ne)]),
        np.concatenate([N_Q + np.arange(N_M), N_X + ne + np.arange(ne)]),
        np.concatenate([np.arange(N_Q), N_X + np.arange(ne)]),
        np.concatenate([N_Q + np.arange(N_Q), N_X + ne + np.arange(ne)]),
        np.concatenate([np.arange(N_M), N_Q + np.arange(ne)]),
        np.arange(N_M, N_Q),
    )


#: Entries of the parameter vector that come from the operating point (pack_parameters).
_OP_SLOTS = tuple((_P_INDEX[k], f) for k, f in (("m_h", "hook_mass"), ("m_pl", "payload_mass"),
                                                ("l_dp", "sling_length")))  # fmt: skip
#: (params, extra) -> (parameter vector, drive limits) of recently built models.
_PACK_CACHE: dict[tuple[CraneParameters, ExtraDofs | None], tuple[np.ndarray, np.ndarray]] = {}
_PACK_CACHE_SIZE = 16


def _packed(
    params: CraneParameters, op: OperatingPoint, extra: ExtraDofs | None
) -> tuple[np.ndarray, np.ndarray]:
    """Fresh copies of :func:`pack_parameters` and :func:`drive_limits` for one model.

    The parameters are frozen (and compare by value), so the vector of equal ones is
    reused with the operating point's entries replaced: a model per experiment at
    the same parameters (calibration, sweeps) packs them once.
    """
    key = (params, extra)
    try:
        hit = _PACK_CACHE.get(key)
    except TypeError:  # unhashable field values: no reuse
        key, hit = None, None
    if hit is None:
        hit = (pack_parameters(params, op, extra), drive_limits(params))
        if key is not None:
            if len(_PACK_CACHE) >= _PACK_CACHE_SIZE:
                _PACK_CACHE.pop(next(iter(_PACK_CACHE)), None)
            _PACK_CACHE[key] = hit
    p = hit[0].copy()
    for i, name in _OP_SLOTS:
        p[i] = float(getattr(op, name))
    return p, hit[1].copy()


class SimulationError(RuntimeError):
    """Raised when the integration fails (non-finite state, singular mass matrix)."""


@dataclass
class Trajectory:
    """Result of :meth:`CraneModel.simulate`: states at times ``t``. SI units."""

    t: np.ndarray  # (n,) [s]
    x: np.ndarray  # (n, n_x) states, columns ``names`` (26, or 32 for the extended variant)
    a: np.ndarray  # (n, 3) applied drive accelerations held from t[i] to t[i+1]
    status: str = "ok"
    names: tuple[str, ...] = STATE_NAMES

    def column(self, name: str) -> np.ndarray:
        """One state column by name (see ``STATE_NAMES``, ``EXT_STATE_NAMES``)."""
        return self.x[:, self.names.index(name)]


@dataclass(frozen=True)
class LinearModel:
    """Linearisation (39) about a position of rest: M q_ddot + K q = B q_ddot_a.

    The one linearisation shared by the modal analysis, the LQR baseline and
    the identification tools. ``q`` are deviations of q_m from ``x0``.
    """

    x0: np.ndarray  # (n_x,) position of rest, eq. (38)
    M: np.ndarray  # (n_m, n_m) M(q0) [kg, kg m, kg m^2]; n_m = 10 (13 extended)
    K: np.ndarray  # (n_m, n_m) dk/dq_m at rest
    K_a: np.ndarray  # (n_m, 3) dk/dq_a at rest (static coupling to trolley and rope)
    B: np.ndarray  # (n_m, 3) B_u(q0)

    def frequencies(self) -> np.ndarray:
        """Natural frequencies [rad/s] of eq. (55), ascending."""
        import scipy.linalg

        w2 = scipy.linalg.eigh(self.K, self.M, eigvals_only=True)
        return np.sqrt(np.clip(w2, 0.0, None))


class CraneModel:
    """Flexible multibody model of a self-erecting tower crane (paper Section 2).

    Parameters
    ----------
    params
        Structural parameters; default: derived from the embedded reference data sheet.
    operating_point
        Payload, hook and sling; default :class:`OperatingPoint()`.
    kinematics
        ``"paper"`` (eq. (2) literally, default) or ``"consistent"``.
    dt
        Integrator step [s].
    damping
        Optional (n_m, n_m) viscous damping matrix on q_dot_m [N m s/rad, N s/m].
    method
        Fixed-step integrator: ``"dop853"`` (8th order, default) or ``"rk4"``.
    extra
        :class:`ExtraDofs`: selects the extended variant (paper kinematics, 13
        mechanical DOFs ``[q_m, rope_stretch, delta_s, q_w1]``, state of 32 with
        the extra coordinates and rates appended, see :mod:`crane_env.model.kernels`).

    Attributes
    ----------
    n_m, n_x
        Number of mechanical coordinates (10 or 13) and state size (26 or 32).
    qm_index, qdm_index
        Indices of q_m and q_dot_m in the state (n_m each).
    q_index
        Indices in the state of the kernel-order coordinates q (:meth:`kernel_q`).
    frozen
        Frozen DOFs of q_m (:func:`frozen_mask`).
    """

    def __init__(
        self,
        params: CraneParameters | None = None,
        operating_point: OperatingPoint | None = None,
        kinematics: str = "paper",
        dt: float = DEFAULT_DT,
        damping: np.ndarray | None = None,
        method: str = DEFAULT_METHOD,
        extra: ExtraDofs | None = None,
    ) -> None:
        if params is None:
            from crane_env.datasheet.structure import load_parameters

            params = load_parameters()
        self.params = params
        self.op = operating_point if operating_point is not None else OperatingPoint()
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {kinematics!r}")
        self.kinematics = kinematics
        self.extra = extra
        if extra is not None and kinematics != EXTENDED_KINEMATICS:
            raise ValueError(
                f"the extended variant (extra DOFs) has {EXTENDED_KINEMATICS!r} kinematics; "
                f"got kinematics={kinematics!r}"
            )
        variant = "extended" if extra is not None else kinematics
        self.variant = variant
        #: Index into ``generated_kernels.VARIANTS``: the compiled drivers' first argument.
        self.variant_index = VARIANTS.index(variant)
        self._full = _kernel("full_terms", variant)
        self._energies = _kernel("energies", variant)
        self._static = _kernel("static_terms", variant)
        self._points = _kernel("points", variant)
        self._sensors = _kernel("sensors", variant)
        ne = len(EXT_Q_M_NAMES) if extra is not None else 0
        self.n_m = N_M + ne
        self.n_x = N_X + 2 * ne
        self.state_names = EXT_STATE_NAMES if ne else STATE_NAMES
        # qm_index, qdm_index, q_index (kernel order q = [q_m (10), q_a (3), extra (ne)]:
        # its indices in the state), its rates, and the columns of q_m / q_a in kernel order
        (self.qm_index, self.qdm_index, self.q_index, self._qd_index, self._m_cols,
         self._a_cols) = [a.copy() for a in _state_indices(ne)]  # fmt: skip
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        self.dt = float(dt)
        if method not in TABLEAUX:
            raise ValueError(f"method must be one of {sorted(TABLEAUX)}, got {method!r}")
        self.method = method
        self.tab_a, self.tab_b, _ = TABLEAUX[method]
        self.p, self.lim = _packed(params, self.op, extra)
        self.frozen = frozen_mask(self.n_m, self.op.payload_mass, extra)
        n_m = self.n_m
        self.D = np.zeros((n_m, n_m)) if damping is None else np.array(damping, dtype=float)
        if self.D.shape != (n_m, n_m):
            raise ValueError(f"damping must be ({n_m}, {n_m}), got {self.D.shape}")

    def kernel_q(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q_dot) in the kernels' order ``[q_m (10), q_a (3), extra]``.

        ``x`` is a state (n_x), or coordinates: the base 13 (extra ones zero) or
        the kernel-order ones (13 + extra); rates are then zero.
        """
        x = np.asarray(x, dtype=float)
        n_k = self.n_m + N_A
        if x.size == self.n_x:
            return np.ascontiguousarray(x[self.q_index]), np.ascontiguousarray(x[self._qd_index])
        if x.size in (N_Q, n_k):
            q = np.zeros(n_k)
            q[: x.size] = x
            return q, np.zeros(n_k)
        raise ValueError(f"expected a state ({self.n_x}) or coordinates ({N_Q}, {n_k}), "
                         f"got {x.size} values")  # fmt: skip

    # ------------------------------------------------------------------ states
    def state(
        self,
        gamma: float = 0.0,
        x_tr: float = 30.0,
        l: float = 20.0,
        q_m: Sequence[float] | None = None,
        qd: Sequence[float] | None = None,
    ) -> np.ndarray:
        """A state vector (n_x) with drives at the given positions.

        ``q_m`` (n_m) and ``qd`` (n_m + 3: ``[q_dot_m, q_dot_a]``) as in :attr:`qm_index`.
        """
        x = np.zeros(self.n_x)
        if q_m is not None:
            x[self.qm_index] = q_m
        x[QA] = (gamma, x_tr, l)
        if qd is not None:
            qd = np.asarray(qd, dtype=float)
            x[self.qdm_index] = qd[: self.n_m]
            x[QA_DOT] = qd[self.n_m :]
        return x

    def static_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Static force dU/dq_m (n_m) and stiffness d(dU/dq_m)/dq (n_m x n_q) at ``x``.

        The columns of K are in kernel order ``[q_m (10), q_a (3), extra]``.
        """
        f = np.empty(self.n_m)
        K = np.empty((self.n_m, self.n_m + N_A))
        self._static(self.kernel_q(x)[0], self.p, f, K)
        return f, K

    def rest_state(
        self,
        gamma: float = 0.0,
        x_tr: float = 30.0,
        l: float = 20.0,
        tol: float = 1e-13,
        q_guess: np.ndarray | None = None,
    ) -> np.ndarray:
        """Static equilibrium (position of rest) of eq. (38) by Newton's method.

        ``q_guess`` (n_m) warm-starts the iteration (e.g. from a neighbouring
        operating point of a sweep). Frozen DOFs (:attr:`frozen`) stay at zero.
        """
        x = self.state(gamma, x_tr, l)
        qm, qk, cols = self.qm_index, self.q_index, self._m_cols
        if q_guess is not None:
            x[qm] = np.where(self.frozen, 0.0, q_guess)
        frozen = bool(self.frozen.any())
        f = np.empty(self.n_m)
        K = np.empty((self.n_m, self.n_m + N_A))
        for _ in range(50):
            self._static(x[qk], self.p, f, K)  # static_terms(x), into the same buffers
            Kmm = K[:, cols]
            if frozen:
                freeze_system(self.frozen, Kmm, rhs=f)
            dq = np.linalg.solve(Kmm, -f)
            x[qm] += dq
            if np.abs(dq).max() < tol:
                return x
        raise SimulationError("rest position (38): Newton iteration did not converge")

    def stable_step(self, x_tr: float = 30.0, l: float = 20.0, omega_dt: float = 1.2) -> float:
        """Largest step [s] with ``omega_max dt <= omega_dt`` for the stiffest linear mode.

        The default ``omega_dt = 1.2`` is what the default step gives on the
        reference crane (README, "Integrator"): well inside the stability region
        of DOP853 and accurate (energy drift 6e-5 in 60 s with every mode excited).
        """
        w = self.linearise(self.rest_state(x_tr=x_tr, l=l)).frequencies()
        return float(omega_dt / np.max(w))

    def linearise(self, x0: np.ndarray) -> LinearModel:
        """Linearise eq. (37) about the position of rest ``x0`` (eq. 39)."""
        x0 = np.array(x0, dtype=float)
        x0[N_Q:N_X] = 0.0
        x0[self.qdm_index] = 0.0
        _, K = self.static_terms(x0)
        M, B, _ = self.mass_matrix(x0)
        Kmm = K[:, self._m_cols]
        Ka = K[:, self._a_cols]
        # frozen DOFs: placeholders with unit mass and stiffness, no coupling
        freeze_system(self.frozen, M, Kmm, cols=(B, Ka))
        return LinearModel(x0=x0, M=M, K=0.5 * (Kmm + Kmm.T), K_a=Ka, B=B)

    # ---------------------------------------------------------------- dynamics
    def mass_matrix(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M(q) (n_m x n_m), B_u(q) (n_m x 3), k(q, q_dot) (n_m) of eq. (37) (not frozen)."""
        M = np.empty((self.n_m, self.n_m))
        B = np.empty((self.n_m, N_A))
        k = np.empty(self.n_m)
        q, qd = self.kernel_q(x)
        _gk.rhs_terms(self.variant_index, q, qd, self.p, M, B, k)
        return M, B, k

    def full_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full mass matrix and bias vector over q in kernel order ``[q_m (10), q_a, extra]``."""
        n = self.n_m + N_A
        Mf = np.empty((n, n))
        kf = np.empty(n)
        q, qd = self.kernel_q(x)
        self._full(q, qd, self.p, Mf, kf)
        return Mf, kf

    def accelerations(self, x: np.ndarray, qdd_a: Sequence[float]) -> np.ndarray:
        """q_ddot_m (n_m) for drive accelerations ``qdd_a``: M^-1 (B_u q_ddot_a - k - D q_dot_m)."""
        M = np.empty((self.n_m, self.n_m))
        B = np.empty((self.n_m, N_A))
        k = np.empty(self.n_m)
        out = np.empty(self.n_m)
        a = np.asarray(qdd_a, dtype=float)
        q, qd = self.kernel_q(x)
        if not _k.accel_m(self.variant_index, q, qd, a, self.p, self.D, self.frozen, M, B, k, out):
            raise SimulationError("mass matrix is not positive definite")
        return out

    def derivative(self, x: np.ndarray, qdd_a: Sequence[float]) -> np.ndarray:
        """dx/dt (n_x) for drive accelerations ``qdd_a``."""
        x = np.asarray(x, dtype=float)
        dx = np.empty(self.n_x)
        dx[self.qm_index] = x[self.qdm_index]
        dx[QA] = x[QA_DOT]
        dx[self.qdm_index] = self.accelerations(x, qdd_a)
        dx[QA_DOT] = qdd_a
        return dx

    def _qdd_kernel(self, x: np.ndarray, qdd_a: Sequence[float]) -> np.ndarray:
        """All accelerations in kernel order ``[q_m (10), q_a (3), extra]``."""
        qm = self.accelerations(x, qdd_a)
        return np.concatenate([qm[:N_M], np.asarray(qdd_a, float), qm[N_M:]])

    def drive_forces(self, x: np.ndarray, qdd_a: Sequence[float]) -> np.ndarray:
        """Generalised drive forces Q_a [N m, N, N] that impose ``qdd_a`` at state ``x``."""
        Mf, kf = self.full_terms(x)
        qdd = self._qdd_kernel(x, qdd_a)
        return Mf[self._a_cols] @ qdd + kf[self._a_cols]

    def energy(self, x: np.ndarray) -> tuple[float, float]:
        """Kinetic and potential energy [J] (eqs. 23-26)."""
        q, qd = self.kernel_q(x)
        T, U = self._energies(q, qd, self.p)
        return float(T), float(U)

    def points(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Newtonian positions [m] of tower top, jib root and tip, trolley, hook, payload."""
        X = np.empty((3, len(_gk.POINT_NAMES)))
        x = np.ascontiguousarray(x, dtype=float)
        self._points(self.kernel_q(x)[0], self.p, X)
        c, s = np.cos(x[QA.start]), np.sin(x[QA.start])  # slewing angle gamma
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        X = Rz @ X
        return {n: X[:, i] for i, n in enumerate(_gk.POINT_NAMES)}

    def frame_points(self, q: np.ndarray, out: np.ndarray) -> None:
        """Positions [m] of ``POINT_NAMES`` in the slewing frame, into ``out`` (3, n_points).

        ``q`` are coordinates in kernel order (:meth:`kernel_q`); no checks (fast path
        of :meth:`points`, which rotates them into the Newtonian frame).
        """
        self._points(q, self.p, out)

    def sensors(
        self,
        x: np.ndarray,
        qdd_a: Sequence[float] = (0.0, 0.0, 0.0),
        s_jib: float | None = None,
        s_tower: float | None = None,
    ) -> dict[str, np.ndarray]:
        """IMU signals in each sensor's own axes (x along the jib / z along the tower).

        Parameters
        ----------
        x
            State (n_x).
        qdd_a
            Drive accelerations at this instant (the specific force depends on q_ddot).
        s_jib
            Jib IMU position from the jib root [m] (default: the jib tip).
        s_tower
            Tower IMU position from the tower foot [m] (default: the tower top); must
            lie on the upper, elastic tower part (``>= h_tl``).

        Returns
        -------
        dict
            ``jib_gyro``, ``jib_acc``, ``tower_gyro``, ``tower_acc`` (3 each) [rad/s, m/s^2];
            ``*_acc`` is the specific force (acceleration minus gravity).
        """
        p = self.params
        s_jib = p.l_j if s_jib is None else float(s_jib)
        s_tower = p.h_tl + p.h_tu if s_tower is None else float(s_tower)
        if not 0.0 <= s_jib <= p.l_j:
            raise ValueError(f"jib IMU position {s_jib} m is outside the jib [0, {p.l_j}] m")
        if not p.h_tl <= s_tower <= p.h_tl + p.h_tu:
            raise ValueError(
                f"tower IMU position {s_tower} m must lie on the elastic upper tower part "
                f"[{p.h_tl}, {p.h_tl + p.h_tu}] m"
            )
        x = np.ascontiguousarray(x, dtype=float)
        a = np.asarray(qdd_a, dtype=float)
        qdd = self._qdd_kernel(x, a)
        q, qd = self.kernel_q(x)
        out = np.empty(12)
        self._sensors(q, qd, qdd, self.p, np.array([s_jib, s_tower]), out)
        return {
            "jib_gyro": out[0:3],
            "jib_acc": out[3:6],
            "tower_gyro": out[6:9],
            "tower_acc": out[9:12],
        }

    # ------------------------------------------------------------- integration
    def step(
        self, x: np.ndarray, a_cmd: Sequence[float], duration: float
    ) -> tuple[np.ndarray, dict]:
        """Integrate ``duration`` seconds (a whole number of steps) with constant commands.

        Returns the new state (a copy) and an info dict with the mean applied
        accelerations, the number of saturated steps and the status.
        """
        n = n_substeps(duration, self.dt)
        x = np.array(x, dtype=np.float64)
        a = np.asarray(a_cmd, dtype=np.float64)
        check_input(x, a, self.n_x)
        a_mean = np.empty(N_A)
        status, n_sat = _k.integrate(
            self.variant_index,
            x,
            a,
            self.p,
            self.D,
            self.frozen,
            self.lim,
            self.dt,
            n,
            a_mean,
            self.tab_a,
            self.tab_b,
        )
        return x, {"status": _k.STATUS_TEXT[status], "applied": a_mean, "saturated_steps": n_sat}

    def advance(
        self, x: np.ndarray, a_cmd: np.ndarray, n_steps: int
    ) -> tuple[int, int, np.ndarray]:
        """Low-level :meth:`step`: advance ``x`` (float64, C-contiguous) in place.

        No input checks. Returns ``(status code, saturated steps, mean applied
        accelerations)``; status codes in :data:`crane_env.model.kernels.STATUS_TEXT`.
        """
        a_mean = np.empty(N_A)
        status, n_sat = _k.integrate(
            self.variant_index,
            x,
            a_cmd,
            self.p,
            self.D,
            self.frozen,
            self.lim,
            self.dt,
            n_steps,
            a_mean,
            self.tab_a,
            self.tab_b,
        )
        return status, n_sat, a_mean

    def simulate(
        self,
        x0: np.ndarray,
        profile: Callable[[float, np.ndarray], Sequence[float]] | np.ndarray,
        t_end: float,
        interval: float = 0.1,
    ) -> Trajectory:
        """Simulate with drive commands held over ``interval`` [s], recording every step.

        ``profile`` is either a function ``(t, x) -> a_cmd (3)`` called at the
        start of each interval, or an array (n_intervals, 3).
        """
        n_int = n_substeps(t_end, interval)
        per = n_substeps(interval, self.dt)
        x = np.array(x0, dtype=np.float64)
        check_input(x, np.zeros(3), self.n_x)
        X = np.empty((n_int * per + 1, self.n_x))
        A = np.empty((n_int * per, N_A))
        X[0] = x
        table = None if callable(profile) else np.asarray(profile, dtype=float)
        if table is not None and table.shape != (n_int, N_A):
            raise ValueError(f"profile array must be ({n_int}, 3), got {table.shape}")
        status = "ok"
        done = 0
        for i in range(n_int):
            a = table[i] if table is not None else np.asarray(profile(i * interval, x), float)
            check_input(x, a, self.n_x)
            st, n = _k.integrate_record(
                self.variant_index,
                x,
                a,
                self.p,
                self.D,
                self.frozen,
                self.lim,
                self.dt,
                per,
                X[done : done + per + 1],
                A[done : done + per],
                self.tab_a,
                self.tab_b,
            )
            done += n
            if st != _k.OK:
                status = _k.STATUS_TEXT[st]
                break
        t = np.arange(done + 1) * self.dt
        return Trajectory(t=t, x=X[: done + 1], a=A[:done], status=status,
                          names=self.state_names)  # fmt: skip


__all__ = [
    "CraneModel", "BatchModel", "LinearModel", "ExtraDofs", "frozen_mask", "freeze_system",
    "EXT_STATE_NAMES", "Trajectory", "SimulationError", "pack_parameters", "jib_integrals",
    "psi_polynomials", "drive_limits", "n_substeps", "check_input", "DEFAULT_DT",
    "DEFAULT_METHOD", "STATE_NAMES", "N_X", "N_P",
]  # fmt: skip
