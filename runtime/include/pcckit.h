/*
 * pcckit C runtime: FK and IK solvers for one generated robot model.
 *
 * Compile runtime/src/pcckit.c together with one generated model folder (pcc_model.h and
 * pcc_functions_<precision>.c on the include path); define PCC_FLOAT for single precision.
 *
 * Style: a const model (pcc_model), caller-owned work memory of compile-time size (pcc_work),
 * settings (pcc_settings), and an info struct per solve (pcc_info). No dynamic memory, no
 * recursion, bounded iteration counts. The solvers keep no global mutable state: every call
 * touches only its arguments, so calls with distinct pcc_work may run in parallel threads (the
 * OSQP controller in pcc_control.h is the exception: its workspace is one static object). Every
 * entry point returns a status code; NaN, infinite or out-of-range input (|x| > PCC_INPUT_LIMIT)
 * returns PCC_ERR_INPUT and writes zeros, never NaN.
 *
 * Configurations are stacked bending vectors u_i = alpha_i (sin beta_i, cos beta_i), i = 1..N;
 * pcc_to_alpha_beta converts to (alpha >= 0, beta). Rotations are 3x3 column-major.
 */
#ifndef PCCKIT_H
#define PCCKIT_H

#ifdef PCC_FLOAT
typedef float pcc_real;
#define PCC_R(x) x##f
#else
typedef double pcc_real;
#define PCC_R(x) x
#endif

#include "pcc_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* largest residual: FK 3N rows, 6-DOF IK 12 rows, regularised position IK 3 + 2N rows */
#define PCC_MAX2(a, b) ((a) > (b) ? (a) : (b))
#define PCC_NR PCC_MAX2(PCC_MAX2(3 * PCC_N_SECTIONS, 12), 3 + PCC_NU)
/* solver target: p_d (3) and R_d (9), or the measured gravity directions (3N) */
#define PCC_NT PCC_MAX2(12, 3 * PCC_N_SECTIONS)

enum pcc_status {
    PCC_OK = 0,              /* converged: the tolerances met, checked on the returned configuration */
    PCC_NOT_CONVERGED = 1,   /* best result written, tolerance not met and (IK) not a stationary point:
                                the budget ran out, or FK beyond the bending bounds */
    PCC_NEAREST = 2,         /* IK: tolerance not met, but the result is a stationary point of the pose
                                error within the bounds (info->stationarity at most PCC_LM_STATIONARY_TOL,
                                or the gradient at rounding level): the nearest reachable pose found,
                                e.g. for a target just off the reachable set */
    PCC_ERR_INPUT = -1,      /* NaN, infinity or zero-length quaternion in the input */
    PCC_ERR_ARGUMENT = -2,   /* NULL pointer or invalid settings */
    PCC_ERR_EVAL = -3        /* a generated function failed */
};

enum pcc_algorithm {
    PCC_ALG_DEFAULT = 0,     /* FK: closed form + Gauss-Newton; IK: bounded LM with restarts */
    PCC_ALG_PAPER = 1        /* the paper's Algorithm 1 (FK) / Algorithm 2 (IK) gradient descent */
};

typedef struct {
    int n_sections, nu, n_tendons, n_starts;
    pcc_real total_length;                       /* m; divides position errors in the IK residual */
    pcc_real section_length[PCC_N_SECTIONS];     /* m */
    pcc_real max_bending[PCC_N_SECTIONS];        /* rad */
    pcc_real starts[PCC_N_STARTS][PCC_NU];       /* IK start table */
    pcc_real start_lead[PCC_RANK_LEAD][PCC_N_STARTS];      /* its tip poses' features (p / L, vec(R) / sqrt 2) in the */
    pcc_real start_rest[PCC_N_STARTS][12 - PCC_RANK_LEAD]; /* ranking's order: the first feature-major, the rest start-major */
} pcc_model;

typedef struct {
    int algorithm;              /* enum pcc_algorithm */
    int max_iter;               /* LM trial steps per attempt */
    int max_restarts;           /* IK restarts from the start table, nearest tip pose first */
    int paper_max_iter;         /* gradient-descent iterations for PCC_ALG_PAPER */
    int fk_max_iter;            /* FK: LM trial steps after the closed form (inconsistent readings) */
    int max_total_iter;         /* IK: cap on trial steps over all attempts, 0 = none; when it is hit the
                                   best configuration so far is returned (PCC_NOT_CONVERGED unless it
                                   meets the tolerances): a bound on one solve's time, e.g. per tick */
    pcc_real position_tol;      /* m */
    pcc_real orientation_tol;   /* rad */
    pcc_real fk_tol;            /* FK residual norm */
    pcc_real lambda_init;       /* IK: initial mu of the LM damping lambda = mu |r|; ~1e-3 for warm starts */
} pcc_settings;

typedef struct {
    int status;                 /* enum pcc_status */
    int iterations;
    int restarts;
    pcc_real position_error;    /* IK: m; FK: 0 */
    pcc_real orientation_error; /* IK: rad (0 for position-only); FK: worst disk tilt error, rad */
    pcc_real residual;          /* IK: |r| of eq. (10) weighted; FK: |g(u) - g_k| over all readings */
    int beyond_bounds;          /* FK: sections with alpha_i > max_bending_i (then not PCC_OK) */
    pcc_real stationarity;      /* IK, when not PCC_OK: |P(J^T r)| / (|J|_F |r|), P dropping the parts of
                                   the gradient that an active bending bound blocks; 0 at a stationary
                                   point, up to 1. FK: 0 */
} pcc_info;

typedef struct {
    pcc_real u[PCC_NU], u_trial[PCC_NU], best[PCC_NU], anchor[PCC_NU];
    pcc_real r[PCC_NR], r_trial[PCC_NR];
    pcc_real J[PCC_NR * PCC_NU];                    /* residual Jacobian (scratch) */
    pcc_real A[PCC_NU * PCC_NU], A_trial[PCC_NU * PCC_NU]; /* normal matrix J^T J */
    pcc_real g[PCC_NU], g_trial[PCC_NU], du[PCC_NU]; /* gradient J^T r, step */
    pcc_real Jp[3 * PCC_NU];    /* position Jacobian of the regularised position IK */
    pcc_real target[PCC_NT];    /* p_d (3) then R_d (9, column-major), or g_meas (3N) */
    pcc_real tmp[PCC_NT];
    pcc_real start_cost[PCC_N_STARTS]; /* IK: |r|^2 at each start-table row (restart order): the
                                          position rows' part until start_state says complete */
    unsigned char start_state[PCC_N_STARTS]; /* 0 position part, 1 complete, 2 used */
    const pcc_real *arg[PCC_SZ_ARG];
    pcc_real *res[PCC_SZ_RES];
    int iw[PCC_SZ_IW];
    pcc_real w[PCC_SZ_W];
} pcc_work;

/* The generated model (constants from pcc_model.h). */
const pcc_model *pcc_default_model(void);
void pcc_default_settings(pcc_settings *settings);
unsigned long pcc_work_size(void);   /* sizeof(pcc_work), for bindings */
const char *pcc_model_name(void);
const char *pcc_model_hash(void);    /* PCC_MODEL_SHA256: sha256 of the model's canonical content */
pcc_real pcc_input_limit(void);      /* PCC_INPUT_LIMIT */
int pcc_real_size(void);             /* sizeof(pcc_real) */
/* sizeof of the public structs, for bindings that check their layout at load: index 0
 * pcc_settings, 1 pcc_info, 2 pcc_work, 3 pcc_pid_gains, 4 pcc_pid_state, 5 pcc_qp_settings,
 * 6 pcc_qp_state (0 when built without them), 7 pcc_est_settings, 8 pcc_est_state, 9 pcc_fkf_settings,
 * 10 pcc_fkf_state; -1 past the end. */
long pcc_struct_size(int index);

/* IK to a tip position p_d[3] and rotation R_d[9] (column-major), or position only when R_d is
 * NULL. u0[NU] is the start (NULL = straight); u_out[NU] receives the configuration. Built with
 * PCC_WITH_LANES=1, a 6-DOF solve that needs two restarts or more (0.3 % of random targets), or
 * a long first attempt, runs its further restarts PCC_LANES at a time, with the results of taking
 * them one by one; unless s->max_total_iter is set. That path keeps PCC_LANES pcc_work on the
 * stack (about 42 KB in double). */
int pcc_ik_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d,
                 const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info);

/* IK on count targets: p_d[3 count], R_d[9 count] or NULL, u_out[NU count], info[count]; each
 * from the straight start, with the result pcc_ik_solve gives it, bit for bit. Returns PCC_OK when
 * all converged, else the worst status. Built with PCC_WITH_LANES=1 (CMake and the Python
 * bindings do), two or more 6-DOF targets are solved PCC_LANES at a time: their evaluations and
 * damped solves in the lanes of one vector (pcc_lanes_<precision>.c). That path keeps PCC_LANES
 * pcc_work on the stack (about 35 KB in double) and leaves w unused. */
int pcc_ik_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *p_d, const pcc_real *R_d, pcc_real *u_out, pcc_info *info);

/* FK from roll and pitch of every end disk, imu[2N] = (roll_1, pitch_1, ...), rad. PCC_OK means
 * the fitted disk tilts reproduce the readings within s->fk_tol and every alpha_i is within its
 * max_bending; a fit beyond the bounds is returned with PCC_NOT_CONVERGED and info->beyond_bounds. */
int pcc_fk_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *imu,
                 pcc_real *u_out, pcc_info *info);
/* FK fitted jointly to n_readings readings imu[2N n_readings] of one configuration (least squares
 * over all of them: the fit of each disk's mean gravity direction). PCC_OK means that mean is fit
 * within s->fk_tol; info->residual is the spread over all readings. n_readings >= 1. */
int pcc_fk_solve_readings(const pcc_model *m, const pcc_settings *s, pcc_work *w, int n_readings,
                          const pcc_real *imu, pcc_real *u_out, pcc_info *info);
int pcc_fk_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *imu, pcc_real *u_out, pcc_info *info);

/* Maps of a configuration u[NU]. */
int pcc_tip_pose(pcc_work *w, const pcc_real *u, pcc_real *p, pcc_real *R);
int pcc_tendon_lengths(pcc_work *w, const pcc_real *u, pcc_real *lengths);
int pcc_to_alpha_beta(const pcc_real *u, pcc_real *alpha_beta);
/* Tip pose and tendon lengths of count configurations u[NU count]: p[3 count], R[9 count]
 * (column-major), lengths[PCC_N_TENDONS count]. Returns the worst status. */
int pcc_maps_batch(pcc_work *w, int count, const pcc_real *u, pcc_real *p, pcc_real *R, pcc_real *lengths);
/* Errors of count tip poses p[3 count], R[9 count] against targets p_d, R_d (both column-major;
 * R_d NULL: positions only, oerr unused): perr = |p - p_d| and oerr = the angle of R_d^T R,
 * 2 asin(|R - R_d|_F / (2 sqrt 2)), accurate for small angles. The batch bindings recompute the
 * reported errors with it from pcc_maps_batch's poses. */
void pcc_pose_errors_batch(int count, const pcc_real *p, const pcc_real *R, const pcc_real *p_d, const pcc_real *R_d,
                           pcc_real *perr, pcc_real *oerr);
/* Rotations R[9 count] (column-major) of count quaternions q[4 count] (w, x, y, z), normalised:
 * the operations of pcckit.symbolic.rotations.quaternions_to_rotations, in its order. */
void pcc_quaternions_to_rotations(int count, const pcc_real *q, pcc_real *R);

/* The generated functions (pcckit.codegen.generate.C_FUNCTIONS, in this order). */
enum pcc_function {
    PCC_FN_FK_RESIDUAL, PCC_FN_FK_SECTION_PAPER, PCC_FN_IK_POSE_RESIDUAL, PCC_FN_IK_POSITION_RESIDUAL,
    PCC_FN_IK_PAPER, PCC_FN_TIP_POSE, PCC_FN_IMU_GRAVITY, PCC_FN_TENDON_LENGTHS, PCC_FN_SECTION_ROTATION,
    PCC_FN_IK_POSE_NORMAL, PCC_FN_IMU_ATTITUDE, PCC_FN_QP_DATA, PCC_FN_QP_DENSE, PCC_FN_IK_POSE_ACCEL,
    PCC_FN_ESTIMATOR_MEASUREMENT, PCC_FN_ESTIMATOR_TIP, PCC_FN_COUNT
};

/* ---- the shape's iterated EKF (pcc_est.c; pcckit.solvers.estimate in Python, step for step) ----
 * State x = [u (2N), du (2N), gyroscope biases (3N), tendon tensions (M)] with its covariance P;
 * readings per period: N accelerometers and N gyroscopes (3 each, in the IMUs' frames) and M
 * encoder lengths. The update is Gauss-Newton on the maximum a posteriori state, at most
 * max_iterations relinearisations: PCC_OK once a step is below step_tol (in standard deviations of
 * the prediction, entry by entry), PCC_NOT_CONVERGED at
 * the limit (the last iterate kept). PCC_ERR_INPUT for a non-finite reading or dt outside
 * (0, 1] s, and the state is left as it was; PCC_ERR_EVAL when the innovation covariance is not
 * positive definite (the state too is left). Settings default to the model file's (pcc_model.h
 * PCC_EST_*). The state struct holds the filter's scratch too: one struct per filter, and calls
 * on distinct structs and pcc_work may run in parallel. */
typedef struct {
    pcc_real accel_noise, gyro_noise, encoder_noise, statics_noise; /* m/s^2, rad/s, m, N m */
    pcc_real acceleration_density, bias_walk, tension_walk;        /* process noise densities */
    pcc_real initial_bias, initial_rate, initial_config, initial_tension; /* prior standard deviations */
    int use_tendons;                                                /* the encoders and the statics */
    int max_iterations;
    pcc_real step_tol;
} pcc_est_settings;

typedef struct {
    pcc_real x[PCC_EST_NX];
    pcc_real P[PCC_EST_NX * PCC_EST_NX];          /* column-major (symmetric) */
    pcc_real encoder_zero[PCC_N_TENDONS];         /* model tendon length = encoder reading + zero */
    int iterations, status;                       /* the last step's */
    /* scratch */
    pcc_real x_prior[PCC_EST_NX], x_new[PCC_EST_NX], P_prior[PCC_EST_NX * PCC_EST_NX];
    pcc_real z[PCC_EST_NZ], h[PCC_EST_NZ], H_all[PCC_EST_NZ * PCC_EST_NX], H[PCC_EST_NZ * PCC_EST_NX];
    pcc_real S[PCC_EST_NZ * PCC_EST_NZ], K[PCC_EST_NX * PCC_EST_NZ], PHt[PCC_EST_NX * PCC_EST_NZ];
    pcc_real A[PCC_EST_NX * PCC_EST_NX], B[PCC_EST_NX * PCC_EST_NX], r[PCC_EST_NZ], var[PCC_EST_NZ];
    int rows[PCC_EST_NZ];
} pcc_est_state;

void pcc_est_default_settings(pcc_est_settings *s);
/* the prior: u = u0 (NULL: straight), zero rate and biases, the tensions at the pretension */
int pcc_est_init(const pcc_est_settings *s, pcc_est_state *st, const pcc_real *u0);
/* the encoders' zero from readings at rest at u (every tendon at the pretension) */
int pcc_est_home(pcc_work *w, pcc_est_state *st, const pcc_real *u, const pcc_real *encoders);
/* one period of dt seconds (dt <= 0: the control period PCC_CONTROL_DT); encoders may be NULL
 * when s->use_tendons is 0. tip_position[3] and tip_covariance[9] (column-major) may be NULL. */
int pcc_est_step(const pcc_est_settings *s, pcc_est_state *st, pcc_work *w, const pcc_real *accel,
                 const pcc_real *gyro, const pcc_real *encoders, pcc_real dt, pcc_real *tip_position,
                 pcc_real *tip_covariance);

/* ---- the FK filter (pcc_fkf.c; pcckit.solvers.fk_filter in Python): a Kalman filter of the
 * configuration and its rate on FK's solutions, small enough for the firmware's 1 kHz tick ----
 * State x = [u (2N), du (2N)] with its covariance P; process: constant rate driven by white
 * configuration acceleration (acceleration_density). Each tick's measurement is FK's solution
 * u_fk of the IMUs' roll and pitch, with the covariance those readings give it to first order:
 * attitude_noise^2 (A^T A)^-1, A the Jacobian of the roll and pitch at u_fk (imu_attitude). The
 * update is the Kalman filter's for this linear measurement; the covariance P - K S K^T, kept
 * symmetric. u_fk = NULL predicts only (a tick whose FK failed). PCC_ERR_INPUT for a non-finite
 * u_fk or dt outside (0, 1] s and PCC_ERR_EVAL when a covariance is not positive definite; the
 * state is then left as it was. Built without imu_attitude (PCC_WITH_FKF=0 and
 * PCC_WITH_CONTROL=0), a step with u_fk is PCC_ERR_ARGUMENT. */
typedef struct {
    pcc_real attitude_noise;       /* rad: each roll and pitch reading's standard deviation */
    pcc_real acceleration_density; /* (rad/s^2)^2/Hz */
    pcc_real initial_config, initial_rate; /* prior standard deviations, rad and rad/s */
} pcc_fkf_settings;

typedef struct {
    pcc_real x[2 * PCC_NU];
    pcc_real P[4 * PCC_NU * PCC_NU]; /* column-major (symmetric) */
    int status;                      /* the last step's */
    /* scratch */
    pcc_real q[PCC_NU], A[PCC_NU * PCC_NU], G[PCC_NU * PCC_NU], S[PCC_NU * PCC_NU], K[2 * PCC_NU * PCC_NU];
    pcc_real x_keep[2 * PCC_NU], P_keep[4 * PCC_NU * PCC_NU];
} pcc_fkf_state;

void pcc_fkf_default_settings(pcc_fkf_settings *s);
/* the prior: u = u0 (NULL: straight), zero rate */
int pcc_fkf_init(const pcc_fkf_settings *s, pcc_fkf_state *st, const pcc_real *u0);
/* one tick of dt seconds (dt <= 0: the control period PCC_CONTROL_DT) */
int pcc_fkf_step(const pcc_fkf_settings *s, pcc_fkf_state *st, pcc_work *w, const pcc_real *u_fk, pcc_real dt);

/* Direct evaluation of a generated function by index (enum pcc_function), as the controllers,
 * the bindings' parity tests and Jacobian checks use it; inputs and outputs dense, column-major. */
int pcc_n_functions(void);
const char *pcc_function_name(int index);
int pcc_function_eval(pcc_work *w, int index, const pcc_real *const *inputs, pcc_real *const *outputs);

#ifdef __cplusplus
}
#endif
#endif /* PCCKIT_H */
