"""The build cache of the C runtime: generated C and compiled libraries, content-addressed.

The folder and its entry names are `pcckit.cache`'s. ``pcckit cache path`` prints it;
``pcckit cache clear`` removes pcckit's entries from it (and nothing else), the Python backend's
CasADi functions (``pcckit-fns-<key>``) included.

Entries of the C backend:

    pcckit-gen-<key>/   generated C of one model (when the committed generated/<name> does not
                        match the model), with its manifest
    pcckit-lib-<key>/   one shared library (libpcckit.so, or libpcckit_statics.so for rod statics)
                        and entry.json, its completion marker

A key is the sha256 of everything the entry is made from: for generated C the model's canonical
content, the pcckit, CasADi and OSQP versions and the Python sources of pcckit.symbolic and
pcckit.codegen; for a library the bytes of every C source and header compiled, the compiler's
identity, the flags and the precision. Entries are built in a temporary folder inside the cache
and renamed into place; a file lock per entry makes concurrent first uses wait for one build. A
library is loaded only after its checksum matches its marker: a missing, truncated or otherwise
broken entry is rebuilt, never loaded.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

from pcckit.cache import ENTRY, TEMPORARY, CacheError, cache_dir, entry_name, prepare_root, sources_digest
from pcckit.cache import check_root_private as check_private
from pcckit.cache import digest as _digest
from pcckit.codegen.manifest import GenerateError, default_output_dir, part_files, read_manifest, verify
from pcckit.model import RobotModel

MARKER = "entry.json"
LIBRARY = "libpcckit.so"
STATICS_LIBRARY = "libpcckit_statics.so"
# the statics' generated functions are loops over one subsegment, disk and section
# (pcckit.symbolic.statics): -O2 compiles them in seconds (scripts/bench_build.py)
STATICS_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-pedantic"]
# -ffp-contract=off: no fused multiply-adds, so the lanes' vector code and the scalar code round alike
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]
# as runtime/CMakeLists.txt's Release build: the solvers' small dense loops (6x6 LDL^T, LM
# bookkeeping) at -O2 with unrolling, the generated functions at -O3 (about 10 % faster IK than
# -O2 for both, scripts/bench_batch.py's C-alone row)
SOLVER_CFLAGS = [*CFLAGS, "-funroll-loops"]
GENERATED_CFLAGS = [f for f in CFLAGS if f != "-O2"] + ["-O3"]
# the batch IK's lanes (pcc_lanes_<precision>.c): built as the generated code, and on x86 a second
# time for AVX2 (chosen at run time by the CPU, same results); the solvers then use them
LANES_DEFINES = ["-DPCC_WITH_LANES=1"]
AVX2_CFLAGS = ["-mavx2", "-DPCC_LANES_SUFFIX=_avx2"]
QP_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-w"]
LOCK_TIMEOUT = 900  # s: a first build takes seconds; a lock held this long is reported, not waited on


class BuildError(RuntimeError):
    """The C library could not be generated or built (message: the cause, with the compiler's own
    diagnostic lines)."""


def c_runtime_dir() -> Path:
    """Folder with the runtime's src/ and include/: runtime/ in a source tree, pcckit/native/c in
    an installed wheel."""
    here = Path(__file__).resolve().parent
    for folder in (here / "c", here.parent.parent / "runtime"):
        if (folder / "src" / "pcckit.c").is_file() and (folder / "include" / "pcckit.h").is_file():
            return folder
    raise BuildError(f"the C runtime sources are missing (looked in {here / 'c'} and {here.parent.parent / 'runtime'}): reinstall pcckit")


#: the solver's units, in the order pcckit.c includes them (runtime/src/pcc_<unit>.c)
SOLVER_UNITS = ("core", "lm", "ik", "ik_lanes", "fk", "maps", "est", "fkf")


def runtime_sources() -> list[Path]:
    """The runtime's C sources and headers, in a fixed order: the two translation units compiled
    (pcckit.c, which includes the solver's units, and pcc_control.c) first, then every file they
    include."""
    root = c_runtime_dir()
    src = root / "src"
    return [src / "pcckit.c", src / "pcc_control.c", *(src / f"pcc_{unit}.c" for unit in SOLVER_UNITS),
            src / "pcc_internal.h", src / "pcc_linalg.h", root / "include" / "pcckit.h", root / "include" / "pcc_control.h"]


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@lru_cache(maxsize=None)
def _versions() -> dict:
    """The installed versions of pcckit, CasADi and OSQP, from their ``<name>-<version>.dist-info``
    folders on sys.path, the first found as import finds packages (nothing imported: importlib.metadata
    alone takes longer to import than a cached library takes to load)."""
    wanted = {"pcckit": None, "casadi": None, "osqp": None}
    for folder in sys.path:
        try:
            names = os.listdir(folder or ".")
        except OSError:
            continue
        for entry in names:
            stem, dot, ext = entry.rpartition(".")
            name, dash, version = stem.partition("-")
            if ext == "dist-info" and dash and name.lower() in wanted and wanted[name.lower()] is None:
                wanted[name.lower()] = version
        if all(wanted.values()):
            break
    return {name: version or "unknown" for name, version in wanted.items()}


@lru_cache(maxsize=None)
def _generator_sources_digest() -> str:
    """sha256 over the Python sources that generate C (pcckit.geometry, pcckit.model,
    pcckit.symbolic, pcckit.codegen)."""
    package = Path(__file__).resolve().parent.parent
    return sources_digest(*(package / name for name in ("geometry", "model", "symbolic", "codegen")))


def check_root_private(root: Path) -> None:
    """`pcckit.cache.check_root_private`, its refusal a BuildError."""
    try:
        check_private(root)
    except CacheError as exc:
        raise BuildError(str(exc)) from None


def _prepare_root() -> Path:
    try:
        return prepare_root()
    except CacheError as exc:
        raise BuildError(str(exc)) from None


def _remove_entry(path: Path) -> None:
    """Remove a cache entry or temporary build folder of pcckit's own (by its name)."""
    name = path.name
    if path.parent.resolve() != cache_dir().resolve() or not (ENTRY.fullmatch(name) or name.startswith(".pcckit-")):
        raise BuildError(f"refusing to remove {path}: not a pcckit cache entry")
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def discard_entry(entry: Path) -> None:
    """Remove a library entry found broken after loading (under its lock), if it is one of ours."""
    from filelock import FileLock

    entry = Path(entry)
    if entry.parent.resolve() != cache_dir().resolve() or not ENTRY.fullmatch(entry.name):
        return
    with FileLock(str(entry.parent / f".{entry.name}.lock"), timeout=LOCK_TIMEOUT):
        if entry.exists():
            _remove_entry(entry)


def progress(message: str) -> None:
    """A line on stderr about long work (a first build), when stderr is a terminal: never in the
    output a program reads, and never in a test's captured stderr."""
    stream = sys.stderr
    if stream is not None and getattr(stream, "isatty", lambda: False)():
        print(f"pcckit: {message}", file=stream, flush=True)


def _ensure(name: str, is_valid, build, what: str = "C code") -> Path:
    """The valid entry ``name`` of the cache, built by ``build(folder)`` under its lock if needed
    (announced with `progress`: generating and compiling take seconds to minutes)."""
    root = _prepare_root()
    entry = root / name
    if is_valid(entry):
        return entry
    from filelock import FileLock, Timeout  # only when the entry must be built (or waited for)

    try:
        with FileLock(str(root / f".{name}.lock"), timeout=LOCK_TIMEOUT):
            if is_valid(entry):  # another process built it while we waited
                return entry
            for stale in root.glob(f".pcckit-tmp-{name}-*"):  # left by a killed build of this entry
                _remove_entry(stale)
            if entry.exists() or entry.is_symlink():
                _remove_entry(entry)  # incomplete or broken: rebuilt, never loaded
            tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".pcckit-tmp-{name}-"))
            t0 = time.monotonic()
            progress(f"building {what} (first use; kept in {root})...")
            try:
                build(tmp)
                os.replace(tmp, entry)
                progress(f"built {what} in {time.monotonic() - t0:.1f} s")
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
    except Timeout:
        raise BuildError(f"waited {LOCK_TIMEOUT} s for another process building {entry}; "
                         f"remove {root / f'.{name}.lock'} if no pcckit process is running") from None
    except OSError as exc:
        raise BuildError(f"cache folder {root}: {exc.strerror or exc}: {getattr(exc, 'filename', '') or ''}") from None
    if not is_valid(entry):
        raise BuildError(f"{entry}: built but failed its check")
    return entry


# ---- generated C ------------------------------------------------------------------------------


def generated_dir(model: RobotModel, part: str | None = None) -> Path:
    """Generated C for ``model``: the committed generated/<name> when it is complete and made from
    this model's content, else an entry of the cache (generated on first use). ``part`` (a
    precision, or "statics") checks only the files that build reads (`manifest.part_files`)."""
    committed = default_output_dir(model)
    if verify(committed, model, part):
        return committed
    key = _digest(model.content_sha256, _versions(), _generator_sources_digest())

    def build(folder: Path):
        from pcckit.codegen.generate import generate  # CasADi and OSQP: only when C must be generated

        try:
            generate(model, folder / "gen")
        except GenerateError as exc:
            raise BuildError(str(exc)) from None

    return _ensure(entry_name("gen", key), lambda e: verify(e / "gen", model, part), build,
                   f"the generated C of model '{model.name}'") / "gen"


# ---- compiled libraries -------------------------------------------------------------------------


@lru_cache(maxsize=None)
def compiler() -> tuple[tuple[str, ...], str]:
    """The C compiler command ($CC, else cc, gcc or clang) and its identity (--version line)."""
    env = os.environ.get("CC")
    if env:
        cmd = shlex.split(env)
        if not cmd or not shutil.which(cmd[0]):
            raise BuildError(f"C compiler {env!r} (from $CC) not found")
    else:
        found = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
        if not found:
            raise BuildError("no C compiler found: install gcc (apt-get install gcc) or set CC")
        cmd = [found]
    cmd[0] = shutil.which(cmd[0])
    try:
        proc = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
    except OSError as exc:
        raise BuildError(f"C compiler {cmd[0]} cannot run: {exc.strerror or exc}") from None
    if proc.returncode:
        first = ((proc.stderr or "").strip() or (proc.stdout or "").strip() or "no output").splitlines()[0]
        raise BuildError(f"C compiler {' '.join(cmd)} does not work: '--version' exited with status "
                         f"{proc.returncode} ({first})")
    return tuple(cmd), (proc.stdout.strip().splitlines() or [""])[0]


def _diagnostics(proc, lines: int = 12) -> str:
    text = (proc.stderr or "") + (proc.stdout or "")
    kept = [ln for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in kept if "error" in ln.lower()] or kept
    return "; ".join(errors[:lines]) or f"exit status {proc.returncode}"


def library_sources(gen: Path, precision: str):
    """(runtime sources, OSQP sources, include flags) compiled into the library of ``gen``."""
    rt = runtime_sources()
    qp = sorted((gen / "qp" / "src").glob("*.c")) + [gen / f"qp_{precision}" / "pccqp_workspace.c"]
    includes = ["-I", str(c_runtime_dir() / "include"), "-I", str(gen), "-I", str(gen / f"qp_{precision}"),
                "-I", str(gen / "qp" / "inc" / "public"), "-I", str(gen / "qp" / "inc" / "private")]
    return rt, qp, includes


def _x86() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


def _build_library(model: RobotModel, gen: Path, precision: str, cc: tuple, folder: Path, estimator: bool) -> None:
    rt, qp, includes = library_sources(gen, precision)
    defs = (["-DPCC_FLOAT"] if precision == "float" else []) + (["-DPCC_WITH_ESTIMATOR=1"] if estimator else [])
    lanes = gen / f"pcc_lanes_{precision}.c"
    lane_defs = list(LANES_DEFINES)
    if _x86():  # a compiler without -mavx2 gets the portable lanes alone
        probe = subprocess.run([*cc, *AVX2_CFLAGS, "-x", "c", "-c", "-", "-o", os.devnull], input="int x;\n",
                               capture_output=True, text=True)
        if probe.returncode == 0:
            lane_defs.append("-DPCC_LANES_AVX2=1")
    jobs = [([*cc, *GENERATED_CFLAGS, *defs, *includes, "-c", str(lanes)], "pcc_lanes.o", f"the C runtime ({lanes.name})")]
    if "-DPCC_LANES_AVX2=1" in lane_defs:
        jobs.append(([*cc, *GENERATED_CFLAGS, *AVX2_CFLAGS, *defs, *includes, "-c", str(lanes)], "pcc_lanes_avx2.o",
                     f"the C runtime ({lanes.name}, AVX2)"))
    for src in qp:  # OSQP's embedded sources: third-party code, without the runtime's -Werror
        jobs.append(([*cc, *QP_CFLAGS, *defs, *includes, "-c", str(src)], src.stem + ".o", f"OSQP source {src.name}"))
    units = [(rt[0], SOLVER_CFLAGS + lane_defs), (rt[1], CFLAGS), (gen / f"pcc_functions_{precision}.c", GENERATED_CFLAGS)]
    if estimator:
        units.append((gen / f"pcc_estimator_{precision}.c", GENERATED_CFLAGS))
    for src, flags in units:
        jobs.append(([*cc, *flags, *defs, *includes, "-c", str(src)], src.stem + ".o", f"the C runtime ({src.name})"))
    objs = compile_all([(cmd + ["-o", str(folder / obj)], what) for cmd, obj, what in jobs])
    lib = folder / LIBRARY
    _compile([*cc, "-shared", *objs, "-o", str(lib), "-lm"], "the C runtime")
    for obj in objs:
        os.unlink(obj)
    _write_marker(folder, lib, model, precision, cc, estimator)


def compile_all(jobs) -> list[str]:
    """Run the compile commands ``jobs`` ((cmd, what), each ending in -o OBJ) on as many processes as
    the machine has cores, the largest source first; returns the objects in the jobs' order. A
    failure is raised once every compile has ended."""
    from concurrent.futures import ThreadPoolExecutor

    def size(cmd):
        try:
            return os.path.getsize(cmd[cmd.index("-c") + 1])
        except (ValueError, OSError):
            return 0

    order = sorted(jobs, key=lambda job: -size(job[0]))
    with ThreadPoolExecutor(max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
        done = [pool.submit(_compile, cmd, what) for cmd, what in order]
    for future in done:
        future.result()  # the first failure, in the order they were started
    return [cmd[-1] for cmd, _ in jobs]


def _write_marker(folder: Path, lib: Path, model: RobotModel, precision: str, cc: tuple,
                  estimator: bool = False) -> None:
    """The entry's completion marker, written last: the library's checksum, model and build."""
    marker = {"sha256": _file_sha256(lib), "model": model.name, "model_sha256": model.content_sha256,
              "precision": precision, "compiler": " ".join(cc), **_versions()}
    if estimator:
        marker["estimator"] = True
    (folder / MARKER).write_text(json.dumps(marker, indent=1, sort_keys=True) + "\n")


def _compile(cmd, what: str) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"compiling {what} failed: {cmd[0]}: {exc.strerror or exc}") from None
    if proc.returncode:
        raise BuildError(f"compiling {what} failed ({cmd[0]}): {_diagnostics(proc)}")


def library_marker(entry: Path, model: RobotModel, precision: str, library: str = LIBRARY) -> dict | None:
    """The marker of a complete library entry whose checksum and model match, else None."""
    try:
        marker = json.loads((entry / MARKER).read_text())
        ok = (isinstance(marker, dict) and marker.get("model_sha256") == model.content_sha256
              and marker.get("precision") == precision and marker.get("sha256") == _file_sha256(entry / library))
    except (OSError, ValueError):
        return None
    return marker if ok else None


def build_library(model: RobotModel, precision: str = "double", estimator: bool = False) -> Path:
    """The shared library for ``model`` and ``precision`` (built once per content key), checked;
    with ``estimator`` it holds the EKF too (pcc_est_*: PCC_WITH_ESTIMATOR=1 and the generated
    pcc_estimator_<precision>.c, a library of its own so that IK, FK and control never wait for it)."""
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    gen = generated_dir(model, precision)
    cc, identity = compiler()
    rt, qp, _ = library_sources(gen, precision)
    files = {rel: digest for rel, digest in part_files(read_manifest(gen) or {"files": {}}, precision).items()
             if estimator or not rel.startswith("pcc_estimator_")}
    # the key holds every input of the build: the generated files it reads and the runtime's
    # sources by content, the flags, the compiler and the versions
    key = _digest(precision, bool(estimator), CFLAGS, SOLVER_CFLAGS, GENERATED_CFLAGS, LANES_DEFINES, AVX2_CFLAGS,
                  _x86(), QP_CFLAGS, list(cc), identity, files, [[p.name, _file_sha256(p)] for p in rt], _versions())
    what = f"the {precision} C library of model '{model.name}'" + (" with its estimator" if estimator else "")
    entry = _ensure(entry_name("lib", key), lambda e: library_marker(e, model, precision) is not None,
                    lambda folder: _build_library(model, gen, precision, cc, folder, estimator), what)
    return entry / LIBRARY


def statics_sources() -> list[Path]:
    root = c_runtime_dir()
    return [root / "src" / "pcc_statics.c", root / "src" / "pcc_rod_est.c", root / "include" / "pcc_statics.h",
            root / "include" / "pcc_rod_est.h"]


def _build_statics_library(model: RobotModel, gen: Path, cc: tuple, folder: Path) -> None:
    lib = folder / STATICS_LIBRARY
    _compile([*cc, *STATICS_CFLAGS, "-shared", "-I", str(c_runtime_dir() / "include"), "-I", str(gen),
              *(str(p) for p in statics_sources() if p.suffix == ".c"), str(gen / "pcc_statics_functions.c"), "-o",
              str(lib), "-lm"],
             "the C statics")
    _write_marker(folder, lib, model, "statics", cc)


def build_statics_library(model: RobotModel) -> Path:
    """The shared library of the model's rod statics (double), built once per content key, checked.
    Needs a model file with a [mechanics] table (its statics are generated only then)."""
    if not model.has_mechanics:
        raise BuildError(f"model {model.name!r} has no [mechanics] table, so no statics C is generated for it "
                         f"(add the table to {model.source}, or use the Python backend)")
    gen = generated_dir(model, "statics")
    cc, identity = compiler()
    key = _digest("statics", STATICS_CFLAGS, list(cc), identity, part_files(read_manifest(gen) or {"files": {}}, "statics"),
                  [[p.name, _file_sha256(p)] for p in statics_sources()], _versions())
    entry = _ensure(entry_name("lib", key),
                    lambda e: library_marker(e, model, "statics", STATICS_LIBRARY) is not None,
                    lambda folder: _build_statics_library(model, gen, cc, folder),
                    f"the C statics of model '{model.name}'")
    return entry / STATICS_LIBRARY


def clear_cache() -> list[Path]:
    """Remove pcckit's entries and the temporary folders of killed builds from the cache, each
    under its entry's lock, so that a build in progress is never deleted; returns them. Lock
    files stay: another process may hold or wait on one (they are empty)."""
    from filelock import FileLock, Timeout

    root = cache_dir()
    removed = []
    if not root.is_dir():
        return removed
    check_root_private(root)
    for path in sorted(root.iterdir()):
        name = path.name
        entry = name if ENTRY.fullmatch(name) else None
        tmp = TEMPORARY.fullmatch(name)
        entry = entry or (tmp.group(1) if tmp else None)
        if entry is None:
            continue
        try:
            with FileLock(str(root / f".{entry}.lock"), timeout=0):  # a build holds it: leave it
                if path.exists() or path.is_symlink():
                    _remove_entry(path)
                    removed.append(path)
        except Timeout:
            continue
    return removed
