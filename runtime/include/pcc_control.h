/*
 * pcckit controllers: the paper's cascade (eqs. (12)-(20)) and the velocity-level QP
 * (pcckit.symbolic.control), the same C in simulation and in firmware.
 *
 * Both map the desired configuration (from IK) and the measured state to one velocity command
 * per tendon motor (m/s of tendon length, + pays out). Gains default to the model file's
 * [control] table (PCC_CONTROL_* in pcc_model.h). State structs are caller-owned; nothing is
 * allocated. Non-finite inputs, or inputs beyond PCC_INPUT_LIMIT, return PCC_ERR_INPUT with zero
 * commands; commands are never NaN. The PID cascade and the exact QP controller keep all their
 * state in their state structs; the OSQP variant uses OSQP's static workspace (see below).
 */
#ifndef PCC_CONTROL_H
#define PCC_CONTROL_H

#include "pcckit.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- the paper's cascade ------------------------------------------------------------------- */

typedef struct {
    pcc_real attitude_gain;          /* K_q (eq. (19)), 1/s */
    pcc_real rate_gain;              /* K_omega */
    pcc_real rate_integral_gain;     /* I_omega, 1/s */
    pcc_real motor_gain;             /* K_v (eq. (20)) */
    pcc_real motor_integral_gain;    /* I_v, 1/s */
    pcc_real motor_derivative_gain;  /* D_v, s */
    pcc_real dt;                     /* control period, s */
    pcc_real v_max;                  /* motor velocity limit, m/s: the integrators saturate at it */
} pcc_pid_gains;

typedef struct {
    pcc_real rate_integral[2 * PCC_N_SECTIONS];  /* integral of Omega_e (eq. (19)) */
    pcc_real velocity_integral[PCC_N_TENDONS];   /* integral of v_e (eq. (20)) */
    pcc_real velocity_error[PCC_N_TENDONS];      /* last v_e, for its derivative */
    pcc_real v_desired[PCC_N_TENDONS];           /* last v_d */
    int started;
} pcc_pid_state;

void pcc_pid_default_gains(pcc_pid_gains *g);
void pcc_pid_reset(pcc_pid_state *st);

/* One period. attitude[2N] and attitude_rate[2N]: measured roll/pitch of every end disk and
 * their rates; u_current from FK; motor_velocity[M] measured. command[M] receives
 * v_d + K_v v_e + I_v int v_e + D_v dv_e/dt, where v_d = J_l udot_d and udot_d solves
 * (dq/du) udot_d = K_omega Omega_e + I_omega int Omega_e, Omega_e = K_q (q_d - q) - Omega.
 * Integrator saturation (anti-windup): each integral is clamped so that its term alone stays within
 * what the motors can do (I_v |int v_e| <= v_max; I_omega |int Omega_e| <= v_max / r_min, the
 * attitude rate the fastest tendon of the smallest pitch radius gives), and it is not integrated
 * further while the command it feeds is beyond v_max in the same direction. */
int pcc_pid_step(const pcc_pid_gains *g, pcc_pid_state *st, pcc_work *w, const pcc_real *u_desired,
                 const pcc_real *u_current, const pcc_real *attitude, const pcc_real *attitude_rate,
                 const pcc_real *motor_velocity, pcc_real *command);

/* ---- the velocity-level QP controller --------------------------------------------------------- */

/* The exact solver of a strictly convex box-constrained QP in PCC_N_TENDONS variables,
 *     min 1/2 x'Hx + q'x  s.t.  lo <= x <= hi,
 * H (column-major, symmetric positive definite): a primal active-set method, each step a Newton
 * step on the free variables with the working set held at its bounds. active[i] is the working
 * set (-1 at lo, +1 at hi, 0 free): in, the set to start from (a previous solution's, or zeros);
 * out, the solution's. x is the start (clipped into the box) and receives the solution.
 * Returns PCC_OK when the KKT conditions hold, PCC_NOT_CONVERGED after max_iter steps (x is then
 * feasible, of lower cost than the start), PCC_ERR_EVAL when H is not positive definite on a free
 * set, PCC_ERR_INPUT for non-finite data or lo > hi. iterations receives the steps taken. */
int pcc_boxqp_solve(const pcc_real *H, const pcc_real *q, const pcc_real *lo, const pcc_real *hi, int max_iter,
                    int *active, pcc_real *x, int *iterations);

#ifdef PCC_QP_N
/* the active-set steps allowed per period: every bound may enter and leave the working set once */
#ifndef PCC_QP_MAX_ITER
#define PCC_QP_MAX_ITER (3 * PCC_N_TENDONS + 3)
#endif

typedef struct {
    pcc_real params[PCC_QP_N_PARAMS]; /* see pcckit.symbolic.control.QP_PARAMS */
    int max_iter;                     /* active-set steps per period (pcc_qp_step only) */
} pcc_qp_settings;

typedef struct {
    pcc_real v_prev[PCC_N_TENDONS];   /* last command (acceleration limit) */
    int active[PCC_N_TENDONS];        /* last working set (pcc_qp_step's warm start) */
    int status;                       /* 1 solved, 2 iteration cap reached (feasible, inexact), < 0 no solution;
                                         pcc_osqp_step: OSQP's status value (1 solved, 2 inaccurate) */
    int iterations;                   /* last solve's iterations */
    long solves, fallbacks;           /* QPs solved; periods that fell back to the clipped command */
} pcc_qp_state;

void pcc_qp_default_settings(pcc_qp_settings *s);
void pcc_qp_reset(pcc_qp_state *st);

/* One period: tip target p_d[3] and its velocity dp_d[3], desired configuration u_d and its rate
 * du_d (from IK), the FK configuration u_current and the motors' encoder lengths L_c[M].
 * command[M] receives the QP's motor velocities: the exact optimum by pcc_boxqp_solve,
 * warm-started from the last period's working set. Without a solution the motors decelerate
 * within the limits and st->fallbacks counts it. All state is in st: any number of controllers
 * may run at once, from any threads. */
int pcc_qp_step(const pcc_qp_settings *s, pcc_qp_state *st, pcc_work *w, const pcc_real *p_d,
                const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command);

#if !defined(PCC_WITH_OSQP) || PCC_WITH_OSQP
/* The same QP solved by OSQP (generated workspace, eps 1e-3, warm-started), for comparison. OSQP's
 * embedded code keeps its workspace in static storage: one pcc_qp_state at a time may use it,
 * from one thread (the Python bindings give each OSQP controller its own loaded library). */
void pcc_osqp_reset(pcc_qp_state *st);
int pcc_osqp_step(const pcc_qp_settings *s, pcc_qp_state *st, pcc_work *w, const pcc_real *p_d,
                  const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                  const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command);
#endif
#endif

#ifdef __cplusplus
}
#endif
#endif /* PCC_CONTROL_H */
