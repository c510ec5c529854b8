"""ctypes bindings to the compiled C runtime (runtime/src/pcckit.c + one generated model).

``CLibrary(model, precision)`` finds the model's generated C (``generated/<name>`` when it was made
from the same model file, else generates it into the cache), compiles a shared library into the
cache when missing (needs a C compiler, ``cc``), and exposes the C FK/IK with the same results as
the Python solvers.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from pcckit.codegen.generate import C_FUNCTIONS, c_functions, default_output_dir, generate
from pcckit.symbolic import RobotModel, model_functions

from .geometry import quaternion_to_rotation
from .results import Solution

ROOT = Path(__file__).resolve().parents[2]
RUNTIME_SRC = ROOT / "runtime" / "src" / "pcckit.c"
CONTROL_SRC = ROOT / "runtime" / "src" / "pcc_control.c"
RUNTIME_INCLUDE = ROOT / "runtime" / "include"
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-pedantic"]

STATUS = {0: "ok", 1: "not converged", -1: "invalid input", -2: "invalid argument", -3: "evaluation failed"}


class BuildError(RuntimeError):
    """The C library could not be built."""


def cache_dir() -> Path:
    base = os.environ.get("PCCKIT_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME", str(Path.home() / ".cache")), "pcckit")
    return Path(base)


def generated_dir(model: RobotModel) -> Path:
    """Generated C for this model: the committed folder if it matches the model file, else the cache."""
    committed = default_output_dir(model)
    header = committed / "pcc_model.h"
    if header.exists() and model.source_sha256 and model.source_sha256 in header.read_text():
        return committed
    out = cache_dir() / f"gen-{model.name}-{model.source_sha256[:16] or 'memory'}"
    if not (out / "pcc_model.h").exists():
        generate(model, out)
    return out


def _real(precision: str):
    return ctypes.c_float if precision == "float" else ctypes.c_double


def build_library(model: RobotModel, precision: str = "double") -> Path:
    """Compile (once, cached by source hash) the shared library for a model and precision."""
    gen = generated_dir(model)
    sources = [RUNTIME_SRC, CONTROL_SRC, gen / f"pcc_functions_{precision}.c"]
    qp_sources = sorted((gen / "qp" / "src").glob("*.c")) + [gen / f"qp_{precision}" / "pccqp_workspace.c"]
    qp_includes = ["-I", str(gen / f"qp_{precision}"), "-I", str(gen / "qp" / "inc" / "public"),
                   "-I", str(gen / "qp" / "inc" / "private")]
    digest = hashlib.sha256()
    for f in sources + qp_sources + [gen / "pcc_model.h", RUNTIME_INCLUDE / "pcckit.h", RUNTIME_INCLUDE / "pcc_control.h",
                                     RUNTIME_SRC.parent / "pcc_linalg.h", gen / f"pcc_functions_{precision}.h"]:
        digest.update(f.read_bytes())
    lib = cache_dir() / f"lib-{model.name}-{precision}-{digest.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("no C compiler found: install gcc (apt-get install gcc) or set CC")
    lib.parent.mkdir(parents=True, exist_ok=True)
    defs = ["-DPCC_FLOAT"] if precision == "float" else []
    tmp = lib.with_suffix(f".{os.getpid()}.tmp")
    with tempfile.TemporaryDirectory() as objdir:
        # OSQP's embedded sources: third-party code, built without the runtime's -Werror
        objs = []
        for src in qp_sources:
            obj = Path(objdir) / (src.stem + ".o")
            cmd = [cc, "-std=c99", "-O2", "-fPIC", "-w", *defs, *qp_includes, "-c", str(src), "-o", str(obj)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                raise BuildError(f"building OSQP failed: {' '.join(cmd)}\n{proc.stderr[-2000:]}")
            objs.append(str(obj))
        cmd = [cc, *CFLAGS, *defs, "-I", str(RUNTIME_INCLUDE), "-I", str(gen), *qp_includes, *map(str, sources),
               *objs, "-o", str(tmp), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise BuildError(f"building the C library failed: {' '.join(cmd)}\n{proc.stderr[-2000:]}")
    os.replace(tmp, lib)
    return lib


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
                        ("paper_max_iter", ctypes.c_int), ("position_tol", real), ("orientation_tol", real),
                        ("fk_tol", real), ("lambda_init", real)]

        class Info(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("restarts", ctypes.c_int),
                        ("position_error", real), ("orientation_error", real), ("residual", real)]

        self.Settings, self.Info = Settings, Info
        L = self.lib
        L.pcc_default_model.restype = ctypes.c_void_p
        L.pcc_work_size.restype = ctypes.c_ulong
        L.pcc_real_size.restype = ctypes.c_int
        if L.pcc_real_size() != ctypes.sizeof(real):
            raise BuildError(f"{self.path}: real size mismatch")
        self._model_ptr = ctypes.c_void_p(L.pcc_default_model())
        self._work = ctypes.create_string_buffer(L.pcc_work_size() + 64)
        self.settings = Settings()
        L.pcc_default_settings(ctypes.byref(self.settings))
        self.nu = model.n_config
        self._shapes = {f.name()[len("pccgen_"):]: ([f.size_in(i) for i in range(f.n_in())],
                                                     [f.size_out(i) for i in range(f.n_out())])
                        for f in c_functions(model)}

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
            setattr(s, k, v)
        return s

    def _solution(self, kind, solver, u, info, target=None) -> Solution:
        fns = model_functions(self.model)
        u = np.asarray(u, dtype=float)
        p, R = fns.tip_pose(u)
        lengths = np.asarray(fns.tendon_lengths(u)[0], dtype=float).ravel()
        pos_only = target is not None and target.rotation is None
        return Solution(
            kind=kind, solver=f"{solver} (C {self.precision})", converged=info.status == 0,
            iterations=int(info.iterations), u=u,
            position_error=float(info.position_error) if kind == "ik" else None,
            orientation_error=None if (kind == "ik" and pos_only) else float(info.orientation_error),
            tendon_lengths=lengths, tip_position=np.asarray(p, float).ravel(), tip_rotation=np.asarray(R, float),
            residual=float(info.residual), restarts=int(info.restarts),
            message="" if info.status == 0 else f"C status: {STATUS.get(info.status, info.status)}",
        )

    # -- solvers --
    def ik_batch(self, targets, solver="lm", **settings) -> list[Solution]:
        """Solve every target in one C call, each from the straight start."""
        targets = list(targets)
        m = len(targets)
        alg = 1 if solver == "paper-gd" else 0
        pos = self._arr([t.position for t in targets], 3 * m)
        u_out = np.zeros(self.nu * m, dtype=self.dtype)
        infos = (self.Info * m)()
        s = self._settings(alg, **settings)
        # targets with and without orientation are solved in two calls, order kept
        pose_idx = [i for i, t in enumerate(targets) if t.rotation is not None]
        pos_idx = [i for i, t in enumerate(targets) if t.rotation is None]
        for idx, with_R in ((pose_idx, True), (pos_idx, False)):
            if not idx:
                continue
            k = len(idx)
            p = self._arr(pos.reshape(-1, 3)[idx])
            R = self._arr([targets[i].rotation.ravel(order="F") for i in idx]) if with_R else None
            u = np.zeros(self.nu * k, dtype=self.dtype)
            inf = (self.Info * k)()
            self.lib.pcc_ik_solve_batch(self._model_ptr, ctypes.byref(s), self._work, k, self._ptr(p), self._ptr(R),
                                        self._ptr(u), inf)
            for j, i in enumerate(idx):
                u_out[self.nu * i : self.nu * (i + 1)] = u[self.nu * j : self.nu * (j + 1)]
                infos[i] = inf[j]
        return [self._solution("ik", solver, u_out[self.nu * i : self.nu * (i + 1)], infos[i], t)
                for i, t in enumerate(targets)]

    def ik(self, target, solver="lm", **settings) -> Solution:
        return self.ik_batch([target], solver, **settings)[0]

    def fk_batch(self, readings, solver="exact", **settings) -> list[Solution]:
        readings = np.asarray(readings, dtype=float).reshape(-1, self.nu)
        m = len(readings)
        imu = self._arr(readings)
        u = np.zeros(self.nu * m, dtype=self.dtype)
        infos = (self.Info * m)()
        s = self._settings(1 if solver == "paper-gd" else 0, **settings)
        self.lib.pcc_fk_solve_batch(self._model_ptr, ctypes.byref(s), self._work, m, self._ptr(imu), self._ptr(u), infos)
        return [self._solution("fk", solver, u[self.nu * i : self.nu * (i + 1)], infos[i]) for i in range(m)]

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
            raise RuntimeError(f"{name}: C status {st}")
        return [r.astype(float).reshape((a, b), order="F") for r, (a, b) in zip(results, outs)]


@lru_cache(maxsize=None)
def load(model: RobotModel, precision: str = "double") -> CLibrary:
    """The (cached) compiled library for a model and precision."""
    return CLibrary(model, precision)
