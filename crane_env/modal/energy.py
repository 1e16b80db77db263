"""Modal energies about the quasi-static equilibrium, for reward shaping.

:class:`ModalEnergy` tabulates the modal basis of :func:`~crane_env.modal.analysis.modal_analysis`
on a grid over trolley position and rope length and interpolates it in compiled
kernels; :func:`sway_jacobian` maps mode shapes to the payload's horizontal swing.
"""

from __future__ import annotations

import itertools
import time

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from crane_env.modal.analysis import (
    PENDULUM_KINDS,
    ModalResult,
    active_dofs,
    mac,
    modal_analysis,
    modal_analysis_batch,
    rest_state,
)
from crane_env.model import generated_kernels as _gk
from crane_env.model.coordinates import N_M, N_Q, N_X, QA
from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel

#: Documented accuracy of :class:`ModalEnergy` with the default grid (24 x 32):
#: maximum relative error of the total, pendulum and structural energies at
#: off-grid points, measured by :meth:`ModalEnergy.interpolation_error`
#: (about 1.5e-3 on the reference crane).
INTERPOLATION_TOLERANCE = 5e-3
#: State indices of the trolley position x_tr [m] and the rope length l [m].
_X_TR = QA.start + 1
_ROPE = QA.start + 2


@numba.njit(cache=True)
def grid_cell(nodes: np.ndarray, v: float) -> tuple[int, float]:
    """Cell of ``v`` on the increasing grid ``nodes`` (>= 2) for linear interpolation.

    Returns ``(i, t)``: the cell's first node ``i`` in ``[0, n - 2]`` and the
    fraction ``t`` in [0, 1] of the way from ``nodes[i]`` to ``nodes[i + 1]``;
    values outside the grid are clamped to its edge cell (compiled, callable
    from Python and from other numba kernels).
    """
    n = nodes.size
    i = np.searchsorted(nodes, v) - 1
    if i < 0:
        i = 0
    if i > n - 2:
        i = n - 2
    t = (v - nodes[i]) / (nodes[i + 1] - nodes[i])
    if t < 0.0:
        t = 0.0
    if t > 1.0:
        t = 1.0
    return i, t


def sway_jacobian(model: CraneModel, x0: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """(2, n_m) derivative of the payload's horizontal position relative to the trolley.

    Central differences of the compiled points kernel in the modal
    coordinates about the state ``x0`` [m per m or rad], in the slewing
    frame (a rotation about the vertical: horizontal norms, all the sway
    uses, are those of the Newtonian frame). The points are smooth
    trigonometric functions: truncation O(h^2) ~ 1e-12, round-off ~ 1e-9
    relative.
    """
    q0, _ = model.kernel_q(x0)
    kern = np.argmax(model.q_index[None, :] == model.qm_index[:, None], axis=1)  # q_m in q
    names = _gk.POINT_NAMES
    J = np.empty((2, len(kern)))
    _sway_jacobian_kernel(
        model.variant_index, q0, model.p, kern, names.index("payload"), names.index("trolley"),
        h, np.empty((3, len(names))), J,
    )  # fmt: skip
    return J


@numba.njit(cache=True)
def _sway_jacobian_kernel(variant, q0, p, kern, i_pl, i_tr, h, X, J):
    """Central differences of :func:`sway_jacobian` in one compiled loop, into ``J``."""
    q = q0.copy()
    for a in range(kern.size):
        k = kern[a]
        q[k] = q0[k] + h
        _gk.points(variant, q, p, X)
        d0 = X[0, i_pl] - X[0, i_tr]
        d1 = X[1, i_pl] - X[1, i_tr]
        q[k] = q0[k] - h
        _gk.points(variant, q, p, X)
        J[0, a] = (d0 - (X[0, i_pl] - X[0, i_tr])) / (2 * h)
        J[1, a] = (d1 - (X[1, i_pl] - X[1, i_tr])) / (2 * h)
        q[k] = q0[k]


@numba.njit(cache=True)
def _energies_kernel(x, xs, ls, Q0, PP, W2, out):
    """Mode energies 0.5 (eta_dot^2 + w^2 eta^2) by bilinear interpolation of the basis."""
    i, s = grid_cell(xs, x[_X_TR])
    j, t = grid_cell(ls, x[_ROPE])
    c00 = (1 - s) * (1 - t)
    c10 = s * (1 - t)
    c01 = (1 - s) * t
    c11 = s * t
    n_m, n_q = PP.shape[2], PP.shape[3]
    ne = n_q - N_M  # extra DOFs of the extended variant, state [base (26), q_e, q_e_dot]
    dq = np.empty(n_q)
    qd = np.empty(n_q)
    for a in range(n_q):
        q0 = c00 * Q0[i, j, a] + c10 * Q0[i + 1, j, a] + c01 * Q0[i, j + 1, a]
        q0 += c11 * Q0[i + 1, j + 1, a]
        if a < N_M:
            dq[a] = x[a] - q0
            qd[a] = x[N_Q + a]
        else:
            dq[a] = x[N_X - N_M + a] - q0
            qd[a] = x[N_X - N_M + ne + a]
    for m in range(n_m):
        eta = 0.0
        etad = 0.0
        for a in range(n_q):
            p = c00 * PP[i, j, m, a] + c10 * PP[i + 1, j, m, a] + c01 * PP[i, j + 1, m, a]
            p += c11 * PP[i + 1, j + 1, m, a]
            eta += p * dq[a]
            etad += p * qd[a]
        w2 = c00 * W2[i, j, m] + c10 * W2[i + 1, j, m] + c01 * W2[i, j + 1, m]
        w2 += c11 * W2[i + 1, j + 1, m]
        out[m] = 0.5 * (etad * etad + w2 * eta * eta)


@numba.njit(cache=True)
def _energies_batch_kernel(X, xs, ls, Q0, PP, W2, PEND, SW, out_modes, out_groups):
    """Mode energies, then the groups [pendulum J, structural J, payload sway m] per row."""
    for k in range(X.shape[0]):
        _energies_kernel(X[k], xs, ls, Q0, PP, W2, out_modes[k])
        i, s = grid_cell(xs, X[k, _X_TR])
        j, t = grid_cell(ls, X[k, _ROPE])
        ii = i + (1 if s > 0.5 else 0)
        jj = j + (1 if t > 0.5 else 0)
        ep = 0.0
        es = 0.0
        s2 = 0.0
        for m in range(out_modes.shape[1]):
            if PEND[ii, jj, m]:
                ep += out_modes[k, m]
            else:
                es += out_modes[k, m]
            c = (1 - s) * (1 - t) * SW[i, j, m] + s * (1 - t) * SW[i + 1, j, m]
            c += (1 - s) * t * SW[i, j + 1, m] + s * t * SW[i + 1, j + 1, m]
            s2 += c * out_modes[k, m]
        out_groups[k, 0] = ep
        out_groups[k, 1] = es
        out_groups[k, 2] = np.sqrt(max(s2, 0.0))


class ModalEnergy:
    """Energy per mode about the quasi-static equilibrium, for reward shaping.

    For a state ``x`` (26) at trolley position x_tr and rope length l
    (``x[QA][1:]``), the deviation from the position of rest (38) at that (x_tr, l)
    is projected on the mass-normalised modes (55):
    ``eta = Phi^T M (q_m - q_0)``, ``eta_dot = Phi^T M q_dot_m``, and mode k
    holds ``0.5 (eta_dot_k^2 + w_k^2 eta_k^2)`` [J]. Drive velocities are not
    part of the modal energy.

    The basis (q_0, ``Phi^T M``, w^2) is computed on a grid over the trolley
    travel and the hoist range (rope nodes geometric, denser at short ropes
    where the pendulum changes fastest), MAC-tracked and sign-aligned across
    the grid, and interpolated bilinearly in a compiled kernel; outside the
    grid the values are clamped to its edge. See :meth:`interpolation_error`
    for its accuracy.

    Parameters
    ----------
    params
        Crane parameters.
    operating_point
        Payload, hook and sling (fixed per episode).
    n_trolley, n_rope
        Grid nodes.
    model
        Optional model to use (else built from ``params`` and ``operating_point``).
    trolley_range, rope_range
        Grid ranges [m] (default: the whole trolley travel and hoist range). An env
        episode that only visits part of the range gets a finer basis for the same cost.
    """

    def __init__(
        self,
        params: CraneParameters | None = None,
        operating_point: OperatingPoint | None = None,
        n_trolley: int = 24,
        n_rope: int = 32,
        model: CraneModel | None = None,
        trolley_range: tuple[float, float] | None = None,
        rope_range: tuple[float, float] | None = None,
    ) -> None:
        if model is None:
            model = CraneModel(params, operating_point)
        self.model = model
        self.params = model.params
        self.op = model.op
        p = self.params
        xr = (
            (p.trolley.min_position, p.trolley.max_position)
            if trolley_range is None
            else trolley_range
        )
        lr = (p.hoist.min_position, p.hoist.max_position) if rope_range is None else rope_range
        if not (xr[0] < xr[1] and lr[0] < lr[1]):
            raise ValueError(f"ModalEnergy needs increasing ranges, got {xr} and {lr}")
        self.xs = np.linspace(xr[0], xr[1], n_trolley)
        self.ls = np.geomspace(lr[0], lr[1], n_rope)
        n = len(active_dofs(model))
        self.n_modes = n
        n_m = model.n_m
        qm = model.qm_index
        Q0 = np.zeros((n_trolley, n_rope, n_m))
        PP = np.zeros((n_trolley, n_rope, n, n_m))
        W2 = np.zeros((n_trolley, n_rope, n))
        PEND = np.zeros((n_trolley, n_rope, n), dtype=np.bool_)
        SW = np.zeros((n_trolley, n_rope, n))  # [m^2/J] squared payload swing per mode energy
        ref_phi = ref_M = None
        row_start = None
        q_guess = None
        self.directions: tuple[str, ...] = ()
        grid = list(itertools.product(range(n_trolley), range(n_rope)))
        x0s = []  # positions of rest (38), each warm-started from its neighbour's
        for i, j in grid:
            if j == 0:
                q_guess = None if row_start is None else row_start
            x0s.append(rest_state(model, self.xs[i], self.ls[j], q_guess))
            q_guess = x0s[-1][qm]
            if j == 0:
                row_start = q_guess
        for (i, j), r in zip(grid, modal_analysis_batch(model, x0s), strict=True):
            if j == 0:
                ref_phi = None if i == 0 else self._phi_first_col
                ref_M = None if i == 0 else self._M_first_col
            phi, w2, kinds = r.shapes, r.omega**2, r.kinds
            if ref_phi is None:
                perm = np.arange(n)
                self.directions = r.directions
            else:
                C = mac(ref_phi, phi, 0.5 * (ref_M + r.linear.M))
                C[np.array(self.directions)[:, None] != np.array(r.directions)[None, :]] = -1.0
                _, perm = linear_sum_assignment(-C)
            phi = phi[:, perm]
            if ref_phi is not None:  # align signs with the neighbour
                s = np.sign(np.einsum("im,ij,jm->m", ref_phi, r.linear.M, phi))
                s[s == 0] = 1.0
                phi = phi * s
            Q0[i, j] = r.x0[qm]
            PP[i, j] = (r.linear.M @ phi).T
            W2[i, j] = w2[perm]
            PEND[i, j] = [kinds[k] in PENDULUM_KINDS for k in perm]
            # payload sway per mode energy: mode k at energy E swings the payload
            # (relative to the trolley, horizontally) by |J_s phi_k| sqrt(2 E) / w_k [m];
            # every mode counts by what it swings (continuous where mode kinds veer)
            d = sway_jacobian(model, r.x0) @ phi  # (2, n) [m per unit modal coordinate]
            SW[i, j] = 2.0 * (d**2).sum(axis=0) / W2[i, j]
            PP[i, j][:, model.frozen] = 0.0
            ref_phi, ref_M = phi, r.linear.M
            if j == 0:
                self._phi_first_col, self._M_first_col = phi, r.linear.M
        self.Q0, self.PP, self.W2, self.PEND, self.SW = Q0, PP, W2, PEND, SW
        self._out = np.empty(n)
        self._lowest: dict[tuple[int, int], tuple[int, ...]] = {}  # lowest_pendulum_modes
        self._X1 = np.empty((1, model.n_x))
        self._g1 = np.empty((1, 3))
        self._m1 = np.empty((1, n))

    def mode_energies(self, x: np.ndarray) -> np.ndarray:
        """Energy [J] in each tracked mode (order of :attr:`directions`) at state ``x`` (26)."""
        out = np.empty(self.n_modes)
        _energies_kernel(
            np.asarray(x, dtype=np.float64), self.xs, self.ls, self.Q0, self.PP, self.W2, out
        )
        return out

    def energies(self, x: np.ndarray) -> tuple[float, float]:
        """(pendulum, structural) modal energy [J] at state ``x`` (26)."""
        g = self.groups(x)
        return g[0], g[1]

    def groups(self, x: np.ndarray) -> tuple[float, float, float]:
        """(pendulum energy [J], structural energy [J], payload sway amplitude [m]) at ``x``.

        The sway amplitude is the root sum of squares over the modes of the
        horizontal payload swing, relative to the trolley, that each mode's
        energy stands for: ``s_k = |J_s phi_k| sqrt(2 E_k) / w_k`` with ``J_s``
        the Jacobian of the payload's horizontal position relative to the
        trolley at rest. For a simple pendulum of length L carrying m this is
        ``sqrt(2 E L / (m g))``; a double-pendulum mode, which mostly swings the
        hook, counts with the small payload swing it causes, and structural
        modes with the (small) rope angle they carry, so that the measure stays
        continuous where pendulum and structural modes veer.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.model.n_x,):
            raise ValueError(f"x must be a state of shape ({self.model.n_x},), got {x.shape}")
        self._X1[0] = x
        _energies_batch_kernel(
            self._X1, self.xs, self.ls, self.Q0, self.PP, self.W2, self.PEND, self.SW,
            self._m1, self._g1,
        )  # fmt: skip
        g = self._g1[0]
        return float(g[0]), float(g[1]), float(g[2])

    def sway(self, x: np.ndarray) -> float:
        """Payload sway amplitude [m] at state ``x`` (see :meth:`groups`)."""
        return self.groups(x)[2]

    def energies_batch(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched variant for N cranes sharing this operating point.

        Returns ``(mode energies (N, n_modes) [J], groups (N, 3))``; the groups
        are pendulum energy [J], structural energy [J] and payload sway
        amplitude [m] (see :meth:`groups`).
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        n_x = self.model.n_x
        if X.ndim != 2 or X.shape[1] != n_x:
            raise ValueError(f"X must have shape (N, {n_x}), got {X.shape}")
        modes = np.empty((X.shape[0], self.n_modes))
        groups = np.empty((X.shape[0], 3))
        _energies_batch_kernel(
            X, self.xs, self.ls, self.Q0, self.PP, self.W2, self.PEND, self.SW, modes, groups
        )
        return modes, groups

    def mode_sways(self, x: np.ndarray) -> np.ndarray:
        """Payload sway [m] each mode's energy at ``x`` stands for (order of
        :attr:`directions`): ``s_k = sqrt(SW_k E_k)``, SW interpolated as in
        :meth:`groups`, whose sway is their root sum of squares."""
        E = np.maximum(self.mode_energies(x), 0.0)
        return np.sqrt(self._bilinear(self.SW, float(x[_X_TR]), float(x[_ROPE])) * E)

    def lowest_pendulum_modes(self, x_tr: float, l: float) -> list[int]:
        """Indices (order of :attr:`directions`) of the lowest pendulum mode in each
        direction that has one, at the grid node nearest to (x_tr [m], l [m])."""
        i, s = grid_cell(self.xs, x_tr)
        j, t = grid_cell(self.ls, l)
        ii, jj = i + (1 if s > 0.5 else 0), j + (1 if t > 0.5 else 0)
        cached = self._lowest.get((ii, jj))  # per node: the per-step path asks again and again
        if cached is not None:
            return list(cached)
        out = []
        for d in dict.fromkeys(self.directions):
            ks = [k for k, dk in enumerate(self.directions) if dk == d and self.PEND[ii, jj, k]]
            if ks:
                out.append(min(ks, key=lambda k: self.W2[ii, jj, k]))
        self._lowest[ii, jj] = tuple(out)
        return out

    def rest(self, x_tr: float, l: float) -> np.ndarray:
        """Interpolated position of rest q_0 (n_m) at (x_tr, l)."""
        return self._bilinear(self.Q0, x_tr, l)

    def _bilinear(self, A: np.ndarray, x_tr: float, l: float) -> np.ndarray:
        """Grid array ``A`` (n_trolley, n_rope, ...) interpolated bilinearly at (x_tr, l)
        [m], clamped to the grid (as the compiled kernels)."""
        i, s = grid_cell(self.xs, x_tr)
        j, t = grid_cell(self.ls, l)
        return (
            (1 - s) * (1 - t) * A[i, j]
            + s * (1 - t) * A[i + 1, j]
            + (1 - s) * t * A[i, j + 1]
            + s * t * A[i + 1, j + 1]
        )

    def exact_mode_energies(self, x: np.ndarray) -> tuple[np.ndarray, ModalResult]:
        """Mode energies [J] from an exact modal analysis at the (x_tr, l) of ``x`` (slow)."""
        r = modal_analysis(self.model, float(x[_X_TR]), float(x[_ROPE]), check=False)
        P = r.linear.M @ r.shapes
        qm, qdm = self.model.qm_index, self.model.qdm_index
        eta = P.T @ (x[qm] - r.x0[qm])
        etad = P.T @ x[qdm]
        return 0.5 * (etad**2 + r.omega**2 * eta**2), r

    def interpolation_error(
        self, n_points: int = 40, amplitude: float = 1.0, seed: int = 0
    ) -> dict:
        """Interpolated against exact modal energies at random off-grid states.

        Each test state has every exact mode excited with random phase and the
        same energy ``amplitude`` [J] about the exact rest position. Modes are
        matched by MAC. Returns the maximum relative errors of the total, the
        pendulum and the structural energy, of single mode energies
        (relative to the total energy) and of the payload sway (:meth:`groups`,
        against the exact modes' swings), plus the microseconds per call of
        :meth:`energies`.
        """
        rng = np.random.default_rng(seed)
        err_tot = err_pend = err_struct = err_mode = err_rest = err_sway = 0.0
        for _ in range(n_points):
            x_tr = rng.uniform(self.xs[0], self.xs[-1])  # within the grid's range
            l = np.exp(rng.uniform(np.log(self.ls[0]), np.log(self.ls[-1])))
            r = modal_analysis(self.model, x_tr, l, check=False)
            x = r.x0.copy()
            ph = rng.uniform(0, 2 * np.pi, r.n_modes)
            amp = np.sqrt(2 * amplitude) / r.omega
            x[self.model.qm_index] += r.shapes @ (amp * np.cos(ph))
            x[self.model.qdm_index] = r.shapes @ (amp * r.omega * np.sin(ph))
            exact = np.full(r.n_modes, amplitude)
            approx = self.mode_energies(x)
            pend, struct, sway = self.groups(x)
            swing = np.linalg.norm(sway_jacobian(self.model, r.x0) @ r.shapes, axis=0) * amp
            ex_sway = float(np.sqrt((swing**2).sum()))
            err_sway = max(err_sway, abs(sway - ex_sway) / ex_sway)
            ex_p = amplitude * sum(k in PENDULUM_KINDS for k in r.kinds)
            ex_s = amplitude * r.n_modes - ex_p
            tot = exact.sum()
            err_tot = max(err_tot, abs(approx.sum() - tot) / tot)
            err_pend = max(err_pend, abs(pend - ex_p) / ex_p)
            err_struct = max(err_struct, abs(struct - ex_s) / ex_s)
            # match interpolated tracks to exact modes at the nearest node
            i = int(np.argmin(np.abs(self.xs - x_tr)))
            j = int(np.argmin(np.abs(self.ls - l)))
            Pn = self.PP[i, j]  # (n, 10) = Phi^T M at the node
            C = (Pn @ r.shapes) ** 2
            _, perm = linear_sum_assignment(-C)
            err_mode = max(err_mode, float(np.max(np.abs(approx - exact[perm])) / tot))
            q_err = np.abs(self.rest(x_tr, l) - r.x0[self.model.qm_index])
            err_rest = max(err_rest, float(np.max(q_err)))
        x = self.model.rest_state(0.0, 20.0, 15.0)
        self.energies(x)
        n_call = 20000
        t = time.perf_counter()
        for _ in range(n_call):
            self.energies(x)
        us = (time.perf_counter() - t) / n_call * 1e6
        return {
            "points": n_points,
            "total_rel": err_tot,
            "pendulum_rel": err_pend,
            "structural_rel": err_struct,
            "mode_rel_to_total": err_mode,
            "rest_abs": err_rest,
            "sway_rel": err_sway,
            "us_per_call": us,
        }



@numba.njit(cache=True)
def _groups_rows_kernel(X, rows, dims, XS, LS, Q0, PP, W2, PEND, SW, modes, out):
    """:func:`_energies_batch_kernel` of each row ``rows[j]`` on that row's own basis.

    ``dims[k]`` = (trolley nodes, rope nodes, modes, modal coordinates) of row
    ``k``'s basis, stored at the start of the padded tables; each row runs the
    single-basis kernel on a one-row view, so its groups are those
    :meth:`ModalEnergy.groups` computes.
    """
    for j in range(rows.size):
        k = rows[j]
        nt, nr, nm, nq = dims[k, 0], dims[k, 1], dims[k, 2], dims[k, 3]
        _energies_batch_kernel(
            X[k : k + 1], XS[k, :nt], LS[k, :nr], Q0[k, :nt, :nr, :nq],
            PP[k, :nt, :nr, :nm, :nq], W2[k, :nt, :nr, :nm], PEND[k, :nt, :nr, :nm],
            SW[k, :nt, :nr, :nm], modes[:1, :nm], out[k : k + 1],
        )  # fmt: skip


class EnergyRows:
    """The modal-energy bases of N cranes (one :class:`ModalEnergy` each) in stacked arrays.

    Each crane of a vector env has its own basis (its own parameters and
    operating point); :meth:`groups` evaluates the rows' groups in one
    compiled call instead of one call per crane, with the same arithmetic as
    :meth:`ModalEnergy.groups` (bit for bit equal). The tables are padded to
    the largest basis set so far and grow when a larger one arrives.

    Parameters
    ----------
    n
        Number of rows.
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.dims = np.zeros((self.n, 4), dtype=np.int64)  # nodes x, nodes l, modes, coords
        self._cap = (0, 0, 0, 0)
        self._alloc((0, 0, 0, 0))
        #: (N, 3) groups of the last :meth:`groups` call: pendulum [J], structural [J],
        #: payload sway [m] (rows not evaluated keep older values)
        self.out = np.zeros((self.n, 3))

    def _alloc(self, cap: tuple[int, int, int, int]) -> None:
        nt, nr, nm, nq = cap
        n = self.n
        new = {
            "XS": np.zeros((n, nt)), "LS": np.zeros((n, nr)), "Q0": np.zeros((n, nt, nr, nq)),
            "PP": np.zeros((n, nt, nr, nm, nq)), "W2": np.zeros((n, nt, nr, nm)),
            "PEND": np.zeros((n, nt, nr, nm), dtype=np.bool_), "SW": np.zeros((n, nt, nr, nm)),
        }  # fmt: skip
        for name, arr in new.items():  # keep the rows already set
            old = getattr(self, name, None)
            if old is not None and old.size:
                arr[tuple(slice(0, d) for d in old.shape)] = old
            setattr(self, name, arr)
        self._modes = np.zeros((1, nm))
        self._cap = cap

    def set_row(self, i: int, energy: ModalEnergy) -> None:
        """Row ``i`` takes the basis of ``energy`` (a copy of its tables)."""
        nt, nr, nm, nq = dims = (len(energy.xs), len(energy.ls), energy.n_modes, energy.Q0.shape[2])
        cap = tuple(max(a, b) for a, b in zip(self._cap, dims, strict=True))
        if cap != self._cap:
            self._alloc(cap)
        self.dims[i] = dims
        self.XS[i, :nt] = energy.xs
        self.LS[i, :nr] = energy.ls
        self.Q0[i, :nt, :nr, :nq] = energy.Q0
        self.PP[i, :nt, :nr, :nm, :nq] = energy.PP
        self.W2[i, :nt, :nr, :nm] = energy.W2
        self.PEND[i, :nt, :nr, :nm] = energy.PEND
        self.SW[i, :nt, :nr, :nm] = energy.SW

    def groups(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Groups of the states ``X[rows]`` (``X`` (N, n_x)) into :attr:`out` ``[rows]``.

        Returns :attr:`out` (N, 3): pendulum energy [J], structural energy [J] and
        payload sway amplitude [m] per row (see :meth:`ModalEnergy.groups`).
        """
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        if rows.size and self.dims[rows, 0].min() == 0:
            raise ValueError("groups() of a row without a basis: call set_row first")
        _groups_rows_kernel(
            np.ascontiguousarray(X, dtype=np.float64), rows, self.dims, self.XS, self.LS,
            self.Q0, self.PP, self.W2, self.PEND, self.SW, self._modes, self.out,
        )  # fmt: skip
        return self.out


__all__ = ["ModalEnergy", "EnergyRows", "sway_jacobian", "grid_cell", "INTERPOLATION_TOLERANCE"]
