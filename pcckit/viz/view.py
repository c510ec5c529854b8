"""``pcckit view``: a live 3D view of the robot in the browser (viser), with a 6-DOF interactor.

Three shapes are drawn, each as backbone arcs, end disks, tendons and IMU frames:

- **desired** (orange): the IK solution for the interactor's target;
- **true** (blue): the simulated robot, which the chosen controller drives towards it;
- **estimated** (green): FK on the simulated IMUs, or with ``estimator="ekf"`` the iterated EKF of
  the raw IMUs and the encoders, with the tip's 95 % covariance ellipsoid. With
  ``estimator="rod"`` (a rod plant: ``plant="disks"`` or ``"cosserat"``) the rod-model estimator
  gives the tip, its ellipsoid and the estimated tip force, drawn as an arrow (green) beside the
  force the plant applies (``load``, blue).

The plant simulator runs in real time in a background thread, one ``ClosedLoop`` period (IMUs,
FK, IK, controller, plant, as ``pcckit simulate``) per control period. Every move of the
interactor solves IK (C backend, warm-started from the last solution) in the server thread and
redraws the desired shape at once. All browser tabs see the same scene. ``--replay run.mcap``
plays a recorded run with a time slider instead of simulating.

The server listens on loopback unless ``allow_remote`` is given, and only the viewer's own page
may open its WebSocket (``webguard``). "record" streams the live loop to a recorder process of its
own, into ``record_dir``, under a new name (created exclusively: never over another file), and
stops by itself at RECORD_MAX_S of simulated time or RECORD_MAX_BYTES.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import queue
import threading
import time
from pathlib import Path

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions

from pcckit.geometry import quaternion_to_rotation, rotation_to_quaternion
from pcckit.symbolic.shape import ShapeGeometry
from pcckit.io.record import METADATA
from pcckit.sim.simulate import ClosedLoop, scenarios

COLORS = {"desired": (255, 140, 0), "true": (30, 100, 230), "estimated": (40, 170, 80)}
#: the tip ellipsoid's semi-axes in standard deviations: the 95 % quantile of chi-square with 3
#: degrees of freedom, square-rooted
ELLIPSOID_SIGMAS = 2.7954834
FORCE_SCALE = 0.2  # m per N: the tip-force arrows' length (the loads' 0.3 N: 6 cm)
SCENE_RATE = 30.0  # Hz: scene updates sent to the browsers
PANEL_RATE = 4.0  # Hz: panel text updates
MAX_STEPS_PER_TICK = 200  # periods simulated per tick at most (the sim falls behind rather than freezing)
# LM trial steps one interactor event may spend on IK (warm start, then cold if that fails): a drag
# sends an event per frame, and an unreachable target would otherwise run every restart, twice.
# Reachable targets nearly always stay inside (cold from straight: p99 21 and max 279 trial steps on
# random targets, docs/bench/c.json); past the cap the best configuration so far is shown as not
# converged, and the next event starts from it.
WARM_IK_STEPS = 100
COLD_IK_STEPS = 200
RECORD_MAX_S = 600.0  # s of simulated time in one recording (hku-triple: about 0.2 MB a second)
RECORD_MAX_BYTES = 256 * 2 ** 20  # bytes of one recording file
RECORD_CHUNK = 100  # periods sent to the recorder process at a time
RECORD_BACKLOG = 200  # chunks waiting for the recorder process at most (then the recording stops)


class Viewer:
    """The live viewer: ``start()``, then ``stop()``; ``state()`` is a snapshot of what is drawn."""

    def __init__(self, model: RobotModel, controller: str = "qp", scenario: str | None = None,
                 speed: float | None = None, replay: str | Path | None = None, host: str = "127.0.0.1",
                 port: int = 8080, seed: int = 0, *, allow_remote: bool = False, port_retries: int = 0,
                 record_dir: str | Path = ".", estimator: str = "fk", plant: str = "pcc", load: str | None = None):
        self.model, self.controller, self.host, self.port, self.seed = model, controller, host, port, seed
        if (estimator == "rod" or load is not None) and plant == "pcc":
            raise ValueError("--estimator rod and --load need a rod plant (--plant disks or cosserat)")
        if replay and (load is not None or estimator != "fk" or plant != "pcc"):
            raise ValueError("--replay plays what was recorded: --estimator, --plant and --load are the simulation's")
        self.estimator = estimator
        self.allow_remote, self.port_retries = allow_remote, port_retries
        self.record_dir = Path(record_dir)
        if not self.record_dir.is_dir():
            raise ValueError(f"--record-dir {record_dir}: not a directory")
        if not os.access(self.record_dir, os.W_OK | os.X_OK):
            raise ValueError(f"--record-dir {record_dir}: not writable")
        self.fns = model_functions(model)
        self.geometry = ShapeGeometry(model)
        self.scenario = scenarios(speed)[scenario] if scenario else None
        self.replay = _Replay(replay, model) if replay else None
        self.lock = threading.RLock()  # the state: target, configurations, simulation
        self.draw_lock = threading.Lock()  # viser's handles: updated from one thread at a time
        # interactor events waiting or running: the simulation thread lets them go first (Python's
        # locks are not fair: without this it can take the lock back period after period)
        self._events = 0
        self._events_lock = threading.Lock()
        self.stop_event = threading.Event()
        self.paused = False
        self.position_only = False
        self.loop = None if self.replay else ClosedLoop(model, controller, seed=seed, estimator=estimator,
                                                        plant=plant)
        from pcckit.sim.rod_plant import tip_load

        self.load = None if load is None else tip_load(load)  # t (s) -> the force the plant applies at its tip
        self.arrows = {}  # the tip-force arrows as drawn: start, force (N), end (m)
        self.ellipsoid = None  # the tip's covariance ellipsoid as drawn: centre, semi-axes (m), axes
        self.lib = self.loop.lib if self.loop else _load(model)
        p, R, _ = self.lib.maps(np.zeros(model.n_config))
        self.straight = (p, R)
        self.target_p, self.target_R = p.copy(), R.copy()
        self.u_desired = np.zeros(model.n_config)
        self.ik = {"converged": True, "iterations": 0, "time_us": 0.0, "position_error": 0.0, "orientation_error": 0.0}
        self.sim_time = 0.0
        self.rtf = 0.0
        self.event_latency: list[float] = []  # s, from an interactor event to its scene update
        self.recording = None
        self._ik_settings = self.lib._settings(0, lambda_init=1e-3, max_total_iter=WARM_IK_STEPS)  # warm starts
        self._cold_settings = self.lib._settings(0, max_total_iter=COLD_IK_STEPS)
        self._panel_dirty = False  # the target and IK text wait for the next panel update
        self.thread = None
        self.server = None
        self.listener = None
        self.guard = None
        self.last_recording: Path | None = None  # the newest finished recording
        self.record_text = ""
        self.draw_clashes = 0  # scene updates interrupted by viser's cross-thread wake-up (see _run)
        self._finishing: list[_Recording] = []  # stopped recordings whose files are being finished

    # ---- set-up -------------------------------------------------------------------------------
    def start(self) -> str:
        """Serve; the URL to open (with its token when remote). Raises webguard.ServeError."""
        import sys

        import viser

        from pcckit.viz.webguard import Guard, ServeError, bind, serving

        self.listener = bind(self.host, self.port, port_retries=self.port_retries, allow_remote=self.allow_remote)
        self.guard = Guard(self.listener)
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(5e-5)  # an interactor event gets the GIL within 0.05 ms
        with serving(self.guard), contextlib.redirect_stdout(io.StringIO()):  # viser's banner: its URL has no token
            self.server = viser.ViserServer(host=self.host, port=self.listener.port, verbose=False)
        if not self.guard.installed or self.server.get_port() != self.listener.port:
            self.stop()
            raise ServeError(f"viser {viser.__version__}: the viewer could not guard its server; not serving")
        # no share links: they would open the viewer to anyone through viser's public relay
        self.server.request_share_url = lambda *args, **kwargs: None
        self.server.gui.configure_theme(show_share_button=False)
        sc = self.server.scene
        sc.set_up_direction("+z")
        sc.add_grid("/grid", width=0.6, height=0.6, cell_size=0.05, plane="xy")
        self.handles = {name: self._add_shape(name) for name in COLORS}
        self.gizmo = sc.add_transform_controls("/target", scale=0.06, position=tuple(self.target_p),
                                               wxyz=tuple(rotation_to_quaternion(self.target_R)))
        self.gizmo.on_update(lambda _: self._on_gizmo())
        self._add_gui()

        length = self.model.total_length  # the camera frames the robot at start
        cam = self.server.initial_camera
        cam.position = (0.9 * length, -1.1 * length, 0.85 * length)
        cam.look_at = (0.0, 0.0, 0.45 * length)
        cam.up = (0.0, 0.0, 1.0)

        self._solve_target()
        self._draw_all()
        import gc

        gc.freeze()  # the long-lived objects (CasADi, numpy, viser) leave the collector's scans, whose
        # full passes over them took tens of milliseconds in whichever thread ran them
        self.thread = threading.Thread(target=self._run, name="pcckit-sim", daemon=True)
        self.thread.start()
        return self.listener.url

    def _add_shape(self, name):
        """One shape's handles: backbone and tendons (line segments), end disks (cylinders), IMU
        frames and the tip frame."""
        sc, color, n = self.server.scene, COLORS[name], self.model.n_sections
        # created straight, with the segment counts they keep: a line's colours are sized at creation
        straight_p, _, _, spine, strings = self.geometry(np.zeros(self.model.n_config))
        width = {"true": 0.006, "desired": 0.0042, "estimated": 0.0025}[name]  # all three stay visible
        radii = np.array([1.4 * s.pitch_radius for s in self.model.sections])
        disk_mesh = _disk_mesh(0.003 / radii.mean())  # unit radius; each disk scaled by its radius
        frame_scales = np.array([1.0] * n + [1.75])  # the tip frame drawn larger than the IMU frames
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        return {
            "backbone": sc.add_line_segments(f"/{name}/backbone", spine, color, thickness=width),
            "tendons": sc.add_line_segments(f"/{name}/tendons", strings, color, thickness=0.0008),
            "disks": sc.add_batched_meshes_simple(f"/{name}/disks", *disk_mesh, batched_wxyzs=identity,
                                                  batched_positions=straight_p, batched_scales=radii,
                                                  batched_colors=color, lod="off"),
            "frames": sc.add_batched_axes(f"/{name}/frames", np.vstack([identity, identity[-1:]]),
                                          np.vstack([straight_p, straight_p[-1:]]), frame_scales,
                                          axes_length=0.02, axes_radius=0.0012),
            "tip": np.zeros(3),
            "width": width,
        }

    def _add_gui(self):
        g = self.server.gui
        g.add_markdown("**pcckit** &mdash; <span style='color:#ff8c00'>&#9632; desired (IK)</span> "
                       "<span style='color:#1e64e6'>&#9632; true</span> "
                       "<span style='color:#28aa50'>&#9632; estimated (FK)</span>")
        with g.add_folder("Target"):
            self.gui_target = g.add_vector3("position (m)", initial_value=tuple(np.round(self.target_p, 6)), step=0.001)
            self.gui_target.on_update(lambda _: self._on_target_field())
            self.gui_pos_only = g.add_checkbox("position only", initial_value=False)
            self.gui_pos_only.on_update(lambda _: self._on_position_only())
            g.add_button("reset to straight").on_click(lambda _: self._on_reset_target())
            self.gui_ik = g.add_markdown("")
        with g.add_folder("Simulation"):
            self.gui_controller = g.add_dropdown("controller", ("qp", "osqp", "pid", "none"), initial_value=self.controller)
            self.gui_controller.on_update(lambda _: self._on_controller())
            self.gui_pause = g.add_checkbox("pause", initial_value=False)
            self.gui_pause.on_update(lambda _: setattr(self, "paused", self.gui_pause.value))
            g.add_button("reset").on_click(lambda _: self._on_controller())
            self.gui_record = g.add_button("record")
            self.gui_record.on_click(lambda _: self._on_record())
            self.gui_status = g.add_markdown("")
        with g.add_folder("Tendons"):
            self.gui_tendons = g.add_markdown("")
        if self.replay:
            self.replay_clock = 0.0
            self.gui_time = g.add_slider("time (s)", min=0.0, max=float(self.replay.t[-1]), step=0.01, initial_value=0.0)

            @self.gui_time.on_update
            def _(event):
                if getattr(event, "client", None) is not None:  # a person moved the slider
                    with self.lock:
                        self.replay_clock = float(self.gui_time.value)

    # ---- interactor ---------------------------------------------------------------------------
    def _on_gizmo(self):
        """A drag: IK and the desired shape at once; the panel's target and IK text follow with
        the next panel update (PANEL_RATE)."""
        t0 = time.perf_counter()
        with self._event():
            with self.lock:
                self.target_p = np.array(self.gizmo.position, float)
                self.target_R = quaternion_to_rotation(np.array(self.gizmo.wxyz, float))
                self._solve_target(text=False)
                u = self.u_desired.copy()
            self._draw("desired", u)
        self.event_latency.append(time.perf_counter() - t0)

    @contextlib.contextmanager
    def _event(self):
        """An interactor event: the simulation thread waits while it runs."""
        with self._events_lock:
            self._events += 1
        try:
            yield
        finally:
            with self._events_lock:
                self._events -= 1

    def _yield_to_events(self, limit: float = 0.05):
        """Wait (at most ``limit`` s) while an interactor event is waiting or running."""
        t0 = time.perf_counter()
        while self._events > 0 and time.perf_counter() - t0 < limit:
            time.sleep(0.0002)

    def _on_target_field(self):
        with self.lock:
            p = np.array(self.gui_target.value, float)
            if np.allclose(p, np.round(self.target_p, 6)):
                return
            self.set_target(p)

    def set_target(self, position, rotation=None):
        """Move the interactor's target (as a drag would): IK, desired shape, gizmo."""
        with self._event(), self.lock:
            self.target_p = np.asarray(position, float)
            if rotation is not None:
                self.target_R = np.asarray(rotation, float)
            with self.draw_lock:
                self.gizmo.position = tuple(self.target_p)
                self.gizmo.wxyz = tuple(rotation_to_quaternion(self.target_R))
            self._solve_target()  # the target field and IK text with it
            u = self.u_desired.copy()
        with self._event():
            self._draw("desired", u)

    def _on_position_only(self):
        with self.lock:
            self.position_only = bool(self.gui_pos_only.value)
            self._solve_target()

    def _on_reset_target(self):
        self.set_target(*self.straight)

    def _on_controller(self):
        with self.lock:
            if self.loop is not None:
                self.loop.close()
                self.controller = self.gui_controller.value
                self.loop = ClosedLoop(self.model, self.controller, seed=self.seed, estimator=self.estimator)
                self.sim_time = 0.0

    def _solve_target(self, text: bool = True):
        """IK for the interactor's target, warm-started from the last solution (C), its errors
        recomputed from the C maps; ``text``: the panel's IK line now, else at the next panel update."""
        R = None if self.position_only else self.target_R
        t0 = time.perf_counter()
        st, u, iterations = self.lib.ik_raw(self.target_p, R, self.u_desired, self._ik_settings)
        perr, oerr, ok = self._check(u, R, st)
        if not ok:  # a warm start can stall where a cold one does not
            st2, u2, it2 = self.lib.ik_raw(self.target_p, R, np.zeros(self.model.n_config), self._cold_settings)
            perr2, oerr2, ok2 = self._check(u2, R, st2)
            iterations += it2
            if ok2 or perr2 + oerr2 < perr + oerr:
                u, perr, oerr, ok = u2, perr2, oerr2, ok2
        dt = time.perf_counter() - t0
        self.u_desired = u
        self.ik = {"converged": bool(ok), "iterations": int(iterations), "time_us": dt * 1e6,
                   "position_error": perr, "orientation_error": oerr}
        self._panel_dirty = True
        if text:
            self._panel_text()

    def _check(self, u, R, status):
        """(position error, orientation error, converged) of an IK result, recomputed from the
        drawn shape's tip (ShapeGeometry, independent of the C solver)."""
        from pcckit.geometry import rotation_angle_between

        s = self._ik_settings
        disk_p, disk_R, *_ = self.geometry(u)
        perr = float(np.linalg.norm(disk_p[-1] - self.target_p))
        oerr = 0.0 if R is None else rotation_angle_between(disk_R[-1], R)
        slack = 1 + 1e-6
        ok = status == 0 and perr <= s.position_tol * slack + 1e-12 and oerr <= s.orientation_tol * slack + 1e-12
        return perr, oerr, ok

    def _panel_text(self):
        """The target field and the IK line of the panel."""
        self._panel_dirty = False
        ik = self.ik
        text = (f"IK **{'converged' if ik['converged'] else 'NOT converged'}** in {ik['iterations']} steps, "
                f"{ik['time_us']:.0f} us  \nposition error {ik['position_error'] * 1e3:.3g} mm")
        if not self.position_only:
            text += f", orientation error {np.degrees(ik['orientation_error']):.3g} deg"
        shown = tuple(float(x) for x in np.round(self.target_p, 6))
        with self.draw_lock:  # the lock order is always self.lock, then draw_lock
            if tuple(float(x) for x in self.gui_target.value) != shown:  # not written back to the
                self.gui_target.value = shown  # field that sent it: a field being typed in keeps its text
            self.gui_ik.content = text

    # ---- the live loop ------------------------------------------------------------------------
    def _run(self):
        """The simulation thread: periods due by the wall clock, one lock hold each (so that an
        interactor event never waits for more than one period), and a scene update at SCENE_RATE."""
        wall0, sim0, last_draw = time.perf_counter(), self.sim_time, 0.0
        previous = wall0
        while not self.stop_event.is_set():
            now = time.perf_counter()
            if self.replay:
                with self.lock:
                    self._replay_tick(0.0 if self.paused else now - previous)
            elif not self.paused:
                due = (now - wall0) - (self.sim_time - sim0)
                steps = min(int(due / self.loop.dt), MAX_STEPS_PER_TICK)
                for _ in range(steps):
                    self._yield_to_events()
                    with self.lock:
                        self._step()
                if steps == MAX_STEPS_PER_TICK:  # behind: drop the backlog rather than race
                    wall0, sim0 = now, self.sim_time
            else:
                wall0, sim0 = now, self.sim_time
            if now - last_draw >= 1.0 / SCENE_RATE:
                elapsed = now - wall0
                self.rtf = (self.sim_time - sim0) / elapsed if elapsed > 0.5 else self.rtf
                try:
                    self._draw_all()
                except RuntimeError as exc:
                    # viser wakes its event loop from this thread through an asyncio.Event, which is
                    # not thread-safe: a clash with the loop's own waiters raises here. The update is
                    # in viser's buffer already; the next frame sends what changed since.
                    if "mutated during iteration" not in str(exc):
                        raise
                    self.draw_clashes += 1
                last_draw = now
            previous = now
            time.sleep(0.002)

    def _step(self):
        if self.scenario is not None:
            self.target_p = self.scenario.path(self.sim_time % self.scenario.duration)
        R = None if self.position_only else self.target_R
        if self.load is not None:
            self.loop.plant.tip_force = self.load(self.sim_time)
        out = self.loop.step(self.target_p, R)
        self.sim_time += self.loop.dt
        if self.loop.last["ik_status"] >= 0:
            self.u_desired = self.loop.u_d
        if self.recording is not None:
            reason = self.recording.add(self, out)
            if reason is not None:
                self._stop_recording(reason)

    def _replay_tick(self, elapsed):
        end = float(self.replay.t[-1])
        self.replay_clock = (self.replay_clock + elapsed) % (end + 1e-3)
        k = self.replay.index(self.replay_clock)
        if self.sim_time != float(self.replay.t[k]):
            self.sim_time = float(self.replay.t[k])
            self.target_p = self.replay.target[k]
            with self.draw_lock:
                self.gui_time.value = round(min(self.replay_clock, end), 2)

    # ---- drawing ------------------------------------------------------------------------------
    def _draw_all(self):
        with self.lock:
            if self.replay:
                k = self.replay.index(self.sim_time)
                us = {"desired": self.replay.u["desired"][k], "true": self.replay.u["true"][k],
                      "estimated": self.replay.u["estimated"][k]}
            else:
                us = {"desired": self.u_desired, "true": self.loop.plant.state.u, "estimated": self.loop.u_c}
            us = {k: np.array(v, float) for k, v in us.items()}
            est = self.loop.estimate if self.loop is not None else None
        for name, u in us.items():
            if threading.current_thread() is self.thread:
                self._yield_to_events()
            self._draw(name, u)
        if est is not None:
            self._draw_ellipsoid(est.tip_position, est.tip_covariance)
        if est is not None and hasattr(est, "tip_force"):
            self._draw_force("estimated", est.tip_position, est.tip_force)
        if self.load is not None and self.loop is not None:
            with self.lock:
                plant = self.loop.plant
                applied, tip = np.array(plant.tip_force, float), np.array(plant.tip_position(), float)
            self._draw_force("true", tip, applied)
        now = time.perf_counter()
        if now - getattr(self, "_panel_at", 0.0) >= 1.0 / PANEL_RATE:
            self._panel()
            self._panel_at = now

    def _draw(self, name, u):
        """Send one shape's scene updates (the geometry is computed first, then sent under the draw
        lock: an interactor event waits for one shape at most)."""
        h = self.handles[name]
        if "u" in h and np.array_equal(h["u"], u):
            return  # unchanged: nothing to send
        disk_p, _, q, spine, strings = self.geometry(u)
        frames_p, frames_q = np.vstack([disk_p, disk_p[-1:]]), np.vstack([q, q[-1:]])
        with self.draw_lock, self.server.atomic():  # one shape's updates reach the clients together
            h["backbone"].points = spine
            h["tendons"].points = strings
            h["disks"].batched_positions, h["disks"].batched_wxyzs = disk_p, q
            h["frames"].batched_positions, h["frames"].batched_wxyzs = frames_p, frames_q
            h["u"] = np.array(u, float)  # reference assignments: state() sees the old or the new shape
            h["tip"] = disk_p[-1].copy()

    def _draw_ellipsoid(self, centre, covariance):
        """The tip's 95 % covariance ellipsoid: the unit sphere stretched along the covariance's
        eigenvectors by ELLIPSOID_SIGMAS square roots of its eigenvalues."""
        if not np.all(np.isfinite(covariance)):  # no linearisation yet (a first update that failed)
            return
        w, V = np.linalg.eigh(np.asarray(covariance, float))
        axes = ELLIPSOID_SIGMAS * np.sqrt(np.maximum(w, 0.0))
        vertices, faces = _SPHERE
        points = np.asarray(centre, float) + (vertices * axes) @ V.T
        with self.draw_lock:
            self.server.scene.add_mesh_simple("/estimated/tip_covariance", points.astype(np.float32), faces,
                                              color=COLORS["estimated"], opacity=0.35)
            self.ellipsoid = {"centre": np.array(centre, float), "semi_axes": axes, "axes": V}

    def _draw_force(self, name, start, force):
        """A tip-force arrow from ``start``, FORCE_SCALE metres per newton: its shaft and a head of
        two strokes in the plane of the shaft and the base's z axis (or x, for a vertical force)."""
        start, force = np.asarray(start, float), np.asarray(force, float)
        end = start + FORCE_SCALE * force
        shaft = end - start
        length = float(np.linalg.norm(shaft))
        segments = [[start, end]]
        if length > 1e-9:
            d = shaft / length
            side = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
            side /= np.linalg.norm(side)
            head = 0.25 * length
            segments += [[end, end - head * d + 0.5 * head * side], [end, end - head * d - 0.5 * head * side]]
        with self.draw_lock:
            self.server.scene.add_line_segments(f"/{name}/tip_force", np.array(segments, np.float32), COLORS[name],
                                                thickness=0.004 if name == "true" else 0.0025)
            self.arrows[name] = {"start": start, "force": force, "end": end}

    def _panel(self):
        if self._panel_dirty:
            with self.lock:
                self._panel_text()
        s = self.state()
        lines = [f"sim time {s['sim_time']:.2f} s, real-time factor {self.rtf:.2f}",
                 f"tip error: true {s['tip_error_true'] * 1e3:.2f} mm, {self.estimator.upper()}-estimated "
                 f"{s['tip_error_estimated'] * 1e3:.2f} mm"]
        if s["tip_ellipsoid"] is not None:
            lines.append(f"tip 95 % ellipsoid: largest semi-axis {s['tip_ellipsoid']['semi_axes'].max() * 1e3:.3f} mm")
        for name, what in (("estimated", "estimated"), ("true", "applied")):
            if name in s["tip_force"]:
                f = s["tip_force"][name]["force"]
                lines.append(f"tip force {what}: ({f[0]:+.3f}, {f[1]:+.3f}, {f[2]:+.3f}) N")
        rec = self.recording
        if rec is not None:
            lines.append(f"recording: {rec.periods * self.loop.dt:.1f} s to {rec.path.name}")
        elif self.record_text:
            lines.append(self.record_text)
        tendons = None
        if self.loop is not None:
            with self.lock:
                info = self.loop.last.get("info")
                lengths = np.array(self.loop.plant.state.encoder, float)
                tensions = np.array(info.tension, float) if info is not None else np.zeros_like(lengths)
            rows = ["| tendon | length (mm) | tension (N) |", "|---|---|---|"]
            for j, (L, T) in enumerate(zip(lengths, tensions), 1):
                rows.append(f"| {j} | {L * 1e3:.2f} | {T:.2f}{' **slack**' if T <= 0 else ''} |")
            tendons = "\n".join(rows)
        with self.draw_lock:
            self.gui_status.content = "  \n".join(lines)
            if tendons is not None:
                self.gui_tendons.content = tendons

    def state(self) -> dict:
        """What the scene shows now: target, drawn tips, IK outcome, errors (for tests and benchmarks)."""
        with self.lock:
            tips = {name: np.array(h["tip"], float) for name, h in self.handles.items()}
            return {"target": self.target_p.copy(), "tips": tips, "ik": dict(self.ik), "sim_time": self.sim_time,
                    "tip_error_true": float(np.linalg.norm(tips["true"] - self.target_p)),
                    "tip_error_estimated": float(np.linalg.norm(tips["estimated"] - self.target_p)),
                    "controller": self.controller, "rtf": self.rtf, "estimator": self.estimator,
                    "tip_ellipsoid": None if self.ellipsoid is None else dict(self.ellipsoid),
                    "tip_force": {k: dict(v) for k, v in self.arrows.items()}}

    # ---- recording ----------------------------------------------------------------------------
    def _on_record(self):
        """The record button: start a recording, or stop the running one (its file is finished by
        the recorder process; ``wait_for_recording`` waits for it)."""
        with self.lock:
            if self.loop is None:
                return None
            if self.recording is None:
                try:
                    self.recording = _Recording(self.model, self.record_dir, self.loop.dt, self._recorded)
                except OSError as exc:
                    self._status(f"cannot record into {self.record_dir}: {exc.strerror or exc}")
                    return None
                self.gui_record.label = "stop recording"
                self._status(f"recording to {self.recording.path}")
                return self.recording.path
            return self._stop_recording("stopped")

    def _stop_recording(self, reason: str):
        """Under self.lock."""
        rec = self.recording
        rec.finish(reason)
        self._finishing.append(rec)  # before the recording is seen as stopped: wait_for_recording waits for it
        self.recording = None
        with self.draw_lock:
            self.gui_record.label = "record"
        self._status(f"recording {reason}: writing {rec.path}")
        return rec.path

    def _recorded(self, rec, error):
        """The recorder's thread: the file is finished (or failed)."""
        if error is None:
            self.last_recording = rec.path
            self._status(f"recorded {rec.periods} periods to {rec.path}" + (
                f" ({rec.reason})" if rec.reason != "stopped" else ""))
        else:
            self._status(f"recording failed: {error}")

    def wait_for_recording(self, timeout: float = 60.0) -> bool:
        """Wait until every stopped recording's file is finished; False on the timeout."""
        deadline = time.monotonic() + timeout
        for rec in list(self._finishing):
            rec.thread.join(max(deadline - time.monotonic(), 0.0))
        self._finishing = [rec for rec in self._finishing if rec.thread.is_alive()]
        return not self._finishing

    def _status(self, text: str):
        """The recording's news, shown in the panel from its next update on."""
        self.record_text = text

    def stop(self):
        import sys

        self.stop_event.set()
        if hasattr(self, "_switch_interval"):
            sys.setswitchinterval(self._switch_interval)
        if self.thread is not None:
            self.thread.join(timeout=10)
        with self.lock:
            if self.recording is not None:  # a recording still running is finished, not lost
                self._stop_recording("stopped with the viewer")
        self.wait_for_recording()
        if self.loop is not None:
            self.loop.close()
        if self.server is not None:
            self.server.stop()
        if self.listener is not None:
            self.listener.close()


class _Recording:
    """Periods of the live loop, streamed in chunks to a RecorderProcess (the MCAP of ``simulate
    --record``) by a thread of its own, so that neither the simulation nor the server ever waits
    for the file. The file's name is new in ``directory`` and created exclusively."""

    def __init__(self, model, directory: Path, dt: float, done):
        from pcckit.io.record import RecorderProcess

        self.model, self.dt, self.done = model, dt, done
        self.path, self._created = _new_file(directory)
        try:
            # spawn: this process has threads of its own (the server's), which a fork would copy mid-step
            self.proc = RecorderProcess(self.path, model, start_method="spawn", max_bytes=RECORD_MAX_BYTES)
        except BaseException:
            _remove_if_ours(self.path, self._created)
            raise
        self.periods, self.sent, self.reason = 0, 0, None
        self._chunk = self._empty()
        self._queue: queue.Queue = queue.Queue()  # RECORD_BACKLOG chunks of data at most
        self.thread = threading.Thread(target=self._send, name="pcckit-record-send", daemon=True)
        self.thread.start()

    @staticmethod
    def _empty():
        return {"t": [], "desired": [], "commands": [],
                **{k: [] for k in ("u_true", "u_estimated", "u_desired", "imu", "imu_rate", "imu_gyro", "encoder",
                                   "tension")}}

    def add(self, viewer, out) -> str | None:
        """One period; the reason to stop now (a cap reached), or None."""
        loop, c = viewer.loop, self._chunk
        c["t"].append(viewer.sim_time)
        c["desired"].append(np.array(viewer.target_p, float))
        c["commands"].append(np.array(out["cmd"], float))
        for key, value in (("u_true", loop.plant.state.u), ("u_estimated", loop.u_c), ("u_desired", loop.u_d),
                           ("imu", out["rp"]), ("imu_rate", out["rate"]), ("imu_gyro", out["gyro"]),
                           ("encoder", loop.plant.state.encoder),
                           ("tension", out["info"].tension)):
            c[key].append(np.array(value, float))
        self.periods += 1
        if len(c["t"]) >= RECORD_CHUNK and not self._flush():
            return "stopped: the file could not be written as fast as the robot ran"
        if self.periods * self.dt >= RECORD_MAX_S - 0.5 * self.dt:
            return f"stopped at the {RECORD_MAX_S:g} s limit"
        if self.proc.full:
            return f"stopped at the {RECORD_MAX_BYTES / 2 ** 20:g} MiB limit"
        return None

    def _flush(self) -> bool:
        c, self._chunk = self._chunk, self._empty()
        if not c["t"]:
            return True
        arrays = {k: np.array(v) for k, v in c.items()}
        chunk = (self.sent, arrays.pop("t"), arrays.pop("desired"), arrays.pop("commands"), arrays)
        if self._queue.qsize() >= RECORD_BACKLOG:
            return False
        self.sent += len(chunk[1])
        self._queue.put(chunk)
        return True

    def finish(self, reason: str) -> None:
        """No more periods: the thread finishes the file and calls ``done(self, error)``."""
        self.reason = reason
        self._flush()
        self._queue.put(None)

    def _send(self):
        error = None
        while True:
            chunk = self._queue.get()
            if chunk is None:
                break
            if error is None:
                try:
                    self.proc.add(*chunk)
                except OSError as exc:
                    error = exc
        try:
            if error is not None:
                raise error
            self.proc.close()
        except Exception as exc:  # the recorder's own failure, reported in the panel
            error = exc
            self.proc.abort()
            _remove_if_ours(self.path, self._created)
        self.done(self, None if error is None else (getattr(error, "strerror", None) or str(error)))


def _new_file(directory: Path):
    """A new, empty file in ``directory``, named by the time to the millisecond (and a counter on a
    clash), created with O_EXCL: never another file. (path, its (device, inode))."""
    stamp = time.time()
    base = time.strftime("pcckit-%Y%m%d-%H%M%S", time.localtime(stamp)) + f"-{int(stamp * 1000) % 1000:03d}"
    for n in range(1000):
        path = directory / (base + (f"-{n}" if n else "") + ".mcap")
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        st = os.fstat(fd)
        os.close(fd)
        return path, (st.st_dev, st.st_ino)
    raise OSError(errno.EEXIST, f"no free name for {base}.mcap")


def _remove_if_ours(path: Path, created) -> None:
    """Remove the placeholder of a recording that failed, if it is still the empty file made for it."""
    with contextlib.suppress(OSError):
        st = os.stat(path)
        if (st.st_dev, st.st_ino) == created and st.st_size == 0:
            os.unlink(path)


class _Replay:
    """A recorded run (MCAP of ``simulate --record``): configurations at 100 Hz, the target at 1 kHz."""

    def __init__(self, path, model):
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        n = model.n_config
        series = {"desired": [], "true": [], "estimated": []}
        target = []
        _check_container(path)
        try:
            with open(path, "rb") as fh:
                from mcap.reader import make_reader

                reader = make_reader(fh)
                recorded = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA), None)
                if recorded is not None and (recorded.get("model") != model.name
                                             or recorded.get("sections") != str(model.n_sections)):
                    raise ValueError(f"{path}: a recording of model '{recorded.get('model')}' "
                                     f"({recorded.get('sections')} sections), not of '{model.name}' "
                                     f"({model.n_sections} sections): give --model the file it was recorded with")
                for schema, channel, message in reader.iter_messages(
                        topics=["/pcckit/target"] + [f"/pcckit/configuration/{k}" for k in series]):
                    msg = store.deserialize_cdr(message.data, schema.name.replace("/", "/msg/"))
                    if channel.topic == "/pcckit/target":
                        p = msg.pose.position
                        target.append((message.log_time, (p.x, p.y, p.z)))
                    else:
                        values = np.asarray(msg.position, float)
                        if values.size != n:
                            raise ValueError(f"{path}: its configurations have {values.size // 2} sections, model "
                                             f"'{model.name}' has {model.n_sections}: a recording of another model")
                        ab = values.reshape(-1, 2)
                        u = np.column_stack([ab[:, 0] * np.sin(ab[:, 1]), ab[:, 0] * np.cos(ab[:, 1])]).ravel()
                        series[channel.topic.rsplit("/", 1)[1]].append((message.log_time, u))
        except ValueError as exc:
            if str(exc).startswith(f"{path}: "):
                raise
            raise ValueError(f"{path}: a damaged recording: {_reason(exc)}") from None
        except OSError as exc:
            raise ValueError(f"{path}: cannot be read: {exc.strerror or exc}") from None
        except Exception as exc:  # noqa: BLE001 -- whatever the MCAP, LZ4 or CDR readers raise on damaged bytes
            raise ValueError(f"{path}: a damaged recording: {_reason(exc)}") from None
        missing = [f"/pcckit/configuration/{k}" for k, v in series.items() if not v] + (
            [] if target else ["/pcckit/target"])
        if missing:
            raise ValueError(f"{path}: not a pcckit recording: no {', '.join(missing)} messages "
                             "(record one with simulate --record or the viewer's record button)")
        self.t = np.array([ns for ns, _ in series["true"]]) * 1e-9
        self.u = {k: np.array([u for _, u in v]) for k, v in series.items()}
        t_target = np.array([ns for ns, _ in target]) * 1e-9
        p_target = np.array([p for _, p in target])
        self.target = p_target[np.clip(np.searchsorted(t_target, self.t), 0, len(t_target) - 1)]

    def index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))


MCAP_MAGIC = b"\x89MCAP0\r\n"


def _check_container(path) -> None:
    """An empty, foreign or cut-short file, named as such before any reading."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
            fh.seek(max(size - len(MCAP_MAGIC), 0))
            tail = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if size == 0:
        raise ValueError(f"{path}: an empty file, not a recording")
    if head != MCAP_MAGIC:
        raise ValueError(f"{path}: not a pcckit recording (not an MCAP file)")
    if tail != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC):
        raise ValueError(f"{path}: the recording ends early (cut short, or still being written)")


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:160]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _target(p, R):
    from pcckit.solvers.ik import Target

    return Target(np.asarray(p, float), None if R is None else np.asarray(R, float))


def _disk_mesh(height: float, segments: int = 24):
    """(vertices, faces) of a closed cylinder of radius 1 and the given height about the z axis."""
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)])
    top = np.column_stack([ring, np.full(segments, height / 2)])
    bottom = np.column_stack([ring, np.full(segments, -height / 2)])
    vertices = np.vstack([top, bottom, [[0, 0, height / 2], [0, 0, -height / 2]]])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, segments + i, j], [j, segments + i, segments + j],  # side
                  [2 * segments, i, j], [2 * segments + 1, segments + j, segments + i]]  # caps
    return vertices.astype(np.float32), np.array(faces, np.uint32)


def _load(model):
    from pcckit.native.clib import load

    return load(model, "double")


def _unit_sphere(rings: int = 10, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere of radius 1: (vertices (V, 3), triangles (F, 3))."""
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.outer(np.sin(theta), np.cos(phi)), np.outer(np.sin(theta), np.sin(phi)),
                     np.outer(np.cos(theta), np.ones_like(phi))], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    faces = []
    idx = lambda r, k: 1 + r * segments + k % segments  # noqa: E731
    for k in range(segments):
        faces.append((0, idx(0, k), idx(0, k + 1)))
        faces.append((len(vertices) - 1, idx(rings - 2, k + 1), idx(rings - 2, k)))
        for r in range(rings - 2):
            faces += [(idx(r, k), idx(r + 1, k), idx(r + 1, k + 1)), (idx(r, k), idx(r + 1, k + 1), idx(r, k + 1))]
    return vertices, np.array(faces, dtype=np.uint32)


_SPHERE = _unit_sphere()
