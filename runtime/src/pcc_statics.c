/* Rod statics in C: Newton's method with backtracking on the generated balance and its exact
 * Jacobian (pcc_statics_functions.c, from pcckit.symbolic.mechanics). See pcc_statics.h. */
#include "pcc_statics.h"

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "pcc_statics_functions.h"

#define MIN_STEP 1e-6        /* backtracking stops halving here (as pcckit.runtime.statics._newton) */
#define CHORD_CONTRACTION 0.5 /* a reused factorisation must at least halve the residual norm */
#define INPUT_LIMIT PCC_ST_INPUT_LIMIT
#define CONTINUATION_STEPS 4  /* last resort: the loads in quarters from straight, each solve warm */

typedef int (*casadi_fn)(const double **arg, double **res, int *iw, double *w, int mem);

static const casadi_fn STATICS[2] = {pccst_disks_statics, pccst_cosserat_statics};
static const casadi_fn BALANCE[2] = {pccst_disks_balance, pccst_cosserat_balance};
static const casadi_fn FRAMES[2] = {pccst_disks_frames, pccst_cosserat_frames};

void pcc_statics_default_settings(pcc_statics_settings *s) {
    s->max_iter = 50;
    s->reuse_jacobian = 0;
    s->tol = 1e-9;
}

void pcc_statics_init_work(pcc_statics_work *work) { work->lu_method = -1; }

int pcc_statics_n_unknowns(int method) {
    return method == PCC_ST_DISKS ? PCC_ST_NX_DISKS : method == PCC_ST_COSSERAT ? PCC_ST_NX_COSSERAT : 0;
}

void pcc_statics_straight(int method, double *x) {
    int i, n = pcc_statics_n_unknowns(method);
    for (i = 0; i < n; ++i) x[i] = (i % 6 == 2) ? 1.0 : 0.0;
}

const char *pcc_statics_model_hash(void) { return PCC_ST_MODEL_SHA256; }
double pcc_statics_input_limit(void) { return PCC_ST_INPUT_LIMIT; }
size_t pcc_statics_work_size(void) { return sizeof(pcc_statics_work); }
size_t pcc_statics_struct_size(int which) {
    return which == 0 ? sizeof(pcc_statics_settings) : which == 1 ? sizeof(pcc_statics_info) : 0;
}

static int finite_all(const double *v, int n, double limit) {
    int i;
    for (i = 0; i < n; ++i)
        if (!(fabs(v[i]) <= limit)) return 0; /* false for NaN too */
    return 1;
}

static double max_abs(const double *v, int n) {
    double m = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        double a = fabs(v[i]);
        if (!(a <= m)) m = a; /* a NaN wins */
    }
    return m;
}

static double norm2(const double *v, int n) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) s += v[i] * v[i];
    return sqrt(s);
}

static int eval(casadi_fn f, const double *x, const double *tau, const double *ft, const double *lt,
                double **outs, int n_outs, pcc_statics_work *w) {
    int i;
    w->arg[0] = x;
    w->arg[1] = tau;
    w->arg[2] = ft;
    w->arg[3] = lt;
    for (i = 0; i < n_outs; ++i) w->res[i] = outs[i];
    return f(w->arg, w->res, w->iw, w->w, 0);
}

/* one system to solve: the balance for given tensions, or with the tensions as unknowns too */
typedef struct {
    int method, stretch, nx, n;
    const double *tau;            /* the tensions (without stretch) */
    const double *free_lengths;   /* with stretch */
    double stiffness;
    const double *ft, *lt;
} problem;

/* F(z) into out (n values) */
static int residual(const problem *P, const double *z, double *out, pcc_statics_work *w) {
    double *outs[2];
    int j;
    outs[0] = out;
    outs[1] = w->lengths;
    if (eval(BALANCE[P->method], z, P->stretch ? z + P->nx : P->tau, P->ft, P->lt, outs, 2, w))
        return PCC_ST_EVAL_FAILED;
    if (P->stretch)
        for (j = 0; j < PCC_ST_N_TENDONS; ++j) {
            double stretch = w->lengths[j] - P->free_lengths[j];
            out[P->nx + j] = z[P->nx + j] - P->stiffness * (stretch > 0.0 ? stretch : 0.0);
        }
    return PCC_ST_OK;
}

/* dF/dz at z into w->J (n x n, column-major), then its LU factors in place */
static int factorise(const problem *P, const double *z, pcc_statics_work *w) {
    int n = P->n, nx = P->nx, T = PCC_ST_N_TENDONS, i, j, k;
    double *outs[6];
    outs[0] = w->r_trial; /* scratch */
    outs[1] = P->stretch ? w->Jx : w->J;
    outs[2] = w->J_tau;
    outs[3] = w->lengths;
    outs[4] = w->dl_dx;
    outs[5] = w->dl_dtau;
    w->lu_method = -1;
    if (eval(STATICS[P->method], z, P->stretch ? z + nx : P->tau, P->ft, P->lt, outs, 6, w)) return PCC_ST_EVAL_FAILED;
    if (P->stretch) { /* [[dr/dx, dr/dT], [-k a dl/dx, I - k a dl/dT]], a: the taut tendons */
        for (j = 0; j < nx; ++j)
            for (i = 0; i < nx; ++i) w->J[i + j * n] = w->Jx[i + j * nx];
        for (k = 0; k < T; ++k)
            for (i = 0; i < nx; ++i) w->J[i + (nx + k) * n] = w->J_tau[i + k * nx];
        for (k = 0; k < T; ++k) {
            double a = w->lengths[k] - P->free_lengths[k] > 0.0 ? P->stiffness : 0.0;
            for (j = 0; j < nx; ++j) w->J[nx + k + j * n] = -a * w->dl_dx[k + j * T];
            for (j = 0; j < T; ++j) w->J[nx + k + (nx + j) * n] = (k == j ? 1.0 : 0.0) - a * w->dl_dtau[k + j * T];
        }
    }
    for (k = 0; k < n; ++k) { /* LU with partial pivoting, column-major */
        int p = k;
        double big = fabs(w->J[k + k * n]);
        for (i = k + 1; i < n; ++i)
            if (fabs(w->J[i + k * n]) > big) {
                big = fabs(w->J[i + k * n]);
                p = i;
            }
        if (!(big > 0.0)) return PCC_ST_SINGULAR; /* singular or NaN */
        w->piv[k] = p;
        if (p != k)
            for (j = 0; j < n; ++j) {
                double t = w->J[k + j * n];
                w->J[k + j * n] = w->J[p + j * n];
                w->J[p + j * n] = t;
            }
        for (i = k + 1; i < n; ++i) w->J[i + k * n] /= w->J[k + k * n];
        for (j = k + 1; j < n; ++j) {
            double a = w->J[k + j * n];
            if (a != 0.0)
                for (i = k + 1; i < n; ++i) w->J[i + j * n] -= w->J[i + k * n] * a;
        }
    }
    w->lu_method = P->method + 2 * P->stretch;
    return PCC_ST_OK;
}

/* dx = -J^-1 r from the factors */
static void lu_step(int n, pcc_statics_work *w) {
    int i, k;
    for (i = 0; i < n; ++i) w->dx[i] = -w->r[i];
    for (k = 0; k < n; ++k) { /* every row swap first: the factors' rows are in their final order */
        int p = w->piv[k];
        if (p != k) {
            double t = w->dx[k];
            w->dx[k] = w->dx[p];
            w->dx[p] = t;
        }
    }
    for (k = 0; k < n; ++k)
        for (i = k + 1; i < n; ++i) w->dx[i] -= w->J[i + k * n] * w->dx[k];
    for (k = n - 1; k >= 0; --k) {
        w->dx[k] /= w->J[k + k * n];
        for (i = 0; i < k; ++i) w->dx[i] -= w->J[i + k * n] * w->dx[k];
    }
}

/* Newton from z (backtracking on |F|); the largest |F| at the final z into *norm_out */
static double dot(const double *a, const double *b, int n) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

/* One Newton run: PCC_ST_EVAL_FAILED when a generated function failed, else PCC_ST_OK with the
 * run's end in *run_out: PCC_ST_OK (converged), PCC_ST_NOT_CONVERGED (step budget),
 * PCC_ST_STEP_FAILED (no descent step, or a residual that is not finite), PCC_ST_SINGULAR. */
static int newton(const problem *P, double *z, const pcc_statics_settings *s, pcc_statics_work *w,
                  pcc_statics_info *info, double *norm_out, int *run_out) {
    int n = P->n, it = 0, i, j, fresh = 0, key = P->method + 2 * P->stretch, nb = 0, have_dx = 0, rc, run = -1;
    double norm, norm_r;
    if (!s->reuse_jacobian || w->lu_method != key) w->lu_method = -1;
    if (residual(P, z, w->r, w)) return PCC_ST_EVAL_FAILED;
    norm = max_abs(w->r, n);
    while (norm > s->tol && it < s->max_iter && norm == norm) {
        double step = 1.0, n_trial;
        int accepted = 0;
        if (w->lu_method != key) {
            rc = factorise(P, z, w);
            if (rc) {
                run = rc == PCC_ST_SINGULAR ? PCC_ST_SINGULAR : PCC_ST_EVAL_FAILED;
                break;
            }
            info->jacobians++;
            fresh = 1;
            nb = have_dx = 0;
        }
        if (!have_dx) lu_step(n, w); /* Newton or chord; else the Broyden step computed last time */
        have_dx = 0;
        norm_r = norm2(w->r, n);
        for (;;) { /* backtracking on the residual's norm */
            for (i = 0; i < n; ++i) w->trial[i] = z[i] + step * w->dx[i];
            if (residual(P, w->trial, w->r_trial, w)) return PCC_ST_EVAL_FAILED;
            n_trial = norm2(w->r_trial, n);
            if (n_trial < norm_r) {
                accepted = 1;
                break;
            }
            step /= 2;
            if (!(step > MIN_STEP)) break;
        }
        if (!fresh && (!accepted || n_trial > CHORD_CONTRACTION * norm_r)) {
            w->lu_method = -1; /* a stale factorisation that does not contract: refactor here */
            continue;
        }
        if (!accepted) { /* no step lowered |F|: the run fails here, at the iterate before it */
            run = PCC_ST_STEP_FAILED;
            break;
        }
        memcpy(z, w->trial, sizeof(double) * (size_t)n);
        memcpy(w->r, w->r_trial, sizeof(double) * (size_t)n);
        norm = max_abs(w->r, n);
        ++it;
        fresh = 0;
        if (!s->reuse_jacobian) {
            w->lu_method = -1;
            continue;
        }
        if (step == 1.0 && nb < PCC_ST_BROYDEN_MAX && norm > s->tol) {
            /* Broyden's good update (Kelley): s_{n+1} = z / (1 - s_n'z / |s_n|^2) with
             * z = -B_0^-1 F(x_{n+1}) + sum_j s_{j+1} s_j'z / |s_j|^2 */
            double c;
            memcpy(w->broyden[nb], w->dx, sizeof(double) * (size_t)n);
            w->broyden_norm2[nb] = dot(w->dx, w->dx, n);
            ++nb;
            lu_step(n, w);
            for (j = 0; j + 1 < nb; ++j) {
                c = dot(w->broyden[j], w->dx, n) / w->broyden_norm2[j];
                for (i = 0; i < n; ++i) w->dx[i] += c * w->broyden[j + 1][i];
            }
            c = 1.0 - dot(w->broyden[nb - 1], w->dx, n) / w->broyden_norm2[nb - 1];
            if (fabs(c) > 1e-12) {
                for (i = 0; i < n; ++i) w->dx[i] /= c;
                have_dx = 1;
            } else {
                nb = 0;
            }
        } else {
            nb = 0;
        }
    }
    info->iterations += it;
    *norm_out = norm;
    if (run == PCC_ST_EVAL_FAILED) return PCC_ST_EVAL_FAILED;
    if (run < 0) run = norm <= s->tol ? PCC_ST_OK : (norm == norm ? PCC_ST_NOT_CONVERGED : PCC_ST_STEP_FAILED);
    if (!(norm == norm)) *norm_out = INFINITY; /* a residual that is not finite compares as the worst */
    *run_out = run;
    return PCC_ST_OK;
}

static int check_settings(const pcc_statics_settings *settings, pcc_statics_settings *s) {
    *s = *settings;
    if (s->max_iter < 0 || !(s->tol > 0.0) || !(s->tol < 1.0)) return PCC_ST_INVALID_ARGUMENT;
    if (s->max_iter > PCC_ST_MAX_ITER_LIMIT) s->max_iter = PCC_ST_MAX_ITER_LIMIT;
    return PCC_ST_OK;
}

/* Newton from z, then (when that fails and z was not straight) from straight, then a load
 * continuation from straight; the best kept, with the status of the run that gave it */
static int solve(const problem *P, double *z, const double *straight_tau, const pcc_statics_settings *s,
                 pcc_statics_work *work, pcc_statics_info *info) {
    int i, straight = 1, rc, run = PCC_ST_NOT_CONVERGED, run2 = PCC_ST_NOT_CONVERGED;
    double norm = INFINITY, norm2_ = INFINITY;
    for (i = 0; i < P->nx; ++i)
        if (z[i] != ((i % 6 == 2) ? 1.0 : 0.0)) straight = 0;
    rc = newton(P, z, s, work, info, &norm, &run);
    if (rc == PCC_ST_OK && run != PCC_ST_OK && !straight) { /* a warm start far from the answer */
        memcpy(work->best, z, sizeof(double) * (size_t)P->n);
        pcc_statics_straight(P->method, z);
        if (P->stretch) memcpy(z + P->nx, straight_tau, sizeof(double) * PCC_ST_N_TENDONS);
        rc = newton(P, z, s, work, info, &norm2_, &run2);
        if (rc == PCC_ST_OK && run2 != PCC_ST_OK && !(norm2_ < norm)) {
            memcpy(z, work->best, sizeof(double) * (size_t)P->n);
        } else {
            norm = norm2_;
            run = run2;
        }
    }
    if (rc == PCC_ST_OK && run != PCC_ST_OK && !P->stretch) { /* load continuation from straight */
        problem Q = *P;
        double tau[PCC_ST_N_TENDONS], ft[3], lt[3], nk = INFINITY;
        int k, j, runk = PCC_ST_OK;
        memcpy(work->best, z, sizeof(double) * (size_t)P->n);
        pcc_statics_straight(P->method, z);
        Q.tau = tau;
        Q.ft = ft;
        Q.lt = lt;
        for (k = 1; k <= CONTINUATION_STEPS && rc == PCC_ST_OK; ++k) {
            double f = (double)k / CONTINUATION_STEPS;
            for (j = 0; j < PCC_ST_N_TENDONS; ++j) tau[j] = f * P->tau[j];
            for (j = 0; j < 3; ++j) {
                ft[j] = f * P->ft[j];
                lt[j] = f * P->lt[j];
            }
            rc = newton(&Q, z, s, work, info, &nk, &runk);
        }
        if (rc == PCC_ST_OK && (runk == PCC_ST_OK || nk < norm)) {
            norm = nk;
            run = runk;
        } else {
            memcpy(z, work->best, sizeof(double) * (size_t)P->n);
        }
    }
    if (rc != PCC_ST_OK) {
        info->status = rc;
        return rc;
    }
    info->residual = norm;
    info->status = run;
    return info->status;
}

static int begin(pcc_statics_info *info) {
    if (!info) return PCC_ST_INVALID_ARGUMENT;
    info->status = PCC_ST_INVALID_ARGUMENT;
    info->iterations = info->jacobians = 0;
    info->residual = INFINITY;
    return PCC_ST_OK;
}

int pcc_statics_solve(int method, const double *tensions, const double *tip_force, const double *tip_moment,
                      double *x, const pcc_statics_settings *settings, pcc_statics_work *work,
                      pcc_statics_info *info) {
    pcc_statics_settings s;
    problem P;
    int n = pcc_statics_n_unknowns(method), i;
    if (begin(info)) return PCC_ST_INVALID_ARGUMENT;
    if (!n || !tensions || !tip_force || !tip_moment || !x || !settings || !work) return PCC_ST_INVALID_ARGUMENT;
    if (check_settings(settings, &s)) return PCC_ST_INVALID_ARGUMENT;
    info->status = PCC_ST_INVALID_INPUT;
    if (!finite_all(tensions, PCC_ST_N_TENDONS, INPUT_LIMIT) || !finite_all(tip_force, 3, INPUT_LIMIT) ||
        !finite_all(tip_moment, 3, INPUT_LIMIT) || !finite_all(x, n, INPUT_LIMIT))
        return PCC_ST_INVALID_INPUT;
    for (i = 0; i < PCC_ST_N_TENDONS; ++i)
        if (tensions[i] < 0.0) return PCC_ST_INVALID_INPUT;
    P.method = method;
    P.stretch = 0;
    P.nx = P.n = n;
    P.tau = tensions;
    P.free_lengths = NULL;
    P.stiffness = 0.0;
    P.ft = tip_force;
    P.lt = tip_moment;
    return solve(&P, x, NULL, &s, work, info);
}

int pcc_statics_solve_stretch(int method, const double *free_lengths, double stiffness, const double *tip_force,
                              const double *tip_moment, double *x, double *tensions,
                              const pcc_statics_settings *settings, pcc_statics_work *work, pcc_statics_info *info) {
    pcc_statics_settings s;
    problem P;
    static const double slack_tau[PCC_ST_N_TENDONS] = {0.0};
    int nx = pcc_statics_n_unknowns(method), T = PCC_ST_N_TENDONS, rc;
    if (begin(info)) return PCC_ST_INVALID_ARGUMENT;
    if (!nx || !free_lengths || !tip_force || !tip_moment || !x || !tensions || !settings || !work)
        return PCC_ST_INVALID_ARGUMENT;
    if (check_settings(settings, &s)) return PCC_ST_INVALID_ARGUMENT;
    info->status = PCC_ST_INVALID_INPUT;
    if (!finite_all(free_lengths, T, INPUT_LIMIT) || !(stiffness > 0.0 && stiffness <= INPUT_LIMIT) ||
        !finite_all(tip_force, 3, INPUT_LIMIT) || !finite_all(tip_moment, 3, INPUT_LIMIT) ||
        !finite_all(x, nx, INPUT_LIMIT) || !finite_all(tensions, T, INPUT_LIMIT))
        return PCC_ST_INVALID_INPUT;
    P.method = method;
    P.stretch = 1;
    P.nx = nx;
    P.n = nx + T;
    P.tau = NULL;
    P.free_lengths = free_lengths;
    P.stiffness = stiffness;
    P.ft = tip_force;
    P.lt = tip_moment;
    memcpy(work->z, x, sizeof(double) * (size_t)nx);
    memcpy(work->z + nx, tensions, sizeof(double) * (size_t)T);
    rc = solve(&P, work->z, slack_tau, &s, work, info);
    if (rc >= 0) {
        memcpy(x, work->z, sizeof(double) * (size_t)nx);
        memcpy(tensions, work->z + nx, sizeof(double) * (size_t)T);
    }
    return rc;
}

int pcc_statics_frames(int method, const double *x, const double *tensions, double *positions, double *rotations,
                       pcc_statics_work *work) {
    double *outs[2];
    static const double zero3[3] = {0.0, 0.0, 0.0};
    if (!pcc_statics_n_unknowns(method) || !x || !tensions || !positions || !rotations || !work)
        return PCC_ST_INVALID_ARGUMENT;
    outs[0] = positions;
    outs[1] = rotations;
    return eval(FRAMES[method], x, tensions, zero3, zero3, outs, 2, work) ? PCC_ST_EVAL_FAILED : PCC_ST_OK;
}

int pcc_statics_residual(int method, const double *x, const double *tensions, const double *tip_force,
                         const double *tip_moment, double *r, double *J, pcc_statics_work *work) {
    int n = pcc_statics_n_unknowns(method);
    double *outs[6];
    if (!n || !x || !tensions || !tip_force || !tip_moment || !r || !work) return PCC_ST_INVALID_ARGUMENT;
    if (!finite_all(tensions, PCC_ST_N_TENDONS, DBL_MAX) || !finite_all(tip_force, 3, DBL_MAX) ||
        !finite_all(tip_moment, 3, DBL_MAX) || !finite_all(x, n, DBL_MAX))
        return PCC_ST_INVALID_INPUT; /* finite only: a probe may sit just past the solvers' input limit */
    outs[0] = r;
    if (!J) {
        outs[1] = work->lengths;
        return eval(BALANCE[method], x, tensions, tip_force, tip_moment, outs, 2, work) ? PCC_ST_EVAL_FAILED : PCC_ST_OK;
    }
    outs[1] = J;
    outs[2] = work->J_tau;
    outs[3] = work->lengths;
    outs[4] = work->dl_dx;
    outs[5] = work->dl_dtau;
    return eval(STATICS[method], x, tensions, tip_force, tip_moment, outs, 6, work) ? PCC_ST_EVAL_FAILED : PCC_ST_OK;
}

int pcc_statics_lengths(int method, const double *x, const double *tensions, double *lengths, double *dl_dx,
                        pcc_statics_work *work) {
    static const double zero3[3] = {0.0, 0.0, 0.0};
    int n = pcc_statics_n_unknowns(method);
    double *outs[6];
    if (!n || !x || !tensions || !lengths || !work) return PCC_ST_INVALID_ARGUMENT;
    outs[0] = work->r_trial;
    outs[1] = work->Jx;
    outs[2] = work->J_tau;
    outs[3] = lengths;
    outs[4] = dl_dx ? dl_dx : work->dl_dx;
    outs[5] = work->dl_dtau;
    return eval(STATICS[method], x, tensions, zero3, zero3, outs, 6, work) ? PCC_ST_EVAL_FAILED : PCC_ST_OK;
}

static void stretch_problem(problem *P, int method, const double *free_lengths, double stiffness,
                            const double *tip_force, const double *tip_moment) {
    P->method = method;
    P->stretch = 1;
    P->nx = pcc_statics_n_unknowns(method);
    P->n = P->nx + PCC_ST_N_TENDONS;
    P->tau = NULL;
    P->free_lengths = free_lengths;
    P->stiffness = stiffness;
    P->ft = tip_force;
    P->lt = tip_moment;
}

int pcc_statics_factorise_stretch(int method, const double *free_lengths, double stiffness, const double *tip_force,
                                  const double *tip_moment, const double *x, const double *tensions,
                                  pcc_statics_work *work) {
    problem P;
    int nx = pcc_statics_n_unknowns(method), T = PCC_ST_N_TENDONS;
    if (!nx || !free_lengths || !tip_force || !tip_moment || !x || !tensions || !work) return PCC_ST_INVALID_ARGUMENT;
    if (!finite_all(free_lengths, T, INPUT_LIMIT) || !(stiffness > 0.0 && stiffness <= INPUT_LIMIT) ||
        !finite_all(tip_force, 3, INPUT_LIMIT) || !finite_all(tip_moment, 3, INPUT_LIMIT) ||
        !finite_all(x, nx, INPUT_LIMIT) || !finite_all(tensions, T, INPUT_LIMIT))
        return PCC_ST_INVALID_INPUT;
    stretch_problem(&P, method, free_lengths, stiffness, tip_force, tip_moment);
    memcpy(work->z, x, sizeof(double) * (size_t)nx);
    memcpy(work->z + nx, tensions, sizeof(double) * (size_t)T);
    return factorise(&P, work->z, work);
}

int pcc_statics_kept_solve(int method, int stretch, double *B, int ncols, pcc_statics_work *work) {
    int nx = pcc_statics_n_unknowns(method), n, j, i;
    if (!nx || !B || ncols < 0 || !work) return PCC_ST_INVALID_ARGUMENT;
    if (work->lu_method != method + 2 * (stretch ? 1 : 0)) return PCC_ST_INVALID_ARGUMENT;
    n = nx + (stretch ? PCC_ST_N_TENDONS : 0);
    for (j = 0; j < ncols; ++j) { /* lu_step solves J dx = -r: r = -B_j gives dx = J^-1 B_j */
        for (i = 0; i < n; ++i) work->r[i] = -B[i + j * n];
        lu_step(n, work);
        memcpy(B + j * n, work->dx, sizeof(double) * (size_t)n);
    }
    return PCC_ST_OK;
}
