/*
 * The 1 kHz pose-tracking loop of the firmware example, board independent:
 *   end-disk attitudes -> FK (current configuration) -> [new target -> IK (desired configuration)]
 *   -> controller hook -> tendon motor commands.
 * All state lives in one caller-owned pcc_loop; nothing is allocated.
 */
#ifndef PCC_CONTROL_LOOP_H
#define PCC_CONTROL_LOOP_H

#include "pcckit.h"

/* Controller hook: desired and current configurations and tendon lengths in, one motor velocity
 * per tendon out. ctx is the controller's own state. */
typedef void (*pcc_controller_fn)(void *ctx, const pcc_real *u_desired, const pcc_real *u_current,
                                  const pcc_real *l_desired, const pcc_real *l_current, pcc_real *motor_velocity);

/* The default hook: tendon-length proportional control, v = gain (l_d - l_c), clipped. */
typedef struct {
    pcc_real gain;         /* 1/s */
    pcc_real max_velocity; /* m/s */
} pcc_tendon_p_controller;

void pcc_tendon_p_control(void *ctx, const pcc_real *u_desired, const pcc_real *u_current,
                          const pcc_real *l_desired, const pcc_real *l_current, pcc_real *motor_velocity);

typedef struct {
    const pcc_model *model;
    pcc_settings settings;
    pcc_work work;
    pcc_controller_fn controller;
    void *controller_ctx;
    pcc_real u_current[PCC_NU], u_desired[PCC_NU];
    pcc_real l_current[PCC_N_TENDONS], l_desired[PCC_N_TENDONS];
    pcc_real motor_velocity[PCC_N_TENDONS];
    pcc_info fk, ik;          /* last FK and IK outcome */
    int have_target;
    unsigned long steps, fk_failures, ik_failures;
#if PCC_LOOP_FILTER
    /* the FK filter (pcc_fkf_step), when pcc_loop_use_filter turned it on: u_current is then its
     * estimate, and filter.x holds the configuration's rate and filter.P their covariance */
    int use_filter;
    pcc_fkf_settings filter_settings;
    pcc_fkf_state filter;
    unsigned long filter_failures;
#endif
} pcc_loop;

/* PCC_LOOP_FILTER=1 (make FILTER=1, which also builds the runtime with PCC_WITH_FKF=1) gives the
 * loop the FK filter: pcc_loop_use_filter turns it on. */
#ifndef PCC_LOOP_FILTER
#define PCC_LOOP_FILTER 0
#endif

/* The per-tick cap on IK: at most PCC_LOOP_IK_MAX_ITER LM trial steps per target (settings
 * max_total_iter). A target not reached within them keeps the best configuration so far as the
 * desired one (status PCC_NOT_CONVERGED, counted in ik_failures), and the next tick continues
 * from it, so a far target is reached over a few ticks and none overruns one. On the Cortex-M4F
 * one trial step costs at most about 4,300 instructions (scripts/firmware-test reports the
 * measured per-tick worst case). */
#ifndef PCC_LOOP_IK_MAX_ITER
#define PCC_LOOP_IK_MAX_ITER 3
#endif

/* Straight desired configuration; solver defaults except IK tolerances of 1e-5 m and 1e-4 rad,
 * an initial LM damping factor mu of 1e-3 (targets arrive every tick, close to the last one) and the
 * per-tick cap above. */
void pcc_loop_init(pcc_loop *loop, pcc_controller_fn controller, void *controller_ctx);

/* IK to a new tip target (p[3], R[9] column-major, or R = NULL for position only), warm-started
 * from the previous desired configuration (the current one for the first target). An unreachable target keeps the best reachable configuration
 * (status PCC_NOT_CONVERGED); bad input keeps the previous target. Returns the IK status. */
int pcc_loop_set_target(pcc_loop *loop, const pcc_real *p, const pcc_real *R);

#if PCC_LOOP_FILTER
/* From the next step on, u_current is the FK filter's estimate (default settings, started at the
 * current configuration): every step runs pcc_fkf_step on FK's solution, or predicts only when FK
 * failed. Returns pcc_fkf_init's status. */
int pcc_loop_use_filter(pcc_loop *loop);
#endif

/* One control step: FK from the end-disk attitudes roll_pitch[2N], then IK when a new target
 * p_target (NULL: keep the current one) / R_target arrived, then the controller; writes
 * loop->motor_velocity. When FK fails the motors are stopped. Returns the FK status. */
int pcc_loop_step(pcc_loop *loop, const pcc_real *roll_pitch, const pcc_real *p_target, const pcc_real *R_target);

#endif /* PCC_CONTROL_LOOP_H */
