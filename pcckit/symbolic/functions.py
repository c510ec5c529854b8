"""Numeric CasADi functions of one robot model: the single source for the Python solvers and
for code generation.

Configuration inputs named ``u`` are stacked bending vectors u_i = alpha_i (sin b_i, cos b_i);
inputs named ``xi`` or ``zeta`` are the paper's (alpha_i, beta_i) pairs. Every residual function
also returns its exact Jacobian (automatic differentiation).

IK weighting (eq. (10) made dimensionless): the 6-DOF residual is
``r = [(t_ee - t_d) / l ; vec(R_ee - R_d) / sqrt(2)]`` with ``l`` the robot's total length, so
``|r|^2 ~ (position error / l)^2 + (orientation error angle)^2`` for small errors
(``|R - R_d|_F = 2 sqrt(2) sin(angle / 2)``). The paper's baseline uses the unweighted
``vec(T_d - T_ee)`` of eq. (10) as written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from pcckit.geometry import roll_pitch_of_gravity
from pcckit.symbolic import kinematics as kin
from pcckit.model.robot import RobotModel
from pcckit.symbolic.paper_constants import LENGTH_UNIT as PAPER_LENGTH_UNIT
from pcckit.symbolic.store import FunctionStore, stored

ORIENTATION_WEIGHT = 1 / math.sqrt(2)

# Every function merges common subexpressions (values and Jacobians share sin/cos, products).
OPTIONS = {"cse": True}


def _jac(name, inputs, in_names, residual, wrt, out_names=("r", "J")):
    return ca.Function(name, inputs, [residual, ca.jacobian(residual, wrt)], list(in_names), list(out_names), OPTIONS)


def paper_to_bending(xi, n):
    """Stacked u from stacked (alpha, beta) pairs."""
    return ca.vertcat(*[kin.bending_vector(xi[2 * i], xi[2 * i + 1]) for i in range(n)])


@dataclass(frozen=True)
class ModelFunctions:
    """The CasADi functions of one robot model, built on first use, or loaded from ``store``
    (`pcckit.symbolic.store`) when it holds them."""

    model: RobotModel
    store: FunctionStore | None = field(default=None, compare=False, repr=False)

    @property
    def n(self) -> int:
        return self.model.n_sections

    @property
    def lengths(self) -> list[float]:
        return [s.length for s in self.model.sections]

    @property
    def position_scale(self) -> float:
        """Length that divides position errors in the IK residual (total robot length, m)."""
        return self.model.total_length

    def _u(self):
        return ca.SX.sym("u", self.model.n_config)

    def start_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(`ik_start_table`, `ik_start_features`) of the model, kept in the store beside the functions."""
        cached = self.__dict__.get("_start_table")
        if cached is None:
            stored_arrays = self.store.load_arrays("start_table") if self.store is not None else None
            if stored_arrays is not None and set(stored_arrays) == {"table", "features"}:
                cached = stored_arrays["table"], stored_arrays["features"]
            else:
                table = ik_start_table(self.model)
                cached = table, ik_start_features(self.model, table)
                if self.store is not None:
                    self.store.save_arrays("start_table", {"table": table, "features": cached[1]})
            self.__dict__["_start_table"] = cached
        return cached

    @stored
    def tip_pose(self) -> ca.Function:
        """u -> (p[3], R[3x3]) (eq. (9))."""
        u = self._u()
        R, p = kin.tip_pose(u, self.lengths)
        return ca.Function("tip_pose", [u], [p, R], ["u"], ["p", "R"], OPTIONS)

    @stored
    def disk_poses(self) -> ca.Function:
        """u -> (P[3xN] disk positions, R[3x3N] disk rotations side by side)."""
        u = self._u()
        poses = kin.disk_poses(u, self.lengths)
        P = ca.horzcat(*[p for _, p in poses])
        R = ca.horzcat(*[r for r, _ in poses])
        return ca.Function("disk_poses", [u], [P, R], ["u"], ["P", "R"], OPTIONS)

    @stored
    def disk_pose_residual(self) -> ca.Function:
        """(u, P_d[3xN], R_d[3x3N]) -> (r, J = dr/du): the eq. (10)-weighted pose residual of every
        end disk at once (a PCC fit of a measured or simulated shape)."""
        u = self._u()
        Pd = ca.SX.sym("P_d", 3, self.n)
        Rd = ca.SX.sym("R_d", 3, 3 * self.n)
        r = []
        for i, (R, p) in enumerate(kin.disk_poses(u, self.lengths)):
            r += [(p - Pd[:, i]) * (1.0 / self.position_scale), ORIENTATION_WEIGHT * ca.vec(R - Rd[:, 3 * i:3 * i + 3])]
        return _jac("disk_pose_residual", [u, Pd, Rd], ["u", "P_d", "R_d"], ca.vertcat(*r), u)

    @stored
    def imu_gravity(self) -> ca.Function:
        """u -> g[3N]: the model's up direction (`RobotModel.up`; the base z axis when upright) in each
        end-disk frame, eqs. (4)-(6) (FK compares it with the IMUs' readings turned into their disks'
        frames, `imu_disk_gravity`)."""
        u = self._u()
        g = ca.vertcat(*kin.disk_gravity_directions(u, self.lengths, self.model.up))
        return ca.Function("imu_gravity", [u], [g], ["u"], ["g"], OPTIONS)

    @stored
    def imu_roll_pitch(self) -> ca.Function:
        """u -> (roll_1, pitch_1, ..., roll_N, pitch_N) an ideal IMU on each end disk reads, mounted
        as the model says (`RobotModel.imu_mountings`)."""
        u = self._u()
        out = []
        for g in kin.imu_gravity_directions(u, self.lengths, self.model.imu_mountings, self.model.up):
            out += list(roll_pitch_of_gravity(g))
        return ca.Function("imu_roll_pitch", [u], [ca.vertcat(*out)], ["u"], ["rp"], OPTIONS)

    @stored
    def imu_attitude(self) -> ca.Function:
        """u -> (q = roll/pitch of every end disk [2N], dq/du [2N x 2N]): the attitude space of
        eqs. (18)-(19) and its Jacobian."""
        u = self._u()
        q = self.imu_roll_pitch(u)
        return ca.Function("imu_attitude", [u], [q, ca.jacobian(q, u)], ["u"], ["q", "J"], OPTIONS)

    @stored
    def fk_residual(self) -> ca.Function:
        """(u, g_meas[3N]) -> (r = g(u) - g_meas, J = dr/du): stacked eq. (7) for all sections."""
        u = self._u()
        gm = ca.SX.sym("g", 3 * self.n)
        r = ca.vertcat(*kin.disk_gravity_directions(u, self.lengths, self.model.up)) - gm
        return _jac("fk_residual", [u, gm], ["u", "g"], r, u)

    @stored
    def fk_section_paper(self) -> ca.Function:
        """(zeta=(alpha, beta), g_prev[3], g_meas[3]) -> (r, J = dr/dzeta) of eq. (7), one section.

        r = g_meas - R(alpha, beta)^T g_prev, the residual Algorithm 1 steps along.
        """
        z = ca.SX.sym("zeta", 2)
        gp = ca.SX.sym("g_prev", 3)
        gm = ca.SX.sym("g_meas", 3)
        R = kin.section_rotation(kin.bending_vector(z[0], z[1]))
        r = gm - R.T @ gp
        return _jac("fk_section_paper", [z, gp, gm], ["zeta", "g_prev", "g_meas"], r, z)

    @stored
    def ik_pose_residual(self) -> ca.Function:
        """(u, p_d[3], R_d[3x3]) -> (r[12], J[12x2N]): weighted eq. (10) residual.

        Built ``bounded`` (`kinematics.half_angle_terms`), as `ik_pose_normal`: exact to rounding
        for alpha_i <= kinematics.BOUNDED_ALPHA, which the IK's projection onto the bending
        bounds (max_bending <= pi) guarantees."""
        u = self._u()
        pd = ca.SX.sym("p_d", 3)
        Rd = ca.SX.sym("R_d", 3, 3)
        R, p, dR, dp = kin.tip_pose_jacobian(u, self.lengths, self.position_scale, ORIENTATION_WEIGHT, bounded=True)
        r = ca.vertcat((p - pd) * (1.0 / self.position_scale), ORIENTATION_WEIGHT * ca.vec(R - Rd))
        J = ca.horzcat(*[ca.vertcat(dpj, ca.vec(dRj)) for dpj, dRj in zip(dp, dR)])
        return ca.Function("ik_pose_residual", [u, pd, Rd], [r, J], ["u", "p_d", "R_d"], ["r", "J"], OPTIONS)

    @stored
    def ik_pose_normal(self) -> ca.Function:
        """(u, p_d, R_d) -> (r[12], A = J^T J [2Nx2N], g = J^T r [2N]) of `ik_pose_residual`.

        The Gauss-Newton normal equations without forming J: with dp_j and the spatial angular
        velocities w_j of `kinematics.tip_pose_jacobian` (weighted by c = 1/sqrt(2)), and because
        R is orthogonal, <[w_a]x R, [w_b]x R>_F = 2 w_a.w_b and
        <[w]x R, R - R_d>_F = -w . sum_k (R e_k) x (R_d e_k).

        Built ``bounded``: polynomials in u, arithmetic only, exact to rounding within the IK's
        bounds (alpha_i <= kinematics.BOUNDED_ALPHA); pcckit.codegen.lanes evaluates it on
        several targets at once.
        """
        u = self._u()
        pd = ca.SX.sym("p_d", 3)
        Rd = ca.SX.sym("R_d", 3, 3)
        c = ORIENTATION_WEIGHT
        R, p, _, dp, w = kin.tip_pose_jacobian(u, self.lengths, self.position_scale, c, angular=True, bounded=True)
        rp = (p - pd) * (1.0 / self.position_scale)
        r = ca.vertcat(rp, c * ca.vec(R - Rd))
        v = sum(ca.cross(R[:, k], Rd[:, k]) for k in range(3))
        n = len(dp)
        A = ca.SX(n, n)
        g = ca.SX(n, 1)
        for a in range(n):
            g[a] = ca.dot(dp[a], rp) - c * ca.dot(w[a], v)
            for b in range(a + 1):
                A[a, b] = A[b, a] = ca.dot(dp[a], dp[b]) + 2 * ca.dot(w[a], w[b])
        return ca.Function("ik_pose_normal", [u, pd, Rd], [r, A, g], ["u", "p_d", "R_d"], ["r", "A", "g"], OPTIONS)

    @stored
    def ik_pose_accel(self) -> ca.Function:
        """(u, v) -> h = J^T r_vv: the Jacobian of `ik_pose_residual` at u, transposed, times the
        residual's second directional derivative along v (which the target does not change).

        The geodesic acceleration of a Levenberg-Marquardt step v is -(J^T J + lambda I)^-1 h
        (Transtrum and Sethna 2012); the IK adds half of it to the steps of an attempt that crawls
        along a curved valley. Built ``bounded``, as the residual."""
        u = self._u()
        v = ca.SX.sym("v", u.numel())
        r, J = self.ik_pose_residual(u, ca.DM.zeros(3), ca.DM.zeros(3, 3))
        rvv = ca.jtimes(ca.jtimes(r, u, v), u, v)
        return ca.Function("ik_pose_accel", [u, v], [ca.mtimes(J.T, rvv)], ["u", "v"], ["h"], OPTIONS)

    @stored
    def ik_position_residual(self) -> ca.Function:
        """(u, p_d[3]) -> (r[3], J[3x2N]): position-only target residual, scaled as above."""
        u = self._u()
        pd = ca.SX.sym("p_d", 3)
        _, p, _, dp = kin.tip_pose_jacobian(u, self.lengths, self.position_scale)
        J = ca.horzcat(*dp)
        return ca.Function("ik_position_residual", [u, pd], [(p - pd) * (1.0 / self.position_scale), J], ["u", "p_d"],
                           ["r", "J"], OPTIONS)

    @stored
    def ik_cost(self) -> ca.Function:
        """(u, p_d, R_d) -> (cost = |r|^2 / 2, gradient): the weighted eq. (10) cost."""
        u = self._u()
        pd = ca.SX.sym("p_d", 3)
        Rd = ca.SX.sym("R_d", 3, 3)
        r = self.ik_pose_residual(u, pd, Rd)[0]
        c = 0.5 * ca.dot(r, r)
        return ca.Function("ik_cost", [u, pd, Rd], [c, ca.gradient(c, u)], ["u", "p_d", "R_d"], ["cost", "grad"], OPTIONS)

    @stored
    def ik_paper(self) -> ca.Function:
        """(xi, p_d, R_d) -> (e = vec(T_d - T) over its 12 non-constant entries, J = de/dxi).

        Algorithm 2 steps xi -= mu J^T e, i.e. xi += mu (dT/dxi)^T (T_d - T) (eq. (10) unweighted).
        As the paper ran it, the translation rows are in its length unit (decimetres,
        paper_constants.LENGTH_UNIT), in which its step size mu was tuned; p_d is in metres.
        """
        xi = ca.SX.sym("xi", self.model.n_config)
        pd = ca.SX.sym("p_d", 3)
        Rd = ca.SX.sym("R_d", 3, 3)
        R, p = kin.tip_pose(paper_to_bending(xi, self.n), self.lengths)
        T = ca.vertcat(ca.vec(R), p * (1.0 / PAPER_LENGTH_UNIT))
        e = ca.vertcat(ca.vec(Rd), pd * (1.0 / PAPER_LENGTH_UNIT)) - T
        return _jac("ik_paper", [xi, pd, Rd], ["xi", "p_d", "R_d"], e, xi, ("e", "J"))

    @stored
    def tendon_lengths(self) -> ca.Function:
        """u -> (l[M], dl/du[M x 2N]): every tendon's length, section 1's tendons first."""
        u = self._u()
        lengths = kin.tendon_lengths(u, self.model.sections)
        return _jac("tendon_lengths", [u], ["u"], lengths, u, ("l", "J"))

    def jacobian_functions(self) -> dict[str, tuple[ca.Function, int]]:
        """Functions with an exact-Jacobian output: name -> (function, index of the input it differentiates)."""
        return {
            "fk_residual": (self.fk_residual, 0),
            "fk_section_paper": (self.fk_section_paper, 0),
            "ik_pose_residual": (self.ik_pose_residual, 0),
            "ik_position_residual": (self.ik_position_residual, 0),
            "ik_paper": (self.ik_paper, 0),
            "tendon_lengths": (self.tendon_lengths, 0),
            "imu_attitude": (self.imu_attitude, 0),
        }


START_COUNT = 512  # rows of the IK start table
#: the order in which a start's cost sums its features: the position (3), the tip's z axis (3, the
#: last column of R), then its x and y axes. The C runtime sums the first six for every start and
#: completes the sum only for the starts whose first six do not exceed the cost of a complete one.
RANK_ORDER = (0, 1, 2, 9, 10, 11, 3, 4, 5, 6, 7, 8)
#: the features of every start summed first (the rest for the candidates only)
RANK_LEAD = 6


@lru_cache(maxsize=None)
def ik_start_table(model: RobotModel, count: int = START_COUNT) -> np.ndarray:
    """Deterministic IK start configurations (bending vectors) spread over the bending bounds.

    Shared by the Python and the generated C solvers: an attempt that fails restarts from the
    rows whose tip poses (`ik_start_features`) lie nearest the target, nearest first.
    """
    rng = np.random.default_rng(20240917)
    n = model.n_sections
    radii = np.array(model.max_bending)
    alpha = radii * np.sqrt(rng.uniform(0, 1, (count, n)))
    beta = rng.uniform(-math.pi, math.pi, (count, n))
    # libm's sine and cosine, not numpy's: its vectorised ones differ by an ulp between CPUs
    sin, cos = np.vectorize(math.sin), np.vectorize(math.cos)
    return np.stack([alpha * sin(beta), alpha * cos(beta)], axis=-1).reshape(count, 2 * n)


def ik_start_features(model: RobotModel, table: np.ndarray) -> np.ndarray:
    """The start table's tip poses as rows of 12 features, p / L (3) then vec(R) / sqrt(2) (9,
    column-major): the weighted eq. (10) residual at a row is its features minus the target's."""
    table = np.asarray(table, dtype=float)
    p, R = model_functions(model).tip_pose.map(len(table))(table.T)  # (3, K) and (3, 3K), one call
    R = np.asarray(R, float).reshape(3, len(table), 3).transpose(1, 2, 0)  # R[k] transposed: rows of vec(R_k)
    return np.hstack([np.asarray(p, float).T / model.total_length,
                      ORIENTATION_WEIGHT * R.reshape(len(table), 9)])


def restart_rows(model: RobotModel, features: np.ndarray, p_d: np.ndarray, R_d: np.ndarray | None) -> list[int]:
    """The start-table row of every IK restart k = 1, 2, ..., in the C runtime's order.

    Restarts 1, 2 and every odd one take the unused row of lowest cost |r|^2 of the weighted
    eq. (10) residual at its tip pose (position rows alone for a position-only target; ties by
    row; its squares summed in RANK_ORDER); the others the lowest unused row, so that the restarts mix the rows nearest the target
    with rows spread over the table.
    """
    t = list(np.asarray(p_d, dtype=float) / model.total_length)
    if R_d is not None:
        t += list(ORIENTATION_WEIGHT * np.asarray(R_d, dtype=float).ravel(order="F"))
    d = np.zeros(len(features))
    for i in RANK_ORDER[:len(t)]:  # summed in the C runtime's order
        e = features[:, i] - t[i]
        d = d + e * e
    nearest = list(np.argsort(d, kind="stable"))
    used = np.zeros(len(features), bool)
    rows, low, near = [], 0, 0
    for k in range(1, len(features) + 1):
        if k <= 2 or k % 2 == 1:
            while used[nearest[near]]:
                near += 1
            row = int(nearest[near])
        else:
            while used[low]:
                low += 1
            row = low
        used[row] = True
        rows.append(row)
    return rows


_CACHE: dict[RobotModel, ModelFunctions] = {}


def model_functions(model: RobotModel) -> ModelFunctions:
    """The function set of a model, one per model and process, kept in the model's store on disk."""
    if model not in _CACHE:
        _CACHE[model] = ModelFunctions(model, FunctionStore.for_model(model))
    return _CACHE[model]
