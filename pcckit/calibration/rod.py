"""Calibration on the rod model: every sample's shape is the ``disks`` statics' equilibrium under
its tendon tensions, not a PCC configuration.

A rod that sags under gravity, twists and compresses is not PCC: its end-disk attitudes, its tip
and its tendon paths cannot all be matched by one PCC configuration per sample to the sensors'
noise, so `pcckit.calibration.pcc` cannot calibrate the tendon routing from such data. Here
the shape follows from the mechanics of the model file's ``[mechanics]`` table (taken as known)
and the tendon tensions, so the data must log ``tensions`` (load cells or motor current) with
every encoder reading.

Unknowns: the chosen parameters (each section's length, every IMU's mounting, the tracker
transform, each section's pitch radius, every tendon's angle offset (in place of the PCC
calibration's turn of a section's tendons: on a rod the tendons' moment arms differ one by one),
each encoder's zero; the conventions of `pcckit.calibration.pcc`; and the ``mechanics`` group:
the tendons' stiffness and the tip mass) and every sample's tensions tau_k. A section's length is its rod's: its disks keep
their even spacing along it. Each sample's strains x_k solve the balance F(x_k, tau_k, q) = 0 of
`pcckit.symbolic.mechanics.disks_routing_statics`, q the routing and the body (the lengths and
the tip mass): they are eliminated by Newton's method and their sensitivities by the implicit
function theorem, dx/d(tau, q) = -F_x^-1 F_(tau, q). Residuals, each divided by its sensor's noise:
each IMU's gravity direction against the reading (whitened into roll and pitch errors, as the PCC
calibration's), the tracked tip, each taut tendon's encoder (path minus stretch tau / k plus its
zero, k the tendons' stiffness) and each logged tension against tau_k (the tensions are measured, not known).

The solve is Levenberg-Marquardt on the parameters and tensions, the tensions eliminated per
sample by a Schur complement (the samples couple only through the parameters). Its Jacobians are
exact: CasADi's, chained through the statics' own exact sensitivities. The covariance is the
Gauss-Newton one of that reduced problem scaled by the residuals' variance; directions the data
cannot determine are held at their nominal values, as in the PCC calibration.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from pcckit.calibration.pcc import (MAP, SLACK_TENSION, Calibration, CalibrationResult, Sample, gravity_rows,
                                     hold_weak_directions, imu_rows, rms_max)
from pcckit.geometry import euler_zyx, rotation_vector_matrix
from pcckit.symbolic.mechanics import disks_routing_statics
from pcckit.symbolic.statics import disks_statics
from pcckit.model.robot import RobotModel

#: every sample's shape: a fitted PCC configuration (pcckit.calibration.pcc) or the ``disks`` statics' equilibrium
SHAPES = ("pcc", "disks")
#: the shared parameters the rod calibration leaves at nominal: a section's turn of its tendons,
#: whose place every tendon's own angle offset takes (on a rod the moment arms differ one by one)
REPLACED = "tendon_offset_"


def rod_parameters(model: RobotModel) -> list[tuple[str, float, float, str]]:
    """(name, nominal, scale, group) of the rod calibration's own parameters, after the shared ones:
    every tendon's angle offset (rad: its hole's turn about the axis; group tendons), the tendons'
    stiffness and the tip mass (group mechanics)."""
    k = model.plant.tendon_stiffness
    tip_mass = model.mechanics.tip_mass if model.has_mechanics else 0.0
    return ([(f"tendon_angle_offset_{j + 1}", 0.0, 1.0, "tendons") for j in range(model.n_tendons)]
            + [("tendon_stiffness", k, k, "mechanics"), ("tip_mass", tip_mass, 0.01, "mechanics")])
MAX_ITER = 60
#: Newton's method on every sample's balance: at most this many steps, to |F| <= NEWTON_TOL (N, N m)
NEWTON_MAX_ITER = 30
NEWTON_TOL = 1e-10
#: the LM's trials are settled by chord steps (the last linearisation's Jacobians) first
CHORD_MAX_ITER = 40
#: the LM iteration ends when a step changes the cost (the sum of squared noise-weighted residuals,
#: about one per residual at a fit) by less than this fraction
COST_RTOL = 1e-9


class RodCalibration(Calibration):
    """The rod-model calibration of one model and one choice of parameter groups."""

    solver_name = "Levenberg-Marquardt on the disks statics"
    shape = "disks"

    def __init__(self, model: RobotModel, groups=("imu_mounting", "tracker", "tendons"), loss: str = "l2",
                 imu_noise=None, tracker_noise=None, encoder_noise=None, tension_noise=None):
        if loss != "l2":
            raise ValueError("the rod calibration takes the l2 loss only")
        if not model.has_mechanics:
            raise ValueError(f"model {model.name!r} has no [mechanics] table: the rod calibration needs one")
        super().__init__(model, groups, loss, imu_noise, tracker_noise, encoder_noise)
        if "tendons" in self.groups:  # every tendon's own angle offset takes the place of its section's turn
            self.free[[self.names.index(f"{REPLACED}{i + 1}") for i in range(self.n)]] = False
            self.zidx = np.nonzero(self.free)[0]
            self.zset = set(int(i) for i in self.zidx)
        p = model.plant
        self.tension_noise = float(p.tension_noise if tension_noise is None else tension_noise) or 1e-2
        # expanded to SX: the balance alone then costs a twentieth of the Jacobians
        self.statics = disks_routing_statics(model).expand()
        self.NX = disks_statics(model).n_unknowns
        self.x0 = disks_statics(model).strain_start
        n = self.n
        # the statics' parameters q: the routing (pitch radii, then tendon angle offsets), then the
        # body (the section lengths, then the tip mass)
        self.stiffness_idx = self.names.index("tendon_stiffness")
        M = self.m
        self.routing_idx = np.r_[np.arange(4 * n + 6, 5 * n + 6),
                                 [self.names.index(f"tendon_angle_offset_{j + 1}") for j in range(M)], np.arange(n),
                                 [self.names.index("tip_mass")]]
        self.nr = n + M  # the routing's size in q
        # d q / d z: q = nominal + scale * z on its calibrated entries
        self.routing_of_z = np.zeros((self.nr + n + 1, self.zidx.size))
        for a, idx in enumerate(self.routing_idx):
            if idx in self.zset:
                self.routing_of_z[a, list(self.zidx).index(idx)] = self.scale[idx]
        x, t, r = (ca.MX.sym(s, k) for s, k in (("x", self.NX), ("tensions", self.m), ("q", self.nr + n + 1)))
        res, J = self.statics(x, t, r[:self.nr], r[self.nr:])[:2]
        self.newton_fn = ca.Function("rod_newton", [x, t, r], [res, J]).expand()
        self.balance_fn = ca.Function("rod_balance", [x, t, r], [res]).expand()
        self._measure = self._measurement_function()
        self._rod_maps: dict = {}

    def _nominal_encoder_zero(self) -> float:
        """The data's encoders read the model's tendon lengths at the straight, pretensioned start
        (pcckit.sim.collect, docs/calibration.md); here an encoder reads its path less its stretch
        from its zero, so the nominal zero is the pretension's stretch (the slack is the plant's
        part of the zero): the value a zero the data cannot determine is held at."""
        return self.model.plant.pretension / self.model.plant.tendon_stiffness

    def _extra_parameters(self, add) -> None:
        for parameter in rod_parameters(self.model):
            add(*parameter)

    def _map(self, fn: ca.Function, K: int) -> ca.Function:
        key = (fn.name(), K)
        if key not in self._rod_maps:
            self._rod_maps[key] = fn.map(K, *MAP)
        return self._rod_maps[key]

    def _measurement_function(self) -> ca.Function:
        """(tendon lengths, section-end frames vec(12 x n): p, vec R each, tensions, z, readings) ->
        (noise-weighted residual, its Jacobians w.r.t. the lengths, the frames, the tensions and z)."""
        n, m, nz = self.n, self.m, self.zidx.size
        L, E, tau, z = ca.SX.sym("lengths", m), ca.SX.sym("ends", 12 * n), ca.SX.sym("tau", m), ca.SX.sym("z", nz)
        gm, tm, lm, taum = ca.SX.sym("g", 3 * n), ca.SX.sym("tip", 3), ca.SX.sym("enc", m), ca.SX.sym("tau_meas", m)
        ht, hl = ca.SX.sym("has_tip"), ca.SX.sym("has_lengths", m)
        theta = self.parameters(z)
        g = []
        for i in range(n):
            R = ca.reshape(E[12 * i + 3:12 * i + 12], 3, 3)
            mnt = theta[n + 3 * i:n + 3 * i + 3]
            g.append(ca.mtimes(ca.mtimes(R, euler_zyx(mnt[0], mnt[1], mnt[2])).T, ca.DM(self.model.up)))
        w, t = theta[4 * n:4 * n + 3], theta[4 * n + 3:4 * n + 6]
        tip = ca.mtimes(ca.mtimes(ca.DM(self.R0), rotation_vector_matrix(w)), E[12 * (n - 1):12 * (n - 1) + 3]) + t
        zero = theta[6 * n + 6:6 * n + 6 + m]
        enc = L - tau / theta[self.stiffness_idx] + zero  # an encoder reads the path minus the stretch, from its zero
        r = ca.vertcat(imu_rows(ca.vertcat(*g), gm, n) / self.imu_noise, ht * (tip - tm) / self.tracker_noise,
                       hl * (enc - lm) / self.encoder_noise, (tau - taum) / self.tension_noise)
        return ca.Function("rod_measurement", [L, E, tau, z, gm, tm, lm, taum, ht, hl],
                           [r, ca.jacobian(r, L), ca.jacobian(r, E), ca.jacobian(r, tau), ca.jacobian(r, z)])

    # -- data ----------------------------------------------------------------------------------
    def _rod_measurements(self, samples: list[Sample]):
        K, n = len(samples), self.n
        missing = [k for k, s in enumerate(samples) if s.tensions is None or s.tendon_lengths is None]
        if missing:
            raise ValueError(f"the rod calibration needs 'tendon_lengths' and 'tensions' in every sample "
                             f"(sample {missing[0] + 1} has {'no tensions' if samples[missing[0]].tendon_lengths is not None else 'no encoders'})")
        G = gravity_rows(np.array([np.asarray(s.imu, float).reshape(n, 2) for s in samples])).T
        T, HT = np.zeros((3, K)), np.zeros((1, K))
        Lm = np.array([s.tendon_lengths for s in samples], float).T
        Tm = np.array([s.tensions for s in samples], float).T
        for k, s in enumerate(samples):
            if s.tip_position is not None:
                T[:, k], HT[0, k] = s.tip_position, 1.0
        HL = (Tm > SLACK_TENSION).astype(float)  # a slack tendon's encoder says nothing of its path
        if "tendons" not in self.groups:
            HL[:] = 0.0  # the encoders' zeros are unknown unless the routing group calibrates them
        return G, T, Lm, Tm, HT, HL

    # -- evaluation ----------------------------------------------------------------------------
    def _routing(self, z: np.ndarray) -> np.ndarray:
        """The statics' parameters q (the routing, then the body) of z."""
        return self.parameters(z)[self.routing_idx]

    def strains_of(self, U: np.ndarray) -> np.ndarray:
        """The disks model's strains (NX x K) of PCC configurations U (2n x K): every subsegment of
        section i at the constant curvature (-u_i,y, u_i,x, 0) / L_i, unstretched: a start close to
        the equilibrium that the IMUs imply."""
        K = U.shape[1]
        X = np.tile(self.x0[:, None], (1, K)).reshape(-1, 6, K)
        d = 0
        for i, (sec, count) in enumerate(zip(self.model.sections, self.model.mechanics.disks_per_section)):
            X[d:d + count, 3] = -U[2 * i + 1] / sec.length
            X[d:d + count, 4] = U[2 * i] / sec.length
            d += count
        return X.reshape(-1, K)

    def _equilibria(self, X, Tau, routing, continuation: bool = False):
        """Newton's method with backtracking on every sample's balance from X (NX x K): (X, converged
        per sample). With ``continuation`` the tensions are raised to Tau in steps (a start far
        from the solution, such as the straight rod)."""
        K = X.shape[1]
        X = X.copy()
        R = np.tile(routing[:, None], (1, K))
        ok = np.ones(K, bool)
        for lam in ((0.25, 0.5, 0.75, 1.0) if continuation else (1.0,)):
            X, done = self._newton(X, lam * Tau, R)
            ok = done
        return X, ok

    def _chord(self, X, Tau, R, Fx_inv):
        """Newton's method with the Jacobians' inverses Fx_inv (K x NX x NX) of a nearby point kept
        (the LM's trials lie close to its linearisation): (X, converged per sample); the samples it
        does not settle go on with Newton's method."""
        K = X.shape[1]
        bal = self._map(self.balance_fn, K)
        X = X.copy()
        done = np.zeros(K, bool)
        prev = np.full(K, np.inf)
        for _ in range(CHORD_MAX_ITER):
            r = np.asarray(bal(X, Tau, R), float)
            norm = np.linalg.norm(r, axis=0)
            done = np.isfinite(norm) & (np.abs(r).max(axis=0) <= NEWTON_TOL)
            stuck = ~done & ~(norm < 0.5 * prev)
            if done.all() or stuck.any():
                break
            prev = norm
            X = np.where(done, X, X - np.einsum("kij,jk->ik", Fx_inv, r))
        if not done.all():
            Xn, ok = self._newton(X[:, ~done], Tau[:, ~done], R[:, ~done])
            X[:, ~done], done[~done] = Xn, ok
        return X, done

    def _newton(self, X, Tau, R):
        """Newton's method with backtracking, per sample: (X, converged per sample); a sample whose
        balance is not finite, or that no step shortens, stops there (failed) and the others go on."""
        K = X.shape[1]
        fn, bal = self._map(self.newton_fn, K), self._map(self.balance_fn, K)
        X = X.copy()
        with np.errstate(all="ignore"):
            r, J = (np.asarray(a, float) for a in fn(X, Tau, R))
            failed = np.zeros(K, bool)
            done = np.zeros(K, bool)
            for _ in range(NEWTON_MAX_ITER):
                norm = np.linalg.norm(r, axis=0)
                failed |= ~np.isfinite(norm) | ~np.isfinite(J).reshape(-1, K, self.NX).all(axis=(0, 2))
                done = ~failed & (np.abs(r).max(axis=0) <= NEWTON_TOL)
                active = ~done & ~failed
                if not active.any():
                    break
                Jk = J.reshape(self.NX, K, self.NX).transpose(1, 0, 2)[active]
                step = np.zeros_like(X)
                try:
                    step[:, active] = -np.linalg.solve(Jk, r[:, active].T[..., None])[..., 0].T
                except np.linalg.LinAlgError:  # a singular Jacobian among them: one by one
                    for k in np.nonzero(active)[0]:
                        try:
                            step[:, k] = -np.linalg.solve(J.reshape(self.NX, K, self.NX)[:, k], r[:, k])
                        except np.linalg.LinAlgError:
                            failed[k] = True
                    active &= ~failed
                trial = X + step
                rt, Jt = (np.asarray(a, float) for a in fn(trial, Tau, R))
                nt = np.linalg.norm(rt, axis=0)
                moved = ~active | (np.isfinite(nt) & (nt < norm))
                if moved.all():
                    X, r, J = trial, rt, Jt
                    continue
                accept = active & moved
                X[:, accept] = trial[:, accept]
                alpha = 0.5
                for _ in range(12):  # halve the other samples' steps until their |F| falls
                    trial = X + alpha * step
                    nt = np.linalg.norm(np.asarray(bal(trial, Tau, R), float), axis=0)
                    better = ~moved & np.isfinite(nt) & (nt < norm)
                    X[:, better] = trial[:, better]
                    moved |= better
                    if moved.all():
                        break
                    alpha /= 2
                failed |= ~moved  # no step shortens |F|: that sample failed
                r, J = (np.asarray(a, float) for a in fn(X, Tau, R))
        return X, done & ~failed

    def _linearise(self, z, X, Tau, meas, free):
        """(residuals rows x K, J_tau K x rows x M, J_z K x rows x nfree) at the equilibria X."""
        K, NX, m, n = X.shape[1], self.NX, self.m, self.n
        q = np.tile(self._routing(z)[:, None], (1, K))
        nr = self.nr
        out = [np.asarray(a, float) for a in self._map(self.statics, K)(X, Tau, q[:nr], q[nr:])]
        _, Fx, Ft, Fr, Fb, L, dl, dlr, dlb, E, dE, dEb = out
        Fx = Fx.reshape(NX, K, NX).transpose(1, 0, 2)
        Ft = Ft.reshape(NX, K, m).transpose(1, 0, 2)
        Fq = np.concatenate([Fr.reshape(NX, K, nr), Fb.reshape(NX, K, n + 1)], axis=2).transpose(1, 0, 2)
        Fx_inv = np.linalg.inv(Fx)
        sens = -Fx_inv @ np.concatenate([Ft, Fq], axis=2)                  # dx/d(tau, q): K x NX x (m + n + M + n + 1)
        dl = dl.reshape(m, K, NX).transpose(1, 0, 2)
        dlq = np.concatenate([dlr.reshape(m, K, nr), dlb.reshape(m, K, n + 1)], axis=2).transpose(1, 0, 2)
        dE = dE.reshape(12 * n, K, NX).transpose(1, 0, 2)
        dEq = np.concatenate([np.zeros((12 * n, K, nr)), dEb.reshape(12 * n, K, n + 1)], axis=2).transpose(1, 0, 2)
        Ev = E.reshape(12, K, n).transpose(2, 0, 1).reshape(12 * n, K)     # columns: each sample's vec(ends)
        G, T, Lm, Tm, HT, HL = meas
        r, hL, hE, ht, hz = self._map(self._measure, K)(L, Ev, Tau, np.repeat(z[:, None], K, axis=1), G, T, Lm, Tm,
                                                           HT, HL)
        r = np.asarray(r, float)
        rows = r.shape[0]

        def blocks(a, cols):
            return np.asarray(a, float).reshape(rows, K, cols).transpose(1, 0, 2)

        hL, hE, ht, hz = blocks(hL, m), blocks(hE, 12 * n), blocks(ht, m), blocks(hz, self.zidx.size)
        hx = hL @ dl + hE @ dE                                              # K x rows x NX
        Jt = ht + hx @ sens[:, :, :m]
        dr_dz = self.routing_of_z
        Jz = hz + (hx @ sens[:, :, m:] + hL @ dlq + hE @ dEq) @ dr_dz
        self._last_sens = (sens[:, :, :m], sens[:, :, m:] @ dr_dz, Fx_inv)  # the LM's predictor and chord
        return r, Jt, Jz[:, :, free]

    @staticmethod
    def _reduced(r, Jt, Jz, mu: float = 0.0):
        """The normal equations with the tensions eliminated: (info, gradient, per-sample blocks)."""
        m = Jt.shape[2]
        A = np.einsum("kri,krj->kij", Jt, Jt)
        A = A + (mu * np.einsum("kii->ki", A)[:, :, None] + 1e-12) * np.eye(m)
        B = np.einsum("kri,krj->kij", Jt, Jz)
        a = np.einsum("kri,rk->ki", Jt, r)
        c = np.einsum("kri,rk->i", Jz, r)
        AiB = np.linalg.solve(A, B)
        Aia = np.linalg.solve(A, a[..., None])[..., 0]
        info = np.einsum("kri,krj->ij", Jz, Jz) - np.einsum("kji,kjl->il", B, AiB)
        grad = c - np.einsum("kji,kj->i", B, Aia)
        return 0.5 * (info + info.T), grad, AiB, Aia

    # -- the solve -----------------------------------------------------------------------------
    def solve(self, samples: list[Sample], fixed=(), start_u=None) -> CalibrationResult:
        """Calibrate from ``samples`` (each with encoders and tensions); ``fixed`` names parameters
        held at nominal; ``start_u`` (2n x K): PCC configurations to start the reported PCC FK from."""
        K, P, nz, m = len(samples), self.P, self.zidx.size, self.m
        unknown = set(fixed) - set(self.names)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)}")
        meas = self._rod_measurements(samples)
        Tau = meas[3].copy()
        z = np.zeros(nz)
        U0 = self.fk(z, samples, np.zeros((self.nu, K))) if start_u is None else \
            np.asarray(start_u, float).reshape(self.nu, K)
        X, ok = self._equilibria(self.strains_of(U0), Tau, self._routing(z))
        if not ok.all():  # those samples again from the straight rod, the tensions raised in steps
            Xc, okc = self._equilibria(np.tile(self.x0[:, None], (1, int((~ok).sum()))), Tau[:, ~ok],
                                       self._routing(z), continuation=True)
            X[:, ~ok], ok[~ok] = Xc, okc
        names_z = [self.names[i] for i in self.zidx]
        held = [nm for nm in fixed if nm in names_z]
        directions: list[str] = []
        status, iterations, notes = "Solve_Succeeded", 0, []
        if not ok.all():  # fitted without them, and never converged
            status = "Statics_Failed"
            bad = np.nonzero(~ok)[0]
            notes.append(f"Newton's method found no equilibrium of the rod under the logged tensions for {bad.size} of "
                         f"{K} samples (first: sample {bad[0] + 1}), "
                         f"{'fitted without them' if ok.any() else 'none left to fit'}; the model's [mechanics] may "
                         "not be the robot's")
            if not ok.any():
                nan = {k: None for k in ("imu", "tip", "encoder", "tension") for k in (f"{k}_rms", f"{k}_max")}
                return CalibrationResult(
                    list(self.names), list(self.group_of), self.nominal.copy(), self.nominal.copy(),
                    np.full(P, np.nan), [], list(fixed), [], np.zeros(0), U0.T.copy(), nan, nan, 0, False, status,
                    math.nan, notes)
            meas = self._rod_measurements([s for s, good in zip(samples, ok) if good])
            X, Tau, K = X[:, ok], Tau[:, ok], int(ok.sum())
        before = self._stats(z, X, Tau, meas)
        free = ~np.isin(names_z, held)
        for _ in range(nz + 2):
            if status not in ("Solve_Succeeded", "Statics_Failed"):
                break
            r, Jt, Jz = self._linearise(z, X, Tau, meas, free)
            weak = hold_weak_directions(self._reduced(r, Jt, Jz)[0], free, names_z, held, directions)
            if iterations and not weak:
                break
            free = ~np.isin(names_z, held)
            z[~free] = 0.0
            z, X, Tau, its, lm_status = self._lm(z, X, Tau, meas, free)
            status = lm_status if status == "Solve_Succeeded" else status
            iterations += its
        r, Jt, Jz = self._linearise(z, X, Tau, meas, free)
        info = self._reduced(r, Jt, Jz)[0]
        n_res = int(2 * self.n * K + 3 * meas[4].sum() + meas[5].sum() + m * K)
        dof = max(1, n_res - int(free.sum()) - m * K)
        sigma2 = float(np.sum(r ** 2)) / dof
        fidx, se, sv = self._standard_errors(info, sigma2, free)
        U = self.fk(z, samples, U0)  # the PCC configurations the calibrated IMUs give (for the report)
        return CalibrationResult(
            list(self.names), list(self.group_of), self.nominal.copy(), self.parameters(z), se,
            [self.names[i] for i in fidx], list(fixed) + [h for h in held if h not in fixed], directions, sv,
            U.T.copy(), before, self._stats(z, X, Tau, meas), iterations, status == "Solve_Succeeded", status,
            math.sqrt(sigma2), notes)

    def _lm(self, z, X, Tau, meas, free):
        """Levenberg-Marquardt on (z[free], Tau) from (z, X, Tau): (z, X, Tau, iterations, status)."""
        mu = 1e-4
        r, Jt, Jz = self._linearise(z, X, Tau, meas, free)
        sx_tau, sx_z, Fx_inv = self._last_sens
        cost = float(np.sum(r ** 2))
        for it in range(1, MAX_ITER + 1):
            info, grad, AiB, Aia = self._reduced(r, Jt, Jz, mu)
            if free.any():
                D = np.diag(np.maximum(np.diag(info), 1e-12))
                dz = -np.linalg.solve(info + mu * D, grad)
            else:
                dz = np.zeros(0)
            dtau = -(Aia + np.einsum("kij,j->ki", AiB, dz)).T             # m x K
            zt = z.copy()
            zt[free] += dz
            Tt = Tau + dtau
            full = np.zeros(z.size)
            full[free] = dz
            Xp = X + (np.einsum("kxm,mk->xk", sx_tau, dtau) + np.einsum("kxz,z->xk", sx_z, full))
            Xt, ok = self._chord(Xp, Tt, np.tile(self._routing(zt)[:, None], (1, X.shape[1])), Fx_inv)
            lin = self._linearise(zt, Xt, Tt, meas, free) if ok.all() else None
            ct = float(np.sum(lin[0] ** 2)) if lin is not None else math.inf
            if ct <= cost:
                small = cost - ct <= COST_RTOL * cost
                z, X, Tau, cost = zt, Xt, Tt, ct
                mu = max(mu / 4, 1e-12)
                (r, Jt, Jz), (sx_tau, sx_z, Fx_inv) = lin, self._last_sens
                if small:
                    return z, X, Tau, it, "Solve_Succeeded"
            elif ct - cost <= COST_RTOL * cost:
                return z, X, Tau, it, "Solve_Succeeded"  # no step lowers the cost beyond its rounding
            else:
                mu *= 8
                if mu > 1e8:
                    return z, X, Tau, it, "Step_Failed"
        return z, X, Tau, MAX_ITER, "Maximum_Iterations_Exceeded"

    def _stats(self, z, X, Tau, meas) -> dict:
        """RMS and max (unweighted) of the IMU rows (rad), the tracked tip (m), the encoders (m) and
        the tensions (N)."""
        r = self._linearise(z, X, Tau, meas, np.zeros(self.zidx.size, bool))[0]
        n, m = self.n, self.m
        HT, HL = meas[4], meas[5]
        imu = np.linalg.norm((r[:3 * n] * self.imu_noise).reshape(n, 3, -1)[:, :2], axis=1).ravel()
        tip = np.linalg.norm(r[3 * n:3 * n + 3], axis=0)[HT[0] > 0] * self.tracker_noise
        enc = (r[3 * n + 3:3 * n + 3 + m] * self.encoder_noise)[HL > 0].ravel()
        ten = (r[3 * n + 3 + m:] * self.tension_noise).ravel()

        out = {}
        for key, v in (("imu", imu), ("tip", tip), ("encoder", enc), ("tension", ten)):
            out[f"{key}_rms"], out[f"{key}_max"] = rms_max(v)
        return out
