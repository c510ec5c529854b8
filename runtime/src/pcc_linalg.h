/* Internal to the pcckit runtime (pcckit.c, pcc_control.c): precision-dependent maths and the
 * small dense linear algebra both use. Not part of the public API. */
#ifndef PCC_LINALG_H
#define PCC_LINALG_H

#include <math.h>

#include "pcckit.h"

#ifdef PCC_FLOAT
#define P_SQRT sqrtf
#define P_SIN sinf
#define P_COS cosf
#define P_ATAN2 atan2f
#define P_ASIN asinf
#define P_FABS fabsf
#else
#define P_SQRT sqrt
#define P_SIN sin
#define P_COS cos
#define P_ATAN2 atan2
#define P_ASIN asin
#define P_FABS fabs
#endif

/* the two larger helpers are plain static (the compiler decides on inlining, as for the solvers'
 * own functions); a unit that uses neither compiles without a warning */
#if defined(__GNUC__) || defined(__clang__)
#define PCC_MAYBE_UNUSED __attribute__((unused))
#else
#define PCC_MAYBE_UNUSED
#endif

static inline int all_finite(const pcc_real *x, int n) {
    int i;
    for (i = 0; i < n; ++i)
        if (!(x[i] - x[i] == x[i] - x[i])) return 0; /* NaN or inf gives NaN */
    return 1;
}

/* finite and of a size the solvers and controllers can square without overflow (|x| <= PCC_INPUT_LIMIT,
 * pcckit.symbolic.limits.INPUT_LIMIT through pcc_model.h) */
static inline int in_range(const pcc_real *x, int n) {
    int i;
    if (!all_finite(x, n)) return 0;
    for (i = 0; i < n; ++i)
        if (P_FABS(x[i]) > PCC_INPUT_LIMIT) return 0;
    return 1;
}

static inline pcc_real dot(const pcc_real *a, const pcc_real *b, int n) {
    pcc_real s = PCC_R(0.0);
    int i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

static inline void copy(pcc_real *dst, const pcc_real *src, int n) {
    int i;
    for (i = 0; i < n; ++i) dst[i] = src[i];
}

static inline void zero(pcc_real *dst, int n) {
    int i;
    for (i = 0; i < n; ++i) dst[i] = PCC_R(0.0);
}

/* M = L L^T in place: n x n with leading dimension ld (column-major), the lower triangle read and
 * overwritten by L. Returns 0, or 1 when M is not positive definite. Both filters use it. */
PCC_MAYBE_UNUSED static int cholesky(pcc_real *M, int n, int ld) {
    int i, j, k;
    for (j = 0; j < n; ++j) {
        pcc_real d = M[j + ld * j];
        for (k = 0; k < j; ++k) d -= M[j + ld * k] * M[j + ld * k];
        if (!(d > PCC_R(0.0))) return 1;
        d = P_SQRT(d);
        M[j + ld * j] = d;
        for (i = j + 1; i < n; ++i) {
            pcc_real v = M[i + ld * j];
            for (k = 0; k < j; ++k) v -= M[i + ld * k] * M[j + ld * k];
            M[i + ld * j] = v / d;
        }
    }
    return 0;
}

/* ldl_solve and gram are plain static, not inline: inlining them into the LM loop made the IK
 * about 10 % slower (scripts/bench_c.py); both translation units call both. */

/* Solve (A + lam I) x = b for symmetric positive definite A (PCC_NU x PCC_NU, column-major) by an
 * LDL^T factorisation in locals (no square roots). Returns 0 on success, 1 when not positive definite. */
PCC_MAYBE_UNUSED static int ldl_solve(const pcc_real *restrict A, pcc_real lam, const pcc_real *restrict b, pcc_real *restrict x) {
    pcc_real L[PCC_NU * PCC_NU], D[PCC_NU], inv[PCC_NU], t[PCC_NU] = {PCC_R(0.0)}; /* t_k = L_jk D_k of the current row */
    int i, j, k;
    for (j = 0; j < PCC_NU; ++j) {
        pcc_real d = A[j + j * PCC_NU] + lam;
        for (k = 0; k < j; ++k) {
            t[k] = L[j + k * PCC_NU] * D[k];
            d -= t[k] * L[j + k * PCC_NU];
        }
        if (!(d > PCC_R(0.0))) return 1;
        D[j] = d;
        inv[j] = PCC_R(1.0) / d;
        for (i = j + 1; i < PCC_NU; ++i) {
            pcc_real v = A[i + j * PCC_NU];
            for (k = 0; k < j; ++k) v -= L[i + k * PCC_NU] * t[k];
            L[i + j * PCC_NU] = v * inv[j];
        }
    }
    for (i = 0; i < PCC_NU; ++i) { /* L y = b */
        pcc_real v = b[i];
        for (k = 0; k < i; ++k) v -= L[i + k * PCC_NU] * x[k];
        x[i] = v;
    }
    for (i = PCC_NU - 1; i >= 0; --i) { /* D L^T x = y */
        pcc_real v = x[i] * inv[i];
        for (k = i + 1; k < PCC_NU; ++k) v -= L[k + i * PCC_NU] * x[k];
        x[i] = v;
    }
    return 0;
}

/* A = J^T J (PCC_NU x PCC_NU) for J column-major with nr rows: one contiguous two-accumulator dot per
 * pair of columns, lower triangle mirrored. */
PCC_MAYBE_UNUSED static void gram(const pcc_real *J, int nr, pcc_real *A) {
    int i, j, k;
    for (j = 0; j < PCC_NU; ++j)
        for (i = j; i < PCC_NU; ++i) {
            const pcc_real *a = J + i * nr, *b = J + j * nr;
            pcc_real s0 = PCC_R(0.0), s1 = PCC_R(0.0);
            for (k = 0; k + 1 < nr; k += 2) { s0 += a[k] * b[k]; s1 += a[k + 1] * b[k + 1]; }
            if (k < nr) s0 += a[k] * b[k];
            A[i + j * PCC_NU] = A[j + i * PCC_NU] = s0 + s1;
        }
}

#endif /* PCC_LINALG_H */
