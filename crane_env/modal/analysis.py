"""Modal analysis of the linearised crane (paper Section 4).

One linearisation, shared by everything: :meth:`CraneModel.rest_state` gives
the position of rest (38), :meth:`CraneModel.linearise` the linear equations of
motion (39); this module solves the generalised eigenproblem (55)

.. math:: (\\mathbf K_{lin} - \\omega_k^2 \\mathbf M_{lin}) \\hat{\\mathbf q}_k = 0

separately in the two blocks that decouple at rest (radial: tower-jib plane;
slewing: out of plane), labels every mode and compares mode shapes by the
mass-weighted modal assurance criterion (:func:`mac`). Sweeps over operating
points are in :mod:`~crane_env.modal.sweeps`, modal energies for reward shaping
in :mod:`~crane_env.modal.energy`, the working-range checks in
:mod:`~crane_env.modal.ranges`.

>>> from crane_env.model.simulation import CraneModel
>>> from crane_env.model.parameters import OperatingPoint
>>> res = modal_analysis(CraneModel(operating_point=OperatingPoint(600.0, 150.0, 2.0)), 38.5, 20.0)
>>> res.kinds[0], res.directions[0]
('pendulum', 'slewing')

Mode kinds
----------
Each mode's energy at its maximum deflection (all potential: strain plus
gravity, ``0.5 phi_G^T K_GG phi_G`` with the diagonal blocks of K, which are
positive; the springs of eq. (26) act on single groups, so K has only small
gravity couplings between groups, while M couples them strongly) is split
over the DOF groups of :data:`DOF_GROUPS`:

* ``pendulum`` group (phi_x, phi_y, psi_x, psi_y): ``pendulum`` when the upper
  and lower pendulum angles of the mode's direction move in phase (or the
  hook-only model, which has a single pendulum), ``double_pendulum`` when they
  move in anti-phase (Fig. 2(c), (h));
* ``tower_bending`` (nu_y, nu_x), ``tower_torsion`` (nu_z), ``jib_radial``
  (beta, rigid jib rotation on its guying), ``jib_slewing_bending``
  (q_v1, q_v2).

Extended variant (13 DOFs, :data:`EXT_DOF_GROUPS`): the slewing-gear
twist delta_s joins ``tower_torsion`` (the superstructure twisting about the
slewing axis), the vertical jib bending q_w1 joins ``jib_radial``, and the rope
stretch forms its own group, whose modes are ``rope_bounce``.

The kind is the group that holds the largest share.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from crane_env.modal.ranges import OperatingRangeError, check_operating_point
from crane_env.model import kernels as _k
from crane_env.model.coordinates import N_M, QA
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel, LinearModel, SimulationError

#: DOF indices of q_m moving in the tower-jib plane at rest [nu_y, beta, phi_y, psi_y].
RADIAL_DOFS = (1, 3, 7, 9)
#: DOF indices of q_m moving out of the tower-jib plane [nu_z, nu_x, q_v1, q_v2, phi_x, psi_x].
SLEWING_DOFS = (0, 2, 4, 5, 6, 8)
#: Frozen DOFs of the hook-only model (payload_mass == 0): the lower pendulum (psi_x, psi_y).
HOOK_ONLY_FROZEN = _k.HOOK_ONLY_FROZEN
#: DOF groups over which the modal energy is distributed (see module docstring).
DOF_GROUPS: dict[str, tuple[int, ...]] = {
    "pendulum": (6, 7, 8, 9),
    "tower_bending": (1, 2),
    "tower_torsion": (0,),
    "jib_radial": (3,),
    "jib_slewing_bending": (4, 5),
}
GROUP_NAMES = tuple(DOF_GROUPS)
KINDS = (
    "pendulum",
    "double_pendulum",
    "tower_bending",
    "tower_torsion",
    "jib_radial",
    "jib_slewing_bending",
)
PENDULUM_KINDS = ("pendulum", "double_pendulum")
#: Extended variant: q_m = [base (10), rope_stretch (10), delta_s (11), q_w1 (12)].
EXT_RADIAL_DOFS = RADIAL_DOFS + (10, 12)
EXT_SLEWING_DOFS = SLEWING_DOFS + (11,)
EXT_DOF_GROUPS: dict[str, tuple[int, ...]] = {
    "pendulum": (6, 7, 8, 9),
    "tower_bending": (1, 2),
    "tower_torsion": (0, 11),
    "jib_radial": (3, 12),
    "jib_slewing_bending": (4, 5),
    "rope": (10,),
}
KINDS = KINDS + ("rope_bounce",)
_GROUP_KIND = {"rope": "rope_bounce"}


def block_dofs(n_m: int) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """(direction, DOF indices) of the two blocks that decouple at rest, for n_m DOFs."""
    if n_m == N_M:
        return (("radial", RADIAL_DOFS), ("slewing", SLEWING_DOFS))
    return (("radial", EXT_RADIAL_DOFS), ("slewing", EXT_SLEWING_DOFS))


def dof_groups(n_m: int) -> dict[str, tuple[int, ...]]:
    """DOF groups of the mode kinds (module docstring) for n_m DOFs (10 or 13)."""
    return DOF_GROUPS if n_m == N_M else EXT_DOF_GROUPS


#: (upper angle, lower angle) per direction, for in/anti-phase pendulum labelling.
_PENDULUM_PAIR = {"radial": (7, 9), "slewing": (6, 8)}


def active_dofs(model: CraneModel) -> np.ndarray:
    """Indices of q_m that carry dynamics (see :func:`~crane_env.model.simulation.frozen_mask`)."""
    return np.flatnonzero(~model.frozen)


def rest_state(
    model: CraneModel, x_tr: float, l: float, q_guess: np.ndarray | None = None, tol: float = 1e-12
) -> np.ndarray:
    """Position of rest (38), ``k(q_m, q_a, 0, 0) = 0``, by Newton, warm-started.

    Same equations as :meth:`CraneModel.rest_state` (gamma = 0); ``q_guess``
    (10) starts the iteration, e.g. from the neighbouring point of a sweep.
    """
    return model.rest_state(0.0, x_tr, l, tol=tol, q_guess=q_guess)


def generalized_eigh(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched generalised symmetric eigenproblem (55): ``K phi = w^2 M phi``.

    Parameters
    ----------
    K, M
        Arrays (..., n, n), symmetric, M positive definite.

    Returns
    -------
    w2, Phi
        Eigenvalues (..., n) ascending, and M-orthonormal eigenvectors (..., n, n)
        (columns), ``Phi^T M Phi = I``.
    """
    L = np.linalg.cholesky(M)
    Linv = np.linalg.inv(L)
    A = Linv @ K @ np.swapaxes(Linv, -1, -2)
    A = 0.5 * (A + np.swapaxes(A, -1, -2))
    w2, Y = np.linalg.eigh(A)
    return w2, np.swapaxes(Linv, -1, -2) @ Y


def mac(phi_a: np.ndarray, phi_b: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Mass-weighted modal assurance criterion between two sets of mode shapes.

    ``MAC_ij = (a_i^T M b_j)^2 / ((a_i^T M a_i)(b_j^T M b_j))`` for the columns of
    ``phi_a`` (n, p) and ``phi_b`` (n, r); 1 for identical shapes, 0 for M-orthogonal.
    """
    Ma = M @ phi_a
    num = (Ma.T @ phi_b) ** 2
    da = np.einsum("ij,ij->j", phi_a, Ma)
    db = np.einsum("ij,ij->j", phi_b, M @ phi_b)
    return num / np.outer(da, db)


def group_energies(phi: np.ndarray, w2: np.ndarray, M: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(n_modes, n_groups) potential-energy fractions: diagonal blocks of K per DOF group.

    ``0.5 phi_G^T K_GG phi_G`` is the strain plus gravitational energy stored in
    group G at the mode's maximum deflection (where it is the mode's whole
    energy). K is nearly block-diagonal over the groups (the springs of eq. (26)
    act on single groups), unlike M, whose large rigid-body couplings (e.g.
    torsion nu_z and jib bending q_v) would smear a kinetic-energy split.
    ``M`` and ``w2`` are accepted for interface symmetry. Stacked inputs
    (``phi`` (..., n_m, n), ``K`` (..., n_m, n_m)) give (..., n_modes, n_groups),
    each point's fractions bit for bit those of the point alone.
    """
    del M, w2
    groups = _group_index(phi.shape[-2])
    out = np.empty((*phi.shape[:-2], phi.shape[-1], len(groups)))
    for g, idx in enumerate(groups):
        p = phi[..., idx, :]
        Kg = K[..., idx[:, None], idx]
        out[..., g] = 0.5 * np.einsum("...im,...ij,...jm->...m", p, Kg, p)
    out = np.clip(out, 0.0, None)
    return out / out.sum(axis=-1, keepdims=True)


@functools.lru_cache(maxsize=4)
def _group_index(n_m: int) -> tuple[np.ndarray, ...]:
    """Index arrays of the groups of :func:`dof_groups` for n_m DOFs."""
    return tuple(np.array(idx) for idx in dof_groups(n_m).values())


def mode_kind(fractions: np.ndarray, phi: np.ndarray, direction: str, hook_only: bool) -> str:
    """Kind (one of :data:`KINDS`) of a mode from its group energy ``fractions``.

    ``phi`` is the mode shape (n_m), ``direction`` its block; a pendulum mode is
    ``double_pendulum`` when its upper and lower angles move in anti-phase.
    """
    return mode_kinds(np.asarray(fractions)[None], np.asarray(phi)[:, None], (direction,),
                      hook_only)[0]  # fmt: skip


def mode_kinds(
    fractions: np.ndarray, phi: np.ndarray, directions: Sequence[str], hook_only: bool
) -> tuple[str, ...]:
    """:func:`mode_kind` of every mode: ``fractions`` (n, groups), ``phi`` (n_m, n)."""
    names = tuple(dof_groups(phi.shape[0]))
    out = []
    for i, g in enumerate(np.argmax(fractions, axis=1)):
        group = names[g]
        if group != "pendulum":
            out.append(_GROUP_KIND.get(group, group))
        elif hook_only:
            out.append("pendulum")
        else:
            up, lo = _PENDULUM_PAIR[directions[i]]
            out.append("pendulum" if phi[up, i] * phi[lo, i] >= 0.0 else "double_pendulum")
    return tuple(out)


def normalise_signs(phi: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Deterministic sign: the largest mass-weighted entry of each mode is positive.

    Stacked inputs (``phi`` (..., n_m, n), ``M`` (..., n_m, n_m)) are normalised point
    by point.
    """
    w = phi * np.sqrt(np.diagonal(M, axis1=-2, axis2=-1))[..., :, None]
    k = np.argmax(np.abs(w), axis=-2)
    s = np.sign(np.take_along_axis(w, k[..., None, :], axis=-2))
    s[s == 0] = 1.0
    return phi * s


@dataclass(frozen=True)
class ModalResult:
    """Modes of one operating point (eq. 55), sorted by frequency. SI units.

    Attributes
    ----------
    omega
        Natural frequencies w_k [rad/s], ascending (n,), n = 10 (8 hook-only).
    shapes
        Mass-normalised mode shapes (10, n): ``shapes.T @ M @ shapes = I``;
        zero rows at frozen DOFs.
    directions, kinds
        ``'radial'``/``'slewing'`` and one of :data:`KINDS` per mode.
    energy_fractions
        (n, 5) share of each mode's energy per group of :data:`DOF_GROUPS`.
    normalized
        Normalised frequencies ``w sqrt((l + l_dp) / g)`` (paper Figs. 3, 4).
    x0
        Position of rest (26), eq. (38).
    linear
        The linearisation (39) the modes come from.
    damping
        Physical damping matrix (10, 10) of the modal damping (40), or None.
    """

    omega: np.ndarray
    shapes: np.ndarray
    directions: tuple[str, ...]
    kinds: tuple[str, ...]
    energy_fractions: np.ndarray
    normalized: np.ndarray
    x0: np.ndarray
    linear: LinearModel
    operating_point: dict = field(default_factory=dict)
    damping: np.ndarray | None = None
    damping_ratios: np.ndarray | None = None

    @property
    def frequency_hz(self) -> np.ndarray:
        """Natural frequencies f = w / (2 pi) [Hz]."""
        return self.omega / (2.0 * np.pi)

    @property
    def n_modes(self) -> int:
        """Number of modes (10, or 8 for the hook-only model)."""
        return len(self.omega)

    def modes(self, direction: str | None = None, kind: str | None = None) -> np.ndarray:
        """Indices of the modes with the given direction and/or kind."""
        return np.array(
            [
                i
                for i in range(self.n_modes)
                if (direction is None or self.directions[i] == direction)
                and (kind is None or self.kinds[i] == kind)
            ],
            dtype=int,
        )

    def to_dict(self) -> dict:
        """JSON-ready summary: ``{"operating_point": ..., "modes": [...]}`` (no NaN)."""
        modes = []
        for i in range(self.n_modes):
            mode = {
                "frequency_hz": float(self.frequency_hz[i]),
                "normalized": float(self.normalized[i]),
                "direction": self.directions[i],
                "kind": self.kinds[i],
            }
            if self.damping_ratios is not None:
                mode["damping_ratio"] = float(self.damping_ratios[i])
            modes.append(mode)
        return {"operating_point": dict(self.operating_point), "modes": modes}


def pendulum_length(op: OperatingPoint, l: float) -> float:
    """Length in the normalisation [m]: ``l + l_dp``, or ``l`` for the hook-only model."""
    return l + op.sling_length if op.payload_mass > 0 else l


def normalized_frequency(omega, op: OperatingPoint, l: float, g: float) -> np.ndarray:
    """Paper's normalised frequency ``2 pi f sqrt((l + l_dp) / g)`` (Figs. 3, 4).

    For the hook-only model (no payload, no sling) the length is ``l``, so a
    rigid crane's hook pendulum gives exactly 1.
    """
    return np.asarray(omega) * np.sqrt(pendulum_length(op, l) / g)


def modal_damping_matrix(
    M: np.ndarray, shapes: np.ndarray, omega: np.ndarray, damping_ratios
) -> np.ndarray:
    """Physical damping matrix of modal damping, eq. (40): ``D = M Phi diag(2 zeta w) Phi^T M``.

    With mass-normalised ``Phi`` this gives ``Phi^T D Phi = diag(2 zeta_k w_k)``;
    pass it as ``CraneModel(damping=D)``. ``damping_ratios`` is a scalar or one
    ratio per mode (in the order of ``omega``).
    """
    z = np.broadcast_to(np.asarray(damping_ratios, dtype=float), omega.shape)
    if not np.all(np.isfinite(z)) or np.any(z < 0):
        raise ValueError(f"damping ratios must be finite and >= 0, got {z}")
    MP = M @ shapes
    D = MP @ np.diag(2.0 * z * omega) @ MP.T
    return 0.5 * (D + D.T)


def state_space(result: ModalResult) -> tuple[np.ndarray, np.ndarray]:
    """First-order form (40) of the linear model: ``d/dt [q, qd] = A [q, qd] + B qdd_a``.

    Written with the signs of ``M qdd + D qd + K q = B_lin qdd_a`` (the paper
    prints the block matrix without the minus signs). Returns A (20, 20),
    B (20, 3) over q_m deviations; for the hook-only model the frozen DOFs
    are placeholders with unit mass and stiffness.
    """
    lin = result.linear
    n = lin.M.shape[0]
    D = result.damping if result.damping is not None else np.zeros((n, n))
    Minv = np.linalg.inv(lin.M)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Minv @ lin.K
    A[n:, n:] = -Minv @ D
    B = np.zeros((2 * n, 3))
    B[n:] = Minv @ lin.B
    return A, B


def _block_modes(
    M: np.ndarray, K: np.ndarray, frozen: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Eigenproblem (55) per decoupled block; returns w2 (n,), Phi (n_m, n), directions.

    ``frozen`` (n_m, bool) are the DOFs left out (:func:`crane_env.model.simulation.frozen_mask`).
    """
    w2, phi, dirs = block_modes_batch(M[None], K[None], frozen)
    return w2[0], phi[0], dirs[0]


def block_modes_batch(
    Ms: np.ndarray, Ks: np.ndarray, frozen: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[list[str]]]:
    """:func:`_block_modes` of B linearisations with the same frozen DOFs at once.

    ``Ms``, ``Ks`` (B, n_m, n_m). Returns w2 (B, n) ascending per point, Phi
    (B, n_m, n) and the directions of every point's modes. Each block's
    eigenproblems are solved in one stacked call (LAPACK per matrix, as for
    one point, so a point's modes do not depend on the batch it is in).
    """
    B, n_m = Ms.shape[0], Ms.shape[1]
    blocks, dirs = _block_index(n_m, np.asarray(frozen, dtype=bool).tobytes())
    w2 = np.empty((B, len(dirs)))
    phi = np.zeros((B, n_m, len(dirs)))
    for idx, cols in blocks:
        ix = np.ix_(idx, idx)
        w2[:, cols], Y = generalized_eigh(Ks[:, ix[0], ix[1]], Ms[:, ix[0], ix[1]])
        phi[:, idx, cols] = Y
    order = np.argsort(w2, axis=1, kind="stable")
    w2 = np.take_along_axis(w2, order, axis=1)
    phi = np.take_along_axis(phi, order[:, None, :], axis=2)
    return w2, phi, [[dirs[i] for i in o] for o in order]


@functools.lru_cache(maxsize=16)
def _block_index(
    n_m: int, frozen: bytes
) -> tuple[tuple[tuple[np.ndarray, slice], ...], tuple[str, ...]]:
    """Per block of :func:`block_dofs` its free DOFs and its columns among the modes;
    the direction of every mode (``frozen`` is the mask's bytes)."""
    mask = np.frombuffer(frozen, dtype=bool)
    blocks, dirs = [], []
    for direction, dofs in block_dofs(n_m):
        idx = np.array([i for i in dofs if not mask[i]], dtype=np.intp)
        blocks.append((idx, slice(len(dirs), len(dirs) + len(idx))))
        dirs += [direction] * len(idx)
    return tuple(blocks), tuple(dirs)


def _finish(
    model: CraneModel,
    x0: np.ndarray,
    lin: LinearModel,
    w2: np.ndarray,
    phi: np.ndarray,
    dirs: list[str],
    damping_ratios=None,
) -> ModalResult:
    if np.any(w2 <= 0):
        raise SimulationError(
            f"linearisation (39) is not positive definite (w^2 = {w2.min():.3g}): "
            "the position of rest is unstable"
        )
    phi = normalise_signs(phi, lin.M)
    frac = group_energies(phi, w2, lin.M, lin.K)
    return _result(model, x0, lin, np.sqrt(w2), phi, dirs, frac, damping_ratios)


def _result(
    model: CraneModel,
    x0: np.ndarray,
    lin: LinearModel,
    omega: np.ndarray,
    phi: np.ndarray,
    dirs: list[str],
    frac: np.ndarray,
    damping_ratios=None,
) -> ModalResult:
    """The :class:`ModalResult` of sign-normalised modes and their energy fractions."""
    hook_only = model.op.payload_mass == 0.0
    kinds = mode_kinds(frac, phi, dirs, hook_only)
    x_tr, l = (float(v) for v in x0[QA][1:])
    D = zs = None
    if damping_ratios is not None:
        zs = np.array(np.broadcast_to(np.asarray(damping_ratios, float), omega.shape))
        D = modal_damping_matrix(lin.M, phi, omega, zs)
    op = {
        "payload_mass": float(model.op.payload_mass),
        "hook_mass": float(model.op.hook_mass),
        "sling_length": float(model.op.sling_length),
        "rope_length": l,
        "trolley_position": x_tr,
    }
    return ModalResult(
        omega=omega,
        shapes=phi,
        directions=tuple(dirs),
        kinds=kinds,
        energy_fractions=frac,
        normalized=normalized_frequency(omega, model.op, l, model.params.g),
        x0=x0,
        linear=lin,
        operating_point=op,
        damping=D,
        damping_ratios=zs,
    )


def modal_analysis(
    model: CraneModel,
    x_tr: float,
    l: float,
    damping_ratios: float | Sequence[float] | None = None,
    check: bool = True,
    q_guess: np.ndarray | None = None,
) -> ModalResult:
    """Natural frequencies and mode shapes at one operating point (eqs. 38, 39, 55, 40).

    Parameters
    ----------
    model
        The crane model; its operating point fixes payload, hook and sling.
    x_tr
        Trolley position [m].
    l
        Rope length [m].
    damping_ratios
        Optional modal damping ratios (scalar or one per mode, in frequency
        order): the result then holds the damping matrix D of eq. (40).
    check
        Validate the operating point (travel, hoist range, load chart) first.
    q_guess
        Warm start (10) of the Newton iteration for the rest position.

    Returns
    -------
    ModalResult
    """
    if check:
        check_operating_point(model.params, model.op.payload_mass, x_tr, l)
    x0 = rest_state(model, x_tr, l, q_guess)
    lin = model.linearise(x0)  # eq. (39)
    w2, phi, dirs = _block_modes(lin.M, lin.K, model.frozen)
    return _finish(model, x0, lin, w2, phi, dirs, damping_ratios)


def modal_analysis_batch(model: CraneModel, x0s: Sequence[np.ndarray]) -> list[ModalResult]:
    """:func:`modal_analysis` at B positions of rest already found (:func:`rest_state`).

    The linearisations (39) one by one, the eigenproblems (55) of all points in one
    stacked call per block (:func:`block_modes_batch`); each result equals
    ``modal_analysis`` at that point bit for bit. For grids, whose rest states are
    found in sequence from their neighbours' (warm starts).
    """
    if not len(x0s):
        return []
    lins = [model.linearise(x0) for x0 in x0s]
    Ms = np.stack([lin.M for lin in lins])
    Ks = np.stack([lin.K for lin in lins])
    w2, phi, dirs = block_modes_batch(Ms, Ks, model.frozen)
    if np.any(w2 <= 0):
        raise SimulationError(
            f"linearisation (39) is not positive definite (w^2 = {w2.min():.3g}): "
            "the position of rest is unstable"
        )
    phi = normalise_signs(phi, Ms)
    frac = group_energies(phi, w2, Ms, Ks)
    return [_result(model, x0, lin, np.sqrt(w2[b]), phi[b], dirs[b], frac[b])
            for b, (x0, lin) in enumerate(zip(x0s, lins, strict=True))]  # fmt: skip


def reference_frequencies(
    params: CraneParameters | None = None,
    payload: float = 600.0,
    hook: float = 150.0,
    sling: float = 2.0,
    rope: float = 20.0,
    trolley: float = 38.5,
) -> ModalResult:
    """Modal analysis of one operating point from plain numbers (convenience)."""
    if params is None:
        from crane_env.datasheet.structure import load_parameters

        params = load_parameters()
    return modal_analysis(CraneModel(params, OperatingPoint(payload, hook, sling)), trolley, rope)


__all__ = [
    "ModalResult", "OperatingRangeError", "modal_analysis", "modal_analysis_batch", "mac",
    "generalized_eigh", "block_modes_batch",
    "modal_damping_matrix", "state_space", "normalized_frequency", "pendulum_length",
    "check_operating_point", "rest_state", "reference_frequencies", "active_dofs", "KINDS",
    "DOF_GROUPS", "RADIAL_DOFS", "SLEWING_DOFS", "HOOK_ONLY_FROZEN", "PENDULUM_KINDS",
    "block_dofs", "dof_groups", "group_energies", "mode_kind", "mode_kinds", "normalise_signs",
]  # fmt: skip
