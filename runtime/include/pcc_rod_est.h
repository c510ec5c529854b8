/* The rod-model estimator in C (double): an iterated EKF of the external tip force and, when the
 * tensions are measured, of every tendon's free-length offset, on the disks statics (pcc_statics.h);
 * with a response time (response_time > 0), also of the tip force's rate: the readings show the
 * shape in equilibrium with the encoders and the force of response_time ago (the robot's
 * dynamics, which the quasi-static model leaves out); with a tip tracker (measure_tip) and a length
 * tolerance (length_error > 0), also of each section's relative length error, which moves the tip
 * along its end disk's axis.
 * The model is pcckit.solvers.rod_estimate's (its module docstring). The C update keeps what costs
 * the most, so that an update costs a few balance evaluations instead of several exact Jacobians:
 *
 * - the equilibrium's sensitivity to the state, d(x, T)/dtheta = -G^-1 G_theta, is solved on the
 *   factorisation of G that the warm-started stretch solve keeps, and the readings' Jacobian H along
 *   it (the frames' forward derivative, generated) is kept with it. Both are made anew when the
 *   solve itself refactors, after settings.refactor_every updates (G factorised at the
 *   equilibrium), or when an iterate is more than RELINEARISE (pcc_rod_est.c) prior standard
 *   deviations from where they were made;
 * - every iterate's readings h are its own equilibrium's; its solve starts from the last
 *   linearisation moved to first order (by the state's step, and by the encoders' change when the
 *   offsets are states);
 * - the posterior's shape is the last iterate's moved to first order by the last step (at most
 *   settings.step_tol prior standard deviations when converged).
 *
 * tests/test_rod_estimate.py holds it to the Python reference (exact Jacobians at every iterate).
 * One pcc_rod_est per estimator: no allocation, no globals; it holds its own statics work. Built in
 * the rod statics library (libpcckit_statics) for models with a [mechanics] table and gravity;
 * runtime/examples/rod_est_replay.c runs it on recorded readings. */
#ifndef PCC_ROD_EST_H
#define PCC_ROD_EST_H

#include "pcc_statics.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PCC_RE_SOLVED 0
#define PCC_RE_NOT_CONVERGED 1 /* max_iterations ran out; the estimate is the last iterate */
#define PCC_RE_FAILED 2        /* no equilibrium, or a singular balance or gain: the prediction stands */
#define PCC_RE_INVALID_INPUT (-1)
#define PCC_RE_INVALID_ARGUMENT (-2)

#define PCC_RE_NT PCC_ST_ROD_NT                        /* largest state */
#define PCC_RE_NZ (3 * PCC_ST_N_SECTIONS + PCC_ST_N_TENDONS + 3) /* largest reading */
#define PCC_RE_MAX_ITERATIONS 50

typedef struct {
    double accel_noise;    /* m/s^2, per axis */
    double attitude_error; /* rad: the model's error in each IMU's attitude */
    double length_error;   /* relative, per section: in the tip's covariance, or (measure_tip) the
                            * length errors' prior standard deviation */
    double tension_noise;  /* N */
    double force_walk;     /* N^2/s */
    double offset_walk;    /* m^2/s */
    double initial_force;  /* N, prior standard deviation */
    double initial_offset; /* m, prior standard deviation */
    double step_tol;       /* converged: a step below this many prior standard deviations */
    double tracker_noise;  /* m, per axis: the tip tracker's noise (measure_tip) */
    double response_time;  /* s, 0 .. PCC_RE_MAX_DT: the shape lags the motors and the tip load by this
                            * much; 0: quasi-static (no rate state) */
    double force_rate_walk; /* N^2/s^3: the force rate's random walk (response_time > 0); its prior
                             * standard deviation is initial_force per second */
    int max_iterations;    /* 1 .. PCC_RE_MAX_ITERATIONS */
    int measure_tensions;  /* the readings include every tendon's tension */
    int estimate_offsets;  /* the free-length offsets are states */
    int refactor_every;    /* the kept factorisation is refreshed after this many updates; 0: only when the solve does */
    int measure_tip;       /* the readings include a tip tracker's position (base frame) */
} pcc_rod_est_settings;

typedef struct {
    int status;     /* PCC_RE_* */
    int iterations; /* Gauss-Newton iterations */
    int jacobians;  /* exact statics Jacobians evaluated (by the solves and the refreshes) */
} pcc_rod_est_info;

typedef struct {
    pcc_rod_est_settings s;
    int nt, nz, age, homed, lin_valid;
    int ne, nr, nq, nl; /* the force and the offsets (ne), the force's rate (nr: 3 or 0), the states
                         * the equilibrium depends on (nq = ne + nr), then the length errors (nl) */
    double theta[PCC_RE_NT], P[PCC_RE_NT * PCC_RE_NT];
    double x[PCC_ST_NX_DISKS], T[PCC_ST_N_TENDONS], encoder_zero[PCC_ST_N_TENDONS];
    double tip[3], tip_cov[9], tension_cov[PCC_ST_N_TENDONS * PCC_ST_N_TENDONS];
    /* scratch of an update */
    double Y[(PCC_ST_NX_DISKS + PCC_ST_N_TENDONS) * PCC_RE_NT], dFdf[PCC_ST_NX_DISKS * 3];
    double h[PCC_RE_NZ], H[PCC_RE_NZ * PCC_RE_NT], K[PCC_RE_NT * PCC_RE_NZ], S[PCC_RE_NZ * PCC_RE_NZ];
    double R[PCC_RE_NZ], Pp[PCC_RE_NT * PCC_RE_NT], dtip[3 * PCC_RE_NT], axes[3 * PCC_ST_N_SECTIONS];
    double accel[3 * PCC_ST_N_SECTIONS], free_lengths[PCC_ST_N_TENDONS], tmp[PCC_RE_NT * PCC_RE_NZ];
    double xs[PCC_ST_NX_DISKS], Ts[PCC_ST_N_TENDONS], x_lin[PCC_ST_NX_DISKS], T_lin[PCC_ST_N_TENDONS];
    double dx[PCC_ST_NX_DISKS * PCC_RE_NT], dT[PCC_ST_N_TENDONS * PCC_RE_NT], tip_lin[3], theta_lin[PCC_RE_NT];
    double z[PCC_RE_NZ], v[PCC_RE_NZ], theta_sens[PCC_RE_NT], encoders[PCC_ST_N_TENDONS];
    double last_encoders[PCC_ST_N_TENDONS], lagged[PCC_ST_N_TENDONS], force_eq[3];
    pcc_statics_work st; /* also the generated readings' argument and work arrays */
} pcc_rod_est;

void pcc_rod_est_default_settings(pcc_rod_est_settings *settings);
/* PCC_RE_INVALID_ARGUMENT for settings out of range (one line in pcckit's settings check says which) */
int pcc_rod_est_init(pcc_rod_est *est, const pcc_rod_est_settings *settings);
/* The encoders' zero from readings at rest, straight, pretensioned and unloaded, and the prior;
 * encoders NULL: the model's free lengths, read from zero */
int pcc_rod_est_home(pcc_rod_est *est, const double *encoders);
/* One period: the prediction over dt (s; the random walks, and the force moved by its rate), then
 * the update with the accelerometers (3 per
 * section, in their IMUs' frames), the encoders (N_TENDONS), with measure_tensions the tensions
 * (N_TENDONS; else NULL) and with measure_tip the tracker's tip position (3, m; else NULL). Bad
 * input leaves the state as it was. */
int pcc_rod_est_step(pcc_rod_est *est, const double *accel, const double *encoders, const double *tensions,
                     const double *tip, double dt, pcc_rod_est_info *info);
/* The estimate (any pointer may be NULL): theta (nt: the tip force, then the offsets when
 * estimated, then the force's rate when estimated, then the sections' relative length errors when
 * estimated) and its covariance
 * (nt x nt, column-major), the tip (3) and its covariance (3 x 3),
 * the tensions (N_TENDONS) and theirs, the strains x (NX_DISKS); nt into *n_state */
int pcc_rod_est_estimate(const pcc_rod_est *est, int *n_state, double *theta, double *covariance, double *tip,
                         double *tip_covariance, double *tensions, double *tension_covariance, double *strains);
size_t pcc_rod_est_size(void);
size_t pcc_rod_est_struct_size(int which); /* 0 settings, 1 info */

#ifdef __cplusplus
}
#endif

#endif /* PCC_ROD_EST_H */
