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
backbone's own weight and the payload. Every rod is integrated by fixed-step RK4. The functions are
MX graphs calling small SX functions (one RK4 step, one disk balance), so their exact Jacobians and
generated C stay compact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .model import RobotModel

#: RK4 steps per subsegment (the rod between two neighbouring disks); both models
RK4_STEPS = 4
METHODS = ("disks", "cosserat")

_E3 = ca.DM([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Statics:
    """One statics model's functions and sizes."""

    method: str
    residual: ca.Function     # (x, tensions, tip_force, tip_moment) -> (r, dr/dx dense)
    frames: ca.Function       # (x, tensions) -> (disk positions 3 x D, disk rotations 3 x 3D), base excluded
    n_unknowns: int
    n_disks: int
    strain_start: np.ndarray  # x of the straight, unloaded rod


def _skew(w):
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def stiffness(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(K_se, K_bt): shear/extension diag(GA, GA, EA) and bending/torsion diag(EI, EI, GJ), J = 2I."""
    mech = model.mechanics
    E, G, A, I = mech.youngs_modulus, mech.shear_modulus, mech.area, mech.second_moment
    return np.diag([G * A, G * A, E * A]), np.diag([E * I, E * I, 2 * G * I])


def tendon_holes(model: RobotModel) -> list[np.ndarray]:
    """Each tendon's hole in its disk frames (m), in the model's tendon order."""
    return [np.array([s.pitch_radius * math.cos(t), s.pitch_radius * math.sin(t), 0.0])
            for s in model.sections for t in s.tendon_angles]


def tendon_anchor(model: RobotModel) -> list[int]:
    """The section each tendon ends at (0-based), in the model's tendon order."""
    return [i for i, s in enumerate(model.sections) for _ in s.tendon_angles]


def _rk4_step(model: RobotModel, holes: tuple) -> ca.Function:
    """One RK4 step of the rod equations, (y, tau, h) -> y, with the tendons at ``holes`` routed
    along it (none: a bare rod)."""
    Kse, Kbt = stiffness(model)
    mech = model.mechanics
    f_rod = ca.DM(mech.backbone_density * mech.area * np.asarray(mech.gravity, float))  # N/m
    tau = ca.SX.sym("tau", len(holes))

    def rod(y):
        R = ca.reshape(y[3:12], 3, 3)
        v, u = y[12:15], y[15:18]
        n_b = ca.mtimes(Kse, v - _E3)
        c = -ca.cross(u, ca.mtimes(Kbt, u)) - ca.cross(v, n_b)
        d = -ca.cross(u, n_b) - ca.mtimes(R.T, f_rod)
        if not holes:
            dv, du = ca.mtimes(np.linalg.inv(Kse), d), ca.mtimes(np.linalg.inv(Kbt), c)
        else:  # Rucker & Webster 2011, eq. (17)-(18), straight routing (r' = 0)
            A, G, H = ca.SX.zeros(3, 3), ca.SX.zeros(3, 3), ca.SX.zeros(3, 3)
            a, b, B = ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3, 3)
            for k, r in enumerate(holes):
                r = ca.DM(r)
                rh = _skew(r)
                pd = ca.cross(u, r) + v
                pdh = _skew(pd)
                Ak = -tau[k] / ca.norm_2(pd) ** 3 * ca.mtimes(pdh, pdh)
                Bk = ca.mtimes(rh, Ak)
                ak = ca.mtimes(Ak, ca.cross(u, pd))
                A, B = A + Ak, B + Bk
                G, H = G - ca.mtimes(Ak, rh), H - ca.mtimes(Bk, rh)
                a, b = a + ak, b + ca.mtimes(rh, ak)
            M = ca.vertcat(ca.horzcat(Kse + A, G), ca.horzcat(B, Kbt + H))
            vu = ca.solve(M, ca.vertcat(d - a, c - b))
            dv, du = vu[0:3], vu[3:6]
        return ca.vertcat(ca.mtimes(R, v), ca.vec(ca.mtimes(R, _skew(u))), dv, du)

    y, h = ca.SX.sym("y", 18), ca.SX.sym("h")
    k1 = rod(y)
    k2 = rod(y + h / 2 * k1)
    k3 = rod(y + h / 2 * k2)
    k4 = rod(y + h * k3)
    return ca.Function("rod_step", [y, tau, h], [y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], ["y", "tau", "h"], ["y_next"])


def _tendon_end(holes) -> ca.Function:
    """(R, v, u, tau) -> (F, L): the point force and moment (base frame) of tendons ending on the rod
    with strains (v, u), pulling back along their continuous path (Rucker & Webster 2011, eq. (10))."""
    R, v, u = ca.SX.sym("R", 3, 3), ca.SX.sym("v", 3), ca.SX.sym("u", 3)
    tau = ca.SX.sym("tau", len(holes))
    F, L = ca.SX.zeros(3), ca.SX.zeros(3)
    for k, r in enumerate(holes):
        pd = ca.mtimes(R, ca.cross(u, ca.DM(r)) + v)
        Fk = -tau[k] * pd / ca.norm_2(pd)
        F, L = F + Fk, L + ca.cross(ca.mtimes(R, ca.DM(r)), Fk)
    return ca.Function("tendon_end", [R, v, u, tau], [F, L])


def _integrate(step: ca.Function, y, tau, length: float):
    h = length / RK4_STEPS
    for _ in range(RK4_STEPS):
        y = step(y, tau, h)
    return y


def _layout(model: RobotModel):
    counts = list(model.mechanics.disks_per_section)
    seg_len = [s.length / counts[i] for i, s in enumerate(model.sections) for _ in range(counts[i])]
    seg_sec = [i for i in range(model.n_sections) for _ in range(counts[i])]
    return counts, seg_len, seg_sec


def _symbols(model: RobotModel, n_x: int):
    return (ca.MX.sym("x", n_x), ca.MX.sym("tensions", model.n_tendons), ca.MX.sym("tip_force", 3),
            ca.MX.sym("tip_moment", 3))


def _start(R, p, strains):
    return ca.vertcat(p, ca.vec(R), strains)


def _finish(method, model, x, tau, f_tip, l_tip, res, frames, n_start):
    r = ca.vertcat(*res)
    residual = ca.Function(f"{method}_residual", [x, tau, f_tip, l_tip], [r, ca.densify(ca.jacobian(r, x))],
                           ["x", "tensions", "tip_force", "tip_moment"], ["r", "J"])
    P = ca.horzcat(*[f[0] for f in frames])
    Rs = ca.horzcat(*[f[1] for f in frames])
    frames_fn = ca.Function(f"{method}_frames", [x, tau], [P, Rs], ["x", "tensions"], ["positions", "rotations"])
    start = np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], n_start)
    return Statics(method, residual, frames_fn, x.numel(), len(frames), start)


@lru_cache(maxsize=None)
def disks_statics(model: RobotModel) -> Statics:
    """The ``disks`` model (tdcr-modeling's subsegment Cosserat rod)."""
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    g = np.asarray(mech.gravity, float)
    counts, seg_len, seg_sec = _layout(model)
    last_disk = np.cumsum(counts)  # disk index (1-based) that ends each section
    holes, anchor = tendon_holes(model), tendon_anchor(model)
    D, T = len(seg_len), len(holes)
    step = _rk4_step(model, ())
    x, tau, f_tip, l_tip = _symbols(model, 6 * D)

    y = _start(ca.DM.eye(3), ca.DM.zeros(3), x[0:6])
    frames, ends = [(ca.DM.zeros(3), ca.DM.eye(3))], []
    for i in range(D):
        ye = _integrate(step, y, ca.DM.zeros(0), seg_len[i])
        frames.append((ye[0:3], ca.reshape(ye[3:12], 3, 3)))
        ends.append(ye)
        if i + 1 < D:
            y = ca.vertcat(ye[0:12], x[6 * (i + 1):6 * (i + 2)])

    balance_fns = {}

    def balance(flags, last):
        """SX: one disk's balance residual for its tendons' (before, after, anchored) flags."""
        key = (flags, last)
        if key not in balance_fns:
            p, R = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3)
            pp, Rp, pn, Rn = ca.SX.sym("pp", 3), ca.SX.sym("Rp", 3, 3), ca.SX.sym("pn", 3), ca.SX.sym("Rn", 3, 3)
            sc, sn = ca.SX.sym("sc", 6), ca.SX.sym("sn", 6)
            t, ft, lt = ca.SX.sym("tau", T), ca.SX.sym("ft", 3), ca.SX.sym("lt", 3)
            force = ca.mtimes(R, ca.mtimes(Kse, sc[0:3] - sn[0:3]))
            moment = ca.mtimes(R, ca.mtimes(Kbt, sc[3:6] - sn[3:6]))
            F, M, z = ca.DM(mech.disk_mass * g), ca.SX.zeros(3), R[:, 2]
            for k, (before, after, anchored) in enumerate(flags):
                hole = p + ca.mtimes(R, holes[k])
                for use, (po, Ro) in ((before, (pp, Rp)), (after, (pn, Rn))):
                    if not use:
                        continue
                    d = po + ca.mtimes(Ro, holes[k]) - hole
                    fk = t[k] * d / ca.norm_2(d)
                    if not anchored:
                        fk = fk - ca.dot(z, fk) * z
                    F = F + fk
                    M = M + ca.cross(ca.mtimes(R, holes[k]), fk)
            if last:
                F = F + mech.tip_mass * g + ft
                M = M + lt
            balance_fns[key] = ca.Function(f"disk_balance_{len(balance_fns)}", [p, R, pp, Rp, pn, Rn, sc, sn, t, ft, lt],
                                           [ca.vertcat(force - F, moment - M)])
        return balance_fns[key]

    res = []
    unloaded = ca.DM([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    for i in range(1, D + 1):  # disk i ends subsegment i - 1
        sec = seg_sec[i - 1]
        flags = tuple((anchor[k] >= seg_sec[i - 1],  # the tendon runs along the subsegment before the disk
                       i < D and anchor[k] >= seg_sec[i],  # ... and along the one after it
                       anchor[k] == sec and i == last_disk[sec]) for k in range(T))
        nxt = frames[i + 1] if i < D else frames[i]
        s_next = x[6 * i:6 * i + 6] if i < D else unloaded
        fn = balance(flags, i == D)
        res.append(fn(frames[i][0], frames[i][1], frames[i - 1][0], frames[i - 1][1], nxt[0], nxt[1],
                      ends[i - 1][12:18], s_next, tau, f_tip, l_tip))
    return _finish("disks", model, x, tau, f_tip, l_tip, res, frames[1:], D)


@lru_cache(maxsize=None)
def cosserat_statics(model: RobotModel) -> Statics:
    """The ``cosserat`` model: continuous tendon routing (Rucker & Webster 2011)."""
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    Kse_inv = np.linalg.inv(Kse)
    weight = ca.DM(mech.disk_mass * np.asarray(mech.gravity, float))
    counts, seg_len, seg_sec = _layout(model)
    holes, anchor = tendon_holes(model), tendon_anchor(model)
    n, T = model.n_sections, len(holes)
    x, tau, f_tip, l_tip = _symbols(model, 6 * n)

    frames, res = [], []
    y = _start(ca.DM.eye(3), ca.DM.zeros(3), x[0:6])
    disk = 0
    for j in range(n):
        routed = [k for k in range(T) if anchor[k] >= j]  # tendons along section j
        ending = [k for k in range(T) if anchor[k] == j]
        step = _rk4_step(model, tuple(tuple(holes[k]) for k in routed))
        tau_j = ca.vertcat(*[tau[k] for k in routed])
        for d in range(counts[j]):
            y = _integrate(step, y, tau_j, seg_len[disk])
            R = ca.reshape(y[3:12], 3, 3)
            frames.append((y[0:3], R))
            disk += 1
            if d + 1 < counts[j] and mech.disk_mass:  # an inner disk's weight: n jumps by it
                y = ca.vertcat(y[0:12], y[12:15] - ca.mtimes(Kse_inv, ca.mtimes(R.T, weight)), y[15:18])
        # the section's end: n(s-) = n(s+) + F, m(s-) = m(s+) + L
        R, v, u = ca.reshape(y[3:12], 3, 3), y[12:15], y[15:18]
        F, L = _tendon_end(tuple(tuple(holes[k]) for k in ending))(R, v, u, ca.vertcat(*[tau[k] for k in ending]))
        F = F + weight
        if j + 1 < n:
            v_n, u_n = x[6 * (j + 1):6 * (j + 1) + 3], x[6 * (j + 1) + 3:6 * (j + 2)]
        else:
            v_n, u_n = _E3, ca.DM.zeros(3)
            F, L = F + mech.tip_mass * ca.DM(mech.gravity) + f_tip, L + l_tip
        res += [ca.mtimes(R, ca.mtimes(Kse, v - v_n)) - F, ca.mtimes(R, ca.mtimes(Kbt, u - u_n)) - L]
        if j + 1 < n:
            y = ca.vertcat(y[0:12], v_n, u_n)
    return _finish("cosserat", model, x, tau, f_tip, l_tip, res, frames, n)


def statics_model(model: RobotModel, method: str) -> Statics:
    """The statics functions of ``method`` (one of METHODS) for ``model``."""
    if method == "disks":
        return disks_statics(model)
    if method == "cosserat":
        return cosserat_statics(model)
    raise ValueError(f"unknown statics method {method!r} (expected one of: {', '.join(METHODS)})")
