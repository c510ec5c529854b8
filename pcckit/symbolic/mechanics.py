"""Rod statics of a tendon-driven robot as CasADi functions: the ``disks`` and ``cosserat`` models.

Both treat the backbone as a Cosserat rod (Rucker and Webster, "Statics and dynamics of continuum
robots with general tendon routing and external loading", IEEE T-RO 2011) with state
y = (p, vec R, v, u): p' = R v, R' = R u^, and the strains v (shear/extension, v* = e3) and u
(bending/torsion, u* = 0) from the balance laws, with internal force n = R K_se (v - e3) and
moment m = R K_bt u. The geometry and materials come from the model file's sections and
``[mechanics]`` table; disks are equally spaced along each section, the last at its end.

``disks``: a rod between each pair of neighbouring disks; straight tendon segments run between
the holes of consecutive disks and pull on the disks only. This is the subsegment Cosserat model
of tdcr-modeling (Rao et al., "How to model tendon-driven continuum robots and benchmark modelling
performance", 2021). Unknowns: (v, u) at the start of every subsegment (multiple shooting).
Residuals: the force and moment balance of every disk. At a disk a tendon passes through, its
force's component along the disk normal is dropped (no friction: it slides through the hole); at
the disk it is anchored to, the whole force acts.

``cosserat``: one rod per section with its tendons routed continuously at the pitch radius,
parallel to the backbone (Rucker and Webster 2011, eqs. (13)-(18) with r_i' = 0): the tendons load
the rod along its length, and each ends with a point force and moment at its anchor disk. Unknowns:
(v, u) at the start of every section; residuals: the balance at every section's end. Disks are
point masses at their arc lengths.

Both take the tendon tensions, a tip force and moment (base frame), gravity, the disk masses, the
backbone's own weight and the payload. Every rod is integrated by fixed-step RK4. Each model is one
MX function that returns the residual, its exact Jacobians with respect to the unknowns and the
tensions, and every tendon's path length with its Jacobians. The Jacobians are propagated
explicitly (forward sensitivities through every RK4 step, chained into the balances), from small
SX functions that carry their own exact derivatives (one RK4 step, one disk balance, one section
end), so that no automatic differentiation of the whole graph is needed.

The graphs here are unrolled: every RK4 step of every subsegment is a node of its own. They are
the reference for pcckit.symbolic.statics, which builds the same equations as loops (what the
solvers evaluate and the C is generated from), and the calibration's routing model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from pcckit.geometry.rotations import skew
from pcckit.model.robot import RobotModel

#: RK4 steps per subsegment (the rod between two neighbouring disks) of the disks model
RK4_STEPS = 4
#: the cosserat model's RK4 steps per section: at least this many, and at least one per disk spacing
COSSERAT_MIN_STEPS = 10
METHODS = ("disks", "cosserat")

_E3 = ca.DM([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Statics:
    """One statics model's functions and sizes."""

    method: str
    residual: ca.Function     # (x, tensions, tip_force, tip_moment) -> (r, J = dr/dx, J_tau = dr/dtensions,
                              #   lengths, dl/dx, dl/dtensions), the Jacobians dense
    balance: ca.Function      # (x, tensions, tip_force, tip_moment) -> (r, lengths), cheap: no sensitivities
    frames: ca.Function       # (x, tensions) -> (disk positions 3 x D, disk rotations 3 x 3D), base excluded
    n_unknowns: int
    n_disks: int
    strain_start: np.ndarray  # x of the straight, unloaded rod


def stiffness(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(K_se, K_bt): shear/extension diag(GA, GA, EA) and bending/torsion diag(EI, EI, GJ), J = 2I."""
    mech = model.mechanics
    E, G, A, I = mech.youngs_modulus, mech.shear_modulus, mech.area, mech.second_moment
    return np.diag([G * A, G * A, E * A]), np.diag([E * I, E * I, 2 * G * I])


def end_disks(model: RobotModel) -> np.ndarray:
    """The indices (into the statics' disk frames, base excluded) of the disks that end the sections."""
    return np.cumsum(model.mechanics.disks_per_section) - 1


def tendon_anchor(model: RobotModel) -> list[int]:
    """The section each tendon ends at (0-based), in the model's tendon order."""
    return [i for i, s in enumerate(model.sections) for _ in s.tendon_angles]


def _bare_rod_rate(model: RobotModel):
    """y -> y' of a rod without tendons (SX), the function of y that both RK4 forms integrate."""
    Kse, Kbt = stiffness(model)
    Kse_inv, Kbt_inv = np.linalg.inv(Kse), np.linalg.inv(Kbt)
    f_rod = ca.DM(_rod_weight(model))

    def rod(y):
        R, v, u = ca.reshape(y[3:12], 3, 3), y[12:15], y[15:18]
        n_b = ca.mtimes(Kse, v - _E3)
        dv = ca.mtimes(Kse_inv, -ca.cross(u, n_b) - ca.mtimes(R.T, f_rod))
        du = ca.mtimes(Kbt_inv, -ca.cross(u, ca.mtimes(Kbt, u)) - ca.cross(v, n_b))
        return ca.vertcat(ca.mtimes(R, v), ca.vec(ca.mtimes(R, skew(u))), dv, du)
    return rod


def _bare_rod_step(model: RobotModel) -> ca.Function:
    """One RK4 step of a rod without tendons: (y, h) -> (y_next, dy_next/dy)."""
    rod = _bare_rod_rate(model)
    y, h = ca.SX.sym("y", 18), ca.SX.sym("h")
    k1 = rod(y)
    k2 = rod(y + h / 2 * k1)
    k3 = rod(y + h / 2 * k2)
    k4 = rod(y + h * k3)
    yn = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rod_step", [y, h], [yn, ca.jacobian(yn, y)], ["y", "h"], ["y_next", "dy_dy"])


def _rod_weight(model: RobotModel) -> np.ndarray:
    """The backbone's distributed weight (N/m, base frame)."""
    mech = model.mechanics
    return mech.backbone_density * mech.area * np.asarray(mech.gravity, float)


@lru_cache(maxsize=None)
def _tendon_rod_parts(model: RobotModel, holes: tuple) -> tuple[ca.Function, ca.Function]:
    """The rod equations with tendons at ``holes`` routed continuously along it (Rucker & Webster
    2011, eqs. (13)-(18), straight routing r' = 0), split around their linear system
    M (v', u') = rhs so that the system is solved numerically and differentiated exactly:

    - parts: (y, tau) -> (M, rhs, the pose rate (p', vec R'), its Jacobian w.r.t. y);
    - residual_jac: (y, tau, w) -> (d(M w - rhs)/dy, d(M w - rhs)/dtau), so that at w = (v', u')
      d(v', u')/dy = -M^-1 d(M w - rhs)/dy (the implicit function theorem).
    """
    Kse, Kbt = stiffness(model)
    f_rod = ca.DM(_rod_weight(model))
    y, tau, w = ca.SX.sym("y", 18), ca.SX.sym("tau", len(holes)), ca.SX.sym("w", 6)
    R, v, u = ca.reshape(y[3:12], 3, 3), y[12:15], y[15:18]
    n_b = ca.mtimes(Kse, v - _E3)
    c = -ca.cross(u, ca.mtimes(Kbt, u)) - ca.cross(v, n_b)
    d = -ca.cross(u, n_b) - ca.mtimes(R.T, f_rod)
    A, G, H = ca.SX.zeros(3, 3), ca.SX.zeros(3, 3), ca.SX.zeros(3, 3)
    a, b, B = ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3, 3)
    for k, r in enumerate(holes):
        r = ca.DM(r)
        rh = skew(r)
        pd = ca.cross(u, r) + v
        pdh = skew(pd)
        Ak = -tau[k] / ca.norm_2(pd) ** 3 * ca.mtimes(pdh, pdh)
        Bk = ca.mtimes(rh, Ak)
        ak = ca.mtimes(Ak, ca.cross(u, pd))
        A, B = A + Ak, B + Bk
        G, H = G - ca.mtimes(Ak, rh), H - ca.mtimes(Bk, rh)
        a, b = a + ak, b + ca.mtimes(rh, ak)
    M = ca.vertcat(ca.horzcat(Kse + A, G), ca.horzcat(B, Kbt + H))
    rhs = ca.vertcat(d - a, c - b)
    pose = ca.vertcat(ca.mtimes(R, v), ca.vec(ca.mtimes(R, skew(u))))
    tag = len(holes)
    parts = ca.Function(f"tendon_rod_{tag}", [y, tau], [M, rhs, pose, ca.jacobian(pose, y)])
    g = ca.mtimes(M, w) - rhs
    residual_jac = ca.Function(f"tendon_rod_jac_{tag}", [y, tau, w], [ca.jacobian(g, y), ca.jacobian(g, tau)])
    return parts, residual_jac


@lru_cache(maxsize=None)
def _tendon_rod_rate(model: RobotModel, holes: tuple) -> ca.Function:
    """(y, tau) -> y' of the rod with tendons at ``holes``, its 6 x 6 system solved symbolically
    (values only: no derivatives are taken of it)."""
    parts, _ = _tendon_rod_parts(model, holes)
    y, tau = ca.SX.sym("y", 18), ca.SX.sym("tau", len(holes))
    M, rhs, pose, _ = parts(y, tau)
    return ca.Function(f"tendon_rod_rate_{len(holes)}", [y, tau], [ca.vertcat(pose, ca.solve(M, rhs))])


def _selection(rows: int, cols: int, first_col: int) -> ca.DM:
    """rows x cols, identity in columns first_col .. first_col + rows - 1 (structurally sparse)."""
    return ca.DM(ca.Sparsity.triplet(rows, cols, list(range(rows)), list(range(first_col, first_col + rows))),
                 1.0)


def _pick(indices, n: int) -> ca.DM:
    """len(indices) x n: row k selects entry indices[k]."""
    return ca.DM(ca.Sparsity.triplet(len(indices), n, list(range(len(indices))), list(indices)), 1.0)


def _layout(model: RobotModel):
    counts = list(model.mechanics.disks_per_section)
    seg_len = [s.length / counts[i] for i, s in enumerate(model.sections) for _ in range(counts[i])]
    seg_sec = [i for i in range(model.n_sections) for _ in range(counts[i])]
    return counts, seg_len, seg_sec


def _symbols(model: RobotModel, n_x: int):
    return (ca.MX.sym("x", n_x), ca.MX.sym("tensions", model.n_tendons), ca.MX.sym("tip_force", 3),
            ca.MX.sym("tip_moment", 3))


def _finish(method, x, tau, f_tip, l_tip, outputs, frames, values=None):
    """The model's functions; ``values``: (r, lengths) from a cheaper graph of the same model, for
    the balance alone."""
    r, J, Jt, lengths, dl, dlt = outputs
    r_b, lengths_b = values if values is not None else (r, lengths)
    balance = ca.Function(f"{method}_balance", [x, tau, f_tip, l_tip], [r_b, lengths_b],
                          ["x", "tensions", "tip_force", "tip_moment"], ["r", "lengths"])
    residual = ca.Function(f"{method}_statics", [x, tau, f_tip, l_tip],
                           [r, ca.densify(J), ca.densify(Jt), lengths, ca.densify(dl), ca.densify(dlt)],
                           ["x", "tensions", "tip_force", "tip_moment"],
                           ["r", "J", "J_tau", "lengths", "dl_dx", "dl_dtau"])
    F = frames if isinstance(frames, ca.MX) else ca.horzcat(*frames)  # 12 x D: (p, vec R) of every disk
    P, Rs = F[0:3, :], ca.reshape(F[3:12, :], 3, 3 * F.shape[1])
    frames_fn = ca.Function(f"{method}_frames", [x, tau], [P, Rs], ["x", "tensions"], ["positions", "rotations"])
    n = x.numel()
    return Statics(method, residual, balance, frames_fn, n, F.shape[1], np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], n // 6))


def _with_jacobians(name, inputs, outputs, wrt):
    """SX function inputs -> outputs followed by the Jacobian of every output w.r.t. each of ``wrt``."""
    jacs = [ca.jacobian(o, w) for o in outputs for w in wrt]
    return ca.Function(name, inputs, list(outputs) + jacs)


@lru_cache(maxsize=None)
def disks_statics_unrolled(model: RobotModel) -> Statics:
    """The ``disks`` model (tdcr-modeling's subsegment Cosserat rod), unrolled: the reference for
    pcckit.symbolic.statics.disks_statics."""
    x, tau, f_tip, l_tip = _symbols(model, 6 * sum(model.mechanics.disks_per_section))
    outputs, frames = _disks_graph(model, [ca.DM(h) for h in model.tendon_holes], x, tau, f_tip, l_tip)
    return _finish("disks", x, tau, f_tip, l_tip, outputs, [f[0] for f in frames[1:]])


def routing_holes(model: RobotModel, routing):
    """Each tendon's hole (3-vectors, the model's tendon order) for the routing parameters
    (n + M: every section's pitch radius, then every tendon's angle offset, rad)."""
    n = model.n_sections
    angles = [t for s in model.sections for t in s.tendon_angles]
    sec = [i for i, s in enumerate(model.sections) for _ in s.tendon_angles]
    return [ca.vertcat(routing[sec[j]] * ca.cos(t + routing[n + j]), routing[sec[j]] * ca.sin(t + routing[n + j]), 0)
            for j, t in enumerate(angles)]


@lru_cache(maxsize=None)
def disks_routing_statics(model: RobotModel) -> ca.Function:
    """The ``disks`` model with the tendon routing and the body free (for calibration): (x, tensions,
    routing, body) -> (r, dr/dx, dr/dtensions, dr/drouting, dr/dbody, lengths, dl/dx, dl/drouting,
    dl/dbody, the section-end disk frames (12 x n: p, vec R), their Jacobians w.r.t. x (12n x NX)
    and w.r.t. the body), no tip load; ``routing`` as `routing_holes` takes it, ``body`` every
    section's length (m; its subsegments share it evenly) and the tip mass (kg). At the model's own
    routing and body it is `disks_statics`."""
    n = model.n_sections
    x, tau, f_tip, l_tip = _symbols(model, 6 * sum(model.mechanics.disks_per_section))
    routing, body = ca.MX.sym("routing", n + model.n_tendons), ca.MX.sym("body", n + 1)
    (r, J, Jt, lengths, dl, _), frames = _disks_graph(model, routing_holes(model, routing), x, tau, f_tip, l_tip,
                                                      [body[i] for i in range(n)], body[n])
    ends = np.cumsum(model.mechanics.disks_per_section)
    E = ca.horzcat(*[frames[e][0] for e in ends])
    dE = ca.vertcat(*[frames[e][1] for e in ends])
    zero = ca.DM.zeros(3)
    fn = ca.Function("disks_routing", [x, tau, routing, body, f_tip, l_tip],
                     [r, ca.densify(J), ca.densify(Jt), ca.densify(ca.jacobian(r, routing)),
                      ca.densify(ca.jacobian(r, body)), lengths, ca.densify(dl),
                      ca.densify(ca.jacobian(lengths, routing)), ca.densify(ca.jacobian(lengths, body)), E,
                      ca.densify(dE), ca.densify(ca.jacobian(ca.vec(E), body))])
    xs, ts = ca.MX.sym("x", x.numel()), ca.MX.sym("tensions", tau.numel())
    rs, bs = ca.MX.sym("routing", n + model.n_tendons), ca.MX.sym("body", n + 1)
    return ca.Function("disks_routing_statics", [xs, ts, rs, bs], fn(xs, ts, rs, bs, zero, zero),
                       ["x", "tensions", "routing", "body"],
                       ["r", "J", "J_tau", "J_routing", "J_body", "lengths", "dl_dx", "dl_drouting", "dl_dbody",
                        "ends", "dends_dx", "dends_dbody"])


def _disks_graph(model: RobotModel, holes, x, tau, f_tip, l_tip, section_lengths=None, tip_mass=None):
    """((r, J, J_tau, lengths, dl/dx, dl/dtau), [(frame, dframe/dx) of the base and every disk])
    of the disks model with its tendons' holes at ``holes`` (DM, or symbols), and its sections'
    lengths and tip mass the model's or ``section_lengths`` and ``tip_mass`` (symbols)."""
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    g = np.asarray(mech.gravity, float)
    counts, seg_len, seg_sec = _layout(model)
    last_disk = np.cumsum(counts)  # disk index (1-based) that ends each section
    anchor = tendon_anchor(model)
    D, T = len(seg_len), len(holes)
    NX = 6 * D
    step = _bare_rod_step(model)

    # the rod through every subsegment: frames (p, vec R) and end strains, with their sensitivities to x
    y = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)), x[0:6])
    S = ca.vertcat(ca.MX(12, NX), _selection(6, NX, 0))
    frames = [(y[0:12], ca.MX(12, NX))]
    ends = []
    for i in range(D):
        h = (seg_len[i] if section_lengths is None else section_lengths[seg_sec[i]] / counts[seg_sec[i]]) / RK4_STEPS
        Phi = None
        for _ in range(RK4_STEPS):  # the subsegment's transition matrix, then the sensitivities once
            y, Phi_k = step(y, h)
            Phi = Phi_k if Phi is None else ca.mtimes(Phi_k, Phi)
        S = ca.mtimes(Phi, S)
        frames.append((y[0:12], S[0:12, :]))
        ends.append((y[12:18], S[12:18, :]))
        if i + 1 < D:
            y = ca.vertcat(y[0:12], x[6 * (i + 1):6 * (i + 2)])
            S = ca.vertcat(S[0:12, :], _selection(6, NX, 6 * (i + 1)))

    # SX pieces with their own Jacobians: a tendon segment's pull on a disk, the rod's force jump
    f, fo = ca.SX.sym("frame", 12), ca.SX.sym("frame_other", 12)
    hole, t_k = ca.SX.sym("hole", 3), ca.SX.sym("tau")
    R, Ro = ca.reshape(f[3:12], 3, 3), ca.reshape(fo[3:12], 3, 3)
    d = fo[0:3] + ca.mtimes(Ro, hole) - f[0:3] - ca.mtimes(R, hole)
    pull = {}
    for anchored in (False, True):
        fk = t_k * d / ca.norm_2(d)
        if not anchored:  # it slides through the hole: the component along the disk normal is dropped
            fk = fk - ca.dot(R[:, 2], fk) * R[:, 2]
        w = ca.vertcat(fk, ca.cross(ca.mtimes(R, hole), fk))
        pull[anchored] = _with_jacobians(f"tendon_pull_{int(anchored)}", [f, fo, hole, t_k], [w], [f, fo, t_k])
    chord = _with_jacobians("tendon_chord", [f, fo, hole], [ca.norm_2(d)], [f, fo])
    sc, sn = ca.SX.sym("strain_before", 6), ca.SX.sym("strain_after", 6)
    jump = _with_jacobians("rod_jump", [f, sc, sn], [ca.vertcat(
        ca.mtimes(R, ca.mtimes(Kse, sc[0:3] - sn[0:3])) - mech.disk_mass * g,
        ca.mtimes(R, ca.mtimes(Kbt, sc[3:6] - sn[3:6])))], [f, sc, sn])

    res, J, Jt = [], [], []
    unloaded = ca.DM([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    for i in range(1, D + 1):  # disk i ends subsegment i - 1: the rod's force jump = the loads on it
        sec = seg_sec[i - 1]
        s_next, E_next = (x[6 * i:6 * i + 6], _selection(6, NX, 6 * i)) if i < D else (unloaded, ca.DM(6, NX))
        b, Jf, Jsc, Jsn = jump(frames[i][0], ends[i - 1][0], s_next)
        Jp, Jn, Jtau = ca.MX(6, 12), ca.MX(6, 12), ca.MX(6, T)
        for k in range(T):
            anchored = anchor[k] == sec and i == last_disk[sec]
            for use, j in ((anchor[k] >= seg_sec[i - 1], i - 1),  # the tendon runs along the subsegment before
                           (i < D and anchor[k] >= seg_sec[i], i + 1)):  # ... and along the one after
                if use:
                    wk, Wf, Wo, Wt = pull[anchored](frames[i][0], frames[j][0], holes[k], tau[k])
                    b, Jf = b - wk, Jf - Wf
                    if j < i:
                        Jp = Jp - Wo
                    else:
                        Jn = Jn - Wo
                    Jtau = Jtau - ca.mtimes(Wt, _selection(1, T, k))
        if i == D:
            b = b - ca.vertcat((mech.tip_mass if tip_mass is None else tip_mass) * g + f_tip, l_tip)
        after = frames[i + 1][1] if i < D else ca.MX(12, NX)
        res.append(b)
        J.append(ca.mtimes(Jf, frames[i][1]) + ca.mtimes(Jp, frames[i - 1][1]) + ca.mtimes(Jn, after)
                 + ca.mtimes(Jsc, ends[i - 1][1]) + ca.mtimes(Jsn, E_next))
        Jt.append(Jtau)

    # tendon paths: straight segments between the holes of consecutive disks, up to the anchor
    lengths, dl = ca.MX(T, 1), ca.MX(T, NX)
    for i in range(D):
        for k in range(T):
            if anchor[k] >= seg_sec[i]:
                c, Ja, Jb = chord(frames[i][0], frames[i + 1][0], holes[k])
                e_k = _selection(1, T, k).T
                lengths = lengths + ca.mtimes(e_k, c)
                dl = dl + ca.mtimes(e_k, ca.mtimes(Ja, frames[i][1]) + ca.mtimes(Jb, frames[i + 1][1]))
    return (ca.vertcat(*res), ca.vertcat(*J), ca.vertcat(*Jt), lengths, dl, ca.MX(T, T)), frames


@lru_cache(maxsize=None)
def cosserat_statics_unrolled(model: RobotModel) -> Statics:
    """The ``cosserat`` model: continuous tendon routing (Rucker & Webster 2011), unrolled: the
    reference for pcckit.symbolic.statics.cosserat_statics. Its balance alone
    comes from a second graph without sensitivities, whose 6 x 6 systems are solved symbolically
    (cheaper than a numeric factorisation when nothing else needs it)."""
    x, tau, f_tip, l_tip = _symbols(model, 6 * model.n_sections)
    outputs, frames = _cosserat_graph(model, x, tau, f_tip, l_tip, sensitivities=True)
    values, _ = _cosserat_graph(model, x, tau, f_tip, l_tip, sensitivities=False)
    return _finish("cosserat", x, tau, f_tip, l_tip, outputs, frames, (values[0], values[3]))


@lru_cache(maxsize=None)
def cosserat_disk_pieces(model: RobotModel) -> tuple[ca.Function, ca.Function]:
    """The cosserat model's SX pieces along a section, with their Jacobians w.r.t. y: (an inner
    disk's weight, by which n jumps; |d(tendon path)/ds| of every tendon)."""
    Kse_inv = np.linalg.inv(stiffness(model)[0])
    weight = model.mechanics.disk_mass * np.asarray(model.mechanics.gravity, float)
    ys = ca.SX.sym("y", 18)
    Rs = ca.reshape(ys[3:12], 3, 3)
    jump = _with_jacobians("disk_weight", [ys], [ca.vertcat(
        ys[0:12], ys[12:15] - ca.mtimes(Kse_inv, ca.mtimes(Rs.T, weight)), ys[15:18])], [ys])
    speed = _with_jacobians("tendon_speeds", [ys], [ca.vertcat(*[
        ca.norm_2(ca.cross(ys[15:18], ca.DM(hk)) + ys[12:15]) for hk in model.tendon_holes])], [ys])
    return jump, speed


def _cosserat_graph(model: RobotModel, x, tau, f_tip, l_tip, sensitivities: bool):
    """(r, J, J_tau, lengths, dl/dx, dl/dtau) and the disk frames of the cosserat model as MX; without
    ``sensitivities`` the Jacobians are left out (None)."""
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    weight = mech.disk_mass * np.asarray(mech.gravity, float)
    counts, seg_len, seg_sec = _layout(model)
    holes, anchor = [np.array(h) for h in model.tendon_holes], tendon_anchor(model)
    n, T = model.n_sections, len(holes)
    NX = 6 * n

    jump, speed = cosserat_disk_pieces(model)

    y = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)), x[0:6])
    Sx = ca.vertcat(ca.MX(12, NX), _selection(6, NX, 0))
    St = ca.MX(18, T)
    frames, res, J, Jt = [], [], [], []
    lengths, dl, dlt = ca.MX(T, 1), ca.MX(T, NX), ca.MX(T, T)
    disk = 0
    for j in range(n):
        routed = [k for k in range(T) if anchor[k] >= j]  # tendons along section j
        ending = [k for k in range(T) if anchor[k] == j]
        parts, residual_jac = _tendon_rod_parts(model, tuple(tuple(holes[k]) for k in routed))
        rate_sx = _tendon_rod_rate(model, tuple(tuple(holes[k]) for k in routed))
        pick, mask = _pick(routed, T), ca.DM(np.diag([1.0 if k in routed else 0.0 for k in range(T)]))
        tau_j = ca.mtimes(pick, tau)
        inject = ca.horzcat(ca.DM(len(routed), NX), pick)  # d tau_j / d (x, tau)

        def rate(yy, SS):
            """(y', d y'/d(x, tau) for y's sensitivities SS), solving the 6 x 6 system numerically."""
            if not sensitivities:
                return rate_sx(yy, tau_j), SS
            M, rhs, pose, dpose = parts(yy, tau_j)
            sol = ca.solve(M, ca.horzcat(rhs, ca.DM.eye(6)), "qr")  # one factorisation: (v', u') and M^-1
            vu, M_inv = sol[:, 0], sol[:, 1:]
            Gy, Gt = residual_jac(yy, tau_j, vu)
            dvu = -ca.mtimes(M_inv, ca.mtimes(Gy, SS) + ca.mtimes(Gt, inject))
            return ca.vertcat(pose, vu), ca.vertcat(ca.mtimes(dpose, SS), dvu)

        per_disk = max(1, -(-COSSERAT_MIN_STEPS // counts[j]))
        for d in range(counts[j]):
            h = seg_len[disk] / per_disk
            for _ in range(per_disk):
                S = ca.horzcat(Sx, St) if sensitivities else None
                s0, G0 = speed(y)
                if sensitivities:
                    k1, K1 = rate(y, S)
                    k2, K2 = rate(y + h / 2 * k1, S + h / 2 * K1)
                    k3, K3 = rate(y + h / 2 * k2, S + h / 2 * K2)
                    k4, K4 = rate(y + h * k3, S + h * K3)
                else:
                    k1 = rate(y, None)[0]
                    k2 = rate(y + h / 2 * k1, None)[0]
                    k3 = rate(y + h / 2 * k2, None)[0]
                    k4 = rate(y + h * k3, None)[0]
                y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                s1, G1 = speed(y)  # path lengths by the trapezoidal rule on every step
                lengths = lengths + ca.mtimes(mask, h / 2 * (s0 + s1))
                if sensitivities:
                    S1 = S + h / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
                    dboth = h / 2 * ca.mtimes(mask, ca.mtimes(G0, S) + ca.mtimes(G1, S1))
                    dl, dlt = dl + dboth[:, 0:NX], dlt + dboth[:, NX:]
                    Sx, St = S1[:, 0:NX], S1[:, NX:]
            frames.append(y[0:12])
            disk += 1
            if d + 1 < counts[j] and mech.disk_mass:
                y, Jj = jump(y)
                if sensitivities:
                    Sx, St = ca.mtimes(Jj, Sx), ca.mtimes(Jj, St)
        # the section's end: n(s-) = n(s+) + F, m(s-) = m(s+) + L (tendon point loads, disk weight)
        ye, sn, te = ca.SX.sym("y", 18), ca.SX.sym("strain_after", 6), ca.SX.sym("tau", len(ending))
        ft, lt = ca.SX.sym("ft", 3), ca.SX.sym("lt", 3)
        R, v, u = ca.reshape(ye[3:12], 3, 3), ye[12:15], ye[15:18]
        F, L = ca.DM(weight), ca.SX.zeros(3)
        for q, k in enumerate(ending):
            pd = ca.mtimes(R, ca.cross(u, ca.DM(holes[k])) + v)
            Fk = -te[q] * pd / ca.norm_2(pd)
            F, L = F + Fk, L + ca.cross(ca.mtimes(R, ca.DM(holes[k])), Fk)
        last = j + 1 == n
        if last:
            F, L = F + mech.tip_mass * ca.DM(mech.gravity) + ft, L + lt
        b = ca.vertcat(ca.mtimes(R, ca.mtimes(Kse, v - sn[0:3])) - F, ca.mtimes(R, ca.mtimes(Kbt, u - sn[3:6])) - L)
        end = _with_jacobians(f"section_end_{j}", [ye, sn, te, ft, lt], [b], [ye, sn, te])
        if last:
            s_next, E_next = ca.DM([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), ca.DM(6, NX)
        else:
            s_next, E_next = x[6 * (j + 1):6 * (j + 2)], _selection(6, NX, 6 * (j + 1))
        pick_end = _pick(ending, T)
        r_j, Jy, Js, Jte = end(y, s_next, ca.mtimes(pick_end, tau), f_tip, l_tip)
        res.append(r_j)
        if sensitivities:
            J.append(ca.mtimes(Jy, Sx) + ca.mtimes(Js, E_next))
            Jt.append(ca.mtimes(Jy, St) + ca.mtimes(Jte, pick_end))
        if not last:
            y = ca.vertcat(y[0:12], s_next)
            if sensitivities:
                Sx = ca.vertcat(Sx[0:12, :], E_next)
                St = ca.vertcat(St[0:12, :], ca.MX(6, T))
    if not sensitivities:
        return (ca.vertcat(*res), None, None, lengths, None, None), frames
    return (ca.vertcat(*res), ca.vertcat(*J), ca.vertcat(*Jt), lengths, dl, dlt), frames
