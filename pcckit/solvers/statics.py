"""Rod statics of the robot (pcckit.symbolic.mechanics): the shape under tendon tensions, a tip
force and moment, gravity, disk masses and a payload, by Newton's method with the exact Jacobian.

Two backends: ``python`` evaluates the CasADi functions; ``c`` runs the generated C
(runtime/src/pcc_statics.c on generated/<model>/pcc_statics_functions.c, for models whose file has a
[mechanics] table) through `CStatics`, which also keeps the Jacobian's factorisation between
warm-started solves when asked to (``reuse_jacobian``, as a simulation does).
"""

from __future__ import annotations

import ctypes
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions
from pcckit.model.limits import INPUT_LIMIT
from pcckit.symbolic.shape import tendon_paths
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS, end_disks
from pcckit.symbolic.statics import statics_model

from pcckit.native.clib import thread_work
from pcckit.results import InputError
from pcckit.solvers.fk import check_finite_in_range
from pcckit.geometry import rotations_to_quaternions, to_alpha_beta


class StaticsError(RuntimeError):
    """The statics could not be evaluated (a generated function failed)."""


CONTINUATION_STEPS = 4  # as pcc_statics.c
MIN_STEP = 1e-6  # backtracking stops halving here, as pcc_statics.c
#: the C status codes (pcc_statics.h) and the outcomes they name
RUN_STATUS = {0: "solved", 1: "max_iter", 2: "step_failed", 3: "singular"}
STATUS_MESSAGES = {
    "undetermined": "an equilibrium whose stability is not determined: the Jacobian is singular there",
    "unstable": "an equilibrium, but an unstable one: the tip compliance has a negative eigenvalue (e.g. a rod "
                "compressed beyond its buckling load), so the robot would not rest in this shape",
    "max_iter": "not converged: the Newton step budget ran out",
    "step_failed": "not converged: no Newton step lowered the imbalance (or it is not finite)",
    "singular": "not converged: the Jacobian is singular at the last iterate",
    "eval_failed": "not converged: a generated function failed to evaluate",
}


@dataclass
class StaticsResult:
    converged: bool
    iterations: int
    residual: float                # N and N m, the largest force or moment imbalance
    disk_positions: np.ndarray     # (D, 3) m, base frame; the last is the tip
    disk_rotations: np.ndarray     # (D, 3, 3)
    strains: np.ndarray            # the solution x (warm start of the next solve)
    u_fit: np.ndarray              # the PCC configuration that fits the section ends best (bending vectors)
    tendon_lengths: np.ndarray     # m, each tendon's path from its base hole to its anchor (disks: straight
                                   # segments between holes; cosserat: along the continuous routing)
    method: str = "disks"
    #: "solved" (a stable equilibrium), "unstable" (balanced, but the tip compliance has a negative
    #: eigenvalue: the robot would not rest there), "undetermined" (balanced, stability not known:
    #: a singular Jacobian there), or why it failed: "max_iter", "step_failed", "singular"
    status: str = ""
    stable: bool | None = None     # converged only: the equilibrium's stability (`stability`)
    compliance_min_eig: float | None = None  # converged only: the smallest eigenvalue of the scaled tip compliance

    @property
    def tip_position(self) -> np.ndarray:
        return self.disk_positions[-1]

    @property
    def tip_quaternion(self) -> np.ndarray:
        return rotations_to_quaternions(self.disk_rotations[-1:])[0]

    def to_json(self) -> dict:
        """The JSON object `pcckit statics --json` prints (docs/json-schema.md)."""
        alpha, beta = to_alpha_beta(self.u_fit).T
        quats = rotations_to_quaternions(self.disk_rotations)
        return {"kind": "statics", "method": self.method, "converged": self.converged, "status": self.status,
                "stable": self.stable, "iterations": self.iterations,
                "residual": self.residual if np.isfinite(self.residual) else None,
                "tip": {"position": self.tip_position.tolist(), "quaternion": quats[-1].tolist()},
                "disks": [{"position": p.tolist(), "quaternion": q.tolist()} for p, q in zip(self.disk_positions, quats)],
                "sections": [{"alpha": float(a), "beta": float(b)} for a, b in zip(alpha, beta)],
                "tendon_lengths": self.tendon_lengths.tolist(),
                **({"message": STATUS_MESSAGES[self.status]} if self.status != "solved" else {})}


def solve_statics(model: RobotModel, tensions, tip_force=(0.0, 0.0, 0.0), tip_moment=(0.0, 0.0, 0.0),
                  method: str = "disks", start=None, tol: float = 1e-9, max_iter: int = 50,
                  backend: str = "python", check_stability: bool = True) -> StaticsResult:
    """The static shape for tendon ``tensions`` (N, model tendon order: section 1's first), from
    ``start`` (a previous result's ``strains``) or the straight rod. Converged when every force
    (N) and moment (N m) balance is within ``tol``; a converged equilibrium's stability is then
    judged (`stability`; ``check_stability=False`` leaves ``stable`` None and the status
    "solved", for a caller that judges it otherwise)."""
    if backend not in ("python", "c"):
        raise InputError(f"unknown backend {backend!r} (expected python or c)")
    if method not in STATICS_METHODS:
        raise InputError(f"unknown statics method {method!r} (expected one of: {', '.join(STATICS_METHODS)})")
    if not model.has_mechanics:  # as the C backend, which generates statics only from a [mechanics] table
        raise InputError(f"model '{model.name}' has no [mechanics] table: rod statics need the robot's backbone, "
                         f"disks and masses (see MechanicsParams)")
    tensions = [float(t) for t in np.ravel(tensions)]
    if len(tensions) != model.n_tendons:
        raise InputError(f"expected {model.n_tendons} tensions (N), got {len(tensions)}")
    check_finite_in_range(tensions, "tensions", "tensions (N)")
    if min(tensions) < 0:
        raise InputError("tensions must be >= 0 (a tendon can only pull)")
    f, l = (np.asarray(v, float).ravel() for v in (tip_force, tip_moment))
    for name, v in (("tip force", f), ("tip moment", l)):
        if v.size != 3:
            raise InputError(f"expected 3 {name} values, got {v.size}")
        check_finite_in_range(list(v), name, f"{name} values")
    S = statics_model(model, method)
    x = np.array(S.strain_start if start is None else start, float)
    if x.shape != (S.n_unknowns,):
        raise InputError(f"start must hold {S.n_unknowns} values, got {x.size}")
    check_finite_in_range(list(x), "start", "start values")
    if backend == "c":
        res = c_statics(model).solve(method, tensions, f, l, x, tol=tol, max_iter=max_iter)
    else:
        x, it, norm, run = _solve(S, x, start is not None, tensions, f, l, tol, max_iter)
        res = _result(model, S, method, x, tensions, f, l, norm, tol, it, run)
    if res.converged and check_stability:
        try:
            res.stable, res.compliance_min_eig = stability(model, method, res, tensions, f, l, backend)
        except StaticsError:  # an evaluation at the probes failed: not determined
            res.stable, res.compliance_min_eig = None, None
        if res.stable is not True:
            res.status = "unstable" if res.stable is False else "undetermined"
    return res


def _solve(S, x, warm, tensions, f, l, tol, max_iter):
    """pcc_statics.c's solve: Newton from x; when that fails from a warm start, from straight; when
    that fails too, the loads in quarters from straight, each run warm; the best kept, with the
    status of the run that gave it. (x, Newton steps, largest imbalance, run status)."""
    x, it, norm, run = _newton(S, x, tensions, f, l, tol, max_iter)
    if run != 0 and warm:  # a warm start far from the answer: from straight
        x2, it2, norm2, run2 = _newton(S, S.strain_start.copy(), tensions, f, l, tol, max_iter)
        it += it2
        if run2 == 0 or norm2 < norm:
            x, norm, run = x2, norm2, run2
    if run != 0:  # last resort: the loads in quarters from straight, each solve warm (as the C)
        xk, nk, rk = S.strain_start.copy(), np.inf, 0
        for k in range(1, CONTINUATION_STEPS + 1):
            s = k / CONTINUATION_STEPS
            xk, itk, nk, rk = _newton(S, xk, [s * t for t in tensions], s * f, s * l, tol, max_iter)
            it += itk
        if rk == 0 or nk < norm:
            x, norm, run = xk, nk, rk
    return x, it, norm, run


def _result(model, S, method, x, tensions, f, l, norm, tol, it, run, frames=None, lengths=None) -> StaticsResult:
    if frames is None:
        frames = S.frames(x, tensions)
    P, R = (np.asarray(a, float) for a in frames)
    D = S.n_disks
    positions, rotations = P.T.copy(), R.reshape(3, D, 3).transpose(1, 0, 2)
    ends = end_disks(model)
    if lengths is None:
        lengths = np.asarray(S.balance(x, tensions, f, l)[1], float).ravel()
    converged = run == 0 and bool(norm <= tol)
    return StaticsResult(converged, it, norm, positions, rotations, x,
                         pcc_fit(model, positions[ends], rotations[ends]), lengths, method,
                         "solved" if converged else RUN_STATUS.get(run, "max_iter"))


def _newton(S, x, tensions, f, l, tol, max_iter) -> tuple[np.ndarray, int, float, int]:
    """pcc_statics.c's newton without Jacobian reuse: (x, Newton steps, largest imbalance, run
    status: 0 converged, 1 step budget, 2 no descent step or a residual not finite, 3 singular)."""
    it, norm, run = 0, np.inf, None
    with np.errstate(all="ignore"):
        r = np.asarray(S.balance(x, tensions, f, l)[0], float).ravel()
        norm = float(np.max(np.abs(r)))
        while norm > tol and it < max_iter and norm == norm:
            J = np.asarray(S.residual(x, tensions, f, l)[1], float)
            if not np.all(np.isfinite(J)):  # the C's LU meets a NaN pivot: singular
                run = 3
                break
            try:
                dx = np.linalg.solve(J, -r)
            except np.linalg.LinAlgError:  # an exactly singular Jacobian (the C's zero pivot)
                run = 3
                break
            step, accepted = 1.0, False  # backtracking on the residual's norm
            norm_r = float(np.linalg.norm(r))
            while True:
                trial = x + step * dx
                r_trial = np.asarray(S.balance(trial, tensions, f, l)[0], float).ravel()
                if float(np.linalg.norm(r_trial)) < norm_r:
                    accepted = True
                    break
                step /= 2
                if not step > MIN_STEP:
                    break
            if not accepted:  # no step lowered |F| (NaN never does): the run fails at the iterate before it
                run = 2
                break
            x, r = trial, r_trial
            it += 1
            norm = float(np.max(np.abs(r)))
    if run is None:
        run = 0 if norm <= tol else (1 if norm == norm else 2)
    if not norm == norm:
        norm = math.inf
    return x, it, norm, run


#: the smallest eigenvalue of the scaled tip compliance, relative to its largest, that still counts
#: as stable: the stiff axial direction's eigenvalue is about 1e-6 of the bending ones (and as noisy);
#: a buckled rod's is of order -1e-2 to -1
UNSTABLE_EIG = 1e-4
FD_STEP = 1e-6  # relative step of the central differences of the tip pose along dx/dw


def stability(model: RobotModel, method: str, res: StaticsResult, tensions, f, l,
              backend: str = "python") -> tuple[bool | None, float | None]:
    """Whether a converged equilibrium x is stable, and the smallest eigenvalue of its scaled tip
    compliance relative to the largest.

    The compliance C = d(p_tip / L, theta_tip) / d(f L, l) is the tip's first-order response to
    extra tip loads at x: dx/dw = -J^-1 dF/dw by the implicit function theorem (J the exact Jacobian
    of the balance F at x, dF/dw by central differences, exact for F affine in the tip loads), and the
    tip pose along dx/dw by central differences of the frames. For conservative loads (tendons at
    constant tension, dead tip loads, gravity) C is symmetric, and at a stable equilibrium positive
    definite: a negative eigenvalue is a load direction the tip gives way against, as a column
    beyond its buckling load does. Stable when the symmetric part's smallest eigenvalue is above
    -UNSTABLE_EIG of its largest; (None, None) when J is singular at x (a bifurcation itself).
    Each backend evaluates its own balance, Jacobian and frames (the same generated expressions),
    and both judge by the same arithmetic here."""
    L = model.total_length
    x = np.asarray(res.strains, float)
    f, l = np.asarray(f, float), np.asarray(l, float)
    if backend == "c":
        cs = c_statics(model)

        def jacobian():
            return cs.residual(method, x, tensions, f, l, jacobian=True)[1]

        def balance(ff, ll):
            return cs.residual(method, x, tensions, ff, ll)[0]

        def tip(xx):
            P, R = cs.frames(method, xx, tensions)
            return P[:, -1], R[:, -3:]
    else:
        S = statics_model(model, method)

        def jacobian():
            return np.asarray(S.residual(x, tensions, f, l)[1], float)

        def balance(ff, ll):
            return np.asarray(S.balance(x, tensions, ff, ll)[0], float).ravel()

        def tip(xx):
            P, R = (np.asarray(a, float) for a in S.frames(xx, tensions))
            return P[:, -1], R[:, -3:]

    with np.errstate(all="ignore"):
        J = jacobian()
        p0, R0 = res.disk_positions[-1], res.disk_rotations[-1]

        C = np.zeros((6, 6))
        for k in range(6):
            dw = np.zeros(6)
            dw[k] = 1.0 if k < 3 else L  # one unit of (f L, l)
            plus, minus = balance(f + dw[:3], l + dw[3:]), balance(f - dw[:3], l - dw[3:])
            try:
                dx = -np.linalg.solve(J, 0.5 * (plus - minus))
            except np.linalg.LinAlgError:
                return None, None
            size = float(np.max(np.abs(dx)))
            if not np.isfinite(size):
                return None, None
            if size == 0.0:
                continue
            eps = FD_STEP * max(1.0, float(np.max(np.abs(x)))) / size
            (pa, Ra), (pb, Rb) = tip(x + eps * dx), tip(x - eps * dx)
            dR = (Ra - Rb) @ R0.T / (2 * eps)  # [omega]x, the spatial rotation rate
            C[:3, k] = (pa - pb) / (2 * eps) / L
            C[3:, k] = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        if not np.all(np.isfinite(C)):
            return None, None
        eig = np.linalg.eigvalsh(0.5 * (C + C.T))
    top = float(np.max(np.abs(eig)))
    lowest = float(eig[0]) / top if top > 0 else 0.0
    return bool(lowest > -UNSTABLE_EIG), lowest


def tendon_path_lengths(model: RobotModel, positions, rotations) -> np.ndarray:
    """Each tendon's length along straight segments between consecutive disk holes (base hole
    first) up to its anchor disk, for disk frames (D, 3) and (D, 3, 3)."""
    paths = tendon_paths(model, positions, rotations, model.mechanics.disks_per_section)
    return np.array([float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) for pts in paths])


def pcc_fit(model: RobotModel, end_positions, end_rotations, iterations: int = 30) -> np.ndarray:
    """The bending vectors u whose PCC end-disk poses fit the given ones (each section's end, base
    frame) in least squares: the eq. (10)-weighted pose residual of every section end, by
    Gauss-Newton from each section's own relative rotation."""
    with np.errstate(all="ignore"):  # a failed solve's extreme frames: NaN, never a warning
        return _pcc_fit(model, end_positions, end_rotations, iterations)


def _pcc_fit(model, end_positions, end_rotations, iterations):
    from pcckit.geometry import rotation_to_axis_angle_bending

    fns = model_functions(model)
    n = model.n_sections
    if not (np.all(np.isfinite(end_positions)) and np.all(np.isfinite(end_rotations))):
        return np.full(2 * n, np.nan)  # no shape to fit (a failed solve's frames): null in JSON
    R_prev, u = np.eye(3), np.zeros(2 * n)
    for i in range(n):  # the start: each section's relative rotation as a PCC bend (torsion dropped)
        u[2 * i:2 * i + 2] = rotation_to_axis_angle_bending(R_prev.T @ end_rotations[i])
        R_prev = end_rotations[i]
    target_p = np.asarray(end_positions, float).T
    target_R = np.hstack(list(end_rotations))
    for _ in range(iterations):
        r, J = (np.asarray(a, float) for a in fns.disk_pose_residual(u, target_p, target_R))
        r = r.ravel()
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return np.full(2 * n, np.nan)
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        u = u + step
        if np.max(np.abs(step)) < 1e-13:
            break
    return u


class CStatics:
    """The generated C statics of one model (double). Each thread works on its own
    pcc_statics_work; ``work`` may also be passed to keep a Jacobian factorisation between the
    calls of one user (a simulated plant)."""

    METHOD = {"disks": 0, "cosserat": 1}

    def __init__(self, model: RobotModel, library: Path | None = None):
        """``library``: a statics library built elsewhere (scripts/bench_build.py's reference build),
        checked as the cache's; by default the model's, built on first use."""
        from pcckit.native.cbuild import BuildError, build_statics_library, discard_entry

        self.model = model
        self.path = Path(library) if library is not None else build_statics_library(model)
        L = self.lib = ctypes.CDLL(str(self.path))

        class Settings(ctypes.Structure):
            _fields_ = [("max_iter", ctypes.c_int), ("reuse_jacobian", ctypes.c_int), ("tol", ctypes.c_double)]

        class Info(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("jacobians", ctypes.c_int),
                        ("residual", ctypes.c_double)]

        self.Settings, self.Info = Settings, Info
        dp, vp = ctypes.POINTER(ctypes.c_double), ctypes.c_void_p
        L.pcc_statics_solve.argtypes = [ctypes.c_int, dp, dp, dp, dp, ctypes.POINTER(Settings), vp, ctypes.POINTER(Info)]
        L.pcc_statics_solve_stretch.argtypes = [ctypes.c_int, dp, ctypes.c_double, dp, dp, dp, dp,
                                                ctypes.POINTER(Settings), vp, ctypes.POINTER(Info)]
        L.pcc_statics_frames.argtypes = [ctypes.c_int, dp, dp, dp, dp, vp]
        L.pcc_statics_lengths.argtypes = [ctypes.c_int, dp, dp, dp, dp, vp]
        L.pcc_statics_residual.argtypes = [ctypes.c_int, dp, dp, dp, dp, dp, dp, vp]
        L.pcc_statics_init_work.argtypes = [vp]
        L.pcc_statics_model_hash.restype = ctypes.c_char_p
        L.pcc_statics_work_size.restype = ctypes.c_size_t
        L.pcc_statics_struct_size.restype = ctypes.c_size_t
        L.pcc_statics_struct_size.argtypes = [ctypes.c_int]
        problems = []
        L.pcc_statics_input_limit.restype = ctypes.c_double
        if L.pcc_statics_model_hash().decode() != model.content_sha256:
            problems.append("model hash differs")
        if L.pcc_statics_input_limit() != INPUT_LIMIT:
            problems.append(f"its input limit is {L.pcc_statics_input_limit():g}, not {INPUT_LIMIT:g}")
        for index, struct in ((0, Settings), (1, Info)):
            if L.pcc_statics_struct_size(index) != ctypes.sizeof(struct):
                problems.append(f"{struct.__name__} is {L.pcc_statics_struct_size(index)} bytes in C")
        if problems:
            if library is not None:
                raise BuildError(f"{self.path}: " + "; ".join(problems))
            discard_entry(self.path.parent)
            raise BuildError(f"{self.path}: " + "; ".join(problems) + " (removed; the next use rebuilds it)")
        self.work_size = int(L.pcc_statics_work_size())
        self._local = threading.local()
        self.n_unknowns = {m: statics_model(model, m).n_unknowns for m in STATICS_METHODS}

    def new_work(self):
        work = ctypes.create_string_buffer(self.work_size)
        self.lib.pcc_statics_init_work(work)
        return work

    _work = property(lambda self: thread_work(self))  # this thread's pcc_statics_work

    @staticmethod
    def _ptr(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def solve_raw(self, method: str, tensions, tip_force, tip_moment, x, tol: float = 1e-9, max_iter: int = 50,
                  reuse_jacobian: bool = False, work=None):
        """Solve in place: x (float64, contiguous) in = start, out = solution; returns the Info."""
        settings = self.Settings(int(max_iter), int(bool(reuse_jacobian)), float(tol))
        info = self.Info()
        t = np.ascontiguousarray(tensions, float)
        fv, lv = np.ascontiguousarray(tip_force, float), np.ascontiguousarray(tip_moment, float)
        self.lib.pcc_statics_solve(self.METHOD[method], self._ptr(t), self._ptr(fv), self._ptr(lv), self._ptr(x),
                                   ctypes.byref(settings), work if work is not None else self._work, ctypes.byref(info))
        return info

    def solve_stretch_raw(self, method: str, free_lengths, stiffness: float, tip_force, tip_moment, x, tensions,
                          tol: float = 1e-9, max_iter: int = 50, reuse_jacobian: bool = False, work=None):
        """The shape for tendons that are springs (tension = stiffness * max(0, path length -
        free length)), solved in place for x and the tensions (float64, contiguous); returns the Info."""
        settings = self.Settings(int(max_iter), int(bool(reuse_jacobian)), float(tol))
        info = self.Info()
        fl = np.ascontiguousarray(free_lengths, float)
        fv, lv = np.ascontiguousarray(tip_force, float), np.ascontiguousarray(tip_moment, float)
        self.lib.pcc_statics_solve_stretch(self.METHOD[method], self._ptr(fl), float(stiffness), self._ptr(fv),
                                           self._ptr(lv), self._ptr(x), self._ptr(tensions), ctypes.byref(settings),
                                           work if work is not None else self._work, ctypes.byref(info))
        return info

    def frames(self, method: str, x, tensions, work=None):
        D = statics_model(self.model, method).n_disks
        P, R = np.zeros((D, 3)), np.zeros((3 * D, 3))  # column-major 3 x D and 3 x 3D
        t = np.ascontiguousarray(tensions, float)
        rc = self.lib.pcc_statics_frames(self.METHOD[method], self._ptr(np.ascontiguousarray(x, float)), self._ptr(t),
                                         self._ptr(P), self._ptr(R), work if work is not None else self._work)
        if rc:
            raise RuntimeError(f"pcc_statics_frames failed with status {rc}")
        return P.T, R.T

    def residual(self, method: str, x, tensions, tip_force, tip_moment, jacobian: bool = False, work=None):
        """(F, dF/dx or None) at x for the given loads (pcc_statics_residual)."""
        n = self.n_unknowns[method]
        r, J = np.zeros(n), (np.zeros((n, n)) if jacobian else None)  # J column-major: filled as J^T
        args = [np.ascontiguousarray(a, float) for a in (x, tensions, tip_force, tip_moment)]
        rc = self.lib.pcc_statics_residual(self.METHOD[method], *map(self._ptr, args), self._ptr(r),
                                           self._ptr(J) if jacobian else None, work if work is not None else self._work)
        if rc:
            raise StaticsError(f"pcc_statics_residual failed with status {rc}")
        return r, (J.T.copy() if jacobian else None)

    def lengths(self, method: str, x, tensions, work=None):
        """(tendon path lengths, d lengths / dx) at x."""
        T, n = self.model.n_tendons, self.n_unknowns[method]
        lengths, dl = np.zeros(T), np.zeros((n, T))
        rc = self.lib.pcc_statics_lengths(self.METHOD[method], self._ptr(np.ascontiguousarray(x, float)),
                                          self._ptr(np.ascontiguousarray(tensions, float)), self._ptr(lengths),
                                          self._ptr(dl), work if work is not None else self._work)
        if rc:
            raise RuntimeError(f"pcc_statics_lengths failed with status {rc}")
        return lengths, dl.T

    def solve(self, method, tensions, f, l, x, tol=1e-9, max_iter=50) -> StaticsResult:
        x = np.array(x, float)
        info = self.solve_raw(method, tensions, f, l, x, tol, max_iter)
        if info.status == -1:
            raise InputError(f"the C statics refused the input (beyond +-{INPUT_LIMIT:g}, NaN, infinite or negative)")
        S = statics_model(self.model, method)
        if info.status == -3:  # a generated function failed: an outcome, with no shape to show
            D, n = S.n_disks, self.model.n_sections
            return StaticsResult(False, info.iterations, math.inf, np.full((D, 3), np.nan), np.full((D, 3, 3), np.nan),
                                 x, np.full(2 * n, np.nan), np.full(self.model.n_tendons, np.nan), method, "eval_failed")
        if info.status < 0:
            raise StaticsError(f"the C statics failed (status {info.status}: invalid argument)")
        return _result(self.model, S, method, x, tensions, f, l, info.residual, tol, info.iterations, info.status,
                       frames=self.frames(method, x, tensions), lengths=self.lengths(method, x, tensions)[0])


_c_statics: dict[str, CStatics] = {}
_c_statics_lock = threading.Lock()


def c_statics(model: RobotModel) -> CStatics:
    """The C statics of ``model`` (built on first use), one per model content (as `clib.load`)."""
    with _c_statics_lock:
        out = _c_statics.get(model.content_sha256)
        if out is None:
            out = _c_statics[model.content_sha256] = CStatics(model)
        return out
