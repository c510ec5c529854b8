"""The C controllers (runtime/src/pcc_control.c) from Python: the paper's PID cascade and the
velocity-level QP controller (exact active set, or OSQP), each one call per control period.

Instances share no state: each owns its pcc_work and controller state, and each live OSQP
``QPController`` runs on a loaded copy of the library of its own, since OSQP's generated
workspace is one static object per loaded library. An instance itself is not meant to be
stepped from two threads at once (a lock keeps such calls in turn).
"""

from __future__ import annotations

import ctypes
import threading
import weakref

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic.control import QP_PARAMS, qp_parameters

from pcckit.native.clib import CLibrary, fill, load

#: the controllers: the paper's cascade, the QP solved exactly (active set), the same QP by OSQP
CONTROLLERS = ("pid", "qp", "osqp")
QP_SOLVERS = ("active-set", "osqp")


class PIDCascade:
    """eqs. (12)-(20): attitude error -> angular-rate PI -> motor velocity -> motor velocity PID."""

    def __init__(self, model: RobotModel, lib: CLibrary | None = None):
        self.lib = lib or load(model, "double")
        real, n, M = self.lib.real, model.n_sections, model.n_tendons

        class Gains(ctypes.Structure):
            _fields_ = [(k, real) for k in ("attitude_gain", "rate_gain", "rate_integral_gain", "motor_gain",
                                             "motor_integral_gain", "motor_derivative_gain", "dt", "v_max")]

        class State(ctypes.Structure):
            _fields_ = [("rate_integral", real * (2 * n)), ("velocity_integral", real * M),
                        ("velocity_error", real * M), ("v_desired", real * M), ("started", ctypes.c_int)]

        self.lib.check_struct(3, Gains)
        self.lib.check_struct(4, State)
        self.gains, self.state = Gains(), State()
        self.lib.lib.pcc_pid_default_gains(ctypes.byref(self.gains))
        self.M = M
        self._work = self.lib.new_work()
        self._lock = threading.Lock()
        self._sizes = (model.n_config, model.n_config, 2 * n, 2 * n, M)
        self.reset()

    def reset(self):
        with self._lock:
            self.lib.lib.pcc_pid_reset(ctypes.byref(self.state))

    def step(self, u_desired, u_current, attitude, attitude_rate, motor_velocity) -> np.ndarray:
        L = self.lib
        cmd = np.zeros(self.M, dtype=L.dtype)
        args = [L._arr(x, n) for x, n in zip((u_desired, u_current, attitude, attitude_rate, motor_velocity),
                                             self._sizes)]
        with self._lock:
            st = L.lib.pcc_pid_step(ctypes.byref(self.gains), ctypes.byref(self.state), self._work,
                                    *[L._ptr(a) for a in args], L._ptr(cmd))
        if st:
            raise RuntimeError(f"pcc_pid_step: status {st}")
        return cmd.astype(float)


class QPController:
    """The velocity-level QP (pcckit.symbolic.control) in generated C, warm-started each period.

    ``solver="active-set"`` (the ``qp`` controller) solves it exactly with pcc_boxqp_solve and
    keeps all its state here; ``solver="osqp"`` (the ``osqp`` controller) uses OSQP's generated
    workspace, one static object per loaded library, so each such instance runs on a loaded copy
    of the library of its own.
    """

    def __init__(self, model: RobotModel, lib: CLibrary | None = None, solver: str = "active-set"):
        if solver not in QP_SOLVERS:
            raise ValueError(f"unknown QP solver {solver!r} (expected one of {', '.join(QP_SOLVERS)})")
        self.lib = lib or load(model, "double")
        self.solver = solver
        real, M = self.lib.real, model.n_tendons

        class Settings(ctypes.Structure):
            _fields_ = [("params", real * len(QP_PARAMS)), ("max_iter", ctypes.c_int)]

        class State(ctypes.Structure):
            _fields_ = [("v_prev", real * M), ("active", ctypes.c_int * M), ("status", ctypes.c_int),
                        ("iterations", ctypes.c_int), ("solves", ctypes.c_long), ("fallbacks", ctypes.c_long)]

        self.lib.check_struct(5, Settings)
        self.lib.check_struct(6, State)
        self.settings, self.state = Settings(), State()
        if solver == "osqp":  # OSQP's workspace: this instance's alone until closed
            self._qp = self.lib.acquire_qp()
            self._release = weakref.finalize(self, self.lib.release_qp, self._qp)
            self._step, self._reset = self._qp.pcc_osqp_step, self._qp.pcc_osqp_reset
        else:
            self._qp = self.lib.lib
            self._release = weakref.finalize(self, lambda: None)
            self._step, self._reset = self._qp.pcc_qp_step, self._qp.pcc_qp_reset
        self._qp.pcc_qp_default_settings(ctypes.byref(self.settings))
        self.settings.params[:] = list(qp_parameters(model))  # the model file's values, at run time
        self.M = M
        self._work = self.lib.new_work()
        self._lock = threading.Lock()
        self._sizes = (3, 3, model.n_config, model.n_config, model.n_config, M)
        # the step's arguments and command: buffers with their C pointers made once
        self._args = [np.zeros(n, self.lib.dtype) for n in self._sizes]
        self._cmd = np.zeros(M, self.lib.dtype)
        self._ptrs = [self.lib._ptr(a) for a in (*self._args, self._cmd)]
        self.reset()

    def close(self) -> None:
        """Give the OSQP workspace back (also done when the controller is garbage-collected)."""
        self._release()

    def reset(self):
        with self._lock:
            self._live()
            self._reset(ctypes.byref(self.state))

    def _live(self):
        if not self._release.alive:
            raise RuntimeError("QPController is closed")
        return self._qp

    def step(self, p_d, dp_d, u_desired, du_desired, u_current, encoder_lengths) -> np.ndarray:
        with self._lock:
            self._live()
            for buf, x in zip(self._args, (p_d, dp_d, u_desired, du_desired, u_current, encoder_lengths)):
                fill(buf, x)
            st = self._step(ctypes.byref(self.settings), ctypes.byref(self.state), self._work, *self._ptrs)
            cmd = self._cmd.astype(float)
        if st:
            raise RuntimeError(f"QP step: status {st}")
        return cmd


#: the desired configuration's rate, fed forward to the QP, is filtered over this time constant (s)
FEEDFORWARD_TIME_CONSTANT = 0.01


class LoopController:
    """The controller's side of one control period, shared by `pcckit.sim.simulate.ClosedLoop` and
    the ROS 2 node: the tip target's rate, the desired configuration's rate filtered over
    FEEDFORWARD_TIME_CONSTANT (the QP's feedforward), the QP's encoder zero (homing at the first
    command: the model's tendon lengths at the estimate, less the pretension's stretch, less the
    encoders), and the chosen controller's (none, pid, qp, osqp) motor velocity command.

    ``desire(p_d, u_d)`` once per period with that period's target and desired configuration,
    then ``command(...)`` with what the robot measures."""

    def __init__(self, model: RobotModel, lib: CLibrary, controller: str):
        if controller not in CONTROLLERS + ("none",):
            raise ValueError(f"unknown controller {controller!r} (expected one of: {', '.join(CONTROLLERS)}, none)")
        from pcckit.symbolic.control import pretension_stretch

        self.model, self.lib, self.controller = model, lib, controller
        self.dt = model.plant.time_step
        self.ctl = None
        if controller == "pid":
            self.ctl = PIDCascade(model, lib)
        elif controller in ("qp", "osqp"):
            self.ctl = QPController(model, lib, "osqp" if controller == "osqp" else "active-set")
        self.stretch_ref = pretension_stretch(model.plant)
        self.encoder_offset = None
        self.p_d, self.p_prev, self.dp_d = None, None, np.zeros(3)
        self.u_d, self.du_d = np.zeros(model.n_config), np.zeros(model.n_config)

    def desire(self, p_d, u_d, dt: float | None = None) -> None:
        """The tip target and desired configuration, ``dt`` (s; one control period by default)
        after the last: their rates are updated."""
        dt = self.dt if dt is None else dt
        p_d = np.asarray(p_d, float)
        self.dp_d = (p_d - self.p_prev) / dt if self.p_prev is not None else np.zeros(3)
        self.p_d = self.p_prev = p_d
        self.du_d += min(1.0, dt / FEEDFORWARD_TIME_CONSTANT) * ((u_d - self.u_d) / dt - self.du_d)
        self.u_d = np.asarray(u_d, float)

    def command(self, u_c, attitude, attitude_rate, encoder, motor_velocity) -> np.ndarray:
        """The motor velocity command (zeros for ``none``) towards the last desired configuration,
        from the estimate u_c, the IMUs' attitudes and rates (the PID's input) and the motors'
        encoder lengths and velocities."""
        if self.controller == "pid":
            return self.ctl.step(self.u_d, u_c, attitude, attitude_rate, motor_velocity)
        if self.ctl is None:
            return np.zeros(self.model.n_tendons)
        if self.encoder_offset is None:  # homing: encoders are relative, the model's lengths nominal
            self.encoder_offset = self.lib.maps(u_c)[2] - self.stretch_ref - np.asarray(encoder, float)
        return self.ctl.step(self.p_d, self.dp_d, self.u_d, self.du_d, u_c, encoder + self.encoder_offset)

    def close(self) -> None:
        if isinstance(self.ctl, QPController):
            self.ctl.close()


def solve_box_qp(H, q, lo, hi, x0=None, active=None, max_iter: int = 100, lib: CLibrary | None = None,
                 model: RobotModel | None = None):
    """pcc_boxqp_solve on one box QP in ``model.n_tendons`` variables (double library):
    (status, x, active set, iterations). For tests and for users checking the controller's solver."""
    if lib is None:
        from pcckit.model import load_model
        lib = load(model or load_model(), "double")
    n = lib.model.n_tendons
    H = np.ascontiguousarray(np.asarray(H, dtype=lib.dtype).reshape(n, n).ravel(order="F"))
    arrs = [np.ascontiguousarray(np.asarray(v, dtype=lib.dtype).reshape(n)) for v in (q, lo, hi)]
    x = np.ascontiguousarray(np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(n), dtype=lib.dtype)
    act = (ctypes.c_int * n)(*([0] * n if active is None else [int(a) for a in active]))
    it = ctypes.c_int(0)
    st = lib.lib.pcc_boxqp_solve(lib._ptr(H), *[lib._ptr(a) for a in arrs], int(max_iter), act, lib._ptr(x),
                                 ctypes.byref(it))
    return int(st), x.astype(float), np.array(list(act)), int(it.value)
