"""pcckit view in a real browser (Debian's chromium, headless, SwiftShader WebGL, driven by
Playwright): the robot is drawn, a target set through the page's own controls is reached by the
drawn tip; replay of a recording; a clean Ctrl+C."""

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed")
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def colour_centroid(png: bytes, names):
    """Mean (x, y) of the pixels near the shapes' colours in the 3-D view (left of the panel, below
    the browser's notices), and their count. The shapes overlap where they agree, and which one
    shows there is the renderer's choice, so the robot is found by all its colours together."""
    import io

    from matplotlib.image import imread

    from pcckit.viz.view import COLORS

    img = (imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(int)
    h, w = img.shape[:2]
    view = img[int(0.2 * h):, :int(0.72 * w)]
    mask = np.zeros(view.shape[:2], bool)
    for name in names:
        mask |= np.all(np.abs(view - np.array(COLORS[name])) <= 40, axis=-1)
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()]) if len(xs) else None, len(xs)


def robot_pixels(png: bytes) -> dict:
    """Pixels near each shape's colour in a screenshot."""
    import io

    from matplotlib.image import imread

    from pcckit.viz.view import COLORS

    img = (imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(int)
    return {name: int(np.sum(np.all(np.abs(img - np.array(c)) <= 40, axis=-1))) for name, c in COLORS.items()}


def wait_until(predicate, timeout):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return True
        time.sleep(0.1)
    return False


@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def test_live_view_draws_the_robot_and_follows_the_target(browser, model, tmp_path):
    from pcckit.viz.view import Viewer

    viewer = Viewer(model, "osqp", port=free_port())
    url = viewer.start()
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url)
        page.wait_for_selector("canvas", timeout=60000)
        assert wait_until(lambda: page.locator("input:visible").count() >= 3, 30)
        time.sleep(2)
        shot0 = page.screenshot()
        before = robot_pixels(shot0)
        assert sum(before.values()) > 200, before  # the robot's colours are on the canvas
        goal = np.array([0.05, 0.03, 0.33])
        inputs = page.locator("input:visible")
        for i, value in enumerate(goal):  # the page's own target fields, one after another as a user
            inputs.nth(i).fill(str(value))  # types them: each applied before the next is typed
            inputs.nth(i).press("Enter")
            assert wait_until(lambda: np.isclose(viewer.state()["target"][i], value), 20), (i, viewer.state()["target"])
        assert wait_until(lambda: np.allclose(viewer.state()["target"], goal), 20)

        def drawn():  # the desired shape is drawn after the target's IK, outside the lock: wait for it
            s = viewer.state()
            return s["ik"]["converged"] and np.linalg.norm(s["tips"]["desired"] - goal) < 1e-6

        assert wait_until(drawn, 20), viewer.state()

        def settled():  # the true tip at the goal and the estimate with it, in one state (not in passing)
            s = viewer.state()
            return s["tip_error_true"] < 2e-3 and np.linalg.norm(s["tips"]["estimated"] - goal) < 5e-3

        assert wait_until(settled, 20), viewer.state()
        assert viewer.state()["sim_time"] > 1.0
        time.sleep(1)
        shot = page.screenshot()
        (tmp_path / "view.png").write_bytes(shot)
        after = robot_pixels(shot)
        assert sum(after.values()) > 200, after
        # the drawing itself followed, not only the server's state: the robot's colours moved on
        # the canvas (the goal bends the robot by about 30 degrees)
        names = ("desired", "true", "estimated")
        (c0, n0), (c1, n1) = colour_centroid(shot0, names), colour_centroid(shot, names)
        assert n0 > 30 and n1 > 30, (n0, n1)
        assert np.linalg.norm(c1 - c0) > 5, (c0, c1)
        # a second tab sees the same scene
        other = browser.new_page(viewport={"width": 1280, "height": 800})
        other.goto(url)
        other.wait_for_selector("canvas", timeout=60000)
        values = lambda: other.locator("input").evaluate_all("els => els.map(e => e.value)")  # noqa: E731
        assert wait_until(lambda: all(f"{x:g}" in values() for x in goal), 30), values()
    finally:
        viewer.stop()
    assert not viewer.thread.is_alive()


def test_unreachable_target_is_shown_as_such(model):
    """An unreachable target is reported with its errors, within the event's IK budget (warm then
    cold: WARM_IK_STEPS + COLD_IK_STEPS trial steps), and the best configuration so far is drawn:
    it is nearer the target than straight."""
    from pcckit.viz.view import COLD_IK_STEPS, WARM_IK_STEPS, Viewer

    viewer = Viewer(model, "none", port=free_port())
    viewer.start()
    try:
        straight_error = abs(0.5 - model.total_length)
        viewer.set_target([0.0, 0.0, 0.5])  # beyond the robot's length
        s = viewer.state()
        assert not s["ik"]["converged"] and s["ik"]["position_error"] > 0.1
        assert s["ik"]["iterations"] <= WARM_IK_STEPS + COLD_IK_STEPS
        assert s["ik"]["position_error"] <= straight_error + 1e-9
        assert "NOT converged" in viewer.gui_ik.content
        viewer.set_target([0.08, 0.02, 0.27])  # reachable as a position, not with the base's orientation
        s = viewer.state()
        assert not s["ik"]["converged"] and s["ik"]["iterations"] <= WARM_IK_STEPS + COLD_IK_STEPS
        viewer._on_reset_target()
        assert viewer.state()["ik"]["converged"]
    finally:
        viewer.stop()


def test_replay_of_a_recording(model, tmp_path):
    from pcckit.viz.view import Viewer

    run = tmp_path / "run.mcap"
    subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle", "--duration", "0.5",
                    "--record", str(run), "--json"], check=True, capture_output=True)
    viewer = Viewer(model, replay=run, port=free_port())
    viewer.start()
    try:
        assert wait_until(lambda: viewer.state()["sim_time"] > 0.5, 10)
        viewer.replay_clock = 1.9  # as the time slider would
        assert wait_until(lambda: abs(viewer.state()["sim_time"] - 1.9) < 0.05, 5)
        k = viewer.replay.index(1.9)
        from pcckit.symbolic import model_functions

        tip = np.asarray(model_functions(model).tip_pose(viewer.replay.u["true"][k])[0], float).ravel()
        assert wait_until(lambda: np.linalg.norm(viewer.state()["tips"]["true"] - tip) < 0.01, 5)
    finally:
        viewer.stop()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "view", "--replay", str(bad), "--port",
                           str(free_port())], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "not a pcckit recording" in proc.stderr


def test_ctrl_c_stops_cleanly():
    # a shell's background job ignores SIGINT, and children inherit that: give the server the default
    proc = subprocess.Popen([sys.executable, "-m", "pcckit.cli", "view", "--port", str(free_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = proc.stdout.readline()
        while line and "pcckit view: http" not in line:
            line = proc.stdout.readline()
        assert "pcckit view: http://127.0.0.1:" in line
        time.sleep(1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0 and "Traceback" not in err and "stopped" in err
    finally:  # never leave a server running behind a failed test
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_the_ekf_view_draws_the_tip_covariance_ellipsoid(model):
    """--estimator ekf: the ellipsoid at the estimated tip has the covariance's eigenvectors as axes
    and, as semi-axes, the square roots of its eigenvalues times the 95 % chi-square (3 dof) radius."""
    from scipy.stats import chi2

    from pcckit.viz.view import Viewer

    viewer = Viewer(model, "qp", port=free_port(), estimator="ekf")
    viewer.start()
    try:
        deadline = time.monotonic() + 30
        while viewer.state()["tip_ellipsoid"] is None and time.monotonic() < deadline:
            time.sleep(0.05)
        with viewer.lock:
            viewer.paused = True
        time.sleep(0.3)  # the last frame drawn with the loop at rest
        with viewer.lock:
            est = viewer.loop.estimate
            viewer._draw_all()
        e = viewer.state()["tip_ellipsoid"]
        w, V = np.linalg.eigh(est.tip_covariance)
        np.testing.assert_allclose(e["semi_axes"], math.sqrt(chi2.ppf(0.95, 3)) * np.sqrt(w), rtol=1e-6)
        np.testing.assert_allclose(np.abs(e["axes"].T @ V), np.eye(3), atol=1e-9)
        np.testing.assert_allclose(e["centre"], est.tip_position)
        viewer._panel()
        assert "EKF-estimated" in viewer.gui_status.content and "95 % ellipsoid" in viewer.gui_status.content
    finally:
        viewer.stop()


def test_the_rod_view_draws_the_estimated_and_the_applied_tip_force(model):
    """--estimator rod --plant disks --load steps+sine: the estimated tip force's arrow starts at the
    rod estimate's tip and ends FORCE_SCALE metres per newton along its force; the applied load's
    starts at the plant's tip with the load function's force at that time; the panel gives both."""
    from pcckit.sim.rod_plant import tip_load
    from pcckit.viz.view import FORCE_SCALE, Viewer

    with pytest.raises(ValueError, match="rod plant"):
        Viewer(model, "qp", port=free_port(), estimator="rod")
    viewer = Viewer(model, "qp", port=free_port(), estimator="rod", plant="disks", load="steps+sine")
    viewer.start()
    try:
        deadline = time.monotonic() + 60
        while not (viewer.state()["tip_force"].keys() >= {"estimated", "true"} and viewer.sim_time > 1.2) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        with viewer.lock:
            viewer.paused = True
        time.sleep(0.3)
        with viewer.lock:
            est, t = viewer.loop.estimate, viewer.sim_time
            tip = viewer.loop.plant.tip_position()
            viewer._draw_all()
        arrows = viewer.state()["tip_force"]
        e, a = arrows["estimated"], arrows["true"]
        np.testing.assert_allclose(e["start"], est.tip_position)
        np.testing.assert_allclose(e["end"], est.tip_position + FORCE_SCALE * est.tip_force)
        np.testing.assert_allclose(a["force"], tip_load("steps+sine")(t - viewer.loop.dt), atol=1e-12)
        np.testing.assert_allclose(a["start"], tip)
        assert np.linalg.norm(a["force"]) > 0.1  # the load is on: 1.2 s in, the steps' +x and the sine
        viewer._panel()
        assert "tip force estimated" in viewer.gui_status.content and "tip force applied" in viewer.gui_status.content
    finally:
        viewer.stop()
