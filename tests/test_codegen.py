"""Generated C: deterministic and committed, warnings-clean, equal to CasADi, C solvers as good as Python."""

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pcckit.codegen.casadi_c import to_single_precision
from pcckit.codegen.generate import c_functions, check, generate
from pcckit.codegen.manifest import C_FUNCTIONS, default_output_dir
from pcckit.native.clib import RUNTIME_INCLUDE, RUNTIME_SRC, CLibrary, load
from pcckit.solvers.fk import solve_fk
from pcckit.geometry import rotation_to_quaternion, to_bending
from pcckit.solvers.ik import Target, solve_ik
from pcckit.model import load_model
from pcckit.symbolic import model_functions
from pcckit.symbolic.functions import START_COUNT

from conftest import arr

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]


def configs(rng, n, near_straight=True):
    out = []
    for k in range(n):
        a = np.pi / 2 * np.sqrt(rng.uniform(0, 1, 3))
        if near_straight and k % 4 == 0:
            a = 10 ** rng.uniform(-9, -2, 3)
        out.append(to_bending(np.column_stack([a, rng.uniform(-np.pi, np.pi, 3)])))
    out.append(np.zeros(6))
    return out


def test_committed_output_is_current(model):
    assert check(model, default_output_dir(model)) == []


def test_generation_is_deterministic(tmp_path, model):
    a, b = generate(model, tmp_path / "a"), generate(model, tmp_path / "b")
    for x, y in zip(a, b):
        assert x.read_bytes() == y.read_bytes()
    header = (tmp_path / "a" / "pcc_model.h").read_text()
    assert model.content_sha256 in header and "3.8.2" in header


def test_check_detects_a_stale_file(tmp_path, model):
    generate(model, tmp_path)
    f = tmp_path / "pcc_model.h"
    text = f.read_text()
    stale = text.replace(f"#define PCC_N_STARTS {START_COUNT} ", f"#define PCC_N_STARTS {START_COUNT - 1} ")
    assert stale != text
    f.write_text(stale)
    assert check(model, tmp_path) == [str(f)]


def test_single_precision_rewrite():
    code = "a=sin(x)+sqrt(1.5e-02)*2.+atan2(y,x); b=casadi_sq(x); c=arg[1]; d=x1.5;"
    out = to_single_precision(code)
    assert out == "a=sinf(x)+sqrtf(1.5e-02f)*2.f+atan2f(y,x); b=casadi_sq(x); c=arg[1]; d=x1.5;"


def test_float_code_has_no_double_maths(model):
    code = (default_output_dir(model) / "pcc_functions_float.c").read_text()
    body = code[code.index("static int casadi_f0"):]
    assert "double" not in body
    for fn in ("sin(", "cos(", "sqrt(", "atan2("):
        assert f" {fn}" not in body and f"={fn}" not in body and f"({fn}" not in body
    lanes = (default_output_dir(model) / "pcc_lanes_float.c").read_text()
    assert "double" not in lanes and "LV_CONST(1.0)" not in lanes


@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("precision", ["double", "float"])
def test_compiles_warnings_clean(tmp_path, model, cc, precision):
    gen = default_output_dir(model)
    flags = STRICT + (["-DPCC_FLOAT", "-Wdouble-promotion"] if precision == "float" else [])
    lanes = gen / f"pcc_lanes_{precision}.c"
    for src, extra in ((RUNTIME_SRC, []), (RUNTIME_SRC, ["-DPCC_WITH_LANES=1", "-DPCC_LANES_AVX2=1"]),
                       (RUNTIME_SRC, ["-DPCC_WITH_ESTIMATOR=1"]), (lanes, []), (lanes, ["-DPCC_LANES_PORTABLE"])):
        proc = subprocess.run([cc, *flags, *extra, "-O1", "-c", "-I", str(RUNTIME_INCLUDE), "-I", str(gen), str(src), "-o",
                               str(tmp_path / (src.stem + ".o"))], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.parametrize("cc", COMPILERS)
def test_every_generated_file_compiles_at_the_runtimes_flags(tmp_path, model, cc):
    """Each C file of the committed output, with the flags the C build gives it (pcckit.native.cbuild):
    the generated functions, estimator and lanes at GENERATED_CFLAGS, the statics at STATICS_CFLAGS,
    all under -Werror (float: -Wdouble-promotion too); OSQP's third-party sources at QP_CFLAGS."""
    from pcckit.codegen.manifest import read_manifest
    from pcckit.native.cbuild import GENERATED_CFLAGS, QP_CFLAGS, STATICS_CFLAGS

    gen = default_output_dir(model)
    sources = sorted(rel for rel in read_manifest(gen)["files"] if rel.endswith(".c"))
    assert any(rel.startswith("pcc_statics_") for rel in sources) and any("estimator" in rel for rel in sources)
    for rel in sources:
        precision = "float" if rel.endswith("_float.c") or rel.startswith("qp_float/") else "double"
        if rel.startswith("qp"):
            flags = QP_CFLAGS
        elif rel.startswith("pcc_statics_"):
            flags = STATICS_CFLAGS
        else:
            flags = GENERATED_CFLAGS + (["-DPCC_FLOAT", "-Wdouble-promotion"] if precision == "float" else [])
        includes = ["-I", str(RUNTIME_INCLUDE), "-I", str(gen), "-I", str(gen / f"qp_{precision}"),
                    "-I", str(gen / "qp" / "inc" / "public"), "-I", str(gen / "qp" / "inc" / "private")]
        proc = subprocess.run([cc, *flags, *includes, "-c", str(gen / rel), "-o", str(tmp_path / "x.o")],
                              capture_output=True, text=True)
        assert proc.returncode == 0, (rel, proc.stderr[-3000:])


@pytest.mark.parametrize("cc", COMPILERS)
def test_the_statics_runtime_and_its_example_compile_warnings_clean(tmp_path, model, cc):
    """The rod statics' and the rod estimator's runtime sources, and the estimator's replay example,
    at the statics' flags under -Werror -pedantic, against the committed statics."""
    from pcckit.native.cbuild import STATICS_CFLAGS, statics_sources

    gen = default_output_dir(model)
    runtime = RUNTIME_INCLUDE.parent
    for src in [p for p in statics_sources() if p.suffix == ".c"] + [runtime / "examples" / "rod_est_replay.c"]:
        proc = subprocess.run([cc, *STATICS_CFLAGS, "-I", str(RUNTIME_INCLUDE), "-I", str(gen), "-c", str(src), "-o",
                               str(tmp_path / "x.o")], capture_output=True, text=True)
        assert proc.returncode == 0, (src.name, proc.stderr[-3000:])


@pytest.mark.parametrize("precision, rtol", [("double", 1e-12), ("float", 1e-4)])
def test_parity_with_casadi(model, fns, precision, rtol):
    lib = load(model, precision)
    rng = np.random.default_rng(5)
    funcs = {f.name()[len("pccgen_"):]: f for f in c_functions(model)}
    worst = 0.0
    for u in configs(rng, 30):
        for name in C_FUNCTIONS:
            f = funcs[name]
            args = []
            for i in range(f.n_in()):
                r, c = f.size_in(i)
                if f.name_in(i) == "u" and r == 6:
                    args.append(u)
                elif f.name_in(i) in ("zeta", "u"):
                    args.append(u[:2])
                elif f.name_in(i) == "xi":
                    args.append(np.column_stack([np.hypot(u[0::2], u[1::2]), rng.uniform(-3, 3, 3)]).ravel())
                elif (r, c) == (3, 3):
                    args.append(arr(__import__("pcckit.geometry", fromlist=["x"]).quaternion_to_rotation(rng.normal(size=4))))
                else:
                    args.append(rng.normal(size=r * c))
            expect = [arr(x) for x in f(*args)] if f.n_out() > 1 else [arr(f(*args))]
            got = lib.evaluate(name, *args)
            for e, g in zip(expect, got):
                scale = max(1.0, float(np.max(np.abs(e))))
                err = float(np.max(np.abs(e.reshape(g.shape, order="F") - g))) / scale
                worst = max(worst, err)
                assert err <= rtol, (name, err)
    assert worst > 0 or precision == "double"


def pose_targets(fns, rng, n):
    out = []
    for u in configs(rng, n):
        p, R = fns.tip_pose(u)
        out.append(Target(arr(p).ravel(), arr(R)))
    return out


def test_c_ik_matches_python(model, fns):
    lib = load(model, "double")
    targets = pose_targets(fns, np.random.default_rng(7), 120)
    csol = lib.ik_batch(targets)
    for t, c in zip(targets[:40], csol[:40]):
        py = solve_ik(model, t)
        assert c.converged == py.converged and c.iterations == py.iterations
        np.testing.assert_allclose(c.u, py.u, atol=1e-10)
    assert all(c.converged and c.position_error <= 1e-9 and c.orientation_error <= 1e-9 for c in csol)
    pos = [Target(t.position) for t in targets[:40]]
    for t, c in zip(pos, lib.ik_batch(pos)):
        assert c.converged and c.position_error <= 1e-9 and c.orientation_error is None
        assert np.linalg.norm(c.u - solve_ik(model, t).u) < 1e-6


def test_c_float_ik_and_fk(model, fns):
    lib = load(model, "float")
    rng = np.random.default_rng(8)
    targets = pose_targets(fns, rng, 200)
    sols = lib.ik_batch(targets)
    ok = [s.position_error <= 2e-6 and s.orientation_error <= 2e-5 for s in sols]
    assert np.mean(ok) >= 0.97
    us = configs(rng, 100)
    fk = lib.fk_batch([arr(fns.imu_roll_pitch(u)).ravel() for u in us])
    assert max(np.max(np.abs(s.u - u)) for s, u in zip(fk, us)) < 1e-3


def test_c_fk_matches_python(model, fns):
    lib = load(model, "double")
    us = configs(np.random.default_rng(9), 200)
    readings = [arr(fns.imu_roll_pitch(u)).ravel() for u in us]
    for s, u, r in zip(lib.fk_batch(readings), us, readings):
        assert s.converged
        np.testing.assert_allclose(arr(fns.imu_gravity(s.u)).ravel(), arr(fns.imu_gravity(u)).ravel(), atol=1e-12)
        np.testing.assert_allclose(s.u, solve_fk(model, r).u, atol=1e-10)
    paper = lib.fk(readings[1], "paper-gd")
    py = solve_fk(model, readings[1], "paper-gd")
    assert paper.iterations == py.iterations
    np.testing.assert_allclose(paper.u, py.u, atol=1e-9)


def test_c_paper_ik_matches_python(model, fns):
    from pcckit.solvers.ik import IKSettings, solve_ik_paper_batch

    lib = load(model, "double")
    t = pose_targets(fns, np.random.default_rng(10), 1)[0]
    c = lib.ik(t, "paper-gd", paper_max_iter=300)
    py = solve_ik_paper_batch(model, [t], IKSettings(paper_max_iter=300))[0]
    np.testing.assert_allclose(c.u, py.u, atol=1e-9)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_rejects_nan_and_writes_no_nan(model, precision):
    lib = load(model, precision)
    for pos, R in (([0, math.nan, 0.3], None), ([0, 0, 0.3], np.full((3, 3), math.inf)), ([math.inf, 0, 0], np.eye(3))):
        st, u, info = lib.status_of_ik(pos, R)
        assert st == -1 and np.all(u == 0) and info.status == -1
    st, u, info = lib.status_of_fk([0.1, 0.2, math.nan, 0, 0, 0])
    assert st == -1 and np.all(u == 0)
    st, u, info = lib.status_of_ik([0, 0, 0.5])  # unreachable: the nearest reachable pose, finite
    # (float stops in the flat valley of the straight pose's second-order height, short of
    # stationarity to float rounding: not claimed as nearest)
    assert st in ((2,) if precision == "double" else (1, 2))
    assert np.all(np.isfinite(u)) and abs(info.position_error - 0.14) < 1e-5


@pytest.mark.parametrize("n", [2, 4])
def test_generate_compile_run_other_section_counts(tmp_path, monkeypatch, n):
    monkeypatch.setenv("PCCKIT_CACHE", str(tmp_path / "cache"))
    path = tmp_path / f"robot{n}.toml"
    path.write_text(f'name = "robot{n}"\n' + "".join(
        f"[[sections]]\nlength = {0.08 + 0.02 * i}\npitch_radius = 0.01\ntendon_angles_deg = [0, 90, 180, 270]\nmax_bending = 1.3\n"
        for i in range(n)))
    m = load_model(path)
    f = model_functions(m)
    lib = CLibrary(m, "double")
    assert str(tmp_path / "cache") in str(lib.path)
    rng = np.random.default_rng(n)
    for _ in range(20):
        u = to_bending(np.column_stack([1.3 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(-np.pi, np.pi, n)]))
        p, R = f.tip_pose(u)
        # redundant robots need longer attempts than the defaults (tuned for three sections)
        s = lib.ik(Target(arr(p).ravel(), arr(R)), max_iter=60, max_restarts=24)
        assert s.position_error < 1e-8
        fk = lib.fk(arr(f.imu_roll_pitch(u)).ravel())
        np.testing.assert_allclose(arr(f.imu_gravity(fk.u)).ravel(), arr(f.imu_gravity(u)).ravel(), atol=1e-12)
