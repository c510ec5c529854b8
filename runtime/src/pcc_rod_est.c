/* The rod-model estimator in C: see pcc_rod_est.h and pcckit.solvers.rod_estimate. */
#include "pcc_rod_est.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "pcc_statics_functions.h"

#define NX PCC_ST_NX_DISKS
#define M PCC_ST_N_TENDONS
#define NS PCC_ST_N_SECTIONS
#define NT PCC_RE_NT
#define NEWTON_TOL 1e-9 /* every equilibrium is solved to this balance (N, N m), as in Python */
#define NEWTON_MAX_ITER 50
#define STRETCH_KEY (PCC_ST_DISKS + 2) /* the kept factorisation of the disks' stretch problem */
/* an iterate further than this many prior standard deviations (in any state) from where the
 * sensitivities were made is linearised afresh (a large first step from a poor prior) */
#define RELINEARISE 1.0

size_t pcc_rod_est_size(void) { return sizeof(pcc_rod_est); }
size_t pcc_rod_est_struct_size(int which) {
    return which == 0 ? sizeof(pcc_rod_est_settings) : which == 1 ? sizeof(pcc_rod_est_info) : 0;
}

void pcc_rod_est_default_settings(pcc_rod_est_settings *s) {
    s->accel_noise = PCC_RE_DEFAULT_ACCEL_NOISE;
    s->attitude_error = PCC_RE_DEFAULT_ATTITUDE_ERROR;
    s->length_error = PCC_RE_DEFAULT_LENGTH_ERROR;
    s->tension_noise = PCC_RE_DEFAULT_TENSION_NOISE;
    s->force_walk = PCC_RE_DEFAULT_FORCE_WALK;
    s->offset_walk = PCC_RE_DEFAULT_OFFSET_WALK;
    s->initial_force = PCC_RE_DEFAULT_INITIAL_FORCE;
    s->initial_offset = PCC_RE_DEFAULT_INITIAL_OFFSET;
    s->step_tol = PCC_RE_DEFAULT_STEP_TOL;
    s->tracker_noise = PCC_RE_DEFAULT_TRACKER_NOISE;
    s->response_time = PCC_RE_DEFAULT_RESPONSE_TIME;
    s->force_rate_walk = PCC_RE_DEFAULT_FORCE_RATE_WALK;
    s->max_iterations = PCC_RE_DEFAULT_MAX_ITERATIONS;
    s->refactor_every = PCC_RE_DEFAULT_REFACTOR_EVERY;
    s->measure_tensions = 0;
    s->estimate_offsets = 0;
    s->measure_tip = 0;
}

int pcc_rod_est_estimate(const pcc_rod_est *e, int *n_state, double *theta, double *covariance, double *tip,
                         double *tip_covariance, double *tensions, double *tension_covariance, double *strains) {
    if (!e || !e->homed) return PCC_RE_INVALID_ARGUMENT;
    if (n_state) *n_state = e->nt;
    if (theta) memcpy(theta, e->theta, sizeof(double) * (size_t)e->nt);
    if (covariance) memcpy(covariance, e->P, sizeof(double) * (size_t)(e->nt * e->nt));
    if (tip) memcpy(tip, e->tip, sizeof e->tip);
    if (tip_covariance) memcpy(tip_covariance, e->tip_cov, sizeof e->tip_cov);
    if (tensions) memcpy(tensions, e->T, sizeof e->T);
    if (tension_covariance) memcpy(tension_covariance, e->tension_cov, sizeof e->tension_cov);
    if (strains) memcpy(strains, e->x, sizeof e->x);
    return PCC_RE_SOLVED;
}

#if PCC_ST_ROD_ESTIMATOR

static int finite_n(const double *v, int n) {
    int i;
    for (i = 0; i < n; ++i)
        if (!(fabs(v[i]) <= PCC_ST_INPUT_LIMIT)) return 0; /* NaN, infinities and beyond the limit */
    return 1;
}

static int positive(double v) { return v > 0.0 && v <= PCC_ST_INPUT_LIMIT; }
static int nonnegative(double v) { return v >= 0.0 && v <= PCC_ST_INPUT_LIMIT; }

/* in place: A (n x n, column-major, symmetric positive definite) -> its lower Cholesky factor */
static int cholesky(double *A, int n) {
    int i, j, k;
    for (j = 0; j < n; ++j) {
        double d = A[j + j * n];
        for (k = 0; k < j; ++k) d -= A[j + k * n] * A[j + k * n];
        if (!(d > 0.0)) return 1; /* not positive definite, or NaN */
        d = sqrt(d);
        A[j + j * n] = d;
        for (i = j + 1; i < n; ++i) {
            double v = A[i + j * n];
            for (k = 0; k < j; ++k) v -= A[i + k * n] * A[j + k * n];
            A[i + j * n] = v / d;
        }
    }
    return 0;
}

/* B (n x m) := A^-1 B with A's lower Cholesky factor L */
static void chol_solve(const double *L, int n, double *B, int m) {
    int i, j, k;
    for (j = 0; j < m; ++j) {
        double *b = B + j * n;
        for (i = 0; i < n; ++i) {
            double v = b[i];
            for (k = 0; k < i; ++k) v -= L[i + k * n] * b[k];
            b[i] = v / L[i + i * n];
        }
        for (i = n - 1; i >= 0; --i) {
            double v = b[i];
            for (k = i + 1; k < n; ++k) v -= L[k + i * n] * b[k];
            b[i] = v / L[i + i * n];
        }
    }
}

static int call(int (*f)(const double **, double **, int *, double *, int), const double **args, int n_args,
                double **outs, int n_outs, pcc_statics_work *w) {
    int i;
    for (i = 0; i < n_args; ++i) w->arg[i] = args[i];
    for (i = 0; i < n_outs; ++i) w->res[i] = outs[i];
    return f(w->arg, w->res, w->iw, w->w, 0);
}

/* the accelerometers, the tip and the sections' axes at (x, T) */
static int readings(pcc_rod_est *e, const double *x, const double *T, double *tip) {
    const double *args[2];
    double *outs[3];
    args[0] = x;
    args[1] = T;
    outs[0] = e->accel;
    outs[1] = tip;
    outs[2] = e->axes;
    return call(pccst_rod_readings, args, 2, outs, 3, &e->st);
}

/* their change along state column j of the sensitivity (dx, dT): into H's column j and dtip's */
static int readings_forward(pcc_rod_est *e, int j) {
    const double *args[4];
    double *outs[2];
    args[0] = e->xs;
    args[1] = e->Ts;
    args[2] = e->dx + j * NX;
    args[3] = e->dT + j * M;
    outs[0] = e->tmp + j * 3 * NS;
    outs[1] = e->dtip + j * 3;
    return call(pccst_rod_readings_forward, args, 4, outs, 2, &e->st);
}

int pcc_rod_est_init(pcc_rod_est *e, const pcc_rod_est_settings *s) {
    int i;
    double sa;
    if (!e || !s) return PCC_RE_INVALID_ARGUMENT;
    if (!positive(s->accel_noise) || !positive(s->tension_noise) || !positive(s->force_walk) ||
        !positive(s->offset_walk) || !positive(s->initial_force) || !positive(s->initial_offset) ||
        !positive(s->step_tol) || !positive(s->tracker_noise) || !nonnegative(s->attitude_error) ||
        !nonnegative(s->length_error) || !(s->response_time >= 0.0 && s->response_time <= PCC_RE_MAX_DT) ||
        !positive(s->force_rate_walk) ||
        s->max_iterations < 1 || s->max_iterations > PCC_RE_MAX_ITERATIONS || s->refactor_every < 0)
        return PCC_RE_INVALID_ARGUMENT;
    e->s = *s;
    e->ne = 3 + (s->estimate_offsets ? M : 0);
    e->nr = s->response_time > 0.0 ? 3 : 0; /* the force's rate: the shape shows the force of response_time ago */
    e->nq = e->ne + e->nr;
    e->nl = s->measure_tip && s->length_error > 0.0 ? NS : 0; /* the tracker sees the lengths' errors */
    e->nt = e->nq + e->nl;
    e->nz = 3 * NS + (s->measure_tensions ? M : 0) + (s->measure_tip ? 3 : 0);
    sa = s->accel_noise * s->accel_noise + PCC_ST_GRAVITY * PCC_ST_GRAVITY * s->attitude_error * s->attitude_error;
    for (i = 0; i < 3 * NS; ++i) e->R[i] = sa;
    for (i = 3 * NS; i < 3 * NS + (s->measure_tensions ? M : 0); ++i) e->R[i] = s->tension_noise * s->tension_noise;
    for (; i < e->nz; ++i) e->R[i] = s->tracker_noise * s->tracker_noise;
    pcc_statics_init_work(&e->st);
    e->homed = 0;
    return pcc_rod_est_home(e, NULL);
}

int pcc_rod_est_home(pcc_rod_est *e, const double *encoders) {
    pcc_statics_settings ss;
    pcc_statics_info info;
    double lengths[M];
    static const double zero3[3] = {0.0, 0.0, 0.0};
    int i, j, rc;
    if (!e) return PCC_RE_INVALID_ARGUMENT;
    if (encoders && !finite_n(encoders, M)) return PCC_RE_INVALID_INPUT;
    pcc_statics_default_settings(&ss);
    ss.tol = NEWTON_TOL;
    pcc_statics_straight(PCC_ST_DISKS, e->x);
    for (j = 0; j < M; ++j) e->T[j] = PCC_ST_PRETENSION;
    rc = pcc_statics_solve(PCC_ST_DISKS, e->T, zero3, zero3, e->x, &ss, &e->st, &info);
    if (rc != PCC_ST_OK || pcc_statics_lengths(PCC_ST_DISKS, e->x, e->T, lengths, NULL, &e->st) != PCC_ST_OK)
        return PCC_RE_FAILED; /* the pretensioned rod has no equilibrium in the model's statics */
    for (j = 0; j < M; ++j) {
        double free_length = lengths[j] - e->T[j] / PCC_ST_TENDON_STIFFNESS;
        e->encoder_zero[j] = free_length - (encoders ? encoders[j] : free_length);
        e->last_encoders[j] = encoders ? encoders[j] : free_length; /* at rest: the robot's reading of the last period */
    }
    memset(e->theta, 0, sizeof e->theta);
    memset(e->P, 0, sizeof e->P);
    for (i = 0; i < e->nt; ++i) { /* the force's rate: initial_force per second */
        double sd = i < 3 ? e->s.initial_force : i < e->ne ? e->s.initial_offset : i < e->nq ? e->s.initial_force
                                                                                              : e->s.length_error;
        e->P[i + i * e->nt] = sd * sd;
    }
    memset(e->dx, 0, sizeof e->dx);
    memset(e->dT, 0, sizeof e->dT);
    if (readings(e, e->x, e->T, e->tip)) return PCC_RE_FAILED;
    for (i = 0; i < 9; ++i) e->tip_cov[i] = NAN; /* no linearisation yet */
    for (i = 0; i < M * M; ++i) e->tension_cov[i] = NAN;
    e->age = 0;
    e->lin_valid = 0; /* the first update linearises afresh */
    e->st.lu_method = -1;
    e->homed = 1;
    return PCC_RE_SOLVED;
}

/* the equilibrium (e->xs, e->Ts, warm from their values) under theta with the encoders; *refresh
 * set when the sensitivities are to be made anew, on the kept factorisation: when the solve
 * refactored (its factors are fresh), or after refactor_every updates (factorised here, at the
 * equilibrium), or when none are kept */
static int equilibrium(pcc_rod_est *e, const double *theta, const double *encoders, pcc_rod_est_info *info,
                       int *refresh, int moved) {
    pcc_statics_settings ss;
    pcc_statics_info si;
    static const double zero3[3] = {0.0, 0.0, 0.0};
    int j, rc;
    for (j = 0; j < M; ++j)
        e->free_lengths[j] = encoders[j] + e->encoder_zero[j] + (e->s.estimate_offsets ? theta[3 + j] : 0.0);
    for (j = 0; j < 3; ++j) /* the force the shape shows: response_time ago */
        e->force_eq[j] = theta[j] - (e->nr ? e->s.response_time * theta[e->ne + j] : 0.0);
    pcc_statics_default_settings(&ss);
    ss.tol = NEWTON_TOL;
    ss.max_iter = NEWTON_MAX_ITER;
    ss.reuse_jacobian = 1;
    rc = pcc_statics_solve_stretch(PCC_ST_DISKS, e->free_lengths, PCC_ST_TENDON_STIFFNESS, e->force_eq, zero3, e->xs, e->Ts,
                                   &ss, &e->st, &si);
    info->jacobians += si.jacobians;
    if (rc != PCC_ST_OK || !finite_n(e->xs, NX) || !finite_n(e->Ts, M)) return 1;
    if (si.jacobians > 0 && e->st.lu_method == STRETCH_KEY) {
        *refresh = 1;
    } else if (e->st.lu_method != STRETCH_KEY || !e->lin_valid || moved ||
               (e->s.refactor_every > 0 && e->age >= e->s.refactor_every)) {
        if (pcc_statics_factorise_stretch(PCC_ST_DISKS, e->free_lengths, PCC_ST_TENDON_STIFFNESS, e->force_eq, zero3, e->xs,
                                          e->Ts, &e->st) != PCC_ST_OK)
            return 1;
        info->jacobians++;
        *refresh = 1;
    }
    if (*refresh) e->age = 0;
    return 0;
}

/* the equilibrium's sensitivity to the state at (xs, Ts), Y = -G^-1 G_theta on the kept
 * factorisation, and the readings' along it: H (nz x nt), dtip (3 x nt), dx, dT; the force's rate
 * moves the equilibrium as -response_time times the force does */
static int sensitivities(pcc_rod_est *e, const double *theta) {
    const int n = NX + M, nt = e->ne; /* the length errors do not move the equilibrium */
    const double *args[2];
    double *outs[1];
    int i, j;
    e->lin_valid = 0;
    args[0] = e->xs;
    args[1] = e->Ts;
    outs[0] = e->dFdf;
    if (call(pccst_rod_force_jacobian, args, 2, outs, 1, &e->st)) return 1;
    /* G_theta's columns are dF/df (force) and k a e_j (offsets: the free length enters
     * T_j - k max(0, l_j - free_j) as + k a) */
    memset(e->Y, 0, sizeof(double) * (size_t)(n * nt));
    for (j = 0; j < 3; ++j)
        for (i = 0; i < NX; ++i) e->Y[i + j * n] = -e->dFdf[i + j * NX];
    for (j = 3; j < nt; ++j) e->Y[NX + (j - 3) + j * n] = e->Ts[j - 3] > 0.0 ? -PCC_ST_TENDON_STIFFNESS : 0.0;
    if (pcc_statics_kept_solve(PCC_ST_DISKS, 1, e->Y, nt, &e->st) != PCC_ST_OK) return 1;
    for (j = 0; j < e->nt; ++j) { /* the sensitivity's columns split: the strains', the tensions' */
        for (i = 0; i < NX; ++i) e->dx[i + j * NX] = j < nt ? e->Y[i + j * n] : 0.0;
        for (i = 0; i < M; ++i) e->dT[i + j * M] = j < nt ? e->Y[NX + i + j * n] : 0.0;
    }
    for (j = 0; j < nt; ++j)
        if (readings_forward(e, j)) return 1;
    for (j = nt; j < e->nq; ++j) { /* the rate's columns: -response_time times the force's */
        const double c = -e->s.response_time;
        for (i = 0; i < NX; ++i) e->dx[i + j * NX] = c * e->dx[i + (j - nt) * NX];
        for (i = 0; i < M; ++i) e->dT[i + j * M] = c * e->dT[i + (j - nt) * M];
        for (i = 0; i < 3 * NS; ++i) e->tmp[i + j * 3 * NS] = c * e->tmp[i + (j - nt) * 3 * NS];
        for (i = 0; i < 3; ++i) e->dtip[i + j * 3] = c * e->dtip[i + (j - nt) * 3];
    }
    for (j = 0; j < e->nt; ++j) /* H = [daccel; dT; dtip], from the forward calls' 3NS x nq block */
        for (i = 0; i < 3 * NS; ++i) e->H[i + j * e->nz] = j < e->nq ? e->tmp[i + j * 3 * NS] : 0.0;
    if (e->s.measure_tensions)
        for (j = 0; j < e->nt; ++j)
            for (i = 0; i < M; ++i) e->H[3 * NS + i + j * e->nz] = e->dT[i + j * M];
    if (!finite_n(e->H, e->nz * e->nt) || !finite_n(e->dtip, 3 * e->nq)) return 1;
    memcpy(e->theta_sens, theta, sizeof(double) * (size_t)e->nt);
    e->lin_valid = 1;
    return 0;
}

/* the readings h = [accel; T; tip] at the equilibrium (xs, Ts) and the length errors of theta: the
 * rod's tip (tip_lin) moved along each section's end-disk axis by its length error; the tip rows of
 * H along the length errors are those axes (times the sections' lengths), here */
static int measure(pcc_rod_est *e, const double *theta) {
    int i, k;
    if (readings(e, e->xs, e->Ts, e->tip_lin)) return 1;
    for (i = 0; i < 3 * NS; ++i) e->h[i] = e->accel[i];
    i = 3 * NS;
    if (e->s.measure_tensions)
        for (k = 0; k < M; ++k) e->h[i++] = e->Ts[k];
    for (k = 0; k < e->nl; ++k) { /* dtip's length columns */
        int a;
        for (a = 0; a < 3; ++a) e->dtip[a + (e->nq + k) * 3] = e->axes[a + 3 * k];
    }
    if (e->s.measure_tip) {
        int a, j;
        for (a = 0; a < 3; ++a) {
            double v = e->tip_lin[a];
            for (k = 0; k < e->nl; ++k) v += e->axes[a + 3 * k] * theta[e->nq + k];
            e->h[i + a] = v;
            for (j = 0; j < e->nt; ++j) e->H[i + a + j * e->nz] = e->dtip[a + j * 3];
        }
    }
    return !finite_n(e->h, e->nz) || !finite_n(e->tip_lin, 3) || !finite_n(e->axes, 3 * NS);
}

/* the gain K (nt x nz) = Pp H^T (H Pp H^T + R)^-1 */
static int gain(pcc_rod_est *e) {
    const int nt = e->nt, nz = e->nz;
    int i, j, k;
    for (j = 0; j < nz; ++j) /* tmp = Pp H^T (nt x nz) */
        for (i = 0; i < nt; ++i) {
            double v = 0.0;
            for (k = 0; k < nt; ++k) v += e->Pp[i + k * nt] * e->H[j + k * nz];
            e->tmp[i + j * nt] = v;
        }
    for (j = 0; j < nz; ++j) /* S = H tmp + R */
        for (i = 0; i < nz; ++i) {
            double v = i == j ? e->R[i] : 0.0;
            for (k = 0; k < nt; ++k) v += e->H[i + k * nz] * e->tmp[k + j * nt];
            e->S[i + j * nz] = v;
        }
    if (cholesky(e->S, nz)) return 1;
    for (j = 0; j < nz; ++j) /* K^T = S^-1 tmp^T (nz x nt) into K, then transposed */
        for (i = 0; i < nt; ++i) e->K[j + i * nz] = e->tmp[i + j * nt];
    chol_solve(e->S, nz, e->K, nt);
    memcpy(e->tmp, e->K, sizeof(double) * (size_t)(nz * nt));
    for (j = 0; j < nz; ++j)
        for (i = 0; i < nt; ++i) e->K[i + j * nt] = e->tmp[j + i * nz];
    return 0;
}

int pcc_rod_est_step(pcc_rod_est *e, const double *accel, const double *encoders, const double *tensions,
                     const double *tip, double dt, pcc_rod_est_info *info) {
    int nt, nz, i, j, k, it, converged = 0, linearised = 0;
    double prior[NT], theta[NT], scale[NT], delta[NT];
    if (!e || !info) return PCC_RE_INVALID_ARGUMENT;
    info->status = PCC_RE_INVALID_ARGUMENT;
    info->iterations = info->jacobians = 0;
    if (!e->homed || !accel || !encoders || (e->s.measure_tensions ? !tensions : tensions != NULL) ||
        (e->s.measure_tip ? !tip : tip != NULL))
        return PCC_RE_INVALID_ARGUMENT;
    info->status = PCC_RE_INVALID_INPUT;
    if (!finite_n(accel, 3 * NS) || !finite_n(encoders, M) || (tensions && !finite_n(tensions, M)) ||
        (tip && !finite_n(tip, 3)) || !(dt > 0.0 && dt <= PCC_RE_MAX_DT))
        return PCC_RE_INVALID_INPUT;
    nt = e->nt;
    nz = e->nz;
    for (i = 0; i < 3 * NS; ++i) e->z[i] = accel[i];
    for (i = 0; i < (tensions ? M : 0); ++i) e->z[3 * NS + i] = tensions[i];
    for (i = 0; i < (tip ? 3 : 0); ++i) e->z[nz - 3 + i] = tip[i];
    { /* the encoders the shape shows: response_time ago, between the last reading and this one
       * (never beyond the last) */
        const double lag = e->nr ? (e->s.response_time < dt ? e->s.response_time / dt : 1.0) : 0.0;
        for (j = 0; j < M; ++j) {
            e->lagged[j] = encoders[j] - lag * (encoders[j] - e->last_encoders[j]);
            e->last_encoders[j] = encoders[j];
        }
    }
    /* the prediction: the force moved by its rate over dt (A = I + dt E), P = A P A^T + Q */
    memcpy(e->Pp, e->P, sizeof(double) * (size_t)(nt * nt));
    for (i = 0; i < nt; ++i) prior[i] = e->theta[i];
    for (k = 0; k < e->nr; ++k) {
        const int r = e->ne + k;
        prior[k] += dt * e->theta[r];
        for (j = 0; j < nt; ++j) e->Pp[k + j * nt] += dt * e->Pp[r + j * nt]; /* rows: A P */
        for (i = 0; i < nt; ++i) e->Pp[i + k * nt] += dt * e->Pp[i + r * nt]; /* columns: (A P) A^T */
    }
    for (i = 0; i < nt; ++i) {
        e->Pp[i + i * nt] += (i < 3 ? e->s.force_walk : i < e->ne ? e->s.offset_walk
                              : i < e->nq ? e->s.force_rate_walk : 0.0) * dt; /* lengths: constant */
        scale[i] = 1.0 / sqrt(e->Pp[i + i * nt]);
        theta[i] = prior[i];
    }
    e->age++;
    memcpy(e->xs, e->x, sizeof e->xs);
    memcpy(e->Ts, e->T, sizeof e->Ts);
    if (e->lin_valid && e->s.estimate_offsets) { /* the encoders move the free lengths as the offsets do:
                                                  * the solve starts from their first-order move */
        for (j = 0; j < M; ++j) {
            double d = e->lagged[j] - e->encoders[j];
            for (i = 0; i < NX; ++i) e->xs[i] += e->dx[i + (3 + j) * NX] * d;
            for (i = 0; i < M; ++i) e->Ts[i] += e->dT[i + (3 + j) * M] * d;
        }
        for (i = 0; i < M; ++i) e->Ts[i] = e->Ts[i] > 0.0 ? e->Ts[i] : 0.0;
    }
    for (it = 1; it <= e->s.max_iterations; ++it) {
        double step = 0.0;
        int refresh = 0, moved;
        if (it > 1) { /* the solve starts from the last linearisation moved to first order */
            for (i = 0; i < NX; ++i) {
                double v = e->x_lin[i];
                for (k = 0; k < nt; ++k) v += e->dx[i + k * NX] * (theta[k] - e->theta_lin[k]);
                e->xs[i] = v;
            }
            for (i = 0; i < M; ++i) {
                double v = e->T_lin[i];
                for (k = 0; k < nt; ++k) v += e->dT[i + k * M] * (theta[k] - e->theta_lin[k]);
                e->Ts[i] = v > 0.0 ? v : 0.0;
            }
        }
        moved = 0; /* the iterate this far from where the sensitivities were made: made anew */
        for (i = 0; i < e->nq; ++i)
            if (!(fabs(theta[i] - e->theta_sens[i]) * scale[i] <= RELINEARISE)) moved = 1;
        if (equilibrium(e, theta, e->lagged, info, &refresh, moved)) break; /* after one linearisation: it stands */
        if ((refresh && sensitivities(e, theta)) || measure(e, theta) || gain(e)) {
            linearised = 0; /* a singular gain or a failed evaluation: no consistent linearisation */
            break;
        }
        linearised = 1;
        memcpy(e->x_lin, e->xs, sizeof e->xs);
        memcpy(e->T_lin, e->Ts, sizeof e->Ts);
        memcpy(e->theta_lin, theta, sizeof(double) * (size_t)nt);
        info->iterations = it;
        for (i = 0; i < nz; ++i) { /* v = z - h - H (prior - theta) */
            double v = e->z[i] - e->h[i];
            for (k = 0; k < nt; ++k) v -= e->H[i + k * nz] * (prior[k] - theta[k]);
            e->v[i] = v;
        }
        for (i = 0; i < nt; ++i) {
            double v = prior[i], d;
            for (k = 0; k < nz; ++k) v += e->K[i + k * nt] * e->v[k];
            d = fabs(v - theta[i]) * scale[i];
            if (!(d <= step)) step = d;
            theta[i] = v;
        }
        if (step <= e->s.step_tol) {
            converged = 1;
            break;
        }
    }
    if (!linearised || !finite_n(theta, nt)) { /* no equilibrium: the prediction stands */
        memcpy(e->P, e->Pp, sizeof(double) * (size_t)(nt * nt));
        memcpy(e->theta, prior, sizeof(double) * (size_t)nt);
        e->st.lu_method = -1;
        e->lin_valid = 0;
        info->status = PCC_RE_FAILED;
        return PCC_RE_FAILED;
    }
    /* the posterior: theta, its shape to first order from the last linearisation, P Joseph-form */
    for (i = 0; i < nt; ++i) delta[i] = theta[i] - e->theta_lin[i];
    for (i = 0; i < NX; ++i) {
        double v = e->x_lin[i];
        for (k = 0; k < nt; ++k) v += e->dx[i + k * NX] * delta[k];
        e->x[i] = v;
    }
    for (i = 0; i < M; ++i) {
        double v = e->T_lin[i];
        for (k = 0; k < nt; ++k) v += e->dT[i + k * M] * delta[k];
        e->T[i] = v > 0.0 ? v : 0.0;
    }
    for (i = 0; i < 3; ++i) { /* the rod's tip to first order, then moved by the length errors */
        double v = e->tip_lin[i];
        for (k = 0; k < e->nq; ++k) v += e->dtip[i + k * 3] * delta[k];
        for (k = e->nq; k < nt; ++k) v += e->dtip[i + k * 3] * theta[k];
        e->tip[i] = v;
    }
    memcpy(e->theta, theta, sizeof(double) * (size_t)nt);
    memcpy(e->encoders, e->lagged, sizeof e->encoders); /* the linearisation's */
    { /* P = (I - K H) Pp (I - K H)^T + K R K^T */
        double *A = e->S; /* I - K H (nt x nt), scratch */
        double *B = e->tmp;
        for (j = 0; j < nt; ++j)
            for (i = 0; i < nt; ++i) {
                double v = i == j ? 1.0 : 0.0;
                for (k = 0; k < nz; ++k) v -= e->K[i + k * nt] * e->H[k + j * nz];
                A[i + j * nt] = v;
            }
        for (j = 0; j < nt; ++j) /* B = A Pp */
            for (i = 0; i < nt; ++i) {
                double v = 0.0;
                for (k = 0; k < nt; ++k) v += A[i + k * nt] * e->Pp[k + j * nt];
                B[i + j * nt] = v;
            }
        for (j = 0; j < nt; ++j)
            for (i = 0; i < nt; ++i) {
                double v = 0.0;
                for (k = 0; k < nt; ++k) v += B[i + k * nt] * A[j + k * nt];
                for (k = 0; k < nz; ++k) v += e->K[i + k * nt] * e->R[k] * e->K[j + k * nt];
                e->P[i + j * nt] = v;
            }
        for (j = 0; j < nt; ++j) /* symmetric to the last bit */
            for (i = j + 1; i < nt; ++i) e->P[i + j * nt] = e->P[j + i * nt] = 0.5 * (e->P[i + j * nt] + e->P[j + i * nt]);
    }
    { /* the tip's covariance (with each section's length error) and the tensions' */
        double G[3 * NT];
        int a, b;
        for (a = 0; a < 3; ++a)
            for (j = 0; j < nt; ++j) {
                double v = 0.0;
                for (k = 0; k < nt; ++k) v += e->dtip[a + k * 3] * e->P[k + j * nt];
                G[a + j * 3] = v;
            }
        for (a = 0; a < 3; ++a)
            for (b = 0; b < 3; ++b) {
                double v = 0.0;
                for (k = 0; k < nt; ++k) v += G[a + k * 3] * e->dtip[b + k * 3];
                for (k = 0; k < (e->nl ? 0 : NS); ++k) /* unless estimated (then in P) */
                    v += e->s.length_error * e->s.length_error * e->axes[a + 3 * k] * e->axes[b + 3 * k];
                e->tip_cov[a + 3 * b] = v;
            }
        for (a = 0; a < M; ++a)
            for (b = 0; b < M; ++b) {
                double v = 0.0;
                for (k = 0; k < nt; ++k) {
                    double pk = 0.0;
                    for (j = 0; j < nt; ++j) pk += e->P[k + j * nt] * e->dT[b + j * M];
                    v += e->dT[a + k * M] * pk;
                }
                e->tension_cov[a + b * M] = v;
            }
    }
    info->status = converged ? PCC_RE_SOLVED : PCC_RE_NOT_CONVERGED;
    return info->status;
}

#else /* a model without gravity: its accelerometers give no attitude, and no readings are generated */

int pcc_rod_est_init(pcc_rod_est *e, const pcc_rod_est_settings *s) {
    (void)e;
    (void)s;
    return PCC_RE_INVALID_ARGUMENT;
}
int pcc_rod_est_home(pcc_rod_est *e, const double *encoders) {
    (void)e;
    (void)encoders;
    return PCC_RE_INVALID_ARGUMENT;
}
int pcc_rod_est_step(pcc_rod_est *e, const double *accel, const double *encoders, const double *tensions,
                     const double *tip, double dt, pcc_rod_est_info *info) {
    (void)e;
    (void)accel;
    (void)encoders;
    (void)tensions;
    (void)tip;
    (void)dt;
    if (info) info->status = PCC_RE_INVALID_ARGUMENT;
    return PCC_RE_INVALID_ARGUMENT;
}

#endif
