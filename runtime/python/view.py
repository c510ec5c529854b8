"""``pcckit view``: a live 3D view of the robot in the browser (viser), with a 6-DOF interactor.

Three shapes are drawn, each as backbone arcs, end disks, tendons and IMU frames:

- **desired** (orange): the IK solution for the interactor's target;
- **true** (blue): the simulated robot, which the chosen controller drives towards it;
- **estimated** (green): FK on the simulated IMUs.

The plant simulator runs in real time in a background thread, one ``ClosedLoop`` period (IMUs,
FK, IK, controller, plant, as ``pcckit simulate``) per control period. Every move of the
interactor solves IK (C backend, warm-started from the last solution) in the server thread and
redraws the desired shape at once. All browser tabs see the same scene. ``--replay run.mcap``
plays a recorded run with a time slider instead of simulating.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

import numpy as np

from pcckit.symbolic import RobotModel, model_functions

from .geometry import quaternion_to_rotation, rotation_to_quaternion
from .shape import ShapeGeometry, backbone, polyline_segments, tendon_paths
from .simulate import ClosedLoop, scenarios

COLORS = {"desired": (255, 140, 0), "true": (30, 100, 230), "estimated": (40, 170, 80)}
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


class Viewer:
    """The live viewer: ``start()``, then ``stop()``; ``state()`` is a snapshot of what is drawn."""

    def __init__(self, model: RobotModel, controller: str = "qp", scenario: str | None = None,
                 speed: float | None = None, replay: str | Path | None = None, host: str = "127.0.0.1",
                 port: int = 8080, seed: int = 0):
        self.model, self.controller, self.host, self.port, self.seed = model, controller, host, port, seed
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
        self.loop = None if self.replay else ClosedLoop(model, controller, seed=seed)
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

    # ---- set-up -------------------------------------------------------------------------------
    def start(self) -> str:
        import sys

        import viser

        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(5e-5)  # an interactor event gets the GIL within 0.05 ms
        self.server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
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
        return f"http://{self.host}:{self.server.get_port()}"

    def _add_shape(self, name):
        """One shape's handles: backbone and tendons (line segments), end disks (cylinders), IMU
        frames and the tip frame."""
        sc, color, n = self.server.scene, COLORS[name], self.model.n_sections
        straight_p = np.array([[0.0, 0.0, sum(s.length for s in self.model.sections[: i + 1])] for i in range(n)])
        straight_R = np.tile(np.eye(3), (n, 1, 1))
        # created with the segment counts they keep: a line's colours are sized at creation
        spine = polyline_segments(backbone(self.model, np.zeros(self.model.n_config), straight_p, straight_R))
        strings = np.concatenate([polyline_segments(t) for t in tendon_paths(self.model, straight_p, straight_R)])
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
                self.loop = ClosedLoop(self.model, self.controller, seed=self.seed)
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
        from .geometry import rotation_angle_between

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
        with self.draw_lock:  # the lock order is always self.lock, then draw_lock
            self.gui_target.value = tuple(np.round(self.target_p, 6))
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
                self._draw_all()
                last_draw = now
            previous = now
            time.sleep(0.002)

    def _step(self):
        if self.scenario is not None:
            self.target_p = self.scenario.path(self.sim_time % self.scenario.duration)
        R = None if self.position_only else self.target_R
        out = self.loop.step(self.target_p, R)
        self.sim_time += self.loop.dt
        if self.loop.last["ik_status"] >= 0:
            self.u_desired = self.loop.u_d
        if self.recording is not None:
            self.recording.add(self, out)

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
        for name, u in us.items():
            if threading.current_thread() is self.thread:
                self._yield_to_events()
            self._draw(name, u)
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

    def _panel(self):
        if self._panel_dirty:
            with self.lock:
                self._panel_text()
        s = self.state()
        lines = [f"sim time {s['sim_time']:.2f} s, real-time factor {self.rtf:.2f}",
                 f"tip error: true {s['tip_error_true'] * 1e3:.2f} mm, FK-estimated {s['tip_error_estimated'] * 1e3:.2f} mm"]
        if self.recording is not None:
            lines.append(f"recording: {len(self.recording.t)} periods")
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
                    "controller": self.controller, "rtf": self.rtf}

    # ---- recording ----------------------------------------------------------------------------
    def _on_record(self, path: str | None = None):
        with self.lock:
            if self.loop is None:
                return
            if self.recording is None:
                self.recording = _Recording(self.model)
                self.gui_record.label = "stop recording"
                return
            rec, self.recording = self.recording, None
            self.gui_record.label = "record"
        out = Path(path or f"pcckit-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
        rec.write(out)
        with self.draw_lock:
            self.gui_status.content = f"recorded {len(rec.t)} periods to {out}"
        return out

    def stop(self):
        import sys

        self.stop_event.set()
        if hasattr(self, "_switch_interval"):
            sys.setswitchinterval(self._switch_interval)
        if self.thread is not None:
            self.thread.join(timeout=10)
        if self.loop is not None:
            self.loop.close()
        if self.server is not None:
            self.server.stop()


class _Recording:
    """Periods of the live loop, written as the same MCAP as ``simulate --record``."""

    def __init__(self, model):
        self.model = model
        self.t, self.desired, self.commands = [], [], []
        self.log = {k: [] for k in ("u_true", "u_estimated", "u_desired", "imu", "imu_rate", "encoder", "tension")}

    def add(self, viewer, out):
        loop = viewer.loop
        self.t.append(viewer.sim_time)
        self.desired.append(np.array(viewer.target_p, float))
        self.commands.append(out["cmd"])
        for key, value in (("u_true", loop.plant.state.u), ("u_estimated", loop.u_c), ("u_desired", loop.u_d),
                           ("imu", out["rp"]), ("imu_rate", out["rate"]), ("encoder", loop.plant.state.encoder),
                           ("tension", out["info"].tension)):
            self.log[key].append(np.array(value, float))

    def write(self, path):
        from types import SimpleNamespace

        from .record import write_mcap

        result = SimpleNamespace(t=np.array(self.t), desired=np.array(self.desired), commands=np.array(self.commands),
                                 log={k: np.array(v) for k, v in self.log.items()})
        return write_mcap(path, self.model, result)


class _Replay:
    """A recorded run (MCAP of ``simulate --record``): configurations at 100 Hz, the target at 1 kHz."""

    def __init__(self, path, model):
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        n = model.n_config
        series = {"desired": [], "true": [], "estimated": []}
        target = []
        try:
            with open(path, "rb") as fh:
                for schema, channel, message in make_reader(fh).iter_messages(
                        topics=["/pcckit/target"] + [f"/pcckit/configuration/{k}" for k in series]):
                    msg = store.deserialize_cdr(message.data, schema.name.replace("/", "/msg/"))
                    if channel.topic == "/pcckit/target":
                        p = msg.pose.position
                        target.append((message.log_time, (p.x, p.y, p.z)))
                    else:
                        ab = np.asarray(msg.position, float).reshape(-1, 2)
                        u = np.column_stack([ab[:, 0] * np.sin(ab[:, 1]), ab[:, 0] * np.cos(ab[:, 1])]).ravel()
                        series[channel.topic.rsplit("/", 1)[1]].append((message.log_time, u))
        except (OSError, ValueError, KeyError, McapError) as exc:
            raise ValueError(f"{path}: not a pcckit recording ({exc})") from None
        if not all(series.values()) or not target or any(len(v[0][1]) != n for v in series.values()):
            raise ValueError(f"{path}: not a pcckit recording of this model (configurations of {n} values missing)")
        self.t = np.array([ns for ns, _ in series["true"]]) * 1e-9
        self.u = {k: np.array([u for _, u in v]) for k, v in series.items()}
        t_target = np.array([ns for ns, _ in target]) * 1e-9
        p_target = np.array([p for _, p in target])
        self.target = p_target[np.clip(np.searchsorted(t_target, self.t), 0, len(t_target) - 1)]

    def index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))


def _target(p, R):
    from .ik import Target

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
    from .clib import load

    return load(model, "double")
