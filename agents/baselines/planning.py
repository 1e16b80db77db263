"""Drive reference re-planned on the nonlinear design model, so that it ends without swing.

The LQR's reference (:mod:`agents.baselines.lqr`) is a ZVD-shaped trapezoid
designed on the linearisation at rest. On the nonlinear model it still leaves
the payload swinging when it ends: slewing loads the pendulum with the
centrifugal and Coriolis accelerations, and hoisting during the move changes
the pendulum frequencies the shaper was designed on (validation seeds
3000-3019, training range, no initial sway: 146 mm mean swing at the
reference's end, 0.1 mm for a pure trolley move at fixed rope length; see
``docs/evaluation/validation/lqr_time.md``).

:func:`plan_reference` removes that swing by shooting on the nonlinear design
model (the data-sheet crane at the episode's operating point, started at rest):
it adds to the slewing and trolley accelerations a correction

.. math:: \\delta a_j(t) = c_{j1} b_{j1}(t) + c_{j2} b_{j2}(t), \\qquad
   b_{j\\cdot}(t) \\propto \\cos\\omega_j t,\\ \\sin\\omega_j t
   \\ \\perp\\ \\{1, t\\} \\text{ over the reference},

with ``omega_j`` that drive's pendulum frequency at the target, made
orthogonal to constants and ramps on the control grid, so that it changes
neither the drives' final speeds nor their final positions (exactly, for the
zero-order hold), and chooses the four ``c`` such that both pendulum modes of
the linearisation at the target, eq. (39), are at rest when the reference
ends: ``(eta_k, deta_k) = (0, 0)`` for the lowest slewing and radial pendulum
mode, mass-normalised, relative to the position of rest (38).

The four equations ``e(c) = 0`` are solved by Broyden's method (``method=
"broyden"``, the default), on the nonlinear design model integrated with RK4
at the step that keeps its stiffest mode (the jib's slewing bending, 116-119
rad/s on the training and held-out ranges) at ``omega dt <= OMEGA_DT = 2.5``,
inside RK4's stability limit ``2 sqrt 2`` on the imaginary axis: 5 steps of
4 stages per 0.1 s control period against the env's 10 DOP853 steps of 12, a
sixth of the cost, with the same end swing to 0.0003 mm (training seeds
3000-3011, NL_MOVE of the tests). The first Jacobian is the finite-difference
one of a reduced model: the same crane with the jib's slewing bending
(``q_v1, q_v2``) held at rest, whose stiffest mode (15-16 rad/s) allows one
RK4 step per control period, a fifth of the cost of a simulation of the
model; its Jacobian is within 2-5 % of the model's. Its reference and the
four perturbations run in one compiled call (:func:`rollout_tables`), then
one secant step on the reduced model, then the iteration goes on on the model,
each step one simulation of the corrected reference and Broyden's rank-one
update of the Jacobian. On training seeds 3000-3019 the swing is 0.2-3.8 mm
after the first simulation of the model (the reduced model's own swing) and
0.001-0.06 mm after the second (18 episodes; 0.01 mm after a third in 2):
about 3.2 simulations of the model in all. The LQR's scheduled linear modal
model gives no usable Jacobian: it misses the Coriolis coupling of the two
pendulum modes while slewing and is 30-80 % off on slewing moves.

``method="fd"`` is the chord (simplified Newton) iteration with the
finite-difference Jacobian of the model itself, all on the model's own
integrator (DOP853 at ``model.dt``): about two orders of magnitude per
iteration, 1-2 iterations, 7 simulations of the reference (4 + 1 in one
batch). Far outside the randomisation ranges convergence slows (a half-turn
slew with the trolley 38 -> 3 m: 4 iterations of Broyden's; the chord
iteration misses the tolerance in 6) and the plan may fail its tolerance;
the LQR then keeps the linear reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.baselines.rollout import rollouts
from agents.baselines.trapezoid import integrate_profile
from crane_env.modal.analysis import ModalResult, modal_analysis
from crane_env.model.coordinates import Q_M_NAMES, QA, QM, QM_DOT, ROPE_ANGLES
from crane_env.model.kernels import OK
from crane_env.model.simulation import BatchModel, CraneModel
from crane_env.model.tableaux import TABLEAUX

#: Amplitude of each basis function as a share of its drive's acceleration limit: the
#: finite-difference step of the Jacobian and the unit of the coefficients ``c``
BASIS_SCALE = 0.05
#: Iterations of :func:`plan_reference`
METHODS = ("broyden", "fd")
#: ``omega dt`` [-] of the stiffest mode at the planner's RK4 step (stability limit 2 sqrt 2)
OMEGA_DT = 2.5
#: DOFs held at rest in the reduced model of the first Jacobian: the jib's slewing bending
REDUCED_HELD = ("q_v1", "q_v2")
SIMULATION_FAILED = "the design model's simulation failed"
SINGULAR = "singular Jacobian of the end swing"


@dataclass
class PlannedReference:
    """Result of :func:`plan_reference`.

    Attributes
    ----------
    table
        (n, 3) planned drive accelerations [rad/s^2, m/s^2, m/s^2] (the input
        ``table`` if the plan failed).
    states
        (n + 1, n_x) states of the nominal design model along ``table`` from rest,
        at the control instants (None if the plan failed).
    swing
        Payload swing [m] the pendulum modes leave at the reference's end, before
        and after planning (:func:`pendulum_swing`); before planning on the
        reduced model with ``method="broyden"`` (module docstring).
    coefficients
        (4,) ``c`` of the correction, in units of :data:`BASIS_SCALE` times the
        acceleration limit (slewing cos, sin, trolley cos, sin).
    iterations
        Iterations done: simulations of the model along a corrected reference (the
        reduced model's not counted).
    positions, speeds
        (n + 1, 3) drive positions [rad, m, m] and speeds [rad/s, m/s, m/s] of
        ``table`` at the control instants (None if the plan failed).
    ok
        Whether the plan is used; if not, ``reason`` says why and ``table`` is the
        input table unchanged.
    reason
        Empty if ``ok``.
    """

    table: np.ndarray
    states: np.ndarray | None
    swing: tuple[float, float]
    coefficients: np.ndarray
    iterations: int
    ok: bool
    reason: str = ""
    positions: np.ndarray | None = None
    speeds: np.ndarray | None = None


def simulate_table(
    model: CraneModel, x0: np.ndarray, tables: np.ndarray, T: float
) -> tuple[np.ndarray, np.ndarray]:
    """States of ``model`` driven by each of ``tables`` from ``x0``.

    ``tables`` (N, n, 3) accelerations held over each control period ``T`` [s]; all
    N runs advance together in one compiled call per period
    (:class:`crane_env.model.simulation.BatchModel`). Returns the states (N, n + 1, n_x) at the
    control instants and the integrator status (N,) (0: ok; a failed run keeps its
    last finite state).
    """
    tables = np.asarray(tables, dtype=np.float64)
    N, n = tables.shape[:2]
    batch = BatchModel([model] * N)
    X = np.tile(np.asarray(x0, np.float64), (N, 1))
    out = np.empty((N, n + 1, model.n_x))
    out[:, 0] = X
    status = np.zeros(N, np.int64)
    for k in range(n):
        batch.step(X, tables[:, k], T, status)
        out[:, k + 1] = X
    return out, status


def pendulum_state(res: ModalResult, x: np.ndarray, model: CraneModel | None = None
                   ) -> np.ndarray:  # fmt: skip
    """``[eta_s, eta_r, deta_s, deta_r]`` of the lowest slewing and radial pendulum mode
    (mass-normalised, relative to the position of rest of ``res``) in state ``x``;
    ``model``: the crane of ``res`` where it has extra degrees of freedom (its
    ``qm_index``, ``qdm_index``), None for the base model."""
    qm, qdm = (QM, QM_DOT) if model is None else (model.qm_index, model.qdm_index)
    P = res.linear.M @ res.shapes[:, _pendulum_modes(res)]
    return np.concatenate([(x[qm] - res.x0[qm]) @ P, x[qdm] @ P])


def pendulum_swing(res: ModalResult, model: CraneModel, state: np.ndarray) -> float:
    """Payload swing [m] a :func:`pendulum_state` stands for: per mode, the amplitude
    ``sqrt(eta^2 + (deta / omega)^2)`` times its upper rope angle per unit coordinate
    (own direction) times the pendulum length ``l + l_dp``, root sum of squares."""
    k = _pendulum_modes(res)
    S = res.shapes[ROPE_ANGLES, k]  # rope angles phi_x, phi_y per unit modal coordinate [rad]
    gain = np.abs(S).max(axis=0) * (res.x0[QA][2] + model.op.sling_length)
    amp = np.hypot(state[0:2], state[2:4] / res.omega[k])
    return float(np.sqrt(np.sum((gain * amp) ** 2)))


def _pendulum_modes(res: ModalResult) -> list[int]:
    return [int(res.modes(direction=d, kind="pendulum")[0]) for d in ("slewing", "radial")]


def correction_basis(res: ModalResult, n: int, T: float, a_max: np.ndarray) -> np.ndarray:
    """(4, n, 3) correction tables: cos and sin at the slewing pendulum frequency on the
    slewing drive, then at the radial one on the trolley (module docstring), each made
    orthogonal to constants and ramps on the ``n`` control intervals of length ``T`` [s]
    (no change of the final drive speed or position) and scaled to
    ``BASIS_SCALE * a_max`` at its peak."""
    t = np.arange(n) * T
    G = np.column_stack([np.ones(n), t])
    basis = np.zeros((4, n, 3))
    for j, k in enumerate(_pendulum_modes(res)):
        for i, f in enumerate((np.cos(res.omega[k] * t), np.sin(res.omega[k] * t))):
            f = f - G @ np.linalg.lstsq(G, f, rcond=None)[0]
            basis[2 * j + i, :, j] = f * (BASIS_SCALE * a_max[j] / np.abs(f).max())
    return basis


def rk4_substeps(
    model: CraneModel, res: ModalResult, T: float, held: np.ndarray | None = None
) -> int:
    """RK4 steps per control period ``T`` [s] that keep the stiffest mode of ``model``'s
    linearisation ``res`` at ``omega dt <= OMEGA_DT``, with the DOFs ``held`` (bool, n_m)
    held at rest besides the model's frozen ones."""
    free = ~(model.frozen if held is None else (model.frozen | held))
    K = res.linear.K[np.ix_(free, free)]
    M = res.linear.M[np.ix_(free, free)]
    w_max = math.sqrt(max(float(np.max(np.linalg.eigvals(np.linalg.solve(M, K)).real)), 0.0))
    return max(1, math.ceil(T * w_max / OMEGA_DT))


def rollout_tables(
    model: CraneModel, x0: np.ndarray, tables: np.ndarray, T: float,
    held: np.ndarray, n_sub: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """States of ``model`` driven by each of ``tables`` from ``x0``, integrated with RK4.

    ``tables`` (N, n, 3) accelerations held over each control period ``T`` [s];
    rollout ``i`` holds the DOFs ``held[i]`` (bool, n_m) at their values in ``x0``,
    besides the model's frozen ones, and takes ``n_sub[i]`` steps per period
    (:func:`agents.baselines.rollout.rollouts`, one compiled call). Returns the states
    (N, n + 1, n_x) at the control instants and the integrator status (N,) (0: ok).
    """
    tables = np.ascontiguousarray(tables, dtype=np.float64)
    N, n = tables.shape[:2]
    frozen = np.ascontiguousarray(np.asarray(held, bool) | model.frozen)
    n_sub = np.asarray(n_sub, np.int64)
    out = np.empty((N, n + 1, model.n_x))
    status = np.zeros(N, np.int64)
    tab_a, tab_b, _ = TABLEAUX["rk4"]
    rollouts(model.variant_index, np.asarray(x0, np.float64), tables, model.p, model.D, frozen,
             model.lim, T / n_sub, n_sub, tab_a, tab_b, out, status)  # fmt: skip
    return out, status


def _swing_meter(res: ModalResult, model: CraneModel):
    """``x -> (pendulum_state(res, x), its pendulum_swing)``, the modes' projection and
    gains computed once."""
    k = _pendulum_modes(res)
    P = res.linear.M @ res.shapes[:, k]
    qm, qdm = model.qm_index, model.qdm_index  # the base layout, extra DOFs appended
    q0 = res.x0[qm]
    gain = np.abs(res.shapes[ROPE_ANGLES, k]).max(axis=0) * (res.x0[QA][2] + model.op.sling_length)
    w = res.omega[k]

    def measure(x: np.ndarray) -> tuple[np.ndarray, float]:
        e = np.concatenate([(x[qm] - q0) @ P, x[qdm] @ P])
        return e, float(np.sqrt(np.sum((gain * np.hypot(e[0:2], e[2:4] / w)) ** 2)))

    return measure


def _singular(J: np.ndarray) -> bool:
    return not np.isfinite(J).all() or np.linalg.cond(J) > 1e10


def _chord_fd(model, res, x0, table, basis, T, tol, max_iter) -> tuple:
    """``method="fd"`` of :func:`plan_reference`: ``(planned, states, swing0, swing, c,
    iterations, reason)``, ``reason`` empty unless it failed (``planned``, ``states``
    None)."""
    measure = _swing_meter(res, model)
    X, status = simulate_table(model, x0, np.concatenate([table[None], table[None] + basis]), T)
    if np.any(status != OK):
        return None, None, math.nan, math.nan, np.zeros(4), 0, SIMULATION_FAILED
    e, swing = measure(X[0, -1])
    J = np.column_stack([measure(X[1 + i, -1])[0] - e for i in range(4)])
    if _singular(J):
        return None, None, math.nan, math.nan, np.zeros(4), 0, SINGULAR
    swing0, c, states, it, planned = swing, np.zeros(4), X[0], 0, table
    while not swing <= tol and it < max_iter:  # (a NaN swing does not count as converged)
        c = c - np.linalg.solve(J, e)
        planned = table + np.tensordot(c, basis, axes=1)
        Xi, status = simulate_table(model, x0, planned[None], T)
        it += 1
        if status[0] != OK:
            return None, None, swing0, math.nan, c, it, SIMULATION_FAILED
        states = Xi[0]
        e, swing = measure(states[-1])
    return planned, states, swing0, swing, c, it, ""


def _broyden(model, res, x0, table, basis, T, tol, max_iter) -> tuple:
    """``method="broyden"`` of :func:`plan_reference` (module docstring), results as
    :func:`_chord_fd`'s; ``swing0`` is the reduced model's."""
    held = np.zeros(model.n_m, bool)
    held[[Q_M_NAMES.index(q) for q in REDUCED_HELD]] = True
    n_red = rk4_substeps(model, res, T, held)
    n_full = rk4_substeps(model, res, T)
    nothing_held = np.zeros((1, model.n_m), bool)
    measure = _swing_meter(res, model)

    def reduced(tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rollout_tables(model, x0, tables, T, np.tile(held, (len(tables), 1)),
                              np.full(len(tables), n_red))  # fmt: skip

    def update(J: np.ndarray, step: np.ndarray, de: np.ndarray) -> np.ndarray:
        return J + np.outer(de - J @ step, step) / (step @ step)  # Broyden: J step = de

    X, status = reduced(np.concatenate([table[None], table[None] + basis]))
    if np.any(status != OK):
        return None, None, math.nan, math.nan, np.zeros(4), 0, SIMULATION_FAILED
    e, swing0 = measure(X[0, -1])
    J = np.column_stack([measure(X[1 + i, -1])[0] - e for i in range(4)])
    if _singular(J):
        return None, None, swing0, math.nan, np.zeros(4), 0, SINGULAR
    # one secant step on the reduced model, then on the model itself
    step = -np.linalg.solve(J, e)
    Xr, status = reduced((table + np.tensordot(step, basis, axes=1))[None])
    if status[0] != OK:
        return None, None, swing0, math.nan, step, 0, SIMULATION_FAILED
    e_red = measure(Xr[0, -1])[0]
    J = update(J, step, e_red - e)
    if _singular(J):
        return None, None, swing0, math.nan, step, 0, SINGULAR
    c = step - np.linalg.solve(J, e_red)
    swing, it, e, states, planned = math.nan, 0, None, None, table
    while not swing <= tol and it < max_iter:  # (a NaN swing does not count as converged)
        if e is not None:
            if _singular(J):
                return None, None, swing0, swing, c, it, SINGULAR
            step = -np.linalg.solve(J, e)
            c = c + step
        planned = table + np.tensordot(c, basis, axes=1)
        Xi, status = rollout_tables(model, x0, planned[None], T, nothing_held,
                                    np.array([n_full]))  # fmt: skip
        it += 1
        if status[0] != OK:
            return None, None, swing0, math.nan, c, it, SIMULATION_FAILED
        states = Xi[0]
        e_new, swing = measure(states[-1])
        if e is not None:
            J = update(J, step, e_new - e)
        e = e_new
    return planned, states, swing0, swing, c, it, ""


def plan_reference(
    model: CraneModel,
    start: np.ndarray,
    target: np.ndarray,
    table: np.ndarray,
    T: float,
    a_max: np.ndarray,
    v_max: np.ndarray,
    tol: float = 1e-4,
    max_iter: int = 6,
    res: ModalResult | None = None,
    method: str = "broyden",
) -> PlannedReference:
    """Correct a reference ``table`` so that the nominal nonlinear crane ends it without swing.

    Parameters
    ----------
    model
        Design model (the data sheet at the episode's operating point).
    start, target
        (3,) drive positions [rad, m, m]; the crane starts at rest in its position
        of rest (38) at ``start``.
    table
        (n, 3) reference accelerations [rad/s^2, m/s^2, m/s^2] held over each control
        period ``T`` [s], from ``start`` to ``target``.
    a_max, v_max
        (3,) drive acceleration and speed limits: a planned table that would exceed
        them is not used.
    tol
        Payload swing [m] (:func:`pendulum_swing`) at which the iteration stops.
    max_iter
        Iterations at most (:attr:`PlannedReference.iterations`).
    res
        ``modal_analysis(model, target[1], target[2], check=False)`` if already computed.
    method
        ``"broyden"``: Broyden's iteration on the model integrated with RK4, from the
        Jacobian of the reduced model (module docstring); ``"fd"``: the chord
        iteration with the finite-difference Jacobian, both on the model's own
        integrator (``model.dt``, ``model.method``).

    Returns
    -------
    PlannedReference
        With ``ok`` False (and the input table) where the reference is too short to
        carry the correction (less than one period of the slower pendulum mode), the
        Jacobian is singular, the simulation fails, the iteration does not reach
        ``tol``, the planned table leaves the drive limits or the design model's
        drive limits clip its motion (more than 1e-6 rad or m from the planned
        drive positions and speeds).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    table = np.asarray(table, dtype=np.float64)
    n = len(table)
    a_max, v_max = np.asarray(a_max, float), np.asarray(v_max, float)
    if res is None:
        res = modal_analysis(model, float(target[1]), float(target[2]), check=False)

    zero = np.zeros(4)

    def failed(reason: str, swing=(math.nan, math.nan), it=0, c=zero) -> PlannedReference:
        return PlannedReference(table, None, swing, c, it, False, reason)

    w_min = min(res.omega[k] for k in _pendulum_modes(res))
    if n * T < 2.0 * math.pi / w_min:
        return failed(f"reference of {n * T:.1f} s is shorter than a pendulum period")
    x0 = model.rest_state(gamma=float(start[0]), x_tr=float(start[1]), l=float(start[2]))
    basis = correction_basis(res, n, T, a_max)
    iterate = _chord_fd if method == "fd" else _broyden
    planned, states, swing0, swing, c, it, reason = iterate(
        model, res, x0, table, basis, T, tol, max_iter
    )
    if reason:
        return failed(reason, (swing0, swing), it, c)
    if not swing <= tol:
        return failed(f"no convergence in {max_iter} iterations", (swing0, swing), it, c)
    if np.any(np.abs(planned) > a_max * (1 + 1e-12)):
        return failed("planned accelerations exceed the drive limits", (swing0, swing), it, c)
    pos, vel = integrate_profile(planned, start, T)  # exact at the control instants (ZOH)
    if np.any(np.abs(vel) > v_max * (1 + 1e-12)):
        return failed("planned speeds exceed the drive limits", (swing0, swing), it, c)
    # the design model clamps its drives (speed, position limits): the simulated motion
    # must be the planned one, or the plan was made on a clipped motion
    if (np.abs(states[:, 10:13] - pos).max() > 1e-6
            or np.abs(states[:, 23:26] - vel).max() > 1e-6):  # fmt: skip
        return failed("the drive limits clipped the planned motion", (swing0, swing), it, c)
    return PlannedReference(planned, states, (swing0, swing), c, it, True, "", pos, vel)
