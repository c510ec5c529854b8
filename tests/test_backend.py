"""The C backend's trust: content-addressed cache, concurrent and killed first uses, broken
libraries, threads, controllers that share nothing, safe model names and generated strings,
generate's manifest."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pcckit.codegen.cstrings import c_string
from pcckit.codegen.generate import generate
from pcckit.codegen.manifest import MANIFEST, GenerateError, inside
from pcckit.native import cbuild
from pcckit.native.clib import CLibrary, load
from pcckit.sim.control import QPController
from pcckit.geometry import to_bending
from pcckit.solvers.ik import Target, solve_ik
from pcckit.model import ModelError, load_model, parse_model
from pcckit.symbolic import model_functions

from conftest import arr

SECTION = {"length": 0.1, "pitch_radius": 0.01, "tendon_angles_deg": [0, 120, 240], "max_bending": 1.5}
MODEL_TOML = 'name = "racer"\n' + "".join(
    f"[[sections]]\nlength = {L}\npitch_radius = 0.01\ntendon_angles_deg = [0, 120, 240]\nmax_bending = 1.4\n"
    for L in (0.09, 0.11))


def random_targets(fns, rng, n, n_sections=3):
    out = []
    for _ in range(n):
        u = to_bending(np.column_stack([1.4 * np.sqrt(rng.uniform(0, 1, n_sections)),
                                        rng.uniform(-np.pi, np.pi, n_sections)]))
        p, R = fns.tip_pose(u)
        out.append(Target(arr(p).ravel(), arr(R)))
    return out


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("PCCKIT_CACHE", str(folder))
    return folder


def test_same_name_different_models_never_share_a_library(cache):
    """Two in-memory models named alike get their own generated C and library (the cache key is
    the content); each solves its own kinematics."""
    a = parse_model({"name": "twin", "sections": [SECTION, SECTION]})
    b = parse_model({"name": "twin", "sections": [SECTION, {**SECTION, "length": 0.14}]})
    assert a.content_sha256 != b.content_sha256
    la, lb = load(a), load(b)
    assert la.path != lb.path
    for model in (a, b):
        fns = model_functions(model)
        for t in random_targets(fns, np.random.default_rng(3), 5, 2):
            sol = solve_ik(model, t, backend="c")
            assert sol.converged
            assert np.linalg.norm(arr(fns.tip_pose(sol.u)[0]).ravel() - t.position) < 1e-9


def test_cache_key_covers_versions_and_runtime_sources(cache, monkeypatch):
    model = parse_model({"name": "keyed", "sections": [SECTION, SECTION]})
    first = cbuild.build_library(model)
    monkeypatch.setattr(cbuild, "_versions", lambda: {"pcckit": "9.9", "casadi": "3.8.2", "osqp": "1.1.3"})
    assert cbuild.build_library(model) != first
    monkeypatch.undo()
    monkeypatch.setenv("PCCKIT_CACHE", str(cache))
    monkeypatch.setattr(cbuild, "CFLAGS", cbuild.CFLAGS + ["-DPCC_UNUSED_FLAG"])
    assert cbuild.build_library(model) != first


def _solve_script(model_path, out_path):
    return textwrap.dedent(f"""
        import json, numpy as np
        from pcckit.model import load_model
        from pcckit.symbolic import model_functions
        from pcckit.solvers.ik import Target, solve_ik
        m = load_model({str(model_path)!r})
        fns = model_functions(m)
        p, R = fns.tip_pose(np.array([0.3, 0.1, -0.2, 0.5]))
        s = solve_ik(m, Target(np.asarray(p).ravel(), np.asarray(R)), backend="c")
        json.dump({{"converged": s.converged, "u": s.u.tolist()}}, open({str(out_path)!r}, "w"))
    """)


def test_concurrent_first_uses_wait_for_one_build(tmp_path, cache):
    model_path = tmp_path / "racer.toml"
    model_path.write_text(MODEL_TOML)
    procs = [subprocess.Popen([sys.executable, "-c", _solve_script(model_path, tmp_path / f"out{k}.json")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(4)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-2000:]
    for k in range(4):
        results.append(json.loads((tmp_path / f"out{k}.json").read_text()))
    assert all(r["converged"] for r in results) and all(r["u"] == results[0]["u"] for r in results)
    entries = sorted(p.name for p in cache.iterdir() if not p.name.startswith("."))
    assert [e.split("-")[1] for e in entries] == ["fns", "gen", "lib"]  # one of each, no half-built folder
    assert not [p for p in cache.iterdir() if p.name.startswith(".pcckit-tmp-")]


def test_killed_first_use_leaves_nothing_that_loads(tmp_path, cache):
    model_path = tmp_path / "racer.toml"
    model_path.write_text(MODEL_TOML)
    script = _solve_script(model_path, tmp_path / "out.json")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    building = ".pcckit-tmp-pcckit-lib-"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not (
            cache.is_dir() and any(p.name.startswith(building) and any(p.iterdir()) for p in cache.iterdir())):
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)  # in the middle of compiling the library
    proc.wait()
    assert any(p.name.startswith(building) for p in cache.iterdir())
    assert not any(p.name.startswith("pcckit-lib-") for p in cache.iterdir())
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads((tmp_path / "out.json").read_text())["converged"]
    assert not any(p.name.startswith(".pcckit-tmp-") for p in cache.iterdir())  # the leftover is cleaned


@pytest.mark.parametrize("damage", ["truncate", "garbage", "marker", "missing"])
def test_broken_library_is_rebuilt_never_loaded(tmp_path, cache, damage):
    model_path = tmp_path / "racer.toml"
    model_path.write_text(MODEL_TOML)
    script = _solve_script(model_path, tmp_path / "out.json")
    assert subprocess.run([sys.executable, "-c", script], timeout=600).returncode == 0
    [entry] = [p for p in cache.iterdir() if p.name.startswith("pcckit-lib-")]
    lib = entry / cbuild.LIBRARY
    good = lib.read_bytes()
    if damage == "truncate":
        lib.write_bytes(good[: len(good) // 3])
    elif damage == "garbage":
        lib.write_bytes(good[:1000] + b"\0" * 5000 + good[6000:])
    elif damage == "marker":
        marker = json.loads((entry / cbuild.MARKER).read_text())
        (entry / cbuild.MARKER).write_text(json.dumps({**marker, "model_sha256": "0" * 64}))
    else:
        (entry / cbuild.MARKER).unlink()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]  # no SIGBUS, no crash: rebuilt
    assert (entry / cbuild.LIBRARY).read_bytes() == good
    assert json.loads((tmp_path / "out.json").read_text())["converged"]


def test_library_checks_its_model_hash_at_load(cache, monkeypatch):
    """A library of another model (here: handed over on purpose) is refused when it loads."""
    import pcckit.native.clib as clib

    a = parse_model({"name": "hashy", "sections": [SECTION, SECTION]})
    b = parse_model({"name": "hashy", "sections": [SECTION, {**SECTION, "length": 0.2}]})
    path_a = cbuild.build_library(a)
    monkeypatch.setattr(clib, "build_library", lambda model, precision="double", estimator=False: path_a)
    with pytest.raises(cbuild.BuildError, match="model hash"):
        CLibrary(b)


def test_cache_clear_removes_only_pcckit_entries(cache):
    model = parse_model({"name": "clearing", "sections": [SECTION, SECTION]})
    cbuild.build_library(model)
    (cache / "notes.txt").write_text("mine")
    (cache / "my-folder").mkdir()
    removed = cbuild.clear_cache()
    left = sorted(p.name for p in cache.iterdir() if not p.name.endswith(".lock"))  # locks stay: others may hold them
    assert removed and left == ["my-folder", "notes.txt"]


def test_cache_clear_leaves_a_build_in_progress(cache):
    from filelock import FileLock

    model = parse_model({"name": "busy", "sections": [SECTION, SECTION]})
    entry = cbuild.build_library(model).parent
    other = parse_model({"name": "idle", "sections": [SECTION, {**SECTION, "length": 0.2}]})
    idle = cbuild.build_library(other).parent
    with FileLock(str(cache / f".{entry.name}.lock")):  # as a process building it holds it
        removed = cbuild.clear_cache()
    assert entry.exists() and not idle.exists() and idle in removed and entry not in removed
    assert (cache / f".{entry.name}.lock").exists()


def test_cache_root_is_private(tmp_path, monkeypatch):
    import stat

    root = tmp_path / "fresh" / "cache"
    monkeypatch.setenv("PCCKIT_CACHE", str(root))
    cbuild._prepare_root()
    assert stat.S_IMODE(root.stat().st_mode) == 0o700
    root.chmod(0o777)
    with pytest.raises(cbuild.BuildError, match="writable by others"):
        cbuild._prepare_root()
    res = subprocess.run([sys.executable, "-m", "pcckit.cli", "ik", "--position", "0", "0", "0.36",
                          "--backend", "c"], capture_output=True, text=True, env={**os.environ, "PCCKIT_CACHE": str(root)})
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "writable by others" in res.stderr
    root.chmod(0o700)
    if os.getuid() == 0:  # as root (CI): a root owned by another user is refused too
        os.chown(root, 65534, 65534)
        with pytest.raises(cbuild.BuildError, match="another user"):
            cbuild._prepare_root()
        os.chown(root, 0, 0)


def test_threads_share_no_state(model, fns):
    """8 threads solving 8000 targets on one library: every answer equals the serial one."""
    lib = load(model)
    targets = random_targets(fns, np.random.default_rng(5), 8000)
    serial = [lib.ik(t) for t in targets[:800]]
    with ThreadPoolExecutor(8) as ex:
        par = list(ex.map(lambda t: solve_ik(model, t, backend="c"), targets))
    for s, p in zip(serial, par):
        assert p.converged == s.converged and np.array_equal(p.u, s.u)
    for t, p in zip(targets, par):
        assert not p.converged or np.linalg.norm(p.tip_position - t.position) <= 1e-9
    assert sum(p.converged for p in par) >= 7990


def test_python_backend_from_threads(model, fns):
    targets = random_targets(fns, np.random.default_rng(6), 32)
    serial = [solve_ik(model, t) for t in targets]
    with ThreadPoolExecutor(4) as ex:
        par = list(ex.map(lambda t: solve_ik(model, t), targets))
    assert all(np.array_equal(a.u, b.u) for a, b in zip(serial, par))


def _qp_inputs(model, k):
    fns = model_functions(model)
    rng = np.random.default_rng(k)
    uc = rng.uniform(-0.4, 0.4, model.n_config)
    L = arr(fns.tendon_lengths(uc)[0]).ravel() - model.plant.tendon_slack - 3e-4
    ud = uc + rng.normal(0, 0.03, model.n_config)
    return arr(fns.tip_pose(ud)[0]).ravel(), np.zeros(3), ud, np.zeros(model.n_config), uc, L


def test_qp_controllers_share_no_workspace(model):
    """Interleaved steps and resets of one controller leave another's commands unchanged (OSQP's
    warm start is per controller), also from two threads at once."""
    inputs_a = [_qp_inputs(model, k) for k in range(20)]
    inputs_b = [_qp_inputs(model, 100 + k) for k in range(20)]
    alone = QPController(model)
    ref = [alone.step(*x) for x in inputs_a]
    alone.close()
    a, b = QPController(model), QPController(model)
    got = []
    for k, x in enumerate(inputs_a):
        b.step(*inputs_b[k])
        if k % 3 == 0:
            b.reset()
        got.append(a.step(*x))
    np.testing.assert_array_equal(np.array(got), np.array(ref))
    a.reset()
    b.reset()
    out = {}

    def run(name, ctl, inputs):
        out[name] = [ctl.step(*x) for x in inputs]

    threads = [threading.Thread(target=run, args=("a", a, inputs_a)), threading.Thread(target=run, args=("b", b, inputs_b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    np.testing.assert_array_equal(np.array(out["a"]), np.array(ref))
    a.close()
    b.close()
    with pytest.raises(RuntimeError, match="closed"):
        a.step(*inputs_a[0])


# ---- model names and strings reaching C ------------------------------------------------------

@pytest.mark.parametrize("name", ['a"\n__attribute__((constructor)) void x(void){system("id");}\n"', "a/../../escape",
                                  "..", ".", "", "x" * 65, "robot name", "robot\u00e9", "a\\b", "a*/b"])
def test_unsafe_model_names_are_refused(tmp_path, name):
    path = tmp_path / "robot.toml"
    path.write_text(f"name = {json.dumps(name)}\n[[sections]]\nlength = 0.1\npitch_radius = 0.01\n"
                    "tendon_angles_deg = [0, 120, 240]\nmax_bending = 1.5\n")
    with pytest.raises(ModelError, match=r"robot\.toml: name: "):
        load_model(path)
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "ik", "--position", "0", "0", "0.1",
                           "--backend", "c", "--model", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "robot.toml: name:" in proc.stderr


@pytest.mark.parametrize("name", ["a", "Robot_2.0-b", "x" * 64, "-lead", "_"])
def test_safe_model_names_are_accepted(name):
    assert parse_model({"name": name, "sections": [SECTION]}).name == name


@settings(max_examples=25)
@given(st.text(max_size=40))
def test_c_string_round_trips_through_a_compiler(tmp_path_factory, text):
    """Any text as c_string is one C literal holding exactly its UTF-8 bytes, also inside a comment."""
    folder = tmp_path_factory.mktemp("cstr")
    src = folder / "s.c"
    lit = c_string(text)
    src.write_text(f'#include <stdio.h>\n/* {lit} */\nstatic const char s[] = {lit};\n'
                   'int main(void) { fwrite(s, 1, sizeof s - 1, stdout); return 0; }\n')
    exe = folder / "s"
    subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Werror", str(src), "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)], capture_output=True, check=True).stdout == text.encode("utf-8")


def test_paths_stay_inside(tmp_path):
    assert inside(tmp_path, "qp/src/a.c") == (tmp_path / "qp" / "src" / "a.c").resolve()
    for bad in ("../x", "/etc/passwd", "qp/../../x", ".", ""):
        with pytest.raises(GenerateError, match="leaves"):
            inside(tmp_path, bad)


# ---- generate --out: a manifest, and nothing of the user's deleted ------------------------------

def _generate(*argv):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", "generate", *argv],
                          capture_output=True, text=True)


def test_generate_keeps_user_files_and_removes_only_its_own(tmp_path):
    out = tmp_path / "gen"
    assert _generate("--out", str(out)).returncode == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert "qp/src/osqp_api.c" in manifest["files"] and "pcc_model.h" in manifest["files"]
    (out / "qp" / "notes.txt").write_text("mine")
    (out / "qp" / "src" / "my_solver.c").write_text("int mine;")
    # a file of an earlier generate that is no longer generated goes; the user's stay
    manifest["files"]["qp/src/retired.c"] = "0" * 64
    (out / "qp" / "src" / "retired.c").write_text("old")
    (out / MANIFEST).write_text(json.dumps(manifest))
    proc = _generate("--out", str(out), "--precision", "double")
    assert proc.returncode == 0, proc.stderr
    assert (out / "qp" / "notes.txt").read_text() == "mine"
    assert (out / "qp" / "src" / "my_solver.c").read_text() == "int mine;"
    assert not (out / "qp" / "src" / "retired.c").exists()
    assert not (out / "pcc_functions_float.c").exists()  # generated before, not now: removed
    assert (out / "pcc_functions_double.c").exists()


def test_generate_refuses_a_foreign_folder_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    proc = _generate("--out", str(out))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--force" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert _generate("--out", str(out), "--force").returncode == 0
    assert (out / "thesis.tex").read_text() == "precious" and (out / MANIFEST).exists()
    file_out = tmp_path / "file"
    file_out.write_text("x")
    proc = _generate("--out", str(file_out))
    assert proc.returncode == 2 and "not a folder" in proc.stderr


def test_generate_into_an_empty_folder(tmp_path, model):
    files = generate(model, tmp_path)
    assert (tmp_path / MANIFEST) in files and all(tmp_path in f.parents for f in files)


def test_refused_solves_report_no_errors(model):
    """An input the C refuses never becomes a result with position_error 0.0: it raises, or (batch
    with errors="return") is returned as the error of its item alone."""
    from pcckit.native.clib import CError

    lib = load(model)
    bad = Target(np.array([np.nan, 0.0, 0.3]), None)  # built around Target.from_values' checks
    good = Target.from_values([0.1, 0.05, 0.3])
    with pytest.raises(CError, match="invalid input"):
        lib.ik(bad)
    out = lib.ik_batch([good, bad, good], errors="return")
    assert isinstance(out[1], CError) and out[0].converged and out[2].converged
    assert out[0].position_error > 0 and np.array_equal(out[0].u, out[2].u)
