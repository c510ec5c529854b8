"""The batch IK's lanes: the bounded series, the lane-parallel generated code (every lane equals the
scalar code bit for bit, in every build of it) and the C batch against one-by-one solves."""

import math
import platform
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pcckit.codegen.manifest import default_output_dir
from pcckit.codegen.lanes import LaneError, lane_body
from pcckit.symbolic import kinematics as kin



RUNTIME = Path(__file__).resolve().parents[1] / "runtime"
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off"]
X86 = platform.machine().lower() in ("x86_64", "amd64")


def _cpu_has_avx2() -> bool:
    try:
        return " avx2" in open("/proc/cpuinfo").read()
    except OSError:
        return False


def test_bounded_series_match_the_closed_forms():
    """sinc(a/2), cos(a/2) and (a - sin a)/a^3 as polynomials, over the whole bounded range."""
    t = ca.SX.sym("t")
    f = ca.Function("f", [t], [*kin.half_angle_terms(t, bounded=True), kin.left_jacobian_coefficient_of_sq(t, bounded=True)])
    for a in np.linspace(0.0, kin.BOUNDED_ALPHA, 2001):
        s, c, lj = (float(v) for v in f(a * a))
        h = a / 2
        assert s == pytest.approx(math.sin(h) / h if h else 1.0, rel=4e-16, abs=0)
        assert c == pytest.approx(math.cos(h), rel=0, abs=3e-16)
        # its closed form cancels badly for small a: the series summed exactly (fsum) to 40 terms
        expect = math.fsum((-1) ** k * a ** (2 * k) / math.factorial(2 * k + 3) for k in range(40))
        assert lj == pytest.approx(expect, rel=6e-16, abs=0)


def test_lane_code_refuses_instructions_it_cannot_vectorise():
    x = ca.SX.sym("x")
    with pytest.raises(LaneError, match="OP_SIN"):
        lane_body(ca.Function("f", [x], [ca.sin(x)]), "f_lanes")
    with pytest.raises(LaneError, match="inf"):
        lane_body(ca.Function("f", [x], [x * ca.inf]), "f_lanes")


PARITY = r"""
#include <stdio.h>
#include <string.h>
#include "pcc_linalg.h"
#include "PCC_FUNCTIONS_H"
#include "PCC_LANES_H"
#define L PCC_LANES
#ifndef LANES
#define LANES(f) f
#endif
static unsigned long long rs = 88172645463325252ULL;
static double uni(void) { rs ^= rs << 13; rs ^= rs >> 7; rs ^= rs << 17; return (double)(rs >> 11) / 9007199254740992.0; }
static int same(const pcc_real *a, const pcc_real *b) { return memcmp(a, b, sizeof *a) == 0; }
int main(void) {
    const pcc_model *m = pcc_default_model();
    static pcc_work w;
    int rep, l, i, j, k, diffs = 0, checks = 0, failed = 0;
    for (rep = 0; rep < 400; ++rep) {
        pcc_real u[PCC_NU * L], p[3 * L], R[9 * L], r[12 * L], A[PCC_NU * PCC_NU * L], g[PCC_NU * L];
        pcc_real SA[PCC_NU * PCC_NU * L], lam[L], b[PCC_NU * L], x[PCC_NU * L], D[PCC_NU * L];
        for (l = 0; l < L; ++l) {
            for (i = 0; i < PCC_N_SECTIONS; ++i) { /* alpha up to the bound, some near straight */
                double a = (rep % 5 == 0 ? 1e-3 : (double)m->max_bending[i]) * uni(), t = 6.283185307179586 * uni();
                u[(2 * i) * L + l] = (pcc_real)(a * sin(t));
                u[(2 * i + 1) * L + l] = (pcc_real)(a * cos(t));
            }
            for (i = 0; i < 3; ++i) p[i * L + l] = (pcc_real)(0.4 * uni() - 0.2);
            for (i = 0; i < 9; ++i) R[i * L + l] = (pcc_real)(2 * uni() - 1);
            for (j = 0; j < PCC_NU; ++j) { /* A = B^T B (SPD), or indefinite every 7th */
                for (i = 0; i < PCC_NU; ++i) {
                    double s = 0;
                    for (k = 0; k < PCC_NU; ++k) s += (double)(((i + 1) * (k + 2) + j * k) % 7 - 3) * (double)(((j + 1) * (k + 2) + i * k) % 7 - 3);
                    SA[(i + j * PCC_NU) * L + l] = (pcc_real)(s * (0.5 + uni()) * (i == j ? 1.0 : 0.1));
                }
                b[j * L + l] = (pcc_real)(2 * uni() - 1);
            }
            for (j = 0; j < PCC_NU; ++j)
                for (i = 0; i < j; ++i) SA[(j + i * PCC_NU) * L + l] = SA[(i + j * PCC_NU) * L + l];
            lam[l] = (pcc_real)(rep % 7 == 0 ? -50.0 * uni() : uni());
        }
        LANES(pccgen_ik_pose_normal_lanes)(u, p, R, r, A, g);
        LANES(pccgen_ldl_solve_lanes)(SA, lam, b, x, D);
        for (l = 0; l < L; ++l) {
            pcc_real u1[PCC_NU], p1[3], R1[9], r1[12], A1[PCC_NU * PCC_NU], g1[PCC_NU];
            pcc_real S1[PCC_NU * PCC_NU], b1[PCC_NU], x1[PCC_NU];
            const pcc_real *in[3]; pcc_real *out[3];
            int bad, definite = 1;
            for (i = 0; i < PCC_NU; ++i) u1[i] = u[i * L + l];
            for (i = 0; i < 3; ++i) p1[i] = p[i * L + l];
            for (i = 0; i < 9; ++i) R1[i] = R[i * L + l];
            in[0] = u1; in[1] = p1; in[2] = R1; out[0] = r1; out[1] = A1; out[2] = g1;
            if (pcc_function_eval(&w, PCC_FN_IK_POSE_NORMAL, in, out)) return 3;
            for (i = 0; i < 12; ++i, ++checks) diffs += !same(&r1[i], &r[i * L + l]);
            for (i = 0; i < PCC_NU * PCC_NU; ++i, ++checks) diffs += !same(&A1[i], &A[i * L + l]);
            for (i = 0; i < PCC_NU; ++i, ++checks) diffs += !same(&g1[i], &g[i * L + l]);
            for (i = 0; i < PCC_NU * PCC_NU; ++i) S1[i] = SA[i * L + l];
            for (i = 0; i < PCC_NU; ++i) b1[i] = b[i * L + l];
            bad = ldl_solve(S1, lam[l], b1, x1);
            for (i = 0; i < PCC_NU; ++i) definite &= D[i * L + l] > 0;
            if (bad == definite) ++diffs; /* the pivots tell what ldl_solve reports */
            failed += bad;
            if (!bad)
                for (i = 0; i < PCC_NU; ++i, ++checks) diffs += !same(&x1[i], &x[i * L + l]);
        }
    }
    printf("%d %d %d\n", diffs, checks, failed);
    return 0;
}
"""


def _cc():
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.skip("no C compiler")
    return cc


def _run_against_library(tmp_path, model, precision, code, objects=(), defs=()):
    """Compile ``code`` against the library pcckit.solvers builds for ``model`` (its AVX2 lanes
    included where the build has them) and run it; its output's integers."""
    from pcckit.native.clib import load

    lib = load(model, precision).path
    gen = default_output_dir(model)
    src = tmp_path / "main.c"
    src.write_text(code.replace("PCC_FUNCTIONS_H", f"pcc_functions_{precision}.h")
                   .replace("PCC_LANES_H", f"pcc_lanes_{precision}.h"))
    defs = [*defs, *(["-DPCC_FLOAT"] if precision == "float" else [])]
    inc = ["-I", str(RUNTIME / "src"), "-I", str(RUNTIME / "include"), "-I", str(gen)]
    exe = tmp_path / "main"
    proc = subprocess.run([_cc(), "-std=c99", "-O1", "-ffp-contract=off", *defs, *inc, str(src), *map(str, objects),
                           str(lib), f"-Wl,-rpath,{lib.parent}", "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [int(v) for v in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()]


def _library_has_avx2(model, precision) -> bool:
    from pcckit.native.clib import load

    return hasattr(load(model, precision).lib, "pccgen_ik_pose_normal_lanes_avx2")


@pytest.mark.parametrize("variant", ["vector", "avx2", "portable"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_lanes_equal_the_scalar_code_bit_for_bit(tmp_path, model, precision, variant):
    """Every lane of the normal equations and of the LDL^T solve against the scalar code (the
    library's generated function, pcc_linalg.h's ldl_solve): the library's SSE2 and AVX2 builds
    of the lanes, and the portable C99 path compiled here."""
    objects, defs = [], []
    if variant == "avx2":
        if not (X86 and _cpu_has_avx2() and _library_has_avx2(model, precision)):
            pytest.skip("needs an x86 CPU with AVX2 and a compiler with -mavx2")
        defs.append("-DLANES(f)=f##_avx2")
    if variant == "portable":
        obj = tmp_path / "portable.o"
        gen = default_output_dir(model)
        proc = subprocess.run([_cc(), *STRICT, "-O1", "-DPCC_LANES_PORTABLE", "-I", str(gen), "-c",
                               str(gen / f"pcc_lanes_{precision}.c"), "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        objects.append(obj)
    diffs, checks, failed = _run_against_library(tmp_path, model, precision, PARITY, objects, defs)
    assert checks > 90_000 and diffs == 0
    assert 0 < failed < 400 * 4  # both definite and indefinite systems were met


BATCH = r"""
#include <stdio.h>
#include <math.h>
#include "pcckit.h"
static unsigned long long rs = 2463534242ULL;
static double uni(void) { rs ^= rs << 13; rs ^= rs >> 7; rs ^= rs << 17; return (double)(rs >> 11) / 9007199254740992.0; }
#define N 400
int main(void) {
    static pcc_work w;
    static pcc_real P[3 * N], R[9 * N], U[PCC_NU * N], U1[PCC_NU * N];
    static pcc_info info[N], one[N];
    const pcc_model *m = pcc_default_model();
    int k, i, v, diffs = 0, restarted = 0, capped = 0;
    for (k = 0; k < N; ++k) { /* reachable, near-straight and out-of-reach targets, one NaN */
        pcc_real u[PCC_NU];
        for (i = 0; i < PCC_N_SECTIONS; ++i) {
            double a = (k % 10 == 0 ? 1e-3 : (double)m->max_bending[i] * sqrt(uni())), t = 6.283185307179586 * uni();
            u[2 * i] = (pcc_real)(a * sin(t));
            u[2 * i + 1] = (pcc_real)(a * cos(t));
        }
        if (pcc_tip_pose(&w, u, P + 3 * k, R + 9 * k)) return 3;
        if (k % 13 == 5) for (i = 0; i < 3; ++i) P[3 * k + i] *= (pcc_real)1.3;
    }
    P[3 * 17] = (pcc_real)NAN;
    for (v = 0; v < 3; ++v) {
        pcc_settings s;
        int st, st1 = PCC_OK;
        pcc_default_settings(&s);
        if (v == 1) s.max_total_iter = 15;
        if (v == 2) s.max_restarts = 0;
        st = pcc_ik_solve_batch(m, &s, &w, N, P, R, U, info);
        for (k = 0; k < N; ++k) {
            int sk = pcc_ik_solve(m, &s, &w, P + 3 * k, R + 9 * k, NULL, U1 + PCC_NU * k, one + k);
            if (sk < 0 && (st1 >= 0 || sk < st1)) st1 = sk;
            if (sk > 0 && st1 == PCC_OK) st1 = sk;
            for (i = 0; i < PCC_NU; ++i) diffs += U[PCC_NU * k + i] != U1[PCC_NU * k + i];
            diffs += info[k].status != one[k].status || info[k].iterations != one[k].iterations ||
                     info[k].restarts != one[k].restarts || info[k].position_error != one[k].position_error ||
                     info[k].orientation_error != one[k].orientation_error || info[k].residual != one[k].residual;
            restarted += one[k].restarts > 0;
            capped += v == 1 && one[k].status == PCC_NOT_CONVERGED;
        }
        diffs += st != st1;
    }
    printf("%d %d %d %d\n", diffs, restarted, capped, (int)info[17].status);
    return 0;
}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_batch_equals_one_by_one_solves(tmp_path, model, precision):
    """pcc_ik_solve_batch (lanes, the AVX2 build where it runs) against pcc_ik_solve per row: the
    same configurations, statuses, steps and errors, also under a step cap and without restarts."""
    diffs, restarted, capped, nan_status = _run_against_library(tmp_path, model, precision, BATCH)
    assert diffs == 0
    assert restarted > 10 and capped > 10  # restarts, polish and the cap were all exercised
    assert nan_status == -1  # PCC_ERR_INPUT


SPECULATIVE = r"""
#include <stdio.h>
#include <math.h>
#include "pcckit.h"
static unsigned long long rs = 88172645463325252ULL;
static double uni(void) { rs ^= rs << 13; rs ^= rs >> 7; rs ^= rs << 17; return (double)(rs >> 11) / 9007199254740992.0; }
#define N 10000
/* target 2588 of scripts/bench_c.py: two of its attempts could be extended, one is */
static const double SLOWEST[12] = {0.11768017306789288, 0.20237212246756087, 0.04953269997972225,
    0.5153721295779957, -0.8444937384973699, -0.14567736163514808, -0.822507934755229, -0.4397297549210467,
    -0.36071933674501616, 0.2405665507067221, 0.30572547861735727, -0.9212272609976642};
int main(void) {
    static pcc_work w;
    const pcc_model *m = pcc_default_model();
    pcc_settings lanes, one_by_one, many, many_one_by_one;
    int k, i, diffs = 0, restarted2 = 0, extended = 0, unreached = 0, past_window = 0;
    pcc_default_settings(&lanes);
    one_by_one = lanes;
    one_by_one.max_total_iter = 1 << 30; /* a cap never reached: the restarts one by one */
    many = lanes; /* more restarts than the lanes' window of ended attempts holds */
    many.max_restarts = 40;
    many.max_iter = 8;
    many_one_by_one = many;
    many_one_by_one.max_total_iter = 1 << 30;
    for (k = 0; k < N; ++k) { /* reachable targets, and every 13th out of reach; the last 1,000 with many restarts */
        const pcc_settings *sl = k < N - 1000 ? &lanes : &many, *so = k < N - 1000 ? &one_by_one : &many_one_by_one;
        pcc_real u[PCC_NU], p[3], R[9], u1[PCC_NU], u2[PCC_NU];
        pcc_info a, b;
        int s1, s2;
        for (i = 0; i < PCC_N_SECTIONS; ++i) {
            double al = (double)m->max_bending[i] * sqrt(uni()), t = 6.283185307179586 * uni();
            u[2 * i] = (pcc_real)(al * sin(t));
            u[2 * i + 1] = (pcc_real)(al * cos(t));
        }
        if (pcc_tip_pose(&w, u, p, R)) return 3;
        if (k % 13 == 5) for (i = 0; i < 3; ++i) p[i] *= (pcc_real)1.3;
        if (k == 0) {
            for (i = 0; i < 3; ++i) p[i] = (pcc_real)SLOWEST[i];
            for (i = 0; i < 9; ++i) R[i] = (pcc_real)SLOWEST[3 + i];
        }
        s1 = pcc_ik_solve(m, sl, &w, p, R, NULL, u1, &a);
        s2 = pcc_ik_solve(m, so, &w, p, R, NULL, u2, &b);
        for (i = 0; i < PCC_NU; ++i) diffs += u1[i] != u2[i];
        diffs += s1 != s2 || a.status != b.status || a.iterations != b.iterations || a.restarts != b.restarts ||
                 a.position_error != b.position_error || a.orientation_error != b.orientation_error ||
                 a.residual != b.residual;
        restarted2 += a.status == PCC_OK && a.restarts >= 2;
        extended += a.status == PCC_OK && a.restarts == 0 && a.iterations > sl->max_iter;
        unreached += a.status == PCC_NOT_CONVERGED;
        past_window += a.restarts >= 20;
    }
    printf("%d %d %d %d %d\n", diffs, restarted2, extended, unreached, past_window);
    return 0;
}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
def test_restarts_in_lanes_equal_the_restarts_one_by_one(tmp_path, model, precision):
    """pcc_ik_solve runs its later restarts, and those beside an extended attempt, several at a
    time in lanes; a step cap that is never reached takes them one by one. Both give the same
    configurations, statuses, steps, restarts and errors, bit for bit, under the defaults and with
    more restarts than the lanes' window holds."""
    diffs, restarted2, extended, unreached, past_window = _run_against_library(tmp_path, model, precision,
                                                                              SPECULATIVE)
    assert diffs == 0
    # converged after two or more restarts, converged in an extended first attempt, and every
    # attempt failed (then the polish): each way out of the lanes was taken; and restarts past
    # the window of ended attempts
    assert restarted2 >= 3 and extended >= 3 and unreached >= 100 and past_window >= 50


def test_restarts_in_lanes_under_sanitizers(tmp_path, model):
    """The same comparison built from the sources with ASan and UBSan (portable lanes): no
    out-of-bounds access, no undefined behaviour, the same results."""
    gen = default_output_dir(model)
    src = tmp_path / "main.c"
    src.write_text(SPECULATIVE)
    exe = tmp_path / "main"
    proc = subprocess.run([_cc(), "-std=c99", "-O1", "-g", "-ffp-contract=off", "-fsanitize=address,undefined",
                           "-fno-sanitize-recover=all", "-DPCC_WITH_LANES=1", "-I", str(RUNTIME / "include"),
                           "-I", str(gen), str(src), str(RUNTIME / "src" / "pcckit.c"),
                           str(gen / "pcc_functions_double.c"), str(gen / "pcc_lanes_double.c"), "-lm", "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=600,
                         env={"ASAN_OPTIONS": "detect_leaks=0", "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert run.returncode == 0 and "runtime error" not in run.stderr, run.stderr[-3000:]
    diffs, restarted2, extended, unreached, past_window = (int(v) for v in run.stdout.split())
    assert diffs == 0 and restarted2 >= 3 and extended >= 3 and unreached >= 100 and past_window >= 50
