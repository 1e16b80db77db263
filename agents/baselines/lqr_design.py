"""Design of the gain-scheduled LQR (:class:`agents.baselines.lqr.LQRPolicy`).

At an operating point (trolley position ``x_tr``, rope length ``l`` [m]) the
linearisation (39) ``M q_dd + K q = B q_dd_a`` about the position of rest (38)
(:func:`crane_env.modal.analysis.modal_analysis`) is reduced to the three drives
as double integrators and a few modes of the elastic model
(:func:`reduced_model`),

.. math:: \\ddot\\eta_k + \\omega_k^2 \\eta_k = \\hat{\\mathbf q}_k^T \\mathbf B\\,
   \\ddot{\\mathbf q}_a ,

the two pendulum modes (lowest slewing and radial) and, for the observer, the
next modes the rope angles see (tower torsion, double pendulum). On it
:func:`design` computes, after zero-order-hold discretisation at the control
period (:func:`discretise`), the discrete LQR gain ``K``
(:func:`scipy.linalg.solve_discrete_are`, Bryson's rule in metres at the
payload: :func:`weights`) and the steady-state Kalman gain of the modal
observer from the measured rope angles and rates, ``phi - phi_0 = sum_k
phi_hat_k eta_k``. :func:`design_schedule` designs a grid over the episode's
trolley and rope range (every node's modal basis aligned with the first
node's), :func:`interpolate` interpolates it bilinearly
(:func:`crane_env.modal.energy.grid_cell`). :func:`closed_loop_eigenvalues`
checks a design on the full linearisation of a (randomised) plant.

References: Rauscher & Sawodny's flexible multibody crane model (the
equation numbers); Bryson & Ho, *Applied Optimal Control* (weights); the
design notes of the LQR in ``docs/agents.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from crane_env.modal.analysis import ModalResult, modal_analysis, modal_analysis_batch, rest_state
from crane_env.modal.energy import grid_cell, sway_jacobian
from crane_env.model.coordinates import ROPE_ANGLES
from crane_env.model.simulation import CraneModel

#: the radial double pendulum joins the observer only where it stays below this share of
#: the next radial mode's frequency (heavy payloads lift it into the jib's radial bending)
RADIAL_SEPARATION = 0.8
#: state (and q) indices of the upper rope angles phi_x, phi_y
PHI_X, PHI_Y = range(ROPE_ANGLES.start, ROPE_ANGLES.stop)
#: entries of a node's design that the schedule keeps (:func:`design_schedule`)
SCHEDULE_KEYS = ("K", "L", "Ao", "Bo", "C", "phi0")


@dataclass(frozen=True)
class DesignSettings:
    """Weights and noise levels of the LQR design (:class:`agents.baselines.lqr.LQRPolicy`).

    ``sway_weight`` payload sway displacement [m] that costs as much as 1 m of
    position error; ``position_weight`` [m], ``speed_weight`` [m/s] scales of
    Bryson's rule; ``process_noise`` [rad/s^2], ``angle_noise`` [rad],
    ``rate_noise`` [rad/s] of the Kalman filter; ``observer_modes``: carry the
    torsion and double-pendulum modes in the observer; ``observer_weight``: cost
    of their payload swing relative to the pendulum modes' (0: not fed back).
    """

    sway_weight: float = 0.1
    position_weight: float = 1.0
    speed_weight: float = 1.0
    process_noise: float = 0.01
    angle_noise: float = 0.1
    rate_noise: float = 0.1
    observer_modes: bool = True
    observer_weight: float = 1.0


def reduced_model(
    model: CraneModel,
    x_tr: float,
    l: float,
    observer_modes: bool = True,
    reference: dict[str, np.ndarray] | None = None,
    radial: bool = True,
    res: ModalResult | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Continuous reduced design model at one operating point.

    Parameters
    ----------
    res
        ``modal_analysis(model, x_tr, l, check=False)`` if already computed.
    observer_modes
        Add, after the two pendulum modes, the next modes of each direction the
        rope angles see: slewing the tower torsion and
        the double pendulum, radial the double pendulum (without payload: the
        torsion only), taken by frequency rank within a direction.
    radial
        Include the radial observer mode (see :func:`radial_separated`).
    reference
        Shapes returned by the call at another scheduling node: each direction's
        observer modes are expressed in the basis of their subspace closest to
        the reference's (orthogonal Procrustes in the mass metric), and the
        pendulum modes take the reference's sign. Torsion and slewing double
        pendulum veer (both near 4 rad/s): single mode shapes rotate within
        their plane across the grid, the plane does not, so the basis stays
        smooth and the gains interpolate. Without a reference the observer
        modes' rope-angle entries in their own direction are made positive.

    Returns
    -------
    A, B
        (6 + 2 m, 6 + 2 m) and (6 + 2 m, 3) of ``dz/dt = A z + B u`` with m modal
        coordinates (state ``[e_gamma, e_x, e_l, de_gamma, de_x, de_l, eta_s, deta_s,
        eta_r, deta_r]``, observer modes after
        ``deta_r``; u: drive accelerations [rad/s^2, m/s^2, m/s^2]). The
        observer modes of one direction may be coupled (a rotated modal basis).
    phi_hat
        (m, 2) rope-angle entries (phi_x, phi_y) of the coordinates [rad per unit].
    phi0
        (2,) rope angles phi_x, phi_y at rest [rad].
    shapes
        The bases used, per key ``"pendulum"`` (n_m, 2), ``"slewing"``, ``"radial"``
        (n_m, k): pass as ``reference`` at the neighbouring nodes.
    """
    if res is None:
        res = modal_analysis(model, float(x_tr), float(l), check=False)
    M = res.linear.M
    payload = model.op.payload_mass > 0
    n_obs = {"slewing": 2 if payload else 1, "radial": 1 if payload and radial else 0}
    pend = [int(res.modes(direction=d, kind="pendulum")[0]) for d in ("slewing", "radial")]
    P = res.shapes[:, pend].copy()
    w2 = [res.omega[k] ** 2 for k in pend]
    for j in range(2):
        ref_sign = 1.0 if reference is None else P[:, j] @ M @ reference["pendulum"][:, j]
        if ref_sign < 0:
            P[:, j] = -P[:, j]
    blocks = [(P[:, [0]], np.array([[w2[0]]])), (P[:, [1]], np.array([[w2[1]]]))]
    shapes = {"pendulum": P}
    if observer_modes:
        for direction, row in (("slewing", PHI_X), ("radial", PHI_Y)):
            ranked = sorted((int(k) for k in res.modes(direction=direction) if int(k) not in pend),
                            key=lambda k: res.omega[k])[: n_obs[direction]]  # fmt: skip
            if not ranked:
                continue
            S = res.shapes[:, ranked]
            W = np.diag(res.omega[ranked] ** 2)
            if reference is None:
                R = np.diag(np.where(S[row] < 0, -1.0, 1.0))
            else:  # orthogonal Procrustes: R = argmin |S R - S_ref|_M
                U, _, Vt = np.linalg.svd(S.T @ M @ reference[direction])
                R = U @ Vt
            S = S @ R
            shapes[direction] = S
            blocks.append((S, R.T @ W @ R))
    m = sum(b[0].shape[1] for b in blocks)
    A = np.zeros((6 + 2 * m, 6 + 2 * m))
    B = np.zeros((6 + 2 * m, 3))
    A[0:3, 3:6] = np.eye(3)
    B[3:6] = np.eye(3)
    phi_hat = np.empty((m, 2))
    j = 0
    for S, Kb in blocks:
        idx = [6 + 2 * (j + c) for c in range(S.shape[1])]
        for c, i in enumerate(idx):
            A[i, i + 1] = 1.0
            for c2, i2 in enumerate(idx):
                A[i + 1, i2] = -Kb[c, c2]
            B[i + 1] = S[:, c] @ res.linear.B
            phi_hat[j + c] = S[ROPE_ANGLES, c]
        j += S.shape[1]
    return A, B, phi_hat, res.x0[ROPE_ANGLES].copy(), shapes


def radial_separated(
    model: CraneModel, xs: np.ndarray, ls: np.ndarray, analyses: dict | None = None
) -> bool:
    """Whether the radial double pendulum stays below ``RADIAL_SEPARATION`` times the
    next radial mode's frequency at the corners of the trolley x rope range [m].

    Where it does not, it veers with the jib's radial bending and the tower bending
    over the scheduling grid: the mode set of the observer would change between
    nodes and interpolated filters go unstable (up to 6 1/s growth on the full
    linearisation, measured on 60 episodes); the LQR then leaves it out. It is
    then near or above 8 rad/s, where the slow filter hardly responds anyway.
    ``analyses``: ``{(x, l): modal_analysis(model, x, l, check=False)}`` already
    computed (the scheduling nodes'), used where it has the corner.
    """
    if model.op.payload_mass <= 0:
        return False
    for x in (xs[0], xs[-1]):
        for l in (ls[0], ls[-1]):
            res = (analyses or {}).get((float(x), float(l)))
            if res is None:
                res = modal_analysis(model, float(x), float(l), check=False)
            ks = sorted((int(k) for k in res.modes(direction="radial")), key=lambda k: res.omega[k])
            if len(ks) < 3 or res.omega[ks[1]] >= RADIAL_SEPARATION * res.omega[ks[2]]:
                return False
    return True


def cell(nodes: np.ndarray, v: float | np.ndarray) -> tuple:
    """Lower and upper grid index and the fraction between them of ``v`` in ``nodes``.

    Clamped to the grid (:func:`crane_env.modal.energy.grid_cell`); a single node:
    0, 0, 0. Scalars in, scalars out (the per-step path); arrays elementwise.
    """
    if np.ndim(v) == 0:
        if len(nodes) == 1:
            return 0, 0, 0.0
        i, t = grid_cell(nodes, float(v))
        return i, i + 1, t
    v = np.asarray(v, float)
    if len(nodes) == 1:
        z = np.zeros(v.shape, int)
        return z, z, np.zeros(v.shape)
    # grid_cell elementwise
    i = np.clip(np.searchsorted(nodes, v) - 1, 0, len(nodes) - 2)
    t = np.clip((v - nodes[i]) / (nodes[i + 1] - nodes[i]), 0.0, 1.0)
    return i, i + 1, t


def interpolate(
    schedule: dict[str, np.ndarray], nodes_x: np.ndarray, nodes_l: np.ndarray,
    x_tr: float | np.ndarray, l: float | np.ndarray, keys: tuple[str, ...] | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Design matrices of ``schedule`` interpolated bilinearly at (x_tr, l) [m].

    ``schedule``: per key an array (n_x, n_l, ...) over the grid ``nodes_x`` x
    ``nodes_l`` (clamped to it). ``x_tr``, ``l`` scalars, or arrays of one shape
    ``s``: every matrix then gets the leading shape ``s``. ``keys``: only these
    entries.
    """
    i0, i1, a = cell(nodes_x, x_tr)
    j0, j1, b = cell(nodes_l, l)
    w = [(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b]
    scalar = np.ndim(a) == 0 and np.ndim(b) == 0
    out = {}
    for k in keys or schedule:
        G = schedule[k]
        # array weights broadcast over the matrix axes
        c = w if scalar else [wi[(...,) + (None,) * (G.ndim - 2)] for wi in w]
        out[k] = (c[0] * G[i0, j0] + c[1] * G[i1, j0]
                  + c[2] * G[i0, j1] + c[3] * G[i1, j1])  # fmt: skip
    return out


class PackedSchedule:
    """A schedule's matrices of each grid node in one row, for the per-step interpolation.

    :meth:`at` gives what :func:`interpolate` gives at a scalar (x_tr, l), bit for
    bit (the same four weighted terms, summed in the same order, for every entry),
    with one interpolation of the packed row instead of one per matrix. The
    matrices it returns are views of one fresh array per call.
    """

    def __init__(self, schedule: dict[str, np.ndarray]) -> None:
        self.source = schedule
        self.keys = tuple(schedule)
        first = schedule[self.keys[0]]
        n_x, n_l = first.shape[:2]
        self.shapes = [schedule[k].shape[2:] for k in self.keys]
        self.data = np.concatenate(
            [schedule[k].reshape(n_x, n_l, -1) for k in self.keys], axis=2
        )
        bounds = np.cumsum([0] + [int(np.prod(sh)) for sh in self.shapes])
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    def at(self, nodes_x: np.ndarray, nodes_l: np.ndarray, x_tr: float, l: float
           ) -> dict[str, np.ndarray]:  # fmt: skip
        """Every matrix interpolated bilinearly at the scalars (x_tr, l) [m] (clamped)."""
        i0, i1, a = cell(nodes_x, x_tr)
        j0, j1, b = cell(nodes_l, l)
        G = self.data
        row = ((1 - a) * (1 - b) * G[i0, j0] + a * (1 - b) * G[i1, j0]
               + (1 - a) * b * G[i0, j1] + a * b * G[i1, j1])  # fmt: skip
        return {k: row[sl].reshape(sh)
                for k, sl, sh in zip(self.keys, self.slices, self.shapes, strict=True)}  # fmt: skip


def weights(
    settings: DesignSettings, a_max: np.ndarray, x_tr: float, m: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Q (6 + 2 m, 6 + 2 m) and R (3, 3) of Bryson's rule at trolley position ``x_tr``
    [m] for ``m`` modal coordinates (their entries zero here; see :func:`design`)."""
    r = max(x_tr, 1.0)  # [m] radius converting slewing angles to payload metres
    sp = settings.position_weight
    sv = settings.speed_weight
    q = np.array([
        (r / sp) ** 2, 1 / sp**2, 1 / sp**2,
        (r / sv) ** 2, 1 / sv**2, 1 / sv**2,
        *([0.0] * (2 * m)),
    ])  # fmt: skip
    Q = np.diag(q)
    R = np.diag(1.0 / a_max**2)
    return Q, R


def solve_dare(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
    tol: float = 1e-13, max_iter: int = 60,
) -> np.ndarray:  # fmt: skip
    """Stabilising solutions ``X`` of stacked discrete algebraic Riccati equations.

    .. math:: X = A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q

    (the equation of :func:`scipy.linalg.solve_discrete_are`) for each of the
    stacked ``A`` (N, n, n), ``B`` (N, n, m), ``Q`` (N, n, n), ``R`` (N, m, m), in the
    form ``X = Q + A^T X (I + G X)^-1 A`` with ``G = B R^-1 B^T``, by the
    structure-preserving doubling algorithm (SDA; reviewed by F. Poloni, "Iterative
    and doubling algorithms for Riccati-type matrix equations", arXiv:2005.08903):
    from ``A_0 = A``, ``G_0 = G``, ``H_0 = Q``,

    .. math:: W_k = I + G_k H_k, \\quad A_{k+1} = A_k W_k^{-1} A_k, \\quad
       G_{k+1} = G_k + A_k W_k^{-1} G_k A_k^T, \\quad
       H_{k+1} = H_k + A_k^T H_k W_k^{-1} A_k,

    ``H_k -> X`` with an error falling like ``rho^(2^k)`` (``rho`` the spectral radius
    of the closed loop; 13-20 steps for the LQR's designs). All N equations step
    together, a few batched solves and products per step, until each one's ``H``
    changes by at most ``tol`` of its largest entry; one not converged in
    ``max_iter`` steps is solved by :func:`scipy.linalg.solve_discrete_are`.
    """
    A0 = np.asarray(A, dtype=float)
    A = A0.copy()
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    n = A.shape[-1]
    Bt = np.swapaxes(B, -1, -2)
    G = B @ np.linalg.solve(R, Bt)
    H = Q.copy()
    eye = np.eye(n)
    done = np.zeros(len(A), bool)
    for _ in range(max_iter):
        S = np.linalg.solve(eye + G @ H, np.concatenate([A, G], axis=-1))
        At = np.swapaxes(A, -1, -2)
        H_new = H + At @ H @ S[..., :n]
        G = G + A @ S[..., n:] @ At
        A = A @ S[..., :n]
        H_new = 0.5 * (H_new + np.swapaxes(H_new, -1, -2))
        G = 0.5 * (G + np.swapaxes(G, -1, -2))
        done = np.abs(H_new - H).max(axis=(1, 2)) <= tol * np.abs(H_new).max(axis=(1, 2))
        H = H_new
        if done.all():
            return H
    for i in np.flatnonzero(~done):
        H[i] = sla.solve_discrete_are(A0[i], B[i], Q[i], R[i])
    return H


def design(
    model: CraneModel, x_tr: float, l: float, T: float, a_max: np.ndarray,
    settings: DesignSettings, reference: dict[str, np.ndarray] | None = None,
    radial: bool = True, res: ModalResult | None = None,
) -> dict:  # fmt: skip
    """Discrete LQR and modal observer at one operating point (m modes).

    ``a_max`` (3,) drive acceleration limits [rad/s^2, m/s^2, m/s^2] (the
    action's scale), ``settings`` the weights and noise levels, ``T`` the
    control period [s]; ``reference`` and ``radial`` as for
    :func:`reduced_model`; ``res``: the point's ``modal_analysis(model, x_tr,
    l, check=False)`` if already computed. The Riccati equations are solved by
    :func:`solve_dare` (:func:`design_schedule` solves all nodes' together).

    Returns
    -------
    dict
        ``K`` (3, 6 + 2 m) on the reduced state (zero on the observer modes
        without ``observer_weight``),
        ``L`` (2 m, 4) Kalman gain of the modal observer, ``Ao`` (2 m, 2 m),
        ``Bo`` (2 m, 3), ``C`` (4, 2 m) of the modal part (measured
        ``[phi_x - phi0_x, phi_x_dot, phi_y - phi0_y, phi_y_dot]``), ``phi0``
        (2,), ``Ad``, ``Bd`` and the closed-loop eigenvalues ``eig`` of the
        controlled part (drives and pendulum modes, and the observer modes with
        ``observer_weight``) under state feedback on the design model.
    """
    return solve_designs([design_problem(model, x_tr, l, T, a_max, settings, reference,
                                         radial, res)])[0]  # fmt: skip


def design_problem(
    model: CraneModel, x_tr: float, l: float, T: float, a_max: np.ndarray,
    settings: DesignSettings, reference: dict[str, np.ndarray] | None = None,
    radial: bool = True, res: ModalResult | None = None,
) -> dict:  # fmt: skip
    """:func:`design` up to its Riccati equations (arguments as there).

    Returns the continuous reduced model ``A``, ``B`` (:func:`reduced_model`) and the
    control period ``T`` [s], the LQR weights ``Q``, ``R`` and the slice ``c`` of the
    state they control, the observer's ``C``, its noise covariances ``W`` (process)
    and ``V`` (measurement), ``phi0`` and ``shapes``; :func:`solve_designs` finishes it.
    """
    A, B, phi_hat, phi0, shapes = reduced_model(
        model, x_tr, l, settings.observer_modes, reference, radial, res
    )
    m = len(phi_hat)
    L = l + model.op.sling_length if model.op.payload_mass > 0 else l
    Q, R = weights(settings, a_max, x_tr, m)
    w_p = math.sqrt(model.params.g / L)
    # sway cost on the payload displacement relative to the trolley, L phi [m]
    # of the pendulum modes
    for j in range(2):
        i = 6 + 2 * j
        c = L * phi_hat[j, j] / settings.sway_weight
        Q[i, i] = c**2
        Q[i + 1, i + 1] = (c / w_p) ** 2
    # LQR on drives and pendulum modes; the observer modes get no feedback (K = 0)
    # unless observer_weight: their payload swing (sway Jacobian times the mode
    # shape [m per unit coordinate]) then costs observer_weight times the pendulum's,
    # amplitude sqrt(eta^2 + (deta / omega)^2) as for the pendulum modes, on the
    # diagonal of the (possibly rotated) observer basis (design notes: docs/agents.md)
    c = slice(0, 10)
    if settings.observer_weight > 0 and m > 2:
        if res is None:
            res = modal_analysis(model, float(x_tr), float(l), check=False)
        J = sway_jacobian(model, res.x0)
        cols = [shapes[d] for d in ("slewing", "radial") if d in shapes]
        S_obs = np.hstack(cols)
        w2 = -np.diag(A[7::2, 6::2])[2:]  # omega^2 of each observer coordinate [1/s^2]
        for j in range(S_obs.shape[1]):
            i = 10 + 2 * j
            cj = settings.observer_weight * np.linalg.norm(J @ S_obs[:, j]) / settings.sway_weight
            Q[i, i] = cj**2
            Q[i + 1, i + 1] = cj**2 / max(w2[j], 1e-6)
        c = slice(0, 6 + 2 * m)
    # steady-state Kalman filter of the modes (drives are measured exactly);
    # measured [phi_x - phi0_x, phi_x_dot, phi_y - phi0_y, phi_y_dot]
    C = np.zeros((4, 2 * m))
    C[0, 0::2] = C[1, 1::2] = phi_hat[:, 0]
    C[2, 0::2] = C[3, 1::2] = phi_hat[:, 1]
    main = np.abs(phi_hat).max(axis=1)  # rope-angle entry of each mode's own direction
    s_acc = settings.process_noise / main
    W = np.diag(np.ravel(np.column_stack([(0.5 * T**2 * s_acc) ** 2, (T * s_acc) ** 2])))
    V = np.diag(np.array([settings.angle_noise, settings.rate_noise] * 2) ** 2)
    return {"A": A, "B": B, "T": T, "Q": Q, "R": R, "c": c, "C": C, "W": W, "V": V,
            "phi0": phi0, "shapes": shapes}  # fmt: skip


def solve_designs(problems: list[dict]) -> list[dict]:
    """Finish :func:`design_problem` results: the discrete model ``Ad``, ``Bd``
    (:func:`discretise`) and its modal part ``Ao = Ad[6:, 6:]``, ``Bo = Bd[6:]``, the
    LQR gain ``K`` and the closed-loop eigenvalues ``eig`` (discrete LQR on ``Ad[c,
    c]``, ``Bd[c]``), the steady-state Kalman gain ``L`` of the observer (``Ao``,
    ``C``, ``W``, ``V``); the problems of one size and control period together (one
    matrix exponential and one :func:`solve_dare` call per equation for all). Returns
    the dicts of :func:`design`, in order."""
    out: list[dict] = [{} for _ in problems]
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(problems):
        groups.setdefault((p["A"].shape, p["c"].stop, p["T"]), []).append(i)
    for idx in groups.values():
        c = problems[idx[0]]["c"]
        Ad_all, Bd_all = discretise(np.stack([problems[i]["A"] for i in idx]),
                                    np.stack([problems[i]["B"] for i in idx]),
                                    problems[idx[0]]["T"])  # fmt: skip
        Ad, Bd = Ad_all[:, c, c], Bd_all[:, c]
        Q = np.stack([problems[i]["Q"][c, c] for i in idx])
        R = np.stack([problems[i]["R"] for i in idx])
        P = solve_dare(Ad, Bd, Q, R)
        BtP = np.swapaxes(Bd, -1, -2) @ P
        Kc = np.linalg.solve(R + BtP @ Bd, BtP @ Ad)
        eig = np.linalg.eigvals(Ad - Bd @ Kc)
        Ao, Bo = Ad_all[:, 6:, 6:], Bd_all[:, 6:]
        C = np.stack([problems[i]["C"] for i in idx])
        V = np.stack([problems[i]["V"] for i in idx])
        W = np.stack([problems[i]["W"] for i in idx])
        Ct = np.swapaxes(C, -1, -2)
        S = solve_dare(np.swapaxes(Ao, -1, -2), Ct, W, V)
        Lk = S @ Ct @ np.linalg.inv(C @ S @ Ct + V)
        for j, i in enumerate(idx):
            p = problems[i]
            K = np.zeros((3, p["A"].shape[0]))
            K[:, c] = Kc[j]
            out[i] = {"K": K, "L": Lk[j], "Ao": Ao[j], "Bo": Bo[j], "C": p["C"],
                      "phi0": p["phi0"], "Ad": Ad_all[j], "Bd": Bd_all[j], "eig": eig[j],
                      "shapes": p["shapes"]}  # fmt: skip
    return out


def design_schedule(
    model: CraneModel, nodes_x: np.ndarray, nodes_l: np.ndarray, T: float,
    a_max: np.ndarray, settings: DesignSettings, analyses: dict | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:  # fmt: skip
    """Designs at every node of the trolley x rope grid ``nodes_x`` x ``nodes_l`` [m].

    One modal analysis per node, shared by the radial check
    (:func:`radial_separated`) and the designs; every node's modal basis is
    aligned with the first node's (:func:`reduced_model`), so that the gains
    interpolate; the Riccati equations of all nodes are solved together
    (:func:`solve_designs`). ``analyses``: a dict of modal analyses keyed ``(x,
    l)``, used where it has a node's and given the others. Returns the schedule (per key of
    :data:`SCHEDULE_KEYS` an array (n_x, n_l, ...)), the spectral radius (n_x, n_l)
    of each node's design under state feedback, and whether the radial observer
    mode is carried.
    """
    res = {} if analyses is None else analyses
    todo = [(float(x), float(l)) for x in nodes_x for l in nodes_l
            if (float(x), float(l)) not in res]  # fmt: skip
    todo = list(dict.fromkeys(todo))
    x0s = [rest_state(model, x, l) for x, l in todo]  # what modal_analysis solves first
    res.update(zip(todo, modal_analysis_batch(model, x0s), strict=True))
    radial = settings.observer_modes and radial_separated(model, nodes_x, nodes_l, res)
    x0, l0 = float(nodes_x[0]), float(nodes_l[0])
    first = design_problem(model, x0, l0, T, a_max, settings, None, radial, res[x0, l0])
    problems = [first if (i, j) == (0, 0) else
                design_problem(model, x, l, T, a_max, settings, first["shapes"], radial,
                               res[float(x), float(l)])
                for i, x in enumerate(nodes_x) for j, l in enumerate(nodes_l)]  # fmt: skip
    solved = solve_designs(problems)
    nl = len(nodes_l)
    designs = [solved[i * nl : (i + 1) * nl] for i in range(len(nodes_x))]
    schedule = {k: np.array([[d[k] for d in row] for row in designs]) for k in SCHEDULE_KEYS}
    spectral_radius = np.array([[np.max(np.abs(d["eig"])) for d in row] for row in designs])
    return schedule, spectral_radius, radial


def discretise(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation at the control period ``T`` [s] of ``A`` (..., n, n),
    ``B`` (..., n, m), stacked alike (one matrix exponential call for the stack)."""
    n, m = B.shape[-2:]
    Z = np.zeros(A.shape[:-2] + (n + m, n + m))
    Z[..., :n, :n] = A
    Z[..., :n, n:] = B
    E = sla.expm(Z * T)
    return E[..., :n, :n], E[..., :n, n:]


def closed_loop(
    design: dict, plant: CraneModel, x_tr: float, l: float, T: float,
    D: np.ndarray | None = None,
) -> tuple[float, float]:  # fmt: skip
    """Largest closed-loop eigenvalue of an LQR design on the full linearisation
    (:func:`closed_loop_eigenvalues`).

    Returns
    -------
    rho, omega
        Spectral radius of the discrete closed loop (state and observer) and the
        frequency [rad/s] of that eigenvalue; ``log(rho) / T`` is its growth rate [1/s].
    """
    ev = closed_loop_eigenvalues(design, plant, x_tr, l, T, D)
    i = int(np.argmax(np.abs(ev)))
    return float(np.abs(ev[i])), float(abs(np.angle(ev[i])) / T)


def closed_loop_eigenvalues(
    design: dict, plant: CraneModel, x_tr: float, l: float, T: float,
    D: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """Eigenvalues of the discrete closed loop of an LQR design on the full linearisation.

    The plant is the full linearisation (39) of ``plant`` at (``x_tr``, ``l``)
    [m] (all mechanical DOFs and the three drives), with the damping matrix
    ``D`` (n_m, n_m) [N s/m ...] if given, discretised exactly (ZOH) at the
    control period ``T`` [s]; the controller is ``design`` (a :func:`design` or
    :func:`interpolate` dict) with its observer, regulating to the
    target without reference and without clipping.

    Returns
    -------
    numpy.ndarray
        (2 (n_m + 3) + 2 m,) complex eigenvalues of state and observer: ``log|z| / T``
        is a mode's growth rate [1/s], ``|angle z| / T`` its frequency [rad/s].
    """
    lin = modal_analysis(plant, float(x_tr), float(l), check=False).linear
    n = lin.M.shape[0]
    n_q = n + 3
    Mi = np.linalg.inv(lin.M)
    A = np.zeros((2 * n_q, 2 * n_q))
    B = np.zeros((2 * n_q, 3))
    A[:n_q, n_q:] = np.eye(n_q)
    A[n_q : n_q + n, :n] = -Mi @ lin.K
    A[n_q : n_q + n, n:n_q] = -Mi @ lin.K_a
    if D is not None:
        A[n_q : n_q + n, n_q : n_q + n] = -Mi @ D
    B[n_q : n_q + n] = Mi @ lin.B
    B[n_q + n :] = np.eye(3)
    Phi, Gam = discretise(A, B, T)
    H = np.zeros((4, 2 * n_q))  # measured [phi_x, phi_x_dot, phi_y, phi_y_dot] (deviations)
    H[0, PHI_X], H[1, n_q + PHI_X], H[2, PHI_Y], H[3, n_q + PHI_Y] = 1.0, 1.0, 1.0, 1.0
    S = np.zeros((6, 2 * n_q))  # drive errors and speeds
    S[0:3, n:n_q] = np.eye(3)
    S[3:6, n_q + n :] = np.eye(3)
    K, Lk, C, Ao, Bo = design["K"], design["L"], design["C"], design["Ao"], design["Bo"]
    Kd, Ke = K[:, :6], K[:, 6:]
    Pe = np.eye(Ao.shape[0]) - Lk @ C  # posterior = Pe eta_pred + Lk H x
    Ux = -Kd @ S - Ke @ Lk @ H  # u = Ux x + Ue eta_pred
    Ue = -Ke @ Pe
    Acl = np.block([[Phi + Gam @ Ux, Gam @ Ue],
                    [Ao @ Lk @ H + Bo @ Ux, Ao @ Pe + Bo @ Ue]])  # fmt: skip
    return np.linalg.eigvals(Acl)
