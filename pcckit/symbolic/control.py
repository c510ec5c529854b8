"""The velocity-level QP of the OSQP controller, as CasADi expressions of the robot state.

Each control period the controller chooses the tendon motor velocities v [M] (m/s of tendon
length, + pays out) by solving (in the scaled variables v / v_max, so that OSQP sees numbers of
order one)

    min_v  1/2 w_t |J_p(u_c) J_l^+ v - pdot_ref|^2 / l^2          tip velocity (task)
         + 1/2 w_c |J_l^+ v - udot_ref|^2                          configuration rate
         + 1/2 w_s |N v - k_s (s_min,sec - s_ref)|^2               pretension regulation
    s.t.   max(-v_max, v_prev - a_max dt) <= v <= min(v_max, v_prev + a_max dt)

with pdot_ref = pdot_d + K_t (p_d - p_c), udot_ref = udot_d + K_c (u_d - u_c), the tendon
Jacobian J_l = dl/du (constant for PCC routing: tendon lengths are linear in the bending
vectors), its pseudo-inverse J_l^+ (the configuration rate the tendon velocities produce) and
N = I - J_l J_l^+ (the part of v that stretches tendons instead of moving the robot; its range
is each section's common mode): the pretension term drives the stretch of each section's
loosest tendon, s_min,sec, to the pretension's, so bending moments raise the tension of the
others instead of letting one go slack. The estimated stretch s = l(u_c) - L_c compares the kinematic tendon lengths of the FK configuration
with the motors' encoder lengths L_c (eq. (16)). J_p, and so the QP's matrices, change with the
configuration: the QP is generated with OSQP's `parameters='matrices'` (``qp_data``), and as the dense
box-constrained QP (``qp_dense``) that the runtime's exact active-set solver takes.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import casadi as ca
import numpy as np

from pcckit.symbolic import kinematics as kin
from pcckit.symbolic.functions import OPTIONS, model_functions
from pcckit.model.robot import RobotModel

#: order of the entries of the ``params`` input of `qp_data`
QP_PARAMS = ("task_gain", "config_gain", "task_weight", "config_weight", "coupling_weight", "pretension_gain",
             "stretch_ref", "v_max", "a_max", "dt")


def pretension_stretch(plant) -> float:
    """The stretch plus slack of a tendon at the pretension (m), by the [plant] table: what the
    QP regulates each section's loosest tendon to, and what homed encoders read short by."""
    return plant.pretension / plant.tendon_stiffness + plant.tendon_slack


def qp_parameters(model: RobotModel) -> np.ndarray:
    """The ``params`` vector of `qp_data` from the model file's [control] and [plant] tables."""
    c, p = model.control, model.plant
    values = {
        "task_gain": c.qp_task_gain, "config_gain": c.qp_config_gain, "task_weight": c.qp_task_weight,
        "config_weight": c.qp_config_weight, "coupling_weight": c.qp_coupling_weight,
        "pretension_gain": c.qp_pretension_gain,
        "stretch_ref": pretension_stretch(p),
        "v_max": p.motor_max_velocity, "a_max": p.motor_max_acceleration, "dt": p.time_step,
    }
    return np.array([values[k] for k in QP_PARAMS])


def tendon_jacobian(model: RobotModel) -> np.ndarray:
    """dl/du, checked to be independent of the configuration."""
    u = ca.SX.sym("u", model.n_config)
    J = ca.jacobian(kin.tendon_lengths(u, model.sections), u)
    if ca.jacobian(ca.vec(J), u).nnz() != 0:
        raise ValueError("the tendon Jacobian depends on the configuration; the QP assumes it does not")
    return np.asarray(ca.Function("J", [u], [J])(np.zeros(model.n_config)), float)


def exact_pinv(A: np.ndarray) -> np.ndarray:
    """Moore-Penrose pseudo-inverse in exact rational arithmetic, rounded once to double: the same
    bits on every machine (LAPACK's SVD is not), so the generated C is too.

    A full-rank factorisation A = C F from the reduced row echelon form (C: A's pivot columns, F:
    the nonzero rows) gives A^+ = F^T (F F^T)^-1 (C^T C)^-1 C^T.
    """
    m, n = A.shape
    R = [[Fraction(float(x)) for x in row] for row in A]
    pivots, row = [], 0
    for col in range(n):  # reduced row echelon form
        k = next((i for i in range(row, m) if R[i][col] != 0), None)
        if k is None:
            continue
        R[row], R[k] = R[k], R[row]
        piv = R[row][col]
        R[row] = [x / piv for x in R[row]]
        for i in range(m):
            if i != row and R[i][col] != 0:
                f = R[i][col]
                R[i] = [a - f * b for a, b in zip(R[i], R[row])]
        pivots.append(col)
        row += 1
        if row == m:
            break
    r = len(pivots)
    C = [[Fraction(float(A[i, j])) for j in pivots] for i in range(m)]  # m x r
    F = R[:r]                                                           # r x n

    def mul(X, Y):
        return [[sum(a * b for a, b in zip(xr, yc)) for yc in zip(*Y)] for xr in X]

    def inv(X):  # Gauss-Jordan on a nonsingular square matrix
        k = len(X)
        W = [list(xr) + [Fraction(int(i == j)) for j in range(k)] for i, xr in enumerate(X)]
        for c in range(k):
            p = next(i for i in range(c, k) if W[i][c] != 0)
            W[c], W[p] = W[p], W[c]
            W[c] = [x / W[c][c] for x in W[c]]
            for i in range(k):
                if i != c and W[i][c] != 0:
                    f = W[i][c]
                    W[i] = [a - f * b for a, b in zip(W[i], W[c])]
        return [wr[k:] for wr in W]

    Ft, Ct = [list(c) for c in zip(*F)], [list(c) for c in zip(*C)]
    P = mul(mul(Ft, inv(mul(F, Ft))), mul(inv(mul(Ct, C)), Ct))
    return np.array([[float(x) for x in pr] for pr in P]) if r else np.zeros((n, m))


def _split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x as hi + lo, hi representable in float32 (generated float code keeps both parts)."""
    hi = np.asarray(x, np.float32).astype(float)
    return hi, np.asarray(x, float) - hi


@dataclass(frozen=True)
class QPFunctions:
    """qp_data and the sparsity patterns the generated OSQP workspace is built with."""

    qp_data: ca.Function        # (u_c, u_d, du_d, p_d, dp_d, L_c, v_prev, params) -> (P_x, q, A_x, l, u)
    qp_dense: ca.Function       # the same inputs -> (H [n x n, full], q, l, u): the box QP min 1/2 x'Hx + q'x, l <= x <= u
    P: ca.Sparsity              # upper triangle, CSC
    A: ca.Sparsity
    n: int                      # variables: motor velocities / v_max
    m: int                      # constraints


@lru_cache(maxsize=None)
def qp_functions(model: RobotModel) -> QPFunctions:
    fns = model_functions(model)
    nu, M = model.n_config, model.n_tendons
    Jl = tendon_jacobian(model)
    Jl_pinv = exact_pinv(Jl)
    N = np.array([[float(int(i == j) - sum(Fraction(float(a)) * Fraction(float(b)) for a, b in zip(Jl[i], Jl_pinv[:, j])))
                   for j in range(M)] for i in range(M)])  # I - J_l J_l^+, exactly rounded (BLAS sums vary)
    N[np.abs(N) < 1e-14] = 0.0

    uc, ud, dud = ca.SX.sym("u_c", nu), ca.SX.sym("u_d", nu), ca.SX.sym("du_d", nu)
    pd, dpd = ca.SX.sym("p_d", 3), ca.SX.sym("dp_d", 3)
    Lc, vprev = ca.SX.sym("L_c", M), ca.SX.sym("v_prev", M)
    prm = ca.SX.sym("params", len(QP_PARAMS))
    k = {name: prm[i] for i, name in enumerate(QP_PARAMS)}
    # OSQP solves in the scaled variables x = v / v_max, of order one
    x = ca.SX.sym("x", M)
    v = k["v_max"] * x

    r_pos, J_pos = fns.ik_position_residual(uc, pd)  # (p_c - p_d) / l and its Jacobian / l
    l_total = model.total_length
    pdot_ref = dpd - k["task_gain"] * r_pos * l_total
    udot_ref = dud + k["config_gain"] * (ud - uc)
    # s = l(u_c) - L_c, a fraction of a mm against lengths of 0.1 m, as (l(0) - L_c) + J_l u_c (the
    # lengths are linear in u), with l(0) and J_l each a float32 part plus a remainder: l(0)_hi - L_c
    # is exact in floating point (Sterbenz), so float32 keeps the stretch to about 1e-9 m, where
    # l(0) - L_c with l(0) rounded would lose up to 1e-8 m
    l0 = np.asarray(fns.tendon_lengths(np.zeros(nu))[0], float).ravel()
    (l0_hi, l0_lo), (Jl_hi, Jl_lo) = _split(l0), _split(Jl)
    s = ((ca.DM(l0_hi) - Lc) + ca.DM(l0_lo)) + (ca.DM(Jl_hi) @ uc + ca.DM(Jl_lo) @ uc)
    w = ca.DM(Jl_pinv) @ v
    e_task = J_pos @ w - pdot_ref / l_total
    e_cfg = w - udot_ref
    # the loosest tendon of each section sets that section's common mode (the range of N)
    groups, start = [], 0
    for sec in model.sections:
        groups.append(range(start, start + len(sec.tendon_angles_deg)))
        start += len(sec.tendon_angles_deg)
    loosest = ca.vertcat(*[ca.mmin(s[g.start:g.stop]) for g in groups for _ in g])
    e_slack = ca.DM(N) @ v - k["pretension_gain"] * (loosest - k["stretch_ref"])
    cost = 0.5 * (k["task_weight"] * ca.dot(e_task, e_task) + k["config_weight"] * ca.dot(e_cfg, e_cfg)
                  + k["coupling_weight"] * ca.dot(e_slack, e_slack))
    H = ca.hessian(cost, x)[0]
    q = ca.substitute(ca.gradient(cost, x), x, ca.DM.zeros(M))
    P = ca.triu(H)
    A = ca.SX.eye(M)
    step = k["a_max"] * k["dt"]
    lo = ca.fmax(-k["v_max"], vprev - step) / k["v_max"]
    hi = ca.fmin(k["v_max"], vprev + step) / k["v_max"]
    f = ca.Function("qp_data", [uc, ud, dud, pd, dpd, Lc, vprev, prm],
                    [ca.vertcat(*P.nonzeros()), q, ca.vertcat(*A.nonzeros()), lo, hi],
                    ["u_c", "u_d", "du_d", "p_d", "dp_d", "L_c", "v_prev", "params"],
                    ["P_x", "q", "A_x", "l", "u"], OPTIONS)
    # the same H and q assembled from their factors: H = v_max^2 (w_t B'B + w_c J_l^+'J_l^+ + w_s N'N),
    # B = J_p J_l^+ (3 x M), built once per unique entry (H symmetric), far fewer operations than
    # the Hessian of the cost above
    B = J_pos @ ca.DM(Jl_pinv)
    C_cfg, C_slack = Jl_pinv.T @ Jl_pinv, N.T @ N
    vv = k["v_max"] * k["v_max"]
    Hd = ca.SX.zeros(M, M)
    for j in range(M):
        for i in range(j + 1):
            h = vv * (k["task_weight"] * ca.dot(B[:, i], B[:, j]) + k["config_weight"] * float(C_cfg[i, j])
                      + k["coupling_weight"] * float(C_slack[i, j]))
            Hd[i, j] = h
            Hd[j, i] = h
    slack_ref = k["pretension_gain"] * (loosest - k["stretch_ref"])
    qd = -k["v_max"] * (k["task_weight"] * (B.T @ (pdot_ref / l_total)) + k["config_weight"] * (ca.DM(Jl_pinv.T) @ udot_ref)
                        + k["coupling_weight"] * (ca.DM(N.T) @ slack_ref))
    dense = ca.Function("qp_dense", [uc, ud, dud, pd, dpd, Lc, vprev, prm], [ca.densify(Hd), qd, lo, hi],
                        ["u_c", "u_d", "du_d", "p_d", "dp_d", "L_c", "v_prev", "params"], ["H", "q", "l", "u"], OPTIONS)
    return QPFunctions(f, dense, P.sparsity(), A.sparsity(), M, A.size1())
