/* The C runtime's internal header: what its units share (see pcckit.c for the units).
 *
 * The units are compiled as one translation unit, pcckit.c, which defines PCC_UNITY before it
 * includes them: their shared functions are then static, so the compiler sees the whole solver at
 * once, as the firmware's instruction counts assume. Each unit also compiles on its own (the test
 * run builds them so, under -Werror), its shared functions then external. Not an API: pcckit.h is. */
#ifndef PCC_INTERNAL_H
#define PCC_INTERNAL_H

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
/* PCC_WITH_FKF=0 leaves out the FK filter (pcc_fkf.c); imu_attitude, which it and the controllers
 * use, is then left out too unless PCC_WITH_CONTROL=1. */
#ifndef PCC_WITH_FKF
#define PCC_WITH_FKF 1
#endif
#if PCC_WITH_CONTROL || PCC_WITH_FKF
#define ATTITUDE_FN(f) f
#else
#define ATTITUDE_FN(f) NULL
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
/* PCC_WITH_ESTIMATOR=1 (with pcc_estimator_<precision>.c compiled in; the CMake and Python builds
 * set it) builds the shape's EKF (pcc_est.c); without it, pcc_est_* return PCC_ERR_ARGUMENT. */
#ifndef PCC_WITH_ESTIMATOR
#define PCC_WITH_ESTIMATOR 0
#endif
#if PCC_WITH_ESTIMATOR
#ifdef PCC_FLOAT
#include "pcc_estimator_float.h"
#else
#include "pcc_estimator_double.h"
#endif
#define EST_FN(f) f
#else
#define EST_FN(f) NULL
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

#ifdef PCC_UNITY
#define PCC_INTERNAL static
#else
#define PCC_INTERNAL
#endif

enum {
    F_FK = PCC_FN_FK_RESIDUAL, F_FK_PAPER = PCC_FN_FK_SECTION_PAPER, F_IK_POSE = PCC_FN_IK_POSE_RESIDUAL,
    F_IK_POS = PCC_FN_IK_POSITION_RESIDUAL, F_IK_PAPER = PCC_FN_IK_PAPER, F_TIP = PCC_FN_TIP_POSE,
    F_IMU = PCC_FN_IMU_GRAVITY, F_TENDON = PCC_FN_TENDON_LENGTHS, F_ROT = PCC_FN_SECTION_ROTATION,
    F_IK_NORMAL = PCC_FN_IK_POSE_NORMAL, F_IK_ACCEL = PCC_FN_IK_POSE_ACCEL, F_EST = PCC_FN_ESTIMATOR_MEASUREMENT,
    F_EST_TIP = PCC_FN_ESTIMATOR_TIP, F_ATT = PCC_FN_IMU_ATTITUDE, F_COUNT = PCC_FN_COUNT
};

enum { MODE_FK, MODE_POSE, MODE_POS, MODE_POS_REG };
enum { LM_DONE, LM_STALLED, LM_MAX_ITER, LM_ERROR };

typedef struct {
    int mode, bounded, scaled; /* scaled: damping lambda = mu |r| (IK), else lambda = mu (FK) */
    int abandon;               /* give up a run in a wrong basin (lm_goes_on) for the next start */
    pcc_real ptol, otol, rtol; /* scaled position, orientation, plain residual tolerances */
    pcc_real lambda_init;
} lm_problem;

/* One LM run, stepped by the functions below: lm() (the FK's runs) and the IK jobs (ik_job, which
 * pcc_ik_solve and the batch's lanes serve) drive the same steps. Its pointers are a pcc_work's
 * buffers (lm_start); the current and trial (r, A, g) swap on acceptance (lm_settle). */
typedef struct {
    pcc_real *u, *u_trial, *du;
    pcc_real *r, *A, *g, *rt, *At, *gt;
    pcc_real lam, cost;
    int it, max_iter, status;
} lm_run;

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

/* pcc_core.c */
PCC_INTERNAL int call3(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2, pcc_real *r0, pcc_real *r1, pcc_real *r2);
PCC_INTERNAL int call(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2, pcc_real *r0, pcc_real *r1);
PCC_INTERNAL void project(const pcc_model *m, pcc_real *u);

/* pcc_lm.c */
PCC_INTERNAL int n_rows(int mode);
PCC_INTERNAL int evaluate(pcc_work *w, int mode, const pcc_real *u, pcc_real *r, pcc_real *A, pcc_real *g);
PCC_INTERNAL void lm_start(lm_run *s, pcc_work *w, const lm_problem *p, int max_iter);
PCC_INTERNAL int bound_normal(const pcc_model *m, const pcc_real *u, int i, pcc_real *n0, pcc_real *n1);
PCC_INTERNAL int lm_goes_on(const pcc_model *m, const lm_problem *p, lm_run *s);
PCC_INTERNAL pcc_real lm_lambda(const lm_problem *p, const lm_run *s);
PCC_INTERNAL int lm_singular(lm_run *s);
PCC_INTERNAL void lm_trial(const pcc_model *m, const lm_problem *p, lm_run *s);
PCC_INTERNAL void lm_settle(const lm_run *s, pcc_work *w, int nr);
PCC_INTERNAL int lm_take(const lm_problem *p, lm_run *s);
PCC_INTERNAL int lm(const pcc_model *m, pcc_work *w, const lm_problem *p, int max_iter, int *iters);

/* pcc_ik.c */
PCC_INTERNAL pcc_real chord_angle(pcc_real d);
PCC_INTERNAL int finish_ik(const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only, const pcc_real *u, int have_r, pcc_real *u_out, pcc_info *info);
PCC_INTERNAL int ik_prepare(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d, const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info);
PCC_INTERNAL void job_done(ik_job *j, int status);
PCC_INTERNAL const pcc_real *restart_start(const pcc_model *m, pcc_work *w, int pos_only, int k);
PCC_INTERNAL void job_run_attempt(ik_job *j, int k);
PCC_INTERNAL void job_attempt(ik_job *j);
PCC_INTERNAL void job_run_ended(ik_job *j);
PCC_INTERNAL int job_extension(const ik_job *j);
PCC_INTERNAL void job_extend(ik_job *j, int more);
PCC_INTERNAL void job_step_from_iterate(ik_job *j);
PCC_INTERNAL void job_evaluated(ik_job *j, int ok);
PCC_INTERNAL void job_solved(ik_job *j, int definite);
PCC_INTERNAL void job_start(ik_job *j, const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only, pcc_real *u_out, pcc_info *info);
PCC_INTERNAL void job_serve(ik_job *j);

/* pcc_ik_lanes.c */
#if PCC_WITH_LANES
PCC_INTERNAL void job_restarts_in_lanes(ik_job *j, int extend);
#endif

#endif /* PCC_INTERNAL_H */
