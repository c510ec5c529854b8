"""ctypes bindings to the compiled C runtime (runtime/src/pcckit.c + one generated model).

``load(model, precision)`` finds the model's generated C (``generated/<name>`` when it was made
from the same model content, else generates it into the build cache), compiles a shared library
into the cache when missing (needs a C compiler, ``cc`` or ``$CC``; see pcckit.native.cbuild),
checks it when it loads (model hash, real size, struct sizes, input limit) and exposes the C
FK/IK with the same results as the Python solvers.

Thread safety: every call runs on a ``pcc_work`` of its calling thread (ctypes releases the GIL
during the C call), so one ``CLibrary`` may serve any number of threads.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
import threading

import numpy as np

from pcckit.codegen.manifest import C_FUNCTIONS, ESTIMATOR_FUNCTIONS, PREFIX
from pcckit.symbolic.lm_constants import BOUND_SLACK
from pcckit.model import RobotModel
from pcckit.model.limits import INPUT_LIMIT

from pcckit.native.cbuild import BuildError, build_library, c_runtime_dir, discard_entry
from pcckit.results import Solution, nearest_message, unreached_message

RUNTIME_SRC = c_runtime_dir() / "src" / "pcckit.c"
CONTROL_SRC = c_runtime_dir() / "src" / "pcc_control.c"
RUNTIME_INCLUDE = c_runtime_dir() / "include"

STATUS = {0: "ok", 1: "not converged", 2: "nearest reachable", -1: "invalid input", -2: "invalid argument", -3: "evaluation failed"}
PCC_NOT_CONVERGED = 1
PCC_NEAREST = 2
PCC_ERR_ARGUMENT = -2


class CError(RuntimeError):
    """A C call returned an error status (the input was refused or an evaluation failed)."""


def _real(precision: str):
    return ctypes.c_float if precision == "float" else ctypes.c_double


def thread_work(owner):
    """The calling thread's own work memory of ``owner`` (made by its ``new_work()`` on first use,
    kept in its ``_local`` threading.local)."""
    w = getattr(owner._local, "work", None)
    if w is None:
        w = owner._local.work = owner.new_work()
    return w


def fill(buf: np.ndarray, x) -> None:
    """Copy the values of x into buf, which must have as many."""
    x = np.ravel(x)
    if x.size != buf.size:
        raise ValueError(f"expected {buf.size} values, got {x.size}")
    buf[:] = x


class Scratch:
    """Input and output buffers of one solve, with their C pointers made once: the calling
    thread's own (CLibrary._scratch), for the one-solve paths the simulation runs every period."""

    def __init__(self, lib: "CLibrary"):
        nu = lib.nu
        self.work = thread_work(lib)  # the thread's work memory, as every other call on it uses
        self.p, self.R, self.u0, self.u, self.imu = (np.zeros(n, lib.dtype) for n in (3, 9, nu, nu, nu))
        self.p_ptr, self.R_ptr, self.u0_ptr, self.u_ptr, self.imu_ptr = (
            lib._ptr(a) for a in (self.p, self.R, self.u0, self.u, self.imu))
        self.info = lib.Info()
        self.info_ref = ctypes.byref(self.info)
        M = lib.model.n_tendons
        self.mu, self.tp, self.tR, self.lengths = (np.zeros(n, lib.dtype) for n in (nu, 3, 9, M))
        self.maps_ptrs = tuple(lib._ptr(a) for a in (self.mu, self.tp, self.tR, self.lengths))


class CLibrary:
    """The compiled C FK/IK for one model and precision."""

    def __init__(self, model: RobotModel, precision: str = "double", estimator: bool = False):
        self.model = model
        self.precision = precision
        self.estimator = estimator
        self.real = _real(precision)
        self.dtype = np.float32 if precision == "float" else np.float64
        self.path = build_library(model, precision, estimator)
        self.lib = ctypes.CDLL(str(self.path))
        real = self.real

        class Settings(ctypes.Structure):
            _fields_ = [("algorithm", ctypes.c_int), ("max_iter", ctypes.c_int), ("max_restarts", ctypes.c_int),
                        ("paper_max_iter", ctypes.c_int), ("fk_max_iter", ctypes.c_int), ("max_total_iter", ctypes.c_int),
                        ("position_tol", real),
                        ("orientation_tol", real), ("fk_tol", real), ("lambda_init", real)]

        class Info(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("restarts", ctypes.c_int),
                        ("position_error", real), ("orientation_error", real), ("residual", real),
                        ("beyond_bounds", ctypes.c_int), ("stationarity", real)]

        self.Settings, self.Info = Settings, Info
        ctype_format = {ctypes.c_int: np.intc, ctypes.c_double: np.float64, ctypes.c_float: np.float32}
        self._info_dtype = np.dtype({"names": [f for f, _ in Info._fields_],
                                     "formats": [ctype_format[t] for _, t in Info._fields_],
                                     "offsets": [getattr(Info, f).offset for f, _ in Info._fields_],
                                     "itemsize": ctypes.sizeof(Info)})
        _declare(self.lib, real)
        self._check_abi(model)
        self._model_ptr = ctypes.c_void_p(self.lib.pcc_default_model())
        self.work_size = int(self.lib.pcc_work_size())
        self._local = threading.local()
        self.settings = Settings()
        self.lib.pcc_default_settings(ctypes.byref(self.settings))
        self.nu = model.n_config
        self._shape_cache: dict = {}
        self._qp_lock = threading.Lock()
        self._qp_free: list[ctypes.CDLL] = [self.lib]

    def _check_abi(self, model):
        """The loaded library is the one for this model, with the layouts these bindings assume."""
        L = self.lib
        problems = []
        got = L.pcc_model_hash().decode()
        if got != model.content_sha256:
            problems.append(f"model hash {got[:16]} is not {model.content_sha256[:16]}")
        if L.pcc_real_size() != ctypes.sizeof(self.real):
            problems.append("real size mismatch")
        if float(L.pcc_input_limit()) != float(self.real(INPUT_LIMIT).value):
            problems.append(f"input limit {L.pcc_input_limit()} is not {INPUT_LIMIT}")
        for index, struct in ((0, self.Settings), (1, self.Info)):
            if L.pcc_struct_size(index) != ctypes.sizeof(struct):
                problems.append(f"{struct.__name__} is {L.pcc_struct_size(index)} bytes in C, "
                                f"{ctypes.sizeof(struct)} here")
        if problems:  # the marker lied: drop the entry so that the next use rebuilds it
            discard_entry(self.path.parent)
            raise BuildError(f"{self.path}: " + "; ".join(problems) + " (removed; the next use rebuilds it)")

    def check_struct(self, index: int, struct) -> None:
        """Fail when ``struct`` (ctypes) does not have the size of C struct ``index`` (pcc_struct_size)."""
        size = self.lib.pcc_struct_size(index)
        if size != ctypes.sizeof(struct):
            raise BuildError(f"{self.path}: {struct.__name__} is {size} bytes in C, {ctypes.sizeof(struct)} here")

    # -- memory --
    def new_work(self):
        """A fresh pcc_work (caller-owned work memory for one thread or one object)."""
        return ctypes.create_string_buffer(self.work_size)

    _work = property(lambda self: thread_work(self))

    def _scratch(self) -> Scratch:
        """The calling thread's Scratch (made on first use)."""
        sc = getattr(self._local, "scratch", None)
        if sc is None:
            sc = self._local.scratch = Scratch(self)
        return sc

    def acquire_qp(self) -> ctypes.CDLL:
        """A loaded copy of this library whose OSQP workspace (static in C) no one else uses."""
        with self._qp_lock:
            if self._qp_free:
                return self._qp_free.pop()
        folder = tempfile.mkdtemp(prefix="pcckit-qp-")
        try:  # a private copy: dlopen shares one image (and its statics) per file
            copy = os.path.join(folder, "libpcckit-qp.so")
            shutil.copyfile(self.path, copy)
            handle = ctypes.CDLL(copy)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        _declare(handle, self.real)
        return handle

    def release_qp(self, handle: ctypes.CDLL) -> None:
        with self._qp_lock:
            self._qp_free.append(handle)

    # -- helpers --
    def _arr(self, x, n=None):
        a = np.ascontiguousarray(np.asarray(x, dtype=self.dtype).ravel())
        if n is not None and a.size != n:
            raise ValueError(f"expected {n} values, got {a.size}")
        return a

    def _ptr(self, a):
        return a.ctypes.data_as(ctypes.POINTER(self.real)) if a is not None else None

    def _settings(self, algorithm=0, **kw):
        s = self.Settings()
        ctypes.pointer(s)[0] = self.settings
        s.algorithm = algorithm
        for k, v in kw.items():
            if not hasattr(s, k):
                raise TypeError(f"unknown C setting {k!r}")
            setattr(s, k, v)
        return s

    def maps(self, u, work=None):
        """Tip position, tip rotation and tendon lengths of u, from the C maps (on the calling
        thread's buffers unless ``work`` is given)."""
        if work is not None:
            p, R, lengths = self.maps_batch(self._arr(u, self.nu), work)
            return p[0], R[0], lengths[0]
        sc = self._scratch()
        fill(sc.mu, u)
        st = self.lib.pcc_maps_batch(sc.work, 1, *sc.maps_ptrs)
        if st:
            raise CError(f"C maps: status {STATUS.get(st, st)}")
        return sc.tp.astype(float), sc.tR.astype(float).reshape(3, 3).T, sc.lengths.astype(float)

    def maps_batch(self, U, work=None):
        """Tip positions (N, 3), rotations (N, 3, 3) and tendon lengths (N, M) of configurations U (N, 2n)."""
        U = np.asarray(U, dtype=float).reshape(-1, self.nu)
        n, M = len(U), self.model.n_tendons
        u = self._arr(U)
        tp, tR, lengths = np.zeros(3 * n, self.dtype), np.zeros(9 * n, self.dtype), np.zeros(M * n, self.dtype)
        st = self.lib.pcc_maps_batch(work if work is not None else self._work, n, self._ptr(u), self._ptr(tp),
                                     self._ptr(tR), self._ptr(lengths))
        if st:
            raise CError(f"C maps: status {STATUS.get(st, st)}")
        return (tp.astype(float).reshape(n, 3), tR.astype(float).reshape(n, 3, 3).transpose(0, 2, 1),
                lengths.astype(float).reshape(n, M))

    def _c_settings(self, solver, settings):
        """C settings from an IKSettings, a dict of C setting names, or None (the defaults)."""
        from dataclasses import asdict, is_dataclass

        kw = asdict(settings) if is_dataclass(settings) else dict(settings or {})
        return self._settings(1 if solver == "paper-gd" else 0, **kw)

    def _run_parts(self, n, parts, body, work=None):
        """body(work, start, count) for each slice of the rows, in parallel threads (with ``work``,
        one call on the caller's pcc_work)."""
        from pcckit.native.parallel import parallel as _parallel

        if work is not None:
            return body(work, 0, n)

        def run(sl):  # each slice on work memory of its own
            body(self.new_work(), sl.start, sl.stop - sl.start)

        _parallel(run, parts or [slice(0, n)])

    def _ptr_at(self, a, offset):
        return ctypes.cast(a.ctypes.data + offset * a.itemsize, ctypes.POINTER(self.real))

    def _outputs(self, n):
        """Output buffers of n solves in C layout: u, tip positions, tip rotations, tendon lengths, and
        the pcc_info rows as a numpy structured array. The solvers and the maps write every row of
        them (uninitialised until then: no pass over memory the C overwrites); a pcc_info row the
        C did not write says "invalid argument"."""
        M = self.model.n_tendons
        infos = np.zeros(n, self._info_dtype)
        infos["status"] = PCC_ERR_ARGUMENT
        return (np.empty(n * self.nu, self.dtype), np.empty(3 * n, self.dtype), np.empty(9 * n, self.dtype),
                np.empty(M * n, self.dtype), infos)

    def _info_at(self, infos, a):
        return ctypes.cast(infos.ctypes.data + a * infos.itemsize, ctypes.POINTER(self.Info))

    def _maps_at(self, work, a, k, u, tp, tR, lengths):
        """Tip poses and tendon lengths of rows a .. a + k of u, into the same rows of the outputs."""
        st = self.lib.pcc_maps_batch(work, k, self._ptr_at(u, self.nu * a), self._ptr_at(tp, 3 * a),
                                     self._ptr_at(tR, 9 * a), self._ptr_at(lengths, self.model.n_tendons * a))
        if st:
            raise CError(f"C maps: status {STATUS.get(st, st)}")

    def solve_ik_arrays(self, P, Rd, u0, solver="lm", settings=None, parts=None, work=None, quaternions=None):
        """IK of the rows P (N, 3) and Rd (N, 3, 3), or ``quaternions`` (N, 4) (turned into
        rotations per part, in the parts' threads), or neither (position only), from u0 (or
        straight): a BatchResult."""
        from pcckit.results import BatchResult
        from pcckit.geometry import quaternions_to_rotations, rotation_angles

        n, nu, M = len(P), self.nu, self.model.n_tendons
        double = self.dtype == np.float64
        s = self._c_settings(solver, settings)
        p = self._arr(P)
        Q = None if quaternions is None else np.ascontiguousarray(quaternions, dtype=float)
        Rd_f = None  # float only: the targets' rotations in double, for the numpy error check
        if Q is not None:
            R = np.empty(9 * n, self.dtype)
            if not double:
                Rd_f = np.empty((n, 3, 3))
        else:
            R = None if Rd is None else self._arr(np.asarray(Rd).transpose(0, 2, 1))  # column-major per matrix
            if Rd is not None and not double:
                Rd_f = np.asarray(Rd, float)
        pose = R is not None
        per_row = u0 is not None and np.ndim(u0) == 2  # (n, nu): one start per row
        start = None if u0 is None else self._arr(u0, nu * n if per_row else nu)
        u, tp, tR, lengths, infos = self._outputs(n)

        def body(work, a, k):
            if Q is not None:
                if double:  # in C, without the GIL, into the C buffer (column-major)
                    self.lib.pcc_quaternions_to_rotations(k, self._ptr_at(Q, 4 * a), self._ptr_at(R, 9 * a))
                else:
                    Rd_f[a:a + k] = quaternions_to_rotations(Q[a:a + k])
                    R[9 * a:9 * (a + k)] = Rd_f[a:a + k].transpose(0, 2, 1).ravel()
            if start is None:
                self.lib.pcc_ik_solve_batch(self._model_ptr, ctypes.byref(s), work, k, self._ptr_at(p, 3 * a),
                                            None if R is None else self._ptr_at(R, 9 * a), self._ptr_at(u, nu * a),
                                            self._info_at(infos, a))
            else:
                for j in range(a, a + k):
                    self.lib.pcc_ik_solve(self._model_ptr, ctypes.byref(s), work, self._ptr_at(p, 3 * j),
                                          None if R is None else self._ptr_at(R, 9 * j),
                                          self._ptr_at(start, nu * j) if per_row else self._ptr(start),
                                          self._ptr_at(u, nu * j), self._info_at(infos, j))
            self._maps_at(work, a, k, u, tp, tR, lengths)
            # the errors recomputed from the C maps' poses, per part: in C for double (without the
            # GIL), in numpy from the float32 poses for float
            rows = slice(a, a + k)
            if double:
                self.lib.pcc_pose_errors_batch(k, self._ptr_at(tp, 3 * a), self._ptr_at(tR, 9 * a), self._ptr_at(p, 3 * a),
                                               self._ptr_at(R, 9 * a) if pose else None, self._ptr_at(perr, a),
                                               self._ptr_at(oerr, a) if pose else None)
                return
            tip_p[rows] = tp[3 * a:3 * (a + k)].astype(float).reshape(k, 3)
            tip_R[rows] = tR[9 * a:9 * (a + k)].astype(float).reshape(k, 3, 3).transpose(0, 2, 1)
            perr[rows] = np.sqrt(np.sum((tip_p[rows] - P_f[rows]) ** 2, axis=1))
            if pose:
                oerr[rows] = rotation_angles(tip_R[rows], Rd_f[rows])

        perr, oerr = np.empty(n), np.full(n, np.nan)
        if double:  # views of the C layout (rotations column-major)
            tip_p, tip_R, P_f = tp.reshape(n, 3), tR.reshape(n, 3, 3).transpose(0, 2, 1), None
        else:
            tip_p, tip_R, P_f = np.empty((n, 3)), np.empty((n, 3, 3)), np.asarray(P, float)
        self._run_parts(n, parts, body, work)
        status = infos["status"].astype(int)
        # converged only when the recomputed errors meet the tolerances (the C verdict is checked)
        slack = 1 + (1e-6 if self.precision == "double" else 1e-2)
        floor = 0.0 if self.precision == "double" else 4 * float(np.finfo(np.float32).eps) * (
            1 + np.max(np.abs(tip_p), axis=1))
        ok = perr <= s.position_tol * slack + floor
        if pose:
            ok &= oerr <= s.orientation_tol * slack + 4 * floor
        converged = (status == 0) & ok
        kappa = infos["stationarity"].astype(float)
        outcome = np.where(converged, "solved", np.where(status == PCC_NEAREST, "nearest", "failed")).tolist()
        messages = [""] * n  # filled for the rows that did not converge only
        for i in np.flatnonzero(~converged).tolist():
            st = int(status[i])
            if st == PCC_NEAREST:
                messages[i] = nearest_message(float(perr[i]), float(oerr[i]) if pose else None, float(kappa[i]),
                                              self.model.total_length, P[i], s.position_tol)
            elif st == PCC_NOT_CONVERGED:
                messages[i] = unreached_message(self.model.total_length, P[i], s.position_tol)
            elif st:
                messages[i] = f"C status: {STATUS.get(st, st)}"
            else:
                messages[i] = "the C solver's result failed the recomputed tolerance check"
        kappa[converged] = np.nan
        return BatchResult(kind="ik", solver=f"{solver} (C {self.precision})", converged=converged, status=status,
                           iterations=infos["iterations"].astype(int), restarts=infos["restarts"].astype(int),
                           u=u.astype(float, copy=False).reshape(n, nu), position_error=perr, orientation_error=oerr,
                           residual=infos["residual"].astype(float),
                           tendon_lengths=lengths.astype(float, copy=False).reshape(n, M),
                           tip_position=tip_p, tip_rotation=tip_R, messages=messages, outcome=outcome,
                           stationarity=kappa)

    def solve_fk_arrays(self, A, solver="exact", tol=None, parts=None, settings=None):
        """FK of single readings A (N, 2n): a BatchResult."""
        n, nu = len(A), self.nu
        kw = dict(settings or {})
        if tol is not None:
            kw["fk_tol"] = tol
        s = self._settings(1 if solver == "paper-gd" else 0, **kw)
        imu = self._arr(A)
        u, tp, tR, lengths, infos = self._outputs(n)
        beyond = np.empty((n, self.model.n_sections), bool)

        def body(work, a, k):
            self.lib.pcc_fk_solve_batch(self._model_ptr, ctypes.byref(s), work, k, self._ptr_at(imu, nu * a),
                                        self._ptr_at(u, nu * a), self._info_at(infos, a))
            self._maps_at(work, a, k, u, tp, tR, lengths)
            beyond[a:a + k] = self._beyond(u[nu * a:nu * (a + k)].astype(float, copy=False).reshape(k, nu))

        self._run_parts(n, parts, body)
        return self._fk_result(solver, infos, u, tp, tR, lengths, n, beyond)

    def _beyond(self, u):
        """(k, n) bool: the sections of the rows of u (k, 2n, double) that bend beyond max_bending
        (per slice, in the slices' threads: numpy's loops release the GIL)."""
        from pcckit.results import beyond_bounds_rows

        return beyond_bounds_rows(self.model, u, BOUND_SLACK[self.precision])  # PCC_BOUND_SLACK in C

    def _fk_result(self, solver, info, u, tp, tR, lengths, n, beyond=None):
        from pcckit.results import BatchResult

        nu, M = self.nu, self.model.n_tendons
        status = info["status"].astype(int)
        uu = u.astype(float, copy=False).reshape(n, nu)
        if beyond is None:
            beyond = self._beyond(uu)
        converged = (status == 0) & ~beyond.any(axis=1)
        messages = [""] * n  # filled for the rows that did not converge only
        for i in np.flatnonzero(~converged).tolist():
            st, row = int(status[i]), beyond[i]
            messages[i] = (f"sections {', '.join(str(k + 1) for k in np.flatnonzero(row).tolist())} bend beyond max_bending"
                           if row.any() else f"C status: {STATUS.get(st, st)}")
        return BatchResult(kind="fk", solver=f"{solver} (C {self.precision})", converged=converged, status=status,
                           iterations=info["iterations"].astype(int), restarts=info["restarts"].astype(int), u=uu,
                           position_error=np.full(n, np.nan), orientation_error=info["orientation_error"].astype(float),
                           residual=info["residual"].astype(float),
                           tendon_lengths=lengths.astype(float, copy=False).reshape(n, M),
                           tip_position=tp.astype(float, copy=False).reshape(n, 3),
                           tip_rotation=tR.astype(float, copy=False).reshape(n, 3, 3).transpose(0, 2, 1),
                           messages=messages,
                           beyond_max_bending=beyond)

    # -- solvers on Target objects and reading lists --
    def _rows_of(self, res, errors):
        out = []
        for i in range(len(res)):
            if res.status[i] < 0:
                exc = CError(f"C {res.kind.upper()}: {STATUS.get(int(res.status[i]), int(res.status[i]))}")
                if errors != "return":
                    raise exc
                out.append(exc)
            else:
                out.append(res.solution(i))
        return out

    def ik_batch(self, targets, solver="lm", start=None, errors="raise", **settings) -> list[Solution]:
        """Solve every target (6-DOF and position-only ones in one C call each), each from ``start``
        (straight when None); results in the order of ``targets``. With ``errors="return"`` an
        item the C refuses is a CError in the list instead of raising."""
        targets = list(targets)
        out: list = [None] * len(targets)
        for with_R in (True, False):
            idx = [i for i, t in enumerate(targets) if (t.rotation is not None) == with_R]
            if not idx:
                continue
            P = np.array([targets[i].position for i in idx], float).reshape(len(idx), 3)
            Rd = np.array([targets[i].rotation for i in idx], float).reshape(len(idx), 3, 3) if with_R else None
            res = self.solve_ik_arrays(P, Rd, start, solver, settings)
            for i, sol in zip(idx, self._rows_of(res, errors)):
                out[i] = sol
        return out

    def ik(self, target, solver="lm", start=None, work=None, **settings) -> Solution:
        if work is None:
            return self.ik_batch([target], solver, start, **settings)[0]
        P = np.asarray(target.position, float).reshape(1, 3)
        Rd = None if target.rotation is None else np.asarray(target.rotation, float).reshape(1, 3, 3)
        return self._rows_of(self.solve_ik_arrays(P, Rd, start, solver, settings, work=work), "raise")[0]

    def fk_batch(self, readings, solver="exact", errors="raise", **settings) -> list[Solution]:
        """One solve per item: a single reading (2N values) or several readings of one
        configuration (K x 2N), fitted jointly. ``errors`` as for ``ik_batch``."""
        readings = [np.asarray(r, dtype=float).reshape(-1, self.nu) for r in readings]
        out: list = [None] * len(readings)
        single = [i for i, r in enumerate(readings) if len(r) == 1]
        if single:
            res = self.solve_fk_arrays(np.array([readings[i][0] for i in single]).reshape(-1, self.nu), solver,
                                       settings=settings)
            for i, sol in zip(single, self._rows_of(res, errors)):
                out[i] = sol
        s = self._settings(1 if solver == "paper-gd" else 0, **settings)
        for i, r in enumerate(readings):
            if out[i] is not None:
                continue
            work = self._work
            imu = self._arr(r)
            u, tp, tR, lengths, info = self._outputs(1)
            self.lib.pcc_fk_solve_readings(self._model_ptr, ctypes.byref(s), work, len(r), self._ptr(imu),
                                           self._ptr(u), self._info_at(info, 0))
            self._maps_at(work, 0, 1, u, tp, tR, lengths)
            res = self._fk_result(solver, info, u, tp, tR, lengths, 1)
            out[i] = self._rows_of(res, errors)[0]
        return out

    def fk(self, imu, solver="exact", **settings) -> Solution:
        return self.fk_batch([imu], solver, **settings)[0]

    def ik_raw(self, position, rotation, start, settings=None):
        """One IK solve from ``start`` (warm start), no result object: (status, u, iterations)."""
        sc = self._scratch()
        fill(sc.p, position)
        if rotation is not None:
            fill(sc.R, np.asarray(rotation).ravel(order="F"))
        fill(sc.u0, start)
        st = self.lib.pcc_ik_solve(self._model_ptr, ctypes.byref(settings or self.settings), sc.work, sc.p_ptr,
                                   None if rotation is None else sc.R_ptr, sc.u0_ptr, sc.u_ptr, sc.info_ref)
        return st, sc.u.astype(float), sc.info.iterations

    def fk_raw(self, imu, settings=None):
        """One FK solve, no result object: (status, u)."""
        sc = self._scratch()
        fill(sc.imu, imu)
        st = self.lib.pcc_fk_solve(self._model_ptr, ctypes.byref(settings or self.settings), sc.work, sc.imu_ptr,
                                   sc.u_ptr, sc.info_ref)
        return st, sc.u.astype(float)

    def status_of_ik(self, position, rotation=None):
        """Raw C status and info for one IK call (for input-validation tests)."""
        p = self._arr(position)
        R = None if rotation is None else self._arr(np.asarray(rotation).ravel(order="F"))
        u = np.full(self.nu, 7.0, dtype=self.dtype)
        info = self.Info()
        st = self.lib.pcc_ik_solve(self._model_ptr, ctypes.byref(self.settings), self._work, self._ptr(p), self._ptr(R),
                                   None, self._ptr(u), ctypes.byref(info))
        return st, u, info

    def status_of_fk(self, imu):
        a = self._arr(imu)
        u = np.full(self.nu, 7.0, dtype=self.dtype)
        info = self.Info()
        st = self.lib.pcc_fk_solve(self._model_ptr, ctypes.byref(self.settings), self._work, self._ptr(a),
                                   self._ptr(u), ctypes.byref(info))
        return st, u, info

    def shapes(self, name: str) -> tuple[list, list]:
        """(input shapes, output shapes) of a generated function, read from the library's own
        CasADi sparsity tables (casadi_int is int in pcckit's generated C)."""
        if name not in self._shape_cache:
            def table(kind):
                count = getattr(self.lib, f"{PREFIX}{name}_n_{kind}")
                count.restype = ctypes.c_int
                sparsity = getattr(self.lib, f"{PREFIX}{name}_sparsity_{kind}")
                sparsity.restype, sparsity.argtypes = ctypes.POINTER(ctypes.c_int), [ctypes.c_int]
                return [tuple(sparsity(i)[:2]) for i in range(count())]  # (rows, columns) lead the table

            self._shape_cache[name] = (table("in"), table("out"))
        return self._shape_cache[name]

    def evaluate(self, name: str, *inputs):
        """Evaluate a generated function by name; dense outputs shaped as in CasADi."""
        index = (C_FUNCTIONS + ESTIMATOR_FUNCTIONS).index(name)  # enum pcc_function's order
        ins, outs = self.shapes(name)
        arrays = [self._arr(np.asarray(x, dtype=float).ravel(order="F"), a * b) for x, (a, b) in zip(inputs, ins)]
        results = [np.zeros(a * b, dtype=self.dtype) for a, b in outs]
        InArr = ctypes.POINTER(self.real) * len(arrays)
        OutArr = ctypes.POINTER(self.real) * len(results)
        st = self.lib.pcc_function_eval(self._work, index, InArr(*[self._ptr(a) for a in arrays]),
                                        OutArr(*[self._ptr(r) for r in results]))
        if st:
            raise CError(f"{name}: C status {st}")
        return [r.astype(float).reshape((a, b), order="F") for r, (a, b) in zip(results, outs)]


def _declare(L: ctypes.CDLL, real) -> None:
    """Return types of the C entry points that do not return int."""
    L.pcc_default_model.restype = ctypes.c_void_p
    L.pcc_work_size.restype = ctypes.c_ulong
    L.pcc_model_hash.restype = ctypes.c_char_p
    L.pcc_model_name.restype = ctypes.c_char_p
    L.pcc_input_limit.restype = real
    L.pcc_struct_size.restype = ctypes.c_long
    L.pcc_struct_size.argtypes = [ctypes.c_int]


_load_lock = threading.Lock()
_loaded: dict[tuple[str, str], CLibrary] = {}


def load(model: RobotModel, precision: str = "double", estimator: bool = False) -> CLibrary:
    """The compiled library for a model and precision, loaded once per process (thread-safe).

    Keyed on the model's content hash, as the build cache is: models of equal content loaded
    from different files share one library and one pool of OSQP workspaces; models that differ
    in anything the generated C depends on never do."""
    key = (model.content_sha256, precision, bool(estimator))
    with _load_lock:
        lib = _loaded.get(key)
        if lib is None:
            lib = _loaded[key] = CLibrary(model, precision, estimator)
        return lib
