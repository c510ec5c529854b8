/* pcckit controllers (see pcc_control.h). */
#include "pcc_control.h"

#include "pcc_linalg.h"

#define NU PCC_NU
#define NQ (2 * PCC_N_SECTIONS)
#define NM PCC_N_TENDONS
#define DLS_DAMPING PCC_R(1e-6)

/* x = (J^T J + d I)^-1 J^T b for square J (NQ x NU, column-major): damped least squares, finite
 * near singular attitudes. Returns 0 on success. */
static int damped_solve(const pcc_real *J, const pcc_real *b, pcc_real *x) {
    pcc_real A[NU * NU], y[NU];
    int j;
    gram(J, NQ, A);
    for (j = 0; j < NU; ++j) y[j] = dot(J + j * NQ, b, NQ);
    return ldl_solve(A, DLS_DAMPING, y, x);
}

/* ---- the paper's cascade ------------------------------------------------------------------- */

void pcc_pid_default_gains(pcc_pid_gains *g) {
    if (!g) return;
    g->attitude_gain = PCC_CONTROL_ATTITUDE_GAIN;
    g->rate_gain = PCC_CONTROL_RATE_GAIN;
    g->rate_integral_gain = PCC_CONTROL_RATE_INTEGRAL_GAIN;
    g->motor_gain = PCC_CONTROL_MOTOR_GAIN;
    g->motor_integral_gain = PCC_CONTROL_MOTOR_INTEGRAL_GAIN;
    g->motor_derivative_gain = PCC_CONTROL_MOTOR_DERIVATIVE_GAIN;
    g->dt = PCC_CONTROL_DT;
}

void pcc_pid_reset(pcc_pid_state *st) {
    if (!st) return;
    zero(st->rate_integral, NQ);
    zero(st->velocity_integral, NM);
    zero(st->velocity_error, NM);
    zero(st->v_desired, NM);
    st->started = 0;
}

int pcc_pid_step(const pcc_pid_gains *g, pcc_pid_state *st, pcc_work *w, const pcc_real *u_desired,
                 const pcc_real *u_current, const pcc_real *attitude, const pcc_real *attitude_rate,
                 const pcc_real *motor_velocity, pcc_real *command) {
    pcc_real qd[NQ], Jq[NQ * NU], q_unused[NQ], rate_cmd[NQ], udot[NU], lengths[NM], Jl[NM * NU];
    const pcc_real *in[1];
    pcc_real *out[2];
    int i, j;
    if (!g || !st || !w || !u_desired || !u_current || !attitude || !attitude_rate || !motor_velocity || !command ||
        !(g->dt > PCC_R(0.0)))
        return PCC_ERR_ARGUMENT;
    zero(command, NM);
    if (!in_range(u_desired, NU) || !in_range(u_current, NU) || !in_range(attitude, NQ) ||
        !in_range(attitude_rate, NQ) || !in_range(motor_velocity, NM))
        return PCC_ERR_INPUT;
    /* desired end-disk attitudes q_d (eq. (18)) */
    in[0] = u_desired;
    out[0] = qd;
    out[1] = Jq;
    if (pcc_function_eval(w, PCC_FN_IMU_ATTITUDE, in, out)) return PCC_ERR_EVAL;
    /* attitude Jacobian at the current configuration */
    in[0] = u_current;
    out[0] = q_unused;
    if (pcc_function_eval(w, PCC_FN_IMU_ATTITUDE, in, out)) return PCC_ERR_EVAL;
    for (i = 0; i < NQ; ++i) { /* eq. (19): Omega_e = K_q q_e - Omega; PI on Omega_e */
        pcc_real d = qd[i] - attitude[i];
        pcc_real qe = P_ATAN2(P_SIN(d), P_COS(d));
        pcc_real oe = g->attitude_gain * qe - attitude_rate[i];
        st->rate_integral[i] += oe * g->dt;
        rate_cmd[i] = g->rate_gain * oe + g->rate_integral_gain * st->rate_integral[i];
    }
    if (damped_solve(Jq, rate_cmd, udot)) return PCC_ERR_EVAL;
    out[0] = lengths;
    out[1] = Jl;
    if (pcc_function_eval(w, PCC_FN_TENDON_LENGTHS, in, out)) return PCC_ERR_EVAL;
    for (j = 0; j < NM; ++j) { /* v_d = J_l udot_d (eq. (15)); eq. (20) around it */
        pcc_real vd = PCC_R(0.0), ve, dve;
        for (i = 0; i < NU; ++i) vd += Jl[j + i * NM] * udot[i];
        ve = vd - motor_velocity[j];
        dve = st->started ? (ve - st->velocity_error[j]) / g->dt : PCC_R(0.0);
        st->velocity_integral[j] += ve * g->dt;
        st->velocity_error[j] = ve;
        st->v_desired[j] = vd;
        command[j] = vd + g->motor_gain * ve + g->motor_integral_gain * st->velocity_integral[j] +
                     g->motor_derivative_gain * dve;
    }
    st->started = 1;
    if (!all_finite(command, NM)) {
        zero(command, NM);
        return PCC_ERR_EVAL;
    }
    return PCC_OK;
}

/* ---- the OSQP velocity-level controller ------------------------------------------------------ */

#ifdef PCC_QP_N
#include "osqp.h"
#include "pccqp_workspace.h"

void pcc_qp_default_settings(pcc_qp_settings *s) {
    static const pcc_real defaults[PCC_QP_N_PARAMS] = PCC_QP_PARAMS;
    int i;
    if (!s) return;
    for (i = 0; i < PCC_QP_N_PARAMS; ++i) s->params[i] = defaults[i];
}

void pcc_qp_reset(pcc_qp_state *st) {
    if (!st) return;
    zero(st->v_prev, NM);
    st->status = 0;
    st->iterations = 0;
    st->solves = st->fallbacks = 0;
    osqp_cold_start(&pccqp_solver);
}

int pcc_qp_step(const pcc_qp_settings *s, pcc_qp_state *st, pcc_work *w, const pcc_real *p_d,
                const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command) {
    pcc_real Px[PCC_QP_P_NNZ], q[PCC_QP_N], Ax[PCC_QP_A_NNZ], lo[PCC_QP_M], hi[PCC_QP_M];
    /* variables: the NM motor velocities / v_max; constraints: their velocity and acceleration box */
    const pcc_real *in[8];
    pcc_real *out[5];
    int j, ok;
    if (!s || !st || !w || !p_d || !dp_d || !u_desired || !du_desired || !u_current || !encoder_lengths || !command)
        return PCC_ERR_ARGUMENT;
    if (!in_range(p_d, 3) || !in_range(dp_d, 3) || !in_range(u_desired, NU) || !in_range(du_desired, NU) ||
        !in_range(u_current, NU) || !in_range(encoder_lengths, NM)) {
        zero(command, NM);
        return PCC_ERR_INPUT;
    }
    in[0] = u_current;
    in[1] = u_desired;
    in[2] = du_desired;
    in[3] = p_d;
    in[4] = dp_d;
    in[5] = encoder_lengths;
    in[6] = st->v_prev;
    in[7] = s->params;
    out[0] = Px;
    out[1] = q;
    out[2] = Ax;
    out[3] = lo;
    out[4] = hi;
    if (pcc_function_eval(w, PCC_FN_QP_DATA, in, out)) return PCC_ERR_EVAL;
    ok = osqp_update_data_mat(&pccqp_solver, Px, OSQP_NULL, PCC_QP_P_NNZ, Ax, OSQP_NULL, PCC_QP_A_NNZ) == 0 &&
         osqp_update_data_vec(&pccqp_solver, q, lo, hi) == 0 && osqp_solve(&pccqp_solver) == 0;
    st->status = (int)pccqp_solver.info->status_val;
    st->iterations = (int)pccqp_solver.info->iter;
    ++st->solves;
    ok = ok && (st->status == OSQP_SOLVED || st->status == OSQP_SOLVED_INACCURATE) &&
         all_finite(pccqp_solver.solution->x, PCC_QP_N);
    for (j = 0; j < NM; ++j) {
        /* the velocity and acceleration box holds even for an inaccurate solve; without a
         * solution the motors decelerate towards rest within it */
        pcc_real v = ok ? pccqp_solver.solution->x[j] : PCC_R(0.0); /* scaled by 1 / v_max */
        if (v < lo[j]) v = lo[j];
        if (v > hi[j]) v = hi[j];
        command[j] = v * s->params[PCC_QP_PARAM_V_MAX];
        st->v_prev[j] = command[j];
    }
    if (!ok) {
        ++st->fallbacks;
        osqp_cold_start(&pccqp_solver);
    }
    return PCC_OK;
}
#endif
