/* pcckit C runtime, estimation: the shape's iterated EKF (see pcckit.h), step for step as
 * pcckit.solvers.estimate: the constant-rate prediction, then Gauss-Newton on the maximum a
 * posteriori state with the generated measurement model (estimator_measurement: the IMUs, the
 * encoders and the PCC statics, with their exact Jacobian), then the Joseph-form covariance.
 * Matrices are column-major; every size is a compile-time constant of pcc_model.h. */
#include "pcc_internal.h"

#if PCC_WITH_ESTIMATOR

#define EX PCC_EST_NX
#define EZ PCC_EST_NZ
#define EU PCC_NU
#define EM PCC_N_TENDONS

void pcc_est_default_settings(pcc_est_settings *s) {
    if (!s) return;
    s->accel_noise = PCC_EST_ACCEL_NOISE;
    s->gyro_noise = PCC_EST_GYRO_NOISE;
    s->encoder_noise = PCC_EST_ENCODER_NOISE;
    s->statics_noise = PCC_EST_STATICS_NOISE;
    s->acceleration_density = PCC_EST_ACCELERATION_DENSITY;
    s->bias_walk = PCC_EST_BIAS_WALK;
    s->tension_walk = PCC_EST_TENSION_WALK;
    s->initial_bias = PCC_EST_INITIAL_BIAS;
    s->initial_rate = PCC_EST_INITIAL_RATE;
    s->initial_config = PCC_EST_INITIAL_CONFIG;
    s->initial_tension = PCC_EST_INITIAL_TENSION;
    s->use_tendons = PCC_EST_USE_TENDONS;
    s->max_iterations = PCC_EST_MAX_ITERATIONS;
    s->step_tol = PCC_EST_STEP_TOL;
}

static int est_settings_ok(const pcc_est_settings *s) {
    const pcc_real positive[] = {s->accel_noise, s->gyro_noise, s->encoder_noise, s->statics_noise,
                                 s->acceleration_density, s->tension_walk, s->initial_bias, s->initial_rate,
                                 s->initial_config, s->initial_tension};
    unsigned i;
    for (i = 0; i < sizeof positive / sizeof positive[0]; ++i)
        if (!(positive[i] > PCC_R(0.0)) || !all_finite(&positive[i], 1)) return 0;
    if (!(s->bias_walk >= PCC_R(0.0)) || !all_finite(&s->bias_walk, 1)) return 0;
    return s->max_iterations >= 1 && s->max_iterations <= 100 && s->step_tol >= PCC_R(0.0);
}

int pcc_est_init(const pcc_est_settings *s, pcc_est_state *st, const pcc_real *u0) {
    int i;
    if (!s || !st) return PCC_ERR_ARGUMENT;
    if (!est_settings_ok(s)) return PCC_ERR_ARGUMENT;
    if (u0 && !in_range(u0, EU)) return PCC_ERR_INPUT;
    zero(st->x, EX);
    zero(st->P, EX * EX);
    zero(st->encoder_zero, EM);
    if (u0) copy(st->x, u0, EU);
    for (i = PCC_EST_TENSION; i < EX; ++i) st->x[i] = PCC_EST_PRETENSION;
    for (i = 0; i < EX; ++i) {
        pcc_real sd = i < PCC_EST_DU ? s->initial_config : i < PCC_EST_BIAS ? s->initial_rate
                    : i < PCC_EST_TENSION ? s->initial_bias : s->initial_tension;
        st->P[i + EX * i] = sd * sd;
    }
    st->iterations = 0;
    st->status = PCC_OK;
    return PCC_OK;
}

int pcc_est_home(pcc_work *w, pcc_est_state *st, const pcc_real *u, const pcc_real *encoders) {
    pcc_real c0[EM];
    int i, rc;
    if (!w || !st || !u || !encoders) return PCC_ERR_ARGUMENT;
    if (!in_range(u, EU) || !in_range(encoders, EM)) return PCC_ERR_INPUT;
    zero(st->x_new, EX);
    copy(st->x_new, u, EU);
    for (i = PCC_EST_TENSION; i < EX; ++i) st->x_new[i] = PCC_EST_PRETENSION;
    zero(c0, EM);
    rc = call(w, F_EST, st->x_new, c0, NULL, st->h, st->H_all);
    if (rc) return rc;
    for (i = 0; i < EM; ++i) st->encoder_zero[i] = st->h[6 * PCC_N_SECTIONS + i] - encoders[i];
    return PCC_OK;
}

/* P <- F P F^T + Q, x <- F x: F adds dt du to u */
static void est_predict(const pcc_est_settings *s, pcc_est_state *st, pcc_real dt) {
    pcc_real *P = st->P;
    pcc_real q = s->acceleration_density;
    int i, j;
    for (i = 0; i < EU; ++i) st->x[i] += dt * st->x[PCC_EST_DU + i];
    for (j = 0; j < EX; ++j) /* rows: P <- F P */
        for (i = 0; i < EU; ++i) P[i + EX * j] += dt * P[PCC_EST_DU + i + EX * j];
    for (j = 0; j < EU; ++j) /* columns: (F P) F^T */
        for (i = 0; i < EX; ++i) P[i + EX * j] += dt * P[i + EX * (PCC_EST_DU + j)];
    for (i = 0; i < EU; ++i) {
        int u = i, du = PCC_EST_DU + i;
        P[u + EX * u] += q * dt * dt * dt / PCC_R(3.0);
        P[u + EX * du] += q * dt * dt / PCC_R(2.0);
        P[du + EX * u] += q * dt * dt / PCC_R(2.0);
        P[du + EX * du] += q * dt;
    }
    for (i = PCC_EST_BIAS; i < PCC_EST_TENSION; ++i) P[i + EX * i] += s->bias_walk * dt;
    for (i = PCC_EST_TENSION; i < EX; ++i) P[i + EX * i] += s->tension_walk * dt;
}

/* h and H (the used rows) at x */
static int est_measure(pcc_est_state *st, pcc_work *w, const pcc_real *x, int nz) {
    int i, j, rc = call(w, F_EST, x, st->encoder_zero, NULL, st->z, st->H_all);
    if (rc) return rc;
    for (i = 0; i < nz; ++i) {
        st->h[i] = st->z[st->rows[i]];
        for (j = 0; j < EX; ++j) st->H[i + EZ * j] = st->H_all[st->rows[i] + EZ * j];
    }
    return PCC_OK;
}

/* K = P H^T (H P H^T + R)^-1 by Cholesky; PCC_ERR_EVAL when S is not positive definite */
static int est_gain(pcc_est_state *st, const pcc_real *P, int nz) {
    pcc_real *S = st->S, *PHt = st->PHt, *K = st->K;
    int i, j, k;
    for (j = 0; j < nz; ++j) /* PHt = P H^T (EX x nz) */
        for (i = 0; i < EX; ++i) {
            pcc_real sum = PCC_R(0.0);
            for (k = 0; k < EX; ++k) sum += P[i + EX * k] * st->H[j + EZ * k];
            PHt[i + EX * j] = sum;
        }
    for (j = 0; j < nz; ++j) /* S = H PHt + R (lower triangle used) */
        for (i = j; i < nz; ++i) {
            pcc_real sum = PCC_R(0.0);
            for (k = 0; k < EX; ++k) sum += st->H[i + EZ * k] * PHt[k + EX * j];
            S[i + EZ * j] = sum + (i == j ? st->var[i] : PCC_R(0.0));
        }
    if (cholesky(S, nz, EZ)) return PCC_ERR_EVAL; /* S = L L^T in place */
    for (i = 0; i < EX; ++i) { /* row i of K: S k = PHt[i, :]^T */
        for (j = 0; j < nz; ++j) {
            pcc_real v = PHt[i + EX * j];
            for (k = 0; k < j; ++k) v -= S[j + EZ * k] * K[i + EX * k];
            K[i + EX * j] = v / S[j + EZ * j];
        }
        for (j = nz - 1; j >= 0; --j) {
            pcc_real v = K[i + EX * j];
            for (k = j + 1; k < nz; ++k) v -= S[k + EZ * j] * K[i + EX * k];
            K[i + EX * j] = v / S[j + EZ * j];
        }
    }
    return PCC_OK;
}

static int est_update(const pcc_est_settings *s, pcc_est_state *st, pcc_work *w, const pcc_real *zm, int nz) {
    pcc_real *x = st->x, *P = st->P;
    int it, i, j, k, rc, converged = 0;
    copy(st->x_prior, x, EX);
    copy(st->P_prior, P, EX * EX);
    for (it = 1; it <= s->max_iterations; ++it) {
        pcc_real step = PCC_R(0.0);
        if ((rc = est_measure(st, w, x, nz)) || (rc = est_gain(st, st->P_prior, nz))) return rc;
        for (i = 0; i < nz; ++i) { /* r = z - h - H (x_prior - x) */
            pcc_real v = zm[i] - st->h[i];
            for (k = 0; k < EX; ++k) v -= st->H[i + EZ * k] * (st->x_prior[k] - x[k]);
            st->r[i] = v;
        }
        for (i = 0; i < EX; ++i) { /* the step in the prediction's standard deviations */
            pcc_real v = st->x_prior[i], d;
            for (j = 0; j < nz; ++j) v += st->K[i + EX * j] * st->r[j];
            st->x_new[i] = v;
            d = P_FABS(v - x[i]) / P_SQRT(st->P_prior[i + EX * i]);
            if (d > step) step = d;
        }
        copy(x, st->x_new, EX);
        if (step <= s->step_tol) {
            converged = 1;
            break;
        }
    }
    st->iterations = it > s->max_iterations ? s->max_iterations : it;
    /* the gain at the last iterate; after a converged step, the one it was taken with */
    if (!converged && ((rc = est_measure(st, w, x, nz)) || (rc = est_gain(st, st->P_prior, nz)))) return rc;
    for (j = 0; j < EX; ++j) /* A = I - K H */
        for (i = 0; i < EX; ++i) {
            pcc_real v = i == j ? PCC_R(1.0) : PCC_R(0.0);
            for (k = 0; k < nz; ++k) v -= st->K[i + EX * k] * st->H[k + EZ * j];
            st->A[i + EX * j] = v;
        }
    for (j = 0; j < EX; ++j) /* B = A P_prior */
        for (i = 0; i < EX; ++i) {
            pcc_real v = PCC_R(0.0);
            for (k = 0; k < EX; ++k) v += st->A[i + EX * k] * st->P_prior[k + EX * j];
            st->B[i + EX * j] = v;
        }
    for (j = 0; j < EX; ++j) /* P = B A^T + K R K^T */
        for (i = 0; i < EX; ++i) {
            pcc_real v = PCC_R(0.0), q = PCC_R(0.0);
            for (k = 0; k < EX; ++k) v += st->B[i + EX * k] * st->A[j + EX * k];
            for (k = 0; k < nz; ++k) q += st->K[i + EX * k] * st->var[k] * st->K[j + EX * k];
            P[i + EX * j] = v + q;
        }
    return converged ? PCC_OK : PCC_NOT_CONVERGED;
}

int pcc_est_step(const pcc_est_settings *s, pcc_est_state *st, pcc_work *w, const pcc_real *accel,
                 const pcc_real *gyro, const pcc_real *encoders, pcc_real dt, pcc_real *tip_position,
                 pcc_real *tip_covariance) {
    const int n = PCC_N_SECTIONS;
    pcc_real zm[EZ];
    int i, j, k, nz = s && s->use_tendons ? EZ : 6 * n, rc;
    if (!s || !st || !w || !accel || !gyro || (s->use_tendons && !encoders)) return PCC_ERR_ARGUMENT;
    if (!est_settings_ok(s)) return PCC_ERR_ARGUMENT;
    if (dt <= PCC_R(0.0)) dt = PCC_CONTROL_DT;
    if (!in_range(accel, 3 * n) || !in_range(gyro, 3 * n) || (s->use_tendons && !in_range(encoders, EM)) ||
        !all_finite(&dt, 1) || dt > PCC_R(1.0)) {
        st->status = PCC_ERR_INPUT;
        return PCC_ERR_INPUT;
    }
    for (i = 0; i < nz; ++i) st->rows[i] = i; /* the used rows: all, or the IMUs' (the first 6N) */
    for (i = 0; i < n; ++i)
        for (k = 0; k < 3; ++k) {
            zm[6 * i + k] = accel[3 * i + k];
            zm[6 * i + 3 + k] = gyro[3 * i + k];
            st->var[6 * i + k] = s->accel_noise * s->accel_noise;
            st->var[6 * i + 3 + k] = s->gyro_noise * s->gyro_noise;
        }
    if (s->use_tendons) {
        for (i = 0; i < EM; ++i) {
            zm[6 * n + i] = encoders[i];
            st->var[6 * n + i] = s->encoder_noise * s->encoder_noise;
        }
        for (i = 6 * n + EM; i < EZ; ++i) { /* the statics read 0 */
            zm[i] = PCC_R(0.0);
            st->var[i] = s->statics_noise * s->statics_noise;
        }
    }
    /* the state before the step, kept in A and B: est_update writes them only after its last
     * evaluation, so that a failure returns with them intact */
    copy(st->A, st->P, EX * EX);
    copy(st->B, st->x, EX);
    est_predict(s, st, dt);
    rc = est_update(s, st, w, zm, nz);
    if (rc < 0) { /* put the state back */
        copy(st->x, st->B, EX);
        copy(st->P, st->A, EX * EX);
        st->status = rc;
        return rc;
    }
    st->status = rc;
    if (tip_position || tip_covariance) {
        pcc_real p[3], J[3 * EU], Jt[3 * EU];
        int rt = call3(w, F_EST_TIP, st->x, NULL, NULL, p, J, Jt);
        if (rt) return rt;
        if (tip_position) copy(tip_position, p, 3);
        if (tip_covariance)
            for (j = 0; j < 3; ++j)
                for (i = 0; i < 3; ++i) {
                    pcc_real v = PCC_R(0.0);
                    int a, b;
                    for (a = 0; a < EU; ++a)
                        for (b = 0; b < EU; ++b) v += J[i + 3 * a] * st->P[a + EX * b] * J[j + 3 * b];
                    tip_covariance[i + 3 * j] = v;
                }
    }
    return rc;
}

#undef EX
#undef EZ
#undef EU
#undef EM

#else /* built without the estimator: its entry points say so */

void pcc_est_default_settings(pcc_est_settings *s) { (void)s; }
int pcc_est_init(const pcc_est_settings *s, pcc_est_state *st, const pcc_real *u0) {
    (void)s; (void)st; (void)u0;
    return PCC_ERR_ARGUMENT;
}
int pcc_est_home(pcc_work *w, pcc_est_state *st, const pcc_real *u, const pcc_real *encoders) {
    (void)w; (void)st; (void)u; (void)encoders;
    return PCC_ERR_ARGUMENT;
}
int pcc_est_step(const pcc_est_settings *s, pcc_est_state *st, pcc_work *w, const pcc_real *accel,
                 const pcc_real *gyro, const pcc_real *encoders, pcc_real dt, pcc_real *tip_position,
                 pcc_real *tip_covariance) {
    (void)s; (void)st; (void)w; (void)accel; (void)gyro; (void)encoders; (void)dt; (void)tip_position;
    (void)tip_covariance;
    return PCC_ERR_ARGUMENT;
}

#endif /* PCC_WITH_ESTIMATOR */
