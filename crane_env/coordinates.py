"""Names and sizes of the model's coordinates and parameter vector (no heavy imports).

Shared by the derivation (:mod:`crane_env.derivation`), the generated kernels
and the numeric driver, so that importing the simulator does not import sympy.
"""

#: Unactuated (mechanical) coordinates q_m, eq. (1) with v(x, t) from eq. (27).
Q_M_NAMES = (
    "nu_z",  # tower joint torsion [rad]
    "nu_y",  # tower joint bending about y (radial plane) [rad]
    "nu_x",  # tower joint bending about x (slewing plane) [rad]
    "beta",  # jib rotation in the radial plane (guying spring) [rad]
    "q_v1",  # jib slewing bending, Ritz coordinate 1 (tip deflection of Psi_1) [m]
    "q_v2",  # jib slewing bending, Ritz coordinate 2 [m]
    "phi_x",  # upper pendulum (rope) angle about x: tangential sway [rad]
    "phi_y",  # upper pendulum angle about y: radial sway [rad]
    "psi_x",  # lower pendulum (sling) angle about x (paper's lower phi_x) [rad]
    "psi_y",  # lower pendulum angle about y (paper's lower phi_y) [rad]
)
#: Actuated coordinates q_a (eq. 37).
Q_A_NAMES = ("gamma", "x_tr", "l")
Q_NAMES = Q_M_NAMES + Q_A_NAMES
N_M = len(Q_M_NAMES)
N_A = len(Q_A_NAMES)
N_Q = N_M + N_A

#: Numeric parameter vector of the kernels, in order. Filled by crane_env.model.pack_parameters.
PARAM_NAMES = (
    "r", "alpha_t", "alpha_j", "h_tl", "h_tu", "s_tl", "s_tu", "l_j",
    "m_tl", "m_tu", "theta_tl1", "theta_tl2", "theta_tl3",
    "theta_tu1", "theta_tu2", "theta_tu3", "theta_j1", "theta_j2", "theta_j3",
    "m_cw", "x_cw", "z_cw", "m_tr", "m_h", "m_pl", "l_dp",
    "c_tx", "c_ty", "c_tz", "c_jy", "kv11", "kv12", "kv22", "g",
    "a11", "a12", "a13", "a14", "a21", "a22", "a23", "a24", "a25",
    "I00", "I01", "I02", "I03", "I11", "I12", "I13", "I22", "I23", "I33",
)  # fmt: skip
N_P = len(PARAM_NAMES)

KINEMATICS = ("paper", "consistent")
#: Points whose positions the ``points`` kernel returns.
POINT_NAMES = ("tower_top", "jib_root", "jib_tip", "trolley", "hook", "payload")
