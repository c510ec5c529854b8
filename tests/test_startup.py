"""The CLI imports only what its subcommand uses, and the Python backend's CasADi functions come
from a content-addressed store on disk that never loads a broken file (start-up times themselves
are scripts/bench_startup.py's)."""

import json
import os
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

from pcckit.cli import COMMANDS, build_parser
from pcckit.model import load_model, parse_model
from pcckit.native import cbuild
from pcckit.symbolic.functions import ModelFunctions, model_functions
from pcckit.symbolic.store import HEADER, FunctionStore

HEAVY = ("casadi", "scipy", "osqp", "matplotlib", "mcap", "filelock", "importlib.metadata", "pcckit.sim",
         "pcckit.calibration", "pcckit.viz", "pcckit.io", "pcckit.codegen.generate", "pcckit.symbolic.mechanics")
IK = ["ik", "--position", "0.1", "0.05", "0.3", "--json"]


def _modules_after(argv, env=None) -> set[str]:
    code = ("import sys, io, contextlib, json\n"
            "from pcckit.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()): code = main({argv!r})\n"
            "print(json.dumps([code, sorted(sys.modules)]))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    code, modules = json.loads(res.stdout)
    assert code in (0, 1), res.stderr  # solved, or the nearest reachable
    return set(modules)


@pytest.mark.parametrize("argv, allowed", [
    (IK + ["--backend", "c"], ()),
    (["fk", "--imu", "0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "--json", "--backend", "c"], ()),
    (IK + ["--backend", "python"], ("casadi",)),
    (["model", "show", "--json"], ()),
])
def test_a_subcommand_imports_only_what_it_uses(argv, allowed):
    if "c" in argv:
        _modules_after(argv)  # the library built or found: the timed path is the cached one
    loaded = _modules_after(argv)
    heavy = sorted(m for m in loaded for h in HEAVY if (m == h or m.startswith(h + ".")) and h not in allowed)
    assert not heavy, heavy
    others = {f"pcckit.cli.{module}" for module, _ in COMMANDS.values()} - {f"pcckit.cli.{COMMANDS[argv[0]][0]}"}
    assert not loaded & others


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_subcommand_has_its_options_and_help(command, capsys):
    from pcckit.cli import main

    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0 and command in capsys.readouterr().out


def test_all_subcommands_build_in_one_parser():
    """Every subcommand's options at once (as documentation tools read them): none clashes."""
    full = build_parser()
    assert set(full._subparsers._group_actions[0].choices) == set(COMMANDS)


def test_versions_are_the_installed_distributions():
    assert cbuild._versions() == {name: metadata.version(name) for name in ("pcckit", "casadi", "osqp")}


@pytest.fixture
def store_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PCCKIT_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


MODEL = {"name": "stored", "sections": [{"length": 0.11, "pitch_radius": 0.012, "max_bending": 1.5,
                                         "tendon_angles_deg": [0, 120, 240]}] * 2}


def _random_args(fn, rng):
    return [rng.uniform(-0.5, 0.5, fn.size_in(i)) for i in range(fn.n_in())]


def test_stored_functions_equal_the_built_ones(store_cache):
    model = parse_model(MODEL)
    built = ModelFunctions(model)  # no store: built here
    first = ModelFunctions(model, FunctionStore.for_model(model))
    names = ("tip_pose", "fk_residual", "ik_pose_residual", "ik_pose_normal", "ik_position_residual", "tendon_lengths")
    for name in names:
        getattr(first, name)  # built and saved
    again = ModelFunctions(model, FunctionStore.for_model(model))
    rng = np.random.default_rng(0)
    for name in names:
        loaded = again.store.load(name)
        assert loaded is not None
        for _ in range(5):
            args = _random_args(loaded, rng)
            for a, b in zip(loaded(*args), getattr(built, name)(*args)):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_broken_stored_function_is_built_again_never_loaded(store_cache):
    model = parse_model(MODEL)
    store = FunctionStore.for_model(model)
    ModelFunctions(model, store).tip_pose
    ModelFunctions(model, store).tendon_lengths
    path = store.folder / "tip_pose.casadi"
    good = path.read_bytes()
    u = np.array([0.3, -0.2, 0.1, 0.4])
    expected = np.asarray(ModelFunctions(model).tip_pose(u)[0])
    corruptions = [good[: len(good) // 2], good[:-1] + bytes([good[-1] ^ 1]), b"", HEADER + b"0" * 64 + b"\n" + good,
                   (store.folder / "tendon_lengths.casadi").read_bytes()]  # sound, but another function
    for broken in corruptions:
        path.write_bytes(broken)
        assert store.load("tip_pose") is None
        fns = ModelFunctions(model, store)
        np.testing.assert_array_equal(np.asarray(fns.tip_pose(u)[0]), expected)
        assert path.read_bytes() == good  # replaced by the rebuilt one
    assert not [p for p in store.folder.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_stores_are_keyed_by_model_content(store_cache):
    a = FunctionStore.for_model(parse_model(MODEL))
    other = dict(MODEL, sections=[dict(MODEL["sections"][0], length=0.12)] * 2)
    assert FunctionStore.for_model(parse_model(other)).folder != a.folder
    assert FunctionStore.for_model(parse_model(dict(MODEL, description="same robot"))).folder.parent == a.folder.parent


@pytest.mark.parametrize("bad", ["a-file", "world-writable"])
def test_an_unusable_cache_leaves_the_python_backend_working(tmp_path, bad):
    root = tmp_path / "cache"
    if bad == "a-file":
        root.write_text("not a folder")
    else:
        root.mkdir()
        os.chmod(root, 0o777)
    env = {**os.environ, "PCCKIT_CACHE": str(root)}
    res = subprocess.run([sys.executable, "-m", "pcckit.cli", *IK], capture_output=True, text=True, env=env)
    assert res.returncode == 0 and json.loads(res.stdout)["converged"], res.stderr
    assert root.is_file() or list(root.iterdir()) == []  # nothing written into it


def test_the_shared_default_model_uses_one_function_set():
    model = load_model(None)
    assert model_functions(model) is model_functions(load_model(None))


def test_the_stored_start_table_is_the_computed_one_and_a_broken_one_is_rebuilt(store_cache):
    from pcckit.symbolic.functions import ik_start_features, ik_start_table

    model = parse_model(MODEL)
    store = FunctionStore.for_model(model)
    table, features = ModelFunctions(model, store).start_table()
    path = store.folder / "start_table.npz"
    good = path.read_bytes()
    for content in (good, good[:-3], good[:40] + bytes([good[40] ^ 1]) + good[41:]):
        path.write_bytes(content)
        again, again_features = ModelFunctions(model, store).start_table()
        np.testing.assert_array_equal(again, ik_start_table(model))
        np.testing.assert_array_equal(again_features, ik_start_features(model, ik_start_table(model)))
        assert path.read_bytes() == good
    np.testing.assert_array_equal(table, again)
