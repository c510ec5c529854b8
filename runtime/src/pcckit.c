/* pcckit C runtime: model-independent FK/IK solvers around one generated model (see pcckit.h).
 * The algorithms mirror pcckit.runtime (Python) step for step. */
#include "pcckit.h"

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "pcc_control.h"

#include "pcc_linalg.h"

#ifdef PCC_FLOAT
#include "pcc_functions_float.h"
#define GRAD_TOL PCC_R(1e-12)
#define DEFAULT_PTOL PCC_R(1e-6)
#define DEFAULT_OTOL PCC_R(1e-5)
#define DEFAULT_FKTOL PCC_R(1e-5) /* float round-off in the 3N tilt components reaches ~1e-6 */
#define EPSILON FLT_EPSILON
#else
#include "pcc_functions_double.h"
#define GRAD_TOL PCC_R(1e-15)
#define DEFAULT_PTOL PCC_R(1e-9)
#define DEFAULT_OTOL PCC_R(1e-9)
#define DEFAULT_FKTOL PCC_R(1e-12)
#define EPSILON DBL_EPSILON
#endif
#define STATIONARY_TOL PCC_LM_STATIONARY_TOL

/* PCC_WITH_PAPER=0 leaves out the paper's Algorithms 1 and 2 (and their generated functions,
 * with -ffunction-sections and --gc-sections): PCC_ALG_PAPER then returns PCC_ERR_ARGUMENT. */
#ifndef PCC_WITH_PAPER
#define PCC_WITH_PAPER 1
#endif
#if PCC_WITH_PAPER
#define PAPER_FN(f) f
#else
#define PAPER_FN(f) NULL
#endif
/* PCC_WITH_CONTROL=0 leaves out the functions only the controllers (pcc_control.c) use. */
#ifndef PCC_WITH_CONTROL
#define PCC_WITH_CONTROL 1
#endif
#if PCC_WITH_CONTROL
#define CONTROL_FN(f) f
#else
#define CONTROL_FN(f) NULL
#endif
/* PCC_WITH_LANES=1 (the CMake and Python builds set it, and compile pcc_lanes_<precision>.c) lets
 * pcc_ik_solve_batch evaluate several 6-DOF targets at once; PCC_LANES_AVX2=1 when the build also
 * compiled that file with -mavx2 and the suffix _avx2. Without it the batch solves row by row. */
#ifndef PCC_WITH_LANES
#define PCC_WITH_LANES 0
#endif
#ifndef PCC_LANES_AVX2
#define PCC_LANES_AVX2 0
#endif
#if PCC_WITH_LANES
#ifdef PCC_FLOAT
#include "pcc_lanes_float.h"
#else
#include "pcc_lanes_double.h"
#endif
#endif
/* PCC_WITH_OSQP=0 also leaves out the QP data in OSQP's sparse form (only pcc_osqp_step uses it). */
#ifndef PCC_WITH_OSQP
#define PCC_WITH_OSQP PCC_WITH_CONTROL
#endif
#if PCC_WITH_CONTROL && PCC_WITH_OSQP
#define OSQP_FN(f) f
#else
#define OSQP_FN(f) NULL
#endif

/* the Levenberg-Marquardt constants, pcckit.symbolic.lm_constants through pcc_model.h (the Python
 * solvers use the same) */
#define LAMBDA_INIT PCC_LM_IK_MU_INIT /* IK: mu of lambda = mu |r| */
#define FK_LAMBDA PCC_LM_FK_LAMBDA    /* FK: lambda */
#define LAMBDA_MIN PCC_LM_LAMBDA_MIN
#define LAMBDA_MAX PCC_LM_LAMBDA_MAX
#define REGULARISATION PCC_LM_REGULARISATION
/* An IK attempt with |r|^2 / 2 still above ABANDON_COST after ABANDON_ITER trial steps is given
 * up for the next start. */
#define ABANDON_ITER PCC_LM_ABANDON_ITER
#define ABANDON_COST PCC_LM_ABANDON_COST
/* ... and so is one with PINNED_SECTIONS (all, with fewer sections) on their bending bounds and a
 * cost above PINNED_COST after PINNED_ITER steps: run into the bounds far from the target. */
#define PINNED_ITER PCC_LM_PINNED_ITER
#define PINNED_COST PCC_LM_PINNED_COST
#define PINNED_SECTIONS (PCC_LM_PINNED_SECTIONS < NS ? PCC_LM_PINNED_SECTIONS : NS)
/* A 6-DOF IK attempt at its step limit with |r|^2 / 2 below CLOSE_COST takes up to EXTEND_ITER x
 * max_iter more steps with geodesic acceleration (job_accelerate); one attempt per solve. */
#define CLOSE_COST PCC_LM_CLOSE_COST
#define EXTEND_ITER PCC_LM_EXTEND_ITER
#define GEODESIC_RATIO PCC_LM_GEODESIC_RATIO
/* The weight that holds a 6-DOF step on an active bending bound (hold_bounds). */
#define HOLD_WEIGHT PCC_LM_HOLD_WEIGHT
/* A 6-DOF restart's damping factor starts at RESTART_DAMPING x lambda_init. */
#define RESTART_DAMPING PCC_LM_RESTART_DAMPING
#define PAPER_MU PCC_PAPER_MU
#define PAPER_EPS PCC_PAPER_EPS
#define NU PCC_NU
#define NS PCC_N_SECTIONS

typedef int (*casadi_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static const pcc_model MODEL = {
    PCC_N_SECTIONS, PCC_NU, PCC_N_TENDONS, PCC_N_STARTS, PCC_TOTAL_LENGTH,
    PCC_SECTION_LENGTHS, PCC_MAX_BENDING, PCC_STARTS, PCC_START_LEAD, PCC_START_REST};

const pcc_model *pcc_default_model(void) { return &MODEL; }
unsigned long pcc_work_size(void) { return (unsigned long)sizeof(pcc_work); }
const char *pcc_model_name(void) { return PCC_MODEL_NAME; }
const char *pcc_model_hash(void) { return PCC_MODEL_SHA256; }
pcc_real pcc_input_limit(void) { return PCC_INPUT_LIMIT; }
int pcc_real_size(void) { return (int)sizeof(pcc_real); }

long pcc_struct_size(int index) {
    switch (index) {
    case 0: return (long)sizeof(pcc_settings);
    case 1: return (long)sizeof(pcc_info);
    case 2: return (long)sizeof(pcc_work);
    case 3: return (long)sizeof(pcc_pid_gains);
    case 4: return (long)sizeof(pcc_pid_state);
#ifdef PCC_QP_N
    case 5: return (long)sizeof(pcc_qp_settings);
    case 6: return (long)sizeof(pcc_qp_state);
#else
    case 5: case 6: return 0;
#endif
    default: return -1;
    }
}

void pcc_default_settings(pcc_settings *s) {
    if (!s) return;
    s->algorithm = PCC_ALG_DEFAULT;
    s->max_iter = 20;
    s->max_restarts = 12;
    s->paper_max_iter = 5000;
    s->fk_max_iter = 50;
    s->max_total_iter = 0;
    s->position_tol = DEFAULT_PTOL;
    s->orientation_tol = DEFAULT_OTOL;
    s->fk_tol = DEFAULT_FKTOL;
    s->lambda_init = LAMBDA_INIT;
}

/* ---- generated functions ------------------------------------------------------------------ */

static const struct {
    const char *name;
    casadi_fn fn;
    int n_in, n_out;
} FUNCS[] = {
    {"fk_residual", pccgen_fk_residual, 2, 2},
    {"fk_section_paper", PAPER_FN(pccgen_fk_section_paper), 3, 2},
    {"ik_pose_residual", pccgen_ik_pose_residual, 3, 2},
    {"ik_position_residual", pccgen_ik_position_residual, 2, 2},
    {"ik_paper", PAPER_FN(pccgen_ik_paper), 3, 2},
    {"tip_pose", pccgen_tip_pose, 1, 2},
    {"imu_gravity", pccgen_imu_gravity, 1, 1},
    {"tendon_lengths", pccgen_tendon_lengths, 1, 2},
    {"section_rotation", pccgen_section_rotation, 1, 1},
    {"ik_pose_normal", pccgen_ik_pose_normal, 3, 3},
    {"imu_attitude", CONTROL_FN(pccgen_imu_attitude), 1, 2},
    {"qp_data", OSQP_FN(pccgen_qp_data), 8, 5},
    {"qp_dense", CONTROL_FN(pccgen_qp_dense), 8, 4},
    {"ik_pose_accel", pccgen_ik_pose_accel, 2, 1},
};
enum {
    F_FK = PCC_FN_FK_RESIDUAL, F_FK_PAPER = PCC_FN_FK_SECTION_PAPER, F_IK_POSE = PCC_FN_IK_POSE_RESIDUAL,
    F_IK_POS = PCC_FN_IK_POSITION_RESIDUAL, F_IK_PAPER = PCC_FN_IK_PAPER, F_TIP = PCC_FN_TIP_POSE,
    F_IMU = PCC_FN_IMU_GRAVITY, F_TENDON = PCC_FN_TENDON_LENGTHS, F_ROT = PCC_FN_SECTION_ROTATION,
    F_IK_NORMAL = PCC_FN_IK_POSE_NORMAL, F_IK_ACCEL = PCC_FN_IK_POSE_ACCEL, F_COUNT = PCC_FN_COUNT
};
/* the table above lists every generated function, in the order of enum pcc_function */
typedef char funcs_table_matches_enum[sizeof FUNCS / sizeof FUNCS[0] == PCC_FN_COUNT ? 1 : -1];

int pcc_n_functions(void) { return F_COUNT; }
const char *pcc_function_name(int i) { return (i >= 0 && i < F_COUNT) ? FUNCS[i].name : NULL; }

static int call3(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2,
                 pcc_real *r0, pcc_real *r1, pcc_real *r2) {
    if (!FUNCS[f].fn) return PCC_ERR_ARGUMENT;
    w->arg[0] = a0;
    if (PCC_SZ_ARG > 1) w->arg[1 % PCC_SZ_ARG] = FUNCS[f].n_in > 1 ? a1 : NULL;
    if (PCC_SZ_ARG > 2) w->arg[2 % PCC_SZ_ARG] = FUNCS[f].n_in > 2 ? a2 : NULL;
    w->res[0] = r0;
    if (PCC_SZ_RES > 1) w->res[1 % PCC_SZ_RES] = FUNCS[f].n_out > 1 ? r1 : NULL;
    if (PCC_SZ_RES > 2) w->res[2 % PCC_SZ_RES] = FUNCS[f].n_out > 2 ? r2 : NULL;
    return FUNCS[f].fn(w->arg, w->res, w->iw, w->w, 0) ? PCC_ERR_EVAL : PCC_OK;
}

static int call(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2,
                pcc_real *r0, pcc_real *r1) {
    return call3(w, f, a0, a1, a2, r0, r1, NULL);
}

int pcc_function_eval(pcc_work *w, int index, const pcc_real *const *in, pcc_real *const *out) {
    int i;
    if (!w || !in || !out || index < 0 || index >= F_COUNT || !FUNCS[index].fn) return PCC_ERR_ARGUMENT;
    for (i = 0; i < FUNCS[index].n_in; ++i) w->arg[i] = in[i];
    for (i = 0; i < FUNCS[index].n_out; ++i) w->res[i] = out[i];
    return FUNCS[index].fn(w->arg, w->res, w->iw, w->w, 0) ? PCC_ERR_EVAL : PCC_OK;
}

static void project(const pcc_model *m, pcc_real *u) {
    int i;
    for (i = 0; i < NS; ++i) {
        pcc_real sq = u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1], inner = PCC_R(0.999) * m->max_bending[i], nrm;
        if (sq <= inner * inner) continue; /* well inside: sqrt(sq) < max_bending without the square root */
        nrm = P_SQRT(sq);
        if (nrm > m->max_bending[i]) {
            pcc_real s = m->max_bending[i] / nrm;
            u[2 * i] *= s;
            u[2 * i + 1] *= s;
        }
    }
}

int pcc_to_alpha_beta(const pcc_real *u, pcc_real *ab) {
    int i;
    if (!u || !ab) return PCC_ERR_ARGUMENT;
    for (i = 0; i < NS; ++i) {
        pcc_real a = P_SQRT(u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1]);
        ab[2 * i] = a;
        ab[2 * i + 1] = a > PCC_R(0.0) ? P_ATAN2(u[2 * i], u[2 * i + 1]) : PCC_R(0.0);
    }
    return PCC_OK;
}

/* ---- Levenberg-Marquardt -------------------------------------------------------------------- */

enum { MODE_FK, MODE_POSE, MODE_POS, MODE_POS_REG };
enum { LM_DONE, LM_STALLED, LM_MAX_ITER, LM_ERROR };

typedef struct {
    int mode, bounded, scaled; /* scaled: damping lambda = mu |r| (IK), else lambda = mu (FK) */
    int abandon;               /* give up a run in a wrong basin (lm_goes_on) for the next start */
    pcc_real ptol, otol, rtol; /* scaled position, orientation, plain residual tolerances */
    pcc_real lambda_init;
} lm_problem;

static int n_rows(int mode) {
    switch (mode) {
    case MODE_FK: return 3 * NS;
    case MODE_POSE: return 12;
    case MODE_POS: return 3;
    default: return 3 + NU;
    }
}

/* r, J (column-major, n_rows x NU) at u into r and w->J */
static int residual_jacobian(pcc_work *w, int mode, const pcc_real *u, pcc_real *r) {
    int nr = n_rows(mode), i, j;
    pcc_real *J = w->J;
    if (mode == MODE_FK) return call(w, F_FK, u, w->target, NULL, r, J);
    if (mode == MODE_POS) return call(w, F_IK_POS, u, w->target, NULL, r, J);
    /* regularised: [r_pos; rho (u - anchor)], J = [J_pos; rho I]; J_pos rows 3 */
    if (call(w, F_IK_POS, u, w->target, NULL, w->tmp, w->Jp)) return PCC_ERR_EVAL;
    for (i = 0; i < 3; ++i) r[i] = w->tmp[i];
    for (i = 0; i < NU; ++i) r[3 + i] = REGULARISATION * (u[i] - w->anchor[i]);
    for (j = 0; j < NU; ++j) {
        for (i = 0; i < 3; ++i) J[i + j * nr] = w->Jp[i + j * 3];
        for (i = 0; i < NU; ++i) J[3 + i + j * nr] = i == j ? REGULARISATION : PCC_R(0.0);
    }
    return PCC_OK;
}

/* r, normal matrix A = J^T J and gradient g = J^T r at u (6-DOF IK: generated directly) */
static int evaluate(pcc_work *w, int mode, const pcc_real *u, pcc_real *r, pcc_real *A, pcc_real *g) {
    int nr = n_rows(mode), j;
    if (mode == MODE_POSE) return call3(w, F_IK_NORMAL, u, w->target, w->target + 3, r, A, g);
    if (residual_jacobian(w, mode, u, r)) return PCC_ERR_EVAL;
    gram(w->J, nr, A);
    for (j = 0; j < NU; ++j) g[j] = dot(w->J + j * nr, r, nr);
    return PCC_OK;
}

/* |r_p| <= ptol and |r_R| <= otol (or |r| <= rtol), compared squared. */
static int is_done(const lm_problem *p, const pcc_real *r) {
    switch (p->mode) {
    case MODE_POSE: return dot(r, r, 3) <= p->ptol * p->ptol && dot(r + 3, r + 3, 9) <= p->otol * p->otol;
    case MODE_FK: return dot(r, r, 3 * NS) <= p->rtol * p->rtol;
    default: return dot(r, r, 3) <= p->ptol * p->ptol; /* MODE_POS; regularised: its position rows reach the target */
    }
}

/* The IK damping lambda = mu |r| (Fan and Yuan 2005): at a zero-residual solution it vanishes with
 * the residual, so LM converges fast even where J^T J is singular, as at the straight pose. */
static pcc_real damping(pcc_real mu, pcc_real cost) {
    pcc_real lam = mu * P_SQRT(PCC_R(2.0) * cost);
    return lam > LAMBDA_MIN ? lam : LAMBDA_MIN;
}

/* One LM run, stepped by the functions below: lm() (the FK's runs) and the IK jobs (ik_job, which
 * pcc_ik_solve and the batch's lanes serve) drive the same steps. Its pointers are a pcc_work's
 * buffers (lm_start); the current and trial (r, A, g) swap on acceptance (lm_settle). */
typedef struct {
    pcc_real *u, *u_trial, *du;
    pcc_real *r, *A, *g, *rt, *At, *gt;
    pcc_real lam, cost;
    int it, max_iter, status;
} lm_run;

/* A run on w's buffers: iterate w->u, current (r, A, g) in w->r, w->A, w->g. */
static void lm_start(lm_run *s, pcc_work *w, const lm_problem *p, int max_iter) {
    s->u = w->u; s->u_trial = w->u_trial; s->du = w->du;
    s->r = w->r; s->A = w->A; s->g = w->g; s->rt = w->r_trial; s->At = w->A_trial; s->gt = w->g_trial;
    s->lam = p->lambda_init;
    s->it = 0;
    s->max_iter = max_iter;
    s->status = LM_MAX_ITER;
}

/* Section i of u is on its bending bound (as the projection leaves it, to rounding): then its
 * |u_i|^2 in *sq. */
static int on_bound(const pcc_model *m, const pcc_real *u, int i, pcc_real *sq) {
    pcc_real r = m->max_bending[i] * (PCC_R(1.0) - PCC_LM_ON_BOUND_RTOL);
    *sq = u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1];
    return *sq >= r * r;
}

/* Section i of u on its bending bound: 1 with its outward unit normal (n0, n1) = u_i / |u_i|. */
static int bound_normal(const pcc_model *m, const pcc_real *u, int i, pcc_real *n0, pcc_real *n1) {
    pcc_real sq, nrm;
    if (!on_bound(m, u, i, &sq)) return 0;
    nrm = P_SQRT(sq);
    *n0 = u[2 * i] / nrm;
    *n1 = u[2 * i + 1] / nrm;
    return 1;
}

static int sections_on_bound(const pcc_model *m, const pcc_real *u) {
    pcc_real sq;
    int i, n = 0;
    for (i = 0; i < NS; ++i) n += on_bound(m, u, i, &sq);
    return n;
}

/* The phases of one step. lm_goes_on: 1 when the run takes another step from (r, A, g) at u, else
 * 0 (s->status). lm_lambda: the damping of its system (A + lambda I) du = g. lm_singular: that
 * system was not positive definite; 1 to try again with more damping. lm_trial: u_trial from du. */
static int lm_goes_on(const pcc_model *m, const lm_problem *p, lm_run *s) {
    pcc_real gmax = PCC_R(0.0);
    int j;
    if (is_done(p, s->r)) { s->status = LM_DONE; return 0; }
    if (s->it >= s->max_iter) return 0;
    if (p->abandon) { /* far from any solution: restart */
        if (s->it == ABANDON_ITER && s->cost > ABANDON_COST) return 0;
        if (s->it == PINNED_ITER && s->cost > PINNED_COST && sections_on_bound(m, s->u) >= PINNED_SECTIONS) return 0;
    }
    for (j = 0; j < NU; ++j)
        if (P_FABS(s->g[j]) > gmax) gmax = P_FABS(s->g[j]);
    if (gmax < GRAD_TOL) { s->status = LM_STALLED; return 0; }
    return 1;
}

static pcc_real lm_lambda(const lm_problem *p, const lm_run *s) { return p->scaled ? damping(s->lam, s->cost) : s->lam; }

static int lm_singular(lm_run *s) {
    s->lam *= PCC_LM_SINGULAR;
    if (s->lam > LAMBDA_MAX) { s->status = LM_STALLED; return 0; }
    return 1;
}

static void lm_trial(const pcc_model *m, const lm_problem *p, lm_run *s) {
    int i;
    for (i = 0; i < NU; ++i) s->u_trial[i] = s->u[i] - s->du[i];
    if (p->bounded) project(m, s->u_trial);
}

/* After (r, A, g) at u are known: 1 with the next trial point in u_trial, or 0 when the run ends
 * (s->status). */
static int lm_next(const pcc_model *m, const lm_problem *p, lm_run *s) {
    for (;;) {
        if (!lm_goes_on(m, p, s)) return 0;
        if (!ldl_solve(s->A, lm_lambda(p, s), s->g, s->du)) break;
        if (!lm_singular(s)) return 0; /* not positive definite */
    }
    lm_trial(m, p, s);
    return 1;
}

/* The run has ended: its last accepted (r, A, g) into w->r, w->A, w->g (the buffers may have swapped). */
static void lm_settle(const lm_run *s, pcc_work *w, int nr) {
    if (s->r == w->r) return;
    copy(w->r, s->r, nr);
    copy(w->A, s->A, NU * NU);
    copy(w->g, s->g, NU);
}

/* After (rt, At, gt) at u_trial are known: accept or reject the trial; 0 when the run ends. */
static int lm_take(const lm_problem *p, lm_run *s) {
    pcc_real cn, *tmp;
    ++s->it;
    cn = PCC_R(0.5) * dot(s->rt, s->rt, n_rows(p->mode));
    if (cn < s->cost && all_finite(s->u_trial, NU)) {
        copy(s->u, s->u_trial, NU);
        tmp = s->r; s->r = s->rt; s->rt = tmp;
        tmp = s->A; s->A = s->At; s->At = tmp;
        tmp = s->g; s->g = s->gt; s->gt = tmp;
        s->cost = cn;
        s->lam = s->lam / PCC_LM_DECREASE;
        if (s->lam < LAMBDA_MIN) s->lam = LAMBDA_MIN;
    } else {
        s->lam *= PCC_LM_INCREASE;
        if (s->lam > LAMBDA_MAX) { s->status = LM_STALLED; return 0; }
    }
    return 1;
}

/* Minimise |r|^2/2 from w->u; result in w->u, w->r, w->A, w->g. Mirrors pcckit.runtime.lm. */
static int lm(const pcc_model *m, pcc_work *w, const lm_problem *p, int max_iter, int *iters) {
    int nr = n_rows(p->mode);
    lm_run s;
    lm_start(&s, w, p, max_iter);
    if (p->bounded) project(m, w->u);
    if (evaluate(w, p->mode, w->u, s.r, s.A, s.g)) return LM_ERROR;
    s.cost = PCC_R(0.5) * dot(s.r, s.r, nr);
    while (lm_next(m, p, &s)) {
        if (evaluate(w, p->mode, s.u_trial, s.rt, s.At, s.gt)) return LM_ERROR;
        if (!lm_take(p, &s)) break;
    }
    lm_settle(&s, w, nr);
    *iters += s.it;
    return s.status;
}

/* ---- IK -------------------------------------------------------------------------------------- */

/* The angle of a rotation whose |R - I|_F is 2 sqrt(2) d (accurate for small angles); NaN stays NaN. */
static pcc_real chord_angle(pcc_real d) { return PCC_R(2.0) * P_ASIN(d > PCC_R(1.0) ? PCC_R(1.0) : d); }

/* First-order stationarity of |r|^2 / 2 at u within the bending bounds, into *kappa:
 * |P g| / (sqrt(trace A) |r|), g = J^T r, A = J^T J, P g = g without its outward radial part on a
 * section at its bound whose descent direction -g points outwards (the bound's multiplier takes
 * it): 0 at a stationary point of the bounded problem, at most 1; 1 when r or A is zero or not
 * finite. Returns 1 when u is stationary to STATIONARY_TOL or to rounding:
 * |P g| <= sqrt(trace A) (STATIONARY_TOL |r| + PCC_LM_STATIONARY_ROUNDING eps). */
static int stationary(const pcc_model *m, const pcc_real *u, int nr, const pcc_real *r, const pcc_real *A,
                      const pcc_real *g, pcc_real *kappa) {
    pcc_real pg[NU], tr = PCC_R(0.0), rn = P_SQRT(dot(r, r, nr)), pgn, den;
    int i;
    copy(pg, g, NU);
    for (i = 0; i < NU; ++i) tr += A[i + i * NU];
    for (i = 0; i < NS; ++i) {
        pcc_real n0, n1, gn;
        if (!bound_normal(m, u, i, &n0, &n1)) continue;
        gn = n0 * pg[2 * i] + n1 * pg[2 * i + 1];
        if (gn < PCC_R(0.0)) { pg[2 * i] -= gn * n0; pg[2 * i + 1] -= gn * n1; }
    }
    tr = P_SQRT(tr);
    pgn = P_SQRT(dot(pg, pg, NU));
    den = tr * rn;
    *kappa = PCC_R(1.0);
    if (!(den > PCC_R(0.0)) || !all_finite(&den, 1) || !all_finite(&pgn, 1)) return 0;
    *kappa = pgn / den;
    return pgn <= tr * (STATIONARY_TOL * rn + PCC_LM_STATIONARY_ROUNDING * EPSILON);
}

/* Errors of u from its IK residual r (eq. (10) weighted, see pcckit.symbolic.functions):
 * position error = l |r_p|, orientation angle = 2 asin(|R - R_d|_F / (2 sqrt 2)), |R - R_d|_F = sqrt 2 |r_R|. */
static int finish_ik(const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only, const pcc_real *u,
                     int have_r, pcc_real *u_out, pcc_info *info) {
    pcc_real d;
    if (!have_r) {
        int st = pos_only ? call(w, F_IK_POS, u, w->target, NULL, w->r, w->J)
                          : call(w, F_IK_POSE, u, w->target, w->target + 3, w->r, w->J);
        if (st) return PCC_ERR_EVAL;
    }
    info->position_error = m->total_length * P_SQRT(dot(w->r, w->r, 3));
    if (pos_only) {
        info->orientation_error = PCC_R(0.0);
        info->residual = info->position_error / m->total_length;
    } else {
        d = P_SQRT(dot(w->r + 3, w->r + 3, 9)) / PCC_R(2.0);
        info->orientation_error = chord_angle(d);
        info->residual = P_SQRT(dot(w->r, w->r, 12));
    }
    if (!all_finite(u, NU) || !all_finite(&info->position_error, 1) || !all_finite(&info->orientation_error, 1) ||
        !all_finite(&info->residual, 1)) {
        info->position_error = info->orientation_error = info->residual = PCC_R(0.0);
        return info->status = PCC_ERR_EVAL;
    }
    copy(u_out, u, NU);
    info->status = (info->position_error <= s->position_tol && info->orientation_error <= s->orientation_tol)
                       ? PCC_OK : PCC_NOT_CONVERGED;
    if (info->status == PCC_NOT_CONVERGED) {
        if (evaluate(w, pos_only ? MODE_POS : MODE_POSE, u_out, w->r, w->A, w->g)) return info->status;
        if (stationary(m, u_out, pos_only ? 3 : 12, w->r, w->A, w->g, &info->stationarity)) info->status = PCC_NEAREST;
    }
    return info->status;
}

static int ik_paper(const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only,
                    pcc_real *u_out, pcc_info *info) {
    /* Algorithm 2 in (alpha, beta): xi -= mu J^T e, J = de/dxi; e = vec(T_d - T), its translation
     * rows in the paper's unit (PCC_PAPER_LENGTH_UNIT m), the tolerance in metres */
    pcc_real *xi = w->u_trial, *e = w->r, *J = w->J;
    int k, i, j, st;
    pcc_to_alpha_beta(w->u, xi);
    for (k = 1; k <= s->paper_max_iter; ++k) {
        if (call(w, F_IK_PAPER, xi, w->target, w->target + 3, e, J)) return PCC_ERR_EVAL;
        if (pos_only) zero(e, 9);
        if (P_SQRT(dot(e + 9, e + 9, 3)) * PCC_PAPER_LENGTH_UNIT <= s->position_tol &&
            P_SQRT(dot(e, e, 9)) / (PCC_R(2.0) * P_SQRT(PCC_R(2.0))) <= s->orientation_tol / PCC_R(2.0))
            break;
        for (j = 0; j < NU; ++j) xi[j] -= PAPER_MU * dot(J + j * 12, e, 12);
        info->iterations = k;
    }
    for (i = 0; i < NS; ++i) {
        w->best[2 * i] = xi[2 * i] * P_SIN(xi[2 * i + 1]);
        w->best[2 * i + 1] = xi[2 * i] * P_COS(xi[2 * i + 1]);
    }
    st = finish_ik(m, s, w, pos_only, w->best, 0, u_out, info);
    return st;
}

/* The target's features in the ranking's order, as the start table's
 * (pcckit.symbolic.functions.ik_start_features, RANK_ORDER). */
static const unsigned char rank_order[12] = PCC_RANK_ORDER;
typedef char pcc_start_rows_fit_unsigned_short[PCC_N_STARTS <= 65535 ? 1 : -1];
enum { NEAR_BLOCK = 64 }; /* rows next_start lists at a time */
typedef char pcc_rank_lead_is_six[PCC_RANK_LEAD == 6 ? 1 : -1];

static void target_features(const pcc_model *m, const pcc_work *w, pcc_real *t) {
    int i;
    for (i = 0; i < 12; ++i) {
        int f = rank_order[i];
        t[i] = f < 3 ? w->target[f] / m->total_length : PCC_ORIENTATION_WEIGHT * w->target[f];
    }
}

/* c[k] = the sum of (q[i][k] - t[i])^2 over the first n (3 or 6) features, in order. */
static void lead_costs(const pcc_real (*restrict q)[PCC_N_STARTS], const pcc_real *t, int n, pcc_real *restrict c) {
    const pcc_real t0 = t[0], t1 = t[1], t2 = t[2], t3 = t[3], t4 = t[4], t5 = t[5];
    int k;
    if (n == 3)
        for (k = 0; k < PCC_N_STARTS; ++k)
            c[k] = (q[0][k] - t0) * (q[0][k] - t0) + (q[1][k] - t1) * (q[1][k] - t1) + (q[2][k] - t2) * (q[2][k] - t2);
    else
        for (k = 0; k < PCC_N_STARTS; ++k)
            c[k] = (q[0][k] - t0) * (q[0][k] - t0) + (q[1][k] - t1) * (q[1][k] - t1) + (q[2][k] - t2) * (q[2][k] - t2) +
                   (q[3][k] - t3) * (q[3][k] - t3) + (q[4][k] - t4) * (q[4][k] - t4) + (q[5][k] - t5) * (q[5][k] - t5);
}

/* w->start_cost[k] = |r|^2 of the weighted eq. (10) residual at start row k's tip pose, its
 * squares summed in the ranking's order (pcckit.symbolic.functions.restart_rows): the first
 * PCC_RANK_LEAD of them (the position's alone, and then complete, for a position-only target);
 * next_start completes a row's sum when the row could be nearest. One pass per feature over the
 * feature-major part of the table, which the compiler vectorises. */
static void start_costs(const pcc_model *m, pcc_work *w, int pos_only) {
    pcc_real t[12];
    target_features(m, w, t);
    lead_costs(m->start_lead, t, pos_only ? 3 : PCC_RANK_LEAD, w->start_cost);
    memset(w->start_state, pos_only ? 1 : 0, PCC_N_STARTS);
}

/* Row i's complete cost: the rest of its squares added in order, once. */
static pcc_real complete_cost(const pcc_model *m, pcc_work *w, const pcc_real *t, int i) {
    if (w->start_state[i] == 0) {
        const pcc_real *q = m->start_rest[i];
        pcc_real acc = w->start_cost[i];
        int j;
        for (j = 0; j < 12 - PCC_RANK_LEAD; ++j) {
            pcc_real e = q[j] - t[PCC_RANK_LEAD + j];
            acc += e * e;
        }
        w->start_cost[i] = acc;
        w->start_state[i] = 1;
    }
    return w->start_cost[i];
}

/* The start row of restart k >= 1, marked used: the unused row of lowest cost (ties: lowest row)
 * for k <= 2 and odd k, else the lowest unused row, so that the restarts mix the target's nearest
 * rows with rows spread over the table (pcckit.symbolic.functions.restart_rows). A used row's cost
 * is +infinity. A row's partial cost bounds its complete cost from below, so the row of lowest
 * partial cost, completed, bounds the nearest: only the rows whose partial cost does not exceed
 * that bound are completed and compared. */
static int next_start(const pcc_model *m, pcc_work *w, int k) {
    const pcc_real *c = w->start_cost;
    pcc_real low[4], bound, bound0, t[12];
    unsigned short near[NEAR_BLOCK];
    int i, q, n, from, to, first, best = 0;
    if (!(k <= 2 || k % 2 == 1)) {
        for (i = 0; i < PCC_N_STARTS && w->start_state[i] == 2; ++i) continue;
        best = i < PCC_N_STARTS ? i : 0;
    } else {
        target_features(m, w, t);
        low[0] = low[1] = low[2] = low[3] = c[0];
        for (i = 0; i + 4 <= PCC_N_STARTS; i += 4) { /* four chains of minima, not one */
            low[0] = c[i] < low[0] ? c[i] : low[0];
            low[1] = c[i + 1] < low[1] ? c[i + 1] : low[1];
            low[2] = c[i + 2] < low[2] ? c[i + 2] : low[2];
            low[3] = c[i + 3] < low[3] ? c[i + 3] : low[3];
        }
        for (i = PCC_N_STARTS / 4 * 4; i < PCC_N_STARTS; ++i) low[0] = c[i] < low[0] ? c[i] : low[0];
        low[0] = low[0] < low[1] ? low[0] : low[1];
        low[2] = low[2] < low[3] ? low[2] : low[3];
        low[0] = low[0] < low[2] ? low[0] : low[2];
        for (i = 0; i < PCC_N_STARTS && !(c[i] == low[0]); ++i) continue;
        if (i < PCC_N_STARTS && w->start_state[i] != 2) { /* else every row is used: row 0 */
            best = first = i;
            bound = bound0 = complete_cost(m, w, t, i);
            for (from = 0; from < PCC_N_STARTS; from = to) { /* in blocks: a short list on the stack */
                to = from + NEAR_BLOCK < PCC_N_STARTS ? from + NEAR_BLOCK : PCC_N_STARTS;
                for (i = from, n = 0; i < to; ++i) { /* the rows that could be nearer, in order, without branches */
                    near[n] = (unsigned short)i;
                    n += i != first && c[i] <= bound0;
                }
                for (q = 0; q < n; ++q) complete_cost(m, w, t, near[q]);
                for (q = 0; q < n; ++q) {
                    i = near[q];
                    if (c[i] < bound || (c[i] == bound && i < best)) {
                        best = i;
                        bound = c[i];
                    }
                }
            }
        }
    }
    w->start_state[best] = 2;
    w->start_cost[best] = (pcc_real)INFINITY;
    return best;
}

/* Trial steps an LM run may take: want, or what is left of s->max_total_iter when that is set. */
static int budget(const pcc_settings *s, int total, int want) {
    int left = s->max_total_iter - total;
    return s->max_total_iter > 0 && left < want ? left : want;
}

/* The argument checks and set-up of pcc_ik_solve: PCC_OK to go on (target in w->target, start
 * in w->u, info and u_out cleared), else the status to return. */
static int ik_prepare(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d,
                      const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info) {
    if (!m || !s || !w || !p_d || !u_out || !info || s->max_iter < 1 || s->max_restarts < 0 || s->max_total_iter < 0 ||
        !(s->lambda_init > PCC_R(0.0) && s->lambda_init < LAMBDA_MAX))
        return PCC_ERR_ARGUMENT;
    info->status = PCC_ERR_INPUT;
    info->iterations = info->restarts = info->beyond_bounds = 0;
    info->position_error = info->orientation_error = info->residual = info->stationarity = PCC_R(0.0);
    zero(u_out, NU);
    if (!in_range(p_d, 3) || (R_d && !in_range(R_d, 9)) || (u0 && !in_range(u0, NU))) return PCC_ERR_INPUT;
    copy(w->target, p_d, 3);
    if (R_d) copy(w->target + 3, R_d, 9);
    if (u0) copy(w->u, u0, NU); else zero(w->u, NU);
    return PCC_OK;
}

static void ik_problems(const pcc_model *m, const pcc_settings *s, int pos_only, lm_problem *prob, lm_problem *reg) {
    prob->mode = pos_only ? MODE_POS : MODE_POSE;
    prob->bounded = 1;
    prob->scaled = 1;
    prob->abandon = 1;
    prob->ptol = s->position_tol / m->total_length;
    prob->otol = s->orientation_tol;
    prob->rtol = PCC_R(0.0);
    prob->lambda_init = s->lambda_init;
    *reg = *prob;
    reg->mode = MODE_POS_REG;
    reg->abandon = 0;
}

/* ---- the IK as a resumable job ------------------------------------------------------------ */

/* An IK solve's attempts as a job that stops at each evaluation and each damped solve it needs:
 * the first attempt from the start, restarts from the start table, then a polish of the best.
 * pcc_ik_solve serves its requests one by one (its later restarts as lone attempts in lanes,
 * job_restarts_in_lanes); the batch's lanes serve several jobs' requests at once. All step the same
 * job, so all give the same results, bit for bit. */
enum { REQ_EVAL, REQ_SOLVE, REQ_ACCEL, REQ_DONE };
enum { PH_PROB, PH_REG, PH_POLISH_REG, PH_POLISH };
/* The status of a lone attempt (ik_job.alone) stopped at its step limit where the solve's one
 * extension could continue it (job_extension). */
enum { ATTEMPT_PARKED = LM_ERROR + 1 };

typedef struct {
    const pcc_model *m;
    const pcc_settings *s;
    pcc_work *w;                /* the job's memory: target, iterates, start-table state */
    pcc_real *u_out;
    pcc_info *info;
    lm_problem prob, reg;
    const lm_problem *p;        /* the current run's problem */
    lm_run run;
    int pos_only, attempt, attempts, total, phase, polished, first;
    int extended, extended_once; /* the current run / one of the solve's runs took more steps */
    int alone;                  /* one attempt of another job (job_restarts_in_lanes): it ends with its
                                   run's LM status, or ATTEMPT_PARKED */
    int speculate;              /* its 6-DOF restarts may run in lanes (job_restarts_in_lanes) */
    pcc_real best_cost, start0[NU];
    int req;                    /* REQ_EVAL: (r, A, g) of mode p->mode at x into run's er, eA, eg;
                                   REQ_SOLVE: (run.A + lam I) run.du = run.g; REQ_ACCEL: the
                                   acceleration of run.du (job_accelerate); REQ_DONE: status */
    const pcc_real *x;
    pcc_real *er, *eA, *eg, lam;
    int status;
} ik_job;

static void job_done(ik_job *j, int status) {
    j->req = REQ_DONE;
    j->status = status;
}

/* Begin an LM run of p from w->u: request its first evaluation. */
static void job_run(ik_job *j, const lm_problem *p, int phase, int max_iter) {
    pcc_work *w = j->w;
    j->p = p;
    j->phase = phase;
    j->extended = 0;
    lm_start(&j->run, w, p, max_iter);
    if (p->bounded) project(j->m, w->u);
    j->first = 1;
    j->req = REQ_EVAL;
    j->x = w->u;
    j->er = j->run.r; j->eA = j->run.A; j->eg = j->run.g;
}

/* The start row of restart k >= 1, ranked for w's target (the table's costs at the first). */
static const pcc_real *restart_start(const pcc_model *m, pcc_work *w, int pos_only, int k) {
    if (k == 1) start_costs(m, w, pos_only);
    return m->starts[next_start(m, w, k)];
}

/* Attempt k's 6-DOF run from j->w->u. */
static void job_run_attempt(ik_job *j, int k) {
    job_run(j, &j->prob, PH_PROB, budget(j->s, j->total, j->s->max_iter));
    if (k > 0) j->run.lam *= RESTART_DAMPING; /* from a start near the target's pose */
}

/* The top of the attempt loop: the next attempt's first run, or after the last the polish. */
static void job_attempt(ik_job *j) {
    const pcc_model *m = j->m;
    const pcc_settings *s = j->s;
    pcc_work *w = j->w;
    if (j->attempt < j->attempts && budget(s, j->total, 1) >= 1) { /* the per-solve cap: else the best so far */
        copy(w->u, j->attempt == 0 ? j->start0 : restart_start(m, w, j->pos_only, j->attempt), NU);
        if (j->pos_only) { /* first towards this attempt's start, then the position alone */
            copy(w->anchor, w->u, NU);
            job_run(j, &j->reg, PH_REG, budget(s, j->total, s->max_iter / 2));
        } else {
            job_run_attempt(j, j->attempt);
        }
        return;
    }
    j->info->restarts = j->attempt > 0 ? j->attempt - 1 : 0;
    j->polished = 0;
    if (budget(s, j->total, 1) >= 1) { /* polish the best attempt with a larger budget */
        copy(w->u, w->best, NU);
        copy(w->anchor, j->start0, NU);
        j->prob.abandon = 0;
        if (j->pos_only) job_run(j, &j->reg, PH_POLISH_REG, budget(s, j->total, s->max_iter));
        else job_run(j, &j->prob, PH_POLISH, budget(s, j->total, 4 * s->max_iter));
        return;
    }
    j->info->iterations = j->total;
    job_done(j, finish_ik(m, s, w, j->pos_only, w->best, 0, j->u_out, j->info));
}

/* pcc_ik_solve's 6-DOF restarts run PCC_LANES at a time (job_restarts_in_lanes), with the results
 * of taking them one by one: from the LANE_RESTARTS_FROM-th on, or from the first when the first
 * attempt took all its steps; and beside an attempt that is extended (job_extension), in case it
 * fails. When no per-solve cap is set and the attempts to run would fill two lanes or more. The
 * first restart alone is the common case (3 % of targets, most after an attempt given up early),
 * which the lanes' set-up would slow. */
#define LANE_RESTARTS_FROM 2
#if PCC_WITH_LANES
static void job_restarts_in_lanes(ik_job *j, int extend);
#else
static void job_restarts_in_lanes(ik_job *j, int extend) { (void)j; (void)extend; }
#endif

/* j's next attempt is j->attempt (extend = 0), or its current one is to be extended (extend = 1). */
static int restarts_in_lanes(const ik_job *j, int extend) {
    return PCC_WITH_LANES && j->speculate && !j->pos_only && j->s->max_total_iter == 0 &&
           (extend || j->attempt >= LANE_RESTARTS_FROM || j->total >= j->s->max_iter) &&
           j->attempts - j->attempt - extend >= 2 - extend;
}

/* The current run has ended (j->run.status): on to what follows it. */
static void job_run_ended(ik_job *j) {
    const pcc_settings *s = j->s;
    pcc_work *w = j->w;
    int nr = n_rows(j->p->mode), st = j->run.status;
    pcc_real cost;
    lm_settle(&j->run, w, nr);
    j->total += j->run.it;
    if (j->alone) {
        job_done(j, st);
        return;
    }
    switch (j->phase) {
    case PH_REG:
        if (st == LM_DONE) { /* the position reached: w->r starts with its residual */
            j->info->iterations = j->total;
            j->info->restarts = j->attempt;
            job_done(j, finish_ik(j->m, s, w, j->pos_only, w->u, 1, j->u_out, j->info));
        } else {
            job_run(j, &j->prob, PH_PROB, budget(s, j->total, s->max_iter));
        }
        return;
    case PH_PROB:
        cost = dot(w->r, w->r, nr);
        if (j->best_cost < PCC_R(0.0) || cost < j->best_cost) { j->best_cost = cost; copy(w->best, w->u, NU); }
        /* the first attempt stuck this close to the target, at a stationary point: the nearest
         * reachable pose (restarts would only find it again) */
        if (st == LM_STALLED && j->attempt == 0 && PCC_R(0.5) * cost < CLOSE_COST) {
            pcc_real k;
            if (stationary(j->m, w->u, nr, w->r, w->A, w->g, &k)) st = LM_DONE;
        }
        if (st == LM_DONE) {
            j->info->iterations = j->total;
            j->info->restarts = j->attempt;
            job_done(j, finish_ik(j->m, s, w, j->pos_only, w->u, 1, j->u_out, j->info));
        } else {
            ++j->attempt;
            if (restarts_in_lanes(j, 0)) job_restarts_in_lanes(j, 0);
            else job_attempt(j);
        }
        return;
    case PH_POLISH_REG:
        job_run(j, &j->prob, PH_POLISH, budget(s, j->total, 4 * s->max_iter));
        return;
    default: /* PH_POLISH */
        cost = dot(w->r, w->r, nr);
        j->polished = st == LM_DONE || cost < j->best_cost;
        if (j->polished) copy(w->best, w->u, NU);
        j->info->iterations = j->total;
        job_done(j, finish_ik(j->m, s, w, j->pos_only, w->best, j->polished, j->u_out, j->info));
    }
}

/* An attempt at its step limit this close to a zero residual is converging slowly (along a
 * curved valley), not stuck: it goes on, accelerated, rather than restart from the table; one
 * attempt per solve. The steps the current run may go on for, else 0. */
static int job_extension(const ik_job *j) {
    const lm_run *r = &j->run;
    int more;
    if (j->phase != PH_PROB || j->p->mode != MODE_POSE || r->status != LM_MAX_ITER || r->it != r->max_iter ||
        j->extended_once || !(r->cost < CLOSE_COST))
        return 0;
    more = budget(j->s, j->total + r->it, EXTEND_ITER * j->s->max_iter);
    return more > 0 ? more : 0;
}

static void job_extend(ik_job *j, int more) {
    j->run.max_iter += more;
    j->extended = j->extended_once = 1;
}

/* From the current run's iterate on: its damped system to solve, or the run's end. A lone
 * attempt that could be extended stops (ATTEMPT_PARKED): whether it is depends on the attempts
 * before it. */
static void job_step_from_iterate(ik_job *j) {
    while (!lm_goes_on(j->m, j->p, &j->run)) {
        int more = job_extension(j);
        if (more < 1) {
            job_run_ended(j);
            return;
        }
        if (j->alone) {
            job_done(j, ATTEMPT_PARKED);
            return;
        }
        if (restarts_in_lanes(j, 1)) {
            job_restarts_in_lanes(j, 1);
            return;
        }
        job_extend(j, more);
    }
    j->req = REQ_SOLVE;
    j->lam = lm_lambda(j->p, &j->run);
}

/* The requested evaluation is in (er, eA, eg); ok = 0 when it failed. */
static void job_evaluated(ik_job *j, int ok) {
    if (!ok) { job_done(j, PCC_ERR_EVAL); return; }
    if (j->first) {
        j->first = 0;
        j->run.cost = PCC_R(0.5) * dot(j->run.r, j->run.r, n_rows(j->p->mode));
    } else if (!lm_take(j->p, &j->run)) {
        job_run_ended(j);
        return;
    }
    job_step_from_iterate(j);
}

/* A 6-DOF step that would leave a section's bending bound outwards from a point on it is solved
 * again with that section's radial direction held: HOLD_WEIGHT x (trace A + lambda) added to the
 * system in that direction, so that the projection onto the bounds does not bend the step into
 * one that raises the cost (an active bound, held as in an active-set method). */
static void hold_bounds(ik_job *j) {
    lm_run *r = &j->run;
    pcc_real A[NU * NU], du[NU], weight = PCC_R(0.0);
    int i, k, held = 0;
    if (j->p->mode != MODE_POSE) return;
    for (i = 0; i < NS; ++i) {
        pcc_real n0, n1;
        if (!bound_normal(j->m, r->u, i, &n0, &n1)) continue;
        if (!(n0 * r->du[2 * i] + n1 * r->du[2 * i + 1] < PCC_R(0.0))) continue; /* the trial is u - du */
        if (!held) {
            copy(A, r->A, NU * NU);
            for (k = 0; k < NU; ++k) weight += A[k + k * NU];
            weight = HOLD_WEIGHT * (weight + j->lam);
            held = 1;
        }
        A[2 * i + 2 * i * NU] += weight * n0 * n0;
        A[2 * i + 1 + 2 * i * NU] += weight * n1 * n0;
        A[2 * i + (2 * i + 1) * NU] += weight * n0 * n1;
        A[2 * i + 1 + (2 * i + 1) * NU] += weight * n1 * n1;
    }
    if (held && !ldl_solve(A, j->lam, r->g, du)) copy(r->du, du, NU);
}

/* The trial point from run.du: request its evaluation. */
static void job_trial(ik_job *j) {
    hold_bounds(j);
    lm_trial(j->m, j->p, &j->run);
    j->req = REQ_EVAL;
    j->x = j->run.u_trial;
    j->er = j->run.rt; j->eA = j->run.At; j->eg = j->run.gt;
}

/* The requested system is solved into run.du; definite = 0 when it was not positive definite. */
static void job_solved(ik_job *j, int definite) {
    if (!definite) {
        if (lm_singular(&j->run)) job_step_from_iterate(j);
        else job_run_ended(j);
        return;
    }
    if (j->extended) {
        j->req = REQ_ACCEL;
        return;
    }
    job_trial(j);
}

/* The step du with half its geodesic acceleration: (A + lam I) x = h = J^T r_vv(du) (the second
 * directional derivative is even in du), step du + x / 2 when |x| <= GEODESIC_RATIO |du| / 2;
 * else, or when h cannot be had, du alone. */
static void job_accelerate(ik_job *j) {
    lm_run *r = &j->run;
    pcc_real h[NU], x[NU];
    int i;
    if (call(j->w, F_IK_ACCEL, r->u, r->du, NULL, h, NULL) == PCC_OK && all_finite(h, NU) &&
        !ldl_solve(r->A, j->lam, h, x) &&
        PCC_R(4.0) * dot(x, x, NU) <= GEODESIC_RATIO * GEODESIC_RATIO * dot(r->du, r->du, NU))
        for (i = 0; i < NU; ++i) r->du[i] += PCC_R(0.5) * x[i];
    job_trial(j);
}

/* A job for the target and start ik_prepare put into w: its first request. */
static void job_start(ik_job *j, const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only,
                      pcc_real *u_out, pcc_info *info) {
    j->m = m; j->s = s; j->w = w; j->u_out = u_out; j->info = info;
    j->pos_only = pos_only;
    ik_problems(m, s, pos_only, &j->prob, &j->reg);
    copy(j->start0, w->u, NU);
    copy(w->best, w->u, NU);
    j->best_cost = PCC_R(-1.0);
    j->total = 0;
    j->extended_once = 0;
    j->alone = j->speculate = 0;
    j->attempt = 0;
    j->attempts = s->max_restarts < m->n_starts ? s->max_restarts + 1 : m->n_starts + 1;
    job_attempt(j);
}

/* Serve one request of j alone. */
static void job_serve(ik_job *j) {
    if (j->req == REQ_EVAL) job_evaluated(j, evaluate(j->w, j->p->mode, j->x, j->er, j->eA, j->eg) == PCC_OK);
    else if (j->req == REQ_SOLVE) job_solved(j, !ldl_solve(j->run.A, j->lam, j->run.g, j->run.du));
    else if (j->req == REQ_ACCEL) job_accelerate(j);
}

int pcc_ik_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d,
                 const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info) {
    int st = ik_prepare(m, s, w, p_d, R_d, u0, u_out, info);
    if (st != PCC_OK) return st;
    if (s->algorithm == PCC_ALG_PAPER)
        return PCC_WITH_PAPER ? ik_paper(m, s, w, R_d == NULL, u_out, info) : PCC_ERR_ARGUMENT;
    {
        ik_job j;
        job_start(&j, m, s, w, R_d == NULL, u_out, info);
        j.speculate = 1;
        while (j.req != REQ_DONE) job_serve(&j);
        return j.status;
    }
}

/* the batch's status: PCC_OK when every row converged, else the worst (errors, then
 * PCC_NOT_CONVERGED, then PCC_NEAREST) */
static int worse(int worst, int st) {
    if (st < 0 && (worst >= 0 || st < worst)) return st;
    if (worst < 0 || st == PCC_OK) return worst;
    if (st == PCC_NOT_CONVERGED || worst == PCC_OK) return st;
    return worst;
}

#if PCC_WITH_LANES
/* The lanes' functions (pcc_lanes_<precision>.c): the AVX2 build of the same code where the
 * library has it and the CPU runs it; equal results either way. */
static int lanes_avx2(void) {
#if PCC_LANES_AVX2 && (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__))
    return __builtin_cpu_supports("avx2");
#else
    return 0;
#endif
}

static void normal_lanes(int avx2, const pcc_real *u, const pcc_real *p, const pcc_real *R, pcc_real *r, pcc_real *A,
                         pcc_real *g) {
#if PCC_LANES_AVX2
    if (avx2) { pccgen_ik_pose_normal_lanes_avx2(u, p, R, r, A, g); return; }
#endif
    (void)avx2;
    pccgen_ik_pose_normal_lanes(u, p, R, r, A, g);
}

static void ldl_lanes(int avx2, const pcc_real *A, const pcc_real *lam, const pcc_real *b, pcc_real *x, pcc_real *D) {
#if PCC_LANES_AVX2
    if (avx2) { pccgen_ldl_solve_lanes_avx2(A, lam, b, x, D); return; }
#endif
    (void)avx2;
    pccgen_ldl_solve_lanes(A, lam, b, x, D);
}

/* The lanes' buffers: PCC_LANES evaluation points with their targets, the normal equations there
 * and the damped systems, lane-interleaved. */
typedef struct {
    int avx2;
    pcc_real in_u[NU * PCC_LANES], in_p[3 * PCC_LANES], in_R[9 * PCC_LANES];
    pcc_real out_r[12 * PCC_LANES], out_A[NU * NU * PCC_LANES], out_g[NU * PCC_LANES];
    pcc_real sys_lam[PCC_LANES], sys_g[NU * PCC_LANES], du[NU * PCC_LANES], D[NU * PCC_LANES];
} lanes;

static void lanes_init(lanes *b) {
    memset(b, 0, sizeof *b); /* idle lanes evaluate stale, finite input */
    b->avx2 = lanes_avx2();
}

static void lanes_target(lanes *b, int l, const pcc_real *p_d, const pcc_real *R_d) {
    int i;
    for (i = 0; i < 3; ++i) b->in_p[i * PCC_LANES + l] = p_d[i];
    for (i = 0; i < 9; ++i) b->in_R[i * PCC_LANES + l] = R_d[i];
}

/* Serve j's requests that the lanes do not serve, until j waits for a 6-DOF evaluation or is done. */
static void job_serve_to_lanes(ik_job *j) {
    while (j->req == REQ_SOLVE || j->req == REQ_ACCEL || (j->req == REQ_EVAL && j->p->mode != MODE_POSE))
        job_serve(j);
}

/* Every job[l] that is not NULL waits for a 6-DOF evaluation (REQ_EVAL, MODE_POSE) of lane l's
 * target: the evaluations together, then the damped systems the jobs ask for together, each job
 * stepped as job_serve would. Afterwards each is at its next request. */
static void lanes_step(lanes *b, ik_job *const *job) {
    enum { L = PCC_LANES };
    int l, i, c;
    for (l = 0; l < L; ++l) {
        const pcc_real *restrict x;
        if (!job[l]) continue;
        x = job[l]->x;
        for (i = 0; i < NU; ++i) b->in_u[i * L + l] = x[i];
    }
    normal_lanes(b->avx2, b->in_u, b->in_p, b->in_R, b->out_r, b->out_A, b->out_g);
    for (l = 0; l < L; ++l) { /* each lane's evaluation; its damped system when it asks for one */
        ik_job *j = job[l];
        pcc_real *restrict er, *restrict eA, *restrict eg;
        if (!j) continue;
        er = j->er; eA = j->eA; eg = j->eg;
        for (i = 0; i < 12; ++i) er[i] = b->out_r[i * L + l];
        for (c = 0; c < NU; ++c) /* the lower triangle: all that ldl_solve reads */
            for (i = c; i < NU; ++i) eA[i + c * NU] = b->out_A[(i + c * NU) * L + l];
        for (i = 0; i < NU; ++i) eg[i] = b->out_g[i * L + l];
        job_evaluated(j, 1);
        if (j->req == REQ_SOLVE) { /* the system's matrix is out_A's column unless the trial was rejected */
            const pcc_real *restrict A = j->run.A, *restrict g = j->run.g;
            if (A != eA)
                for (c = 0; c < NU; ++c)
                    for (i = c; i < NU; ++i) b->out_A[(i + c * NU) * L + l] = A[i + c * NU];
            for (i = 0; i < NU; ++i) b->sys_g[i * L + l] = g[i];
            b->sys_lam[l] = j->lam;
        }
    }
    ldl_lanes(b->avx2, b->out_A, b->sys_lam, b->sys_g, b->du, b->D);
    for (l = 0; l < L; ++l) { /* each lane's solve */
        ik_job *j = job[l];
        if (j && j->req == REQ_SOLVE) {
            pcc_real *restrict x = j->run.du;
            int definite = 1;
            for (i = 0; i < NU; ++i) {
                if (!(b->D[i * L + l] > PCC_R(0.0))) definite = 0;
                x[i] = b->du[i * L + l];
            }
            job_solved(j, definite);
        }
    }
}

/* pcc_ik_solve_batch for 6-DOF targets: the jobs of PCC_LANES rows at a time, each in its own
 * work memory, their evaluations and damped solves served together; a lane whose job is done
 * takes the next row. Every row's result is pcc_ik_solve's from the straight start, bit for bit.
 * Stack: PCC_LANES pcc_work and the lane buffers. */
static int ik_batch_lanes(const pcc_model *m, const pcc_settings *s, int count, const pcc_real *p_d, const pcc_real *R_d,
                          pcc_real *u_out, pcc_info *info) {
    enum { L = PCC_LANES };
    pcc_work work[L];
    ik_job job[L], *busy[L];
    int row[L];
    lanes b;
    int next = 0, worst = PCC_OK, l, n;
    memset(work, 0, sizeof work); /* the lanes copy only the lower triangles of A: the rest stays zero */
    lanes_init(&b);
    for (l = 0; l < L; ++l) row[l] = -1;
    for (;;) {
        for (l = 0, n = 0; l < L; ++l) { /* idle lanes take rows; every busy lane's evaluation point */
            ik_job *j = &job[l];
            busy[l] = NULL;
            for (;;) { /* until the lane waits for a 6-DOF evaluation, or no row is left */
                while (row[l] < 0 && next < count) {
                    int k = next++, st = ik_prepare(m, s, &work[l], p_d + 3 * k, R_d + 9 * k, NULL, u_out + NU * k, info + k);
                    if (st != PCC_OK) { worst = worse(worst, st); continue; }
                    job_start(j, m, s, &work[l], 0, u_out + NU * k, info + k);
                    lanes_target(&b, l, p_d + 3 * k, R_d + 9 * k);
                    row[l] = k;
                }
                if (row[l] < 0) break;
                job_serve_to_lanes(j);
                if (j->req != REQ_DONE) break;
                worst = worse(worst, j->status); /* done without another 6-DOF evaluation: the next row */
                row[l] = -1;
            }
            if (row[l] < 0) continue;
            busy[l] = j;
            ++n;
        }
        if (!n) break;
        lanes_step(&b, busy);
        for (l = 0; l < L; ++l) /* lanes whose job is done become idle */
            if (busy[l] && busy[l]->req == REQ_DONE) {
                worst = worse(worst, busy[l]->status);
                row[l] = -1;
            }
    }
    return worst;
}

/* l as a lone attempt of j on w (whose target is j's): j's problems and settings, its own steps. */
static void job_lone(ik_job *l, const ik_job *j, pcc_work *w) {
    *l = *j;
    l->w = w;
    l->p = &l->prob;
    l->u_out = NULL; l->info = NULL;
    l->total = 0;
    l->extended_once = 0;
    l->alone = 1; l->speculate = 0;
}

/* Restart k of j as a lone attempt in l, on w: as job_attempt starts it (ranked on j's memory). */
static void job_start_attempt(ik_job *l, const ik_job *j, pcc_work *w, int k) {
    job_lone(l, j, w);
    l->attempt = k;
    copy(w->u, restart_start(j->m, j->w, 0, k), NU);
    job_run_attempt(l, k);
}

/* The end of a lone attempt, kept until the attempts before it have ended. */
typedef struct {
    int status, steps;
    pcc_real u[NU], r[12];
} attempt_end;

/* The restarts of j from j->attempt on (extend = 0), or its current attempt extended and the
 * restarts after it (extend = 1), PCC_LANES at a time, each as a lone attempt in its own work
 * memory (the current one in j's); their ends taken in order as job_run_ended takes them one by
 * one, so that j goes on (to its end, or to the polish) with the same state, steps and results.
 * A lane whose attempt has ended takes the next restart, up to LANE_WINDOW past the first that
 * has not ended, and none past one that converged. An attempt that could be extended waits in its
 * lane until the attempts before it have ended: it is extended when none of them was. Stack:
 * PCC_LANES pcc_work, LANE_WINDOW attempt ends and the lane buffers, on this path only. */
enum { LANE_WINDOW = 4 * PCC_LANES };
#if defined(__GNUC__) || defined(__clang__)
__attribute__((noinline))
#endif
static void job_restarts_in_lanes(ik_job *j, int extend) {
    enum { L = PCC_LANES, IDLE = -1 };
    const pcc_model *m = j->m;
    pcc_work *w = j->w, work[L];
    ik_job lane[L], *busy[L];
    attempt_end ended[LANE_WINDOW];
    char have[LANE_WINDOW] = {0};
    int held[L]; /* the attempt each lane runs, or IDLE */
    lanes b;
    int l, next = j->attempt, limit = j->attempts;
    lanes_init(&b);
    for (l = 0; l < L; ++l) {
        zero(work[l].A, NU * NU); /* the lanes copy only the lower triangles of A: the rest stays zero */
        zero(work[l].A_trial, NU * NU);
        held[l] = IDLE;
        copy(work[l].target, w->target, 12);
        lanes_target(&b, l, w->target, w->target + 3);
    }
    if (extend) { /* the current attempt, on j's memory, as a lone attempt stopped to be extended */
        job_lone(&lane[0], j, w);
        job_done(&lane[0], ATTEMPT_PARKED);
        held[0] = next++;
    }
    for (;;) {
        for (l = 0; l < L; ++l) { /* the lanes' ended attempts into the window; extend or end the parked one in turn */
            ik_job *a = &lane[l];
            if (held[l] == IDLE || a->req != REQ_DONE) continue;
            if (a->status == ATTEMPT_PARKED) {
                if (held[l] != j->attempt) continue;
                if (!j->extended_once) { /* the solve's one extension */
                    j->extended_once = 1;
                    job_extend(a, job_extension(a));
                    job_step_from_iterate(a);
                    job_serve_to_lanes(a);
                } else {
                    job_run_ended(a);
                }
                if (a->req != REQ_DONE) continue;
            }
            {
                attempt_end *e = &ended[held[l] % LANE_WINDOW];
                e->status = a->status;
                e->steps = a->total;
                copy(e->u, a->w->u, NU);
                copy(e->r, a->w->r, 12);
                have[held[l] % LANE_WINDOW] = 1;
                if (a->status == LM_DONE && held[l] + 1 < limit) limit = held[l] + 1;
                held[l] = IDLE;
            }
        }
        while (have[j->attempt % LANE_WINDOW]) { /* the ended attempts, in order */
            attempt_end *e = &ended[j->attempt % LANE_WINDOW];
            pcc_real cost = dot(e->r, e->r, 12);
            have[j->attempt % LANE_WINDOW] = 0;
            j->total += e->steps;
            if (j->best_cost < PCC_R(0.0) || cost < j->best_cost) { j->best_cost = cost; copy(w->best, e->u, NU); }
            if (e->status == LM_DONE) {
                copy(w->u, e->u, NU);
                copy(w->r, e->r, 12);
                j->info->iterations = j->total;
                j->info->restarts = j->attempt;
                job_done(j, finish_ik(m, j->s, w, 0, w->u, 1, j->u_out, j->info));
                return;
            }
            if (++j->attempt == j->attempts) { /* every restart failed: the polish */
                job_attempt(j);
                return;
            }
        }
        for (l = 0; l < L; ++l) { /* idle lanes take the next restarts */
            if (held[l] == IDLE && next < limit && next - j->attempt < LANE_WINDOW) {
                job_start_attempt(&lane[l], j, &work[l], next);
                job_serve_to_lanes(&lane[l]);
                held[l] = next++;
            }
            busy[l] = held[l] != IDLE && lane[l].req == REQ_EVAL ? &lane[l] : NULL;
        }
        lanes_step(&b, busy);
        for (l = 0; l < L; ++l)
            if (busy[l]) job_serve_to_lanes(busy[l]);
    }
}
#endif

int pcc_ik_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *p_d, const pcc_real *R_d, pcc_real *u_out, pcc_info *info) {
    int k, worst = PCC_OK;
    if (count < 0 || !p_d || !u_out || !info) return PCC_ERR_ARGUMENT;
#if PCC_WITH_LANES
    if (count > 1 && m && s && w && R_d && s->algorithm != PCC_ALG_PAPER)
        return ik_batch_lanes(m, s, count, p_d, R_d, u_out, info);
#endif
    for (k = 0; k < count; ++k)
        worst = worse(worst, pcc_ik_solve(m, s, w, p_d + 3 * k, R_d ? R_d + 9 * k : NULL, NULL, u_out + NU * k, info + k));
    return worst;
}

/* ---- FK -------------------------------------------------------------------------------------- */

/* u2 with R(u2)^T a = b for unit a, b (eq. (6) in closed form; see pcckit.runtime.fk), and
 * g = R(u2)^T a by Rodrigues' formula (eq. (1): axis k = (-u_y, u_x, 0) / alpha). */
static void closed_form_section(const pcc_real *a, const pcc_real *b, pcc_real *u2, pcc_real *g) {
    pcc_real wx = b[0] - a[0], wy = b[1] - a[1], n = P_SQRT(wx * wx + wy * wy);
    pcc_real cc, sc, ax, bx, X, Y, h, alpha, cos_a, sin_a, k[3], kxa[3], ka;
    int j;
    if (n == PCC_R(0.0)) { u2[0] = u2[1] = PCC_R(0.0); copy(g, a, 3); return; }
    cc = wx / n;
    sc = wy / n;
    ax = cc * a[0] + sc * a[1];
    bx = cc * b[0] + sc * b[1];
    X = b[2] * a[2] + bx * ax;
    Y = b[2] * ax - bx * a[2];
    h = P_SQRT(X * X + Y * Y);
    alpha = P_ATAN2(Y, X);
    u2[0] = alpha * cc;
    u2[1] = alpha * sc;
    cos_a = h > PCC_R(0.0) ? X / h : PCC_R(1.0);
    sin_a = h > PCC_R(0.0) ? Y / h : PCC_R(0.0);
    k[0] = -sc; k[1] = cc; k[2] = PCC_R(0.0);
    kxa[0] = k[1] * a[2];
    kxa[1] = -k[0] * a[2];
    kxa[2] = k[0] * a[1] - k[1] * a[0];
    ka = k[0] * a[0] + k[1] * a[1];
    for (j = 0; j < 3; ++j) g[j] = a[j] * cos_a - kxa[j] * sin_a + (PCC_R(1.0) - cos_a) * ka * k[j];
}

/* angle between a and b (robust at all angles; series for nearly equal vectors) */
static pcc_real vector_angle(const pcc_real *a, const pcc_real *b) {
    pcc_real d[3], s[3], t;
    int i;
    for (i = 0; i < 3; ++i) { d[i] = a[i] - b[i]; s[i] = a[i] + b[i]; }
    t = dot(s, s, 3);
    if (t > PCC_R(0.0)) {
        t = P_SQRT(dot(d, d, 3) / t);
        if (t < PCC_R(1e-4)) return PCC_R(2.0) * t * (PCC_R(1.0) - t * t / PCC_R(3.0)); /* 2 atan t */
    }
    return PCC_R(2.0) * P_ATAN2(P_SQRT(dot(d, d, 3)), P_SQRT(dot(s, s, 3)));
}

#if PCC_IMU_MOUNTED
static const pcc_real imu_mounting[9 * NS] = PCC_IMU_MOUNTING;
#endif
/* the unit vector against gravity in the base frame: the recursion g_i = R_i^T g_{i-1} starts at it */
static const pcc_real up[3] = PCC_UP;

/* unit gravity direction in section i's end-disk frame from its IMU's roll and pitch: the third
 * row of eq. (3), turned by the IMU's mounting (g_disk = M g_imu) */
static void gravity_of(const pcc_real *roll_pitch, int i, pcc_real *g) {
    pcc_real r = roll_pitch[0], p = roll_pitch[1];
#if PCC_IMU_MOUNTED
    const pcc_real *M = imu_mounting + 9 * i;
    pcc_real gi[3];
    int j;
    gi[0] = -P_SIN(p);
    gi[1] = P_COS(p) * P_SIN(r);
    gi[2] = P_COS(p) * P_COS(r);
    for (j = 0; j < 3; ++j) g[j] = M[3 * j] * gi[0] + M[3 * j + 1] * gi[1] + M[3 * j + 2] * gi[2];
#else
    (void)i;
    g[0] = -P_SIN(p);
    g[1] = P_COS(p) * P_SIN(r);
    g[2] = P_COS(p) * P_COS(r);
#endif
}

int pcc_fk_solve_readings(const pcc_model *m, const pcc_settings *s, pcc_work *w, int n_readings,
                          const pcc_real *imu, pcc_real *u_out, pcc_info *info) {
    pcc_real *gm = w ? w->target : NULL, gp[3], R[9], gfit[3 * NS], gk[3];
    int i, j, k, st, it = 0, fitted = 0;
    if (!m || !s || !w || !imu || !u_out || !info || n_readings < 1 || s->fk_max_iter < 0 || s->paper_max_iter < 0)
        return PCC_ERR_ARGUMENT;
    info->status = PCC_ERR_INPUT;
    info->iterations = info->restarts = info->beyond_bounds = 0;
    info->position_error = info->orientation_error = info->residual = info->stationarity = PCC_R(0.0);
    zero(u_out, NU);
    if (!in_range(imu, 2 * NS * n_readings)) return PCC_ERR_INPUT;
    zero(gm, 3 * NS);
    for (k = 0; k < n_readings; ++k) /* the mean gravity direction of every disk */
        for (i = 0; i < NS; ++i) {
            gravity_of(imu + 2 * NS * k + 2 * i, i, gk);
            for (j = 0; j < 3; ++j) gm[3 * i + j] += gk[j];
        }
    if (n_readings > 1)
        for (i = 0; i < NS; ++i) {
            pcc_real n = P_SQRT(dot(gm + 3 * i, gm + 3 * i, 3));
            if (!(n > PCC_R(1e-6) * (pcc_real)n_readings)) return PCC_ERR_INPUT; /* readings cancel out */
            for (j = 0; j < 3; ++j) gm[3 * i + j] /= n;
        }
    if (s->algorithm == PCC_ALG_PAPER && !PCC_WITH_PAPER) return PCC_ERR_ARGUMENT;
    if (s->algorithm == PCC_ALG_PAPER) {
        pcc_real *zeta = w->u_trial, r3[3], J3[6];
        zero(zeta, NU);
        for (k = 1; k <= s->paper_max_iter; ++k) {
            pcc_real worst = PCC_R(0.0);
            copy(gp, up, 3);
            for (i = 0; i < NS; ++i) {
                pcc_real nr, ui[2], g2[3];
                if (call(w, F_FK_PAPER, zeta + 2 * i, gp, gm + 3 * i, r3, J3)) return PCC_ERR_EVAL;
                zeta[2 * i] -= PAPER_EPS * dot(J3, r3, 3);
                zeta[2 * i + 1] -= PAPER_EPS * dot(J3 + 3, r3, 3);
                nr = P_SQRT(dot(r3, r3, 3));
                if (nr > worst) worst = nr;
                ui[0] = zeta[2 * i] * P_SIN(zeta[2 * i + 1]);
                ui[1] = zeta[2 * i] * P_COS(zeta[2 * i + 1]);
                if (call(w, F_ROT, ui, NULL, NULL, R, NULL)) return PCC_ERR_EVAL;
                for (j = 0; j < 3; ++j) g2[j] = R[3 * j] * gp[0] + R[3 * j + 1] * gp[1] + R[3 * j + 2] * gp[2];
                copy(gp, g2, 3);
            }
            it = k;
            if (worst <= s->fk_tol) break;
        }
        for (i = 0; i < NS; ++i) {
            w->u[2 * i] = zeta[2 * i] * P_SIN(zeta[2 * i + 1]);
            w->u[2 * i + 1] = zeta[2 * i] * P_COS(zeta[2 * i + 1]);
        }
    } else {
        lm_problem prob;
        pcc_real res2 = PCC_R(0.0);
        copy(gp, up, 3);
        for (i = 0; i < NS; ++i) { /* g_i = R_i^T g_{i-1} */
            closed_form_section(gp, gm + 3 * i, w->u + 2 * i, gfit + 3 * i);
            copy(gp, gfit + 3 * i, 3);
            for (j = 0; j < 3; ++j) res2 += (gfit[3 * i + j] - gm[3 * i + j]) * (gfit[3 * i + j] - gm[3 * i + j]);
        }
        fitted = P_SQRT(res2) <= s->fk_tol; /* exact: no refinement needed */
        if (!fitted) {
            prob.mode = MODE_FK;
            prob.bounded = 0;
            prob.scaled = 0;
            prob.abandon = 0;
            prob.ptol = prob.otol = PCC_R(0.0);
            prob.rtol = s->fk_tol;
            prob.lambda_init = FK_LAMBDA;
            st = lm(m, w, &prob, s->fk_max_iter, &it);
            if (st == LM_ERROR) return PCC_ERR_EVAL;
        }
    }
    if (!fitted && call(w, F_IMU, w->u, NULL, NULL, gfit, NULL)) return PCC_ERR_EVAL;
    for (i = 0; i < NS; ++i) {
        pcc_real a = vector_angle(gfit + 3 * i, gm + 3 * i), alpha;
        if (a > info->orientation_error) info->orientation_error = a;
        alpha = P_SQRT(w->u[2 * i] * w->u[2 * i] + w->u[2 * i + 1] * w->u[2 * i + 1]);
        if (alpha > m->max_bending[i] * (PCC_R(1.0) + PCC_BOUND_SLACK)) ++info->beyond_bounds;
    }
    for (i = 0; i < 3 * NS; ++i) gm[i] -= gfit[i]; /* fit error of the mean direction */
    info->residual = P_SQRT(dot(gm, gm, 3 * NS));
    st = info->residual <= (s->algorithm == PCC_ALG_PAPER ? PCC_R(10.0) : PCC_R(1.0)) * s->fk_tol;
    if (n_readings > 1) { /* the residual over every reading, |g(u) - g_k| stacked */
        info->residual = PCC_R(0.0);
        for (k = 0; k < n_readings; ++k)
            for (i = 0; i < NS; ++i) {
                gravity_of(imu + 2 * NS * k + 2 * i, i, gk);
                for (j = 0; j < 3; ++j) info->residual += (gfit[3 * i + j] - gk[j]) * (gfit[3 * i + j] - gk[j]);
            }
        info->residual = P_SQRT(info->residual);
    }
    info->iterations = it;
    if (!all_finite(w->u, NU) || !all_finite(&info->residual, 1) || !all_finite(&info->orientation_error, 1)) {
        info->orientation_error = info->residual = PCC_R(0.0);
        info->beyond_bounds = 0;
        return info->status = PCC_ERR_EVAL;
    }
    copy(u_out, w->u, NU);
    info->status = st && !info->beyond_bounds ? PCC_OK : PCC_NOT_CONVERGED;
    return info->status;
}

int pcc_fk_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *imu,
                 pcc_real *u_out, pcc_info *info) {
    return pcc_fk_solve_readings(m, s, w, 1, imu, u_out, info);
}

int pcc_fk_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *imu, pcc_real *u_out, pcc_info *info) {
    int k, worst = PCC_OK;
    if (count < 0 || !imu || !u_out || !info) return PCC_ERR_ARGUMENT;
    for (k = 0; k < count; ++k) {
        int st = pcc_fk_solve(m, s, w, imu + 2 * NS * k, u_out + NU * k, info + k);
        if (st < 0 && (worst >= 0 || st < worst)) worst = st;
        if (st > 0 && worst == PCC_OK) worst = st;
    }
    return worst;
}

/* ---- maps ------------------------------------------------------------------------------------ */

int pcc_tip_pose(pcc_work *w, const pcc_real *u, pcc_real *p, pcc_real *R) {
    if (!w || !u || !p || !R) return PCC_ERR_ARGUMENT;
    if (!all_finite(u, NU)) { zero(p, 3); zero(R, 9); return PCC_ERR_INPUT; }
    return call(w, F_TIP, u, NULL, NULL, p, R);
}

int pcc_tendon_lengths(pcc_work *w, const pcc_real *u, pcc_real *lengths) {
    if (!w || !u || !lengths) return PCC_ERR_ARGUMENT;
    if (!all_finite(u, NU)) { zero(lengths, PCC_N_TENDONS); return PCC_ERR_INPUT; }
    return call(w, F_TENDON, u, NULL, NULL, lengths, NULL);
}

void pcc_pose_errors_batch(int count, const pcc_real *p, const pcc_real *R, const pcc_real *p_d, const pcc_real *R_d,
                           pcc_real *perr, pcc_real *oerr) {
    int k, i;
    if (count < 0 || !p || !p_d || !perr || (R_d && (!R || !oerr))) return;
    for (k = 0; k < count; ++k) {
        pcc_real sp = PCC_R(0.0), sr = PCC_R(0.0), d;
        for (i = 0; i < 3; ++i) {
            d = p[3 * k + i] - p_d[3 * k + i];
            sp += d * d;
        }
        perr[k] = P_SQRT(sp);
        if (!R_d) continue;
        for (i = 0; i < 9; ++i) {
            d = R[9 * k + i] - R_d[9 * k + i];
            sr += d * d;
        }
        oerr[k] = chord_angle(P_SQRT(sr) / (PCC_R(2.0) * P_SQRT(PCC_R(2.0))));
    }
}

void pcc_quaternions_to_rotations(int count, const pcc_real *q, pcc_real *R) {
    int k;
    if (count < 0 || !q || !R) return;
    for (k = 0; k < count; ++k, q += 4, R += 9) {
        pcc_real n = P_SQRT(((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3]);
        pcc_real w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
        R[0] = PCC_R(1.0) - PCC_R(2.0) * (y * y + z * z);
        R[1] = PCC_R(2.0) * (x * y + w * z);
        R[2] = PCC_R(2.0) * (x * z - w * y);
        R[3] = PCC_R(2.0) * (x * y - w * z);
        R[4] = PCC_R(1.0) - PCC_R(2.0) * (x * x + z * z);
        R[5] = PCC_R(2.0) * (y * z + w * x);
        R[6] = PCC_R(2.0) * (x * z + w * y);
        R[7] = PCC_R(2.0) * (y * z - w * x);
        R[8] = PCC_R(1.0) - PCC_R(2.0) * (x * x + y * y);
    }
}

int pcc_maps_batch(pcc_work *w, int count, const pcc_real *u, pcc_real *p, pcc_real *R, pcc_real *lengths) {
    int k, worst = PCC_OK;
    if (!w || count < 0 || !u || !p || !R || !lengths) return PCC_ERR_ARGUMENT;
    for (k = 0; k < count; ++k) {
        int st = pcc_tip_pose(w, u + NU * k, p + 3 * k, R + 9 * k);
        if (!st) st = pcc_tendon_lengths(w, u + NU * k, lengths + PCC_N_TENDONS * k);
        if (st < worst) worst = st;
    }
    return worst;
}
