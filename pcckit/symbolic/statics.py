"""The rod statics of pcckit.symbolic.mechanics written as loops, for compact generated C.

`pcckit.symbolic.mechanics` builds each statics model as one unrolled graph: every RK4 step of
every subsegment, with its sensitivities, is a node of its own, and every partial sensitivity
matrix has a sparsity of its own. The generated C of that graph grows with the disk count (a
hku-triple model: 2.9 MB). Here the same equations are built from a few functions called in
loops (CasADi's ``map`` and ``mapaccum``, generated as C ``for`` loops):

- one subsegment (its RK4 steps and its transition matrix) and one link of the chain of frames;
- one disk's balance, its tendons' pulls a map over (tendon, side);
- one segment's tendon chords;
- per section of the cosserat model: one RK4 step with its sensitivities, a loop over its disks.

The disks model's sensitivities are carried dense within each of CHUNKS chunks of subsegments,
as wide as the unknowns the chunk reaches (the unrolled graph skips every column not yet
reached). The balance alone and the frames come from value-only bodies. The values and the
Jacobians are the unrolled graph's, up to the order of a few sums: tests/test_statics_loops.py
checks them against each other on random inputs.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from functools import lru_cache

from pcckit.geometry.rotations import skew
from pcckit.model.robot import RobotModel
from pcckit.symbolic.mechanics import (_E3, COSSERAT_MIN_STEPS, METHODS, RK4_STEPS, Statics, _bare_rod_rate, _finish,
                                       _layout, _rod_weight, _symbols, _tendon_rod_rate, _with_jacobians, cosserat_disk_pieces,
                                       stiffness, tendon_anchor)

_UNLOADED = ca.DM([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def _block_sum(n_blocks: int, cols: int) -> ca.DM:
    """(n_blocks * cols) x cols: M @ this adds M's n_blocks column blocks."""
    rows = list(range(n_blocks * cols))
    return ca.DM(ca.Sparsity.triplet(n_blocks * cols, cols, rows, [r % cols for r in rows]), 1.0)


def _last(accumulated, steps: int):
    """The final values of a mapaccum's accumulators over ``steps`` steps (it returns every step's,
    side by side)."""
    return [a[:, a.shape[1] - a.shape[1] // steps:] for a in accumulated]


def _placed(block: int, NX: int, T: int):
    """6 x (NX + T), dense: the identity in column block ``block`` (the sensitivity of the unknowns'
    strains there)."""
    return ca.horzcat(ca.MX.zeros(6, 6 * block), ca.densify(ca.DM.eye(6)), ca.MX.zeros(6, NX + T - 6 * block - 6))


def _rod_step(model: RobotModel) -> ca.Function:
    """One RK4 step of a rod without tendons, (y, h) -> (y_next, dy_next/dy): the values of
    mechanics._bare_rod_step, its transition matrix chained through the four stages from the
    rate's own Jacobian (one small function instead of the whole step's expanded derivative)."""
    rod = _bare_rod_rate(model)
    ys = ca.SX.sym("y", 18)
    k = rod(ys)
    rate = ca.Function("rod_rate", [ys], [k, ca.jacobian(k, ys)])
    y, h = ca.MX.sym("y", 18), ca.MX.sym("h")
    I = ca.DM.eye(18)
    k1, A1 = rate(y)
    k2, A2 = rate(y + h / 2 * k1)
    k3, A3 = rate(y + h / 2 * k2)
    k4, A4 = rate(y + h * k3)
    K1 = A1
    K2 = ca.mtimes(A2, I + h / 2 * K1)
    K3 = ca.mtimes(A3, I + h / 2 * K2)
    K4 = ca.mtimes(A4, I + h * K3)
    yn = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rod_step", [y, h], [yn, I + h / 6 * (K1 + 2 * K2 + 2 * K3 + K4)])


#: the disks model's chain and balances run in this many chunks of subsegments, each with the
#: sensitivity width it needs (the unknowns reached so far): dense sensitivities in one chunk
#: would do twice the work of the triangular ones, four chunks about 1.2 times
CHUNKS = 4


@lru_cache(maxsize=None)
def _disks_pieces(model: RobotModel):
    """The disks model's SX pieces with their Jacobians, and its loop bodies for values alone."""
    mech = model.mechanics
    Kse, Kbt = stiffness(model)
    g = np.asarray(mech.gravity, float)
    holes = np.array(model.tendon_holes, float).T
    T = holes.shape[1]
    P = {"step": _rod_step(model)}

    # one tendon's pull on a disk from a neighbouring disk; ``anchored`` 1 at the disk it ends at,
    # else 0: it slides through the hole, its component along the disk normal dropped. The pull
    # depends on the other disk through its hole's position q = p_o + R_o hole alone:
    # d w/d frame_other = d w/dq (I, hole_1 I, hole_2 I, hole_3 I)
    f, fo = ca.SX.sym("frame", 12), ca.SX.sym("frame_other", 12)
    hole, t_k, a, q = ca.SX.sym("hole", 3), ca.SX.sym("tau"), ca.SX.sym("anchored"), ca.SX.sym("q", 3)
    R, Ro = ca.reshape(f[3:12], 3, 3), ca.reshape(fo[3:12], 3, 3)
    d = q - f[0:3] - ca.mtimes(R, hole)
    fk = t_k * d / ca.norm_2(d)
    fk = fk - (1 - a) * ca.dot(R[:, 2], fk) * R[:, 2]  # a is 0 or 1: exactly one of the two forms
    w = ca.vertcat(fk, ca.cross(ca.mtimes(R, hole), fk))
    dq = ca.horzcat(ca.SX.eye(3), hole[0] * ca.SX.eye(3), hole[1] * ca.SX.eye(3), hole[2] * ca.SX.eye(3))
    q_of = ca.Function("hole_position", [fo, hole], [fo[0:3] + ca.mtimes(Ro, hole), dq])
    pull_q = _with_jacobians("tendon_pull", [f, q, hole, t_k, a], [w], [f, q, t_k])
    fi_, fo_, h_, t_, a_ = ca.MX.sym("frame", 12), ca.MX.sym("frame_other", 12), ca.MX.sym("hole", 3), \
        ca.MX.sym("tau"), ca.MX.sym("anchored")
    q_, dq_ = q_of(fo_, h_)
    w_, Wf_, Wq_, Wt_ = pull_q(fi_, q_, h_, t_, a_)
    P["pull"] = ca.Function("tendon_pull_frames", [fi_, fo_, h_, t_, a_], [w_, Wf_, ca.mtimes(Wq_, dq_), Wt_])
    chord_q = _with_jacobians("tendon_chord", [f, q, hole], [ca.norm_2(d)], [f, q])
    c_, Ca_, Cq_ = chord_q(fi_, q_, h_)
    P["chord"] = ca.Function("tendon_chord_frames", [fi_, fo_, h_], [c_, Ca_, ca.mtimes(Cq_, dq_)])
    sc, sn = ca.SX.sym("strain_before", 6), ca.SX.sym("strain_after", 6)
    jump = ca.vertcat(ca.mtimes(R, ca.mtimes(Kse, sc[0:3] - sn[0:3])) - mech.disk_mass * g,
                      ca.mtimes(R, ca.mtimes(Kbt, sc[3:6] - sn[3:6])))
    P["jump"] = _with_jacobians("rod_jump", [f, sc, sn], [jump], [f, sc, sn])

    # the loop bodies for values alone (the balance and the frames: no sensitivities)
    rod = _bare_rod_rate(model)
    ys = ca.SX.sym("y", 18)
    rate_v = ca.Function("rod_rate_value", [ys], [rod(ys)])
    frame, strain, h = ca.MX.sym("frame", 12), ca.MX.sym("strain", 6), ca.MX.sym("h")
    y = ca.vertcat(frame, strain)
    for _ in range(RK4_STEPS):
        k1 = rate_v(y)
        k2 = rate_v(y + h / 2 * k1)
        k3 = rate_v(y + h / 2 * k2)
        k4 = rate_v(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    P["link_value"] = ca.Function("disks_link_value", [frame, strain, h], [y[0:12], y[12:18]])
    qv = fo[0:3] + ca.mtimes(Ro, hole)  # the pull and the chord above, of the other disk's frame
    pull_v = ca.Function("tendon_pull_value", [f, fo, hole, t_k, a], [ca.substitute(w, q, qv)])
    chord_v = ca.Function("tendon_chord_value", [f, fo, hole], [ca.substitute(ca.norm_2(d), q, qv)])
    jump_v = ca.Function("rod_jump_value", [f, sc, sn], [jump])
    fi, fp, fn = ca.MX.sym("frame", 12), ca.MX.sym("frame_before", 12), ca.MX.sym("frame_after", 12)
    se, s_next = ca.MX.sym("strain_end", 6), ca.MX.sym("strain_next", 6)
    use_p, use_n, anch = ca.MX.sym("use_before", T), ca.MX.sym("use_after", T), ca.MX.sym("anchored", T)
    last, tau = ca.MX.sym("last"), ca.MX.sym("tensions", T)
    f_tip, l_tip = ca.MX.sym("tip_force", 3), ca.MX.sym("tip_moment", 3)
    use = ca.vertcat(use_p, use_n).T
    wk = pull_v.map(2 * T)(fi, ca.horzcat(ca.repmat(fp, 1, T), ca.repmat(fn, 1, T)), ca.DM(np.hstack([holes, holes])),
                           ca.horzcat(tau.T, tau.T) * use, ca.vertcat(anch, anch).T)
    bv = jump_v(fi, se, s_next) - ca.mtimes(wk, ca.DM.ones(2 * T)) - last * ca.vertcat(mech.tip_mass * g + f_tip, l_tip)
    P["disk_value"] = ca.Function("disks_disk_value", [fi, fp, fn, se, s_next, use_p, use_n, anch, last, tau, f_tip,
                                                       l_tip], [bv])
    use_k, L = ca.MX.sym("use", T), ca.MX.sym("lengths", T)
    P["chords_value"] = ca.Function("disks_chords_value", [L, fp, fi, use_k],
                                    [L + use_k * chord_v.map(T)(fp, fi, ca.DM(holes)).T])
    return P


@lru_cache(maxsize=None)
def _disks_bodies(model: RobotModel, W: int):
    """The disks model's loop bodies with sensitivities W wide (the unknowns a chunk reaches):
    (subsegment chain link, disk balance, segment chords)."""
    mech = model.mechanics
    g = np.asarray(mech.gravity, float)
    T = model.n_tendons
    P = _disks_pieces(model)
    holes = np.array(model.tendon_holes, float).T

    # one subsegment: its RK4 steps and its transition matrix; one link of the chain: the frame's
    # and the end strain's sensitivities. E places the subsegment's strain among the unknowns
    # (6 x W, the identity in its column block); shifted by one block, it places the next one's.
    frame, Sf, E = ca.MX.sym("frame", 12), ca.MX.sym("S_frame", 12, W), ca.MX.sym("E", 6, W)
    strain, h = ca.MX.sym("strain", 6), ca.MX.sym("h")  # h: one RK4 step's length
    y, Phi = ca.vertcat(frame, strain), None
    for _ in range(RK4_STEPS):
        y, Phi_k = P["step"](y, h)
        Phi = Phi_k if Phi is None else ca.mtimes(Phi_k, Phi)
    S = ca.mtimes(Phi, ca.vertcat(Sf, E))
    link = ca.Function(f"disks_link_{W}", [frame, Sf, E, strain, h],
                       [y[0:12], S[0:12, :], ca.horzcat(ca.MX.zeros(6, 6), E[:, :W - 6]), y[12:18], S[12:18, :]])

    # one disk's balance: the rod's force jump = the loads on it, with its row block of J and J_tau
    fi, Si = ca.MX.sym("frame", 12), ca.MX.sym("S", 12, W)
    fp, Sp = ca.MX.sym("frame_before", 12), ca.MX.sym("S_before", 12, W)
    fn, Sn = ca.MX.sym("frame_after", 12), ca.MX.sym("S_after", 12, W)
    se, Sse = ca.MX.sym("strain_end", 6), ca.MX.sym("S_strain_end", 6, W)
    s_next, E_next = ca.MX.sym("strain_next", 6), ca.MX.sym("E_next", 6, W)
    use_p, use_n, anch = ca.MX.sym("use_before", T), ca.MX.sym("use_after", T), ca.MX.sym("anchored", T)
    last, tau = ca.MX.sym("last"), ca.MX.sym("tensions", T)
    f_tip, l_tip = ca.MX.sym("tip_force", 3), ca.MX.sym("tip_moment", 3)
    b, Jf, Jsc, Jsn = P["jump"](fi, se, s_next)
    use = ca.vertcat(use_p, use_n).T
    wk, Wf, Wo, Wt = P["pull"].map(2 * T)(fi, ca.horzcat(ca.repmat(fp, 1, T), ca.repmat(fn, 1, T)),
                                          ca.DM(np.hstack([holes, holes])), ca.horzcat(tau.T, tau.T) * use,
                                          ca.vertcat(anch, anch).T)
    b = b - ca.mtimes(wk, ca.DM.ones(2 * T)) - last * ca.vertcat(mech.tip_mass * g + f_tip, l_tip)
    Jf = Jf - ca.mtimes(Wf, _block_sum(2 * T, 12))
    Jp = -ca.mtimes(Wo[:, :12 * T], _block_sum(T, 12))
    Jn = -ca.mtimes(Wo[:, 12 * T:], _block_sum(T, 12))
    Wt = Wt * ca.repmat(use, 6, 1)
    Jtau = -(Wt[:, :T] + Wt[:, T:])
    J = (ca.mtimes(Jf, Si) + ca.mtimes(Jp, Sp) + ca.mtimes(Jn, Sn) + ca.mtimes(Jsc, Sse)
         + ca.mtimes(Jsn, E_next))
    disk = ca.Function(f"disks_disk_{W}", [fi, Si, fp, Sp, fn, Sn, se, Sse, s_next, E_next, use_p, use_n, anch, last,
                                           tau, f_tip, l_tip], [b, J.T, Jtau.T])

    # one segment's tendon chords (straight between the holes of its two disks), with d/dx, added
    # to the lengths so far
    use_k, L, dL = ca.MX.sym("use", T), ca.MX.sym("lengths", T), ca.MX.sym("dl", T, W)
    c, Ja, Jb = P["chord"].map(T)(fp, fi, ca.DM(holes))
    Ja, Jb = ca.reshape(Ja, 12, T).T, ca.reshape(Jb, 12, T).T
    mask = ca.diag(use_k)
    chords = ca.Function(f"disks_chords_{W}", [L, dL, fp, Sp, fi, Si, use_k],
                         [L + use_k * c.T, dL + ca.mtimes(mask, ca.mtimes(Ja, Sp) + ca.mtimes(Jb, Si))])
    return link, disk, chords


def _widen(M, W: int):
    """M (rows x w) with zero columns up to W, or cut to W (its columns past W are zero)."""
    w = M.shape[1]
    return M if w == W else (ca.horzcat(M, ca.MX.zeros(M.shape[0], W - w)) if w < W else M[:, :W])


def disks_graph(model: RobotModel, x, tau, f_tip, l_tip):
    """((r, J, J_tau, lengths, dl/dx, dl/dtau), (r, lengths) without sensitivities, the disk frames
    12 x D (p, vec R)) of the disks model: the values of pcckit.symbolic.mechanics._disks_graph,
    from loops. The subsegments run in CHUNKS chunks; the sensitivities of chunk c are as wide as
    the unknowns up to its end (and one subsegment more for its disks' balances)."""
    counts, seg_len, seg_sec = _layout(model)
    last_disk = np.cumsum(counts)
    anchor = tendon_anchor(model)
    D, T = len(seg_len), model.n_tendons
    NX = 6 * D
    size = -(-D // min(CHUNKS, D))
    bounds = [(a, min(a + size, D)) for a in range(0, D, size)]  # subsegments [a, b) of each chunk
    h = ca.DM([ell / RK4_STEPS for ell in seg_len]).T
    xs = ca.reshape(x, 6, D)

    use_p = [[1.0 if anchor[k] >= seg_sec[i - 1] else 0.0 for k in range(T)] for i in range(1, D + 1)]
    use_n = [[1.0 if i < D and anchor[k] >= seg_sec[i] else 0.0 for k in range(T)] for i in range(1, D + 1)]
    anch = [[1.0 if anchor[k] == seg_sec[i - 1] and i == last_disk[seg_sec[i - 1]] else 0.0 for k in range(T)]
            for i in range(1, D + 1)]
    use_l = [[1.0 if anchor[k] >= seg_sec[i] else 0.0 for k in range(T)] for i in range(D)]
    s_next = ca.horzcat(xs[:, 1:], _UNLOADED) if D > 1 else _UNLOADED

    # the chain of frames, chunk by chunk: frame i ends subsegment i - 1 (the base is frame 0). A
    # chunk's sensitivities are as wide as the strains its disks' balances reach: up to the
    # subsegment after its last
    base = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)))
    chunks = []
    frame, Sf = base, ca.MX.zeros(12, 6)
    for a, b in bounds:
        W = min(6 * b + 6, NX)
        link = _disks_bodies(model, W)[0]
        E0 = ca.horzcat(ca.MX.zeros(6, 6 * a), ca.densify(ca.DM.eye(6)), ca.MX.zeros(6, W - 6 * a - 6))
        Fc, SFc, Ec, ends, S_ends = link.mapaccum(f"disks_chain_{W}", b - a, 3)(frame, _widen(Sf, W), E0,
                                                                                xs[:, a:b], h[:, a:b])
        chunks.append((a, b, W, frame, _widen(Sf, W), Fc, SFc, Ec, ends, S_ends))
        frame, Sf = Fc[:, -1], SFc[:, -W:]

    res, Js, Jts = [], [], []
    lengths, dl = ca.MX.zeros(T), ca.MX.zeros(T, 6)
    for c, (a, b, W, f_first, S_first, Fc, SFc, Ec, ends, S_ends) in enumerate(chunks):
        _, disk, chords = _disks_bodies(model, W)
        n = b - a
        # disks a+1 .. b: the frames before them start with the chunk's first, those after end
        # with the next chunk's first frame (or, at the tip, the frame before as a stand-in)
        F_before, S_before = ca.horzcat(f_first, Fc[:, :n - 1]), ca.horzcat(S_first, SFc[:, :W * (n - 1)])
        if c + 1 < len(chunks):
            f_next, S_next = chunks[c + 1][5][:, 0], _widen(chunks[c + 1][6][:, :chunks[c + 1][2]], W)
        else:
            f_next, S_next = F_before[:, n - 1], S_before[:, W * (n - 1):]
        F_after, S_after = ca.horzcat(Fc[:, 1:], f_next), ca.horzcat(SFc[:, W:], S_next)
        E_next = Ec if b < D else ca.horzcat(Ec[:, :W * (n - 1)], ca.MX.zeros(6, W))
        r, Jt_, Jtau_t = disk.map(n)(Fc, SFc, F_before, S_before, F_after, S_after, ends, S_ends, s_next[:, a:b],
                                     E_next, ca.DM(use_p[a:b]).T, ca.DM(use_n[a:b]).T, ca.DM(anch[a:b]).T,
                                     ca.DM([[1.0 if i == D else 0.0 for i in range(a + 1, b + 1)]]), tau, f_tip, l_tip)
        res.append(ca.vec(r))
        Js.append(_widen(Jt_.T, NX))
        Jts.append(Jtau_t.T)
        lengths, dl = _last(chords.mapaccum(f"disks_lengths_{W}", n, 2)(
            lengths, _widen(dl, W), F_before, S_before, Fc, SFc, ca.DM(use_l[a:b]).T), n)

    # values alone
    P = _disks_pieces(model)
    Fv, ends_v = P["link_value"].mapaccum("disks_chain_value", D, 1)(base, xs, h)
    Fv_before = ca.horzcat(base, Fv[:, :D - 1])
    Fv_after = ca.horzcat(Fv[:, 1:], Fv_before[:, D - 1])
    rv = P["disk_value"].map(D)(Fv, Fv_before, Fv_after, ends_v, s_next, ca.DM(use_p).T, ca.DM(use_n).T, ca.DM(anch).T,
                                ca.DM([[0.0] * (D - 1) + [1.0]]), tau, f_tip, l_tip)
    lengths_v = _last([P["chords_value"].mapaccum("disks_lengths_value", D, 1)(ca.MX.zeros(T), Fv_before, Fv,
                                                                                 ca.DM(use_l).T)], D)[0]
    return ((ca.vertcat(*res), ca.vertcat(*Js), ca.vertcat(*Jts), lengths, _widen(dl, NX), ca.DM(T, T)),
            (ca.vec(rv), lengths_v), Fv)


@lru_cache(maxsize=None)
def _tendon_system(model: RobotModel) -> tuple[ca.Function, ca.Function]:
    """One tendon's part of the cosserat rod's linear system M (v', u') = rhs (Rucker & Webster
    2011, eqs. (13)-(18), straight routing), its hole an input: mechanics._tendon_rod_parts, a
    sum of these over the routed tendons.

    - system: (y, hole, tau) -> (M_k, rhs_k);
    - system_jac: (y, hole, tau, w) -> (d g_k/dy, d g_k/dtau), g_k = M_k w - rhs_k.
    """
    y, hole, t, w = ca.SX.sym("y", 18), ca.SX.sym("hole", 3), ca.SX.sym("tau"), ca.SX.sym("w", 6)
    v, u = y[12:15], y[15:18]
    rh = skew(hole)
    pd = ca.cross(u, hole) + v
    pdh = skew(pd)
    Ak = -t / ca.norm_2(pd) ** 3 * ca.mtimes(pdh, pdh)
    Bk = ca.mtimes(rh, Ak)
    ak = ca.mtimes(Ak, ca.cross(u, pd))
    Mk = ca.vertcat(ca.horzcat(Ak, -ca.mtimes(Ak, rh)), ca.horzcat(Bk, -ca.mtimes(Bk, rh)))
    rk = ca.vertcat(-ak, -ca.mtimes(rh, ak))
    # g_k = M_k w - rhs_k in vector form, q = A_k (w_v - hole x w_u + u x pd) and g_k = (q, hole x q),
    # with A_k z = -tau / |pd|^3 pd x (pd x z): the same function, a smaller derivative
    z = w[0:3] - ca.cross(hole, w[3:6]) + ca.cross(u, pd)
    q = -t / ca.norm_2(pd) ** 3 * ca.cross(pd, ca.cross(pd, z))
    g = ca.vertcat(q, ca.cross(hole, q))
    return (ca.Function("tendon_system", [y, hole, t], [Mk, rk]),
            ca.Function("tendon_system_jac", [y, hole, t, w], [ca.jacobian(g, y), ca.jacobian(g, t)]))


@lru_cache(maxsize=None)
def _rod_system(model: RobotModel) -> tuple[ca.Function, ca.Function, ca.DM]:
    """The cosserat rod's linear system without tendons: (pose: y -> (the pose rate, its Jacobian,
    rhs_0); system_jac: y -> d(M_0 w - rhs_0)/dy; M_0)."""
    Kse, Kbt = stiffness(model)
    f_rod = ca.DM(_rod_weight(model))
    ys = ca.SX.sym("y", 18)
    R, v, u = ca.reshape(ys[3:12], 3, 3), ys[12:15], ys[15:18]
    n_b = ca.mtimes(Kse, v - _E3)
    rhs0 = ca.vertcat(-ca.cross(u, n_b) - ca.mtimes(R.T, f_rod), -ca.cross(u, ca.mtimes(Kbt, u)) - ca.cross(v, n_b))
    pose = ca.vertcat(ca.mtimes(R, v), ca.vec(ca.mtimes(R, skew(u))))
    return (ca.Function("rod_pose_rate", [ys], [pose, ca.jacobian(pose, ys), rhs0]),
            ca.Function("rod_system_jac", [ys], [-ca.jacobian(rhs0, ys)]),
            ca.DM(np.block([[Kse, np.zeros((3, 3))], [np.zeros((3, 3)), Kbt]])))


def _cosserat_rate(model: RobotModel, holes: np.ndarray, routed: list[int], T: int, NX: int):
    """Section functions of the cosserat model with the tendons ``routed`` along it:
    (rate: (y, S, tau) -> (y', S') with S = dy/d(x, tensions), 18 x (NX + T);
     value: (y, tau) -> y')."""
    system, system_jac = _tendon_system(model)
    bare, bare_jac, M0 = _rod_system(model)

    n = len(routed)
    H = ca.DM(holes[:, routed])
    pick = ca.DM(ca.Sparsity.triplet(n, T, list(range(n)), list(routed)), 1.0)
    inject = ca.horzcat(ca.DM(n, NX), pick)  # d tau_j / d (x, tau)
    y, S, tau = ca.MX.sym("y", 18), ca.MX.sym("S", 18, NX + T), ca.MX.sym("tensions", T)
    tau_j = ca.mtimes(pick, tau).T
    p, dp, rhs = bare(y)
    Mk, rk = system.map(n)(y, H, tau_j)
    M = ca.mtimes(Mk, _block_sum(n, 6)) + M0
    rhs = rhs + ca.mtimes(rk, ca.DM.ones(n))
    sol = ca.solve(M, ca.horzcat(rhs, ca.DM.eye(6)), "qr")  # one factorisation: (v', u') and M^-1
    vu, M_inv = sol[:, 0], sol[:, 1:]
    Gy, Gt = system_jac.map(n)(y, H, tau_j, vu)
    Gy = ca.mtimes(Gy, _block_sum(n, 18)) + bare_jac(y)
    dvu = -ca.mtimes(M_inv, ca.mtimes(Gy, S) + ca.mtimes(Gt, inject))
    rate = ca.Function("cosserat_rate", [y, S, tau], [ca.vertcat(p, vu), ca.vertcat(ca.mtimes(dp, S), dvu)])
    # the values alone: the section's whole rate as one expression, its 6 x 6 system solved
    # symbolically (mechanics._tendon_rod_rate, the unrolled graph's own)
    rate_sx = _tendon_rod_rate(model, tuple(tuple(holes[:, k]) for k in routed))
    value = ca.Function("cosserat_rate_value", [y, tau], [rate_sx(y, tau_j.T)])
    return rate, value


@lru_cache(maxsize=None)
def _section_end_parts(model: RobotModel) -> tuple[ca.Function, ca.Function]:
    """A cosserat section's end balance in parts, with their Jacobians:

    - rod: (y, strain_after) -> the jump of the rod's force and moment, less the disk's weight;
    - tendon: (y, hole, tau) -> the point force and moment of a tendon that ends there.
    """
    Kse, Kbt = stiffness(model)
    weight = model.mechanics.disk_mass * np.asarray(model.mechanics.gravity, float)
    ye, sn, hole, te = ca.SX.sym("y", 18), ca.SX.sym("strain_after", 6), ca.SX.sym("hole", 3), ca.SX.sym("tau")
    R, v, u = ca.reshape(ye[3:12], 3, 3), ye[12:15], ye[15:18]
    rod = _with_jacobians("section_end_rod", [ye, sn], [ca.vertcat(
        ca.mtimes(R, ca.mtimes(Kse, v - sn[0:3])) - ca.DM(weight), ca.mtimes(R, ca.mtimes(Kbt, u - sn[3:6])))],
        [ye, sn])
    pd = ca.mtimes(R, ca.cross(u, hole) + v)
    Fk = -te * pd / ca.norm_2(pd)
    tendon = _with_jacobians("section_end_tendon", [ye, hole, te],
                             [ca.vertcat(Fk, ca.cross(ca.mtimes(R, hole), Fk))], [ye, te])
    return rod, tendon


def _section_end(rod, tendon, y, s_next, holes, tau_end, tip):
    """(the balance at a section's end, its Jacobians w.r.t. y, the next strain and the ending
    tendons' tensions); ``tip``: the tip's load (6) at the last section, else None."""
    m = holes.shape[1]
    b, Jy, Js = rod(y, s_next)
    w, Wy, Wt = tendon.map(m)(y, ca.DM(holes), tau_end.T)
    b = b - ca.mtimes(w, ca.DM.ones(m))
    if tip is not None:
        b = b - tip
    return b, Jy - ca.mtimes(Wy, _block_sum(m, 18)), Js, -Wt


def _cosserat_step(rate, value, speed, mask, T: int, NX: int):
    """One RK4 step of a cosserat section, with the tendons' path lengths by the trapezoidal rule:
    (y, S, lengths, dl = d lengths/d(x, tensions); tensions, h) -> (y, S, lengths, dl) after it, and
    its values alone: (y, lengths; tensions, h) -> (y, lengths)."""
    y, S, L, dL = ca.MX.sym("y", 18), ca.MX.sym("S", 18, NX + T), ca.MX.sym("lengths", T), ca.MX.sym("dl", T, NX + T)
    tau, h = ca.MX.sym("tensions", T), ca.MX.sym("h")
    s0, G0 = speed(y)
    k1, K1 = rate(y, S, tau)
    k2, K2 = rate(y + h / 2 * k1, S + h / 2 * K1, tau)
    k3, K3 = rate(y + h / 2 * k2, S + h / 2 * K2, tau)
    k4, K4 = rate(y + h * k3, S + h * K3, tau)
    y1 = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    s1, G1 = speed(y1)
    S1 = S + h / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
    step = ca.Function("cosserat_step", [y, S, L, dL, tau, h],
                       [y1, S1, L + ca.mtimes(mask, h / 2 * (s0 + s1)),
                        dL + h / 2 * ca.mtimes(mask, ca.mtimes(G0, S) + ca.mtimes(G1, S1))])
    k1 = value(y, tau)
    k2 = value(y + h / 2 * k1, tau)
    k3 = value(y + h / 2 * k2, tau)
    k4 = value(y + h * k3, tau)
    y1 = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    plain = ca.Function("cosserat_step_value", [y, L, tau, h],
                        [y1, L + ca.mtimes(mask, h / 2 * (speed(y)[0] + speed(y1)[0]))])
    return step, plain


def cosserat_graph(model: RobotModel, x, tau, f_tip, l_tip):
    """((r, J, J_tau, lengths, dl/dx, dl/dtau), (r, lengths) without sensitivities, the disk frames
    12 x D) of the cosserat model: the values of mechanics._cosserat_graph, from loops."""
    mech = model.mechanics
    counts, seg_len, seg_sec = _layout(model)
    holes, anchor = np.array(model.tendon_holes, float).T, tendon_anchor(model)
    n, T = model.n_sections, holes.shape[1]
    NX = 6 * n
    end, loads = _section_end_parts(model)
    jump, speed = cosserat_disk_pieces(model)

    y = ca.vertcat(ca.DM.zeros(3), ca.vec(ca.DM.eye(3)), x[0:6])
    S = ca.vertcat(ca.MX.zeros(12, NX + T), _placed(0, NX, T))
    lengths, dl = ca.MX.zeros(T), ca.MX.zeros(T, NX + T)
    yv, lv = y, ca.MX.zeros(T)
    frames, res, res_v, J, Jt = [], [], [], [], []
    disk = 0
    for j in range(n):
        routed = [k for k in range(T) if anchor[k] >= j]
        ending = [k for k in range(T) if anchor[k] == j]
        rate, value = _cosserat_rate(model, holes, routed, T, NX)
        mask = ca.DM(np.diag([1.0 if k in routed else 0.0 for k in range(T)]))
        step, plain = _cosserat_step(rate, value, speed, mask, T, NX)
        per_disk = max(1, -(-COSSERAT_MIN_STEPS // counts[j]))
        h = seg_len[disk] / per_disk
        hs = ca.DM([[h] * per_disk])
        # one disk spacing: its RK4 steps, then (at an inner disk with mass) the disk's weight
        ya, Sa, La, dLa, ta = ca.MX.sym("y", 18), ca.MX.sym("S", 18, NX + T), ca.MX.sym("lengths", T), \
            ca.MX.sym("dl", T, NX + T), ca.MX.sym("tensions", T)
        yb, Sb, Lb, dLb = _last(step.mapaccum(f"cosserat_steps_{j}", per_disk, 4)(ya, Sa, La, dLa, ta, hs),
                                  per_disk)
        yc, Lc = _last(plain.mapaccum(f"cosserat_steps_value_{j}", per_disk, 2)(ya, La, ta, hs), per_disk)
        spacing = ca.Function("cosserat_spacing", [ya, Sa, La, dLa, ta], [yb, Sb, Lb, dLb])
        spacing_v = ca.Function("cosserat_spacing_value", [ya, La, ta], [yc, Lc])
        if mech.disk_mass:
            yw, Jw = jump(yb)
            inner = ca.Function("cosserat_inner_disk", [ya, Sa, La, dLa, ta], [yw, ca.mtimes(Jw, Sb), Lb, dLb])
            inner_v = ca.Function("cosserat_inner_disk_value", [ya, La, ta], [jump(yc)[0], Lc, yc])
        else:
            inner, inner_v = spacing, ca.Function("cosserat_inner_disk_value", [ya, La, ta], [yc, Lc, yc])
        if counts[j] > 1:  # the frames come from the values alone (the same numbers)
            y, S, lengths, dl = _last(inner.mapaccum(f"cosserat_section_{j}", counts[j] - 1, 4)(y, S, lengths, dl, tau),
                                      counts[j] - 1)
            yvs, lvs, frv = inner_v.mapaccum(f"cosserat_section_value_{j}", counts[j] - 1, 2)(yv, lv, tau)
            yv, lv = _last((yvs, lvs), counts[j] - 1)
            frames.append(frv[0:12, :])
        y, S, lengths, dl = spacing(y, S, lengths, dl, tau)
        yv, lv = spacing_v(yv, lv, tau)
        frames.append(yv[0:12])
        disk += counts[j]

        # the section's end: n(s-) = n(s+) + F, m(s-) = m(s+) + L (tendon point loads, disk weight)
        last = j + 1 == n
        if last:
            s_next, E_next = _UNLOADED, ca.DM(6, NX)
        else:
            s_next = x[6 * (j + 1):6 * (j + 2)]
            E_next = ca.DM(ca.Sparsity.triplet(6, NX, list(range(6)), list(range(6 * (j + 1), 6 * (j + 2)))), 1.0)
        pick_end = ca.DM(ca.Sparsity.triplet(len(ending), T, list(range(len(ending))), ending), 1.0)
        tip = ca.vertcat(mech.tip_mass * ca.DM(mech.gravity) + f_tip, l_tip) if last else None
        r_j, Jy, Js, Jte = _section_end(end, loads, y, s_next, holes[:, ending], ca.mtimes(pick_end, tau), tip)
        res.append(r_j)
        res_v.append(_section_end(end, loads, yv, s_next, holes[:, ending], ca.mtimes(pick_end, tau), tip)[0])
        J.append(ca.mtimes(Jy, S[:, :NX]) + ca.mtimes(Js, E_next))
        Jt.append(ca.mtimes(Jy, S[:, NX:]) + ca.mtimes(Jte, pick_end))
        if not last:
            y = ca.vertcat(y[0:12], s_next)
            yv = ca.vertcat(yv[0:12], s_next)
            S = ca.vertcat(S[0:12, :], _placed(j + 1, NX, T))
    return ((ca.vertcat(*res), ca.vertcat(*J), ca.vertcat(*Jt), lengths, dl[:, :NX], dl[:, NX:]),
            (ca.vertcat(*res_v), lv), ca.horzcat(*frames))


@lru_cache(maxsize=None)
def disks_statics(model: RobotModel) -> Statics:
    """The ``disks`` model (tdcr-modeling's subsegment Cosserat rod), from loops."""
    x, tau, f_tip, l_tip = _symbols(model, 6 * sum(model.mechanics.disks_per_section))
    outputs, values, frames = disks_graph(model, x, tau, f_tip, l_tip)
    return _finish("disks", x, tau, f_tip, l_tip, outputs, frames, values)


@lru_cache(maxsize=None)
def cosserat_statics(model: RobotModel) -> Statics:
    """The ``cosserat`` model (continuous tendon routing, Rucker & Webster 2011), from loops; its
    balance alone and its frames from the same loops without sensitivities."""
    x, tau, f_tip, l_tip = _symbols(model, 6 * model.n_sections)
    outputs, values, frames = cosserat_graph(model, x, tau, f_tip, l_tip)
    return _finish("cosserat", x, tau, f_tip, l_tip, outputs, frames, values)


def statics_model(model: RobotModel, method: str) -> Statics:
    """The statics functions of ``method`` (one of METHODS) for ``model``: the loop forms, which
    the Python solver evaluates and the C statics are generated from."""
    if method == "disks":
        return disks_statics(model)
    if method == "cosserat":
        return cosserat_statics(model)
    raise ValueError(f"unknown statics method {method!r} (expected one of: {', '.join(METHODS)})")
