/* pcckit controllers (see pcc_control.h). */
#include "pcc_control.h"

#include "pcc_linalg.h"

#define NU PCC_NU
#define NQ (2 * PCC_N_SECTIONS)
#define NM PCC_N_TENDONS
#define DLS_DAMPING PCC_R(1e-6)
#ifndef PCC_WITH_OSQP
#define PCC_WITH_OSQP 1 /* 0: build without OSQP's sources (pcc_osqp_step left out) */
#endif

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
    g->v_max = PCC_CONTROL_MOTOR_MAX_VELOCITY;
}

static pcc_real clamp(pcc_real x, pcc_real limit) { return x > limit ? limit : (x < -limit ? -limit : x); }

/* the integral after one more step of e, saturated at +-limit and held while out (its command) is
 * beyond out_limit in the direction e would push it */
static pcc_real integrate(pcc_real integral, pcc_real e, pcc_real dt, pcc_real limit, pcc_real out, pcc_real out_limit) {
    if ((out > out_limit && e > PCC_R(0.0)) || (out < -out_limit && e < PCC_R(0.0))) return integral;
    return clamp(integral + e * dt, limit);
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
    static const pcc_real pitch_radii[PCC_N_SECTIONS] = PCC_PITCH_RADII;
    pcc_real qd[NQ], Jq[NQ * NU], q_unused[NQ], rate_cmd[NQ], udot[NU], lengths[NM], Jl[NM * NU];
    pcc_real r_min = pitch_radii[0], rate_limit;
    const pcc_real *in[1];
    pcc_real *out[2];
    int i, j;
    if (!g || !st || !w || !u_desired || !u_current || !attitude || !attitude_rate || !motor_velocity || !command ||
        !(g->dt > PCC_R(0.0)) || !(g->v_max > PCC_R(0.0)))
        return PCC_ERR_ARGUMENT;
    for (i = 1; i < PCC_N_SECTIONS; ++i)
        if (pitch_radii[i] < r_min) r_min = pitch_radii[i];
    rate_limit = g->v_max / r_min;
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
        pcc_real previous = g->rate_gain * oe + g->rate_integral_gain * st->rate_integral[i];
        if (g->rate_integral_gain > PCC_R(0.0))
            st->rate_integral[i] = integrate(st->rate_integral[i], oe, g->dt, rate_limit / g->rate_integral_gain,
                                             previous, rate_limit);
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
        if (g->motor_integral_gain > PCC_R(0.0)) {
            pcc_real previous = vd + g->motor_gain * ve + g->motor_integral_gain * st->velocity_integral[j];
            st->velocity_integral[j] = integrate(st->velocity_integral[j], ve, g->dt,
                                                 g->v_max / g->motor_integral_gain, previous, g->v_max);
        }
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

/* ---- the exact box-constrained QP ---------------------------------------------------------- */

#ifdef PCC_FLOAT
#define QP_EPS PCC_R(1.1920929e-07) /* FLT_EPSILON */
#else
#define QP_EPS PCC_R(2.220446049250313e-16) /* DBL_EPSILON */
#endif

/* Solve H_FF d_F = b_F on the free set F (idx[0..k-1]) by an LDL^T factorisation of the k x k
 * principal submatrix of H (NM x NM, column-major). Returns 0, or 1 when not positive definite. */
static int free_solve(const pcc_real *H, const int *idx, int k, const pcc_real *b, pcc_real *d) {
    pcc_real L[NM * NM], D[NM], inv[NM], t[NM]; /* L row-major: row i at L + i NM, contiguous dots */
    int i, j, m;
    for (j = 0; j < k; ++j) {
        const pcc_real *Lj = L + j * NM, *Hj = H + idx[j] * NM; /* H symmetric: column idx[j] is its row */
        pcc_real v = Hj[idx[j]];
        for (m = 0; m < j; ++m) {
            t[m] = Lj[m] * D[m];
            v -= t[m] * Lj[m];
        }
        if (!(v > PCC_R(0.0))) return 1;
        D[j] = v;
        inv[j] = PCC_R(1.0) / v;
        for (i = j + 1; i < k; ++i) {
            pcc_real *Li = L + i * NM;
            Li[j] = (Hj[idx[i]] - dot(Li, t, j)) * inv[j];
        }
    }
    for (i = 0; i < k; ++i) d[i] = b[i] - dot(L + i * NM, d, i);
    for (i = k - 1; i >= 0; --i) {
        pcc_real v = d[i] * inv[i];
        for (m = i + 1; m < k; ++m) v -= L[m * NM + i] * d[m];
        d[i] = v;
    }
    return 0;
}

/* g_i = (H x + q)_i for the rows with (active[i] != 0) == bound, H symmetric: row i is column i */
static void qp_gradient_rows(const pcc_real *H, const pcc_real *q, const pcc_real *x, const int *active, int bound,
                             pcc_real *g) {
    int i;
    for (i = 0; i < NM; ++i)
        if ((active[i] != 0) == bound) g[i] = q[i] + dot(H + i * NM, x, NM);
}

/* x_F += the Newton step on the free set, the working set held at its bounds (x_W set to them
 * first); returns the step in d (free-set order, idx), or 1 when H_FF is not positive definite */
static int free_newton(const pcc_real *H, const pcc_real *q, const pcc_real *lo, const pcc_real *hi,
                       const int *active, pcc_real *x, pcc_real *g, int *idx, int *k_out, pcc_real *d) {
    pcc_real b[NM];
    int i, k = 0;
    for (i = 0; i < NM; ++i)
        if (active[i]) x[i] = active[i] < 0 ? lo[i] : hi[i];
    qp_gradient_rows(H, q, x, active, 0, g);
    for (i = 0; i < NM; ++i)
        if (!active[i]) {
            idx[k] = i;
            b[k++] = -g[i];
        }
    *k_out = k;
    return k > 0 && free_solve(H, idx, k, b, d);
}

/* PDAS_STEPS primal-dual active-set steps come first (Hintermueller, Ito and Kunisch 2002): each
 * moves every bound whose multiplier or position is wrong at once, so a warm start whose set
 * changed in one or two places is solved in two or three steps. Should they not settle, the
 * primal active-set method, monotone and finite, takes over from the clipped point. */
#define PDAS_STEPS 4

int pcc_boxqp_solve(const pcc_real *H, const pcc_real *q, const pcc_real *lo, const pcc_real *hi, int max_iter,
                    int *active, pcc_real *x, int *iterations) {
    pcc_real g[NM], d[NM], scale = PCC_R(1.0), tol, xtol;
    int idx[NM], i, k, it = 0;
    if (iterations) *iterations = 0;
    if (!H || !q || !lo || !hi || !active || !x || max_iter < 1) return PCC_ERR_ARGUMENT;
    if (!all_finite(H, NM * NM) || !all_finite(q, NM) || !all_finite(lo, NM) || !all_finite(hi, NM))
        return PCC_ERR_INPUT;
    for (i = 0; i < NM; ++i) {
        if (!(lo[i] <= hi[i])) return PCC_ERR_INPUT;
        if (!(H[i + i * NM] > PCC_R(0.0))) return PCC_ERR_EVAL;
        if (!(x[i] - x[i] == PCC_R(0.0))) x[i] = PCC_R(0.0); /* a non-finite start is replaced */
        /* the working set given (a previous period's) puts x on its bounds, the rest is clipped */
        if (active[i] < 0 || lo[i] == hi[i]) {
            active[i] = -1;
        } else if (active[i] > 0) {
            active[i] = 1;
        } else {
            active[i] = 0;
            if (x[i] < lo[i]) x[i] = lo[i];
            if (x[i] > hi[i]) x[i] = hi[i];
        }
        if (P_FABS(q[i]) > scale) scale = P_FABS(q[i]);
        if (P_FABS(H[i + i * NM]) > scale) scale = P_FABS(H[i + i * NM]);
    }
    tol = PCC_R(64.0) * QP_EPS * scale; /* multipliers below it count as zero */
    xtol = PCC_R(64.0) * QP_EPS;        /* and positions this far outside the box as on its bound */
    for (i = 0; i < NM; ++i) {
        if (P_FABS(lo[i]) * PCC_R(64.0) * QP_EPS > xtol) xtol = P_FABS(lo[i]) * PCC_R(64.0) * QP_EPS;
        if (P_FABS(hi[i]) * PCC_R(64.0) * QP_EPS > xtol) xtol = P_FABS(hi[i]) * PCC_R(64.0) * QP_EPS;
    }

    /* primal-dual active-set steps */
    while (it < max_iter && it < PDAS_STEPS) {
        int optimal = 1;
        ++it;
        if (iterations) *iterations = it;
        if (free_newton(H, q, lo, hi, active, x, g, idx, &k, d)) return PCC_ERR_EVAL;
        for (i = 0; i < k; ++i) x[idx[i]] += d[i];
        qp_gradient_rows(H, q, x, active, 1, g); /* the multipliers; the free rows are zero */
        for (i = 0; i < NM; ++i) {
            int a = active[i];
            if (lo[i] == hi[i]) continue;
            if (!a) { /* free: inside the box */
                if (x[i] < lo[i] - xtol) a = -1;
                else if (x[i] > hi[i] + xtol) a = 1;
            } else if ((a < 0 ? -g[i] : g[i]) > tol) { /* a bound whose multiplier has the wrong sign */
                pcc_real t = x[i] - g[i] / H[i + i * NM];
                a = t > hi[i] ? 1 : t < lo[i] ? -1 : 0;
            }
            if (a != active[i]) {
                optimal = 0;
                active[i] = a;
            }
        }
        if (optimal) {
            for (i = 0; i < NM; ++i) {
                if (x[i] < lo[i]) x[i] = lo[i];
                if (x[i] > hi[i]) x[i] = hi[i];
            }
            return PCC_OK;
        }
    }
    /* primal active-set steps from the clipped point, the working set on its bounds */
    for (i = 0; i < NM; ++i) {
        if (active[i]) x[i] = active[i] < 0 ? lo[i] : hi[i];
        if (x[i] < lo[i]) x[i] = lo[i];
        if (x[i] > hi[i]) x[i] = hi[i];
    }
    while (it < max_iter) {
        pcc_real step = PCC_R(1.0);
        int block = -1, side = 0, worst = -1;
        pcc_real worst_value = tol;
        ++it;
        if (iterations) *iterations = it;
        if (free_newton(H, q, lo, hi, active, x, g, idx, &k, d)) return PCC_ERR_EVAL;
        for (i = 0; i < k; ++i) { /* the first bound it meets */
            int j = idx[i];
            pcc_real xn = x[j] + d[i];
            if (xn < lo[j] && d[i] < PCC_R(0.0) && (lo[j] - x[j]) / d[i] < step) {
                step = (lo[j] - x[j]) / d[i];
                block = j;
                side = -1;
            } else if (xn > hi[j] && d[i] > PCC_R(0.0) && (hi[j] - x[j]) / d[i] < step) {
                step = (hi[j] - x[j]) / d[i];
                block = j;
                side = 1;
            }
        }
        if (step < PCC_R(0.0)) step = PCC_R(0.0);
        for (i = 0; i < k; ++i) {
            int j = idx[i];
            x[j] += step * d[i];
            if (x[j] < lo[j]) x[j] = lo[j];
            if (x[j] > hi[j]) x[j] = hi[j];
        }
        if (block >= 0) { /* blocked: the bound joins the working set */
            active[block] = side;
            x[block] = side < 0 ? lo[block] : hi[block];
            continue;
        }
        /* stationary on the free set: a bound whose multiplier has the wrong sign leaves it */
        qp_gradient_rows(H, q, x, active, 1, g);
        for (i = 0; i < NM; ++i) {
            pcc_real wrong = active[i] < 0 ? -g[i] : g[i]; /* > 0: the cost falls into the box */
            if (!active[i] || lo[i] == hi[i]) continue;
            if (wrong > worst_value) {
                worst_value = wrong;
                worst = i;
            }
        }
        if (worst < 0) return PCC_OK;
        active[worst] = 0;
    }
    return PCC_NOT_CONVERGED;
}

/* ---- the velocity-level QP controller --------------------------------------------------------- */

#ifdef PCC_QP_N
typedef char qp_size_is_tendon_count[PCC_QP_N == NM ? 1 : -1];

void pcc_qp_default_settings(pcc_qp_settings *s) {
    static const pcc_real defaults[PCC_QP_N_PARAMS] = PCC_QP_PARAMS;
    int i;
    if (!s) return;
    for (i = 0; i < PCC_QP_N_PARAMS; ++i) s->params[i] = defaults[i];
    s->max_iter = PCC_QP_MAX_ITER;
}

void pcc_qp_reset(pcc_qp_state *st) {
    int j;
    if (!st) return;
    zero(st->v_prev, NM);
    for (j = 0; j < NM; ++j) st->active[j] = 0;
    st->status = 0;
    st->iterations = 0;
    st->solves = st->fallbacks = 0;
}

/* The checks both QP steps make, and the inputs of the generated QP data functions (qp_dense,
 * qp_data) in their order; PCC_OK, or the status to return (zero commands on bad input). */
static int qp_begin(const pcc_qp_settings *s, const pcc_qp_state *st, const pcc_work *w, const pcc_real *p_d,
                    const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                    const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command,
                    const pcc_real **in) {
    if (!s || !st || !w || !p_d || !dp_d || !u_desired || !du_desired || !u_current || !encoder_lengths || !command)
        return PCC_ERR_ARGUMENT;
    if (!in_range(s->params, PCC_QP_N_PARAMS) || !(s->params[PCC_QP_PARAM_V_MAX] > PCC_R(0.0)))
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
    return PCC_OK;
}

/* the command from the scaled solution x (or, without one, the motors decelerating within the
 * box); the box holds in every case */
static void qp_command(const pcc_qp_settings *s, pcc_qp_state *st, const pcc_real *x, const pcc_real *lo,
                       const pcc_real *hi, pcc_real *command) {
    int j;
    for (j = 0; j < NM; ++j) {
        pcc_real v = x ? x[j] : PCC_R(0.0);
        if (v < lo[j]) v = lo[j];
        if (v > hi[j]) v = hi[j];
        command[j] = v * s->params[PCC_QP_PARAM_V_MAX];
        st->v_prev[j] = command[j];
    }
}

int pcc_qp_step(const pcc_qp_settings *s, pcc_qp_state *st, pcc_work *w, const pcc_real *p_d,
                const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command) {
    pcc_real H[NM * NM], q[NM], lo[NM], hi[NM], x[NM], v_max;
    const pcc_real *in[8];
    pcc_real *out[4];
    int j, r, iters = 0;
    if (s && s->max_iter < 1) return PCC_ERR_ARGUMENT;
    r = qp_begin(s, st, w, p_d, dp_d, u_desired, du_desired, u_current, encoder_lengths, command, in);
    if (r != PCC_OK) return r;
    v_max = s->params[PCC_QP_PARAM_V_MAX];
    out[0] = H;
    out[1] = q;
    out[2] = lo;
    out[3] = hi;
    if (pcc_function_eval(w, PCC_FN_QP_DENSE, in, out)) return PCC_ERR_EVAL;
    for (j = 0; j < NM; ++j) x[j] = st->v_prev[j] / v_max; /* feasible: the box holds v_prev */
    r = pcc_boxqp_solve(H, q, lo, hi, s->max_iter, st->active, x, &iters);
    st->iterations = iters;
    ++st->solves;
    /* 1 solved exactly, 2 iteration cap (a feasible point of lower cost), else no solution */
    st->status = r == PCC_OK ? 1 : r == PCC_NOT_CONVERGED ? 2 : r;
    if (r != PCC_OK && r != PCC_NOT_CONVERGED) {
        ++st->fallbacks;
        for (j = 0; j < NM; ++j) st->active[j] = 0;
        if (!all_finite(lo, NM) || !all_finite(hi, NM)) {
            zero(command, NM);
            zero(st->v_prev, NM);
            return PCC_OK;
        }
        qp_command(s, st, 0, lo, hi, command);
        return PCC_OK;
    }
    qp_command(s, st, x, lo, hi, command);
    return PCC_OK;
}

/* ---- the same QP solved by OSQP ---------------------------------------------------------------- */

#if PCC_WITH_OSQP
#include "osqp.h"
#include "pccqp_workspace.h"

void pcc_osqp_reset(pcc_qp_state *st) {
    pcc_qp_reset(st);
    osqp_cold_start(&pccqp_solver);
}

int pcc_osqp_step(const pcc_qp_settings *s, pcc_qp_state *st, pcc_work *w, const pcc_real *p_d,
                  const pcc_real *dp_d, const pcc_real *u_desired, const pcc_real *du_desired,
                  const pcc_real *u_current, const pcc_real *encoder_lengths, pcc_real *command) {
    pcc_real Px[PCC_QP_P_NNZ], q[PCC_QP_N], Ax[PCC_QP_A_NNZ], lo[PCC_QP_M], hi[PCC_QP_M];
    /* variables: the NM motor velocities / v_max; constraints: their velocity and acceleration box */
    const pcc_real *in[8];
    pcc_real *out[5];
    int ok = qp_begin(s, st, w, p_d, dp_d, u_desired, du_desired, u_current, encoder_lengths, command, in);
    if (ok != PCC_OK) return ok;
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
    qp_command(s, st, ok ? pccqp_solver.solution->x : 0, lo, hi, command);
    if (!ok) {
        ++st->fallbacks;
        osqp_cold_start(&pccqp_solver);
    }
    return PCC_OK;
}
#endif
#endif
