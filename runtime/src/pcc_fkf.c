/* pcckit C runtime, the FK filter (see pcckit.h): a Kalman filter of the configuration and its
 * rate on FK's solutions, step for step as pcckit.solvers.fk_filter. The measurement u_fk = u +
 * noise has the covariance R = sigma^2 (A^T A)^-1 (A: the roll and pitch's Jacobian at u_fk), so
 * H = [I 0] and each tick costs two small Cholesky factorisations and products of size 2N x 2N:
 * about 10,000 instructions on a Cortex-M4F for three sections (scripts/firmware-test). Matrices
 * are column-major. */
#include "pcc_internal.h"

#if PCC_WITH_FKF

#define FN PCC_NU       /* the configuration's size */
#define FX (2 * PCC_NU) /* the state's */

void pcc_fkf_default_settings(pcc_fkf_settings *s) {
    if (!s) return;
    s->attitude_noise = PCC_FKF_ATTITUDE_NOISE;
    s->acceleration_density = PCC_FKF_ACCELERATION_DENSITY;
    s->initial_config = PCC_FKF_INITIAL_CONFIG;
    s->initial_rate = PCC_FKF_INITIAL_RATE;
}

static int fkf_settings_ok(const pcc_fkf_settings *s) {
    const pcc_real v[] = {s->attitude_noise, s->acceleration_density, s->initial_config, s->initial_rate};
    unsigned i;
    for (i = 0; i < sizeof v / sizeof v[0]; ++i)
        if (!(v[i] > PCC_R(0.0)) || !all_finite(&v[i], 1)) return 0;
    return 1;
}

int pcc_fkf_init(const pcc_fkf_settings *s, pcc_fkf_state *st, const pcc_real *u0) {
    int i;
    if (!s || !st || !fkf_settings_ok(s)) return PCC_ERR_ARGUMENT;
    if (u0 && !in_range(u0, FN)) return PCC_ERR_INPUT;
    zero(st->x, FX);
    zero(st->P, FX * FX);
    if (u0) copy(st->x, u0, FN);
    for (i = 0; i < FN; ++i) {
        st->P[i + FX * i] = s->initial_config * s->initial_config;
        st->P[FN + i + FX * (FN + i)] = s->initial_rate * s->initial_rate;
    }
    st->status = PCC_OK;
    return PCC_OK;
}

/* y <- (L L^T)^-1 y for one vector y of n entries, stride inc */
static void fkf_solve(const pcc_real *L, int n, pcc_real *y, int inc) {
    int i, k;
    for (i = 0; i < n; ++i) {
        pcc_real v = y[inc * i];
        for (k = 0; k < i; ++k) v -= L[i + n * k] * y[inc * k];
        y[inc * i] = v / L[i + n * i];
    }
    for (i = n - 1; i >= 0; --i) {
        pcc_real v = y[inc * i];
        for (k = i + 1; k < n; ++k) v -= L[k + n * i] * y[inc * k];
        y[inc * i] = v / L[i + n * i];
    }
}

/* P <- F P F^T + Q, x <- F x: F adds dt du to u; Q of white acceleration of density q */
static void fkf_predict(const pcc_fkf_settings *s, pcc_fkf_state *st, pcc_real dt) {
    pcc_real *P = st->P, q = s->acceleration_density;
    int i, j;
    for (i = 0; i < FN; ++i) st->x[i] += dt * st->x[FN + i];
    for (j = 0; j < FX; ++j) /* rows: F P */
        for (i = 0; i < FN; ++i) P[i + FX * j] += dt * P[FN + i + FX * j];
    for (j = 0; j < FN; ++j) /* columns: (F P) F^T */
        for (i = 0; i < FX; ++i) P[i + FX * j] += dt * P[i + FX * (FN + j)];
    for (i = 0; i < FN; ++i) {
        P[i + FX * i] += q * dt * dt * dt / PCC_R(3.0);
        P[i + FX * (FN + i)] += q * dt * dt / PCC_R(2.0);
        P[FN + i + FX * i] += q * dt * dt / PCC_R(2.0);
        P[FN + i + FX * (FN + i)] += q * dt;
    }
}

static int fkf_update(const pcc_fkf_settings *s, pcc_fkf_state *st, pcc_work *w, const pcc_real *u_fk) {
    pcc_real *P = st->P, *A = st->A, *G = st->G, *S = st->S, *K = st->K;
    pcc_real var = s->attitude_noise * s->attitude_noise, r[FN];
    int i, j, k, rc;
    if ((rc = call(w, F_ATT, u_fk, NULL, NULL, st->q, A))) return rc; /* A: d(roll, pitch)/du, 2N x NU */
    for (j = 0; j < FN; ++j) /* G = A^T A (lower triangle) */
        for (i = j; i < FN; ++i) {
            pcc_real v = PCC_R(0.0);
            for (k = 0; k < FN; ++k) v += A[k + FN * i] * A[k + FN * j];
            G[i + FN * j] = v;
        }
    if (cholesky(G, FN, FN)) return PCC_ERR_EVAL;
    for (j = 0; j < FN; ++j) { /* S = var G^-1 + P_uu, column by column */
        pcc_real *c = S + FN * j;
        zero(c, FN);
        c[j] = var;
        fkf_solve(G, FN, c, 1);
        for (i = 0; i < FN; ++i) c[i] += P[i + FX * j];
    }
    for (j = 0; j < FN; ++j) /* symmetrised: the mean of the two triangles */
        for (i = j + 1; i < FN; ++i) S[i + FN * j] = S[j + FN * i] = PCC_R(0.5) * (S[i + FN * j] + S[j + FN * i]);
    if (cholesky(S, FN, FN)) return PCC_ERR_EVAL;
    for (i = 0; i < FX; ++i) { /* row i of K = P[:, :N] S^-1: S k = P[:N, i] */
        for (k = 0; k < FN; ++k) K[i + FX * k] = P[k + FX * i];
        fkf_solve(S, FN, K + i, FX);
    }
    for (i = 0; i < FN; ++i) r[i] = u_fk[i] - st->x[i];
    for (i = 0; i < FX; ++i) {
        pcc_real v = PCC_R(0.0);
        for (k = 0; k < FN; ++k) v += K[i + FX * k] * r[k];
        st->x[i] += v;
    }
    for (j = 0; j < FX; ++j) { /* P <- P - K P[:N, :], the lower triangle, then mirrored */
        copy(r, P + FX * j, FN); /* column j's first N entries, read by every row below */
        for (i = j; i < FX; ++i) {
            pcc_real v = P[i + FX * j];
            for (k = 0; k < FN; ++k) v -= K[i + FX * k] * r[k];
            P[i + FX * j] = v;
        }
    }
    for (j = 0; j < FX; ++j)
        for (i = j + 1; i < FX; ++i) P[j + FX * i] = P[i + FX * j];
    return PCC_OK;
}

int pcc_fkf_step(const pcc_fkf_settings *s, pcc_fkf_state *st, pcc_work *w, const pcc_real *u_fk, pcc_real dt) {
    int rc;
    if (!s || !st || !w || !fkf_settings_ok(s)) return PCC_ERR_ARGUMENT;
    if (dt <= PCC_R(0.0)) dt = PCC_CONTROL_DT;
    if ((u_fk && !in_range(u_fk, FN)) || !all_finite(&dt, 1) || dt > PCC_R(1.0)) {
        st->status = PCC_ERR_INPUT;
        return PCC_ERR_INPUT;
    }
    copy(st->x_keep, st->x, FX);
    copy(st->P_keep, st->P, FX * FX);
    fkf_predict(s, st, dt);
    rc = u_fk ? fkf_update(s, st, w, u_fk) : PCC_OK;
    if (rc) { /* put the state back */
        copy(st->x, st->x_keep, FX);
        copy(st->P, st->P_keep, FX * FX);
    }
    st->status = rc;
    return rc;
}

#undef FN
#undef FX

#else /* built without the FK filter: its entry points say so */

void pcc_fkf_default_settings(pcc_fkf_settings *s) { (void)s; }
int pcc_fkf_init(const pcc_fkf_settings *s, pcc_fkf_state *st, const pcc_real *u0) {
    (void)s; (void)st; (void)u0;
    return PCC_ERR_ARGUMENT;
}
int pcc_fkf_step(const pcc_fkf_settings *s, pcc_fkf_state *st, pcc_work *w, const pcc_real *u_fk, pcc_real dt) {
    (void)s; (void)st; (void)w; (void)u_fk; (void)dt;
    return PCC_ERR_ARGUMENT;
}

#endif /* PCC_WITH_FKF */
