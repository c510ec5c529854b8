"""Any number of sections: FK, IK (6-DOF and position-only), tendon lengths and both controllers,
C (built with ASan/UBSan, tests/c/parity.c) against Python, and poses and tendon lengths
recomputed independently in numpy/scipy (not CasADi)."""

import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcckit.native.cbuild import c_runtime_dir, generated_dir
from pcckit.native.clib import CLibrary
from pcckit.sim.control import PIDCascade, QPController
from pcckit.solvers.fk import solve_fk
from pcckit.geometry import to_bending
from pcckit.solvers.ik import Target, solve_ik
from pcckit.symbolic import model_functions
from pcckit.model import parse_model

from conftest import arr

ROOT = Path(__file__).resolve().parents[1]
SAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


def section_model(n: int):
    """n sections of varied length, pitch radius, tendon count (3 or 4) and bending bound."""
    sections = [{"length": 0.06 + 0.01 * (i % 4), "pitch_radius": 0.008 + 0.001 * (i % 3),
                 "tendon_angles_deg": [15.0 * i + a for a in ((0, 120, 240) if i % 2 else (0, 90, 180, 270))],
                 "max_bending": 1.2 + 0.1 * (i % 3)} for i in range(n)]
    return parse_model({"name": f"sections-{n}", "sections": sections})


# ---- independent kinematics (numpy/scipy) -----------------------------------------------------

def section_map(u2, length, s=1.0):
    """Rotation and translation of the first fraction s of a section bent by u2 (eqs. (1), (8));
    for an array of fractions, stacked: (k, 3, 3) and (k, 3)."""
    f = np.atleast_1d(np.asarray(s, float))
    w = np.outer(f, np.asarray(u2, float))
    a = np.hypot(w[:, 0], w[:, 1])
    sinc, versc = np.sinc(a / np.pi), 0.5 * np.sinc(a / (2 * np.pi)) ** 2  # sin a / a, (1 - cos a) / a^2
    t = length * f[:, None] * np.column_stack([versc * w[:, 0], versc * w[:, 1], sinc])
    R = Rotation.from_rotvec(np.column_stack([-w[:, 1], w[:, 0], np.zeros(len(f))])).as_matrix()
    return (R[0], t[0]) if np.ndim(s) == 0 else (R, t)


def tip_pose_numpy(model, u):
    R, p = np.eye(3), np.zeros(3)
    for i, sec in enumerate(model.sections):
        Ri, ti = section_map(u[2 * i: 2 * i + 2], sec.length)
        p, R = p + R @ ti, R @ Ri
    return p, R


def tendon_lengths_numpy(model, u, points=400):
    """Each tendon's path length, integrated along the arcs it runs through (chords of 400 points)."""
    out = []
    for i, sec in enumerate(model.sections):
        for theta in sec.tendon_angles:
            hole = sec.pitch_radius * np.array([math.cos(theta), math.sin(theta), 0.0])
            total = 0.0
            for j in range(i + 1):
                R, t = section_map(u[2 * j: 2 * j + 2], model.sections[j].length, np.linspace(0.0, 1.0, points))
                pts = t + R @ hole
                total += float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
            out.append(total)
    return np.array(out)


def gravity_numpy(model, u):
    """Gravity direction (0, 0, 1) of the base seen in every end disk's frame."""
    R, out = np.eye(3), []
    for i, sec in enumerate(model.sections):
        R = R @ section_map(u[2 * i: 2 * i + 2], sec.length)[0]
        out.append(R.T @ np.array([0.0, 0.0, 1.0]))
    return np.concatenate(out)


def roll_pitch(g):
    g = g.reshape(-1, 3)
    return np.column_stack([np.arctan2(g[:, 1], g[:, 2]), -np.arcsin(np.clip(g[:, 0], -1, 1))]).ravel()


# ---- the sanitized C driver ---------------------------------------------------------------------

def build_driver(gen: Path, folder: Path) -> Path:
    rt = c_runtime_dir()
    inc = ["-I", str(rt / "include"), "-I", str(gen), "-I", str(gen / "qp_double"),
           "-I", str(gen / "qp" / "inc" / "public"), "-I", str(gen / "qp" / "inc" / "private")]
    objs = []
    for src in sorted((gen / "qp" / "src").glob("*.c")) + [gen / "qp_double" / "pccqp_workspace.c"]:
        obj = folder / (src.stem + ".o")
        subprocess.run(["gcc", "-std=c99", "-O1", "-w", *inc, "-c", str(src), "-o", str(obj)], check=True)
        objs.append(str(obj))
    strict = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", *SAN, *inc, "-DPCC_WITH_LANES=1"]
    for src in (gen / "pcc_functions_double.c", gen / "pcc_lanes_double.c"):
        # the generated straight-line code, sanitized at -O0: at -O1 it took 75 of the 80 s for 8 sections
        obj = folder / (src.stem + ".o")
        proc = subprocess.run(["gcc", "-O0", *strict, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        objs.append(str(obj))
    exe = folder / "parity"
    proc = subprocess.run(["gcc", "-O1", "-g", *strict, str(ROOT / "tests" / "c" / "parity.c"),
                           str(rt / "src" / "pcckit.c"), str(rt / "src" / "pcc_control.c"), *objs,
                           "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return exe


def run_driver(exe, commands):
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    text = "\n".join(" ".join(c if isinstance(c, str) else repr(float(c)) for c in cmd) for cmd in commands) + "\n"
    proc = subprocess.run([str(exe)], input=text, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0 and "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, \
        proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == len(commands)
    return [np.array(line.split(), dtype=float) if line != "ok" else None for line in lines]


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_section_count_parity_under_sanitizers(tmp_path, monkeypatch, n):
    monkeypatch.setenv("PCCKIT_CACHE", str(tmp_path / "cache"))
    model = section_model(n)
    fns = model_functions(model)
    nu, M = model.n_config, model.n_tendons
    gen = generated_dir(model)
    exe = build_driver(gen, tmp_path)
    rng = np.random.default_rng(100 + n)
    configs = [np.zeros(nu)]
    for k in range(8):
        a = np.array(model.max_bending) * np.sqrt(rng.uniform(0, 1, n)) * 0.9
        if k == 1:
            a = 10 ** rng.uniform(-8, -3, n)  # near straight
        configs.append(to_bending(np.column_stack([a, rng.uniform(-np.pi, np.pi, n)])))

    commands, expect = [], []
    for u in configs:
        p, R = tip_pose_numpy(model, u)
        rp = roll_pitch(gravity_numpy(model, u))
        noisy = [rp + rng.normal(0, 1e-3, rp.size) for _ in range(3)]
        commands += [("fk", *rp), ("fkk", "3", *np.concatenate(noisy)), ("ik", *p, *R.ravel(order="F")),
                     ("ikp", *p), ("len", *u), ("tip", *u)]
        expect.append((u, p, R, rp, noisy))
    got = iter(run_driver(exe, commands))
    for u, p, R, rp, noisy in expect:
        # FK: the readings' configuration, equal to Python, and the same tilts recomputed in numpy
        fk = next(got)
        assert fk[0] == 0 and fk[1] == 0
        np.testing.assert_allclose(fk[2: 2 + nu], solve_fk(model, rp).u, atol=1e-9)
        np.testing.assert_allclose(gravity_numpy(model, fk[2: 2 + nu]), gravity_numpy(model, u), atol=1e-9)
        fkk = next(got)
        py = solve_fk(model, np.array(noisy))
        assert fkk[0] == 0 and py.converged
        np.testing.assert_allclose(fkk[2: 2 + nu], py.u, atol=1e-9)
        np.testing.assert_allclose(fkk[-1], py.residual, rtol=1e-9)
        # 6-DOF IK: converged, the same steps as Python, the pose recomputed in numpy
        ik = next(got)
        py = solve_ik(model, Target(p, R))
        assert ik[0] == 0 and py.converged and ik[1] == py.iterations
        uc = ik[2: 2 + nu]
        if n <= 3:  # beyond 3 sections a 6-DOF pose leaves a null space that round-off moves along
            np.testing.assert_allclose(uc, py.u, atol=1e-9)
        pc, Rc = tip_pose_numpy(model, uc)
        assert np.linalg.norm(pc - p) < 1e-9 and np.linalg.norm(Rc - R) < 1e-8
        # position-only IK: converged, position recomputed in numpy, close to Python's configuration
        ikp = next(got)
        py = solve_ik(model, Target(p))
        assert ikp[0] == 0 and py.converged
        assert np.linalg.norm(tip_pose_numpy(model, ikp[2: 2 + nu])[0] - p) < 1e-9
        if n <= 2:
            np.testing.assert_allclose(ikp[2: 2 + nu], py.u, atol=1e-6)
        # tendon lengths and tip pose: CasADi to round-off, numpy integration to its accuracy
        lengths = next(got)
        assert lengths[0] == 0
        np.testing.assert_allclose(lengths[1:], arr(fns.tendon_lengths(u)[0]).ravel(), atol=1e-14)
        np.testing.assert_allclose(lengths[1:], tendon_lengths_numpy(model, u), atol=1e-7)
        tip = next(got)
        np.testing.assert_allclose(tip[1:4], p, atol=1e-14)
        np.testing.assert_allclose(tip[4:].reshape(3, 3, order="F"), R, atol=1e-14)

    # controllers: the sanitized build against the Python bindings' library, step by step
    lib = CLibrary(model, "double")
    pid, qp = PIDCascade(model, lib), QPController(model, lib)
    commands, inputs = [("reset",)], []
    for k in range(6):
        uc = configs[1 + k % 8] * 0.5
        ud = uc + rng.normal(0, 0.02, nu)
        att, rate, mv = roll_pitch(gravity_numpy(model, uc)), rng.normal(0, 0.01, 2 * n), rng.normal(0, 1e-3, M)
        pd = tip_pose_numpy(model, ud)[0]
        L = arr(fns.tendon_lengths(uc)[0]).ravel() - model.plant.tendon_slack - rng.uniform(1e-4, 6e-4, M)
        dpd, dud = rng.normal(0, 0.01, 3), rng.normal(0, 0.05, nu)
        commands += [("pid", *ud, *uc, *att, *rate, *mv), ("qp", *pd, *dpd, *ud, *dud, *uc, *L)]
        inputs.append((ud, uc, att, rate, mv, pd, dpd, dud, L))
    got = run_driver(exe, commands)[1:]
    v_max = model.plant.motor_max_velocity
    for k, (ud, uc, att, rate, mv, pd, dpd, dud, L) in enumerate(inputs):
        c_pid, c_qp = got[2 * k], got[2 * k + 1]
        assert c_pid[0] == 0 and c_qp[0] == 0
        np.testing.assert_allclose(c_pid[1:], pid.step(ud, uc, att, rate, mv), rtol=1e-9, atol=1e-12)
        cmd = qp.step(pd, dpd, ud, dud, uc, L)
        np.testing.assert_allclose(c_qp[1:], cmd, atol=1e-9 * v_max)
        assert np.all(np.abs(cmd) <= v_max * (1 + 1e-9))
    qp.close()
