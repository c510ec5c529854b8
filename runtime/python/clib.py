"""ctypes bindings to the compiled C runtime (runtime/src/pcckit.c + one generated model).

``load(model, precision)`` finds the model's generated C (``generated/<name>`` when it was made
from the same model content, else generates it into the build cache), compiles a shared library
into the cache when missing (needs a C compiler, ``cc`` or ``$CC``; see pcckit.runtime.cbuild),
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
from functools import lru_cache

import numpy as np

from pcckit.codegen.generate import C_FUNCTIONS, c_functions
from pcckit.symbolic import RobotModel
from pcckit.symbolic.limits import INPUT_LIMIT

from .cbuild import BuildError, build_library, c_runtime_dir, cache_dir, discard_entry, generated_dir  # noqa: F401
from .results import Solution

RUNTIME_SRC = c_runtime_dir() / "src" / "pcckit.c"
CONTROL_SRC = c_runtime_dir() / "src" / "pcc_control.c"
RUNTIME_INCLUDE = c_runtime_dir() / "include"

STATUS = {0: "ok", 1: "not converged", -1: "invalid input", -2: "invalid argument", -3: "evaluation failed"}


class CError(RuntimeError):
    """A C call returned an error status (the input was refused or an evaluation failed)."""


def _real(precision: str):
    return ctypes.c_float if precision == "float" else ctypes.c_double


class CLibrary:
    """The compiled C FK/IK for one model and precision."""

    def __init__(self, model: RobotModel, precision: str = "double"):
        self.model = model
        self.precision = precision
        self.real = _real(precision)
        self.dtype = np.float32 if precision == "float" else np.float64
        self.path = build_library(model, precision)
        self.lib = ctypes.CDLL(str(self.path))
        real = self.real

        class Settings(ctypes.Structure):
            _fields_ = [("algorithm", ctypes.c_int), ("max_iter", ctypes.c_int), ("max_restarts", ctypes.c_int),
                        ("paper_max_iter", ctypes.c_int), ("fk_max_iter", ctypes.c_int), ("position_tol", real),
                        ("orientation_tol", real), ("fk_tol", real), ("lambda_init", real)]

        class Info(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("restarts", ctypes.c_int),
                        ("position_error", real), ("orientation_error", real), ("residual", real),
                        ("beyond_bounds", ctypes.c_int)]

        self.Settings, self.Info = Settings, Info
        _declare(self.lib, real)
        self._check_abi(model)
        self._model_ptr = ctypes.c_void_p(self.lib.pcc_default_model())
        self.work_size = int(self.lib.pcc_work_size())
        self._local = threading.local()
        self.settings = Settings()
        self.lib.pcc_default_settings(ctypes.byref(self.settings))
        self.nu = model.n_config
        self._shapes = {f.name()[len("pccgen_"):]: ([f.size_in(i) for i in range(f.n_in())],
                                                     [f.size_out(i) for i in range(f.n_out())])
                        for f in c_functions(model)}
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

    @property
    def _work(self):
        """This thread's pcc_work."""
        w = getattr(self._local, "work", None)
        if w is None:
            w = self._local.work = self.new_work()
        return w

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
        """Tip position, tip rotation and tendon lengths of u, from the C maps."""
        w = work if work is not None else self._work
        ua = self._arr(u, self.nu)
        p, R = np.zeros(3, self.dtype), np.zeros(9, self.dtype)
        lengths = np.zeros(self.model.n_tendons, self.dtype)
        st = self.lib.pcc_tip_pose(w, self._ptr(ua), self._ptr(p), self._ptr(R)) or \
            self.lib.pcc_tendon_lengths(w, self._ptr(ua), self._ptr(lengths))
        if st:
            raise CError(f"C maps: status {STATUS.get(st, st)}")
        return p.astype(float), R.astype(float).reshape(3, 3, order="F"), lengths.astype(float)

    def _solution(self, kind, solver, u, info, target=None, settings=None, work=None) -> Solution:
        from .geometry import rotation_angle_between

        if info.status < 0:
            raise CError(f"C {kind.upper()}: {STATUS.get(info.status, info.status)}")
        u = np.asarray(u, dtype=float)
        p, R, lengths = self.maps(u, work)
        s = settings or self.settings
        message = "" if info.status == 0 else f"C status: {STATUS.get(info.status, info.status)}"
        converged = info.status == 0
        extra = {}
        if kind == "ik":  # recomputed from the tip pose, and checked against the C verdict
            pos_only = target.rotation is None
            perr = float(np.linalg.norm(p - target.position))
            oerr = None if pos_only else rotation_angle_between(R, target.rotation)
            slack = 1 + (1e-6 if self.precision == "double" else 1e-2)
            floor = 0.0 if self.precision == "double" else 4 * float(np.finfo(np.float32).eps) * (1 + np.abs(p).max())
            if converged and (perr > s.position_tol * slack + floor or
                              (oerr is not None and oerr > s.orientation_tol * slack + 4 * floor)):
                converged = False
                message = "the C solver's result failed the recomputed tolerance check"
        else:
            perr, oerr = None, float(info.orientation_error)
            beyond = self.model_beyond_bounds(u)
            extra["beyond_max_bending"] = beyond
            if beyond:
                converged = False
                message = f"sections {', '.join(map(str, beyond))} bend beyond max_bending"
        return Solution(
            kind=kind, solver=f"{solver} (C {self.precision})", converged=converged,
            iterations=int(info.iterations), u=u, position_error=perr, orientation_error=oerr,
            tendon_lengths=lengths, tip_position=p, tip_rotation=R,
            residual=float(info.residual), restarts=int(info.restarts), message=message, extra=extra,
        )

    def model_beyond_bounds(self, u) -> list[int]:
        from .fk import beyond_bounds

        return beyond_bounds(self.model, u, 1e-6 if self.precision == "double" else 1e-4)  # BOUND_SLACK in C

    # -- solvers --
    def _result(self, errors, *args):
        """A Solution, or (errors="return") the CError of an item the C refused."""
        try:
            return self._solution(*args)
        except CError as exc:
            if errors == "return":
                return exc
            raise

    def ik_batch(self, targets, solver="lm", start=None, errors="raise", **settings) -> list[Solution]:
        """Solve every target in one C call per kind (6-DOF, position-only), each from ``start``
        (straight when None); results in the order of ``targets``. With ``errors="return"`` an
        item the C refuses is a CError in the list instead of raising."""
        targets = list(targets)
        alg = 1 if solver == "paper-gd" else 0
        s = self._settings(alg, **settings)
        work = self.new_work()
        u0 = None if start is None else self._arr(start, self.nu)
        out: list = [None] * len(targets)
        pose_idx = [i for i, t in enumerate(targets) if t.rotation is not None]
        pos_idx = [i for i, t in enumerate(targets) if t.rotation is None]
        for idx, with_R in ((pose_idx, True), (pos_idx, False)):
            if not idx:
                continue
            k = len(idx)
            p = self._arr([targets[i].position for i in idx], 3 * k)
            R = self._arr([targets[i].rotation.ravel(order="F") for i in idx]) if with_R else None
            u = np.zeros(self.nu * k, dtype=self.dtype)
            inf = (self.Info * k)()
            if u0 is None:
                self.lib.pcc_ik_solve_batch(self._model_ptr, ctypes.byref(s), work, k, self._ptr(p), self._ptr(R),
                                            self._ptr(u), inf)
            else:
                for j in range(k):
                    self.lib.pcc_ik_solve(self._model_ptr, ctypes.byref(s), work, self._ptr(p[3 * j:]),
                                          self._ptr(R[9 * j:]) if with_R else None, self._ptr(u0),
                                          self._ptr(u[self.nu * j:]), ctypes.byref(inf[j]))
            for j, i in enumerate(idx):
                out[i] = self._result(errors, "ik", solver, u[self.nu * j: self.nu * (j + 1)], inf[j], targets[i], s,
                                      work)
        return out

    def ik(self, target, solver="lm", start=None, **settings) -> Solution:
        return self.ik_batch([target], solver, start, **settings)[0]

    def fk_batch(self, readings, solver="exact", errors="raise", **settings) -> list[Solution]:
        """One solve per item: a single reading (2N values) or several readings of one
        configuration (K x 2N), fitted jointly. ``errors`` as for ``ik_batch``."""
        readings = [np.asarray(r, dtype=float).reshape(-1, self.nu) for r in readings]
        s = self._settings(1 if solver == "paper-gd" else 0, **settings)
        work = self.new_work()
        out: list = [None] * len(readings)
        single = [i for i, r in enumerate(readings) if len(r) == 1]
        if single:
            m = len(single)
            imu = self._arr([readings[i] for i in single], self.nu * m)
            u = np.zeros(self.nu * m, dtype=self.dtype)
            infos = (self.Info * m)()
            self.lib.pcc_fk_solve_batch(self._model_ptr, ctypes.byref(s), work, m, self._ptr(imu), self._ptr(u), infos)
            for j, i in enumerate(single):
                out[i] = self._result(errors, "fk", solver, u[self.nu * j: self.nu * (j + 1)], infos[j], None, s, work)
        for i, r in enumerate(readings):
            if out[i] is None:
                imu = self._arr(r)
                u = np.zeros(self.nu, dtype=self.dtype)
                info = self.Info()
                self.lib.pcc_fk_solve_readings(self._model_ptr, ctypes.byref(s), work, len(r), self._ptr(imu),
                                               self._ptr(u), ctypes.byref(info))
                out[i] = self._result(errors, "fk", solver, u, info, None, s, work)
        return out

    def fk(self, imu, solver="exact", **settings) -> Solution:
        return self.fk_batch([imu], solver, **settings)[0]

    def ik_raw(self, position, rotation, start, settings=None):
        """One IK solve from ``start`` (warm start), no result object: (status, u, iterations)."""
        p = self._arr(position, 3)
        R = None if rotation is None else self._arr(np.asarray(rotation).ravel(order="F"), 9)
        u0 = self._arr(start, self.nu)
        u = np.zeros(self.nu, dtype=self.dtype)
        info = self.Info()
        st = self.lib.pcc_ik_solve(self._model_ptr, ctypes.byref(settings or self.settings), self._work, self._ptr(p),
                                   self._ptr(R), self._ptr(u0), self._ptr(u), ctypes.byref(info))
        return st, u.astype(float), info.iterations

    def fk_raw(self, imu, settings=None):
        """One FK solve, no result object: (status, u)."""
        a = self._arr(imu, self.nu)
        u = np.zeros(self.nu, dtype=self.dtype)
        info = self.Info()
        st = self.lib.pcc_fk_solve(self._model_ptr, ctypes.byref(settings or self.settings), self._work, self._ptr(a),
                                   self._ptr(u), ctypes.byref(info))
        return st, u.astype(float)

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

    def evaluate(self, name: str, *inputs):
        """Evaluate a generated function by name; dense outputs shaped as in CasADi."""
        index = C_FUNCTIONS.index(name)
        ins, outs = self._shapes[name]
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


@lru_cache(maxsize=None)
def _load(model: RobotModel, precision: str) -> CLibrary:
    return CLibrary(model, precision)


def load(model: RobotModel, precision: str = "double") -> CLibrary:
    """The compiled library for a model and precision, loaded once per process (thread-safe)."""
    with _load_lock:
        return _load(model, precision)
