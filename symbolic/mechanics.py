"""Rod statics of a tendon-driven robot as CasADi expressions: the ``disks`` model.

A Cosserat rod (Rucker and Webster 2011) runs between each pair of neighbouring disks; straight
tendon segments run between the holes of consecutive disks and pull on the disks only. This is
the subsegment Cosserat model of tdcr-modeling (Rao et al., "How to model tendon-driven continuum
robots and benchmark modelling performance", 2021). The geometry and materials come from the model
file's sections and ``[mechanics]`` table.

Unknowns: the strains (v, u) at the start of every subsegment (6 per subsegment, multiple
shooting); each subsegment is integrated by fixed-step RK4 from the end state of the previous
one. Residuals: the force and moment balance of every disk, with the internal forces
n = R K_se (v - e3), m = R K_bt u on either side, the tendon forces, the disk weights and, at the
last disk, the payload and the external tip force and moment. At a disk a tendon passes through,
its force's component along the disk normal is dropped (no friction: it slides through the
hole); at the disk it is anchored to, the whole force acts. Distributed backbone weight enters
the rod equations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .model import RobotModel

#: RK4 steps per subsegment (between two disks)
RK4_STEPS = 4


@dataclass(frozen=True)
class DisksStatics:
    """The ``disks`` model's functions and sizes."""

    residual: ca.Function     # (x, tensions, tip_force, tip_moment) -> (r, dr/dx)
    frames: ca.Function       # (x) -> (disk positions 3 x D, disk rotations 3 x 3D), base excluded
    n_unknowns: int           # 6 per subsegment
    n_disks: int
    strain_start: np.ndarray  # x of the straight, unloaded rod


def _skew(w):
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def stiffness(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(K_se, K_bt): shear/extension diag(GA, GA, EA) and bending/torsion diag(EI, EI, GJ), J = 2I."""
    mech = model.mechanics
    E, G, A, I = mech.youngs_modulus, mech.shear_modulus, mech.area, mech.second_moment
    return np.diag([G * A, G * A, E * A]), np.diag([E * I, E * I, 2 * G * I])


@lru_cache(maxsize=None)
def disks_statics(model: RobotModel) -> DisksStatics:
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    Kse_inv, Kbt_inv = np.linalg.inv(Kse), np.linalg.inv(Kbt)
    g = ca.DM(list(mech.gravity))
    e3 = ca.DM([0.0, 0.0, 1.0])
    f_rod = mech.backbone_density * mech.area * g  # N/m, distributed weight

    def rod(y):
        R = ca.reshape(y[3:12], 3, 3)
        v, u = y[12:15], y[15:18]
        dv = -ca.mtimes(Kse_inv, ca.cross(u, ca.mtimes(Kse, v - e3)) + ca.mtimes(R.T, f_rod))
        du = -ca.mtimes(Kbt_inv, ca.cross(u, ca.mtimes(Kbt, u)) + ca.cross(v, ca.mtimes(Kse, v - e3)))
        return ca.vertcat(ca.mtimes(R, v), ca.vec(ca.mtimes(R, _skew(u))), dv, du)

    def integrate(y, length):
        h = length / RK4_STEPS
        for _ in range(RK4_STEPS):
            k1 = rod(y)
            k2 = rod(y + h / 2 * k1)
            k3 = rod(y + h / 2 * k2)
            k4 = rod(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    counts = list(mech.disks_per_section)
    seg_len = [s.length / counts[i] for i, s in enumerate(model.sections) for _ in range(counts[i])]
    seg_sec = [i for i in range(model.n_sections) for _ in range(counts[i])]
    last_disk = np.cumsum(counts)  # disk index (1-based) that ends each section
    holes = [np.array([s.pitch_radius * math.cos(t), s.pitch_radius * math.sin(t), 0.0])
             for s in model.sections for t in s.tendon_angles]
    anchor = [i for i, s in enumerate(model.sections) for _ in s.tendon_angles]
    D, T = len(seg_len), len(holes)

    x = ca.SX.sym("x", 6 * D)
    tau = ca.SX.sym("tensions", T)
    f_tip, l_tip = ca.SX.sym("tip_force", 3), ca.SX.sym("tip_moment", 3)
    y = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)), x[0:6])
    frames, ends = [(ca.DM.zeros(3), ca.DM.eye(3))], []
    for i in range(D):
        ye = integrate(y, seg_len[i])
        frames.append((ye[0:3], ca.reshape(ye[3:12], 3, 3)))
        ends.append(ye)
        if i + 1 < D:
            y = ca.vertcat(ye[0:12], x[6 * (i + 1):6 * (i + 2)])
    res = []
    for i in range(1, D + 1):  # disk i ends subsegment i - 1
        p, R = frames[i]
        v_c, u_c = ends[i - 1][12:15], ends[i - 1][15:18]
        v_n, u_n = (x[6 * i:6 * i + 3], x[6 * i + 3:6 * i + 6]) if i < D else (e3, ca.DM.zeros(3))
        force = ca.mtimes(R, ca.mtimes(Kse, v_c - e3)) - ca.mtimes(R, ca.mtimes(Kse, v_n - e3))
        moment = ca.mtimes(R, ca.mtimes(Kbt, u_c)) - ca.mtimes(R, ca.mtimes(Kbt, u_n))
        F, M, z = mech.disk_mass * g, ca.DM.zeros(3), R[:, 2]
        section = seg_sec[i - 1]
        for k in range(T):
            hole = p + ca.mtimes(R, holes[k])
            neighbours = []
            if anchor[k] >= seg_sec[i - 1]:  # the tendon runs along the subsegment before the disk
                pp, Rp = frames[i - 1]
                neighbours.append(pp + ca.mtimes(Rp, holes[k]))
            if i < D and anchor[k] >= seg_sec[i]:  # ... and along the one after it
                pn, Rn = frames[i + 1]
                neighbours.append(pn + ca.mtimes(Rn, holes[k]))
            anchored = anchor[k] == section and i == last_disk[section]
            for other in neighbours:
                d = other - hole
                fk = tau[k] * d / ca.norm_2(d)
                if not anchored:
                    fk = fk - ca.dot(z, fk) * z
                F = F + fk
                M = M + ca.cross(ca.mtimes(R, holes[k]), fk)
        if i == D:
            F = F + mech.tip_mass * g + f_tip
            M = M + l_tip
        res += [force - F, moment - M]
    r = ca.vertcat(*res)
    residual = ca.Function("disks_residual", [x, tau, f_tip, l_tip], [r, ca.jacobian(r, x)],
                           ["x", "tensions", "tip_force", "tip_moment"], ["r", "J"])
    P = ca.horzcat(*[f[0] for f in frames[1:]])
    Rs = ca.horzcat(*[f[1] for f in frames[1:]])
    frames_fn = ca.Function("disks_frames", [x], [P, Rs], ["x"], ["positions", "rotations"])
    return DisksStatics(residual, frames_fn, 6 * D, D, np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], D))
