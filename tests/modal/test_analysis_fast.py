"""The modal analysis' fast paths give bit-for-bit the results of the plain formulas.

:func:`modal_analysis` is called some 1e5 times per diagnosis, so the model's
construction (parameter vector packed once per parameter set), the Newton
iteration for the rest position and the post-processing (block eigenproblems,
energy split, kinds) avoid repeated work. Each is compared here with a direct
transcription of its defining formula, with ``np.array_equal``: same operations on
the same operands, so the results must not differ in the last bit either.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crane_env.modal import analysis as modal
from crane_env.model.coordinates import N_M, N_Q, N_X
from crane_env.model.extensions import build_model
from crane_env.model.packing import (
    ExtraDofs,
    drive_limits,
    freeze_system,
    frozen_mask,
    pack_parameters,
)
from crane_env.model.parameters import OperatingPoint
from crane_env.model.simulation import CraneModel, SimulationError

OPS = (OperatingPoint(600.0, 150.0, 2.0), OperatingPoint(0.0, 150.0, 2.0),
       OperatingPoint(1500.0, 180.0, 3.5), OperatingPoint(100.0, 150.0, 1.0))  # fmt: skip
EFFECTS = (None, {"rope_elasticity": {}}, {"slewing_compliance": {}},
           {"jib_radial_bending": {}}, {"structural_damping": {"zeta_s": 0.02}},
           {"rope_elasticity": {}, "slewing_compliance": {}, "jib_radial_bending": {}})  # fmt: skip
POSITIONS = ((38.5, 20.0), (5.0, 8.0), (22.3, 27.5))


def newton_rest(model: CraneModel, x_tr: float, l: float, tol: float = 1e-12) -> np.ndarray:
    """Eq. (38) by Newton's method, written with the model's public pieces."""
    x = model.state(0.0, x_tr, l)
    m_cols = np.r_[:N_M, N_Q : N_Q + model.n_m - N_M]  # q_m among the kernel's coordinates
    for _ in range(50):
        f, K = model.static_terms(x)
        Kmm = K[:, m_cols]
        freeze_system(model.frozen, Kmm, rhs=f)
        dq = np.linalg.solve(Kmm, -f)
        x[model.qm_index] += dq
        if np.max(np.abs(dq)) < tol:
            return x
    raise SimulationError("no convergence")


def block_modes(M, K, frozen):
    """Eigenproblem (55) per block, concatenated and sorted (stable) by frequency."""
    w2s, phis, dirs = [], [], []
    for direction, dofs in modal.block_dofs(M.shape[0]):
        idx = [i for i in dofs if not frozen[i]]
        w2, Y = modal.generalized_eigh(K[np.ix_(idx, idx)], M[np.ix_(idx, idx)])
        phi = np.zeros((M.shape[0], len(idx)))
        phi[idx] = Y
        w2s.append(w2)
        phis.append(phi)
        dirs += [direction] * len(idx)
    w2, phi = np.concatenate(w2s), np.concatenate(phis, axis=1)
    order = np.argsort(w2, kind="stable")
    return w2[order], phi[:, order], [dirs[i] for i in order]


def energy_fractions(phi, K):
    """0.5 phi_G^T K_GG phi_G per group, clipped at 0 and normalised per mode."""
    groups = modal.dof_groups(phi.shape[0])
    out = np.empty((phi.shape[1], len(groups)))
    for g, idx in enumerate(groups.values()):
        p = phi[list(idx), :]
        out[:, g] = 0.5 * np.einsum("im,ij,jm->m", p, K[np.ix_(idx, idx)], p)
    out = np.clip(out, 0.0, None)
    return out / out.sum(axis=1, keepdims=True)


def kind(frac, phi, direction, hook_only):
    """The group with the largest share; pendulum in or anti-phase."""
    group = tuple(modal.dof_groups(phi.shape[0]))[int(np.argmax(frac))]
    if group != "pendulum":
        return "rope_bounce" if group == "rope" else group
    if hook_only:
        return "pendulum"
    up, lo = {"radial": (7, 9), "slewing": (6, 8)}[direction]
    return "pendulum" if phi[up] * phi[lo] >= 0.0 else "double_pendulum"


@pytest.mark.parametrize("effects", EFFECTS, ids=lambda e: "+".join(e or {"base": 0}))
def test_modal_analysis_equals_the_formulas(params, effects):
    for op in OPS:
        for x_tr, l in POSITIONS:
            model = build_model(params, op, effects)
            res = modal.modal_analysis(model, x_tr, l, damping_ratios=0.01, check=False)
            x0 = newton_rest(model, x_tr, l)
            assert np.array_equal(res.x0, x0)
            lin = model.linearise(x0)
            for f in ("M", "K", "K_a", "B"):
                assert np.array_equal(getattr(res.linear, f), getattr(lin, f))
            w2, phi, dirs = block_modes(lin.M, lin.K, model.frozen)
            phi = modal.normalise_signs(phi, lin.M)
            assert np.array_equal(res.omega, np.sqrt(w2))
            assert np.array_equal(res.shapes, phi)
            assert res.directions == tuple(dirs)
            frac = energy_fractions(phi, lin.K)
            assert np.array_equal(res.energy_fractions, frac)
            assert np.array_equal(modal.group_energies(phi, w2, lin.M, lin.K), frac)
            hook_only = op.payload_mass == 0.0
            kinds = tuple(kind(frac[i], phi[:, i], dirs[i], hook_only) for i in range(len(w2)))
            assert res.kinds == kinds
            assert kinds == tuple(modal.mode_kind(frac[i], phi[:, i], dirs[i], hook_only)
                                  for i in range(len(w2)))  # fmt: skip
            D = modal.modal_damping_matrix(lin.M, phi, np.sqrt(w2), 0.01)
            assert np.array_equal(res.damping, D)


@pytest.mark.parametrize("effects", EFFECTS[:3], ids=lambda e: "+".join(e or {"base": 0}))
def test_batch_of_points_equals_one_point_at_a_time(params, effects):
    """modal_analysis_batch (stacked eigenproblems) against modal_analysis per point,
    over operating points with and without payload (hook-only models freeze DOFs)."""
    for op in OPS:
        model = build_model(params, op, effects)
        x0s = [modal.rest_state(model, x_tr, l) for x_tr, l in POSITIONS]
        for (x_tr, l), got in zip(POSITIONS, modal.modal_analysis_batch(model, x0s), strict=True):
            ref = modal.modal_analysis(model, x_tr, l, check=False)
            for f in ("omega", "shapes", "energy_fractions", "x0", "normalized"):
                assert np.array_equal(getattr(got, f), getattr(ref, f)), f
            assert (got.directions, got.kinds) == (ref.directions, ref.kinds)
    assert modal.modal_analysis_batch(model, []) == []


def test_rest_state_warm_start_and_frozen_dofs(params):
    """q_guess and the hook-only model's frozen DOFs: the plain Newton iteration's answer."""
    model = CraneModel(params, OperatingPoint(0.0, 150.0, 2.0))
    x_ref = newton_rest(model, 30.0, 15.0)
    guess = x_ref[model.qm_index] + 1e-3
    x = model.rest_state(0.0, 30.0, 15.0, tol=1e-12, q_guess=guess)
    assert np.all(x[model.qm_index][model.frozen] == 0.0)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-12)
    f, _ = model.static_terms(x)
    assert np.max(np.abs(f[~model.frozen])) < 1e-6 * np.max(np.abs(model.static_terms(
        model.state(0.0, 30.0, 15.0))[0]))  # fmt: skip


def test_model_construction_packs_like_pack_parameters(params):
    """Parameter vector, limits and index arrays per model; no state shared between models."""
    other = dataclasses.replace(params, c_tz=params.c_tz * 1.1)
    extra = ExtraDofs(rope_ea_per_fall=1e8, c_slew=2e9)
    for pr in (params, other, params):
        for op in OPS:
            for ex in (None, extra):
                m = CraneModel(pr, op, extra=ex)
                assert np.array_equal(m.p, pack_parameters(pr, op, ex))
                assert np.array_equal(m.lim, drive_limits(pr))
                assert np.array_equal(m.frozen, frozen_mask(m.n_m, op.payload_mass, ex))
                ne = m.n_m - N_M
                assert np.array_equal(m.qm_index, np.r_[:N_M, N_X : N_X + ne])
                assert np.array_equal(m.q_index, np.r_[:N_Q, N_X : N_X + ne])
                assert np.array_equal(m.qdm_index, np.r_[N_Q : N_Q + N_M, N_X + ne : N_X + 2 * ne])
    a, b = CraneModel(params, OPS[0]), CraneModel(params, OPS[0])
    a.p[0] += 1.0
    a.qm_index[0] = 5
    a.lim[0, 0] = -1.0
    assert np.array_equal(b.p, pack_parameters(params, OPS[0]))
    assert b.qm_index[0] == 0 and b.lim[0, 0] == drive_limits(params)[0, 0]
    assert np.array_equal(CraneModel(params, OPS[0]).p, pack_parameters(params, OPS[0]))
