"""The extended kernel variant: rope stretch, slewing-gear twist, vertical jib bending."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import random_state

from crane_env.modal.analysis import modal_analysis
from crane_env.model.coordinates import EXT_Q_M_NAMES
from crane_env.model.parameters import OperatingPoint
from crane_env.model.simulation import _P_INDEX, BatchModel, CraneModel, ExtraDofs, frozen_mask

OP = OperatingPoint(600.0, 150.0, 2.0)
ALL = ExtraDofs(rope_ea_per_fall=2e6, n_falls=2.0, l_rope0=4.0, c_slew=5e7, ei_jib_vertical=1.2e9)
N_K = 16  # kernel-order coordinates of the extended variant


@pytest.fixture(scope="module")
def base(params):
    return CraneModel(params, OP)


@pytest.fixture(scope="module")
def frozen(params):
    """Extended variant with every extra DOF frozen."""
    return CraneModel(params, OP, extra=ExtraDofs())


@pytest.fixture(scope="module")
def ext(params):
    """Extended variant with all three extensions on."""
    return CraneModel(params, OP, extra=ALL)


def _extend(x: np.ndarray, q_e=(0.0, 0.0, 0.0), qd_e=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([x, q_e, qd_e])


def test_layout_and_frozen_mask(base, frozen, ext):
    assert (base.n_m, base.n_x, frozen.n_m, frozen.n_x) == (10, 26, 13, 32)
    assert ext.state_names[26:] == EXT_Q_M_NAMES + tuple(n + "_dot" for n in EXT_Q_M_NAMES)
    assert list(frozen.frozen) == [False] * 10 + [True] * 3
    assert not ext.frozen.any()
    hook = frozen_mask(13, 0.0, ExtraDofs(c_slew=1e8))
    assert list(np.flatnonzero(hook)) == [8, 9, 10, 12]
    with pytest.raises(ValueError, match="paper"):
        CraneModel(base.params, OP, kinematics="consistent", extra=ALL)
    with pytest.raises(ValueError, match="positive"):
        ExtraDofs(c_slew=-1.0)


def test_frozen_extended_variant_reproduces_base(base, frozen):
    """All extra DOFs frozen: the same accelerations, rest position and trajectory (rounding)."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = random_state(base, rng, moving=True)
        a = rng.normal(size=3) * [0.02, 0.2, 0.2]
        qa = base.accelerations(x, a)
        qe = frozen.accelerations(_extend(x), a)
        np.testing.assert_allclose(qe[:10], qa, rtol=1e-10, atol=1e-12 * np.abs(qa).max())
        assert np.all(qe[10:] == 0.0)
    x0 = base.rest_state(0.3, 25.0, 12.0)
    np.testing.assert_allclose(frozen.rest_state(0.3, 25.0, 12.0), _extend(x0), atol=1e-14)
    table = np.zeros((50, 3))
    table[:20] = [0.02, 0.2, -0.3]
    tb = base.simulate(x0, table, 5.0)
    te = frozen.simulate(_extend(x0), table, 5.0)
    assert tb.status == te.status == "ok"
    np.testing.assert_allclose(te.x[:, :26], tb.x, rtol=0, atol=1e-11)
    assert np.all(te.x[:, 26:] == 0.0)
    # frequencies: the frozen DOFs are left out of the eigenproblem
    np.testing.assert_allclose(modal_analysis(frozen, 25.0, 12.0).omega,
                               modal_analysis(base, 25.0, 12.0).omega, rtol=1e-10)  # fmt: skip


def test_huge_stiffness_converges_to_base(params, base):
    """Rope, gear and vertical jib bending 1e6 times stiffer: the base model's 10 modes."""
    stiff = CraneModel(params, OP, extra=ExtraDofs(rope_ea_per_fall=5e12, c_slew=1e14,
                                                   ei_jib_vertical=1e15))  # fmt: skip
    w_b = modal_analysis(base, 20.0, 10.0).omega
    w_s = modal_analysis(stiff, 20.0, 10.0).omega
    assert w_s[10:].min() > 100 * w_b.max()  # the three new modes are far above
    # the remaining compliance is ~ (w / w_new)^2 of a mode's frequency
    np.testing.assert_allclose(w_s[:10], w_b, rtol=1e-4)


def test_rope_bounce_frequency_rigid_crane(params):
    """Rigid structure: hook and payload bounce at sqrt(k / (m_h + m_pl)), k = n^2 EA/(n l + l0)."""
    ex = ExtraDofs(rope_ea_per_fall=2e6, n_falls=2.0, l_rope0=5.0)
    m = CraneModel(params.scaled(1e4), OP, extra=ex)
    for l in (6.0, 12.0, 24.0):
        r = modal_analysis(m, 20.0, l)
        (w,) = r.omega[np.array(r.kinds) == "rope_bounce"]
        k = 4.0 * 2e6 / (2.0 * l + 5.0)
        assert ex.rope_stiffness(l) == pytest.approx(k, rel=1e-15)
        # residual structural compliance: (w / w_structure)^2 ~ 1e-4
        assert w == pytest.approx(math.sqrt(k / 750.0), rel=2e-4)
    # static stretch under the hook load: m g / k
    x = m.rest_state(0.0, 20.0, 12.0)
    assert x[26] == pytest.approx(750.0 * params.g / ex.rope_stiffness(12.0), rel=1e-3)


def test_slewing_gear_rigid_rotor(params):
    """Rigid structure: the gear mode is a rigid rotor on the torsion spring, w^2 = c_s / J.

    J is the platform's inertia about the slewing axis with the (long) hook pendulum
    condensed out as a free mass (it cannot follow a rotation far above its own
    frequency); the error is of order (w_pendulum / w_gear)^2.
    """
    c_s = 1e9
    hook = OperatingPoint(0.0, 150.0, 2.0)
    m = CraneModel(params.scaled(1e4), hook, extra=ExtraDofs(c_slew=c_s))
    r = modal_analysis(m, 20.0, 25.0)
    M = r.linear.M
    d, P = 11, [6]
    J = M[d, d] - M[d, P] @ np.linalg.solve(M[np.ix_(P, P)], M[P, d])
    w_gear = math.sqrt(c_s / J)
    (w,) = [w for w, k, s in zip(r.omega, r.kinds, r.directions, strict=True)
            if s == "slewing" and k == "tower_torsion" and w < 1e3]  # fmt: skip
    w_p = math.sqrt(params.g / 25.0)
    assert w == pytest.approx(w_gear, rel=2.0 * (w_p / w_gear) ** 2)
    # the gear twist lowers the tower torsion mode of the elastic crane
    soft = CraneModel(params, OP, extra=ExtraDofs(c_slew=3e7))
    w_t = [w for w, k in zip(modal_analysis(CraneModel(params, OP), 20.0, 12.0).omega,
                             modal_analysis(CraneModel(params, OP), 20.0, 12.0).kinds,
                             strict=True) if k == "tower_torsion"]  # fmt: skip
    w_ts = [w for w, k in zip(modal_analysis(soft, 20.0, 12.0).omega,
                              modal_analysis(soft, 20.0, 12.0).kinds, strict=True)
            if k == "tower_torsion"]  # fmt: skip
    assert min(w_ts) < 0.9 * w_t[0]


def test_jib_vertical_bending_cantilever_limit(params):
    """Uniform jib on a rigid crane, trolley at the root: the q_w1 mode is the Rayleigh-Ritz
    estimate with Psi_1 of the Euler-Bernoulli cantilever, w = 1.8751^2 sqrt(EI / (mu L^4)),
    which it bounds from above."""
    u = dataclasses.replace(params, mu0=params.m_j / params.l_j, mu1=0.0)
    ei = u.e_j * u.i_yy_j
    m = CraneModel(u.scaled(1e4), OperatingPoint(0.0, 150.0, 2.0),
                   extra=ExtraDofs(ei_jib_vertical=ei))  # fmt: skip
    r = modal_analysis(m, params.trolley.min_position, 2.0, check=False)
    w = [w for w, k in zip(r.omega, r.kinds, strict=True) if k == "jib_radial" and w < 100.0]
    w_eb = 1.87510407**2 * math.sqrt(ei / (u.mu0 * u.l_j**4))
    assert len(w) == 1
    assert 1.0 < w[0] / w_eb < 1.01  # Rayleigh: above the exact; Psi_1 close to the mode
    # the Rayleigh quotient of the packed parameters: kw11 / int mu Psi_1^2 dx
    rq = math.sqrt(m.p[-1] / m.p[_P_INDEX["I22"]])
    assert w[0] == pytest.approx(rq, rel=1e-3)  # trolley and hook at 3 m barely take part


def _ext_T(m, q, qd):
    return m._energies(q, qd, m.p)[0]


def _mass_from_energy(m, q):
    E = np.eye(N_K)
    t1 = np.array([_ext_T(m, q, E[i]) for i in range(N_K)])
    M = np.empty((N_K, N_K))
    for i in range(N_K):
        for j in range(N_K):
            M[i, j] = _ext_T(m, q, E[i] + E[j]) - t1[i] - t1[j] if i != j else 2 * t1[i]
    return M


def _ext_state(m, rng):
    x = random_state(m, rng, moving=True)
    x[26:29] += rng.normal(size=3) * [0.01, 2e-3, 0.05]
    x[29:32] = rng.normal(size=3) * [0.03, 6e-3, 0.15]
    return x


def test_extended_lagrange_equations_from_energies(ext):
    """Generated terms of the extended variant against Lagrange's equations (36) from T and U
    (central differences, step 1e-6: ~1e-7 relative), and K = d(dU/dq_m)/dq."""
    rng = np.random.default_rng(4)
    x = _ext_state(ext, rng)
    q, qd = ext.kernel_q(x)
    M = _mass_from_energy(ext, q)
    Mf, kf = ext.full_terms(x)
    np.testing.assert_allclose(Mf, M, rtol=1e-8, atol=1e-8 * np.abs(M).max())
    h = 1e-6
    k_l = np.zeros(N_K)
    dU = np.empty(N_K)
    for j in range(N_K):
        e = np.zeros(N_K)
        e[j] = h
        k_l += (_mass_from_energy(ext, q + e) @ qd - _mass_from_energy(ext, q - e) @ qd) / (
            2 * h) * qd[j]  # fmt: skip
        k_l[j] -= (_ext_T(ext, q + e, qd) - _ext_T(ext, q - e, qd)) / (2 * h)
        dU[j] = (ext._energies(q + e, qd, ext.p)[1] - ext._energies(q - e, qd, ext.p)[1]) / (2 * h)
    np.testing.assert_allclose(kf, k_l + dU, rtol=0, atol=1e-6 * np.abs(kf).max())
    # static stiffness: K = df/dq
    xs = x.copy()
    xs[ext.qdm_index] = 0.0
    xs[23:26] = 0.0
    f, K = ext.static_terms(xs)
    qs = ext.kernel_q(xs)[0]
    for j in range(N_K):
        e = np.zeros(N_K)
        e[j] = h
        fp = np.empty(13)
        fm = np.empty(13)
        Kd = np.empty((13, N_K))
        ext._static(qs + e, ext.p, fp, Kd)
        ext._static(qs - e, ext.p, fm, Kd)
        np.testing.assert_allclose(K[:, j], (fp - fm) / (2 * h), rtol=1e-6,
                                   atol=1e-6 * np.abs(K).max())  # fmt: skip


def test_energy_conserved_with_all_extensions(ext):
    """Drives at rest, no damping, 20 s, every mode excited with 50 J (step from
    stable_step): mechanical energy drift below 1e-4 of the excitation."""
    dt = 0.1 / math.ceil(0.1 / ext.stable_step(25.0, 12.0))
    m = CraneModel(ext.params, OP, extra=ALL, dt=dt)
    x0 = m.rest_state(0.0, 25.0, 12.0)
    lin = m.linearise(x0)
    import scipy.linalg

    w2, V = scipy.linalg.eigh(lin.K, lin.M)
    rng = np.random.default_rng(5)
    x = x0.copy()
    for i in range(len(w2)):
        amp, ph = math.sqrt(2 * 50.0 / w2[i]), rng.uniform(0, 2 * np.pi)
        x[m.qm_index] += V[:, i] * amp * math.cos(ph)
        x[m.qdm_index] += V[:, i] * amp * math.sqrt(w2[i]) * math.sin(ph)
    tr = m.simulate(x, np.zeros((200, 3)), 20.0)
    assert tr.status == "ok"
    E = np.array([sum(m.energy(xx)) for xx in tr.x[::25]])
    e_exc = sum(m.energy(x)) - sum(m.energy(x0))
    assert np.max(np.abs(E - E[0])) < 1e-4 * e_exc
    assert np.ptp(tr.column("rope_stretch")) > 1e-3  # the new DOFs move
    assert np.ptp(tr.column("delta_s")) > 1e-5
    assert np.ptp(tr.column("q_w1")) > 1e-3


def test_points_follow_the_extra_coordinates(base, ext):
    """Rope stretch lowers hook and payload; the gear twist turns every point about the axis."""
    x = ext.rest_state(0.0, 25.0, 12.0)
    p0 = ext.points(x)
    xs = x.copy()
    xs[26] += 0.05
    ps = ext.points(xs)
    np.testing.assert_allclose(ps["hook"] - p0["hook"], [0, 0, -0.05], atol=1e-12)
    np.testing.assert_allclose(ps["trolley"], p0["trolley"], atol=1e-12)
    xd = x.copy()
    xd[27] = 0.01
    pd = ext.points(xd)
    c, s = math.cos(0.01), math.sin(0.01)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    for name in p0:
        np.testing.assert_allclose(pd[name], Rz @ p0[name], atol=1e-12)
    xw = x.copy()
    xw[28] += 0.1  # Psi_1(l_j) = 1: the tip rises by ~0.1 m along the jib's z axis
    assert ext.points(xw)["jib_tip"][2] - p0["jib_tip"][2] == pytest.approx(0.1, rel=0.02)
    # the renderer draws the extended state
    from crane_env.envs.render import CraneRenderer

    img = CraneRenderer(ext, width=160, height=120).render(ext, xw)
    assert img.shape == (120, 160, 3)


def test_batch_with_extended_models(params, ext):
    other = CraneModel(params, OperatingPoint(300.0, 150.0, 2.0), extra=ExtraDofs(c_slew=4e7))
    models = [ext, other]
    b = BatchModel(models)
    X = np.ascontiguousarray(np.stack([m.rest_state(0.0, 20.0, 10.0) for m in models]))
    X1 = X.copy()
    A = np.array([[0.02, 0.1, 0.0], [-0.02, 0.0, 0.2]])
    b.step(X1, A, 1.0)
    for i, m in enumerate(models):
        xi, info = m.step(X[i], A[i], 1.0)
        assert info["status"] == "ok"
        np.testing.assert_array_equal(X1[i], xi)
    with pytest.raises(ValueError, match="variant"):
        BatchModel([ext, CraneModel(params, OP)])


@pytest.mark.parametrize("effects", [{"rope_elasticity": {"ea_per_fall": 2e6}},
                                     {"slewing_compliance": {"c_slew": 5e7, "d_slew": 1e5}},
                                     {"jib_radial_bending": {"ei_y_factor": 0.7}}])  # fmt: skip
def test_env_with_extensions(effects):
    from crane_env.envs.crane import CraneTransportEnv

    env = CraneTransportEnv(effects=effects, modal_grid=(2, 2))
    obs, _ = env.reset(seed=0)
    m = env.episode.model
    assert m.n_x == 32 and set(m.effects) == set(effects)
    assert np.isfinite(obs).all()
    for _ in range(5):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(r)
    assert env.episode.x.shape == (32,)


def test_env_with_damping_extensions():
    """pendulum_damping in the env: eq. (40) damping of the pendulum modes, the swing decays."""
    from crane_env.envs.crane import CraneSwayDampingEnv
    from crane_env.modal.damping import apply_damping

    def pendulum_energy(effects):
        env = CraneSwayDampingEnv(effects=effects, modal_grid=(2, 2))
        env.reset(seed=3)
        ep = env.episode
        e0 = ep.energy.energies(ep.x)[0]
        for _ in range(300):  # 30 s, drives held
            _, _, _, _, info = env.step(np.zeros(3, np.float32))
        return env, e0, info["pendulum_energy_j"]

    env, e0, e_ref = pendulum_energy(None)
    damped, e0d, e_d = pendulum_energy({"pendulum_damping": {"zeta_p": 0.05},
                                        "structural_damping": {"zeta_s": 0.02}})  # fmt: skip
    assert e0d == pytest.approx(e0, rel=1e-12)  # same episode
    m = damped.episode.model
    D = m.D.copy()
    x_tr, l = damped.episode.x[11], damped.episode.x[12]  # drives held: as at the reset
    apply_damping(m, float(x_tr), float(l), {"structural": 0.02, "pendulum": 0.05})
    np.testing.assert_allclose(m.D, D, rtol=1e-12, atol=1e-12)
    # zeta 0.05 at omega ~0.5-1 rad/s over 30 s: energy falls to exp(-2 zeta omega t) ~ 0.05-0.2
    assert e_d < 0.4 * e_ref


def test_sway_of_extended_modes_is_their_payload_displacement():
    """With extra DOFs (rope elasticity, slewing compliance) the env's sway of a displaced
    mode is still the payload's horizontal displacement relative to the trolley (linear in
    the 1e-4 modal amplitude: 1e-3 relative), the extra modes included."""
    import crane_env.modal as modal
    from crane_env.datasheet.structure import load_parameters
    from crane_env.model.extensions import build_model

    effects = {"rope_elasticity": {"ea_per_fall": 2e6}, "slewing_compliance": {"c_slew": 5e7}}
    m = build_model(load_parameters(), OperatingPoint(600.0, 150.0, 2.0), effects)
    me = modal.ModalEnergy(model=m, n_trolley=4, n_rope=4)
    res = modal.modal_analysis(m, me.xs[1], me.ls[2])
    assert res.n_modes == 12 and "rope_bounce" in res.kinds

    def swing(x):
        P = m.points(x)
        return (P["payload"] - P["trolley"])[:2]

    for k, kind in enumerate(res.kinds):
        x = res.x0.copy()
        x[m.qm_index] += 1e-4 * res.shapes[:, k]
        d = np.linalg.norm(swing(x) - swing(res.x0))
        assert me.sway(x) == pytest.approx(d, rel=1e-3, abs=1e-12), kind
